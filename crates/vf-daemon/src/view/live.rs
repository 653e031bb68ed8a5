//! The live view: a `foxglove.websocket.v1` server ([`LivePublisher`]) and the thread
//! that feeds it from the IO thread's copies of the records ([`LiveView`]).
//!
//! The server is the `foxglove` crate's: its tokio runtime (threads of its own) accepts
//! clients and sends to each from a bounded queue of [`CLIENT_BACKLOG`] messages;
//! logging a message only enqueues it (a full queue drops its oldest message), so a
//! slow or stalled viewer loses messages and never blocks the logging thread, and a
//! client whose control queue fills is disconnected.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, WebSocketServer, WebSocketServerHandle,
};

use crate::daemon::Published;
use crate::rt::{Consumer, Producer, spsc_ring};
use crate::wire::FixtureState;

use super::ViewError;
use super::cycle::{ViewEncoder, ViewTopic};
use super::scene::SceneView;

/// The address `--foxglove` serves on when given without one (Foxglove's default).
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

/// Records the ring between the IO thread and the live thread holds (about 1 s at
/// 1 kHz; about 10 KB each).
pub const LIVE_RING: usize = 1024;

/// Messages each client's queue holds before its oldest are dropped (about 1 s of
/// the view's channels at 1 kHz).
pub const CLIENT_BACKLOG: usize = 1200;

/// How long the live thread sleeps when its ring is empty.
const LIVE_POLL: Duration = Duration::from_millis(2);

/// Sends the static scene to each client that subscribes to `/vf/scene`.
struct SceneOnSubscribe {
    channel: Arc<RawChannel>,
    view: Arc<SceneView>,
    /// The newest record time published, ns (the static scene's log time, so that it
    /// sits at the viewer's present rather than at the clock's origin).
    latest_ns: Arc<AtomicU64>,
}

impl ServerListener for SceneOnSubscribe {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.id() == self.channel.id() {
            let time = self.latest_ns.load(Ordering::Relaxed);
            self.channel.log_with_meta_to_sink(
                self.view.static_scene_bytes(),
                PartialMetadata {
                    log_time: Some(time),
                },
                client.sink_id(),
            );
        }
    }
}

/// A running Foxglove WebSocket server with the view's channels; [`Self::publish`]
/// turns records into messages for the connected clients. Synchronous: the daemon
/// runs it on the live thread ([`LiveView`]); a replay can call it directly at its
/// own pace.
pub struct LivePublisher {
    server: Option<WebSocketServerHandle>,
    addr: SocketAddr,
    /// Kept so that the channels stay registered while the publisher lives.
    _context: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    encoder: ViewEncoder,
    latest_ns: Arc<AtomicU64>,
    published: u64,
}

impl LivePublisher {
    /// Starts a server on `addr` (port 0: any free port; [`Self::local_addr`] says
    /// which) with the view's channels ([`ViewTopic::ALL`]) for `view`.
    pub fn start(addr: SocketAddr, view: Arc<SceneView>) -> Result<Self, ViewError> {
        let err = |message: String| ViewError::Server { addr, message };
        let context = Context::new();
        let mut channels = Vec::with_capacity(ViewTopic::ALL.len());
        for topic in ViewTopic::ALL {
            let channel = ChannelBuilder::new(topic.topic())
                .context(&context)
                .schema(topic.schema())
                .message_encoding(topic.message_encoding())
                .build_raw()
                .map_err(|e| err(e.to_string()))?;
            channels.push(channel);
        }
        let latest_ns = Arc::new(AtomicU64::new(0));
        let listener = SceneOnSubscribe {
            channel: Arc::clone(&channels[0]),
            view: Arc::clone(&view),
            latest_ns: Arc::clone(&latest_ns),
        };
        let server = WebSocketServer::new()
            .name("vfd")
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(Arc::new(listener))
            .start_blocking()
            .map_err(|e| err(e.to_string()))?;
        let local = SocketAddr::new(addr.ip(), server.port());
        Ok(Self {
            server: Some(server),
            addr: local,
            _context: context,
            channels,
            encoder: ViewEncoder::new(view, false),
            latest_ns,
            published: 0,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Records published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Logs the view's messages of one cycle's state `s` to the subscribed clients
    /// (see [`ViewEncoder::encode`]; log times are the state's `time_ns`). Never waits
    /// on a client. A replay calls it with each recorded state, at its own pace.
    pub fn publish(&mut self, s: &FixtureState) {
        self.latest_ns.store(s.time_ns, Ordering::Relaxed);
        let channels = &self.channels;
        self.encoder.encode(s, &mut |topic, time_ns, data| {
            let k = ViewTopic::ALL
                .iter()
                .position(|t| *t == topic)
                .expect("every topic has a channel");
            channels[k].log_with_meta(
                data,
                PartialMetadata {
                    log_time: Some(time_ns),
                },
            );
        });
        self.published += 1;
    }

    /// Stops the server (clients are disconnected; its tasks end in the background).
    pub fn stop(mut self) {
        if let Some(s) = self.server.take() {
            s.stop().detach_all();
        }
    }
}

impl Drop for LivePublisher {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            s.stop().detach_all();
        }
    }
}

/// What the live view did.
#[derive(Clone, Debug, Default)]
pub struct LiveSummary {
    /// The address it served on.
    pub addr: Option<SocketAddr>,
    /// Records turned into messages.
    pub published: u64,
    /// Records the IO thread could not hand over (the live ring was full).
    pub dropped: u64,
}

/// The live view's thread: takes the records the IO thread pushes into its ring and
/// publishes them ([`LivePublisher`]) until stopped.
pub struct LiveView {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<LiveSummary>>,
}

impl LiveView {
    /// Starts the server on `addr` for `view` and the live thread; returns it and the
    /// producer end the IO thread pushes records into (never waiting: a full ring
    /// drops the record, counted in [`LiveSummary::dropped`]).
    pub fn start(
        addr: SocketAddr,
        view: Arc<SceneView>,
    ) -> Result<(Self, Producer<Published>), ViewError> {
        let publisher = LivePublisher::start(addr, view)?;
        let local = publisher.local_addr();
        let (producer, consumer) =
            spsc_ring::<Published>(LIVE_RING).map_err(|e| ViewError::Thread(e.to_string()))?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("vfd-live".into())
            .spawn(move || live_main(publisher, consumer, &flag))
            .map_err(|e| ViewError::Thread(e.to_string()))?;
        Ok((
            Self {
                addr: local,
                stop,
                thread: Some(thread),
            },
            producer,
        ))
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Publishes what is left in the ring, stops the server and returns what was
    /// done. Call it after the IO thread has stopped pushing.
    pub fn finish(mut self) -> LiveSummary {
        self.stop.store(true, Ordering::Release);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn live_main(
    mut publisher: LivePublisher,
    mut records: Consumer<Published>,
    stop: &AtomicBool,
) -> LiveSummary {
    loop {
        let stopping = stop.load(Ordering::Acquire);
        let mut any = false;
        while records.pop_with(|r| publisher.publish(&r.state)).is_some() {
            any = true;
        }
        if stopping {
            break;
        }
        if !any {
            std::thread::sleep(LIVE_POLL);
        }
    }
    let summary = LiveSummary {
        addr: Some(publisher.local_addr()),
        published: publisher.published(),
        dropped: records.dropped(),
    };
    publisher.stop();
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_publisher_on_port_zero_gets_a_port_and_publishes_without_clients() {
        let scene = vf_core::scene::Scene::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        ))
        .unwrap();
        let view = Arc::new(SceneView::new(&scene).unwrap());
        let mut p = LivePublisher::start("127.0.0.1:0".parse().unwrap(), view).unwrap();
        assert_ne!(p.local_addr().port(), 0);
        assert_eq!(p.client_count(), 0);
        let mut s = FixtureState::zeroed();
        for k in 0..100 {
            s.seq = k;
            s.time_ns = 1_000_000 * k;
            p.publish(&s);
        }
        assert_eq!(p.published(), 100);
        p.stop();
    }
}
