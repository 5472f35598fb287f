//! Topics between hosts, over Zenoh (peer to peer, TCP, no router). A sample travels as one Zenoh
//! payload: the header's bytes, then the elements' bytes. On arrival the sizes are checked, and a
//! payload that does not fit its topic is counted and dropped; the elements are copied into an
//! aligned buffer from a pool, so a warm reader allocates nothing of its own. An event is a Zenoh
//! key of its own carrying empty payloads.

use std::cell::RefCell;
use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use crossbeam::queue::ArrayQueue;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::{OpenError, ReceiveError, SendError};
use crate::topic::{Event, Stamp, Topic, Wire};

/// Which topics and events (by name, below the run prefix) go over Zenoh; the rest stay on
/// iceoryx2. Whoever starts a participant decides it from where each topic's ends run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Placement {
    all: bool,
    names: HashSet<String>,
    /// Every topic whose name starts with one of these (links opened while a run goes on).
    prefixes: Vec<String>,
}

impl Placement {
    /// Everything over Zenoh.
    pub fn all_remote() -> Self {
        Self {
            all: true,
            ..Self::default()
        }
    }

    /// The topics and events named go over Zenoh.
    pub fn remote(names: impl IntoIterator<Item = String>) -> Self {
        Self {
            all: false,
            names: names.into_iter().collect(),
            prefixes: Vec::new(),
        }
    }

    /// Also every topic and event whose name starts with `prefix`.
    pub fn with_prefix(mut self, prefix: impl Into<String>) -> Self {
        self.prefixes.push(prefix.into());
        self
    }

    /// Whether the topic or event `name` goes over Zenoh.
    pub fn is_remote(&self, name: &str) -> bool {
        self.all || self.names.contains(name) || self.prefixes.iter().any(|p| name.starts_with(p.as_str()))
    }

    /// Whether nothing goes over Zenoh (no session is needed).
    pub fn is_local(&self) -> bool {
        !self.all && self.names.is_empty() && self.prefixes.is_empty()
    }
}

/// How a participant reaches the other hosts.
#[derive(Debug, Clone, Default)]
pub struct RemoteConfig {
    /// Zenoh endpoints this participant listens on, as `tcp/ADDR:PORT`.
    pub listen: Vec<String>,
    /// Endpoints of the participants it talks to, as `tcp/ADDR:PORT` (or `tls/`); tried again until
    /// they answer.
    pub connect: Vec<String>,
    /// Zenoh's multicast scouting (off unless asked for: peers are connected explicitly).
    pub multicast_scouting: bool,
    /// Which topics go over Zenoh.
    pub placement: Placement,
    /// TLS with mutual authentication and access control; None: plain TCP.
    pub security: Option<super::secure::LinkSecurity>,
    /// Plain TCP to or from an address beyond this machine's loopback, asked for by name
    /// (`--insecure-plaintext`); refused otherwise.
    pub allow_plaintext: bool,
}

/// How long a peer may stay silent before its session is closed.
const LEASE_MS: u64 = 30_000;

pub(super) fn config_err(e: impl std::fmt::Display) -> OpenError {
    OpenError::Remote(format!("configuration: {e}"))
}

/// One participant's Zenoh session.
pub(super) struct Remote {
    session: zenoh::Session,
    key_prefix: String,
    pub(super) placement: Placement,
    /// Tells the other participants this one is alive; it vanishes with the session (a crash).
    _alive: zenoh::liveliness::LivelinessToken,
}

/// The participants over Zenoh whose liveliness token vanished (their process died or was cut off),
/// as the session's liveliness subscriber reports them.
pub(super) struct RemoteWatch {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    gone: Arc<std::sync::Mutex<HashSet<String>>>,
}

impl RemoteWatch {
    pub(super) fn gone(&self) -> Vec<String> {
        self.gone
            .lock()
            .map(|g| g.iter().cloned().collect())
            .unwrap_or_default()
    }
}

impl Remote {
    pub(super) fn open(cfg: &RemoteConfig, run_prefix: &str, participant: &str) -> Result<Self, OpenError> {
        if let Some(e) = cfg.plaintext_beyond_loopback() {
            return Err(OpenError::Remote(format!(
                "`{e}` would carry the team's links in plaintext beyond this machine; give --tls DIR (keys from `asn keys`), or --insecure-plaintext to ask for it"
            )));
        }
        let mut c = zenoh::Config::default();
        let list = |v: &[String]| -> Result<String, OpenError> {
            if let Some(bad) = v.iter().find(|e| e.contains(['"', '\\'])) {
                return Err(config_err(format!("`{bad}` is no endpoint")));
            }
            Ok(format!(
                "[{}]",
                v.iter().map(|e| format!("\"{e}\"")).collect::<Vec<_>>().join(",")
            ))
        };
        c.insert_json5("mode", "\"peer\"").map_err(config_err)?;
        c.insert_json5("listen/endpoints", &list(&cfg.listen)?)
            .map_err(config_err)?;
        c.insert_json5("connect/endpoints", &list(&cfg.connect)?)
            .map_err(config_err)?;
        // Peers start in any order: keep trying in the background, quickly at first, and never give
        // up on one (a timeout of 0 would try once).
        c.insert_json5("connect/timeout_ms", "-1").map_err(config_err)?;
        c.insert_json5("connect/exit_on_failure", "false").map_err(config_err)?;
        c.insert_json5(
            "connect/retry",
            "{ period_init_ms: 50, period_max_ms: 1000, period_increase_factor: 2 }",
        )
        .map_err(config_err)?;
        let multicast = if cfg.multicast_scouting { "true" } else { "false" };
        c.insert_json5("scouting/multicast/enabled", multicast)
            .map_err(config_err)?;
        c.insert_json5("scouting/gossip/enabled", "false").map_err(config_err)?;
        // A lossy radio under TCP delays rather than loses: six resends in a row wait 12.6 s
        // (RTO 0.2 s doubling), so the lease is longer than Zenoh's 10 s, lest a slow link be
        // declared dead. A crashed peer's socket closes at once whatever the lease.
        c.insert_json5("transport/link/tx/lease", &LEASE_MS.to_string())
            .map_err(config_err)?;
        c.insert_json5("transport/link/tx/keep_alive", "8")
            .map_err(config_err)?;
        let key_prefix = run_prefix.trim_matches('/').to_string();
        if let Some(sec) = &cfg.security {
            super::secure::configure(&mut c, sec, &key_prefix)?;
        }
        let session = zenoh::open(c).wait().map_err(|e| OpenError::Remote(e.to_string()))?;
        let key = format!("{key_prefix}/alive/{participant}");
        let key = zenoh::key_expr::KeyExpr::try_from(key.clone()).map_err(|_| OpenError::Name(key))?;
        let alive = session
            .liveliness()
            .declare_token(key)
            .wait()
            .map_err(|e| OpenError::Remote(e.to_string()))?;
        Ok(Self {
            session,
            key_prefix,
            placement: cfg.placement.clone(),
            _alive: alive,
        })
    }

    /// Watches the liveliness of this run's other participants.
    pub(super) fn watch(&self) -> Result<RemoteWatch, OpenError> {
        let gone = Arc::new(std::sync::Mutex::new(HashSet::new()));
        let root = format!("{}/alive/", self.key_prefix);
        let key = format!("{root}*");
        let key = zenoh::key_expr::KeyExpr::try_from(key.clone()).map_err(|_| OpenError::Name(key))?;
        let seen = gone.clone();
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(key)
            .callback(move |s: zenoh::sample::Sample| {
                let Some(name) = s.key_expr().as_str().strip_prefix(root.as_str()) else {
                    return;
                };
                if let Ok(mut g) = seen.lock() {
                    match s.kind() {
                        zenoh::sample::SampleKind::Delete => g.insert(name.to_string()),
                        zenoh::sample::SampleKind::Put => g.remove(name),
                    };
                }
            })
            .wait()
            .map_err(|e| OpenError::Remote(e.to_string()))?;
        Ok(RemoteWatch {
            _subscriber: subscriber,
            gone,
        })
    }

    /// `<run>/t/<topic>` for a topic's samples, `<run>/e/<event>` for an event's wake-ups.
    fn key(&self, kind: &str, name: &str) -> Result<zenoh::key_expr::KeyExpr<'static>, OpenError> {
        let full = format!("{}/{kind}/{name}", self.key_prefix);
        zenoh::key_expr::KeyExpr::try_from(full.clone()).map_err(|_| OpenError::Name(full))
    }

    fn publisher(&self, kind: &str, name: &str) -> Result<Arc<zenoh::pubsub::Publisher<'static>>, OpenError> {
        let key = self.key(kind, name)?;
        let p = self
            .session
            .declare_publisher(key)
            // Lockstep needs every sample: a full queue waits instead of dropping.
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| port_err(name, e))?;
        Ok(Arc::new(p))
    }

    pub(super) fn writer<E: Wire, H: Wire>(&self, topic: &Topic<E, H>) -> Result<RemoteWriter<E>, OpenError> {
        Ok(RemoteWriter {
            publisher: self.publisher("t", topic.name())?,
            bytes: RefCell::new(Vec::with_capacity(
                std::mem::size_of::<H>() + topic.max_len() * std::mem::size_of::<E>(),
            )),
            elements: RefCell::new(Vec::with_capacity(topic.max_len())),
        })
    }

    pub(super) fn reader<E: Wire, H: Wire>(&self, topic: &Topic<E, H>) -> Result<RemoteReader<E, H>, OpenError> {
        let limits = topic.limits();
        let depth = limits.buffer.max(1);
        // Room for the queue, the samples held and one in the callback's hands.
        let pool = Arc::new(ArrayQueue::new(depth + limits.max_held + 2));
        for _ in 0..pool.capacity() {
            let _ = pool.push(Vec::with_capacity(topic.max_len()));
        }
        let (tx, rx) = bounded(depth);
        let (arrived_tx, arrived) = bounded(1);
        let counts = Arc::new(Counts::default());
        let sink = Sink {
            tx,
            rx: rx.clone(),
            arrived: arrived_tx,
            pool,
            max_len: topic.max_len(),
            stamp: topic.stamp(),
            counts: counts.clone(),
        };
        let subscriber = self
            .session
            .declare_subscriber(self.key("t", topic.name())?)
            .callback(move |sample| sink.take(&sample.payload().to_bytes()))
            .wait()
            .map_err(|e| port_err(topic.name(), e))?;
        Ok(RemoteReader {
            _subscriber: subscriber,
            rx,
            arrived,
            counts,
        })
    }

    pub(super) fn notifier(&self, event: &Event) -> Result<RemoteNotifier, OpenError> {
        Ok(RemoteNotifier {
            publisher: self.publisher("e", event.name())?,
            ids: event.ids(),
        })
    }

    pub(super) fn listener(&self, event: &Event) -> Result<RemoteListener, OpenError> {
        // Ids as they came, each at most once pending (as iceoryx2's listeners keep them), so the
        // queue holds at most `ids`; an id out of range or a payload that is not one is dropped and
        // counted.
        let ids = event.ids();
        let pending: Arc<Vec<AtomicBool>> = Arc::new((0..ids).map(|_| AtomicBool::new(false)).collect());
        let (tx, rx) = bounded::<usize>(ids);
        let malformed = Arc::new(AtomicU64::new(0));
        let (p, m) = (pending.clone(), malformed.clone());
        let subscriber = self
            .session
            .declare_subscriber(self.key("e", event.name())?)
            .callback(move |sample| match event_id(&sample.payload().to_bytes(), ids) {
                Some(id) => {
                    if !p[id].swap(true, Ordering::AcqRel) {
                        let _ = tx.try_send(id);
                    }
                }
                None => {
                    m.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| port_err(event.name(), e))?;
        Ok(RemoteListener {
            _subscriber: subscriber,
            rx,
            pending,
            malformed,
        })
    }
}

/// The id a notification's payload carries: 8 bytes little-endian below `ids` (or none, for an
/// event of one id).
fn event_id(bytes: &[u8], ids: usize) -> Option<usize> {
    let id = match bytes.len() {
        0 if ids == 1 => 0,
        8 => usize::try_from(u64::from_le_bytes(bytes.try_into().ok()?)).ok()?,
        _ => return None,
    };
    (id < ids).then_some(id)
}

fn port_err(name: &str, e: impl std::fmt::Display) -> OpenError {
    OpenError::Port {
        service: name.to_string(),
        cause: e.to_string(),
    }
}

/// Whether a publisher has a subscriber on some other participant yet.
pub(super) fn matched(p: &zenoh::pubsub::Publisher<'static>) -> bool {
    p.matching_status().wait().map(|m| m.matching()).unwrap_or(false)
}

/// The writing end of a topic over Zenoh.
pub struct RemoteWriter<E> {
    publisher: Arc<zenoh::pubsub::Publisher<'static>>,
    /// The payload is put together here; Zenoh copies it on.
    bytes: RefCell<Vec<u8>>,
    /// Where `publish_with` lets its caller write the elements.
    elements: RefCell<Vec<E>>,
}

impl<E: Wire> RemoteWriter<E> {
    pub(super) fn put<H: Wire>(&self, topic: &str, header: &H, elements: &[E]) -> Result<(), SendError> {
        let mut buf = self.bytes.borrow_mut();
        buf.clear();
        buf.extend_from_slice(bytemuck::bytes_of(header));
        buf.extend_from_slice(bytemuck::cast_slice(elements));
        self.publisher.put(&buf[..]).wait().map_err(|e| SendError::Send {
            topic: topic.to_string(),
            cause: e.to_string(),
        })
    }

    /// Puts `len` elements that `fill` writes (after they are defaulted).
    pub(super) fn put_with<H: Wire>(
        &self,
        topic: &str,
        len: usize,
        header: &H,
        fill: impl FnOnce(&mut [E]),
    ) -> Result<(), SendError> {
        let mut elements = self.elements.borrow_mut();
        elements.clear();
        elements.resize(len, E::default());
        fill(&mut elements);
        self.put(topic, header, &elements)
    }

    pub(super) fn matched(&self) -> bool {
        matched(&self.publisher)
    }

    pub(super) fn probe(&self) -> std::sync::Weak<zenoh::pubsub::Publisher<'static>> {
        Arc::downgrade(&self.publisher)
    }
}

/// The sending end of an event over Zenoh.
pub struct RemoteNotifier {
    publisher: Arc<zenoh::pubsub::Publisher<'static>>,
    ids: usize,
}

impl RemoteNotifier {
    pub(super) fn notify(&self, event: &str, id: usize) -> Result<(), SendError> {
        if id >= self.ids {
            return Err(SendError::Send {
                topic: event.to_string(),
                cause: format!("event id {id} is out of range (the event has {} ids)", self.ids),
            });
        }
        self.publisher
            .put(&(id as u64).to_le_bytes()[..])
            .wait()
            .map_err(|e| SendError::Send {
                topic: event.to_string(),
                cause: e.to_string(),
            })
    }

    pub(super) fn matched(&self) -> bool {
        matched(&self.publisher)
    }

    pub(super) fn probe(&self) -> std::sync::Weak<zenoh::pubsub::Publisher<'static>> {
        Arc::downgrade(&self.publisher)
    }
}

/// What a reader's Zenoh thread counted.
#[derive(Default)]
struct Counts {
    /// Payloads that did not fit the topic: dropped.
    malformed: AtomicU64,
    /// Samples dropped from a full queue.
    overflowed: AtomicU64,
    /// The stamp of the latest arrival, plus one (0: none yet). The latest, not the largest: a
    /// writer's stamps only grow, and one forged far ahead must not make every wait end at once.
    newest: AtomicU64,
}

/// Turns payloads into samples on Zenoh's thread.
struct Sink<E: Wire, H: Wire> {
    tx: Sender<RemoteSample<E, H>>,
    rx: Receiver<RemoteSample<E, H>>,
    arrived: Sender<()>,
    pool: Arc<ArrayQueue<Vec<E>>>,
    max_len: usize,
    stamp: Option<Stamp<E, H>>,
    counts: Arc<Counts>,
}

impl<E: Wire, H: Wire> Sink<E, H> {
    fn take(&self, bytes: &[u8]) {
        let (hs, es) = (std::mem::size_of::<H>(), std::mem::size_of::<E>().max(1));
        let body = bytes.len().saturating_sub(hs);
        if bytes.len() < hs || body % es != 0 || body / es > self.max_len {
            self.counts.malformed.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let header: H = bytemuck::pod_read_unaligned(&bytes[..hs]);
        let mut elements = self.pool.pop().unwrap_or_default();
        elements.clear();
        // Zenoh's buffer need not be aligned for E: read element by element.
        elements.extend(bytes[hs..].chunks_exact(es).map(bytemuck::pod_read_unaligned::<E>));
        let stamp = self.stamp.map(|f| f(&header, &elements));
        let mut sample = RemoteSample {
            header,
            elements,
            pool: self.pool.clone(),
        };
        // A full queue drops its oldest sample, as iceoryx2's does.
        loop {
            match self.tx.try_send(sample) {
                Ok(()) => break,
                Err(TrySendError::Full(s)) => {
                    sample = s;
                    if self.rx.try_recv().is_ok() {
                        self.counts.overflowed.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
        if let Some(k) = stamp {
            self.counts.newest.store(k.saturating_add(1), Ordering::Release);
        }
        let _ = self.arrived.try_send(());
    }
}

/// A sample that came over Zenoh, in an aligned buffer that goes back to its reader's pool.
pub struct RemoteSample<E: Wire, H: Wire> {
    pub(super) header: H,
    pub(super) elements: Vec<E>,
    pool: Arc<ArrayQueue<Vec<E>>>,
}

impl<E: Wire, H: Wire> Drop for RemoteSample<E, H> {
    fn drop(&mut self) {
        let _ = self.pool.push(std::mem::take(&mut self.elements));
    }
}

/// The reading end of a topic over Zenoh.
pub struct RemoteReader<E: Wire, H: Wire> {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<RemoteSample<E, H>>,
    arrived: Receiver<()>,
    counts: Arc<Counts>,
}

impl<E: Wire, H: Wire> RemoteReader<E, H> {
    pub(super) fn try_receive(&self) -> Option<RemoteSample<E, H>> {
        self.rx.try_recv().ok()
    }

    /// Waits until a sample stamped `cycle` or later has arrived (it stays queued), at most until
    /// `deadline`; true when one has.
    pub(super) fn wait_through(&self, cycle: u64, deadline: Instant) -> bool {
        loop {
            if self.counts.newest.load(Ordering::Acquire) > cycle {
                return true;
            }
            let slice = (Instant::now() + Duration::from_millis(100)).min(deadline);
            if self.arrived.recv_deadline(slice).is_err() && Instant::now() >= deadline {
                return self.counts.newest.load(Ordering::Acquire) > cycle;
            }
            if crate::signals::stop_requested() {
                return false;
            }
        }
    }

    /// Payloads dropped because they did not fit the topic, and samples dropped from a full queue.
    pub(super) fn losses(&self) -> (u64, u64) {
        (
            self.counts.malformed.load(Ordering::Relaxed),
            self.counts.overflowed.load(Ordering::Relaxed),
        )
    }
}

/// The waiting end of an event over Zenoh.
pub struct RemoteListener {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<usize>,
    /// Which ids are queued in `rx` and not yet taken.
    pending: Arc<Vec<AtomicBool>>,
    /// Notifications whose payload was not an id of the event: dropped.
    malformed: Arc<AtomicU64>,
}

impl RemoteListener {
    fn take(&self, id: usize, f: &mut impl FnMut(usize)) {
        if let Some(p) = self.pending.get(id) {
            p.store(false, Ordering::Release);
        }
        f(id);
    }

    pub(super) fn try_wait(&self, mut f: impl FnMut(usize)) {
        while let Ok(id) = self.rx.try_recv() {
            self.take(id, &mut f);
        }
    }

    pub(super) fn wait(&self, timeout: Duration, mut f: impl FnMut(usize)) -> Result<(), ReceiveError> {
        match self.rx.recv_timeout(timeout) {
            Ok(id) => {
                self.take(id, &mut f);
                self.try_wait(f);
                Ok(())
            }
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => Err(ReceiveError::Wait {
                topic: "event".into(),
                cause: "the Zenoh subscriber is gone".into(),
            }),
        }
    }

    /// Notifications dropped for a payload that was not one of the event's ids.
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }
}
