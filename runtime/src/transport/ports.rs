//! The ports of a topic, over either iceoryx2 service type: writers write straight into a loaned
//! shared-memory sample, readers read the sample in place.

use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;

use super::remote::{RemoteListener, RemoteNotifier, RemoteReader, RemoteSample, RemoteWriter};
use super::{OpenError, ReceiveError, SendError};
use crate::topic::{Event, Limits, Stamp, Topic, Wire};

type Publisher<S, E, H> = iceoryx2::port::publisher::Publisher<S, [E], H>;
type Subscriber<S, E, H> = iceoryx2::port::subscriber::Subscriber<S, [E], H>;
type Sample<S, E, H> = iceoryx2::sample::Sample<S, [E], H>;

fn pubsub<S: Service, E: Wire, H: Wire>(
    node: &Node<S>,
    name: &ServiceName,
    limits: Limits,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, [E], H>, OpenError> {
    node.service_builder(name)
        .publish_subscribe::<[E]>()
        .user_header::<H>()
        .max_publishers(limits.max_publishers)
        .max_subscribers(limits.max_subscribers)
        .max_nodes(limits.max_nodes)
        .subscriber_max_buffer_size(limits.buffer)
        .subscriber_max_borrowed_samples(limits.max_held)
        .history_size(0)
        .open_or_create()
        .map_err(|e| OpenError::Service {
            service: name.to_string(),
            cause: format!("{e:?}"),
        })
}

fn port_err(name: &ServiceName, e: impl std::fmt::Debug) -> OpenError {
    OpenError::Port {
        service: name.to_string(),
        cause: format!("{e:?}"),
    }
}

pub(super) fn publisher<S: Service, E: Wire, H: Wire>(
    node: &Node<S>,
    name: &ServiceName,
    topic: &Topic<E, H>,
) -> Result<Publisher<S, E, H>, OpenError> {
    pubsub::<S, E, H>(node, name, topic.limits())?
        .publisher_builder()
        .initial_max_slice_len(topic.max_len())
        .max_loaned_samples(topic.limits().max_loaned)
        .create()
        .map_err(|e| port_err(name, e))
}

pub(super) fn subscriber<S: Service, E: Wire, H: Wire>(
    node: &Node<S>,
    name: &ServiceName,
    topic: &Topic<E, H>,
) -> Result<Subscriber<S, E, H>, OpenError> {
    pubsub::<S, E, H>(node, name, topic.limits())?
        .subscriber_builder()
        .buffer_size(topic.limits().buffer)
        .create()
        .map_err(|e| port_err(name, e))
}

fn event<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
    e: &Event,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, OpenError> {
    let limits = e.limits();
    node.service_builder(name)
        .event()
        .event_id_max_value(e.ids() - 1)
        .max_notifiers(limits.max_publishers)
        .max_listeners(limits.max_subscribers)
        .max_nodes(limits.max_nodes)
        .open_or_create()
        .map_err(|e| OpenError::Service {
            service: name.to_string(),
            cause: format!("{e:?}"),
        })
}

pub(super) fn notifier<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
    e: &Event,
) -> Result<iceoryx2::port::notifier::Notifier<S>, OpenError> {
    event(node, name, e)?
        .notifier_builder()
        .create()
        .map_err(|e| port_err(name, e))
}

pub(super) fn listener<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
    e: &Event,
) -> Result<iceoryx2::port::listener::Listener<S>, OpenError> {
    event(node, name, e)?
        .listener_builder()
        .create()
        .map_err(|e| port_err(name, e))
}

pub(super) enum AnyPublisher<E: Wire, H: Wire> {
    Ipc(Publisher<ipc::Service, E, H>),
    Local(Publisher<local::Service, E, H>),
    Remote(RemoteWriter<E>),
}

/// Runs `$body` with `$p` bound to the iceoryx2 port inside either variant, or `$remote` for Zenoh.
macro_rules! each {
    ($value:expr, $ty:ident, $p:ident => $body:expr, $r:ident => $remote:expr) => {
        match $value {
            $ty::Ipc($p) => $body,
            $ty::Local($p) => $body,
            $ty::Remote($r) => $remote,
        }
    };
}

/// A port that connects to the peers that appeared since it last looked (what its next send or
/// receive would do first).
pub(super) trait Connect {
    /// True when it could look.
    fn connect(&self) -> bool;
}

impl<E: Wire, H: Wire> Connect for AnyPublisher<E, H> {
    fn connect(&self) -> bool {
        use iceoryx2::port::update_connections::UpdateConnections;
        each!(self, AnyPublisher, p => p.update_connections().is_ok(), _r => true)
    }
}

impl<E: Wire, H: Wire> Connect for AnySubscriber<E, H> {
    fn connect(&self) -> bool {
        use iceoryx2::port::update_connections::UpdateConnections;
        each!(self, AnySubscriber, p => p.update_connections().is_ok(), _r => true)
    }
}

/// The writing end of a topic.
pub struct Writer<E: Wire, H: Wire = ()> {
    /// Shared with the transport's list of ports to connect (`Transport::update_connections`).
    port: Rc<AnyPublisher<E, H>>,
    topic: String,
    max_len: usize,
}

impl<E: Wire, H: Wire> Writer<E, H> {
    pub(super) fn of(port: Rc<AnyPublisher<E, H>>, topic: &Topic<E, H>) -> Self {
        Self {
            port,
            topic: topic.name().to_string(),
            max_len: topic.max_len(),
        }
    }

    fn fits(&self, len: usize) -> Result<(), SendError> {
        if len > self.max_len {
            return Err(SendError::TooLong {
                topic: self.topic.clone(),
                len,
                max: self.max_len,
            });
        }
        Ok(())
    }

    fn loan_err(&self, e: impl std::fmt::Debug) -> SendError {
        SendError::Loan {
            topic: self.topic.clone(),
            cause: format!("{e:?}"),
        }
    }

    fn send_err(&self, e: impl std::fmt::Debug) -> SendError {
        SendError::Send {
            topic: self.topic.clone(),
            cause: format!("{e:?}"),
        }
    }

    /// Sends `elements` with `header`: one copy, straight into the loaned shared-memory sample (or,
    /// over Zenoh, into the payload).
    pub fn publish(&self, header: H, elements: &[E]) -> Result<(), SendError> {
        self.fits(elements.len())?;
        each!(&*self.port, AnyPublisher, p => {
            let sample = p.loan_slice_uninit(elements.len()).map_err(|e| self.loan_err(e))?;
            let mut sample = sample.write_from_slice(elements);
            *sample.user_header_mut() = header;
            sample.send().map(|_| ()).map_err(|e| self.send_err(e))
        }, r => r.put(&self.topic, &header, elements))
    }

    /// Like `publish`, with the header made once the elements are written (a time stamp of the moment
    /// the sample is handed over).
    pub fn publish_stamped(&self, elements: &[E], header: impl FnOnce() -> H) -> Result<(), SendError> {
        self.fits(elements.len())?;
        each!(&*self.port, AnyPublisher, p => {
            let sample = p.loan_slice_uninit(elements.len()).map_err(|e| self.loan_err(e))?;
            let mut sample = sample.write_from_slice(elements);
            *sample.user_header_mut() = header();
            sample.send().map(|_| ()).map_err(|e| self.send_err(e))
        }, r => r.put(&self.topic, &header(), elements))
    }

    /// Connects to readers that appeared since the last send; true when it could look.
    pub fn update_connections(&self) -> bool {
        self.port.connect()
    }

    /// Whether a reader on another participant is connected: always, on iceoryx2 (its readers
    /// connect at the next send); over Zenoh, once a subscriber's declaration has come.
    pub fn matched(&self) -> bool {
        match &*self.port {
            AnyPublisher::Remote(r) => r.matched(),
            _ => true,
        }
    }

    /// Whether the topic goes over Zenoh.
    pub fn is_remote(&self) -> bool {
        matches!(*self.port, AnyPublisher::Remote(_))
    }

    /// Sends a sample of `len` elements that `fill` writes in place (after they are defaulted).
    pub fn publish_with(&self, len: usize, header: H, fill: impl FnOnce(&mut [E])) -> Result<(), SendError> {
        self.fits(len)?;
        each!(&*self.port, AnyPublisher, p => {
            let mut sample = p.loan_slice(len).map_err(|e| self.loan_err(e))?;
            fill(sample.payload_mut());
            *sample.user_header_mut() = header;
            sample.send().map(|_| ()).map_err(|e| self.send_err(e))
        }, r => r.put_with(&self.topic, len, &header, fill))
    }

    /// Sends one value (topics of single values).
    pub fn send(&self, value: E) -> Result<(), SendError> {
        self.publish(H::default(), std::slice::from_ref(&value))
    }
}

pub(super) enum AnySubscriber<E: Wire, H: Wire> {
    Ipc(Subscriber<ipc::Service, E, H>),
    Local(Subscriber<local::Service, E, H>),
    Remote(RemoteReader<E, H>),
}

/// A received sample, read in place from shared memory until it is dropped.
pub enum Received<E: Wire, H: Wire = ()> {
    /// A sample in shared memory between processes.
    Ipc(Sample<ipc::Service, E, H>),
    /// A sample from inside this process.
    Local(Sample<local::Service, E, H>),
    /// A sample that came over Zenoh, copied out of the network buffer.
    Remote(RemoteSample<E, H>),
}

impl<E: Wire, H: Wire> Received<E, H> {
    /// The sample's header.
    pub fn header(&self) -> &H {
        each!(self, Received, s => s.user_header(), r => &r.header)
    }

    /// The sample's elements, read in place.
    pub fn payload(&self) -> &[E] {
        each!(self, Received, s => s.payload(), r => &r.elements)
    }

    /// The first element (topics of single values).
    pub fn value(&self) -> Option<&E> {
        self.payload().first()
    }
}

/// The reading end of a topic.
pub struct Reader<E: Wire, H: Wire = ()> {
    /// Shared with the transport's list of ports to connect.
    port: Rc<AnySubscriber<E, H>>,
    topic: String,
}

impl<E: Wire, H: Wire> Reader<E, H> {
    pub(super) fn of(port: Rc<AnySubscriber<E, H>>, topic: &Topic<E, H>) -> Self {
        Self {
            port,
            topic: topic.name().to_string(),
        }
    }

    /// The next queued sample, if any.
    pub fn receive(&self) -> Result<Option<Received<E, H>>, ReceiveError> {
        let err = |e| ReceiveError::Receive {
            topic: self.topic.clone(),
            cause: format!("{e:?}"),
        };
        match &*self.port {
            AnySubscriber::Ipc(s) => s.receive().map(|o| o.map(Received::Ipc)).map_err(err),
            AnySubscriber::Local(s) => s.receive().map(|o| o.map(Received::Local)).map_err(err),
            AnySubscriber::Remote(r) => Ok(r.try_receive().map(Received::Remote)),
        }
    }

    /// Over Zenoh, waits until a sample stamped `cycle` or later has come (it stays queued), for at
    /// most `timeout` or until a stop is asked for; true when one has. On iceoryx2 the lockstep
    /// barrier already ordered every send before the tick, so this returns true at once.
    pub fn wait_through(&self, cycle: u64, timeout: Duration) -> bool {
        match &*self.port {
            AnySubscriber::Remote(r) => r.wait_through(cycle, Instant::now() + timeout),
            _ => true,
        }
    }

    /// Over Zenoh: payloads dropped because they did not fit the topic, and samples dropped from a
    /// full queue (iceoryx2 reports neither: its samples are typed, its queue overflows quietly).
    pub fn losses(&self) -> (u64, u64) {
        match &*self.port {
            AnySubscriber::Remote(r) => r.losses(),
            _ => (0, 0),
        }
    }
}

/// The lockstep rule, written once: a sample sent in cycle k is read in cycle k+1 or later, whatever
/// the OS scheduling. A sample of the current cycle (or later) is held back for its turn, so a run
/// reads the same samples in the same cycles every time.
pub struct CycleReader<E: Wire, H: Wire = ()> {
    reader: Reader<E, H>,
    held: Option<Received<E, H>>,
    stamp: Stamp<E, H>,
    /// Samples dropped for a stamp beyond `MAX_LEAD_CYCLES`.
    beyond_horizon: u64,
}

/// How far past its reader's cycle a sample may be stamped and still be held for its turn. The
/// followers of one lockstep run stay within a few cycles of each other; a sample stamped further
/// ahead came from no honest writer, and held it would stall every sample queued behind it.
pub const MAX_LEAD_CYCLES: u64 = 64;

impl<E: Wire, H: Wire> CycleReader<E, H> {
    pub(super) fn new(reader: Reader<E, H>, stamp: Stamp<E, H>) -> Self {
        Self {
            reader,
            held: None,
            stamp,
            beyond_horizon: 0,
        }
    }

    /// Samples dropped because they were stamped more than `MAX_LEAD_CYCLES` past the reader's cycle.
    pub fn beyond_horizon(&self) -> u64 {
        self.beyond_horizon
    }

    /// The cycle a sample belongs to.
    pub fn cycle_of(&self, s: &Received<E, H>) -> u64 {
        (self.stamp)(s.header(), s.payload())
    }

    /// The next sample from a cycle before `cycle`, oldest first; None once the queue holds no more
    /// (a later one stays held).
    pub fn next_before(&mut self, cycle: u64) -> Result<Option<Received<E, H>>, ReceiveError> {
        loop {
            let sample = match self.held.take() {
                Some(s) => s,
                None => match self.reader.receive()? {
                    Some(s) => s,
                    None => return Ok(None),
                },
            };
            let stamped = self.cycle_of(&sample);
            if stamped > cycle.saturating_add(MAX_LEAD_CYCLES) {
                self.beyond_horizon += 1;
                continue;
            }
            if stamped >= cycle {
                self.held = Some(sample);
                return Ok(None);
            }
            return Ok(Some(sample));
        }
    }

    /// The next sample of any cycle (wall-clock runs, where nothing is held back).
    pub fn next_any(&mut self) -> Result<Option<Received<E, H>>, ReceiveError> {
        match self.held.take() {
            Some(s) => Ok(Some(s)),
            None => self.reader.receive(),
        }
    }

    /// Over Zenoh, waits until a sample of `cycle` or later has come (see `Reader::wait_through`).
    pub fn wait_through(&self, cycle: u64, timeout: Duration) -> bool {
        self.held.as_ref().is_some_and(|s| self.cycle_of(s) >= cycle) || self.reader.wait_through(cycle, timeout)
    }

    /// The reader underneath (for its counts).
    pub fn reader(&self) -> &Reader<E, H> {
        &self.reader
    }

    /// The samples of exactly cycle `cycle`, in order: older ones are dropped unread.
    pub fn next_of(&mut self, cycle: u64) -> Result<Option<Received<E, H>>, ReceiveError> {
        while let Some(s) = self.next_before(cycle + 1)? {
            if self.cycle_of(&s) == cycle {
                return Ok(Some(s));
            }
        }
        Ok(None)
    }
}

/// The sending end of an event (a wake-up).
pub enum Notifier {
    /// Between processes.
    Ipc(Box<iceoryx2::port::notifier::Notifier<ipc::Service>>),
    /// Inside this process.
    Local(Box<iceoryx2::port::notifier::Notifier<local::Service>>),
    /// Over Zenoh, with the event's name for errors.
    Remote(RemoteNotifier, String),
}

impl Notifier {
    /// Wakes every listener with id 0; returns how many there are (listeners elsewhere are not
    /// counted: 1).
    pub fn notify(&self) -> Result<usize, SendError> {
        self.notify_id(0)
    }

    /// Wakes every listener with `id` (below the event's `ids`); returns how many there are.
    pub fn notify_id(&self, id: usize) -> Result<usize, SendError> {
        let err = |e| SendError::Send {
            topic: "event".into(),
            cause: format!("{e:?}"),
        };
        match self {
            Notifier::Ipc(n) => n.notify_with_custom_event_id(EventId::new(id)).map_err(err),
            Notifier::Local(n) => n.notify_with_custom_event_id(EventId::new(id)).map_err(err),
            Notifier::Remote(n, name) => n.notify(name, id).map(|()| 1),
        }
    }

    /// Connects to listeners that appeared since the last notification (what the next one would
    /// do first).
    pub fn update_connections(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        match self {
            Notifier::Ipc(n) => drop(n.update_connections()),
            Notifier::Local(n) => drop(n.update_connections()),
            Notifier::Remote(..) => {}
        }
    }

    /// Whether a listener on another participant is connected (always, on iceoryx2).
    pub fn matched(&self) -> bool {
        match self {
            Notifier::Remote(n, _) => n.matched(),
            _ => true,
        }
    }
}

/// The waiting end of an event.
pub enum Listener {
    /// Between processes; with the event's full service name, for errors.
    Ipc(Box<iceoryx2::port::listener::Listener<ipc::Service>>, String),
    /// Inside this process; with the event's full service name, for errors.
    Local(Box<iceoryx2::port::listener::Listener<local::Service>>, String),
    /// Over Zenoh.
    Remote(RemoteListener),
}

impl Listener {
    /// Takes the notifications that came, without waiting; true when there was one.
    pub fn try_wait(&self) -> Result<bool, ReceiveError> {
        let mut any = false;
        self.try_wait_ids(|_| any = true)?;
        Ok(any)
    }

    /// Waits for at most `timeout`; true when at least one notification came. A wait cut short by a
    /// signal (SIGCONT after SIGSTOP or Ctrl-Z, a debugger attaching) is a spurious wake-up: false,
    /// and the caller checks whether a stop was asked for.
    pub fn wait(&self, timeout: Duration) -> Result<bool, ReceiveError> {
        let mut any = false;
        self.wait_ids(timeout, |_| any = true)?;
        Ok(any)
    }

    /// Notifications dropped for a payload that was not one of the event's ids (over Zenoh; an
    /// iceoryx2 notifier cannot send one).
    pub fn malformed(&self) -> u64 {
        match self {
            Listener::Remote(l) => l.malformed(),
            _ => 0,
        }
    }

    /// Calls `f` with each id notified since the last wait, without waiting: once each from
    /// iceoryx2; over Zenoh an id notified again while it was being taken may come twice.
    pub fn try_wait_ids(&self, mut f: impl FnMut(usize)) -> Result<(), ReceiveError> {
        let (result, topic) = match self {
            Listener::Ipc(l, t) => (l.try_wait(|a| f(a.id.as_value())), t),
            Listener::Local(l, t) => (l.try_wait(|a| f(a.id.as_value())), t),
            Listener::Remote(l) => {
                l.try_wait(f);
                return Ok(());
            }
        };
        wait_result(result, topic)
    }

    /// As `try_wait_ids`, once at least one notification came or `timeout` passed (or a signal).
    pub fn wait_ids(&self, timeout: Duration, mut f: impl FnMut(usize)) -> Result<(), ReceiveError> {
        let (result, topic) = match self {
            Listener::Ipc(l, t) => (l.timed_wait(|a| f(a.id.as_value()), timeout), t),
            Listener::Local(l, t) => (l.timed_wait(|a| f(a.id.as_value()), timeout), t),
            Listener::Remote(l) => return l.wait(timeout, f),
        };
        wait_result(result, topic)
    }
}

fn wait_result(result: Result<u64, ListenerWaitError>, topic: &str) -> Result<(), ReceiveError> {
    match result {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(ReceiveError::Wait {
            topic: topic.to_string(),
            cause: format!("{e:?}"),
        }),
    }
}
