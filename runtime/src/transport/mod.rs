//! Typed topics under one naming scheme: `asn/<run>/<what>`. Every process of a run shares the run's
//! prefix, so runs (and parallel tests) never see each other's services. On one host a topic is an
//! iceoryx2 service, of the service type `Backend` says: `Ipc` between processes, `Local` inside one
//! process (unit tests run a whole pipeline that way). A topic whose ends run on different hosts
//! goes over Zenoh instead, as the participant's `Placement` says. Stages see only `Writer` and
//! `Reader`, whatever carries them.

mod ports;
mod remote;
mod secure;
mod upkeep;

use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::domain::Domain;
use crate::topic::{Event, Topic, Wire};

pub use ports::{CycleReader, Listener, MAX_LEAD_CYCLES, Notifier, Reader, Received, Writer};
pub use remote::{Placement, RemoteConfig};
pub use secure::{Grant, LinkSecurity, is_loopback_endpoint};
pub use upkeep::{PrepareError, Prepared, nodes_under, prepare_domain, remove_stale_resources};

/// Which iceoryx2 service type carries the topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// Shared memory between the processes of one host (asn's runs).
    #[default]
    Ipc,
    /// Inside one process, single-threaded (unit tests of a whole pipeline).
    Local,
}

/// Opening a topic's service or one of its ports failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// iceoryx2 refuses a node or service name; holds the full name.
    #[error("`{0}` is not a name iceoryx2 accepts")]
    Name(String),
    /// The domain's iceoryx2 configuration could not be made.
    #[error("the domain: {0}")]
    Domain(#[from] crate::domain::DomainError),
    /// iceoryx2 could not create the participant's node.
    #[error("cannot create the iceoryx2 node `{name}`: {cause}")]
    Node {
        /// The node's full name, `<run_prefix>/<participant>`.
        name: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
    /// The service could not be opened or created, or a topic without a stamp was given to
    /// `cycle_reader`.
    #[error("cannot open the service `{service}`: {cause}")]
    Service {
        /// The service's name.
        service: String,
        /// Why, as iceoryx2's debug text or in words.
        cause: String,
    },
    /// The Zenoh session could not be opened (its configuration, or its endpoints).
    #[error("cannot open the Zenoh session: {0}")]
    Remote(String),
    /// Some topics over Zenoh had no reader connected in time.
    #[error("no reader connected over Zenoh to: {0}")]
    Unmatched(String),
    /// A publisher, subscriber, notifier or listener could not be created.
    #[error("cannot open a port of `{service}`: {cause}")]
    Port {
        /// The service's full name.
        service: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
}

/// Sending a sample failed.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// More elements than a sample of the topic holds.
    #[error("`{topic}`: {len} elements do not fit a sample of at most {max}")]
    TooLong {
        /// The topic's name.
        topic: String,
        /// Elements given.
        len: usize,
        /// The topic's `max_len`.
        max: usize,
    },
    /// iceoryx2 gave no shared-memory sample to write into.
    #[error("`{topic}`: cannot loan a sample: {cause}")]
    Loan {
        /// The topic's name.
        topic: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
    /// A sample, or an event's notification, could not be delivered.
    #[error("`{topic}`: cannot send: {cause}")]
    Send {
        /// The topic's name (`event` for a notification).
        topic: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
}

/// Receiving a sample, or waiting for an event, failed.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// Taking a sample from the queue failed.
    #[error("`{topic}`: cannot receive: {cause}")]
    Receive {
        /// The topic's name.
        topic: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
    /// Waiting on an event failed (a signal cutting the wait short is not an error).
    #[error("`{topic}`: cannot wait: {cause}")]
    Wait {
        /// The event's full service name.
        topic: String,
        /// iceoryx2's error, as debug text.
        cause: String,
    },
}

/// Quiet iceoryx2 by default (its "no config file" notice is noise for users); `IOX2_LOG_LEVEL`
/// still overrides.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// iceoryx2's settings for asn's processes in `domain`.
fn config_of(domain: &Domain) -> Result<Config, OpenError> {
    let mut config = domain.iceoryx2_config(Config::default())?;
    // Room for connections of publishers that went away while their samples were still held. The
    // default (128) costs each subscriber half a megabyte of heap; our subscribers hold at most
    // two samples and publishers live as long as the run.
    config.defaults.publish_subscribe.subscriber_expired_connection_buffer = 4;
    // Each process checking every other node's liveness when it is born, opens a service or dies
    // makes a thousand-node start quadratic. These settings are this domain's alone (asn's own
    // processes); the launcher removes what dead nodes of the domain left, once before and once
    // after a run.
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    Ok(config)
}

fn create_node<S: iceoryx2::service::Service>(config: &Config, name: &NodeName) -> Result<Node<S>, OpenError> {
    NodeBuilder::new()
        .config(config)
        .name(name)
        // The process decides how to stop; iceoryx2 should not swallow Ctrl-C for it.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| OpenError::Node {
            name: name.to_string(),
            cause: format!("{e:?}"),
        })
}

enum AnyNode {
    Ipc(Node<ipc::Service>),
    Local(Node<local::Service>),
}

/// One participant's iceoryx2 node and the run prefix it names services under, and its Zenoh
/// session when some of its topics go to other hosts.
pub struct Transport {
    node: AnyNode,
    prefix: String,
    config: Config,
    remote: Option<remote::Remote>,
    /// The remote writers and notifiers, for `wait_matched`.
    remote_ports: std::sync::Mutex<Vec<(String, RemotePort)>>,
    /// Every iceoryx2 writer and reader opened here, for `update_connections`.
    ports: std::cell::RefCell<Vec<std::rc::Weak<dyn ports::Connect>>>,
}

/// A writer or notifier over Zenoh, as `wait_matched` asks it.
type RemotePort = Box<dyn Fn() -> Option<bool> + Send>;

impl Transport {
    /// The node of `participant` in the run `run_prefix`, in `domain`, between processes.
    pub fn new(domain: &Domain, run_prefix: &str, participant: &str) -> Result<Self, OpenError> {
        Self::with_backend(domain, run_prefix, participant, Backend::Ipc)
    }

    /// The node of `participant` over the chosen iceoryx2 service type.
    pub fn with_backend(
        domain: &Domain,
        run_prefix: &str,
        participant: &str,
        backend: Backend,
    ) -> Result<Self, OpenError> {
        init_logging();
        let full = format!("{run_prefix}/{participant}");
        let name = NodeName::new(&full).map_err(|_| OpenError::Name(full.clone()))?;
        let config = config_of(domain)?;
        let node = match backend {
            Backend::Ipc => AnyNode::Ipc(create_node(&config, &name)?),
            Backend::Local => AnyNode::Local(create_node(&config, &name)?),
        };
        Ok(Self {
            node,
            prefix: run_prefix.to_string(),
            config,
            remote: None,
            remote_ports: std::sync::Mutex::new(Vec::new()),
            ports: std::cell::RefCell::new(Vec::new()),
        })
    }

    /// The node of `participant` between processes, with a Zenoh session for the topics that
    /// `remote.placement` sends to other hosts (none is opened when it sends none).
    pub fn with_remote(
        domain: &Domain,
        run_prefix: &str,
        participant: &str,
        remote: &RemoteConfig,
    ) -> Result<Self, OpenError> {
        let mut t = Self::new(domain, run_prefix, participant)?;
        if !remote.placement.is_local() {
            t.remote = Some(remote::Remote::open(remote, run_prefix, participant)?);
        }
        Ok(t)
    }

    /// The Zenoh session, if the topic or event `name` goes over it.
    fn remote_for(&self, name: &str) -> Option<&remote::Remote> {
        self.remote.as_ref().filter(|r| r.placement.is_remote(name))
    }

    fn track(&self, name: &str, port: RemotePort) {
        if let Ok(mut v) = self.remote_ports.lock() {
            v.push((name.to_string(), port));
        }
    }

    /// Waits until every writer and notifier over Zenoh has a reader connected (a sample sent
    /// before the reader's declaration arrived would be lost), for at most `timeout` or until a stop
    /// is asked for. iceoryx2's ports need no wait: their readers connect at the next send.
    pub fn wait_matched(&self, timeout: std::time::Duration) -> Result<(), OpenError> {
        let until = std::time::Instant::now() + timeout;
        loop {
            let unmatched: Vec<String> = match self.remote_ports.lock() {
                Ok(v) => v
                    .iter()
                    .filter(|(_, m)| m() == Some(false))
                    .map(|(n, _)| n.clone())
                    .collect(),
                Err(_) => Vec::new(),
            };
            if unmatched.is_empty() || crate::signals::stop_requested() {
                return Ok(());
            }
            if std::time::Instant::now() >= until {
                return Err(OpenError::Unmatched(unmatched.join(", ")));
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    }

    fn service_name(&self, what: &str) -> Result<ServiceName, OpenError> {
        let full = format!("{}/{what}", self.prefix);
        ServiceName::new(&full).map_err(|_| OpenError::Name(full))
    }

    /// The writer of `topic`.
    pub fn writer<E: Wire, H: Wire>(&self, topic: &Topic<E, H>) -> Result<Writer<E, H>, OpenError> {
        use ports::AnyPublisher as P;
        if let Some(r) = self.remote_for(topic.name()) {
            let w = r.writer(topic)?;
            let probe = w.probe();
            self.track(
                topic.name(),
                Box::new(move || probe.upgrade().map(|p| remote::matched(&p))),
            );
            return Ok(Writer::of(std::rc::Rc::new(P::Remote(w)), topic));
        }
        let name = self.service_name(topic.name())?;
        let port = std::rc::Rc::new(match &self.node {
            AnyNode::Ipc(n) => P::Ipc(ports::publisher(n, &name, topic)?),
            AnyNode::Local(n) => P::Local(ports::publisher(n, &name, topic)?),
        });
        self.keep(&port);
        Ok(Writer::of(port, topic))
    }

    /// Lists an iceoryx2 port for `update_connections` (Zenoh's connect by themselves), and forgets
    /// the closed ones (links re-formed while the run goes on).
    fn keep<P: ports::Connect + 'static>(&self, port: &std::rc::Rc<P>) {
        let mut ports = self.ports.borrow_mut();
        ports.retain(|w| w.strong_count() > 0);
        let weak = std::rc::Rc::downgrade(port);
        ports.push(weak);
    }

    /// Connects every writer and reader opened here to the peers that appeared since, as their
    /// next send or receive would: a participant waiting for its first cycle calls it, so that a
    /// thousand of them do not all make their connections in the first cycle (each makes files in
    /// the one shared-memory directory, whose lock they then queue on). Drops the closed ones.
    pub fn update_connections(&self) {
        self.ports.borrow_mut().retain(|w| match w.upgrade() {
            Some(p) => {
                p.connect();
                true
            }
            None => false,
        });
    }

    /// A reader of `topic`.
    pub fn reader<E: Wire, H: Wire>(&self, topic: &Topic<E, H>) -> Result<Reader<E, H>, OpenError> {
        use ports::AnySubscriber as S;
        if let Some(r) = self.remote_for(topic.name()) {
            return Ok(Reader::of(std::rc::Rc::new(S::Remote(r.reader(topic)?)), topic));
        }
        let name = self.service_name(topic.name())?;
        let port = std::rc::Rc::new(match &self.node {
            AnyNode::Ipc(n) => S::Ipc(ports::subscriber(n, &name, topic)?),
            AnyNode::Local(n) => S::Local(ports::subscriber(n, &name, topic)?),
        });
        self.keep(&port);
        Ok(Reader::of(port, topic))
    }

    /// A reader of `topic` that keeps to the lockstep rule (see `CycleReader`); the topic must say
    /// where its samples' cycle is.
    pub fn cycle_reader<E: Wire, H: Wire>(&self, topic: &Topic<E, H>) -> Result<CycleReader<E, H>, OpenError> {
        let stamp = topic.stamp().ok_or_else(|| OpenError::Service {
            service: topic.name().to_string(),
            cause: "the topic does not say where its samples' cycle is".into(),
        })?;
        Ok(CycleReader::new(self.reader(topic)?, stamp))
    }

    /// A notifier of `event`, to wake its listeners.
    pub fn notifier(&self, event: &Event) -> Result<Notifier, OpenError> {
        if let Some(r) = self.remote_for(event.name()) {
            let n = r.notifier(event)?;
            let probe = n.probe();
            self.track(
                event.name(),
                Box::new(move || probe.upgrade().map(|p| remote::matched(&p))),
            );
            return Ok(Notifier::Remote(n, event.name().to_string()));
        }
        let name = self.service_name(event.name())?;
        match &self.node {
            AnyNode::Ipc(n) => ports::notifier(n, &name, event).map(|p| Notifier::Ipc(Box::new(p))),
            AnyNode::Local(n) => ports::notifier(n, &name, event).map(|p| Notifier::Local(Box::new(p))),
        }
    }

    /// A listener of `event`, to wait for its notifications.
    pub fn listener(&self, event: &Event) -> Result<Listener, OpenError> {
        if let Some(r) = self.remote_for(event.name()) {
            return Ok(Listener::Remote(r.listener(event)?));
        }
        let name = self.service_name(event.name())?;
        match &self.node {
            AnyNode::Ipc(n) => ports::listener(n, &name, event).map(|l| Listener::Ipc(Box::new(l), name.to_string())),
            AnyNode::Local(n) => {
                ports::listener(n, &name, event).map(|l| Listener::Local(Box::new(l), name.to_string()))
            }
        }
    }

    /// The run prefix every service of this transport is named under.
    pub fn run_prefix(&self) -> &str {
        &self.prefix
    }

    /// Full names of the live iceoryx2 nodes of this transport's domain (every run in it).
    pub fn alive_nodes(&self) -> Vec<String> {
        let mut names = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = &state
                && let Some(name) = view.details().as_ref().map(|d| d.name().to_string())
            {
                names.push(name);
            }
            CallbackProgression::Continue
        });
        names.sort();
        names
    }

    /// What tells which of this run's participants died, to keep apart from the transport.
    pub fn peer_watch(&self) -> Result<PeerWatch, OpenError> {
        Ok(PeerWatch {
            config: matches!(self.node, AnyNode::Ipc(_)).then(|| self.config.clone()),
            prefix: format!("{}/", self.prefix),
            remote: self.remote.as_ref().map(|r| r.watch()).transpose()?,
            seen: Default::default(),
            missing: Default::default(),
        })
    }
}

/// Sees this run's participants whose process died: on this host by iceoryx2's dead-node detection,
/// on others by their Zenoh liveliness token vanishing.
pub struct PeerWatch {
    config: Option<Config>,
    prefix: String,
    remote: Option<remote::RemoteWatch>,
    /// Participants of this host once seen alive: one not listed alive in two looks in a row is
    /// dead too (another run of the domain may have cleaned up after it already); the second look
    /// keeps a passing state from counting.
    seen: std::cell::RefCell<std::collections::HashSet<String>>,
    missing: std::cell::RefCell<std::collections::HashSet<String>>,
}

impl PeerWatch {
    /// Names (after the run prefix) of the participants whose process died.
    pub fn dead(&self) -> Vec<String> {
        let mut dead = self.remote.as_ref().map(|r| r.gone()).unwrap_or_default();
        let Some(config) = &self.config else {
            return dead;
        };
        let mut alive = std::collections::HashSet::new();
        let ours = |details: Option<&iceoryx2::node::NodeDetails>| {
            let name = details?.name().to_string();
            name.strip_prefix(&self.prefix).map(str::to_string)
        };
        let listed = Node::<ipc::Service>::list(config, |state| {
            match &state {
                NodeState::Dead(view) => dead.extend(ours(view.details().as_ref())),
                NodeState::Alive(view) => alive.extend(ours(view.details().as_ref())),
                _ => {}
            }
            CallbackProgression::Continue
        });
        if let (Ok(mut seen), Ok(mut missing)) = (self.seen.try_borrow_mut(), self.missing.try_borrow_mut())
            && listed.is_ok()
        {
            let now: std::collections::HashSet<String> = seen
                .iter()
                .filter(|n| !alive.contains(*n) && !dead.contains(*n))
                .cloned()
                .collect();
            dead.extend(now.intersection(&missing).cloned());
            *missing = now;
            seen.extend(alive.iter().cloned());
        }
        // A new process of a participant (restarted) is alive whatever its dead one left.
        dead.retain(|n| !alive.contains(n));
        dead
    }

    /// This watch looking on a thread of its own at nice 10, every `every` or, when a look costs
    /// more than a tenth of that in CPU, ten looks' CPU time (at most a tenth of a core; CPU, not
    /// wall time, so that waiting for a busy core does not stretch the pause). Listing a thousand
    /// participants' nodes takes 0.2–0.5 s here: on a cycle of the wall clock that made ticks late,
    /// and looking every four looks' time took up to a fifth of a core from the nodes.
    pub fn in_background(self, every: Duration) -> std::io::Result<BackgroundPeerWatch> {
        let latest = Arc::new(Mutex::new((Vec::new(), std::time::Instant::now())));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, s) = (latest.clone(), stop.clone());
        let thread = std::thread::Builder::new().name("peer-watch".into()).spawn(move || {
            crate::rt::as_background();
            let cpu = || {
                nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
                    .map(Duration::from)
                    .unwrap_or_default()
            };
            while !s.load(Ordering::Relaxed) {
                let (began, cpu0) = (std::time::Instant::now(), cpu());
                let dead = self.dead();
                if let Ok(mut g) = l.lock() {
                    *g = (dead, began);
                }
                std::thread::park_timeout(every.max(10 * cpu().saturating_sub(cpu0)));
            }
        })?;
        Ok(BackgroundPeerWatch {
            latest,
            stop,
            thread: Some(thread),
        })
    }
}

/// A `PeerWatch` on its own thread: `dead` answers at once, with its last look.
pub struct BackgroundPeerWatch {
    latest: Arc<Mutex<(Vec<String>, std::time::Instant)>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BackgroundPeerWatch {
    /// Names (after the run prefix) of the participants whose process had died at the last look,
    /// and when that look began (before the first: when the watch started, and none).
    pub fn dead(&self) -> (Vec<String>, std::time::Instant) {
        match self.latest.lock() {
            Ok(g) => g.clone(),
            Err(_) => (Vec::new(), std::time::Instant::now()),
        }
    }
}

impl Drop for BackgroundPeerWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topic::Topic;

    #[test]
    fn ports_are_kept_for_connecting_until_they_are_closed() {
        let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
        let run = format!("asn-test/connect-{}", std::process::id());
        let t = Transport::with_backend(&domain, &run, "p", Backend::Local).unwrap_or_else(|e| panic!("{e}"));
        let topic = Topic::<u64>::single("values", crate::topic::Limits::one_to_one(4));
        let w = t.writer(&topic).unwrap_or_else(|e| panic!("{e}"));
        let r = t.reader(&topic).unwrap_or_else(|e| panic!("{e}"));
        t.update_connections();
        assert_eq!(t.ports.borrow().len(), 2);
        drop(w);
        t.update_connections();
        assert_eq!(t.ports.borrow().len(), 1);
        // The reader still works after being connected from the list.
        assert!(r.receive().is_ok());
    }
}
