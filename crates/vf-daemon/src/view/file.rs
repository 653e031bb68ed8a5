//! [`ViewChannels`]: the view's channels in an MCAP file written by our own writer
//! (the recorder, [`crate::record`]).

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::{McapError, Writer};

use crate::wire::FixtureState;

use super::cycle::{ViewEncoder, ViewTopic};
use super::scene::SceneView;

/// The view's channels registered in one MCAP file, and the encoder that fills them.
pub struct ViewChannels {
    encoder: ViewEncoder,
    /// Channel id per [`ViewTopic::ALL`] entry.
    ids: [u16; ViewTopic::ALL.len()],
    /// Messages written per channel (their sequence numbers).
    counts: [u32; ViewTopic::ALL.len()],
}

impl ViewChannels {
    /// Adds the view's schemas and channels ([`ViewTopic::ALL`]) to `w`; the static
    /// scene goes out with the first record.
    pub fn register<W: Write + Seek>(
        w: &mut Writer<W>,
        view: Arc<SceneView>,
    ) -> Result<Self, McapError> {
        let mut ids = [0; ViewTopic::ALL.len()];
        for (id, topic) in ids.iter_mut().zip(ViewTopic::ALL) {
            let schema = topic.schema();
            let schema_id = w.add_schema(&schema.name, &schema.encoding, &schema.data)?;
            *id = w.add_channel(
                schema_id,
                topic.topic(),
                topic.message_encoding(),
                &BTreeMap::new(),
            )?;
        }
        Ok(Self {
            encoder: ViewEncoder::new(view, true),
            ids,
            counts: [0; ViewTopic::ALL.len()],
        })
    }

    /// Writes the view's messages of one cycle's state `s` (see
    /// [`ViewEncoder::encode`]); the first error is returned after the other messages
    /// of the record were tried.
    pub fn write<W: Write + Seek>(
        &mut self,
        w: &mut Writer<W>,
        s: &FixtureState,
    ) -> Result<(), McapError> {
        let mut result = Ok(());
        let (ids, counts) = (&self.ids, &mut self.counts);
        self.encoder.encode(s, &mut |topic, time_ns, data| {
            let k = ViewTopic::ALL
                .iter()
                .position(|t| *t == topic)
                .expect("every topic is registered");
            let header = MessageHeader {
                channel_id: ids[k],
                sequence: counts[k],
                log_time: time_ns,
                publish_time: time_ns,
            };
            counts[k] = counts[k].wrapping_add(1);
            if let Err(e) = w.write_to_known_channel(&header, data)
                && result.is_ok()
            {
                result = Err(e);
            }
        });
        result
    }
}
