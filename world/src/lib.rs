//! What the search nodes and the simulator share: the occupancy map, grid geometry and ray casting,
//! the office map we search in, and the layouts of the messages that travel between processes.

pub mod acfr;
pub mod computers;
pub mod drawing;
pub mod driver;
pub mod failures;
pub mod files;
pub mod inputs;
pub mod limits;
pub mod map;
pub mod msg;
pub mod network;
pub mod office;
pub mod pose;
pub mod prior_image;
pub mod raycast;
pub mod scenario;
pub mod splitmix;
pub mod tree;

pub use map::{Cell, MapError, OccupancyMap};
pub use pose::Pose2;
pub use raycast::GridGeometry;

/// Uniform draws in [0, 1) from a fixed seed, for tests that need many reproducible samples.
#[cfg(test)]
pub(crate) fn test_uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}
