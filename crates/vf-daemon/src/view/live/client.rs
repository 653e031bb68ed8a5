//! One client: its bounded queue (filled by the publisher, drained by the client's
//! thread) and the thread itself, which reads the client's requests and writes its
//! messages on one non-blocking socket.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use tungstenite::{Error as WsError, Message, WebSocket};

use super::protocol::{
    ClientOp, MESSAGE_DATA_HEADER, StatusLevel, channel_id, message_data_header,
    parse_client_message, status,
};
use super::server::ServerShared;
use crate::view::cycle::ViewTopic;

/// How long the client's thread waits for a message when it has nothing to do (it
/// reads the socket at least this often).
const CLIENT_POLL: Duration = Duration::from_millis(super::CLIENT_POLL_MS);

/// Messages written before the thread flushes and reads again.
const WRITE_BATCH: usize = 64;

/// Requests read before the thread writes again (a client that floods requests
/// still gets its messages, and only it waits).
const READ_BATCH: usize = 64;

/// Status messages waiting for a client at most (answers to ignored requests; more
/// are dropped).
const CONTROL_BACKLOG: usize = 16;

/// Index of `/vf/scene` in [`ViewTopic::ALL`] (sent on subscription, not queued).
const SCENE_INDEX: usize = 0;

/// One message for a client's subscription.
pub(super) struct Outgoing {
    pub subscription: u32,
    pub time_ns: u64,
    pub payload: Arc<[u8]>,
}

/// What the publisher and the client's thread share of one client.
#[derive(Default)]
pub(super) struct QueueState {
    /// Messages to send, oldest first, at most `capacity`.
    messages: VecDeque<Outgoing>,
    /// Status messages to send before them.
    control: VecDeque<String>,
    /// The client's subscriptions: (subscription id, channel index in
    /// [`ViewTopic::ALL`]); one per channel.
    subscriptions: Vec<(u32, usize)>,
    /// The static scene is due on this subscription.
    scene: Option<u32>,
    /// Messages dropped because the queue was full (oldest first).
    pub dropped: u64,
    /// The client has completed its handshake.
    pub connected: bool,
    /// The client's thread has ended: nothing more is queued.
    pub closed: bool,
}

impl QueueState {
    /// Forgets what was queued and subscribed (the client is gone).
    pub fn clear(&mut self) {
        self.messages.clear();
        self.control.clear();
        self.subscriptions.clear();
        self.scene = None;
    }
}

/// A client's queue (see [`QueueState`]).
pub(super) struct ClientQueue {
    pub peer: SocketAddr,
    capacity: usize,
    state: Mutex<QueueState>,
    wake: Condvar,
}

impl ClientQueue {
    pub fn new(peer: SocketAddr, capacity: usize) -> Self {
        Self {
            peer,
            capacity,
            state: Mutex::new(QueueState::default()),
            wake: Condvar::new(),
        }
    }

    pub fn lock(&self) -> MutexGuard<'_, QueueState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues channel `channel`'s message (`payload` made once, on first need) for
    /// every subscription of the client to it; a full queue drops its oldest.
    pub fn offer(&self, channel: usize, time_ns: u64, payload: &mut dyn FnMut() -> Arc<[u8]>) {
        let mut s = self.lock();
        if s.closed {
            return;
        }
        let mut queued = false;
        for k in 0..s.subscriptions.len() {
            let (subscription, ch) = s.subscriptions[k];
            if ch != channel {
                continue;
            }
            if s.messages.len() >= self.capacity {
                s.messages.pop_front();
                s.dropped += 1;
            }
            s.messages.push_back(Outgoing {
                subscription,
                time_ns,
                payload: payload(),
            });
            queued = true;
        }
        drop(s);
        if queued {
            self.wake.notify_one();
        }
    }

    /// Wakes the client's thread (the server stops).
    pub fn notify(&self) {
        self.wake.notify_one();
    }

    fn control(&self, text: String) {
        let mut s = self.lock();
        if s.control.len() < CONTROL_BACKLOG {
            s.control.push_back(text);
        }
    }

    /// Applies a `subscribe` request; unknown channels are answered with a warning.
    fn subscribe(&self, pairs: &[(u32, u32)]) {
        let mut s = self.lock();
        for &(subscription, channel) in pairs {
            let Some(index) = (0..ViewTopic::ALL.len()).find(|&k| channel_id(k) == channel) else {
                if s.control.len() < CONTROL_BACKLOG {
                    s.control.push_back(status(
                        StatusLevel::Warning,
                        &format!("subscribe: no channel {channel}"),
                    ));
                }
                continue;
            };
            // One subscription per channel and one channel per subscription id.
            s.subscriptions
                .retain(|&(id, ch)| ch != index && id != subscription);
            s.subscriptions.push((subscription, index));
            if index == SCENE_INDEX {
                s.scene = Some(subscription);
            }
        }
    }

    /// Applies an `unsubscribe` request: nothing more is sent on those ids, not
    /// even what was already queued for them.
    fn unsubscribe(&self, ids: &[u32]) {
        let mut s = self.lock();
        s.subscriptions.retain(|(id, _)| !ids.contains(id));
        s.messages.retain(|m| !ids.contains(&m.subscription));
        if s.scene.is_some_and(|id| ids.contains(&id)) {
            s.scene = None;
        }
    }
}

/// What the client's thread sends next.
enum Next {
    Text(String),
    Scene(u32),
    Data(Outgoing),
}

/// Why a client's thread ended.
enum End {
    /// The client closed the connection or its socket failed.
    Gone,
    /// The server stops.
    Stopping,
}

fn would_block(e: &WsError) -> bool {
    matches!(e, WsError::Io(io) if matches!(io.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted))
}

/// The client's thread after the handshake: sends `serverInfo` and `advertise`, then
/// until the client leaves or the server stops reads the client's requests and
/// writes its queue (the socket is non-blocking: a stalled client makes writes
/// wait, never the thread, and its queue drops its oldest meanwhile).
pub(super) fn serve(mut ws: WebSocket<&TcpStream>, queue: &ClientQueue, server: &ServerShared) {
    queue.control(server.server_info.clone());
    queue.control(server.advertise.clone());
    let end = run(&mut ws, queue, server);
    if let End::Stopping = end {
        // A polite close; a client that does not read loses it (the socket is
        // shut down next either way).
        let _ = ws.close(None);
        let _ = ws.flush();
    }
}

fn run(ws: &mut WebSocket<&TcpStream>, queue: &ClientQueue, server: &ServerShared) -> End {
    let mut pending = false;
    let mut warned = false;
    loop {
        if server.stopping.load(Ordering::Acquire) {
            return End::Stopping;
        }
        let mut progressed = false;
        // Requests.
        for _ in 0..READ_BATCH {
            match ws.read() {
                Ok(Message::Text(text)) => {
                    progressed = true;
                    handle_request(queue, text.as_str(), &mut warned);
                }
                Ok(_) => progressed = true,
                Err(e) if would_block(&e) => break,
                Err(_) => return End::Gone,
            }
        }
        // Messages.
        if pending {
            match ws.flush() {
                Ok(()) => pending = false,
                Err(e) if would_block(&e) => {}
                Err(_) => return End::Gone,
            }
        }
        let mut written = 0;
        while !pending && written < WRITE_BATCH {
            let Some(next) = next_message(queue) else {
                break;
            };
            let message = match next {
                Next::Text(t) => Message::text(t),
                Next::Scene(subscription) => {
                    let time = server.latest_ns.load(Ordering::Relaxed);
                    Message::Binary(
                        frame(subscription, time, server.view.static_scene_bytes()).into(),
                    )
                }
                Next::Data(m) => {
                    Message::Binary(frame(m.subscription, m.time_ns, &m.payload).into())
                }
            };
            written += 1;
            match ws.write(message) {
                Ok(()) => {}
                // The frame is in the socket's buffer; the rest goes out with a
                // later flush.
                Err(e) if would_block(&e) => pending = true,
                Err(_) => return End::Gone,
            }
        }
        if written > 0 {
            progressed = true;
            if !pending {
                match ws.flush() {
                    Ok(()) => {}
                    Err(e) if would_block(&e) => pending = true,
                    Err(_) => return End::Gone,
                }
            }
        }
        if !progressed {
            if pending {
                std::thread::sleep(CLIENT_POLL);
            } else {
                let s = queue.lock();
                if s.messages.is_empty() && s.control.is_empty() && s.scene.is_none() {
                    let _ = queue.wake.wait_timeout(s, CLIENT_POLL);
                }
            }
        }
    }
}

fn next_message(queue: &ClientQueue) -> Option<Next> {
    let mut s = queue.lock();
    if let Some(t) = s.control.pop_front() {
        return Some(Next::Text(t));
    }
    if let Some(id) = s.scene.take() {
        return Some(Next::Scene(id));
    }
    s.messages.pop_front().map(Next::Data)
}

fn handle_request(queue: &ClientQueue, text: &str, warned: &mut bool) {
    let complaint = match parse_client_message(text) {
        Ok(ClientOp::Subscribe(pairs)) => {
            queue.subscribe(&pairs);
            return;
        }
        Ok(ClientOp::Unsubscribe(ids)) => {
            queue.unsubscribe(&ids);
            return;
        }
        Ok(ClientOp::Other(op)) => format!("unsupported op \"{op}\" ignored (vfd only publishes)"),
        Err(e) => format!("message ignored: {e}"),
    };
    if !*warned {
        *warned = true;
        eprintln!("vfd: foxglove client {}: {complaint}", queue.peer);
    }
    queue.control(status(StatusLevel::Warning, &complaint));
}

/// A message-data frame.
fn frame(subscription: u32, time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut f = Vec::with_capacity(MESSAGE_DATA_HEADER + payload.len());
    f.extend_from_slice(&message_data_header(subscription, time_ns));
    f.extend_from_slice(payload);
    f
}
