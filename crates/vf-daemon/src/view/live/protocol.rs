//! The Foxglove WebSocket protocol's messages as this server speaks them: the
//! subprotocol negotiation, the JSON messages (`serverInfo`, `advertise`, `status`
//! out; `subscribe`, `unsubscribe` in) and the binary message-data frame.

use data_encoding::BASE64;
use serde_json::{Value, json};

use super::super::cycle::ViewTopic;

/// The subprotocols served, in our order of preference: `foxglove.websocket.v1` (the
/// protocol's name in its specification, the one older Foxglove Studio versions and
/// Lichtblick offer) and `foxglove.sdk.v1` (the name current Foxglove offers; the
/// same messages).
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];

/// Opcode of a binary message-data frame (server to client).
pub const MESSAGE_DATA: u8 = 0x01;

/// Bytes before a message-data frame's payload: opcode, subscription id (u32 LE), log
/// time (u64 LE, ns).
pub const MESSAGE_DATA_HEADER: usize = 13;

/// The subprotocol for a client that offers `offered` (the values of its
/// `Sec-WebSocket-Protocol` headers, each a comma-separated list): the first one in
/// the client's order that we serve, or `None`.
pub fn choose_subprotocol<'a>(offered: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    offered
        .into_iter()
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .find_map(|p| SUBPROTOCOLS.iter().copied().find(|s| *s == p))
}

/// The header of a message-data frame for subscription `subscription` at log time
/// `time_ns`.
pub fn message_data_header(subscription: u32, time_ns: u64) -> [u8; MESSAGE_DATA_HEADER] {
    let mut h = [0; MESSAGE_DATA_HEADER];
    h[0] = MESSAGE_DATA;
    h[1..5].copy_from_slice(&subscription.to_le_bytes());
    h[5..13].copy_from_slice(&time_ns.to_le_bytes());
    h
}

/// The `serverInfo` message: name `vfd`, no capabilities (the viewer only
/// subscribes), the daemon's version in the metadata, and `session_id`, which changes
/// with every server start (so that a viewer that reconnects to a new run drops what
/// it cached).
pub fn server_info(session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": "vfd",
        "capabilities": [],
        // Encodings a client may publish in: none, clients do not publish here.
        "supportedEncodings": [],
        "metadata": { "version": env!("CARGO_PKG_VERSION") },
        "sessionId": session_id,
    })
    .to_string()
}

/// The id a channel is advertised under: its index in [`ViewTopic::ALL`] plus one.
pub fn channel_id(index: usize) -> u32 {
    index as u32 + 1
}

/// The `advertise` message with every channel of the view ([`ViewTopic::ALL`], ids
/// from [`channel_id`]): protobuf schemas as the base64 of their FileDescriptorSet,
/// JSON Schemas as their text.
pub fn advertise() -> String {
    let channels: Vec<Value> = ViewTopic::ALL
        .iter()
        .enumerate()
        .map(|(k, topic)| {
            let schema = topic.schema();
            let data = if schema.encoding == "protobuf" {
                BASE64.encode(&schema.data)
            } else {
                String::from_utf8_lossy(&schema.data).into_owned()
            };
            json!({
                "id": channel_id(k),
                "topic": topic.topic(),
                "encoding": topic.message_encoding(),
                "schemaName": schema.name,
                "schema": data,
                "schemaEncoding": schema.encoding,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// Level of a `status` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatusLevel {
    /// Information.
    Info = 0,
    /// A warning (what the client sent was ignored).
    Warning = 1,
    /// An error.
    Error = 2,
}

/// A `status` message.
pub fn status(level: StatusLevel, message: &str) -> String {
    json!({ "op": "status", "level": level as u8, "message": message }).to_string()
}

/// What a client asked for in a text message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClientOp {
    /// `subscribe`: (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u32)>),
    /// `unsubscribe`: subscription ids.
    Unsubscribe(Vec<u32>),
    /// Any other op (this server has no capabilities: it ignores them).
    Other(String),
}

/// A client's text message that is not a message of the protocol.
#[derive(Debug, thiserror::Error)]
pub enum ClientMessageError {
    /// Not JSON.
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// JSON, but not an object with a string `op`.
    #[error("not a JSON object with a string \"op\"")]
    NoOp,
    /// A field of a known op is missing or of the wrong type.
    #[error("{op}: {what}")]
    Field {
        /// The op.
        op: &'static str,
        /// What is wrong.
        what: &'static str,
    },
}

/// Parses a client's text message.
pub fn parse_client_message(text: &str) -> Result<ClientOp, ClientMessageError> {
    let v: Value = serde_json::from_str(text)?;
    let op = v
        .get("op")
        .and_then(Value::as_str)
        .ok_or(ClientMessageError::NoOp)?;
    let u32_of = |v: &Value| v.as_u64().and_then(|x| u32::try_from(x).ok());
    match op {
        "subscribe" => {
            let err = |what| ClientMessageError::Field {
                op: "subscribe",
                what,
            };
            let list = v
                .get("subscriptions")
                .and_then(Value::as_array)
                .ok_or(err("no \"subscriptions\" array"))?;
            list.iter()
                .map(|s| {
                    let id = s.get("id").and_then(u32_of);
                    let channel = s.get("channelId").and_then(u32_of);
                    id.zip(channel)
                        .ok_or(err("a subscription without a u32 \"id\" and \"channelId\""))
                })
                .collect::<Result<_, _>>()
                .map(ClientOp::Subscribe)
        }
        "unsubscribe" => {
            let err = |what| ClientMessageError::Field {
                op: "unsubscribe",
                what,
            };
            let list = v
                .get("subscriptionIds")
                .and_then(Value::as_array)
                .ok_or(err("no \"subscriptionIds\" array"))?;
            list.iter()
                .map(|s| u32_of(s).ok_or(err("a subscription id that is not a u32")))
                .collect::<Result<_, _>>()
                .map(ClientOp::Unsubscribe)
        }
        other => Ok(ClientOp::Other(other.to_owned())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_offered_subprotocol_we_serve_is_chosen() {
        assert_eq!(
            choose_subprotocol(["foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(
            choose_subprotocol(["x.v2, foxglove.sdk.v1", "foxglove.websocket.v1"]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(choose_subprotocol(["chat", "foxglove.websocket.v2"]), None);
        assert_eq!(choose_subprotocol([]), None);
    }

    #[test]
    fn client_messages_parse_and_junk_is_an_error() {
        assert_eq!(
            parse_client_message(
                r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2},{"id":8,"channelId":1}]}"#
            )
            .unwrap(),
            ClientOp::Subscribe(vec![(7, 2), (8, 1)])
        );
        assert_eq!(
            parse_client_message(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#).unwrap(),
            ClientOp::Unsubscribe(vec![7])
        );
        assert_eq!(
            parse_client_message(r#"{"op":"getParameters","parameterNames":[]}"#).unwrap(),
            ClientOp::Other("getParameters".into())
        );
        for junk in [
            "{",
            "[]",
            r#"{"op":3}"#,
            r#"{"op":"subscribe"}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#,
            r#"{"op":"unsubscribe","subscriptionIds":["a"]}"#,
        ] {
            assert!(parse_client_message(junk).is_err(), "{junk}");
        }
    }

    #[test]
    fn message_data_frames_carry_the_subscription_and_the_time() {
        let h = message_data_header(0x0403_0201, 0x0c0b_0a09_0807_0605);
        assert_eq!(h, [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
    }

    #[test]
    fn advertise_lists_every_channel_with_its_schema() {
        let v: Value = serde_json::from_str(&advertise()).unwrap();
        let channels = v["channels"].as_array().unwrap();
        assert_eq!(channels.len(), ViewTopic::ALL.len());
        for (k, c) in channels.iter().enumerate() {
            let topic = ViewTopic::ALL[k];
            assert_eq!(c["id"], channel_id(k));
            assert_eq!(c["topic"], topic.topic());
            let schema = topic.schema();
            let data = c["schema"].as_str().unwrap();
            let bytes = if c["schemaEncoding"] == "protobuf" {
                BASE64.decode(data.as_bytes()).unwrap()
            } else {
                data.as_bytes().to_vec()
            };
            assert_eq!(bytes, schema.data.as_ref());
        }
    }
}
