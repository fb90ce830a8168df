//! The qi messaging server: what a NAO's NAOqi process looks like from the network.
//!
//! One listening socket serves, on every connection:
//!
//! * service 0, the connection control: `authenticate` (capability exchange, no credentials
//!   needed, state Done) and unsolicited Capability messages;
//! * service 1, the ServiceDirectory: `service`, `services`, `machineId`, its metaObject, the
//!   serviceAdded/serviceRemoved signals that libqi clients subscribe to when they connect;
//! * service 2, `ALMemory`, with NAOqi 2.8's method table ([`objects::ALMEMORY_METHODS`]); its
//!   data come from a pluggable [`MemoryBackend`] (the replay backend is
//!   [`crate::replay::ReplayBackend`]); `subscriber(key)` returns an object (service 2, object
//!   ≥ 2) whose signal `signal::(m)` fires on raiseEvent/insertData of that key.
//!
//! The protocol logic is sans-IO ([`session::Session`] turns received messages into bytes to
//! send); [`Server::serve_connection`] drives it over any `AsyncRead + AsyncWrite`, and
//! [`Server::serve_tcp`] accepts TCP connections on top. The ServiceInfo endpoints name the
//! address the client reached us on (and `qi:ServiceDirectory`, `qi:ALMemory` when the client
//! understands relative endpoints), so libqi clients reuse the ServiceDirectory connection for
//! ALMemory instead of opening a second one.
//!
//! A misbehaving client (bad magic, body above [`ServerConfig::max_body`], disconnect in the
//! middle of a message, I/O error) only loses its own connection. Unknown methods and
//! undecodable arguments get an Error reply and the connection stays up.

pub mod objects;
pub mod session;

use crate::frame::{Address, Flags, FrameDecoder, FrameError};
use crate::value::Value;
use bytes::Bytes;
use std::collections::{BTreeSet, HashMap};
use std::future::Future;
use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Instant;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::sync::mpsc;

pub use objects::ServiceInfoForm;
pub use session::Session;

/// Where ALMemory's data come from.
///
/// Calls arrive from many connections at once; implementations synchronise internally and
/// must not block for long (they run on the connection's task).
pub trait MemoryBackend: Send + Sync + 'static {
    /// Appends to `out` the value of each key at `now` (`None` = no such key). One call serves
    /// one `getListData`, so a backend can answer from one consistent snapshot (one row).
    fn get_list(&self, keys: &[&str], now: Instant, out: &mut Vec<Option<Value>>);
    /// The value of one key at `now`.
    fn get(&self, key: &str, now: Instant) -> Option<Value> {
        let mut out = Vec::with_capacity(1);
        self.get_list(&[key], now, &mut out);
        out.pop().flatten()
    }
    /// Stores a value written by a client (insertData, insertListData, raiseEvent).
    fn insert(&self, key: &str, value: Value);
    /// Removes a key written by a client (removeData).
    fn remove(&self, key: &str);
    /// Every key name (getDataListName), sorted.
    fn key_names(&self) -> Vec<String>;
}

/// A plain in-memory key store (tests, and a server with no recording).
#[derive(Debug, Default)]
pub struct MapBackend {
    map: Mutex<HashMap<String, Value>>,
}

impl MapBackend {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// A store pre-filled with `pairs`.
    pub fn with(pairs: impl IntoIterator<Item = (String, Value)>) -> Self {
        Self {
            map: Mutex::new(pairs.into_iter().collect()),
        }
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<String, Value>> {
        self.map.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl MemoryBackend for MapBackend {
    fn get_list(&self, keys: &[&str], _now: Instant, out: &mut Vec<Option<Value>>) {
        let map = self.lock();
        out.extend(keys.iter().map(|k| map.get(*k).cloned()));
    }

    fn insert(&self, key: &str, value: Value) {
        self.lock().insert(key.to_string(), value);
    }

    fn remove(&self, key: &str) {
        self.lock().remove(key);
    }

    fn key_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.lock().keys().cloned().collect();
        v.sort();
        v
    }
}

/// Server settings.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Largest message body accepted from a client; a larger one drops that connection.
    pub max_body: usize,
    /// The ServiceInfo struct published by the ServiceDirectory.
    pub service_info: ServiceInfoForm,
    /// Events queued per connection before further events for it are dropped (slow reader).
    pub event_queue: usize,
    /// Connections served at once; more are closed right after accept.
    pub max_connections: usize,
    /// The endpoint advertised for streams that are not TCP sockets (see
    /// [`Server::serve_connection`]).
    pub default_endpoint: String,
    /// Answer a `getListData` that names a missing key with an Error for the whole call
    /// instead of a void element (what a NAOqi 2.8 does here is not verified; this lets
    /// clients be tested against both behaviours).
    pub missing_key_error_in_list: bool,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            max_body: 16 * 1024 * 1024,
            service_info: ServiceInfoForm::Libqi4,
            event_queue: 1024,
            max_connections: 1024,
            default_endpoint: "tcp://127.0.0.1:9559".to_string(),
            missing_key_error_in_list: false,
        }
    }
}

/// Why one connection ended abnormally (it is logged; other connections are not affected).
#[derive(Debug, thiserror::Error)]
pub enum ConnectionError {
    /// Reading or writing the socket failed.
    #[error("connection I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The peer sent bytes that are not qi messages (bad magic, oversized body).
    #[error("protocol error, connection dropped: {0}")]
    Frame(#[from] FrameError),
    /// The peer closed the connection in the middle of a message.
    #[error("peer disconnected in the middle of a message ({buffered} bytes pending)")]
    TruncatedMessage {
        /// Bytes of the incomplete message.
        buffered: usize,
    },
}

/// Something another task asks a connection to send.
#[derive(Debug, Clone)]
pub(crate) enum Outbound {
    /// A signal emission: address (service, object, signal uid), encoded parameters and
    /// flags (DynamicPayload for links made with `registerEventWithSignature`).
    Event {
        address: Address,
        payload: Bytes,
        flags: Flags,
    },
}

/// One subscription of a connection to a signal.
#[derive(Debug, Clone, Copy)]
struct Link {
    conn: u64,
    client_link: u64,
    /// Made with `registerEventWithSignature`: events go as a dynamic (DynamicPayload).
    dynamic: bool,
}

#[derive(Default)]
struct Registry {
    conns: HashMap<u64, mpsc::Sender<Outbound>>,
    links: HashMap<Address, Vec<Link>>,
    /// key → subscriber object id, and back.
    subscribers: HashMap<String, u32>,
    subscriber_keys: HashMap<u32, String>,
    declared_events: BTreeSet<String>,
}

/// Counters (for logs and tests).
#[derive(Debug, Default)]
pub struct ServerStats {
    /// Connections accepted since start.
    pub accepted: AtomicU64,
    /// Connections currently open.
    pub open: AtomicU64,
    /// Connections dropped because of a protocol or I/O error.
    pub dropped: AtomicU64,
    /// Events not delivered because a connection's queue was full.
    pub events_dropped: AtomicU64,
}

pub(crate) struct Shared {
    pub(crate) config: ServerConfig,
    pub(crate) backend: Arc<dyn MemoryBackend>,
    pub(crate) machine_id: String,
    pub(crate) session_id: String,
    pub(crate) process_id: u32,
    pub(crate) interfaces: session::Interfaces,
    /// Message ids of server-initiated messages (Event, Capability), process-wide like libqi.
    next_message_id: AtomicU32,
    next_conn: AtomicU64,
    next_link: AtomicU64,
    next_object: AtomicU32,
    registry: Mutex<Registry>,
    pub(crate) stats: ServerStats,
}

impl Shared {
    fn registry(&self) -> MutexGuard<'_, Registry> {
        self.registry.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub(crate) fn next_message_id(&self) -> u32 {
        self.next_message_id.fetch_add(1, Ordering::Relaxed)
    }

    /// Subscribes connection `conn` to the signal at `address`; returns the server's link id.
    pub(crate) fn register_link(
        &self,
        conn: u64,
        address: Address,
        client_link: u64,
        dynamic: bool,
    ) -> u64 {
        let n = self.next_link.fetch_add(1, Ordering::Relaxed) & 0xffff_ffff;
        let mut reg = self.registry();
        reg.links.entry(address).or_default().push(Link {
            conn,
            client_link,
            dynamic,
        });
        (u64::from(address.action) << 32) | n
    }

    /// Removes the subscription made with `client_link` (returns whether one existed).
    pub(crate) fn unregister_link(&self, conn: u64, address: Address, client_link: u64) -> bool {
        let mut reg = self.registry();
        let Some(v) = reg.links.get_mut(&address) else {
            return false;
        };
        let before = v.len();
        v.retain(|l| !(l.conn == conn && l.client_link == client_link));
        let removed = v.len() != before;
        if v.is_empty() {
            reg.links.remove(&address);
        }
        removed
    }

    /// Sends an Event with this payload (the parameters tuple of signature `signature`) to
    /// every connection subscribed to `address`.
    pub(crate) fn emit(&self, address: Address, signature: &str, payload: Bytes) {
        let reg = self.registry();
        let Some(links) = reg.links.get(&address) else {
            return;
        };
        let mut as_dynamic: Option<Bytes> = None;
        for link in links {
            if let Some(tx) = reg.conns.get(&link.conn) {
                let (payload, flags) = if link.dynamic {
                    let p = as_dynamic.get_or_insert_with(|| {
                        let mut b = Vec::with_capacity(signature.len() + 4 + payload.len());
                        let _ = crate::value::put_bytes(&mut b, signature.as_bytes());
                        b.extend_from_slice(&payload);
                        Bytes::from(b)
                    });
                    (p.clone(), Flags::DYNAMIC_PAYLOAD)
                } else {
                    (payload.clone(), Flags::NONE)
                };
                let ev = Outbound::Event {
                    address,
                    payload,
                    flags,
                };
                if tx.try_send(ev).is_err() {
                    let n = self.stats.events_dropped.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_power_of_two() {
                        tracing::warn!(
                            conn = link.conn,
                            "a client does not read its events fast enough: {n} events dropped so far"
                        );
                    }
                }
            }
        }
    }

    /// The subscriber object for `key` (created on first use).
    pub(crate) fn subscriber_object(&self, key: &str) -> u32 {
        let mut reg = self.registry();
        if let Some(&id) = reg.subscribers.get(key) {
            return id;
        }
        let id = self.next_object.fetch_add(1, Ordering::Relaxed);
        reg.subscribers.insert(key.to_string(), id);
        reg.subscriber_keys.insert(id, key.to_string());
        id
    }

    /// The key of subscriber object `object`, if it exists.
    pub(crate) fn subscriber_key(&self, object: u32) -> Option<String> {
        self.registry().subscriber_keys.get(&object).cloned()
    }

    /// The subscriber object of `key`, if one was created.
    pub(crate) fn existing_subscriber(&self, key: &str) -> Option<u32> {
        self.registry().subscribers.get(key).copied()
    }

    pub(crate) fn declare_event(&self, key: &str) {
        self.registry().declared_events.insert(key.to_string());
    }

    pub(crate) fn remove_event(&self, key: &str) {
        self.registry().declared_events.remove(key);
    }

    /// Declared events and keys that have a subscriber.
    pub(crate) fn event_list(&self) -> Vec<String> {
        let reg = self.registry();
        let mut v: BTreeSet<String> = reg.declared_events.clone();
        v.extend(reg.subscribers.keys().cloned());
        v.into_iter().collect()
    }

    /// A 20-byte object UID (libqi: SHA-1 of machine, process and object address; here a
    /// hash of the same inputs, which only has to be stable and distinct).
    pub(crate) fn object_uid(&self, service: u32, object: u32) -> [u8; 20] {
        let mut uid = [0u8; 20];
        for (i, chunk) in uid.chunks_mut(8).enumerate() {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            h.write(self.machine_id.as_bytes());
            h.write_u32(self.process_id);
            h.write_u32(service);
            h.write_u32(object);
            h.write_usize(i);
            let bytes = h.finish().to_le_bytes();
            let n = chunk.len();
            chunk.copy_from_slice(&bytes[..n]);
        }
        uid
    }
}

/// A qi server (cheap to clone; clones share state).
#[derive(Clone)]
pub struct Server {
    shared: Arc<Shared>,
}

/// A random-looking UUID string (libqi's machine and session ids look like this).
fn random_uuid() -> String {
    let rs = std::collections::hash_map::RandomState::new();
    let mut a = rs.build_hasher();
    a.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0),
    );
    a.write_u32(std::process::id());
    let hi = a.finish();
    let mut b = rs.build_hasher();
    b.write_u64(hi);
    let lo = b.finish();
    let x = (u128::from(hi) << 64) | u128::from(lo);
    let s = format!("{x:032x}");
    format!(
        "{}-{}-4{}-a{}-{}",
        &s[0..8],
        &s[8..12],
        &s[13..16],
        &s[17..20],
        &s[20..32]
    )
}

impl Server {
    /// A server whose ALMemory is `backend`.
    pub fn new(backend: Arc<dyn MemoryBackend>, config: ServerConfig) -> Self {
        let interfaces = session::Interfaces::new(config.service_info);
        Self {
            shared: Arc::new(Shared {
                interfaces,
                backend,
                machine_id: random_uuid(),
                session_id: random_uuid(),
                process_id: std::process::id(),
                next_message_id: AtomicU32::new(1),
                next_conn: AtomicU64::new(1),
                next_link: AtomicU64::new(1),
                next_object: AtomicU32::new(2),
                registry: Mutex::new(Registry::default()),
                stats: ServerStats::default(),
                config,
            }),
        }
    }

    /// The machine id returned by `ServiceDirectory.machineId()` and in every ServiceInfo.
    pub fn machine_id(&self) -> &str {
        &self.shared.machine_id
    }

    /// Counters.
    pub fn stats(&self) -> &ServerStats {
        &self.shared.stats
    }

    /// The backend.
    pub fn backend(&self) -> &Arc<dyn MemoryBackend> {
        &self.shared.backend
    }

    /// Serves one connection until the peer closes it or misbehaves. `endpoint` is the URL the
    /// peer reached us on (`tcp://ip:port`, advertised in ServiceInfo so that libqi clients
    /// reuse this connection); `None` uses [`ServerConfig::default_endpoint`].
    pub async fn serve_connection<S>(
        &self,
        io: S,
        endpoint: Option<String>,
    ) -> Result<(), ConnectionError>
    where
        S: AsyncRead + AsyncWrite + Send + Unpin,
    {
        let shared = &self.shared;
        let conn = shared.next_conn.fetch_add(1, Ordering::Relaxed);
        let (tx, mut rx) = mpsc::channel(shared.config.event_queue.max(1));
        shared.registry().conns.insert(conn, tx);
        shared.stats.accepted.fetch_add(1, Ordering::Relaxed);
        shared.stats.open.fetch_add(1, Ordering::Relaxed);
        let endpoint = endpoint.unwrap_or_else(|| shared.config.default_endpoint.clone());
        let mut session = Session::new(Arc::clone(shared), conn, endpoint);
        let result = drive(&mut session, io, &mut rx, shared.config.max_body).await;
        // Cleanup: forget the connection and all its subscriptions.
        {
            let mut reg = shared.registry();
            reg.conns.remove(&conn);
            reg.links.retain(|_, v| {
                v.retain(|l| l.conn != conn);
                !v.is_empty()
            });
        }
        shared.stats.open.fetch_sub(1, Ordering::Relaxed);
        if result.is_err() {
            shared.stats.dropped.fetch_add(1, Ordering::Relaxed);
        }
        result
    }

    /// Accepts TCP connections on `listener` and serves each on its own task until `shutdown`
    /// completes; then stops accepting and closes every connection.
    pub async fn serve_tcp(
        &self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()>,
    ) -> std::io::Result<()> {
        let mut tasks = tokio::task::JoinSet::new();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
                accepted = listener.accept() => {
                    let (stream, peer) = match accepted {
                        Ok(x) => x,
                        Err(e) => {
                            // e.g. EMFILE: keep serving the connections we have.
                            tracing::warn!("accept failed: {e}");
                            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                            continue;
                        }
                    };
                    if tasks.len() >= self.shared.config.max_connections {
                        tracing::warn!(%peer, "too many connections: closing the new one");
                        drop(stream);
                        continue;
                    }
                    let _ = stream.set_nodelay(true);
                    let endpoint = stream.local_addr().ok().map(|a| format!("tcp://{a}"));
                    let server = self.clone();
                    tasks.spawn(async move {
                        tracing::debug!(%peer, "client connected");
                        match server.serve_connection(stream, endpoint).await {
                            Ok(()) => tracing::debug!(%peer, "client disconnected"),
                            Err(e) => tracing::warn!(%peer, "client dropped: {e}"),
                        }
                    });
                }
            }
        }
        tasks.shutdown().await;
        Ok(())
    }
}

/// The I/O driver of one connection: read → decode → [`Session`] → write, and queued events.
async fn drive<S>(
    session: &mut Session,
    io: S,
    events: &mut mpsc::Receiver<Outbound>,
    max_body: usize,
) -> Result<(), ConnectionError>
where
    S: AsyncRead + AsyncWrite + Send + Unpin,
{
    let (mut rd, mut wr) = tokio::io::split(io);
    let mut decoder = FrameDecoder::new(max_body);
    let mut out: Vec<u8> = Vec::with_capacity(8 * 1024);
    loop {
        tokio::select! {
            n = rd.read_buf(decoder.buffer_mut()) => {
                if n? == 0 {
                    if decoder.is_mid_message() {
                        return Err(ConnectionError::TruncatedMessage { buffered: decoder.buffered() });
                    }
                    return Ok(());
                }
                loop {
                    match decoder.decode_next() {
                        Ok(Some(msg)) => session.on_message(&msg, &mut out),
                        Ok(None) => break,
                        Err(e) if !e.is_fatal() => session.on_frame_error(&e, &mut out),
                        Err(e) => {
                            // Send what we owe (e.g. replies to earlier messages), then drop.
                            let _ = wr.write_all(&out).await;
                            return Err(e.into());
                        }
                    }
                }
            }
            Some(ev) = events.recv() => {
                session.on_outbound(ev, &mut out);
                while let Ok(ev) = events.try_recv() {
                    session.on_outbound(ev, &mut out);
                }
            }
        }
        if !out.is_empty() {
            wr.write_all(&out).await?;
            if out.capacity() > 1024 * 1024 {
                out = Vec::with_capacity(8 * 1024);
            } else {
                out.clear();
            }
        }
    }
}
