//! The live view's Foxglove WebSocket server against an independent client
//! (`tungstenite`'s): subprotocol negotiation, subscribe and unsubscribe, malformed
//! requests, the client limit, and a prompt stop with a stalled client connected.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::header::SEC_WEBSOCKET_PROTOCOL;
use tungstenite::{Message, WebSocket};
use vf_daemon::view::{LivePublisher, MAX_CLIENTS, SceneView};
use vf_daemon::wire::FixtureState;

fn view() -> Arc<SceneView> {
    let scene = vf_core::scene::Scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    ))
    .unwrap();
    Arc::new(SceneView::new(&scene).unwrap())
}

/// A publisher fed with a state every `period` (none: as fast as it goes, as a
/// replay does) on a thread of its own.
struct Feeder {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: JoinHandle<LivePublisher>,
}

impl Feeder {
    fn start() -> Self {
        Self::every(Duration::from_millis(1))
    }

    fn every(period: Duration) -> Self {
        let mut p = LivePublisher::start("127.0.0.1:0".parse().unwrap(), view()).unwrap();
        let addr = p.local_addr();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let started = Arc::new(AtomicBool::new(false));
        let first = Arc::clone(&started);
        let thread = std::thread::spawn(move || {
            let mut s = FixtureState::zeroed();
            let mut k = 0;
            while !flag.load(Ordering::Relaxed) {
                k += 1;
                s.seq = k;
                s.time_ns = 1_000_000 * k;
                p.publish(&s);
                first.store(true, Ordering::Release);
                if !period.is_zero() {
                    std::thread::sleep(period);
                }
            }
            p
        });
        // A record is out before any client connects (on a loaded machine the
        // thread may start late), so that the server has a newest time to stamp with.
        while !started.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(1));
        }
        Self { addr, stop, thread }
    }

    fn finish(self) -> LivePublisher {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

type Ws = WebSocket<TcpStream>;

/// Connects offering `protocols`; the chosen subprotocol or the refusal.
fn connect(addr: SocketAddr, protocols: &str) -> Result<(Ws, Option<String>), tungstenite::Error> {
    let stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut request = format!("ws://{addr}/").into_client_request().unwrap();
    request
        .headers_mut()
        .insert(SEC_WEBSOCKET_PROTOCOL, protocols.parse().unwrap());
    match tungstenite::client(request, stream) {
        Ok((ws, response)) => {
            let chosen = response
                .headers()
                .get(SEC_WEBSOCKET_PROTOCOL)
                .map(|v| v.to_str().unwrap().to_owned());
            Ok((ws, chosen))
        }
        Err(tungstenite::HandshakeError::Failure(e)) => Err(e),
        Err(tungstenite::HandshakeError::Interrupted(_)) => panic!("blocking handshake"),
    }
}

fn text(ws: &mut Ws) -> Value {
    loop {
        match ws.read().unwrap() {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Binary(_) => {}
            _ => {}
        }
    }
}

/// `serverInfo` and `advertise`; the channel ids by topic.
fn handshake(ws: &mut Ws) -> Vec<(String, u64)> {
    let info = text(ws);
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["name"], "vfd");
    assert_eq!(info["capabilities"], serde_json::json!([]));
    assert!(info["sessionId"].as_str().is_some_and(|s| !s.is_empty()));
    assert!(info["metadata"]["version"].is_string());
    let adv = text(ws);
    assert_eq!(adv["op"], "advertise");
    adv["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["topic"].as_str().unwrap().to_owned(),
                c["id"].as_u64().unwrap(),
            )
        })
        .collect()
}

fn channel(channels: &[(String, u64)], topic: &str) -> u64 {
    channels.iter().find(|(t, _)| t == topic).unwrap().1
}

fn send(ws: &mut Ws, v: &str) {
    ws.send(Message::text(v)).unwrap();
}

/// Message-data frames (subscription id, log time) received for `d`; status
/// messages go to `statuses`.
fn frames_for(ws: &mut Ws, d: Duration, statuses: &mut Vec<Value>) -> Vec<(u32, u64)> {
    ws.get_ref()
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let end = Instant::now() + d;
    let mut got = Vec::new();
    while Instant::now() < end {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                assert_eq!(b[0], 1, "message data");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                got.push((sub, time));
            }
            Ok(Message::Text(t)) => statuses.push(serde_json::from_str(t.as_str()).unwrap()),
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => panic!("the connection failed: {e}"),
        }
    }
    got
}

#[test]
fn the_old_and_the_new_subprotocol_names_are_served_and_others_refused() {
    let feeder = Feeder::start();
    let (mut old, chosen) = connect(feeder.addr, "foxglove.websocket.v1").unwrap();
    assert_eq!(chosen.as_deref(), Some("foxglove.websocket.v1"));
    handshake(&mut old);
    let (mut new, chosen) = connect(feeder.addr, "foxglove.sdk.v1").unwrap();
    assert_eq!(chosen.as_deref(), Some("foxglove.sdk.v1"));
    handshake(&mut new);
    // The first of the client's list that is served.
    let (_, chosen) = connect(feeder.addr, "x.v9, foxglove.sdk.v1, foxglove.websocket.v1").unwrap();
    assert_eq!(chosen.as_deref(), Some("foxglove.sdk.v1"));
    match connect(feeder.addr, "foxglove.websocket.v2") {
        Err(tungstenite::Error::Http(r)) => {
            assert_eq!(r.status(), 400);
            let body =
                String::from_utf8_lossy(r.body().as_deref().unwrap_or_default()).into_owned();
            assert!(body.contains("foxglove.websocket.v1"), "{body}");
        }
        other => panic!(
            "an unknown subprotocol is refused: {:?}",
            other.map(|x| x.1)
        ),
    }
    let p = feeder.finish();
    assert_eq!(p.clients_served(), 3);
    assert!(p.clients_refused() >= 1);
    p.stop();
}

#[test]
fn unsubscribe_stops_the_messages_and_the_scene_comes_on_subscribing() {
    let feeder = Feeder::start();
    let (mut ws, _) = connect(feeder.addr, "foxglove.websocket.v1").unwrap();
    let channels = handshake(&mut ws);
    let scalars = channel(&channels, "/vf/scalars");
    let scene = channel(&channels, "/vf/scene");
    send(
        &mut ws,
        &format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{scalars}}},{{"id":8,"channelId":{scene}}}]}}"#
        ),
    );
    let mut statuses = Vec::new();
    let got = frames_for(&mut ws, Duration::from_millis(400), &mut statuses);
    assert!(statuses.is_empty(), "{statuses:?}");
    let scenes: Vec<_> = got.iter().filter(|(s, _)| *s == 8).collect();
    assert_eq!(scenes.len(), 1, "the scene once, on subscribing");
    let data: Vec<_> = got.iter().filter(|(s, _)| *s == 7).collect();
    assert!(data.len() > 100, "{} scalars", data.len());
    assert!(data.windows(2).all(|w| w[0].1 < w[1].1), "in time order");
    // The scene is stamped with the newest record time published then.
    assert!(scenes[0].1 > 0);
    send(&mut ws, r#"{"op":"unsubscribe","subscriptionIds":[7]}"#);
    // What was on its way before the request; then nothing.
    frames_for(&mut ws, Duration::from_millis(200), &mut statuses);
    let after = frames_for(&mut ws, Duration::from_millis(300), &mut statuses);
    assert!(
        after.is_empty(),
        "{} messages after unsubscribing",
        after.len()
    );
    feeder.finish().stop();
}

#[test]
fn malformed_requests_are_answered_and_kill_neither_the_server_nor_other_clients() {
    let feeder = Feeder::start();
    let (mut other, _) = connect(feeder.addr, "foxglove.sdk.v1").unwrap();
    let channels = handshake(&mut other);
    let scalars = channel(&channels, "/vf/scalars");
    let subscribe =
        format!(r#"{{"op":"subscribe","subscriptions":[{{"id":1,"channelId":{scalars}}}]}}"#);
    send(&mut other, &subscribe);
    let (mut bad, _) = connect(feeder.addr, "foxglove.websocket.v1").unwrap();
    handshake(&mut bad);
    for junk in [
        "{not json",
        "[1,2]",
        r#"{"op":"subscribe","subscriptions":"all"}"#,
        r#"{"op":"unsubscribe","subscriptionIds":[-3]}"#,
        r#"{"op":"getParameters","parameterNames":[]}"#,
        r#"{"op":"subscribe","subscriptions":[{"id":2,"channelId":999}]}"#,
    ] {
        send(&mut bad, junk);
    }
    bad.send(Message::binary(vec![2u8, 0, 0, 0, 0])).unwrap();
    let mut statuses = Vec::new();
    let nothing = frames_for(&mut bad, Duration::from_millis(300), &mut statuses);
    assert!(nothing.is_empty());
    assert_eq!(statuses.len(), 6, "{statuses:?}");
    assert!(
        statuses
            .iter()
            .all(|s| s["op"] == "status" && s["level"] == 1)
    );
    // The same connection still works, and so does the other client.
    send(&mut bad, &subscribe);
    assert!(frames_for(&mut bad, Duration::from_millis(300), &mut statuses).len() > 50);
    let got = frames_for(&mut other, Duration::from_millis(300), &mut statuses);
    assert!(got.len() > 50);
    let p = feeder.finish();
    assert_eq!(p.client_count(), 2);
    p.stop();
}

#[test]
fn the_client_limit_refuses_one_more_and_a_place_frees_when_one_leaves() {
    let feeder = Feeder::start();
    let mut clients: Vec<Ws> = (0..MAX_CLIENTS)
        .map(|_| {
            let (mut ws, _) = connect(feeder.addr, "foxglove.websocket.v1").unwrap();
            handshake(&mut ws);
            ws
        })
        .collect();
    match connect(feeder.addr, "foxglove.websocket.v1") {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status(), 503),
        other => panic!("one over the limit is refused: {:?}", other.map(|x| x.1)),
    }
    let mut first = clients.remove(0);
    first.close(None).unwrap();
    // Read until the server's close reply (or the end).
    while first.read().is_ok() {}
    let start = Instant::now();
    let mut again = loop {
        match connect(feeder.addr, "foxglove.websocket.v1") {
            Ok((ws, _)) => break ws,
            Err(_) if start.elapsed() < Duration::from_secs(2) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => panic!("the freed place is not given: {e}"),
        }
    };
    handshake(&mut again);
    let p = feeder.finish();
    assert_eq!(p.client_count(), MAX_CLIENTS);
    p.stop();
}

#[test]
fn stop_is_prompt_with_a_stalled_client_and_one_stuck_in_its_handshake() {
    // Unthrottled, so that the socket buffers fill within the test's second.
    let feeder = Feeder::every(Duration::ZERO);
    // Subscribes to everything and never reads again.
    let (mut stalled, _) = connect(feeder.addr, "foxglove.websocket.v1").unwrap();
    let channels = handshake(&mut stalled);
    let subs: Vec<String> = channels
        .iter()
        .map(|(_, id)| format!(r#"{{"id":{id},"channelId":{id}}}"#))
        .collect();
    send(
        &mut stalled,
        &format!(
            r#"{{"op":"subscribe","subscriptions":[{}]}}"#,
            subs.join(",")
        ),
    );
    // Connected, never says a word.
    let _mute = TcpStream::connect(feeder.addr).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let p = feeder.finish();
    assert!(
        p.messages_dropped() > 0,
        "the stalled client's queue overflowed"
    );
    let start = Instant::now();
    p.stop();
    assert!(
        start.elapsed() < Duration::from_millis(500),
        "stop took {:?}",
        start.elapsed()
    );
}
