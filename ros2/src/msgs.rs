//! The ROS 2 messages a search robot's driver speaks, as serde structs in the field order of their
//! `.msg` files: that order is their CDR layout on the wire.

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the Unix epoch (saturating at the wire format's 2038 limit).
    pub fn from_unix_ns(ns: i128) -> Self {
        let sec = ns.div_euclid(1_000_000_000).clamp(i32::MIN as i128, i32::MAX as i128) as i32;
        Self {
            sec,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    pub fn unix_ns(&self) -> i128 {
        self.sec as i128 * 1_000_000_000 + self.nanosec as i128
    }

    /// The system clock now: ROS time when no simulated clock runs.
    pub fn now() -> Self {
        let ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        Self::from_unix_ns(ns)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::from_yaw(0.0)
    }
}

impl Quaternion {
    pub fn from_yaw(yaw: f64) -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: (0.5 * yaw).sin(),
            w: (0.5 * yaw).cos(),
        }
    }

    /// The heading about z; None unless the four numbers are finite and not all zero.
    pub fn yaw(&self) -> Option<f64> {
        let q = [self.x, self.y, self.z, self.w];
        let norm2: f64 = q.iter().map(|v| v * v).sum();
        if !q.iter().all(|v| v.is_finite()) || norm2 < 1e-12 {
            return None;
        }
        // The form that holds for a quaternion of any length.
        let (x, y, z, w) = (self.x, self.y, self.z, self.w);
        Some((2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped` (what AMCL publishes on `/amcl_pose`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    /// A ground robot's command: forward speed and heading rate.
    pub fn planar(speed_m_s: f64, rate_rad_s: f64) -> Self {
        Self {
            linear: Vector3 {
                x: speed_m_s,
                ..Default::default()
            },
            angular: Vector3 {
                z: rate_rad_s,
                ..Default::default()
            },
        }
    }
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

/// The `float64[36]` of a covariance: a fixed array, so no length goes on the wire (serde's own
/// arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_survives_the_quaternion_and_bad_ones_are_refused() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let back = Quaternion::from_yaw(yaw).yaw().expect("finite");
            assert!((back - yaw).abs() < 1e-9, "{yaw} -> {back}");
        }
        let zero = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert_eq!(zero.yaw(), None);
        let q = Quaternion::from_yaw(1.2);
        let long = Quaternion {
            z: 3.0 * q.z,
            w: 3.0 * q.w,
            ..q
        };
        assert!(
            (long.yaw().unwrap_or(0.0) - 1.2).abs() < 1e-9,
            "a quaternion not of unit length"
        );
        assert_eq!(Quaternion { w: f64::NAN, ..zero }.yaw(), None);
    }

    #[test]
    fn time_splits_and_joins_nanoseconds() {
        let t = Time::from_unix_ns(1_765_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_765_000_000, 123_456_789));
        assert_eq!(t.unix_ns(), 1_765_000_000_123_456_789);
        assert_eq!(Time::from_unix_ns(-1).unix_ns(), -1);
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `header.frame_id` is the parent, `child_frame_id` the child.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`, what /tf and /tf_static carry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `rosgraph_msgs/msg/Clock`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    pub map_load_time: Time,
    pub resolution: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`: row-major from the cell at `origin`, -1 unknown, 0 free to 100
/// occupied.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    pub data: Vec<i8>,
}

impl OccupancyGrid {
    /// `data` on the grid `geom` in the `map` frame, row 0 at its origin.
    pub fn in_map(geom: &asn_world::GridGeometry, stamp: Time, data: Vec<i8>) -> Self {
        Self {
            header: Header {
                stamp,
                frame_id: "map".into(),
            },
            info: MapMetaData {
                map_load_time: stamp,
                resolution: geom.resolution_m as f32,
                width: geom.width as u32,
                height: geom.height as u32,
                origin: Pose {
                    position: Point {
                        x: geom.origin_m[0],
                        y: geom.origin_m[1],
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            },
            data,
        }
    }
}
