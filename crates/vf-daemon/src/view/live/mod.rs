//! The live view: our own server of the Foxglove WebSocket protocol
//! ([`LivePublisher`]) and the thread that feeds it from the IO thread's copies of
//! the records ([`LiveView`]).
//!
//! * [`protocol`]: the messages (subprotocol negotiation, `serverInfo`, `advertise`,
//!   `status`, the client's `subscribe` / `unsubscribe`, the binary message-data
//!   frame).
//! * `server`: the listening socket and the accept thread; at most [`MAX_CLIENTS`]
//!   clients, each with its queue and thread.
//! * `client`: one client's bounded queue and its thread.
//! * `publisher`: [`LivePublisher`], the view's encoder in front of the server.
//!
//! ```text
//! LivePublisher::publish ─► ViewEncoder ─► per subscribed client: queue (CLIENT_BACKLOG,
//!   (live thread or a replay)              a full queue drops its oldest) ─► client thread
//!                                          ◄─ subscribe / unsubscribe ─────  (one socket)
//! accept thread: handshake on the client's thread, subprotocol
//!   foxglove.websocket.v1 or foxglove.sdk.v1, over MAX_CLIENTS: HTTP 503
//! ```
//!
//! # Protocol
//!
//! The subprotocols served are [`SUBPROTOCOLS`]: `foxglove.websocket.v1` (the
//! protocol's name in its specification; what older Foxglove Studio versions and
//! Lichtblick offer) and `foxglove.sdk.v1` (what current Foxglove offers; the same
//! messages). The first one in the client's list that we serve is chosen; a client
//! that offers neither gets HTTP 400 naming them. On connecting a client gets
//! `serverInfo` (name `vfd`, no capabilities, the version in the metadata, a session
//! id per server start) and one `advertise` with every channel (ids 1.. in
//! [`ViewTopic::ALL`](crate::view::ViewTopic::ALL) order). It may then `subscribe`
//! and `unsubscribe`; other ops and malformed messages are answered with a
//! warning `status` and otherwise ignored. Subscribing to `/vf/scene` sends the
//! static scene once, stamped with the newest published record time.
//!
//! # Decisions
//!
//! * **Our own server, sync `tungstenite` on std threads.** The `foxglove` crate's
//!   server negotiates only `foxglove.sdk.v1` (refusing viewers that offer only
//!   `foxglove.websocket.v1`) and brings a tokio runtime and about 60 crates; the
//!   protocol the view needs (advertise, subscribe, message data) is small.
//! * **One thread per client, non-blocking socket.** A `tungstenite` WebSocket is one
//!   state machine for both directions (reading a ping queues a pong; a close is
//!   answered on the write side), so a reader and a writer thread would share it
//!   under a lock or split one socket into two unsynchronised writers. One thread
//!   that reads whatever arrived, writes from the queue and waits on the queue's
//!   condition variable (at most [`CLIENT_POLL_MS`] ms, then reads again) keeps one
//!   owner; the socket is non-blocking after the handshake, so a stalled viewer makes
//!   the frame wait in the socket's buffer (no further frame is taken from the queue
//!   until it is out), never the thread, and the stop is seen within a poll.
//! * **Bounded queues, oldest dropped.** [`LivePublisher::publish`] only enqueues:
//!   per client at most [`CLIENT_BACKLOG`] messages (about a second), the oldest
//!   dropped when full and counted per client ([`LiveSummary::messages_dropped`]).
//!   The payload is shared between clients (one copy per message). Each client's
//!   kernel send buffer is asked to be small (128 KiB, about a quarter of a second),
//!   so that a stalled viewer's backlog builds up in its queue, where it is bounded
//!   and dropped oldest first, rather than in megabytes of kernel buffer. The static
//!   scene is not queued: a subscription marks it due and the client's thread sends
//!   it before the queued messages (so that a slow viewer cannot lose it).
//! * **A bound on clients.** [`MAX_CLIENTS`] at once (a viewer, a recorder, a
//!   colleague's viewer fit; each costs a thread and up to a second of messages);
//!   more are refused with HTTP 503 by the accept thread.
//! * **The stop is prompt.** The accept socket is polled (non-blocking, every few
//!   ms); clients past the handshake notice the stop within a poll and send a close
//!   frame without waiting; sockets still in their handshake are shut down.

mod client;
pub mod protocol;
mod publisher;
mod server;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::daemon::Published;
use crate::rt::{Consumer, Producer, spsc_ring};

use super::ViewError;
use super::scene::SceneView;

pub use protocol::SUBPROTOCOLS;
pub use publisher::LivePublisher;
pub use server::{LiveError, MAX_CLIENTS};

/// How long a client's thread waits on its queue before it reads its socket again,
/// ms.
pub const CLIENT_POLL_MS: u64 = 5;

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

/// What the live view did.
#[derive(Clone, Debug, Default)]
pub struct LiveSummary {
    /// The address it served on.
    pub addr: Option<SocketAddr>,
    /// Records turned into messages.
    pub published: u64,
    /// Records the IO thread could not hand over (the live ring was full).
    pub dropped: u64,
    /// Clients served (handshakes completed).
    pub clients_served: u64,
    /// Connections refused (no subprotocol we serve, over [`MAX_CLIENTS`], a failed
    /// handshake).
    pub clients_refused: u64,
    /// Messages dropped for slow clients (their queues were full), over all clients.
    pub messages_dropped: u64,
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
        clients_served: publisher.clients_served(),
        clients_refused: publisher.clients_refused(),
        messages_dropped: publisher.messages_dropped(),
    };
    publisher.stop();
    summary
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::FixtureState;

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
