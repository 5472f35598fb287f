//! asn-runtime: fixed-rate cyclic execution for multi-process robot software, over iceoryx2 shared
//! memory. It knows nothing about search: a process is a [`Participant`] that runs an [`Executor`]'s
//! [`Stage`]s on a [`CycleClock`] (wall clock, lockstep, or a mock), and stages talk through typed
//! [`Topic`]s read and written zero-copy. The launcher starts a run's processes and stops them all.
//!
//! `use asn_runtime::prelude::*` brings what a stage needs; `examples/pipeline.rs` is a
//! two-process pipeline to start from.

#![warn(missing_docs)]

pub mod checkpoint;
pub mod clock;
pub mod domain;
pub mod done;
pub mod host;
pub mod latency;
pub mod launcher;
pub mod lockstep;
pub mod log;
pub mod membership;
pub mod metrics;
pub mod netns;
pub mod output;
pub mod participant;
pub mod role;
#[doc(hidden)]
pub use serde_json as __serde_json;
pub mod rt;
pub mod signals;
pub mod stage;
pub mod topic;
pub mod transport;
pub mod watchdog;

pub use clock::{CycleClock, MockClock, Wakeup, WallClock};
pub use domain::Domain;
pub use latency::{LatencyHistogram, LatencySummary};
pub use lockstep::{LockstepDriver, LockstepFollower};
pub use participant::{Participant, ParticipantReport};
pub use signals::Stop;
pub use stage::{CycleInfo, Executor, Stage, StageError};
pub use topic::{Event, Limits, Topic};
pub use transport::{Backend, CycleReader, Reader, Received, Transport, Writer};

/// What implementing a stage and wiring a participant takes, without importing iceoryx2.
pub mod prelude {
    pub use crate::clock::{CycleClock, MockClock, WallClock};
    pub use crate::domain::Domain;
    pub use crate::lockstep::{LockstepDriver, LockstepFollower};
    pub use crate::participant::Participant;
    pub use crate::signals::Stop;
    pub use crate::stage::{CycleInfo, Executor, Stage, StageError};
    pub use crate::topic::{Event, Limits, Topic, Wire};
    pub use crate::transport::{CycleReader, Reader, Received, Transport, Writer};
    /// Derives the marker a type needs to travel in shared memory (`#[repr(C)]` types only).
    pub use iceoryx2::prelude::ZeroCopySend;
}

/// `println!` that never panics: on a closed stdout (`asn run | head`) the line is dropped.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stdout(), $($t)*);
    }};
}

/// `eprintln!` that never panics.
#[macro_export]
macro_rules! errln {
    ($($t:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stderr(), $($t)*);
    }};
}
