//! asn on ROS 2 robots, over ROS 2's own middleware (DDS, through `ros2-client` on RustDDS): the
//! driver that puts a node on a real robot (`driver.rs`), the simulator's robots published as ROS 2
//! robots (`sim_bridge.rs`), the nodes' estimates as maps (`estimates.rs`), the messages (`msgs.rs`) and the scan's resampling to a node's beams.

pub mod dds;
pub mod driver;
pub mod estimates;
pub mod msgs;
pub mod resample;
pub mod sim_bridge;
