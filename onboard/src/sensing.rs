//! Stage 1, sensing: the robot's pose and laser scan, and the leg detector that turns the scan into a
//! detection or none.

use std::sync::Arc;

use asn_runtime::prelude::*;
use asn_search::filter_map::FilterMap;
use asn_search::legs::{LegDetector, LegDetectorConfig};
use asn_world::Pose2;
use asn_world::msg::{PoseMsg, ScanHeader};

use crate::belief::NodeCtx;
use crate::checks::{check_pose, check_scan};

/// A leg centre closer than this to a mapped obstacle is taken for furniture.
const STATIC_CLEARANCE_M: f64 = 0.1;

/// How long a lockstep cycle waits for its scan and pose (sent before the tick; only a transport
/// that failed takes this long).
const SENSOR_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

pub struct Sensing {
    me: u32,
    lockstep: bool,
    beams: usize,
    scans: Reader<f32, ScanHeader>,
    poses: Reader<PoseMsg>,
    legs: LegDetector,
    map: Arc<FilterMap>,
}

impl Sensing {
    pub fn new(
        me: u32,
        lockstep: bool,
        beams: usize,
        detection_range_m: f64,
        scans: Reader<f32, ScanHeader>,
        poses: Reader<PoseMsg>,
        map: Arc<FilterMap>,
    ) -> Self {
        let config = LegDetectorConfig {
            detection_range_m,
            ..Default::default()
        };
        Self {
            me,
            lockstep,
            beams,
            scans,
            poses,
            legs: LegDetector::new(config, beams),
            map,
        }
    }

    /// The newest pose and scan that pass their checks; whether the scan shows a moving person.
    /// Reads: the pose and scan topics. Writes: `belief.pose`, `belief.detected`.
    pub fn sense(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        // Over Zenoh the tick may come before the scan and pose of its cycle.
        if self.lockstep
            && !(self.poses.wait_through(c.cycle, SENSOR_WAIT) && self.scans.wait_through(c.cycle, SENSOR_WAIT))
        {
            ctx.tally.frames_late += 1;
        }
        while let Some(p) = self.poses.receive()? {
            let Some(p) = p.value().copied() else { continue };
            match check_pose(&p, self.me) {
                Ok(()) => ctx.belief.pose = Pose2::new(p.x_m, p.y_m, p.heading_rad),
                Err((kind, why)) => ctx.reject(c.cycle, "pose", kind, why),
            }
        }
        let mut newest = None;
        while let Some(s) = self.scans.receive()? {
            match check_scan(s.header(), s.payload(), self.me, self.beams) {
                Ok(()) => newest = Some(s),
                Err((kind, why)) => ctx.reject(c.cycle, "scan", kind, why),
            }
        }
        ctx.belief.detected = false;
        if let Some(scan) = newest {
            let h = *scan.header();
            let (pose, map) = (ctx.belief.pose, &self.map);
            // Legs on or right beside a mapped obstacle are furniture, not a person.
            let is_static = |x: f64, y: f64| {
                let [wx, wy] = pose.to_world(x, y);
                let r = STATIC_CLEARANCE_M;
                [(0.0, 0.0), (r, 0.0), (-r, 0.0), (0.0, r), (0.0, -r)]
                    .iter()
                    .any(|(dx, dy)| !map.is_free_at(wx + dx, wy + dy))
            };
            let (a0, da, rmax) = (
                h.angle_min_rad as f64,
                h.angle_increment_rad as f64,
                h.range_max_m as f64,
            );
            ctx.belief.detected = self
                .legs
                .detect_moving(scan.payload(), a0, da, rmax, is_static)
                .is_some();
        }
        Ok(())
    }
}

impl Stage<NodeCtx> for Sensing {
    fn name(&self) -> &'static str {
        "sensing"
    }

    fn process(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.sense(ctx, c)
    }
}
