//! What the search nodes and the simulator share: the occupancy map, grid geometry and ray casting,
//! the office map we search in, and the layouts of the messages that travel between processes.

pub mod acfr;
pub mod map;
pub mod msg;
pub mod pose;
pub mod raycast;
pub mod scenario;
pub mod tree;

pub use map::{Cell, MapError, OccupancyMap};
pub use pose::Pose2;
pub use raycast::GridGeometry;
