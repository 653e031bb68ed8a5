//! [`LivePublisher`]: the server with the view's channels, fed one state at a time.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use crate::view::ViewError;
use crate::view::cycle::{ViewEncoder, ViewTopic};
use crate::view::scene::SceneView;
use crate::wire::FixtureState;

use super::server::Server;

/// A running Foxglove WebSocket server with the view's channels; [`Self::publish`]
/// turns records into messages for the connected clients. Synchronous: the daemon
/// runs it on the live thread ([`super::LiveView`]); a replay can call it directly
/// at its own pace.
pub struct LivePublisher {
    server: Server,
    encoder: ViewEncoder,
    published: u64,
}

impl LivePublisher {
    /// Starts a server on `addr` (port 0: any free port; [`Self::local_addr`] says
    /// which) with the view's channels ([`ViewTopic::ALL`]) for `view`.
    pub fn start(addr: SocketAddr, view: Arc<SceneView>) -> Result<Self, ViewError> {
        let server = Server::start(addr, Arc::clone(&view))?;
        Ok(Self {
            server,
            encoder: ViewEncoder::new(view, false),
            published: 0,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    /// Clients connected now (past their handshake).
    pub fn client_count(&self) -> usize {
        self.server.client_count()
    }

    /// Records published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Clients served so far (handshakes completed).
    pub fn clients_served(&self) -> u64 {
        self.server.clients_served()
    }

    /// Connections refused so far (no subprotocol we serve, over the client limit,
    /// a failed handshake).
    pub fn clients_refused(&self) -> u64 {
        self.server.clients_refused()
    }

    /// Messages dropped so far because a client's queue was full (summed over the
    /// clients).
    pub fn messages_dropped(&self) -> u64 {
        self.server.messages_dropped()
    }

    /// Queues the view's messages of one cycle's state `s` for the subscribed
    /// clients (see [`ViewEncoder::encode`]; log times are the state's `time_ns`).
    /// Never waits on a client: a full client queue drops its oldest message. A
    /// replay calls it with each recorded state, at its own pace.
    pub fn publish(&mut self, s: &FixtureState) {
        let shared = self.server.shared();
        shared.latest_ns.store(s.time_ns, Ordering::Relaxed);
        let clients = shared.clients();
        self.encoder.encode(s, &mut |topic, time_ns, data| {
            let k = ViewTopic::ALL
                .iter()
                .position(|t| *t == topic)
                .expect("every topic has a channel");
            // One copy of the payload for every client, made when one wants it.
            let mut payload: Option<Arc<[u8]>> = None;
            for c in clients.iter() {
                c.queue.offer(k, time_ns, &mut || {
                    Arc::clone(payload.get_or_insert_with(|| Arc::from(data)))
                });
            }
        });
        self.published += 1;
    }

    /// Stops the server: every client is closed and every thread joined (promptly,
    /// whatever the clients do).
    pub fn stop(mut self) {
        self.server.stop();
    }
}
