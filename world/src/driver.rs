//! A robot that is real: `[[robots]] driver = { kind = "ros2", … }` makes `asn run` start a driver for
//! it in place of the simulator's robot. The driver speaks ROS 2 (DDS) to the robot and serves the
//! node the same robot services the simulator serves.

use serde::{Deserialize, Serialize};

/// What drives a robot that the simulator does not play.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DriverConfig {
    Ros2(Ros2Driver),
}

/// A ROS 2 robot: a laser driver on `scan`, a localiser on `pose`, a base controller on `cmd_vel`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Driver {
    /// `sensor_msgs/msg/LaserScan`.
    #[serde(default = "scan_topic")]
    pub scan: String,
    /// `geometry_msgs/msg/PoseWithCovarianceStamped` in the map's frame (Nav2's AMCL).
    #[serde(default = "pose_topic")]
    pub pose: String,
    /// `geometry_msgs/msg/Twist` or `TwistStamped` (`cmd_vel_type`).
    #[serde(default = "cmd_vel_topic")]
    pub cmd_vel: String,
    /// The DDS domain; when absent, the `ROS_DOMAIN_ID` of the driver's environment (else 0), as
    /// ROS 2 nodes take it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub domain_id: Option<u16>,
    #[serde(default)]
    pub cmd_vel_type: CmdVelType,
    /// The frame the scans must carry.
    #[serde(default = "laser_frame")]
    pub laser_frame: String,
    /// The frame the poses must carry: the map's.
    #[serde(default = "map_frame")]
    pub map_frame: String,
    /// The frame a `TwistStamped` command carries.
    #[serde(default = "base_frame")]
    pub base_frame: String,
    /// Where the laser sits on the robot: [x_m, y_m, yaw_deg] in the robot's frame.
    #[serde(default)]
    pub laser_offset: [f64; 3],
    /// How often the command goes out (and the stop, once there is no command).
    #[serde(default = "rate_hz")]
    pub rate_hz: f64,
    #[serde(default)]
    pub qos: Ros2Qos,
}

/// The message type the base controller takes (Jazzy's diff_drive_controller takes only `TwistStamped`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum CmdVelType {
    #[default]
    #[serde(alias = "twist")]
    Twist,
    #[serde(alias = "twist_stamped")]
    TwistStamped,
}

/// Reliability of each topic. A best-effort reader matches a reliable writer too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Qos {
    #[serde(default = "best_effort")]
    pub scan: Reliability,
    #[serde(default = "best_effort")]
    pub pose: Reliability,
    #[serde(default = "reliable")]
    pub cmd_vel: Reliability,
}

impl Default for Ros2Qos {
    fn default() -> Self {
        Self {
            scan: Reliability::BestEffort,
            pose: Reliability::BestEffort,
            cmd_vel: Reliability::Reliable,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    BestEffort,
    Reliable,
}

fn scan_topic() -> String {
    "/scan".into()
}
fn pose_topic() -> String {
    "/amcl_pose".into()
}
fn cmd_vel_topic() -> String {
    "/cmd_vel".into()
}
fn laser_frame() -> String {
    "base_scan".into()
}
fn map_frame() -> String {
    "map".into()
}
fn base_frame() -> String {
    "base_link".into()
}
fn rate_hz() -> f64 {
    10.0
}
fn best_effort() -> Reliability {
    Reliability::BestEffort
}
fn reliable() -> Reliability {
    Reliability::Reliable
}

/// The largest DDS domain id whose ports the standard mapping gives (7400 + 250 · id < 65536).
pub const MAX_DOMAIN_ID: u16 = 232;

/// The DDS domain `ROS_DOMAIN_ID` gives, as ROS 2 reads it (unset or empty: none); an error names
/// the variable and what was expected.
pub fn env_domain() -> Result<Option<u16>, String> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Ok(v) if v.trim().is_empty() => Ok(None),
        Ok(v) => match v.trim().parse::<u16>() {
            Ok(id) if id <= MAX_DOMAIN_ID => Ok(Some(id)),
            _ => Err(format!(
                "ROS_DOMAIN_ID={v} (environment): expected a DDS domain from 0 to {MAX_DOMAIN_ID}"
            )),
        },
        Err(std::env::VarError::NotUnicode(_)) => Err(format!(
            "ROS_DOMAIN_ID (environment) is not text: expected a DDS domain from 0 to {MAX_DOMAIN_ID}"
        )),
    }
}

impl Ros2Driver {
    /// The domain the driver joins: its own `domain_id`, else `ROS_DOMAIN_ID`, else 0.
    pub fn domain(&self) -> Result<u16, String> {
        match self.domain_id {
            Some(id) => Ok(id),
            None => Ok(env_domain()?.unwrap_or(0)),
        }
    }
}

impl Ros2Driver {
    /// Every field in its range; `field` is the driver's place in the scenario, e.g. `robots[0].driver`.
    pub fn check(&self, field: &str) -> Result<(), (String, String)> {
        let bad = |f: &str, why: String| Err((format!("{field}.{f}"), why));
        for (f, topic) in [("scan", &self.scan), ("pose", &self.pose), ("cmd_vel", &self.cmd_vel)] {
            if let Err(why) = check_topic(topic) {
                return bad(f, format!("`{topic}`: {why}"));
            }
        }
        if let Some(id) = self.domain_id.filter(|&id| id > MAX_DOMAIN_ID) {
            return bad(
                "domain_id",
                format!("{id} is out of range; expected 0 to {MAX_DOMAIN_ID}"),
            );
        }
        for (f, frame) in [
            ("laser_frame", &self.laser_frame),
            ("map_frame", &self.map_frame),
            ("base_frame", &self.base_frame),
        ] {
            if frame.is_empty() || frame.len() > 256 || frame.chars().any(|c| c.is_control() || c.is_whitespace()) {
                return bad(
                    f,
                    format!("`{frame}`: expected a frame id of 1 to 256 printable characters"),
                );
            }
        }
        let [x, y, yaw] = self.laser_offset;
        if !(x.abs() <= 2.0 && y.abs() <= 2.0 && yaw.abs() <= 180.0) {
            return bad(
                "laser_offset",
                format!("[{x}, {y}, {yaw}]: expected [x_m, y_m, yaw_deg] within 2 m and 180 degrees"),
            );
        }
        if !(1.0..=100.0).contains(&self.rate_hz) {
            return bad(
                "rate_hz",
                format!("{} is out of range; expected 1 to 100", self.rate_hz),
            );
        }
        Ok(())
    }
}

/// An absolute ROS 2 topic name: `/` then tokens of letters, digits and underscores, each starting
/// with a letter or underscore, joined by single slashes.
pub fn check_topic(name: &str) -> Result<(), &'static str> {
    let Some(rest) = name.strip_prefix('/') else {
        return Err("expected an absolute ROS 2 topic name, starting with `/`");
    };
    if name.len() > 200 {
        return Err("longer than 200 characters");
    }
    if name.contains("__") {
        return Err("has `__`, which ROS 2 keeps for its own names");
    }
    for token in rest.split('/') {
        let mut chars = token.chars();
        match chars.next() {
            None => return Err("has an empty part (`//` or a trailing `/`)"),
            Some(c) if !(c.is_ascii_alphabetic() || c == '_') => {
                return Err("a part starts with something other than a letter or `_`");
            }
            _ => {}
        }
        if !chars.all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err("has a character other than a letter, digit, `_` or `/`");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_issue_s_example_parses_with_the_documented_defaults() {
        #[derive(Deserialize)]
        struct R {
            driver: DriverConfig,
        }
        let r: R = toml::from_str(
            r#"driver = { kind = "ros2", scan = "/scan", pose = "/amcl_pose", cmd_vel = "/cmd_vel", domain_id = 0 }"#,
        )
        .expect("parses");
        let DriverConfig::Ros2(d) = r.driver;
        assert_eq!(d.cmd_vel_type, CmdVelType::Twist);
        assert_eq!(d.qos, Ros2Qos::default());
        assert_eq!(d.laser_frame, "base_scan");
        assert_eq!(d.check("robots[0].driver"), Ok(()));
        let unknown = toml::from_str::<R>(r#"driver = { kind = "ros2", scna = "/scan" }"#);
        assert!(unknown.is_err(), "an unknown field is refused");
        let kind = toml::from_str::<R>(r#"driver = { kind = "ros1" }"#);
        assert!(kind.is_err(), "an unknown kind is refused");
    }

    #[test]
    fn topic_names_and_ranges_are_checked() {
        assert!(check_topic("/robot_1/scan").is_ok());
        for bad in ["scan", "/", "/a//b", "/a/", "/1a", "/a-b", "/a b", "/a__b"] {
            assert!(check_topic(bad).is_err(), "{bad}");
        }
        let mut d: Ros2Driver = toml::from_str("").expect("all defaults");
        d.domain_id = Some(233);
        assert_eq!(d.check("d").map_err(|e| e.0), Err("d.domain_id".to_string()));
        d.domain_id = Some(0);
        d.rate_hz = 0.5;
        assert_eq!(d.check("d").map_err(|e| e.0), Err("d.rate_hz".to_string()));
        d.rate_hz = 10.0;
        d.laser_offset = [0.1, 0.0, f64::NAN];
        assert_eq!(d.check("d").map_err(|e| e.0), Err("d.laser_offset".to_string()));
    }
}
