//! Every service of a run, declared once: its name below the run's prefix, what its samples carry,
//! their length, the capacity every end opens it with, and where a sample's cycle is. Publishers
//! and subscribers open them from here (see ARCHITECTURE.md, "Service names").

use asn_runtime::topic::{Limits, Topic};

use asn_world::msg::{CmdMsg, GridHeader, LinkHeader, ObservationMsg, PoseMsg, ScanHeader, TeamEntry, TeamHeader};

/// Readers of a robot service (scan, pose, cmd, observation): its user, and the monitor when it
/// records the run.
pub const ROBOT_READERS: usize = 2;

/// Robot services: small samples a reader takes newest-first.
pub const ROBOT_LIMITS: Limits = Limits::newest_first(2, ROBOT_READERS);

/// Grid and team channels: two queued (a reader that skipped a cycle loses nothing), one held, one
/// loaned: four samples of shared memory per directed channel.
pub const CHANNEL_LIMITS: Limits = Limits::one_to_one(2);

/// Robot `robot`'s laser scan, `beams` ranges: simulator (or driver) → node, and the recorder.
pub fn scan(robot: &str, beams: usize) -> Topic<f32, ScanHeader> {
    Topic::new(format!("robot/{robot}/scan"), beams, ROBOT_LIMITS).stamped(|h, _| h.cycle)
}

/// Robot `robot`'s pose as its localisation gives it.
pub fn pose(robot: &str) -> Topic<PoseMsg> {
    Topic::single(format!("robot/{robot}/pose"), ROBOT_LIMITS).stamped(|_, p| p.first().map_or(0, |p| p.cycle))
}

/// The heading-rate command of robot `robot`: node → simulator (or driver).
pub fn cmd(robot: &str) -> Topic<CmdMsg> {
    Topic::single(format!("robot/{robot}/cmd"), ROBOT_LIMITS).stamped(|_, c| c.first().map_or(0, |c| c.cycle))
}

/// The frames of the directed tree edge `from` → `to`: channel messages with grids of up to `cells`
/// cells.
pub fn link(from: &str, to: &str, cells: usize) -> Topic<f32, LinkHeader> {
    Topic::new(format!("link/{from}/{to}"), cells, CHANNEL_LIMITS).stamped(|h, _| h.cycle)
}

/// The team table on the directed tree edge `from` → `to`, one entry per robot.
pub fn team(from: &str, to: &str, robots: usize) -> Topic<TeamEntry, TeamHeader> {
    Topic::new(format!("team/{from}/{to}"), robots, CHANNEL_LIMITS).stamped(|h, _| h.cycle)
}

/// What node `node` saw and believes after a cycle: node → monitor.
pub fn observation(node: &str) -> Topic<ObservationMsg> {
    Topic::single(format!("node/{node}/obs"), ROBOT_LIMITS).stamped(|_, o| o.first().map_or(0, |o| o.cycle))
}

/// Node `node`'s estimate each cycle, `cells` cells: node → monitor.
pub fn estimate(node: &str, cells: usize) -> Topic<f32, GridHeader> {
    Topic::new(format!("node/{node}/estimate"), cells, CHANNEL_LIMITS).stamped(|h, _| h.cycle)
}
