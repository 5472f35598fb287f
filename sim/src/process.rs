//! The simulator process: it plays the robots over the same services a robot driver would use. As a
//! participant its clock is the lockstep driver: each cycle it applies the last commands and moves the
//! world, publishes every robot's scan and pose and the ground truth, then the tick.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use asn_runtime::clock::monotonic_ns;
use asn_runtime::output::RowFile;
use asn_runtime::participant::ParticipantReport;
use asn_runtime::prelude::*;
use asn_runtime::role::HarnessError;
use asn_runtime::transport::RemoteConfig;
use asn_wire::topics;
use asn_world::inputs::MapInputs;
use asn_world::msg::{CmdMsg, PoseMsg, ScanHeader};
use asn_world::prior_image::PriorImage;
use asn_world::scenario::{ClockMode, PriorKind, Resolved, Scenario};
use rand::Rng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::person::Person;
use crate::world::{SimWorld, WorldError};

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error(transparent)]
    Map(#[from] asn_world::MapError),
    #[error(transparent)]
    Harness(#[from] HarnessError),
}

asn_runtime::harness_errors!(SimError);

/// `sim.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimReport {
    pub cycles: u64,
    /// The run was stopped (Ctrl-C, SIGTERM) before its last cycle.
    pub stopped: bool,
    /// Contacts of the robots, counted once each, by kind.
    pub collisions: crate::robot::Contacts,
    pub missed_commands: u64,
    /// Commands that failed their checks.
    pub bad_commands: u64,
    /// Lockstep cycles in which a robot's command had not come over Zenoh in time.
    pub late_commands: u64,
    pub gone_participants: Vec<String>,
    /// The cycle each participant that died failed to finish.
    pub gone_at: BTreeMap<String, u64>,
    /// Follower-cycles the lockstep went on without (`failures.lockstep_timeout_s`).
    pub passed_over: u64,
    /// Each return of a participant restarted after a crash (`on_crash = "restart"`): the cycle it
    /// failed to finish and the first it ran again.
    pub rejoins: Vec<RejoinEntry>,
    pub first_detectable_s: Option<f64>,
    /// Cycles in which a robot followed a command from ROS 2 (`--ros2`) instead of its node's.
    #[serde(default)]
    pub ros2_commands: u64,
    pub wall_s: f64,
    /// Monotonic time at which every follower was up and connected (the common start).
    pub ready_monotonic_ns: u64,
    /// iceoryx2 shared memory of the run's domain once everything was connected.
    pub shm_mb: f64,
    pub participant: ParticipantReport,
}

/// A participant back from a restart, as `sim.json` lists it.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RejoinEntry {
    pub name: String,
    pub failed_cycle: u64,
    pub back_at_cycle: u64,
}

/// Draws a person start from the scenario's prior (rejection sampling over free space).
pub fn prior_sampler(
    s: &Scenario,
    image: Option<PriorImage>,
) -> impl FnOnce(&mut StdRng, &asn_world::OccupancyMap) -> Option<[f64; 2]> + '_ {
    move |rng, map| {
        for _ in 0..100_000 {
            let (x, y) = match s.prior.kind {
                PriorKind::Gaussians if !s.prior.components.is_empty() => {
                    let total: f64 = s.prior.components.iter().map(|c| c.weight).sum();
                    let mut pick = rng.random_range(0.0..total);
                    let c = s
                        .prior
                        .components
                        .iter()
                        .find(|c| {
                            pick -= c.weight;
                            pick <= 0.0
                        })
                        .unwrap_or(&s.prior.components[0]);
                    let n = Normal::new(0.0, c.sigma_m).ok()?;
                    (c.x_m + n.sample(rng), c.y_m + n.sample(rng))
                }
                _ => (
                    map.origin_m[0] + rng.random_range(0.0..map.width_m()),
                    map.origin_m[1] + rng.random_range(0.0..map.height_m()),
                ),
            };
            if let Some(img) = &image {
                let (u, v) = (
                    (x - map.origin_m[0]) / map.width_m(),
                    (y - map.origin_m[1]) / map.height_m(),
                );
                if !img.covers(u, v) || rng.random_range(0.0..1.0) > img.at(u, v) as f64 {
                    continue;
                }
            }
            if Person::fits(map, x, y) {
                return Some([x, y]);
            }
        }
        None
    }
}

/// The simulated robots shown elsewhere too (ROS 2, with `asn sim --ros2`): each cycle's scan and
/// pose go out, and a command from there may drive a robot ahead of its node's.
pub trait Mirror {
    /// `robot` is the simulator's index: its place among the simulated robots.
    fn publish(&mut self, robot: usize, ranges: &[f32], pose: asn_world::Pose2);
    /// A fresh command for `robot`, as (heading rate, speed), or None.
    fn command(&mut self, robot: usize) -> Option<(f64, f64)>;
}

struct RobotPorts {
    /// Its index in the scenario (real robots are not simulated, so it may differ from its place).
    index: u32,
    scan: Writer<f32, ScanHeader>,
    pose: Writer<PoseMsg>,
    cmd: Reader<CmdMsg>,
    /// Cycles in a row without this robot's command: one that stopped sending is not waited for.
    silent: u64,
    /// Its node's index among the lockstep followers.
    follower: usize,
}

/// Cycles without a command after which a robot's next one is no longer waited for.
const SILENT_CYCLES: u64 = 3;

/// What the simulator's one stage works on.
struct SimCtx {
    world: SimWorld,
    ports: Vec<RobotPorts>,
    truth: RowFile,
    lockstep: bool,
    period_s: f64,
    first_detectable: Option<f64>,
    bad_commands: u64,
    /// Lockstep cycles whose command of a robot had not come over Zenoh in time.
    late_commands: u64,
    ticks: u64,
    /// The followers as the lockstep driver found them: the commands of robots that died or were
    /// passed over are not waited for.
    followers: std::sync::Arc<Vec<std::sync::atomic::AtomicU8>>,
    mirror: Option<Box<dyn Mirror>>,
    /// A scan kept for the mirror (allocated once).
    mirrored: Vec<f32>,
    ros2_commands: u64,
}

impl SimCtx {
    fn publish(&mut self, c: &CycleInfo) -> Result<(), StageError> {
        let laser = self.world.laser;
        self.world.cast_all();
        for (i, p) in self.ports.iter().enumerate() {
            let header = ScanHeader {
                robot: p.index,
                count: laser.beams as u32,
                cycle: c.cycle,
                stamp_ns: c.stamp_ns,
                angle_min_rad: laser.angle_min_rad() as f32,
                angle_increment_rad: laser.angle_increment_rad() as f32,
                range_max_m: laser.range_max_m as f32,
                _pad: 0,
            };
            // The scan, noise drawn in robot order, is written straight into the shared-memory sample.
            let (world, kept, mirror) = (&mut self.world, &mut self.mirrored, self.mirror.is_some());
            p.scan.publish_with(laser.beams, header, |ranges| {
                world.measured_scan(i, ranges);
                if mirror {
                    kept.clear();
                    kept.extend_from_slice(ranges);
                }
            })?;
            let pose = self.world.localised_pose(i);
            if let Some(m) = &mut self.mirror {
                m.publish(i, &self.mirrored, pose);
            }
            p.pose.send(PoseMsg {
                robot: p.index,
                _pad: 0,
                cycle: c.cycle,
                stamp_ns: c.stamp_ns,
                x_m: pose.x_m,
                y_m: pose.y_m,
                heading_rad: pose.heading_rad,
            })?;
        }
        Ok(())
    }

    /// The newest command of each robot (of cycle `cycle` in lockstep); none counts as a miss.
    fn apply_commands(&mut self, cycle: Option<u64>) -> Result<(), StageError> {
        for (i, p) in self.ports.iter_mut().enumerate() {
            // Over Zenoh a node's done may come before its command.
            let dead = self
                .followers
                .get(p.follower)
                .is_some_and(|g| g.load(std::sync::atomic::Ordering::Relaxed) != 0);
            if let Some(k) = cycle
                && p.silent < SILENT_CYCLES
                && !dead
                && !p.cmd.wait_through(k, REMOTE_WAIT)
            {
                self.late_commands += 1;
            }
            let mut fresh = None;
            while let Some(c) = p.cmd.receive()? {
                let Some(c) = c.value().copied() else { continue };
                // Another robot's command, or no number: dropped and counted.
                if c.robot != p.index
                    || !c.heading_rate_rad_s.is_finite()
                    || !(0.0..f64::INFINITY).contains(&c.speed_m_s)
                {
                    self.bad_commands += 1;
                } else if c.speed_m_s == 0.0 {
                    // A stop holds whatever cycle it came in.
                    fresh = Some((0.0, 0.0));
                } else if cycle.is_none_or(|k| c.cycle == k) {
                    fresh = Some((c.heading_rate_rad_s, c.speed_m_s));
                }
            }
            p.silent = if fresh.is_some() { 0 } else { p.silent + 1 };
            if let Some(c) = self.mirror.as_mut().and_then(|m| m.command(i)) {
                fresh = Some(c);
                self.ros2_commands += 1;
            }
            self.world.robots[i].command(fresh);
        }
        Ok(())
    }

    fn write_truth(&mut self, c: &CycleInfo) -> Result<(), StageError> {
        let t_s = c.cycle as f64 * self.period_s;
        let (truth, first) = (&mut self.truth, &mut self.first_detectable);
        self.world.each_truth(|row| {
            if row.detectable && first.is_none() {
                *first = Some(t_s);
            }
            truth.row(format_args!(
                "{:.1},{},{:.4},{:.4},{:.4},{}",
                t_s,
                row.body,
                row.x_m,
                row.y_m,
                row.heading_rad,
                u8::from(row.detectable)
            ));
        });
        self.truth.commit().map_err(|e| StageError::failed("world", e))
    }
}

/// The world's cycle: the commands of the last cycle applied and one period of motion (from the
/// second cycle on), then this cycle's scans, poses and ground truth.
struct WorldStep;

impl Stage<SimCtx> for WorldStep {
    fn name(&self) -> &'static str {
        "world"
    }

    fn process(&mut self, s: &mut SimCtx, c: &CycleInfo) -> Result<(), StageError> {
        if c.cycle > 0 {
            let of = s.lockstep.then(|| c.cycle - 1);
            s.apply_commands(of)?;
            s.world.step(s.period_s);
        }
        s.publish(c)?;
        s.write_truth(c)?;
        s.ticks = c.cycle + 1;
        Ok(())
    }
}

/// How the simulator process was asked to run.
pub struct SimOptions {
    pub scenario: Resolved,
    /// The run's map and prior image, as its launcher read them.
    pub maps: MapInputs,
    pub run_prefix: String,
    /// Lockstep followers: the nodes, then the monitor, by participant index.
    pub participants: Vec<String>,
    pub out: PathBuf,
    /// Zenoh endpoints, for the topics that leave this host (the placement is the scenario's).
    pub remote: RemoteConfig,
    /// The scheduling of its cycle: its ticks are every node's clock.
    pub rt: asn_runtime::rt::RtSettings,
    /// Where else the simulated robots are shown (ROS 2).
    pub mirror: Option<Box<dyn Mirror>>,
}

/// How long the simulator waits for readers over Zenoh, and for a command of the last cycle.
const REMOTE_WAIT: Duration = Duration::from_secs(60);

/// Runs the simulator until its last cycle or a stop, and writes `sim.json` (also when it failed).
pub fn run(o: SimOptions, domain: &Domain) -> Result<SimReport, SimError> {
    let remote = RemoteConfig {
        placement: asn_wire::hosts::placement(&o.scenario, asn_wire::hosts::SIM),
        ..o.remote.clone()
    };
    let mut p = Participant::start_with(domain, &o.run_prefix, asn_wire::hosts::SIM, &remote)?;
    if asn_wire::hosts::spans_hosts(&o.scenario) {
        p.survey_host();
    }
    // Before the world is made, so the threads that cast its scans inherit the policy.
    let rt = asn_runtime::rt::apply(&o.rt)?;
    for w in &rt.warnings {
        tracing::warn!("{w}; running with {}", rt.policy);
    }
    let s = &o.scenario.s;
    let MapInputs { map, prior_image } = o.maps;
    let world = SimWorld::new(s, map, prior_sampler(s, prior_image))?;
    p.lap("world");
    let t = p.transport();
    let mut ports = Vec::new();
    for i in crate::world::simulated(s) {
        let r = &s.robots[i];
        ports.push(RobotPorts {
            index: i as u32,
            scan: t.writer(&topics::scan(&r.name, s.laser.beams))?,
            pose: t.writer(&topics::pose(&r.name))?,
            cmd: t.reader(&topics::cmd(&r.name))?,
            silent: 0,
            follower: o.participants.iter().position(|p| *p == r.name).unwrap_or(usize::MAX),
        });
    }
    let names = o.participants.clone();
    let indices = move |dead: Vec<String>| {
        names
            .iter()
            .enumerate()
            .filter(|(_, n)| dead.contains(n))
            .map(|(i, _)| i)
            .collect::<Vec<_>>()
    };
    let cycles = (s.duration_s / s.period_s).round() as u64;
    let period = Duration::from_secs_f64(s.period_s);
    let realtime = s.clock == ClockMode::Realtime;
    let peers = t.peer_watch()?;
    // On the wall clock the dead are looked for beside the cycles (a thousand take up to half a
    // second); in lockstep, when a barrier asks.
    let check_alive: Box<dyn FnMut() -> (Vec<usize>, std::time::Instant)> = if realtime {
        let watch = peers
            .in_background(Duration::from_secs(1))
            .map_err(HarnessError::Thread)?;
        Box::new(move || {
            let (dead, at) = watch.dead();
            (indices(dead), at)
        })
    } else {
        Box::new(move || {
            let at = std::time::Instant::now();
            (indices(peers.dead()), at)
        })
    };
    let mut driver = LockstepDriver::new(
        t,
        o.participants.len(),
        period,
        cycles,
        realtime.then(monotonic_ns),
        check_alive,
        p.stop(),
    )?;
    driver.timeout = s.failures.lockstep_timeout_s.map(Duration::from_secs_f64);
    // The scenario holds pace in [1e-3, 1e6] and the period in its range: the quotient fits.
    driver.pace = s.pace.and_then(|x| Duration::try_from_secs_f64(s.period_s / x).ok());
    if s.on_crash == asn_world::scenario::OnCrash::Restart {
        // The longest back-off, and as long again to start.
        let window = 2 * asn_runtime::launcher::MAX_BACKOFF;
        // The nodes keep checkpoints; the monitor does not and is not restarted.
        let restarted = o
            .participants
            .iter()
            .map(|p| s.robots.iter().any(|r| &r.name == p))
            .collect();
        driver.restart = Some(asn_runtime::lockstep::RestartWait {
            restarted,
            max: s.restart.max,
            window,
        });
    }
    let mut ctx = SimCtx {
        world,
        ports,
        truth: RowFile::create(
            &o.out.join("ground_truth.csv"),
            "t_s,body,x_m,y_m,heading_rad,detectable",
        )?,
        lockstep: !realtime,
        period_s: s.period_s,
        first_detectable: None,
        bad_commands: 0,
        late_commands: 0,
        ticks: 0,
        followers: driver.follower_states(),
        mirrored: Vec::with_capacity(if o.mirror.is_some() { s.laser.beams } else { 0 }),
        mirror: o.mirror,
        ros2_commands: 0,
    };
    p.lap("ports");
    let t0 = std::time::Instant::now();
    let result = run_world(&mut p, &mut driver, &mut ctx, cycles, period, domain);
    // Every exit path tells the followers to stop.
    let _ = driver.stop_followers();
    let (ready_monotonic_ns, shm_mb, ex) = match result {
        Ok(r) => r,
        Err(e) => {
            p.finish();
            return Err(e);
        }
    };
    let report = SimReport {
        cycles: ctx.ticks,
        stopped: ctx.ticks < cycles || (ctx.lockstep && !driver.finished),
        collisions: ctx.world.contacts(),
        missed_commands: ctx.world.robots.iter().map(|r| r.missed_commands).sum(),
        bad_commands: ctx.bad_commands,
        late_commands: ctx.late_commands,
        gone_participants: driver
            .gone
            .iter()
            .zip(&o.participants)
            .filter(|(g, _)| **g)
            .map(|(_, n)| n.clone())
            .collect(),
        gone_at: driver
            .gone_at
            .iter()
            .zip(&o.participants)
            .filter_map(|(g, n)| Some((n.clone(), (*g)?)))
            .collect(),
        passed_over: driver.passed_over,
        rejoins: driver
            .rejoins
            .iter()
            .map(|r| RejoinEntry {
                name: o.participants.get(r.follower).cloned().unwrap_or_default(),
                failed_cycle: r.failed,
                back_at_cycle: r.back_at,
            })
            .collect(),
        first_detectable_s: ctx.first_detectable,
        ros2_commands: ctx.ros2_commands,
        wall_s: t0.elapsed().as_secs_f64(),
        ready_monotonic_ns,
        shm_mb,
        participant: p.report(&ex),
    };
    let written = asn_runtime::role::write_report(&o.out.join("sim.json"), &report);
    p.finish();
    written?;
    Ok(report)
}

/// Waits for every follower, then runs the world's cycles; the last cycle's commands move the world
/// once more when every follower finished it. Returns the common start and the shared memory then.
fn run_world(
    p: &mut Participant,
    driver: &mut LockstepDriver,
    ctx: &mut SimCtx,
    cycles: u64,
    period: Duration,
    domain: &Domain,
) -> Result<(u64, f64, Executor<SimCtx>), SimError> {
    if driver.wait_ready()? == asn_runtime::lockstep::Barrier::Stopped {
        return Err(HarnessError::Interrupted.into());
    }
    p.transport().wait_matched(REMOTE_WAIT)?;
    // Every node is up: the connections to them are made before the clock starts, not in the
    // first cycle.
    p.transport().update_connections();
    driver.connect();
    let ready_monotonic_ns = monotonic_ns();
    driver.start_wall_clock_at(ready_monotonic_ns);
    let shm_mb = domain.shm_bytes() as f64 / 1e6;
    let mut ex = Executor::new(period);
    ex.add(Box::new(WorldStep), period);
    p.run(&mut ex, ctx, driver)?;
    if ctx.lockstep && driver.finished && cycles > 0 {
        ctx.apply_commands(Some(cycles - 1))
            .map_err(asn_runtime::participant::RunError::from)?;
        ctx.world.step(ctx.period_s);
    }
    Ok((ready_monotonic_ns, shm_mb, ex))
}
