//! `asn driver ros2`: one process per real robot. Towards the robot it speaks ROS 2 (its laser's
//! `LaserScan`, its localiser's `PoseWithCovarianceStamped`, its base's `Twist`); towards the node it
//! serves the robot services the simulator serves, so the node cannot tell them apart. It stops the
//! robot whenever the node's command is late or the node is gone.

use std::path::PathBuf;
use std::time::Duration;

use asn_runtime::clock::{WallClock, monotonic_ns};
use asn_runtime::participant::{ParticipantReport, RunError, StartError};
use asn_runtime::prelude::*;
use asn_runtime::transport::{OpenError, PeerWatch};
use asn_world::driver::{CmdVelType, DriverConfig, Ros2Driver};
use asn_world::msg::{CmdMsg, PoseMsg, ScanHeader};
use asn_world::scenario::Resolved;
use asn_world::topics;
use serde::{Deserialize, Serialize};

use crate::dds::{DdsError, RosNode, types};
use crate::msgs::{Header, LaserScan, PoseWithCovarianceStamped, Time, Twist, TwistStamped};
use crate::resample::{BeamLayout, Mounting, RawScan, resample};

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("no robot named `{0}` in the scenario")]
    NotARobot(String),
    #[error("robot `{0}` has no ROS 2 driver in the scenario (`driver = {{ kind = \"ros2\", … }}`)")]
    NotReal(String),
    #[error(transparent)]
    Dds(#[from] DdsError),
    #[error(transparent)]
    Start(#[from] StartError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Output(#[from] asn_runtime::output::OutputError),
    #[error("the report: {0}")]
    Report(String),
}

/// How a driver process was asked to run.
pub struct DriverOptions {
    pub scenario: Resolved,
    pub run_prefix: String,
    /// The robot it drives.
    pub robot: String,
    /// The run's folder: the report goes to `drivers/<robot>.json`.
    pub out: PathBuf,
}

/// The participant name of robot `robot`'s driver (a dot: no robot's name has one).
pub fn participant_name(robot: &str) -> String {
    format!("{robot}.driver")
}

/// A command older than this many periods is a missed deadline: the robot is stopped.
pub const COMMAND_LIFE_PERIODS: f64 = 1.25;

/// What came from the robot, by kind.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inflow {
    pub received: u64,
    pub forwarded: u64,
    /// Stamped more than one period before (or after) the driver's clock.
    pub stale: u64,
    pub wrong_frame: u64,
    /// Not finite, no rays, too many rays.
    pub bad: u64,
}

/// `drivers/<robot>.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverReport {
    pub robot: String,
    pub scans: Inflow,
    pub poses: Inflow,
    /// The node's commands, and those that failed their checks.
    pub commands_received: u64,
    pub commands_bad: u64,
    /// Commands whose speed or heading rate went past the robot's and were cut to it.
    pub commands_limited: u64,
    /// Twists sent that carried the node's command, and zero ones.
    pub twists_moving: u64,
    pub twists_zero: u64,
    /// Times the robot was stopped because the node's command was late or the node had died.
    pub safety_stops: u64,
    pub node_died: bool,
    pub participant: ParticipantReport,
}

enum CmdPublisher {
    Twist(ros2_client::Publisher<Twist>),
    Stamped(ros2_client::Publisher<TwistStamped>, String),
}

impl CmdPublisher {
    fn send(&self, t: Twist) {
        let r = match self {
            Self::Twist(p) => p.publish(t).map_err(|e| format!("{e:?}")),
            Self::Stamped(p, frame) => p
                .publish(TwistStamped {
                    header: Header {
                        stamp: Time::now(),
                        frame_id: frame.clone(),
                    },
                    twist: t,
                })
                .map_err(|e| format!("{e:?}")),
        };
        if let Err(e) = r {
            tracing::warn!("cmd_vel not sent: {e}");
        }
    }
}

/// The node's newest command and when it came (monotonic ns).
#[derive(Clone, Copy)]
struct Command {
    speed_m_s: f64,
    rate_rad_s: f64,
    at_ns: u64,
}

struct DriverCtx {
    me: u32,
    robot: String,
    cfg: Ros2Driver,
    layout: BeamLayout,
    mount: Mounting,
    period_ns: u64,
    max_speed: f64,
    max_rate: f64,
    scans_in: ros2_client::Subscription<LaserScan>,
    poses_in: ros2_client::Subscription<PoseWithCovarianceStamped>,
    cmd_out: CmdPublisher,
    scan: Writer<f32, ScanHeader>,
    pose: Writer<PoseMsg>,
    cmd: Reader<CmdMsg>,
    peers: PeerWatch,
    command: Option<Command>,
    /// The robot is held still for a failure (counted once a stop).
    stopped_for_failure: bool,
    report: Counts,
}

#[derive(Default)]
struct Counts {
    scans: Inflow,
    poses: Inflow,
    commands_received: u64,
    commands_bad: u64,
    commands_limited: u64,
    twists_moving: u64,
    twists_zero: u64,
    safety_stops: u64,
    node_died: bool,
}

/// A message stamped within one period of now (ROS stamps are system time).
fn fresh(stamp: &Time, period_ns: u64) -> bool {
    let age = Time::now().unix_ns() - stamp.unix_ns();
    age.unsigned_abs() <= period_ns as u128
}

impl DriverCtx {
    /// The newest fresh scan of the right frame, resampled straight into the node's sample.
    fn forward_scans(&mut self, c: &CycleInfo) -> Result<(), StageError> {
        let mut newest = None;
        loop {
            match self.scans_in.take() {
                Ok(Some((m, _))) => {
                    self.report.scans.received += 1;
                    if m.header.frame_id != self.cfg.laser_frame {
                        self.report.scans.wrong_frame += 1;
                    } else if !fresh(&m.header.stamp, self.period_ns) {
                        self.report.scans.stale += 1;
                    } else {
                        newest = Some(m);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    self.report.scans.bad += 1;
                    tracing::debug!("scan not read: {e:?}");
                    break;
                }
            }
        }
        let Some(m) = newest else { return Ok(()) };
        let raw = RawScan {
            angle_min_rad: m.angle_min as f64,
            increment_rad: m.angle_increment as f64,
            range_min_m: m.range_min as f64,
            range_max_m: m.range_max as f64,
            ranges: &m.ranges,
        };
        if raw.check().is_err() {
            self.report.scans.bad += 1;
            return Ok(());
        }
        let l = self.layout;
        let header = ScanHeader {
            robot: self.me,
            count: l.beams as u32,
            cycle: c.cycle,
            stamp_ns: monotonic_ns(),
            angle_min_rad: l.angle_min_rad as f32,
            angle_increment_rad: l.increment_rad as f32,
            range_max_m: l.range_max_m as f32,
            _pad: 0,
        };
        let mount = self.mount;
        self.scan
            .publish_with(l.beams, header, |out| resample(&raw, mount, &l, out))?;
        self.report.scans.forwarded += 1;
        Ok(())
    }

    fn forward_poses(&mut self, c: &CycleInfo) -> Result<(), StageError> {
        let mut newest = None;
        loop {
            match self.poses_in.take() {
                Ok(Some((m, _))) => {
                    self.report.poses.received += 1;
                    let p = m.pose.pose;
                    let coord = |v: f64| v.abs() <= asn_world::scenario::limits::MAX_COORD_M;
                    if m.header.frame_id != self.cfg.map_frame {
                        self.report.poses.wrong_frame += 1;
                    } else if !fresh(&m.header.stamp, self.period_ns) {
                        self.report.poses.stale += 1;
                    } else {
                        match p.orientation.yaw() {
                            Some(yaw) if coord(p.position.x) && coord(p.position.y) => {
                                newest = Some((p.position.x, p.position.y, yaw))
                            }
                            _ => self.report.poses.bad += 1,
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    self.report.poses.bad += 1;
                    tracing::debug!("pose not read: {e:?}");
                    break;
                }
            }
        }
        if let Some((x, y, heading)) = newest {
            self.pose.send(PoseMsg {
                robot: self.me,
                _pad: 0,
                cycle: c.cycle,
                stamp_ns: monotonic_ns(),
                x_m: x,
                y_m: y,
                heading_rad: heading,
            })?;
            self.report.poses.forwarded += 1;
        }
        Ok(())
    }

    /// The node's newest command, checked and held to the robot's limits.
    fn take_commands(&mut self) -> Result<(), StageError> {
        while let Some(c) = self.cmd.receive()? {
            let Some(c) = c.value().copied() else { continue };
            self.report.commands_received += 1;
            if c.robot != self.me
                || !c.heading_rate_rad_s.is_finite()
                || !(c.speed_m_s >= 0.0 && c.speed_m_s.is_finite())
            {
                self.report.commands_bad += 1;
                continue;
            }
            let speed = c.speed_m_s.min(self.max_speed);
            let rate = c.heading_rate_rad_s.clamp(-self.max_rate, self.max_rate);
            if speed != c.speed_m_s || rate != c.heading_rate_rad_s {
                self.report.commands_limited += 1;
            }
            self.command = Some(Command {
                speed_m_s: speed,
                rate_rad_s: rate,
                at_ns: monotonic_ns(),
            });
        }
        Ok(())
    }

    /// The twist to send now: the node's command while it is fresh and the node lives, else zero.
    fn twist(&mut self) -> Twist {
        let now = monotonic_ns();
        let life = (COMMAND_LIFE_PERIODS * self.period_ns as f64) as u64;
        let dead = !self.report.node_died && self.peers.dead().contains(&self.robot);
        if dead {
            self.report.node_died = true;
            // A node that told its robot to stand still before it ended is no failure.
            if self.command.is_some_and(|c| c.speed_m_s > 0.0) {
                tracing::warn!("node {} died: stopping the robot", self.robot);
            }
        }
        let live = self
            .command
            .filter(|c| !self.report.node_died && now.saturating_sub(c.at_ns) <= life);
        match live {
            Some(c) if c.speed_m_s > 0.0 => {
                self.stopped_for_failure = false;
                self.report.twists_moving += 1;
                Twist::planar(c.speed_m_s, c.rate_rad_s)
            }
            // The node asked to stand still.
            Some(_) => {
                self.report.twists_zero += 1;
                Twist::default()
            }
            None => {
                if self.command.is_some_and(|c| c.speed_m_s > 0.0) && !self.stopped_for_failure {
                    self.stopped_for_failure = true;
                    self.report.safety_stops += 1;
                    tracing::warn!("no command from node {} in time: stopping the robot", self.robot);
                }
                self.report.twists_zero += 1;
                Twist::default()
            }
        }
    }
}

/// The driver's one stage, at `rate_hz`: sensors to the node, the node's command (or a stop) to the
/// robot.
struct Bridge;

impl Stage<DriverCtx> for Bridge {
    fn name(&self) -> &'static str {
        "bridge"
    }

    fn process(&mut self, d: &mut DriverCtx, c: &CycleInfo) -> Result<(), StageError> {
        d.forward_scans(c)?;
        d.forward_poses(c)?;
        d.take_commands()?;
        let t = d.twist();
        d.cmd_out.send(t);
        Ok(())
    }
}

/// Runs the driver until a stop; the robot is sent zero velocity on the way out, whatever ended it.
pub fn run(o: DriverOptions, domain: &Domain) -> Result<DriverReport, DriverError> {
    let s = &o.scenario.s;
    let me = s
        .robots
        .iter()
        .position(|r| r.name == o.robot)
        .ok_or_else(|| DriverError::NotARobot(o.robot.clone()))?;
    let Some(DriverConfig::Ros2(cfg)) = s.robots[me].driver.clone() else {
        return Err(DriverError::NotReal(o.robot.clone()));
    };
    let mut p = Participant::start(domain, &o.run_prefix, &participant_name(&o.robot))?;
    let mut ros = RosNode::new(cfg.domain_id, &format!("{}_driver", o.robot))?;
    let cmd_out = match cfg.cmd_vel_type {
        CmdVelType::Twist => CmdPublisher::Twist(ros.publish(&cfg.cmd_vel, types::TWIST, cfg.qos.cmd_vel)?),
        CmdVelType::TwistStamped => CmdPublisher::Stamped(
            ros.publish(&cfg.cmd_vel, types::TWIST_STAMPED, cfg.qos.cmd_vel)?,
            cfg.base_frame.clone(),
        ),
    };
    let scans_in = ros.subscribe(&cfg.scan, types::LASER_SCAN, cfg.qos.scan)?;
    let poses_in = ros.subscribe(&cfg.pose, types::POSE_WITH_COVARIANCE_STAMPED, cfg.qos.pose)?;
    p.lap("ros2");
    let t = p.transport();
    let l = &s.laser;
    let fov = l.fov_deg.to_radians();
    let mut ctx = DriverCtx {
        me: me as u32,
        robot: o.robot.clone(),
        layout: BeamLayout {
            beams: l.beams,
            angle_min_rad: -0.5 * fov,
            increment_rad: fov / (l.beams - 1) as f64,
            range_max_m: l.range_max_m,
        },
        mount: Mounting {
            x_m: cfg.laser_offset[0],
            y_m: cfg.laser_offset[1],
            yaw_rad: cfg.laser_offset[2].to_radians(),
        },
        period_ns: (s.period_s * 1e9) as u64,
        max_speed: s.speed_of(me),
        max_rate: s.max_rate_deg_s_of(me).to_radians(),
        scans_in,
        poses_in,
        cmd_out,
        scan: t.writer(&topics::scan(&o.robot, l.beams))?,
        pose: t.writer(&topics::pose(&o.robot))?,
        cmd: t.reader(&topics::cmd(&o.robot))?,
        peers: t.peer_watch()?,
        command: None,
        stopped_for_failure: false,
        cfg,
        report: Counts::default(),
    };
    p.lap("ports");
    let period = Duration::from_secs_f64(1.0 / ctx.cfg.rate_hz);
    let mut ex = Executor::new(period);
    ex.add(Box::new(Bridge), period);
    let mut clock = WallClock::new(monotonic_ns(), period, None, p.stop());
    let result = p.run(&mut ex, &mut ctx, &mut clock);
    // Whatever ended the loop, the robot is left standing still.
    for _ in 0..3 {
        ctx.cmd_out.send(Twist::default());
        ctx.report.twists_zero += 1;
        std::thread::sleep(period.min(Duration::from_millis(50)));
    }
    let c = &ctx.report;
    let report = DriverReport {
        robot: o.robot.clone(),
        scans: c.scans,
        poses: c.poses,
        commands_received: c.commands_received,
        commands_bad: c.commands_bad,
        commands_limited: c.commands_limited,
        twists_moving: c.twists_moving,
        twists_zero: c.twists_zero,
        safety_stops: c.safety_stops,
        node_died: c.node_died,
        participant: p.report(&ex),
    };
    let dir = o.out.join("drivers");
    let written = std::fs::create_dir_all(&dir)
        .map_err(|e| DriverError::Report(format!("{}: {e}", dir.display())))
        .and_then(|()| {
            let text = serde_json::to_string_pretty(&report).map_err(|e| DriverError::Report(e.to_string()))?;
            Ok(asn_runtime::output::write_atomic(
                &dir.join(format!("{}.json", o.robot)),
                text.as_bytes(),
            )?)
        });
    p.finish();
    result?;
    written?;
    Ok(report)
}
