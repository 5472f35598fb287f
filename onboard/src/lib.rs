//! The node: one robot's onboard process. It adapts the search library (`asn-search`, plain structs
//! free of any transport) to the runtime as four stages, each owning its parts:
//!
//! 1. [`Sensing`]: the robot's pose and laser scan, and the leg detector: a detection or not;
//! 2. [`Fusion`]: the motion and detection models: the estimate predicted, then updated;
//! 3. [`Communication`]: the links, their channel filters and the team table: neighbours' grids
//!    fused, ours sent where the channel's Hellinger affinity says so;
//! 4. [`Planning`]: the planner and the command writer: the heading rate of eq. 11;
//!
//! and, when a monitor watches the run, [`Telemetry`], which publishes what the node saw and believes.
//! The stages share one [`NodeCtx`]: the [`Belief`] (estimate, predicted prior, pose, detection) and
//! what one stage leaves for a later one. Every buffer is allocated before the first cycle.

mod belief;
mod checks;
mod communication;
mod faults;
mod frames;
mod fusion;
mod opener;
mod planning;
mod process;
pub mod radio;
pub mod security;
mod sensing;
mod telemetry;
mod tree_view;

pub use belief::{Belief, Faults, LinkSummary, NodeCtx, Prediction, Tally, Traffic};
pub use communication::Communication;
pub use fusion::Fusion;
pub use planning::Planning;
pub use process::{NodeError, NodeOptions, NodeReport, build, run};
pub use sensing::Sensing;
pub use telemetry::Telemetry;
