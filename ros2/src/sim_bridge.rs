//! `asn sim --ros2`: every simulated robot also a ROS 2 robot. Each cycle its scan goes out on
//! `/<robot>/scan` and its pose on `/<robot>/amcl_pose`, and a `Twist` on `/<robot>/cmd_vel` drives it
//! while fresh, ahead of its node's command (as a teleoperation input ranks first in a twist mux).
//! ROS tools (rviz, ros2 bag, Nav2) can then watch or drive asn's world. As REP-105 has it, /tf
//! carries `map` → `<robot>/odom` → `<robot>/base_link` each cycle (odom is the map's frame: a
//! simulated robot's pose is exact), /tf_static `<robot>/base_link` → `<robot>/base_scan` (the laser
//! at the robot's centre), /map the map at its own resolution as map_server publishes it (latched),
//! and /clock the time the cycle's messages are stamped with.

use asn_runtime::clock::monotonic_ns;
use asn_sim::process::Mirror;
use asn_world::Pose2;
use asn_world::driver::Reliability;

use crate::dds::{DdsError, RosNode, types};
use crate::msgs::{
    Clock, Covariance, Header, LaserScan, OccupancyGrid, Point, Pose, PoseWithCovariance, PoseWithCovarianceStamped,
    Quaternion, TfMessage, Time, Transform, TransformStamped, Twist, Vector3,
};

struct RobotTopics {
    scan: ros2_client::Publisher<LaserScan>,
    pose: ros2_client::Publisher<PoseWithCovarianceStamped>,
    cmd: ros2_client::Subscription<Twist>,
    laser_frame: String,
    odom_frame: String,
    base_frame: String,
    /// The newest ROS command (speed, rate) and when it came (monotonic ns).
    command: Option<(f64, f64, u64)>,
}

/// The simulator's robots on ROS 2, in the order the simulator plays them.
pub struct SimBridge {
    robots: Vec<RobotTopics>,
    tf: ros2_client::Publisher<TfMessage>,
    clock: ros2_client::Publisher<Clock>,
    /// Kept so that readers that come later still get the map and the laser's mounting.
    _map: ros2_client::Publisher<OccupancyGrid>,
    _tf_static: ros2_client::Publisher<TfMessage>,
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
        map: &asn_world::map::OccupancyMap,
    ) -> Result<Self, DdsError> {
        let mut node = RosNode::new(domain_id, "sim")?;
        let mut topics = Vec::with_capacity(robots.len());
        check_names(robots).map_err(|why| DdsError::Name("--ros2".into(), why))?;
        let now = Time::now();
        let mut mounts = TfMessage::default();
        for r in robots {
            let n = ros_name(r);
            mounts.transforms.push(transform(
                now,
                &format!("{n}/base_link"),
                &format!("{n}/base_scan"),
                Pose2::new(0.0, 0.0, 0.0),
            ));
            topics.push(RobotTopics {
                scan: node.publish(&format!("/{n}/scan"), types::LASER_SCAN, Reliability::BestEffort)?,
                pose: node.publish(
                    &format!("/{n}/amcl_pose"),
                    types::POSE_WITH_COVARIANCE_STAMPED,
                    Reliability::Reliable,
                )?,
                cmd: node.subscribe(&format!("/{n}/cmd_vel"), types::TWIST, Reliability::BestEffort)?,
                laser_frame: format!("{n}/base_scan"),
                odom_frame: format!("{n}/odom"),
                base_frame: format!("{n}/base_link"),
                command: None,
            });
        }
        let tf_static = node.publish_latched("/tf_static", types::TF_MESSAGE)?;
        publish_or_log(&tf_static, mounts, "/tf_static");
        let map_pub = node.publish_latched("/map", types::OCCUPANCY_GRID)?;
        publish_or_log(&map_pub, occupancy_grid(map, now), "/map");
        let fov = laser.fov_deg.to_radians();
        Ok(Self {
            robots: topics,
            tf: node.publish("/tf", types::TF_MESSAGE, Reliability::Reliable)?,
            clock: node.publish("/clock", types::CLOCK, Reliability::Reliable)?,
            _map: map_pub,
            _tf_static: tf_static,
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
        let at = pose;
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
        if robot == 0 {
            publish_or_log(&self.clock, Clock { clock: stamp }, "/clock");
        }
        let tf = TfMessage {
            transforms: vec![
                transform(stamp, "map", &t.odom_frame, Pose2::new(0.0, 0.0, 0.0)),
                transform(stamp, &t.odom_frame, &t.base_frame, at),
            ],
        };
        publish_or_log(&self.tf, tf, "/tf");
        publish_or_log(&t.scan, scan, "scan");
        publish_or_log(&t.pose, pose, "pose");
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

/// The transform `parent` → `child` that places `child` at `pose` in `parent`.
fn transform(stamp: Time, parent: &str, child: &str, pose: Pose2) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 {
                x: pose.x_m,
                y: pose.y_m,
                z: 0.0,
            },
            rotation: Quaternion::from_yaw(pose.heading_rad),
        },
    }
}

/// The map as map_server publishes it: its own cells and resolution, row 0 at its origin, its
/// thresholds already applied (-1 unknown, 0 free, 100 occupied, or the graded values of scale mode).
pub fn occupancy_grid(map: &asn_world::map::OccupancyMap, stamp: Time) -> OccupancyGrid {
    let mut data = Vec::with_capacity(map.width * map.height);
    for row in 0..map.height {
        data.extend((0..map.width).map(|col| map.occupancy(col, row)));
    }
    OccupancyGrid::in_map(&map.geometry(), stamp, data)
}

fn publish_or_log<M: serde::Serialize + std::fmt::Debug>(p: &ros2_client::Publisher<M>, m: M, what: &str) {
    if let Err(e) = p.publish(m) {
        tracing::debug!("ROS 2 {what} not sent: {e:?}");
    }
}
