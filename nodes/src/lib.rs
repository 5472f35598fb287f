//! The search itself: density-grid filter, detection model, channel filters, heading planner and leg
//! detector as plain structs, plus the node that runs them as four stages.

pub mod channel;
pub mod detection;
pub mod filter_map;
pub mod grid;
pub mod legs;
pub mod lookahead;
pub mod motion;
pub mod node;
pub mod planner;
pub mod setup;
pub mod sweep;
pub mod team;
