//! Stage 2, fusion: the estimate predicted one step (eq. 1), then updated with this cycle's look (eq. 7, or
//! the detection's likelihood).

use std::sync::Arc;

use asn_runtime::prelude::*;
use asn_search::detection::{DetectionModel, Footprint};
use asn_search::filter_map::FilterMap;
use asn_search::motion::{MotionModel, MotionScratch};

use crate::belief::NodeCtx;

pub struct Fusion {
    motion: Arc<MotionModel>,
    scratch: MotionScratch,
    detection: DetectionModel,
    footprint: Footprint,
    map: Arc<FilterMap>,
    /// The last cycle run.
    last_cycle: Option<u64>,
}

impl Fusion {
    pub fn new(motion: Arc<MotionModel>, detection: DetectionModel, map: Arc<FilterMap>) -> Self {
        Self {
            scratch: motion.scratch(),
            footprint: Footprint::new(&detection, &map),
            motion,
            detection,
            map,
            last_cycle: None,
        }
    }

    /// A fusion that resumes an estimate of cycle `cycle` (a restart from a checkpoint).
    pub fn resumed(mut self, cycle: u64) -> Self {
        self.last_cycle = Some(cycle);
        self
    }

    /// Reads: `belief.pose`, `belief.detected`, `belief.prediction`. Writes: `belief.grid`, and the
    /// first detection's cycle.
    pub fn fuse(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let b = &mut ctx.belief;
        if b.prediction.for_cycle == Some(c.cycle) {
            // Planning already predicted this prior last cycle.
            std::mem::swap(&mut b.grid, &mut b.prediction.grid);
            b.prediction.for_cycle = None;
        } else {
            // One step per cycle since the last one run: a node that was stopped, or skipped
            // ticks on the wall clock, catches up with the target's motion.
            for _ in 0..self.last_cycle.map_or(1, |l| c.cycle.saturating_sub(l).max(1)) {
                self.motion.predict(&mut b.grid, &mut self.scratch);
            }
        }
        self.last_cycle = Some(c.cycle);
        self.footprint.compute(&self.detection, &self.map, &b.pose);
        if b.detected {
            ctx.tally.first_detection_cycle.get_or_insert(c.cycle);
            if self.footprint.apply_detection(&mut b.grid).is_err() {
                ctx.tally.unfused_detections += 1;
                ctx.warn(
                    c.cycle,
                    "detection",
                    "the estimate holds no mass where the person was seen",
                );
            }
        } else {
            self.footprint
                .apply_no_detection(&mut b.grid)
                .map_err(|e| StageError::failed("fusion", format!("update without detection: {e}")))?;
        }
        Ok(())
    }
}

impl Stage<NodeCtx> for Fusion {
    fn name(&self) -> &'static str {
        "fusion"
    }

    fn process(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.fuse(ctx, c)
    }
}
