//! The search itself, as plain structs with their own tests and no I/O: the density-grid filter
//! (`grid`, `motion`, `detection`), the channel filters (`channel`), the heading planner (`planner`,
//! `sweep`, `lookahead`, `regions`), the team table (`team`) and the leg detector (`legs`). `setup` builds them
//! from a scenario. The node process that runs them over the runtime is the `asn-onboard` crate.

pub mod channel;
pub mod codec;
pub mod conservative;
pub mod detection;
pub mod filter_map;
pub mod grid;
pub mod legs;
pub mod link;
pub mod lookahead;
pub mod motion;
pub mod planner;
pub mod regions;
pub mod setup;
pub mod sweep;
pub mod team;
