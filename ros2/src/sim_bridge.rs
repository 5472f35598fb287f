//! `asn sim --ros2`: every simulated robot also a ROS 2 robot. Each cycle its scan goes out on
//! `/<robot>/scan` and its pose on `/<robot>/amcl_pose`, and a `Twist` on `/<robot>/cmd_vel` drives it
//! while fresh, ahead of its node's command (as a teleoperation input ranks first in a twist mux).
//! ROS tools (rviz, ros2 bag, Nav2) can then watch or drive asn's world.

use asn_runtime::clock::monotonic_ns;
use asn_sim::process::Mirror;
use asn_world::Pose2;
use asn_world::driver::Reliability;

use crate::dds::{DdsError, RosNode, types};
use crate::msgs::{
    Covariance, Header, LaserScan, Point, Pose, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, Time, Twist,
};

struct RobotTopics {
    scan: ros2_client::Publisher<LaserScan>,
    pose: ros2_client::Publisher<PoseWithCovarianceStamped>,
    cmd: ros2_client::Subscription<Twist>,
    laser_frame: String,
    /// The newest ROS command (speed, rate) and when it came (monotonic ns).
    command: Option<(f64, f64, u64)>,
}

/// The simulator's robots on ROS 2, in the order the simulator plays them.
pub struct SimBridge {
    robots: Vec<RobotTopics>,
    period_ns: u64,
    angle_min_rad: f32,
    increment_rad: f32,
    range_max_m: f32,
    /// Commands taken from ROS 2, and those refused (not finite).
    pub commands_taken: u64,
    pub commands_bad: u64,
    /// Dropped after its topics (fields drop in order), else DDS complains of each.
    _node: RosNode,
}

/// A robot's name as a ROS 2 name token (letters, digits, `_`).
pub fn ros_name(robot: &str) -> String {
    let s: String = robot
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        s
    } else {
        format!("r{s}")
    }
}

/// Each robot's ROS 2 name is its own and valid: `a-b` and `a_b` would share topics, and `a--b`
/// would carry ROS 2's reserved `__`.
pub fn check_names<'a>(robots: impl IntoIterator<Item = &'a String>) -> Result<(), String> {
    let mut taken = std::collections::HashMap::new();
    for r in robots {
        let n = ros_name(r);
        if n.contains("__") {
            return Err(format!(
                "robot `{r}` would be `/{n}/…`, and ROS 2 keeps `__` for itself"
            ));
        }
        if let Some(other) = taken.insert(n.clone(), r) {
            return Err(format!("robots `{other}` and `{r}` would share the topics `/{n}/…`"));
        }
    }
    Ok(())
}

impl SimBridge {
    /// Topics for each of `robots` on DDS domain `domain_id`; the laser as the scenario has it.
    pub fn new(
        domain_id: u16,
        robots: &[String],
        laser: &asn_world::scenario::LaserConfig,
        period_s: f64,
    ) -> Result<Self, DdsError> {
        let mut node = RosNode::new(domain_id, "sim")?;
        let mut topics = Vec::with_capacity(robots.len());
        check_names(robots).map_err(|why| DdsError::Name("--ros2".into(), why))?;
        for r in robots {
            let n = ros_name(r);
            topics.push(RobotTopics {
                scan: node.publish(&format!("/{n}/scan"), types::LASER_SCAN, Reliability::BestEffort)?,
                pose: node.publish(
                    &format!("/{n}/amcl_pose"),
                    types::POSE_WITH_COVARIANCE_STAMPED,
                    Reliability::Reliable,
                )?,
                cmd: node.subscribe(&format!("/{n}/cmd_vel"), types::TWIST, Reliability::BestEffort)?,
                laser_frame: format!("{n}/base_scan"),
                command: None,
            });
        }
        let fov = laser.fov_deg.to_radians();
        Ok(Self {
            robots: topics,
            period_ns: (period_s * 1e9) as u64,
            angle_min_rad: (-0.5 * fov) as f32,
            increment_rad: (fov / (laser.beams - 1) as f64) as f32,
            range_max_m: laser.range_max_m as f32,
            commands_taken: 0,
            commands_bad: 0,
            _node: node,
        })
    }
}

impl Mirror for SimBridge {
    fn publish(&mut self, robot: usize, ranges: &[f32], pose: Pose2) {
        let Some(t) = self.robots.get(robot) else { return };
        let stamp = Time::now();
        let n = ranges.len().max(2);
        // No return is +inf (REP 117), not the maximum range.
        let ranges = ranges
            .iter()
            .map(|&r| if r >= self.range_max_m { f32::INFINITY } else { r })
            .collect();
        let scan = LaserScan {
            header: Header {
                stamp,
                frame_id: t.laser_frame.clone(),
            },
            angle_min: self.angle_min_rad,
            angle_max: self.angle_min_rad + (n - 1) as f32 * self.increment_rad,
            angle_increment: self.increment_rad,
            time_increment: 0.0,
            scan_time: 0.0,
            range_min: 0.0,
            range_max: self.range_max_m,
            ranges,
            intensities: Vec::new(),
        };
        let pose = PoseWithCovarianceStamped {
            header: Header {
                stamp,
                frame_id: "map".into(),
            },
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: pose.x_m,
                        y: pose.y_m,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(pose.heading_rad),
                },
                covariance: Covariance::default(),
            },
        };
        if let Err(e) = t.scan.publish(scan) {
            tracing::debug!("ROS 2 scan not sent: {e:?}");
        }
        if let Err(e) = t.pose.publish(pose) {
            tracing::debug!("ROS 2 pose not sent: {e:?}");
        }
    }

    fn command(&mut self, robot: usize) -> Option<(f64, f64)> {
        let t = self.robots.get_mut(robot)?;
        while let Ok(Some((m, _))) = t.cmd.take() {
            let (v, w) = (m.linear.x, m.angular.z);
            if v.is_finite() && w.is_finite() {
                t.command = Some((v.max(0.0), w, monotonic_ns()));
                self.commands_taken += 1;
            } else {
                self.commands_bad += 1;
            }
        }
        let (v, w, at) = t.command?;
        (monotonic_ns().saturating_sub(at) <= self.period_ns).then_some((w, v))
    }
}
