//! What a node saw and believes after a cycle, for the monitor: its observation (pose, detection,
//! P_k, channel affinity, traffic) and its estimate. Only when a monitor watches the run.

use asn_runtime::prelude::*;
use asn_world::msg::{GridHeader, ObservationMsg};

use crate::belief::NodeCtx;
use crate::communication::grid_header;

pub struct Telemetry {
    me: u32,
    observations: Writer<ObservationMsg>,
    estimates: Writer<f32, GridHeader>,
}

impl Telemetry {
    pub fn new(me: u32, observations: Writer<ObservationMsg>, estimates: Writer<f32, GridHeader>) -> Self {
        Self {
            me,
            observations,
            estimates,
        }
    }

    /// Reads: the belief and the links' summary. Writes: the observation and estimate topics.
    pub fn publish(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let b = &ctx.belief;
        self.observations.send(ObservationMsg {
            node: self.me,
            detected: b.detected as u32,
            cycle: c.cycle,
            x_m: b.pose.x_m,
            y_m: b.pose.y_m,
            heading_rad: b.pose.heading_rad,
            pk: b.grid.pk(),
            affinity_to_channel_min: ctx.links.affinity_to_channel_min,
            messages_sent: ctx.links.messages_sent,
            bytes_sent: ctx.links.bytes_sent,
        })?;
        self.estimates
            .publish(grid_header(self.me, &b.grid, c), b.grid.cells())?;
        Ok(())
    }
}

impl Stage<NodeCtx> for Telemetry {
    fn name(&self) -> &'static str {
        "telemetry"
    }

    fn process(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.publish(ctx, c)
    }
}
