//! The result server: TCP or Unix-socket clients (several at once) receive every segmented
//! frame.
//!
//! Threads and hand-offs, chosen so that no client can stall the pipeline:
//! - the pipeline's output stage calls [`Publisher::publish`], which encodes into a recycled
//!   buffer and does one non-blocking `try_send` to the fan-out thread: no lock, no wait, and
//!   no allocation once the buffer ring has grown to the number of messages in flight;
//! - the fan-out thread owns the client list and `try_send`s each message into each client's
//!   small queue; a full queue drops that message for that client alone (it sees a gap in
//!   sequence numbers);
//! - one writer thread per client does the blocking socket writes, with a write timeout so a
//!   stuck peer is disconnected instead of holding a thread forever;
//! - one reader thread per client parses what the client sends (subscribe options, pings); a
//!   client that sends anything else is disconnected with a log line.

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

use super::protocol::{
    CLIENT_MAGIC, MAX_CLIENT_BODY, Message, ResultHeader, SUB_CONFIDENCE, decode_message, encode_hello,
    encode_result, message_len,
};

/// Where the server listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    Tcp(SocketAddr),
    Unix(PathBuf),
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::Tcp(a) => write!(f, "tcp://{a}"),
            Endpoint::Unix(p) => write!(f, "unix://{}", p.display()),
        }
    }
}

impl std::str::FromStr for Endpoint {
    type Err = String;

    /// `tcp://HOST:PORT`, `HOST:PORT`, `unix:///PATH` or an absolute path.
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(path) = s.strip_prefix("unix://") {
            return Ok(Endpoint::Unix(PathBuf::from(path)));
        }
        if s.starts_with('/') {
            return Ok(Endpoint::Unix(PathBuf::from(s)));
        }
        let addr = s.strip_prefix("tcp://").unwrap_or(s);
        use std::net::ToSocketAddrs;
        addr.to_socket_addrs()
            .map_err(|e| format!("{s:?} is not HOST:PORT, tcp://HOST:PORT or unix:///PATH: {e}"))?
            .next()
            .map(Endpoint::Tcp)
            .ok_or_else(|| format!("{s:?} resolves to no address"))
    }
}

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub endpoint: Endpoint,
    /// Messages queued per client before that client starts losing frames. Small on purpose:
    /// a controller wants the newest mask, not a backlog.
    pub client_queue: usize,
    /// Clients beyond this are refused at accept.
    pub max_clients: usize,
    /// A client whose socket accepts nothing for this long is disconnected.
    pub write_timeout: Duration,
}

impl ServerConfig {
    /// Loopback TCP on `port` with the defaults.
    pub fn loopback(port: u16) -> Self {
        ServerConfig {
            endpoint: Endpoint::Tcp(SocketAddr::from(([127, 0, 0, 1], port))),
            client_queue: 4,
            max_clients: 8,
            write_timeout: Duration::from_secs(2),
        }
    }
}

/// Counters the health line reports.
#[derive(Debug, Default)]
pub struct ServerStats {
    pub clients: AtomicUsize,
    pub accepted: AtomicU64,
    pub disconnected: AtomicU64,
    /// Clients handed to the fan-out thread: from then on they get every message.
    /// Messages not delivered to some client because its queue was full.
    pub client_drops: AtomicU64,
    /// Messages the fan-out thread could not take (it is behind): dropped for everyone.
    pub fanout_drops: AtomicU64,
    /// Clients disconnected for sending something that is not a client message.
    pub protocol_errors: AtomicU64,
    /// Connections refused because `max_clients` were connected.
    pub refused: AtomicU64,
}

enum Conn {
    Tcp(TcpStream),
    Unix(UnixStream),
}

impl Conn {
    fn try_clone(&self) -> io::Result<Conn> {
        Ok(match self {
            Conn::Tcp(s) => Conn::Tcp(s.try_clone()?),
            Conn::Unix(s) => Conn::Unix(s.try_clone()?),
        })
    }
    fn shutdown(&self) {
        // Either side may already be gone; there is nothing to do about a failure here.
        let _ = match self {
            Conn::Tcp(s) => s.shutdown(Shutdown::Both),
            Conn::Unix(s) => s.shutdown(Shutdown::Both),
        };
    }
    fn set_write_timeout(&self, d: Duration) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.set_write_timeout(Some(d)),
            Conn::Unix(s) => s.set_write_timeout(Some(d)),
        }
    }
}

impl Read for Conn {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.read(buf),
            Conn::Unix(s) => s.read(buf),
        }
    }
}

impl Write for Conn {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.write(buf),
            Conn::Unix(s) => s.write(buf),
        }
    }
    fn flush(&mut self) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.flush(),
            Conn::Unix(s) => s.flush(),
        }
    }
}

type Msg = Arc<Vec<u8>>;

struct Client {
    id: u64,
    tx: Sender<Msg>,
    wants_confidence: Arc<AtomicBool>,
}

/// A running server. Dropping it (or [`Server::shutdown`]) stops every thread.
pub struct Server {
    local: Endpoint,
    /// Device and inode of the Unix socket file this server bound.
    own_socket: Option<(u64, u64)>,
    stop: Arc<AtomicBool>,
    stats: Arc<ServerStats>,
    confidence_subscribers: Arc<AtomicUsize>,
    publish_tx: Option<Sender<(Msg, Option<Msg>)>>,
    threads: Vec<JoinHandle<()>>,
}

impl Server {
    /// What `start` would do to the endpoint, without serving: binds the TCP address and lets
    /// it go, or for a Unix socket checks that no live server answers on it, that its folder
    /// exists, and (when nothing is there yet) binds and removes it. `run --check-config` calls
    /// this so that a port in use or a missing folder fails before systemd starts the daemon.
    pub fn check(endpoint: &Endpoint) -> io::Result<()> {
        match endpoint {
            Endpoint::Tcp(addr) => TcpListener::bind(addr).map(drop),
            Endpoint::Unix(path) => {
                let folder = match path.parent() {
                    Some(f) if !f.as_os_str().is_empty() => f,
                    _ => Path::new("."),
                };
                if !folder.is_dir() {
                    return Err(io::Error::new(
                        io::ErrorKind::NotFound,
                        format!("the socket's folder {} does not exist", folder.display()),
                    ));
                }
                match unix_path_state(path)? {
                    UnixPathState::Absent => {
                        UnixListener::bind(path)?;
                        std::fs::remove_file(path)
                    }
                    // `start` removes it; binding needs the folder writable, as removing does.
                    UnixPathState::StaleSocket => Ok(()),
                }
            }
        }
    }

    /// Binds and starts accepting. `width`/`height` go into each client's hello.
    pub fn start(config: &ServerConfig, width: u32, height: u32) -> io::Result<Server> {
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(ServerStats::default());
        let confidence_subscribers = Arc::new(AtomicUsize::new(0));
        let (listener, local) = match &config.endpoint {
            Endpoint::Tcp(addr) => {
                let l = TcpListener::bind(addr)?;
                let local = Endpoint::Tcp(l.local_addr()?);
                l.set_nonblocking(true)?;
                (Listener::Tcp(l), local)
            }
            Endpoint::Unix(path) => {
                // A socket file left by a previous run would make bind fail; remove only a socket,
                // and only one nobody answers on: a live one belongs to another running brickseg
                // (whose clients would silently lose it).
                if unix_path_state(path)? == UnixPathState::StaleSocket {
                    std::fs::remove_file(path)?;
                }
                let l = bind_listening(path)?;
                l.set_nonblocking(true)?;
                (Listener::Unix(l), Endpoint::Unix(path.clone()))
            }
        };
        // The socket file this server made, to unlink on exit only if it is still ours.
        let own_socket = match &local {
            Endpoint::Unix(path) => {
                use std::os::unix::fs::MetadataExt;
                std::fs::symlink_metadata(path).ok().map(|m| (m.dev(), m.ino()))
            }
            Endpoint::Tcp(_) => None,
        };
        let (new_client_tx, new_client_rx) = bounded::<Client>(config.max_clients);
        // Two messages in flight to the fan-out thread: it only copies pointers, so it is never
        // more than a frame behind unless the machine is starved.
        let (publish_tx, publish_rx) = bounded::<(Msg, Option<Msg>)>(2);
        let mut threads = Vec::new();
        {
            let (stop, stats) = (stop.clone(), stats.clone());
            threads.push(
                std::thread::Builder::new()
                    .name("out-fanout".into())
                    .spawn(move || fan_out(publish_rx, new_client_rx, &stop, &stats))?,
            );
        }
        {
            let ctx = AcceptContext {
                stop: stop.clone(),
                stats: stats.clone(),
                subscribers: confidence_subscribers.clone(),
                config: config.clone(),
                width,
                height,
            };
            threads.push(
                std::thread::Builder::new()
                    .name("out-accept".into())
                    .spawn(move || accept_loop(listener, new_client_tx, ctx))?,
            );
        }
        tracing::info!(endpoint = %local, "result server listening");
        Ok(Server {
            local,
            own_socket,
            stop,
            stats,
            confidence_subscribers,
            publish_tx: Some(publish_tx),
            threads,
        })
    }

    /// The bound endpoint (with the real port when 0 was asked for).
    pub fn endpoint(&self) -> &Endpoint {
        &self.local
    }

    /// Live counters.
    pub fn stats(&self) -> &ServerStats {
        &self.stats
    }

    /// The handle the pipeline's output stage publishes through.
    pub fn publisher(&self) -> Publisher {
        Publisher {
            tx: self.publish_tx.clone().expect("running"),
            stats: self.stats.clone(),
            subscribers: self.confidence_subscribers.clone(),
            ring: Vec::new(),
        }
    }

    /// Stops accepting, disconnects every client and joins the threads.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.publish_tx = None;
        for t in self.threads.drain(..) {
            // A panicked server thread has already logged; shutting down goes on.
            let _ = t.join();
        }
        // Unlink the socket file only if it is still the one this server bound: another
        // instance may have taken the path since (after removing ours), and its socket stays.
        if let (Endpoint::Unix(path), Some(own)) = (&self.local, self.own_socket) {
            use std::os::unix::fs::MetadataExt;
            if std::fs::symlink_metadata(path).is_ok_and(|m| (m.dev(), m.ino()) == own) {
                let _ = std::fs::remove_file(path);
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

/// Encodes results and hands them to the server without blocking.
pub struct Publisher {
    tx: Sender<(Msg, Option<Msg>)>,
    stats: Arc<ServerStats>,
    subscribers: Arc<AtomicUsize>,
    /// Recycled message buffers: one is free again when nobody else holds it.
    ring: Vec<Msg>,
}

/// Most buffers the ring grows to: 2 in the fan-out queue, the client queues and writers hold
/// the rest; past this a message is dropped rather than allocated.
const MAX_RING: usize = 64;

impl Publisher {
    fn buffer(&mut self) -> Option<Msg> {
        if let Some(i) = self.ring.iter().position(|m| Arc::strong_count(m) == 1) {
            return Some(self.ring.swap_remove(i));
        }
        (self.ring.len() < MAX_RING).then(|| Arc::new(Vec::new()))
    }

    /// Publishes one result. Never blocks: when the fan-out thread is behind, the message is
    /// dropped and counted. Returns whether it was handed over.
    pub fn publish(&mut self, header: &ResultHeader, mask: &[u8], confidence: &[u8]) -> bool {
        let Some(mut lean) = self.buffer() else {
            self.stats.fanout_drops.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        encode_result(Arc::get_mut(&mut lean).expect("unshared"), header, mask, None);
        self.ring.push(lean.clone());
        let full = if self.subscribers.load(Ordering::Relaxed) > 0 {
            self.buffer().map(|mut b| {
                encode_result(Arc::get_mut(&mut b).expect("unshared"), header, mask, Some(confidence));
                self.ring.push(b.clone());
                b
            })
        } else {
            None
        };
        match self.tx.try_send((lean, full)) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.stats.fanout_drops.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

enum Listener {
    Tcp(TcpListener),
    Unix(UnixListener),
}

struct AcceptContext {
    stop: Arc<AtomicBool>,
    stats: Arc<ServerStats>,
    subscribers: Arc<AtomicUsize>,
    config: ServerConfig,
    width: u32,
    height: u32,
}

/// How often the non-blocking accept loop looks for clients and for the stop flag: a client
/// waits at most this long to be accepted, and shutdown at most this long to be noticed.
const ACCEPT_POLL: Duration = Duration::from_millis(20);

/// What lies at a Unix socket path before a server binds it.
#[derive(Debug, PartialEq, Eq)]
enum UnixPathState {
    Absent,
    /// A socket nobody answers on: left by a server that did not exit cleanly.
    StaleSocket,
}

/// Refuses a live socket (another running server's: its clients would silently lose it) and
/// anything that is not a socket.
fn unix_path_state(path: &Path) -> io::Result<UnixPathState> {
    use std::os::unix::fs::FileTypeExt;
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(UnixPathState::Absent);
    };
    if !meta.file_type().is_socket() {
        return Err(io::Error::new(
            io::ErrorKind::AlreadyExists,
            format!("{} exists and is not a socket; choose another output.endpoint", path.display()),
        ));
    }
    if UnixStream::connect(path).is_ok() {
        return Err(io::Error::new(
            io::ErrorKind::AddrInUse,
            format!(
                "{} is the live socket of another running server (it answered a connect); stop it or choose another output.endpoint",
                path.display()
            ),
        ));
    }
    Ok(UnixPathState::StaleSocket)
}

/// Binds a Unix socket so that `path` appears only once it accepts connections: bind and listen
/// under a temporary name in the same folder, then rename it into place. `bind` creates the
/// file before `listen`, and a client that sees the file in between (a controller polling for
/// the socket, a test on a loaded machine) gets ECONNREFUSED. When the temporary name does not
/// fit (sun_path is 108 bytes) the socket is bound at `path` directly.
fn bind_listening(path: &Path) -> io::Result<UnixListener> {
    let name = format!(".brickseg-{}.sock", std::process::id());
    let tmp = path.with_file_name(name);
    if tmp.as_os_str().len() >= 100 {
        return UnixListener::bind(path);
    }
    let _ = std::fs::remove_file(&tmp);
    let listener = match UnixListener::bind(&tmp) {
        Ok(l) => l,
        Err(_) => return UnixListener::bind(path),
    };
    // Never rename over something that appeared at `path` meanwhile (bind would refuse it too).
    if std::fs::symlink_metadata(path).is_ok() {
        let _ = std::fs::remove_file(&tmp);
        return Err(io::Error::new(
            io::ErrorKind::AddrInUse,
            format!("{} appeared while the server was starting", path.display()),
        ));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(listener)
}

/// Refused connections are logged on the first and then every this many.
const REFUSED_LOG_EVERY: u64 = 1000;

fn accept_loop(listener: Listener, new_clients: Sender<Client>, ctx: AcceptContext) {
    let mut next_id = 0u64;
    while !ctx.stop.load(Ordering::SeqCst) {
        let accepted = match &listener {
            Listener::Tcp(l) => l.accept().map(|(s, a)| {
                // Results are latency-critical; Nagle would hold small messages back.
                let _ = s.set_nodelay(true);
                (Conn::Tcp(s), a.to_string())
            }),
            Listener::Unix(l) => l.accept().map(|(s, _)| (Conn::Unix(s), "unix".to_string())),
        };
        let (conn, peer) = match accepted {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(ACCEPT_POLL);
                continue;
            }
            Err(e) => {
                tracing::warn!(error = %e, "result server: accept failed");
                std::thread::sleep(ACCEPT_POLL);
                continue;
            }
        };
        if ctx.stats.clients.load(Ordering::SeqCst) >= ctx.config.max_clients {
            // A client that reconnects in a loop would otherwise fill the log: the first and
            // every 1000th are logged, all are counted (the health line's `refused`).
            let n = ctx.stats.refused.fetch_add(1, Ordering::Relaxed) + 1;
            if n == 1 || n.is_multiple_of(REFUSED_LOG_EVERY) {
                tracing::warn!(
                    %peer,
                    max = ctx.config.max_clients,
                    refused = n,
                    "result server: refusing a client, too many (the first and every {REFUSED_LOG_EVERY}th are logged)"
                );
            }
            conn.shutdown();
            continue;
        }
        next_id += 1;
        if let Err(e) = start_client(conn, next_id, &peer, &new_clients, &ctx) {
            tracing::warn!(%peer, error = %e, "result server: could not start a client");
        }
    }
}

fn start_client(
    conn: Conn,
    id: u64,
    peer: &str,
    new_clients: &Sender<Client>,
    ctx: &AcceptContext,
) -> io::Result<()> {
    if let Conn::Tcp(s) = &conn {
        s.set_nonblocking(false)?;
    }
    if let Conn::Unix(s) = &conn {
        s.set_nonblocking(false)?;
    }
    conn.set_write_timeout(ctx.config.write_timeout)?;
    let mut hello = Vec::new();
    encode_hello(&mut hello, ctx.width, ctx.height);
    let (tx, rx) = bounded::<Msg>(ctx.config.client_queue.max(1));
    let wants_confidence = Arc::new(AtomicBool::new(false));
    let mut writer = conn.try_clone()?;
    let reader = conn;
    // Counted now, released by the writer thread when it ends; the fan-out thread gets the
    // client below, before anyone can see the count.
    ctx.stats.clients.fetch_add(1, Ordering::SeqCst);
    {
        let stats = ctx.stats.clone();
        let peer = peer.to_string();
        std::thread::Builder::new().name(format!("out-client-{id}")).spawn(move || {
            let result = writer.write_all(&hello).and_then(|()| {
                for msg in rx {
                    writer.write_all(&msg)?;
                }
                Ok(())
            });
            if let Err(e) = result {
                tracing::info!(client = id, %peer, error = %e, "result client: write failed, disconnecting");
            }
            writer.shutdown();
            stats.clients.fetch_sub(1, Ordering::SeqCst);
            stats.disconnected.fetch_add(1, Ordering::Relaxed);
        })?;
    }
    {
        let (stats, wants, subscribers) =
            (ctx.stats.clone(), wants_confidence.clone(), ctx.subscribers.clone());
        let peer = peer.to_string();
        std::thread::Builder::new()
            .name(format!("out-client-{id}-rx"))
            .spawn(move || read_client(reader, id, &peer, &wants, &subscribers, &stats))?;
    }
    if new_clients.send(Client { id, tx, wants_confidence }).is_err() {
        tracing::warn!(client = id, "result server: the fan-out thread is gone");
    }
    ctx.stats.accepted.fetch_add(1, Ordering::SeqCst);
    tracing::info!(client = id, %peer, "result client connected");
    Ok(())
}

/// Reads client messages until the client goes away or misbehaves.
fn read_client(
    mut conn: Conn,
    id: u64,
    peer: &str,
    wants: &AtomicBool,
    subscribers: &AtomicUsize,
    stats: &ServerStats,
) {
    let mut buf = Vec::with_capacity(64);
    let mut chunk = [0u8; 64];
    'connection: loop {
        let n = match conn.read(&mut chunk) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        buf.extend_from_slice(&chunk[..n]);
        loop {
            match next_client_message(&buf) {
                Ok(None) => break,
                Ok(Some((Message::Subscribe { options }, len))) => {
                    set_wants_confidence(wants, subscribers, options & SUB_CONFIDENCE != 0);
                    buf.drain(..len);
                }
                Ok(Some((_ping, len))) => {
                    buf.drain(..len);
                }
                Err(what) => {
                    tracing::warn!(client = id, %peer, error = %what, "result client sent garbage, disconnecting");
                    stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                    break 'connection;
                }
            }
        }
    }
    set_wants_confidence(wants, subscribers, false);
    conn.shutdown();
}

/// The next complete client message at the start of `buf` and its length; `None` when more
/// bytes are needed; an error for anything that is not a client message.
fn next_client_message(buf: &[u8]) -> Result<Option<(Message, usize)>, String> {
    let len = match message_len(buf, CLIENT_MAGIC, MAX_CLIENT_BODY).map_err(|e| e.to_string())? {
        Some(len) if buf.len() >= len => len,
        _ => return Ok(None),
    };
    match decode_message(&buf[..len], CLIENT_MAGIC, MAX_CLIENT_BODY).map_err(|e| e.to_string())? {
        msg @ (Message::Subscribe { .. } | Message::Ping) => Ok(Some((msg, len))),
        other => Err(format!("a server message from a client: {other:?}")),
    }
}

/// Keeps the count of confidence subscribers in step with one client's choice.
fn set_wants_confidence(wants: &AtomicBool, subscribers: &AtomicUsize, want: bool) {
    if wants.swap(want, Ordering::SeqCst) != want {
        if want {
            subscribers.fetch_add(1, Ordering::SeqCst);
        } else {
            subscribers.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// The fan-out thread: owns the client list, hands each message to each client's queue.
fn fan_out(
    publish_rx: Receiver<(Msg, Option<Msg>)>,
    new_clients: Receiver<Client>,
    stop: &AtomicBool,
    stats: &ServerStats,
) {
    let mut clients: Vec<Client> = Vec::new();
    loop {
        let (lean, full) = match publish_rx.recv_timeout(ACCEPT_POLL) {
            Ok(m) => m,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                continue;
            }
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        // Take in new clients after the message arrived, so a client registered before a
        // publish call always gets that message.
        clients.extend(new_clients.try_iter());
        clients.retain(|c| {
            let msg = match (&full, c.wants_confidence.load(Ordering::Relaxed)) {
                (Some(full), true) => full.clone(),
                _ => lean.clone(),
            };
            match c.tx.try_send(msg) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    stats.client_drops.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(client = c.id, "result client is behind: frame dropped for it");
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            }
        });
    }
    // Dropping the senders ends every writer thread.
    drop(clients);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_socket_appears_listening_and_leaves_no_temporary_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.sock");
        let listener = bind_listening(&path).unwrap();
        assert_eq!(names(dir.path()), ["r.sock"]);
        // Listening from the moment the path exists: a connect succeeds before any accept.
        UnixStream::connect(&path).unwrap();
        listener.set_nonblocking(true).unwrap();
        assert!(listener.accept().is_ok());
    }

    #[test]
    fn a_path_too_long_for_the_temporary_name_is_bound_directly() {
        let dir = tempfile::tempdir().unwrap();
        // Pad the folder so the path fits sun_path but the longer temporary name would not.
        let base = dir.path().as_os_str().len();
        let pad = "p".repeat(96usize.saturating_sub(base + 8));
        let folder = dir.path().join(pad);
        std::fs::create_dir(&folder).unwrap();
        let path = folder.join("r.sock");
        assert!(path.as_os_str().len() < 100);
        let _listener = bind_listening(&path).unwrap();
        assert_eq!(names(&folder), ["r.sock"]);
        UnixStream::connect(&path).unwrap();
    }

    #[test]
    fn something_already_at_the_path_is_not_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.sock");
        std::fs::write(&path, b"not a socket").unwrap();
        let err = bind_listening(&path).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::AddrInUse, "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"not a socket");
        assert_eq!(names(dir.path()), ["r.sock"], "the temporary socket is removed");
    }
}
