//! ROS 2's middleware through `ros2-client` (RustDDS): one DDS participant a process, topics by their
//! ROS names and types, QoS from the scenario's words.

use asn_world::driver::Reliability;
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;

#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    #[error("DDS: {0}")]
    Create(String),
    #[error("`{0}` is not a ROS 2 name: {1}")]
    Name(String, String),
}

fn create(e: impl std::fmt::Debug) -> DdsError {
    DdsError::Create(format!("{e:?}"))
}

/// The ROS 2 types asn reads and writes, by package and name.
pub mod types {
    pub const LASER_SCAN: (&str, &str) = ("sensor_msgs", "LaserScan");
    pub const POSE_WITH_COVARIANCE_STAMPED: (&str, &str) = ("geometry_msgs", "PoseWithCovarianceStamped");
    pub const TWIST: (&str, &str) = ("geometry_msgs", "Twist");
    pub const TWIST_STAMPED: (&str, &str) = ("geometry_msgs", "TwistStamped");
    pub const TF_MESSAGE: (&str, &str) = ("tf2_msgs", "TFMessage");
    pub const CLOCK: (&str, &str) = ("rosgraph_msgs", "Clock");
    pub const OCCUPANCY_GRID: (&str, &str) = ("nav_msgs", "OccupancyGrid");
}

/// The largest DDS sample (a whole message, reassembled from its fragments) asn takes. The largest
/// message it reads is a real robot's LaserScan of `resample::MAX_RAYS` ranges and as many
/// intensities, 128 KiB; discovery's samples are smaller. Without a limit RustDDS zero-fills a buffer
/// of whatever size the first fragment of a sample announces (up to 4 GiB, so one forged packet can
/// ask for that) and keeps up to 128 of them a writer for 10 s: a peer publishing 16 MB messages at
/// 5 Hz on a topic asn reads grew the driver from 20 to 324 MB.
pub const MAX_SAMPLE_BYTES: usize = 1 << 20;
/// What one remote writer's incomplete samples may hold at once: eight of the largest.
pub const MAX_PENDING_BYTES_PER_WRITER: usize = 8 * MAX_SAMPLE_BYTES;
// The largest scan, with 4 KiB for its header, fits.
const _: () = assert!(2 * crate::resample::MAX_RAYS * 4 + 4096 <= MAX_SAMPLE_BYTES);

/// One ROS 2 node on DDS domain `domain_id`.
pub struct RosNode {
    node: Node,
}

impl RosNode {
    /// `name` is made a valid ROS node name (letters, digits and `_`).
    pub fn new(domain_id: u16, name: &str) -> Result<Self, DdsError> {
        // Before the participant: RustDDS reads the limits at a writer's first fragment.
        ros2_client::dds::rustdds::set_reassembly_limits(MAX_SAMPLE_BYTES, MAX_PENDING_BYTES_PER_WRITER);
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(create)?;
        let base: String = name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        let base = if base.starts_with(|c: char| c.is_ascii_alphabetic()) {
            base
        } else {
            format!("asn_{base}")
        };
        let node_name = NodeName::new("/asn", &base).map_err(|e| DdsError::Name(base.clone(), format!("{e:?}")))?;
        let node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(create)?;
        Ok(Self { node })
    }

    fn topic(
        &self,
        name: &str,
        ty: (&str, &str),
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic, DdsError> {
        let (ns, base) = match name.rfind('/') {
            Some(0) => ("/", &name[1..]),
            Some(i) => (&name[..i], &name[i + 1..]),
            None => ("/", name),
        };
        let n = Name::new(ns, base).map_err(|e| DdsError::Name(name.to_string(), format!("{e:?}")))?;
        self.node
            .create_topic(&n, MessageTypeName::new(ty.0, ty.1), qos)
            .map_err(create)
    }

    pub fn subscribe<M: DeserializeOwned + 'static>(
        &mut self,
        name: &str,
        ty: (&str, &str),
        reliability: Reliability,
    ) -> Result<ros2_client::Subscription<M>, DdsError> {
        let qos = qos(reliability);
        let t = self.topic(name, ty, &qos)?;
        self.node.create_subscription(&t, Some(qos)).map_err(create)
    }

    pub fn publish<M: Serialize>(
        &mut self,
        name: &str,
        ty: (&str, &str),
        reliability: Reliability,
    ) -> Result<ros2_client::Publisher<M>, DdsError> {
        let qos = qos(reliability);
        let t = self.topic(name, ty, &qos)?;
        self.node.create_publisher(&t, Some(qos)).map_err(create)
    }

    /// A reader of a latched topic (reliable, transient local): it also gets what was published
    /// before it came, as tf2 reads /tf_static.
    pub fn subscribe_latched<M: DeserializeOwned + 'static>(
        &mut self,
        name: &str,
        ty: (&str, &str),
    ) -> Result<ros2_client::Subscription<M>, DdsError> {
        // Deep as tf2's static listener: every robot part's publisher latches its own message.
        let qos = latched().history(ros2_client::qos::History::KeepLast { depth: 100 });
        let t = self.topic(name, ty, &qos)?;
        self.node.create_subscription(&t, Some(qos)).map_err(create)
    }

    /// A publisher whose last message a reader that comes later still gets (reliable, transient
    /// local, the newest one kept), as map_server publishes /map and robots /tf_static.
    pub fn publish_latched<M: Serialize>(
        &mut self,
        name: &str,
        ty: (&str, &str),
    ) -> Result<ros2_client::Publisher<M>, DdsError> {
        let qos = latched();
        let t = self.topic(name, ty, &qos)?;
        self.node.create_publisher(&t, Some(qos)).map_err(create)
    }
}

/// Reliable and transient local, the newest one kept: what map_server and tf2 use for /map and
/// /tf_static.
fn latched() -> QosProfile {
    use ros2_client::qos::{Durability, History};
    qos(Reliability::Reliable)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

/// Keep the newest five; a reliable writer waits at most 5 ms for room (a reader that does not
/// acknowledge must not hold the driver's cycle).
fn qos(r: Reliability) -> QosProfile {
    use ros2_client::qos::{History, WhenFull};
    match r {
        Reliability::BestEffort => QosProfile::subscription_default().history(History::KeepLast { depth: 5 }),
        Reliability::Reliable => QosProfile::subscription_default()
            .reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(5)))
            .history(History::KeepLast { depth: 5 }),
    }
}
