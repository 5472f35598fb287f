//! The monitor: a participant that watches a run. It reads every node's observation (pose, detection
//! result) and estimate each cycle, runs the centralized filter they should approach (over all the
//! observations, with the independent tabulated motion model), and writes P_k, affinities, the
//! pictures and, when asked, the recording. In lockstep it works on cycle k − 1 while the nodes run
//! cycle k: everything of k − 1 is published by then.

mod monitor;
pub mod pictures;
pub mod record;
pub mod view;

pub use monitor::{EstimateSink, MonitorOptions, MonitorReport, run};

/// What stops the monitor.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(transparent)]
    Setup(#[from] asn_search::setup::SetupError),
    #[error(transparent)]
    Motion(#[from] asn_search::motion::MotionError),
    #[error(transparent)]
    Receive(#[from] asn_runtime::transport::ReceiveError),
    #[error(transparent)]
    Harness(#[from] asn_runtime::role::HarnessError),
    #[error("centralized filter: {0}")]
    Central(asn_search::grid::GridError),
    #[error("`monitor` is not among the run's participants")]
    NotAParticipant,
    /// A picture could not be drawn or written; the source is of its own type.
    #[error("a picture: {0}")]
    Picture(Box<dyn std::error::Error + Send + Sync>),
    /// The recording or the live view failed.
    #[error("the recording: {0}")]
    Recording(Box<dyn std::error::Error + Send + Sync>),
}

/// An error about a file, with the file: what a picture or the recording fails with.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct AtPath<E: std::error::Error + 'static> {
    pub path: std::path::PathBuf,
    #[source]
    pub source: E,
}

impl MonitorError {
    /// A picture's failure at `path`.
    pub fn picture<E: std::error::Error + Send + Sync + 'static>(path: &std::path::Path, source: E) -> Self {
        Self::Picture(Box::new(AtPath {
            path: path.to_path_buf(),
            source,
        }))
    }

    /// The recording's failure at `path`.
    pub fn recording<E: std::error::Error + Send + Sync + 'static>(path: &std::path::Path, source: E) -> Self {
        Self::Recording(Box::new(AtPath {
            path: path.to_path_buf(),
            source,
        }))
    }
}

asn_runtime::harness_errors!(MonitorError);
