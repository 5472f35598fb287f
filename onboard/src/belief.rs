//! What the stages of a node share, passed explicitly from one to the next.

use std::sync::Arc;

use asn_runtime::stage::CycleEvent;
use asn_search::grid::DensityGrid;
use asn_world::Pose2;
use crossbeam::queue::ArrayQueue;

/// The node's knowledge of the target and of itself after a stage.
pub struct Belief {
    /// The estimate: a pseudo-PDF of where the undetected target is.
    pub grid: DensityGrid,
    /// Next cycle's prior, predicted once by planning (it scores headings on it) and taken by fusion.
    pub prediction: Prediction,
    /// Where the robot is, as its localisation last said.
    pub pose: Pose2,
    /// Whether this cycle's scan showed a moving person.
    pub detected: bool,
}

/// The estimate predicted one step ahead, and the cycle it is the prior of.
pub struct Prediction {
    pub grid: DensityGrid,
    pub for_cycle: Option<u64>,
}

/// What communication leaves for telemetry: the channels' state and the traffic so far.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct LinkSummary {
    /// The smallest Hellinger affinity between the estimate and a channel estimate (0: all agree).
    pub affinity_to_channel_min: f64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
}

/// What the node counts over a run, for its report.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Tally {
    pub first_detection_cycle: Option<u64>,
    /// Messages from other processes that failed their checks (dropped, never fused), by reason.
    pub security: crate::security::Security,
    /// Detections the estimate could not take (no mass where the person was seen).
    pub unfused_detections: u64,
    pub team_messages_sent: u64,
    pub team_bytes_sent: u64,
    /// Teammates whose position reached this node through the tree.
    pub teammates_known: usize,
    /// Lockstep cycles that started without a neighbour's frame of the cycle before (a transport
    /// that failed to deliver in time).
    pub frames_late: u64,
    /// The stop command (speed 0) went to the robot at the end.
    #[serde(skip)]
    pub stop_sent: bool,
}

/// What the links and their radios did over a run (the node's report).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Traffic {
    /// Grid messages handed to the radio, first sends.
    pub grids_sent: u64,
    /// Passes (the turn, no grid) handed to the radio.
    pub passes_sent: u64,
    /// Messages sent again after their answer did not come in time.
    pub sent_again: u64,
    /// Copies of messages already processed that arrived: dropped.
    pub duplicates: u64,
    /// The grid links' radios.
    pub radio: crate::radio::RadioCounts,
    /// The team tables' radios.
    pub team_radio: crate::radio::RadioCounts,
    /// Samples the transport dropped from a full queue (over Zenoh).
    pub transport_dropped: u64,
    /// Payloads that did not fit their topic (over Zenoh): refusals, in the report's `security`.
    #[serde(skip)]
    pub malformed: u64,
    /// Samples stamped far beyond the reader's cycle: refusals, in the report's `security`.
    #[serde(skip)]
    pub beyond_horizon: u64,
}

/// What robots that failed did to this node (its report's `faults`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Faults {
    /// Times the tree was re-formed around robots given up for dead.
    pub tree_changes: u64,
    /// Grids fused conservatively on new links (their common estimate unknown).
    pub conservative_fusions: u64,
    /// Frames dropped because they were sent within another tree.
    pub other_tree_frames: u64,
}

/// Rejected messages logged per process; all are counted.
const LOGGED_REJECTIONS: u64 = 5;

/// Everything the stages of one node share.
pub struct NodeCtx {
    pub belief: Belief,
    /// The nearest teammates heard of recently, left by communication for planning.
    pub teammates: Vec<[f64; 2]>,
    pub links: LinkSummary,
    pub tally: Tally,
    pub traffic: Traffic,
    pub faults: Faults,
    /// The first cycle this process ran (a restarted node's differs from 0).
    pub first_cycle: Option<u64>,
    events: Option<Arc<ArrayQueue<CycleEvent>>>,
}

impl NodeCtx {
    pub fn new(belief: Belief, events: Option<Arc<ArrayQueue<CycleEvent>>>) -> Self {
        Self {
            belief,
            teammates: Vec::with_capacity(asn_search::team::NEAREST),
            links: LinkSummary::default(),
            tally: Tally::default(),
            traffic: Traffic::default(),
            faults: Faults::default(),
            first_cycle: None,
            events,
        }
    }

    /// Counts a message that failed its checks; the first few are logged.
    pub fn reject(&mut self, cycle: u64, what: &'static str, kind: crate::security::Refusal, why: &'static str) {
        self.tally.security.count(kind);
        if self.tally.security.total() <= LOGGED_REJECTIONS {
            self.push(CycleEvent::Rejected { cycle, what, why });
        }
    }

    /// Logs (on the watchdog thread, never here) what the cycle went on without.
    pub fn warn(&self, cycle: u64, what: &'static str, why: &'static str) {
        self.push(CycleEvent::Warning { cycle, what, why });
    }

    fn push(&self, e: CycleEvent) {
        if let Some(q) = &self.events {
            let _ = q.push(e);
        }
    }
}
