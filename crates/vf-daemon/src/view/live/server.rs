//! The server: the listening socket, the accept thread, the clients it admits (at
//! most [`MAX_CLIENTS`], each with its queue and thread) and their shutdown.

use std::io::{self, ErrorKind};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::http::{HeaderValue, StatusCode, header};
use tungstenite::protocol::WebSocketConfig;

use super::CLIENT_BACKLOG;
use super::client::{ClientQueue, serve};
use super::protocol::{SUBPROTOCOLS, advertise, choose_subprotocol, server_info};
use crate::view::scene::SceneView;

/// Clients served at once; more are refused (HTTP 503).
pub const MAX_CLIENTS: usize = 16;

/// How often the accept thread looks for a connection (and for the stop).
const ACCEPT_POLL: Duration = Duration::from_millis(5);

/// How long a client may take over its handshake.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);

/// How long a refused client may take to read its refusal.
const REFUSAL_TIMEOUT: Duration = Duration::from_millis(500);

/// The kernel's send buffer asked for each client's socket, bytes (Linux doubles
/// it): about a quarter of a second of the view's messages, so that a stalled
/// viewer's backlog waits in its queue, where it is bounded and dropped oldest
/// first, rather than in up to 4 MB of kernel buffer (`tcp_wmem`'s default maximum).
const SEND_BUFFER: usize = 128 * 1024;

/// Largest message a client may send (its requests are small JSON objects).
const MAX_CLIENT_MESSAGE: usize = 1 << 20;

/// The live server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address could not be listened on (taken, not local, ...).
    #[error("Foxglove server: cannot listen on {addr}: {source}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The accept thread could not be started.
    #[error("Foxglove server on {addr}: cannot start its accept thread: {source}")]
    Thread {
        /// The address listened on.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: io::Error,
    },
}

/// What the accept thread, the clients' threads and the publisher share.
pub(super) struct ServerShared {
    pub stopping: AtomicBool,
    /// The newest record time published, ns (the static scene's log time, so that it
    /// sits at the viewer's present rather than at the clock's origin).
    pub latest_ns: AtomicU64,
    pub view: Arc<SceneView>,
    pub server_info: String,
    pub advertise: String,
    clients: Mutex<Vec<ClientEntry>>,
    /// Clients that completed the handshake.
    served: AtomicU64,
    /// Connections refused (subprotocol, client limit, failed handshake).
    refused: AtomicU64,
    /// Messages dropped for clients that have left.
    dropped_gone: AtomicU64,
}

/// One admitted connection.
pub(super) struct ClientEntry {
    pub queue: Arc<ClientQueue>,
    /// A handle on the socket, to shut it down when the server stops.
    stream: TcpStream,
    thread: JoinHandle<()>,
}

impl ServerShared {
    /// The admitted connections (the publisher queues to them).
    pub fn clients(&self) -> MutexGuard<'_, Vec<ClientEntry>> {
        self.clients.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A running server (see the module docs); stopped on [`Self::stop`] or drop.
pub(super) struct Server {
    shared: Arc<ServerShared>,
    addr: SocketAddr,
    accept: Option<JoinHandle<()>>,
}

impl Server {
    /// Listens on `addr` (port 0: any free port) and starts the accept thread.
    pub fn start(addr: SocketAddr, view: Arc<SceneView>) -> Result<Self, LiveError> {
        let listener =
            TcpListener::bind(addr).map_err(|source| LiveError::Listen { addr, source })?;
        let local = listener
            .local_addr()
            .and_then(|a| listener.set_nonblocking(true).map(|()| a))
            .map_err(|source| LiveError::Listen { addr, source })?;
        let since_epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        let session = format!("vfd-{}-{since_epoch}", std::process::id());
        let shared = Arc::new(ServerShared {
            stopping: AtomicBool::new(false),
            latest_ns: AtomicU64::new(0),
            view,
            server_info: server_info(&session),
            advertise: advertise(),
            clients: Mutex::new(Vec::with_capacity(MAX_CLIENTS)),
            served: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            dropped_gone: AtomicU64::new(0),
        });
        let s = Arc::clone(&shared);
        let accept = std::thread::Builder::new()
            .name("vfd-fox-accept".into())
            .spawn(move || accept_main(&listener, &s))
            .map_err(|source| LiveError::Thread {
                addr: local,
                source,
            })?;
        Ok(Self {
            shared,
            addr: local,
            accept: Some(accept),
        })
    }

    pub fn shared(&self) -> &ServerShared {
        &self.shared
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Clients past their handshake and not gone.
    pub fn client_count(&self) -> usize {
        self.shared
            .clients()
            .iter()
            .filter(|c| {
                let s = c.queue.lock();
                s.connected && !s.closed
            })
            .count()
    }

    pub fn clients_served(&self) -> u64 {
        self.shared.served.load(Ordering::Relaxed)
    }

    pub fn clients_refused(&self) -> u64 {
        self.shared.refused.load(Ordering::Relaxed)
    }

    /// Messages dropped for slow clients (those connected and those gone).
    pub fn messages_dropped(&self) -> u64 {
        let live: u64 = self
            .shared
            .clients()
            .iter()
            .map(|c| {
                let s = c.queue.lock();
                if s.closed { 0 } else { s.dropped }
            })
            .sum();
        live + self.shared.dropped_gone.load(Ordering::Relaxed)
    }

    /// Stops accepting, closes every client and joins every thread. Prompt whatever
    /// the clients do: the clients' sockets are non-blocking after the handshake,
    /// and those still in it are shut down.
    pub fn stop(&mut self) {
        self.shared.stopping.store(true, Ordering::Release);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
        let entries = std::mem::take(&mut *self.shared.clients());
        for c in &entries {
            if !c.queue.lock().connected {
                let _ = c.stream.shutdown(Shutdown::Both);
            }
            c.queue.notify();
        }
        for c in entries {
            let _ = c.thread.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop();
    }
}

fn accept_main(listener: &TcpListener, shared: &Arc<ServerShared>) {
    while !shared.stopping.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, peer)) => admit(stream, peer, shared),
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                prune(shared);
                std::thread::sleep(ACCEPT_POLL);
            }
            // A connection that failed before it was accepted, or out of file
            // descriptors: try again later.
            Err(_) => std::thread::sleep(ACCEPT_POLL),
        }
    }
}

/// Joins the threads of the clients that have left.
fn prune(shared: &ServerShared) {
    let gone: Vec<ClientEntry> = {
        let mut clients = shared.clients();
        let (gone, kept) = std::mem::take(&mut *clients)
            .into_iter()
            .partition(|c| c.thread.is_finished());
        *clients = kept;
        gone
    };
    for c in gone {
        let _ = c.thread.join();
    }
}

fn admit(stream: TcpStream, peer: SocketAddr, shared: &Arc<ServerShared>) {
    // Accepted sockets do not inherit the listener's non-blocking mode on Linux, but
    // say so for every platform.
    if stream.set_nonblocking(false).is_err() {
        return;
    }
    let _ = stream.set_nodelay(true);
    set_send_buffer(&stream, SEND_BUFFER);
    prune(shared);
    let mut clients = shared.clients();
    if clients.len() >= MAX_CLIENTS {
        drop(clients);
        shared.refused.fetch_add(1, Ordering::Relaxed);
        refuse(stream);
        return;
    }
    let Ok(handle) = stream.try_clone() else {
        return;
    };
    let queue = Arc::new(ClientQueue::new(peer, CLIENT_BACKLOG));
    let (q, s) = (Arc::clone(&queue), Arc::clone(shared));
    let Ok(thread) = std::thread::Builder::new()
        .name("vfd-fox-client".into())
        .spawn(move || client_main(stream, &q, &s))
    else {
        return;
    };
    clients.push(ClientEntry {
        queue,
        stream: handle,
        thread,
    });
}

/// Sets the socket's `SO_SNDBUF` (best effort: the kernel's default stays on failure).
fn set_send_buffer(stream: &TcpStream, bytes: usize) {
    use std::os::fd::AsRawFd;
    let value = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    // SAFETY: the descriptor is the open socket `stream` owns, and the option value
    // points at a live c_int of the length given.
    #[allow(unsafe_code)]
    let _ = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&raw const value).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

fn error_response(status: StatusCode, message: String) -> ErrorResponse {
    let mut r = ErrorResponse::new(Some(message));
    *r.status_mut() = status;
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; charset=utf-8"),
    );
    r
}

/// Answers a connection over the client limit with HTTP 503.
fn refuse(stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(REFUSAL_TIMEOUT));
    let _ = stream.set_write_timeout(Some(REFUSAL_TIMEOUT));
    let _ = tungstenite::accept_hdr(stream, |_: &Request, _: Response| {
        Err(error_response(
            StatusCode::SERVICE_UNAVAILABLE,
            format!("vfd: {MAX_CLIENTS} Foxglove viewers are connected, the most it serves\n"),
        ))
    });
}

/// The handshake (subprotocol negotiation), then the client's loop ([`serve`]).
fn client_main(stream: TcpStream, queue: &ClientQueue, shared: &ServerShared) {
    let timeouts = |t| {
        stream
            .set_read_timeout(t)
            .and_then(|()| stream.set_write_timeout(t))
    };
    if timeouts(Some(HANDSHAKE_TIMEOUT)).is_ok() {
        let choose = |request: &Request, mut response: Response| {
            let offered = request
                .headers()
                .get_all(header::SEC_WEBSOCKET_PROTOCOL)
                .iter()
                .filter_map(|v| v.to_str().ok());
            match choose_subprotocol(offered) {
                Some(p) => {
                    response
                        .headers_mut()
                        .insert(header::SEC_WEBSOCKET_PROTOCOL, HeaderValue::from_static(p));
                    Ok(response)
                }
                None => Err(error_response(
                    StatusCode::BAD_REQUEST,
                    format!(
                        "vfd serves the Foxglove WebSocket protocol: offer the subprotocol {}\n",
                        SUBPROTOCOLS.join(" or ")
                    ),
                )),
            }
        };
        let config = WebSocketConfig::default()
            .max_message_size(Some(MAX_CLIENT_MESSAGE))
            .max_frame_size(Some(MAX_CLIENT_MESSAGE));
        let handshake = tungstenite::accept_hdr_with_config(&stream, choose, Some(config));
        match handshake {
            Ok(ws) if timeouts(None).is_ok() && stream.set_nonblocking(true).is_ok() => {
                queue.lock().connected = true;
                shared.served.fetch_add(1, Ordering::Relaxed);
                serve(ws, queue, shared);
            }
            Ok(_) => {}
            Err(_) => {
                shared.refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    let _ = stream.shutdown(Shutdown::Both);
    let mut s = queue.lock();
    s.closed = true;
    s.clear();
    shared.dropped_gone.fetch_add(s.dropped, Ordering::Relaxed);
}
