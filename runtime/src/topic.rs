//! Typed topics: a service declared once (its name, element and header types, samples' length and
//! capacity, and where a sample says which cycle it belongs to), opened by writers and readers from
//! that one declaration. Every topic carries a slice of `#[repr(C)]` elements with a header, so a
//! grid, a scan and a single pose travel the same way; a one-element topic stands for a value.

use std::fmt::Debug;
use std::marker::PhantomData;

use iceoryx2::prelude::ZeroCopySend;

/// What an element or a header must be to travel zero-copy: plain old data of a fixed layout, with
/// no padding and no invalid bit patterns (`bytemuck::Pod`), so that it can also go as bytes.
pub trait Wire: Debug + Default + Copy + Send + Sync + ZeroCopySend + bytemuck::Pod + 'static {}
impl<T: Debug + Default + Copy + Send + Sync + ZeroCopySend + bytemuck::Pod + 'static> Wire for T {}

/// Capacity of a service, the same figures at every end that opens it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Publishers the service admits (notifiers, for an event).
    pub max_publishers: usize,
    /// Subscribers the service admits (listeners, for an event).
    pub max_subscribers: usize,
    /// Processes that may open the service.
    pub max_nodes: usize,
    /// Samples queued per subscriber.
    pub buffer: usize,
    /// Samples a subscriber holds at once.
    pub max_held: usize,
    /// Samples a publisher loans at once. With the others they size the publisher's shared memory:
    /// subscribers x (buffer + held) + loaned samples.
    pub max_loaned: usize,
}

impl Limits {
    /// Small samples a reader takes newest-first: it holds two while it checks for a newer one.
    pub const fn newest_first(buffer: usize, max_subscribers: usize) -> Self {
        Self {
            max_held: 2,
            max_subscribers,
            ..Self::one_to_one(buffer)
        }
    }

    /// One publisher, one subscriber holding at most one sample: buffer + 2 samples of shared memory.
    pub const fn one_to_one(buffer: usize) -> Self {
        Self {
            max_publishers: 1,
            max_subscribers: 1,
            max_nodes: 4,
            buffer,
            max_held: 1,
            max_loaned: 1,
        }
    }
}

/// The cycle a sample belongs to, read from its header or its elements.
pub type Stamp<E, H> = fn(&H, &[E]) -> u64;

/// A service: `[E]` samples of up to `max_len` elements with a header `H`.
pub struct Topic<E, H = ()> {
    name: String,
    max_len: usize,
    limits: Limits,
    stamp: Option<Stamp<E, H>>,
    _types: PhantomData<fn() -> (E, H)>,
}

impl<E, H> Clone for Topic<E, H> {
    fn clone(&self) -> Self {
        Self {
            name: self.name.clone(),
            max_len: self.max_len,
            limits: self.limits,
            stamp: self.stamp,
            _types: PhantomData,
        }
    }
}

impl<E: Wire, H: Wire> Topic<E, H> {
    /// A topic of samples of up to `max_len` elements, named `name` below the run's prefix.
    pub fn new(name: impl Into<String>, max_len: usize, limits: Limits) -> Self {
        Self {
            name: name.into(),
            max_len: max_len.max(1),
            limits,
            stamp: None,
            _types: PhantomData,
        }
    }

    /// A topic of one value per sample.
    pub fn single(name: impl Into<String>, limits: Limits) -> Self {
        Self::new(name, 1, limits)
    }

    /// Says where a sample's cycle is, for readers that keep to the lockstep rule.
    pub fn stamped(mut self, stamp: Stamp<E, H>) -> Self {
        self.stamp = Some(stamp);
        self
    }

    /// The name below the run prefix.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The most elements a sample holds (at least 1).
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// The service's capacity.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Where a sample's cycle is read, if the topic says (see `stamped`).
    pub fn stamp(&self) -> Option<Stamp<E, H>> {
        self.stamp
    }
}

/// An event service (a wake-up that carries at most an id) declared once.
#[derive(Debug, Clone)]
pub struct Event {
    name: String,
    limits: Limits,
    ids: usize,
}

impl Event {
    /// An event named `name` below the run prefix, whose notifications all carry id 0; of
    /// `limits`, only the publisher (notifier), subscriber (listener) and node counts apply.
    pub fn new(name: impl Into<String>, limits: Limits) -> Self {
        Self {
            name: name.into(),
            limits,
            ids: 1,
        }
    }

    /// Notifications carry ids `0..ids` (at least 1). An id notified before a listener waits is
    /// kept until it does, however often it came (iceoryx2: in the listener's shared memory), so
    /// it cannot be lost to a full queue.
    pub fn with_ids(mut self, ids: usize) -> Self {
        self.ids = ids.max(1);
        self
    }

    /// How many ids a notification may carry.
    pub fn ids(&self) -> usize {
        self.ids
    }

    /// The name below the run prefix.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The service's capacity.
    pub fn limits(&self) -> Limits {
        self.limits
    }
}
