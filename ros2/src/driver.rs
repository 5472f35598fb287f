//! `asn driver ros2`: one process per real robot. Towards the robot it speaks ROS 2 (its laser's
//! `LaserScan`, its localiser's `PoseWithCovarianceStamped`, its base's `Twist`); towards the node it
//! serves the robot services the simulator serves, so the node cannot tell them apart. It stops the
//! robot whenever the node's command is late or the node is gone.

use std::path::PathBuf;
use std::time::Duration;

use asn_runtime::clock::{WallClock, monotonic_ns};
use asn_runtime::participant::ParticipantReport;
use asn_runtime::prelude::*;
use asn_runtime::transport::PeerWatch;
use asn_wire::topics;
use asn_world::driver::{CmdVelType, DriverConfig, Ros2Driver};
use asn_world::msg::{CmdMsg, PoseMsg, ScanHeader};
use asn_world::scenario::Resolved;
use serde::{Deserialize, Serialize};

use crate::dds::{DdsError, RosNode, types};
use crate::msgs::{Header, LaserScan, PoseWithCovarianceStamped, TfMessage, Time, Twist, TwistStamped};
use crate::resample::{BeamLayout, Mounting, RawScan, resample};

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("no robot named `{0}` in the scenario")]
    NotARobot(String),
    #[error("robot `{0}` has no ROS 2 driver in the scenario (`driver = {{ kind = \"ros2\", … }}`)")]
    NotReal(String),
    #[error("{0}")]
    Domain(String),
    #[error(transparent)]
    Dds(#[from] DdsError),
    #[error(transparent)]
    Harness(#[from] asn_runtime::role::HarnessError),
}

asn_runtime::harness_errors!(DriverError);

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
    /// Commands of a cycle the run had already left (a node that woke from a stall): refused.
    pub commands_stale: u64,
    /// Twists sent that carried the node's command, zero ones, and sends DDS refused (a reliable
    /// reader that does not acknowledge fills the writer's window).
    pub twists_moving: u64,
    pub twists_zero: u64,
    pub twists_failed: u64,
    /// Times the robot was stopped because the node's command was late or the node had died.
    pub safety_stops: u64,
    /// Cycles the node's command was held because no fresh scan had been forwarded.
    pub sensor_stops: u64,
    /// Cycles its forward speed was held at zero for an obstacle in its path (it may still turn).
    pub clearance_stops: u64,
    /// Times the node was seen dead (a restarted one commands again).
    pub node_deaths: u64,
    /// How far the robot's pose ever got from its first forwarded one, and how far it turned
    /// from its first heading: a robot that never moved is told at the run's end.
    #[serde(default)]
    pub moved_m: f64,
    #[serde(default)]
    pub turned_deg: f64,
    /// The laser's frame, when the robot's /tf_static placed it (then its mounting, not
    /// `laser_offset`, moved the scans to the robot's centre).
    #[serde(default)]
    pub laser_from_tf: Option<String>,
    pub participant: ParticipantReport,
}

impl DriverReport {
    /// Whether the robot never moved (under 5 cm and 5 degrees from where it was first seen).
    pub fn never_moved(&self) -> bool {
        self.moved_m < 0.05 && self.turned_deg < 5.0
    }

    /// Why, as far as the driver can tell: what it took of the robot's sensors and commands.
    pub fn why_still(&self) -> String {
        let s = &self.scans;
        let p = &self.poses;
        if s.forwarded == 0 || p.forwarded == 0 {
            return format!(
                "scans forwarded {} of {} received ({} in another frame, {} stale), poses forwarded {} of {} ({} in another frame, {} stale)",
                s.forwarded, s.received, s.wrong_frame, s.stale, p.forwarded, p.received, p.wrong_frame, p.stale
            );
        }
        format!(
            "{} commands from its node, {} moving twists sent, {} safety stops, {} sensor stops",
            self.commands_received, self.twists_moving, self.safety_stops, self.sensor_stops
        )
    }
}

enum CmdPublisher {
    Twist(ros2_client::Publisher<Twist>),
    Stamped(ros2_client::Publisher<TwistStamped>, String),
}

impl CmdPublisher {
    /// Whether DDS took it.
    fn send(&self, t: Twist) -> bool {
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
        r.map_err(|e| tracing::warn!("cmd_vel not sent: {e}")).is_ok()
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
    scan_frame: Expected,
    pose_frame: Expected,
    /// The robot's /tf_static, and the frames it places on the robot's base.
    tf_static_in: ros2_client::Subscription<TfMessage>,
    placed: Vec<(String, Mounting)>,
    /// The first pose forwarded (x, y, heading), from which `moved_m` and `turned_deg` count.
    first_pose: Option<(f64, f64, f64)>,
    cmd_out: CmdPublisher,
    scan: Writer<f32, ScanHeader>,
    pose: Writer<PoseMsg>,
    cmd: Reader<CmdMsg>,
    peers: PeerWatch,
    command: Option<Command>,
    /// The run's cycle as the node's newest command gave it, and when that came (monotonic ns).
    run_cycle: Option<(u64, u64)>,
    /// When a scan was last forwarded (monotonic ns).
    scan_at: Option<u64>,
    /// Free distance straight ahead of the robot's body in the last scan.
    front_clear_m: f64,
    radius_m: f64,
    /// The node is seen dead now.
    node_dead: bool,
    /// The robot is held still for a failure (counted once a stop).
    stopped_for_failure: bool,
    report: Counts,
}

/// Forward speed is held at zero when an obstacle is this close ahead of the body: the robot's
/// own reflex, as the simulator's robots have one (a base should still run its collision monitor).
pub const STOP_DISTANCE_M: f64 = 0.2;

/// Most messages of a kind taken in one cycle (a flood cannot hold the cycle), and most that fail
/// to read before the rest wait for the next cycle.
const MAX_TAKEN: usize = 1000;
/// A mounting /tf_static gives is on the robot: within this of its base on every axis.
const MAX_MOUNT_M: f64 = 2.0;
/// Frames the robot's /tf_static may place on its base: enough for its sensors, not a flood.
const MAX_PLACED: usize = 64;
const MAX_ERRORS: usize = 10;

#[derive(Default)]
struct Counts {
    scans: Inflow,
    poses: Inflow,
    commands_received: u64,
    commands_bad: u64,
    commands_limited: u64,
    commands_stale: u64,
    twists_moving: u64,
    twists_zero: u64,
    twists_failed: u64,
    safety_stops: u64,
    sensor_stops: u64,
    clearance_stops: u64,
    node_deaths: u64,
    moved_m: f64,
    turned_deg: f64,
    laser_from_tf: Option<String>,
}

/// Takes what came on `sub` and keeps the newest message of the expected frame stamped within one
/// period of now; the others are counted in `inflow` by why they were refused.
fn take_newest<M: serde::de::DeserializeOwned + 'static>(
    sub: &ros2_client::Subscription<M>,
    inflow: &mut Inflow,
    expected: &Expected,
    period_ns: u64,
    header: impl Fn(&M) -> &Header,
    also: impl Fn(&str) -> bool,
) -> Option<M> {
    let frame = &expected.frame;
    let (mut newest, mut errors) = (None, 0);
    for _ in 0..MAX_TAKEN {
        match sub.take() {
            Ok(Some((m, _))) => {
                inflow.received += 1;
                let h = header(&m);
                if h.frame_id != *frame && !also(&h.frame_id) {
                    if inflow.wrong_frame == 0 {
                        // Said once: every later one is counted in the report.
                        tracing::warn!(
                            "{} in frame `{}`, not `{frame}`: dropped; if that is the robot's, set `{} = \"{}\"` in the scenario",
                            expected.what,
                            h.frame_id,
                            expected.setting,
                            h.frame_id
                        );
                    }
                    inflow.wrong_frame += 1;
                } else if !fresh(&h.stamp, period_ns) {
                    inflow.stale += 1;
                } else {
                    newest = Some(m);
                }
            }
            Ok(None) => break,
            Err(e) => {
                inflow.bad += 1;
                tracing::debug!("a message not read: {e:?}");
                errors += 1;
                if errors >= MAX_ERRORS {
                    break;
                }
            }
        }
    }
    newest
}

/// The frame a topic's messages must carry, and what to tell the user of one that does not.
struct Expected {
    frame: String,
    /// E.g. "a scan on /scan".
    what: String,
    /// The scenario field that names the frame, e.g. `robots[1].driver.laser_frame`.
    setting: String,
}

/// A message stamped within one period of now (ROS stamps are system time).
fn fresh(stamp: &Time, period_ns: u64) -> bool {
    let age = Time::now().unix_ns() - stamp.unix_ns();
    age.unsigned_abs() <= period_ns as u128
}

impl DriverCtx {
    /// What the robot's /tf_static says is mounted on its base: kept by frame, the newest winning.
    fn take_tf_static(&mut self) {
        for _ in 0..MAX_TAKEN {
            let Ok(Some((m, _))) = self.tf_static_in.take() else {
                break;
            };
            for t in m.transforms.iter().filter(|t| t.header.frame_id == self.cfg.base_frame) {
                let v = t.transform.translation;
                let yaw = t.transform.rotation.yaw();
                let near = |c: f64| c.is_finite() && c.abs() <= MAX_MOUNT_M;
                let Some(yaw) = yaw.filter(|_| near(v.x) && near(v.y) && near(v.z)) else {
                    tracing::warn!(
                        "/tf_static: `{}` → `{}` is not a mounting on the robot (not finite, or over {MAX_MOUNT_M} m): ignored",
                        t.header.frame_id,
                        t.child_frame_id
                    );
                    continue;
                };
                let mount = Mounting {
                    x_m: v.x,
                    y_m: v.y,
                    yaw_rad: yaw,
                };
                let full = self.placed.len() >= MAX_PLACED;
                match self.placed.iter_mut().find(|(n, _)| *n == t.child_frame_id) {
                    Some(p) => p.1 = mount,
                    None if !full => self.placed.push((t.child_frame_id.clone(), mount)),
                    None => {}
                }
            }
        }
    }

    /// The newest fresh scan of the right frame, resampled straight into the node's sample.
    fn forward_scans(&mut self) -> Result<(), StageError> {
        self.take_tf_static();
        let placed = &self.placed;
        let newest = take_newest(
            &self.scans_in,
            &mut self.report.scans,
            &self.scan_frame,
            self.period_ns,
            |m| &m.header,
            |f| placed.iter().any(|(n, _)| n == f),
        );
        let Some(m) = newest else { return Ok(()) };
        // The robot's own /tf_static places its laser before `laser_offset` does.
        let mount = match self.placed.iter().find(|(n, _)| *n == m.header.frame_id) {
            Some((n, mount)) => {
                if self.report.laser_from_tf.as_deref() != Some(n.as_str()) {
                    tracing::info!(
                        "the laser's frame `{n}` placed by the robot's /tf_static at ({:.3}, {:.3}) m, {:.1}°",
                        mount.x_m,
                        mount.y_m,
                        mount.yaw_rad.to_degrees()
                    );
                    self.report.laser_from_tf = Some(n.clone());
                }
                *mount
            }
            None => self.mount,
        };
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
        let now = monotonic_ns();
        let header = ScanHeader {
            robot: self.me,
            count: l.beams as u32,
            cycle: self.run_cycle_at(now),
            stamp_ns: now,
            angle_min_rad: l.angle_min_rad as f32,
            angle_increment_rad: l.increment_rad as f32,
            range_max_m: l.range_max_m as f32,
            _pad: 0,
        };
        let radius = self.radius_m;
        let mut front = f64::INFINITY;
        self.scan.publish_with(l.beams, header, |out| {
            resample(&raw, mount, &l, out);
            front = front_clearance(out, &l, radius);
        })?;
        self.front_clear_m = front;
        self.scan_at = Some(now);
        self.report.scans.forwarded += 1;
        Ok(())
    }

    /// The run's cycle at `now`: the newest command's, plus the whole periods since it came.
    fn run_cycle_at(&self, now: u64) -> u64 {
        self.run_cycle
            .map_or(0, |(k, at)| k + now.saturating_sub(at) / self.period_ns.max(1))
    }

    fn forward_poses(&mut self) -> Result<(), StageError> {
        let m = take_newest(
            &self.poses_in,
            &mut self.report.poses,
            &self.pose_frame,
            self.period_ns,
            |m| &m.header,
            |_| false,
        );
        let coord = |v: f64| v.abs() <= asn_world::scenario::limits::MAX_COORD_M;
        let newest = m.and_then(|m| {
            let p = m.pose.pose;
            let yaw = p
                .orientation
                .yaw()
                .filter(|_| coord(p.position.x) && coord(p.position.y));
            if yaw.is_none() {
                self.report.poses.bad += 1;
            }
            Some((p.position.x, p.position.y, yaw?))
        });
        if let Some((x, y, heading)) = newest {
            let (x0, y0, h0) = *self.first_pose.get_or_insert((x, y, heading));
            let r = &mut self.report;
            r.moved_m = r.moved_m.max((x - x0).hypot(y - y0));
            let turn = (heading - h0).sin().atan2((heading - h0).cos()).abs().to_degrees();
            r.turned_deg = r.turned_deg.max(turn);
            let now = monotonic_ns();
            self.pose.send(PoseMsg {
                robot: self.me,
                _pad: 0,
                cycle: self.run_cycle_at(now),
                stamp_ns: now,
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
            let now = monotonic_ns();
            // A command of a cycle the run has left was planned on old sensing.
            if self.run_cycle.is_some() && c.cycle + 1 < self.run_cycle_at(now) {
                self.report.commands_stale += 1;
                continue;
            }
            // A command after a death is a restarted node's.
            self.node_dead = false;
            if self.run_cycle.is_none_or(|(k, _)| c.cycle >= k) {
                self.run_cycle = Some((c.cycle, now));
            }
            let speed = c.speed_m_s.min(self.max_speed);
            let rate = c.heading_rate_rad_s.clamp(-self.max_rate, self.max_rate);
            if speed != c.speed_m_s || rate != c.heading_rate_rad_s {
                self.report.commands_limited += 1;
            }
            self.command = Some(Command {
                speed_m_s: speed,
                rate_rad_s: rate,
                at_ns: now,
            });
        }
        Ok(())
    }

    /// The twist to send now: the node's command while it is fresh, the node lives and the sensors
    /// it plans on are fresh, else zero; no forward speed with an obstacle right ahead.
    fn twist(&mut self) -> Twist {
        let now = monotonic_ns();
        let life = (COMMAND_LIFE_PERIODS * self.period_ns as f64) as u64;
        let dead = self.peers.dead().contains(&self.robot);
        if dead && !self.node_dead {
            self.report.node_deaths += 1;
            if self.command.is_some_and(|c| c.speed_m_s > 0.0) && !self.stopped_for_failure {
                tracing::warn!("node {} died: stopping the robot", self.robot);
                self.report.safety_stops += 1;
                self.stopped_for_failure = true;
            }
            // Only a command from after the death (a restarted node's) moves the robot again.
            self.command = None;
        }
        self.node_dead |= dead;
        let fresh = |at: Option<u64>| at.is_some_and(|at| now.saturating_sub(at) <= life);
        // Scans gate the command; a pose does not, since AMCL publishes one only when it updates
        // (every 0.25 m by default), and the node plans from the newest between them.
        let sensed = fresh(self.scan_at);
        let live = self
            .command
            .filter(|c| !self.node_dead && now.saturating_sub(c.at_ns) <= life);
        match live {
            Some(c) if c.speed_m_s > 0.0 => {
                self.stopped_for_failure = false;
                if !sensed {
                    self.report.sensor_stops += 1;
                    Twist::default()
                } else if self.front_clear_m < STOP_DISTANCE_M {
                    self.report.clearance_stops += 1;
                    Twist::planar(0.0, c.rate_rad_s)
                } else {
                    Twist::planar(c.speed_m_s, c.rate_rad_s)
                }
            }
            // The node asked to stand still.
            Some(_) => Twist::default(),
            None => {
                if self.command.is_some_and(|c| c.speed_m_s > 0.0) && !self.stopped_for_failure {
                    self.stopped_for_failure = true;
                    self.report.safety_stops += 1;
                    tracing::warn!("no command from node {} in time: stopping the robot", self.robot);
                }
                Twist::default()
            }
        }
    }

    fn send(&mut self, t: Twist) {
        if !self.cmd_out.send(t) {
            self.report.twists_failed += 1;
        } else if t.linear.x != 0.0 || t.angular.z != 0.0 {
            self.report.twists_moving += 1;
        } else {
            self.report.twists_zero += 1;
        }
    }
}

/// The free distance straight ahead of a body of `radius` (its corridor as wide as itself), from a
/// scan in the robot's frame.
fn front_clearance(ranges: &[f32], l: &BeamLayout, radius: f64) -> f64 {
    let mut clear = f64::INFINITY;
    for (j, r) in ranges.iter().enumerate() {
        let r = *r as f64;
        if r >= l.range_max_m {
            continue;
        }
        // Something within the body's radius touches it, wherever it is.
        if r <= radius {
            return 0.0;
        }
        let b = l.angle_min_rad + j as f64 * l.increment_rad;
        let (x, y) = (r * b.cos(), r * b.sin());
        if x > 0.0 && y.abs() < radius {
            clear = clear.min(x - radius);
        }
    }
    clear
}

/// The driver's one stage, at `rate_hz`: sensors to the node, the node's command (or a stop) to the
/// robot.
struct Bridge;

impl Stage<DriverCtx> for Bridge {
    fn name(&self) -> &'static str {
        "bridge"
    }

    fn process(&mut self, d: &mut DriverCtx, _: &CycleInfo) -> Result<(), StageError> {
        d.forward_scans()?;
        d.forward_poses()?;
        d.take_commands()?;
        let t = d.twist();
        d.send(t);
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
    let domain = cfg.domain().map_err(DriverError::Domain)?;
    let mut ros = RosNode::new(domain, &format!("{}_driver", o.robot))?;
    let cmd_out = match cfg.cmd_vel_type {
        CmdVelType::Twist => CmdPublisher::Twist(ros.publish(&cfg.cmd_vel, types::TWIST, cfg.qos.cmd_vel)?),
        CmdVelType::TwistStamped => CmdPublisher::Stamped(
            ros.publish(&cfg.cmd_vel, types::TWIST_STAMPED, cfg.qos.cmd_vel)?,
            cfg.base_frame.clone(),
        ),
    };
    let scans_in = ros.subscribe(&cfg.scan, types::LASER_SCAN, cfg.qos.scan)?;
    let poses_in = ros.subscribe(&cfg.pose, types::POSE_WITH_COVARIANCE_STAMPED, cfg.qos.pose)?;
    let tf_static_in = ros.subscribe_latched("/tf_static", types::TF_MESSAGE)?;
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
        scan_frame: Expected {
            frame: cfg.laser_frame.clone(),
            what: format!("a scan on {}", cfg.scan),
            setting: format!("robots[{me}].driver.laser_frame"),
        },
        pose_frame: Expected {
            frame: cfg.map_frame.clone(),
            what: format!("a pose on {}", cfg.pose),
            setting: format!("robots[{me}].driver.map_frame"),
        },
        first_pose: None,
        tf_static_in,
        placed: Vec::new(),
        cmd_out,
        scan: t.writer(&topics::scan(&o.robot, l.beams))?,
        pose: t.writer(&topics::pose(&o.robot))?,
        cmd: t.reader(&topics::cmd(&o.robot))?,
        peers: t.peer_watch()?,
        command: None,
        run_cycle: None,
        scan_at: None,
        front_clear_m: f64::INFINITY,
        radius_m: s.platform.radius_m,
        node_dead: false,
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
        ctx.send(Twist::default());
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
        commands_stale: c.commands_stale,
        twists_moving: c.twists_moving,
        twists_zero: c.twists_zero,
        twists_failed: c.twists_failed,
        safety_stops: c.safety_stops,
        sensor_stops: c.sensor_stops,
        clearance_stops: c.clearance_stops,
        node_deaths: c.node_deaths,
        moved_m: c.moved_m,
        turned_deg: c.turned_deg,
        laser_from_tf: c.laser_from_tf.clone(),
        participant: p.report(&ex),
    };
    let written = asn_runtime::role::write_report(&o.out.join("drivers").join(format!("{}.json", o.robot)), &report);
    p.finish();
    result?;
    written?;
    Ok(report)
}
