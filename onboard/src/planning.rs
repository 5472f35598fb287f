//! Stage 4, planning: next cycle's prior predicted once, the heading rate that maximises the chance of
//! detection on it (eq. 11, with the lookahead), and that rate sent to the robot.

use std::sync::Arc;

use asn_runtime::prelude::*;
use asn_search::detection::DetectionModel;
use asn_search::filter_map::FilterMap;
use asn_search::motion::{MotionModel, MotionScratch};
use asn_search::planner::HeadingPlanner;
use asn_world::msg::CmdMsg;

use crate::belief::NodeCtx;

pub struct Planning {
    me: u32,
    planner: HeadingPlanner,
    detection: DetectionModel,
    map: Arc<FilterMap>,
    motion: Arc<MotionModel>,
    scratch: MotionScratch,
    commands: Writer<CmdMsg>,
    last_cycle: Option<u64>,
}

impl Planning {
    pub fn new(
        me: u32,
        planner: HeadingPlanner,
        detection: DetectionModel,
        map: Arc<FilterMap>,
        motion: Arc<MotionModel>,
        commands: Writer<CmdMsg>,
    ) -> Self {
        Self {
            me,
            planner,
            detection,
            map,
            scratch: motion.scratch(),
            motion,
            commands,
            last_cycle: None,
        }
    }

    /// Reads: `belief.grid`, `belief.pose`, `teammates`. Writes: `belief.prediction`, the command topic.
    pub fn plan(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let b = &mut ctx.belief;
        b.prediction.grid.copy_from(&b.grid);
        self.motion.predict(&mut b.prediction.grid, &mut self.scratch);
        b.prediction.for_cycle = Some(c.cycle + 1);
        if let Some(la) = &mut self.planner.lookahead {
            la.others.clear();
            la.others.extend_from_slice(&ctx.teammates);
        }
        let plan = self
            .planner
            .plan(&self.detection, &self.map, &b.prediction.grid, &b.pose);
        self.commands.send(CmdMsg {
            robot: self.me,
            _pad: 0,
            cycle: c.cycle,
            heading_rate_rad_s: plan.heading_rate_rad_s,
            speed_m_s: self.planner.platform.speed_m_s,
        })?;
        self.last_cycle = Some(c.cycle);
        Ok(())
    }
}

impl Stage<NodeCtx> for Planning {
    fn name(&self) -> &'static str {
        "planning"
    }

    fn process(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.plan(ctx, c)
    }

    /// The node's last word to its robot, whatever ended the run (its end, a stop, the simulator or
    /// driver gone, a failed cycle): stand still.
    fn stop(&mut self, ctx: &mut NodeCtx) {
        let _ = self.commands.send(CmdMsg {
            robot: self.me,
            _pad: 0,
            cycle: self.last_cycle.map_or(0, |c| c + 1),
            heading_rate_rad_s: 0.0,
            speed_m_s: 0.0,
        });
        ctx.tally.stop_sent = true;
    }
}
