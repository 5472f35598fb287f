//! The monitor's stage and its end of run.

use std::collections::BTreeMap;
use std::path::PathBuf;

use asn_runtime::lockstep::Membership;
use asn_runtime::output::RowFile;
use asn_runtime::participant::RunError;
use asn_runtime::prelude::*;
use asn_search::detection::{DetectionModel, Footprint};
use asn_search::filter_map::FilterMap;
use asn_search::grid::{DensityGrid, check_cells, hellinger};
use asn_search::motion::{MotionModel, MotionScratch, RandomWalk, TabulatedMotion};
use asn_search::setup;
use asn_wire::topics;
use asn_world::Pose2;
use asn_world::msg::{GridHeader, ObservationMsg, ScanHeader};
use asn_world::scenario::{ClockMode, Resolved};
use serde::{Deserialize, Serialize};

use crate::MonitorError;
use crate::pictures::{self, Snapshot};
use crate::view::{LinkState, RobotState, View, ViewSinks};

/// `monitor.json`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorReport {
    pub cycles: u64,
    pub pk_final_per_node: BTreeMap<String, f64>,
    pub pk_central_final: f64,
    /// The smallest Hellinger affinity of a node's estimate to the centralized one over the run.
    pub affinity_to_central_min: f64,
    /// The largest amount by which the hub's P_k exceeded the centralized filter's at any cycle: a
    /// decentralized filter that counts no information twice stays at or below it (up to a small
    /// ε from prediction, see ARCHITECTURE.md).
    pub hub_over_central_max: Option<f64>,
    /// The same over every node, survivors of a failure included.
    pub node_over_central_max: Option<f64>,
    pub detected: bool,
    pub detection_time_s: Option<f64>,
    pub detected_by: Option<String>,
    pub snapshots: Vec<String>,
    /// Observations and estimates that failed their checks: dropped.
    pub bad_messages: u64,
    /// Cycles in which a node's messages had not come over Zenoh in time.
    pub late_messages: u64,
    /// Detections the centralized filter could not take (no mass where the person was seen).
    pub unfused_detections: u64,
}

/// One robot as the monitor sees it.
struct Watched {
    observations: CycleReader<ObservationMsg>,
    estimates: CycleReader<f32, GridHeader>,
    /// The robot's scans, read only when the run is recorded or watched live (and never a real
    /// robot's on another computer: they stay between its driver and its node).
    scans: Option<CycleReader<f32, ScanHeader>>,
    last: Option<ObservationMsg>,
    estimate: DensityGrid,
    trajectory: Vec<(f64, f64)>,
    pk: Vec<(f64, f64)>,
    affinity: Vec<(f64, f64)>,
    /// When the node sent a grid, and its affinity then (the picture's marks).
    sends: Vec<(f64, f64)>,
    messages_sent: u64,
    /// Cycles in a row without this robot's observation.
    silent: u64,
}

/// Cycles without an observation after which a node's messages are no longer waited for.
const SILENT_CYCLES: u64 = 3;

/// An observation of robot `i` with finite numbers in their ranges.
fn observation_ok(o: &ObservationMsg, i: usize) -> bool {
    let coord = |v: f64| v.abs() <= asn_world::scenario::limits::MAX_COORD_M;
    o.node as usize == i
        && coord(o.x_m)
        && coord(o.y_m)
        && o.heading_rad.is_finite()
        // P_k is 1 − Q in f64: a volume rounded just above one gives a P_k just below zero.
        && (-1e-6..=1.0).contains(&o.pk)
        && o.affinity_to_channel_min <= 0.0
}

/// Above this many nonzeros (8 bytes each) the tabulated matrices cost more memory than the check
/// is worth: 4 M is about 60,000 free cells at 0.1 m and the paper's σ, 3 times the paper's office.
const TABULATED_MAX_NONZEROS: usize = 4_000_000;

/// The centralized filter's prediction: the tabulated operator, built by code independent of the
/// nodes', where it fits; past `TABULATED_MAX_NONZEROS` the nodes' own separable operator, which
/// needs a few grids of memory instead of 270 MB at 600 x 1000 cells.
enum Reference {
    Tabulated(TabulatedMotion, Vec<f32>),
    Separable(MotionModel, MotionScratch),
}

impl Reference {
    fn new(map: &FilterMap, walk: RandomWalk) -> Result<Self, MonitorError> {
        let nonzeros = TabulatedMotion::nonzeros_at_most(map, walk)?;
        Ok(if nonzeros <= TABULATED_MAX_NONZEROS {
            Self::Tabulated(TabulatedMotion::new(map, walk)?, vec![0.0; map.geom.len()])
        } else {
            tracing::info!(
                "centralized filter: the nodes' separable prediction (the tabulated one would hold {nonzeros} nonzeros)"
            );
            let motion = MotionModel::new(map, walk)?;
            let scratch = motion.scratch();
            Self::Separable(motion, scratch)
        })
    }

    fn predict(&mut self, grid: &mut DensityGrid) {
        match self {
            Self::Tabulated(m, scratch) => m.predict(grid, scratch),
            Self::Separable(m, scratch) => m.predict(grid, scratch),
        }
    }
}

struct Monitor {
    r: Resolved,
    map: FilterMap,
    /// Each robot's detection model and footprint: the centralized filter applies every look with
    /// the sensor that made it.
    det: Vec<DetectionModel>,
    motion: Reference,
    footprint: Vec<Footprint>,
    central: DensityGrid,
    watched: Vec<Watched>,
    names: Vec<String>,
    view: Option<View>,
    /// This cycle's robots and links for the view's scene.
    scene_robots: Vec<RobotState>,
    scene_links: Vec<((usize, usize), LinkState)>,
    out: PathBuf,
    affinity_min: f64,
    hub_over_central_max: f64,
    node_over_central_max: f64,
    detection: Option<(f64, usize)>,
    snapshots: Vec<String>,
    pending_snapshots: Vec<f64>,
    cycles: u64,
    total: u64,
    /// A received estimate, checked here before it replaces the robot's.
    incoming: DensityGrid,
    bad_messages: u64,
    /// Cycles in which a node's messages had not come over Zenoh in time.
    late_messages: u64,
    unfused_detections: u64,
    csv: RowFile,
    /// Who is alive, and each robot's index among the lockstep followers: a robot that died is
    /// not waited for.
    members: Membership,
    follower_of: Vec<usize>,
    /// The centralized filter's P_k over time, for the picture.
    central_pk: Vec<(f64, f64)>,
    /// When a live node did not run its cycle (restarting, or hung and passed over), for the picture.
    missed: Vec<(f64, f64)>,
    /// Where each node's estimate also goes as it comes (ROS 2, with --ros2).
    estimates_out: Option<Box<dyn EstimateSink>>,
}

/// What takes every node's estimate as the monitor receives it: robot `robot` (the scenario's
/// index), `cells` on the filter's grid `geom`.
pub trait EstimateSink {
    fn estimate(&mut self, robot: usize, geom: &asn_world::GridGeometry, cells: &[f32]);
}

impl Monitor {
    /// Everything the nodes published for cycle `j`; the centralized filter takes one step.
    fn process(&mut self, j: u64) -> Result<(), MonitorError> {
        let t_s = j as f64 * self.r.s.period_s;
        self.motion.predict(&mut self.central);
        // After the last tick (the final flush) no membership comes: nothing to wait for.
        let wait = if j + 1 < self.total {
            REMOTE_WAIT
        } else {
            std::time::Duration::ZERO
        };
        self.members.update(j + 1, wait)?;
        for i in 0..self.watched.len() {
            let alive = self.members.finished(self.follower_of[i], j);
            if !alive && self.members.gone_at(self.follower_of[i]).is_none() {
                let period = self.r.s.period_s;
                match self.missed.last_mut() {
                    Some(last) if (last.1 - t_s).abs() < 1e-9 => last.1 = t_s + period,
                    _ => self.missed.push((t_s, t_s + period)),
                }
            }
            let w = &mut self.watched[i];
            // Over Zenoh the tick may come before a node's messages of the cycle (the node sent
            // them before it reported done); a node that died or stopped sending is not waited for.
            if alive && w.silent < SILENT_CYCLES {
                let waits = [
                    w.observations.wait_through(j, REMOTE_WAIT),
                    w.estimates.wait_through(j, REMOTE_WAIT),
                    w.scans.as_ref().is_none_or(|s| s.wait_through(j, REMOTE_WAIT)),
                ];
                if waits.contains(&false) {
                    self.late_messages += 1;
                }
            }
            let mut got = None;
            while let Some(o) = w.observations.next_of(j)? {
                match o.value().copied().filter(|o| observation_ok(o, i)) {
                    Some(o) => got = Some(o),
                    None => self.bad_messages += 1,
                }
            }
            while let Some(e) = w.estimates.next_of(j)? {
                let h = e.header();
                let fits = e.payload().len() == self.incoming.cells().len()
                    && h.sender as usize == i
                    && h.volume > 0.0
                    && h.volume <= 1.0 + 1e-9;
                if !fits {
                    self.bad_messages += 1;
                    continue;
                }
                // Checked in our own copy: the shared sample could change while it is read.
                self.incoming.copy_from_slice(e.payload(), h.volume);
                if check_cells(self.incoming.cells()).is_ok() {
                    std::mem::swap(&mut w.estimate, &mut self.incoming);
                    if let Some(sink) = &mut self.estimates_out {
                        sink.estimate(i, &self.map.geom, w.estimate.cells());
                    }
                } else {
                    self.bad_messages += 1;
                }
            }
            w.silent = if got.is_some() { 0 } else { w.silent + 1 };
            let seen = &mut self.scene_robots[i];
            seen.alive = got.is_some();
            seen.sent_grid = false;
            let Some(o) = got else { continue };
            let pose = Pose2::new(o.x_m, o.y_m, o.heading_rad);
            if let (Some(rx), Some(view)) = (&mut w.scans, &mut self.view) {
                while let Some(sc) = rx.next_of(j)? {
                    let h = sc.header();
                    let (a0, da) = (h.angle_min_rad as f64, h.angle_increment_rad as f64);
                    view.scan(i, t_s, a0, da, h.range_max_m, sc.payload());
                }
            }
            let sent_grid = o.messages_sent > w.last.map_or(0, |l| l.messages_sent);
            self.scene_robots[i] = RobotState {
                pose,
                alive: true,
                sent_grid,
            };
            w.last = Some(o);
            w.trajectory.push((o.x_m, o.y_m));
            if let Some(view) = &mut self.view {
                view.robot(i, t_s, &pose, &o);
            }
            let fp = &mut self.footprint[i];
            fp.compute(&self.det[i], &self.map, &pose);
            if o.detected != 0 {
                if fp.apply_detection(&mut self.central).is_err() {
                    self.unfused_detections += 1;
                }
                if self.detection.is_none() {
                    self.detection = Some((t_s, i));
                    if let Some(view) = &mut self.view {
                        view.log(t_s, &format!("{} detected the person at t = {t_s:.0} s", self.names[i]));
                    }
                }
            } else {
                fp.apply_no_detection(&mut self.central)
                    .map_err(MonitorError::Central)?;
            }
        }
        self.central_pk.push((t_s, self.central.pk()));
        for (i, w) in self.watched.iter_mut().enumerate() {
            let Some(o) = w.last.filter(|o| o.cycle == j) else {
                continue;
            };
            let d = hellinger(w.estimate.cells(), self.central.cells());
            self.affinity_min = self.affinity_min.min(d);
            let central = self.central.pk();
            if i == self.r.net.hub {
                self.hub_over_central_max = self.hub_over_central_max.max(o.pk - central);
            }
            self.node_over_central_max = self.node_over_central_max.max(o.pk - central);
            w.pk.push((t_s, o.pk));
            w.affinity.push((t_s, o.affinity_to_channel_min));
            if o.messages_sent > w.messages_sent {
                w.messages_sent = o.messages_sent;
                w.sends.push((t_s, o.affinity_to_channel_min));
            }
            self.csv.row(format_args!(
                "{t_s:.1},{},{:.6},{:.6},{central:.6}",
                self.names[i], o.pk, o.affinity_to_channel_min
            ));
        }
        // Flushed every cycle: a monitor that is killed leaves every cycle it finished.
        self.csv.commit()?;
        if let Some(view) = &mut self.view {
            view.estimate(t_s, &self.watched[self.r.net.hub].estimate);
            let net = &self.r.net;
            let (robots, links) = (&self.scene_robots, &mut self.scene_links);
            for ((a, b), state) in links.iter_mut() {
                *state = if !robots[*a].alive || !robots[*b].alive {
                    LinkState::Lost
                } else if net.outages_between(*a, *b).down_at(j) {
                    LinkState::Outage
                } else if robots[*a].sent_grid || robots[*b].sent_grid {
                    LinkState::Carrying
                } else {
                    LinkState::Idle
                };
            }
            view.scene(t_s, robots, links);
            view.end_cycle(t_s)?;
        }
        self.cycles = j + 1;
        let period = self.r.s.period_s;
        if self.r.s.output.pictures {
            while let Some(k) = self
                .pending_snapshots
                .iter()
                .position(|&ts| (ts - t_s).abs() < 0.5 * period)
            {
                self.pending_snapshots.remove(k);
                self.snapshot(t_s)?;
            }
        }
        self.progress(j);
        Ok(())
    }

    /// A line every tenth of the run.
    fn progress(&self, j: u64) {
        let k = j + 1;
        if self.total >= 10 && k.is_multiple_of((self.total / 10).max(1)) && k < self.total {
            // The hub's, or while it is silent (dead) the first node heard from this cycle.
            let heard = |w: &&Watched| w.last.is_some_and(|o| o.cycle == j);
            let hub = &self.watched[self.r.net.hub];
            let (who, w) = if heard(&hub) {
                ("hub", hub)
            } else {
                match self.watched.iter().find(heard) {
                    Some(w) => ("node", w),
                    None => ("hub", hub),
                }
            };
            tracing::info!(
                "t = {:>5.0} s  P_k({who}) = {:.4}  lowest affinity(node, central) = {:.4}",
                k as f64 * self.r.s.period_s,
                w.last.map(|o| o.pk).unwrap_or(0.0),
                self.affinity_min
            );
        }
    }

    fn snapshot(&mut self, t_s: f64) -> Result<(), MonitorError> {
        let path = self.out.join("snapshots").join(format!("t{t_s:.0}.png"));
        let traj: Vec<Vec<(f64, f64)>> = self.watched.iter().map(|w| w.trajectory.clone()).collect();
        // Links in an outage at this time are left out of the picture.
        let cycle = (t_s / self.r.s.period_s).round() as u64;
        let net = &self.r.net;
        let up: Vec<(usize, usize)> = net
            .edges
            .iter()
            .copied()
            .filter(|&(a, b)| !net.outages_between(a, b).down_at(cycle))
            .collect();
        pictures::snapshot(
            &path,
            &Snapshot {
                t_s,
                map: &self.map,
                grid: &self.watched[net.hub].estimate,
                names: &self.names,
                trajectories: &traj,
                links: &up,
                hub: net.hub,
                title: None,
                detection: self.detection.and_then(|(t, i)| {
                    let k = (t / self.r.s.period_s).round() as usize;
                    self.watched[i].trajectory.get(k).copied()
                }),
                person: crate::record::person_at(&self.out.join("ground_truth.csv"), t_s),
            },
        )?;
        self.snapshots.push(path.display().to_string());
        Ok(())
    }

    /// `snapshots/prior.png`: where the search expects the person before it starts (the paper's
    /// Fig. 4b), with the robots at their starts.
    fn prior_picture(&mut self) -> Result<(), MonitorError> {
        let path = self.out.join("snapshots").join("prior.png");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| MonitorError::picture(dir, e))?;
        }
        let starts: Vec<Vec<(f64, f64)>> = self.r.s.robots.iter().map(|r| vec![(r.start[0], r.start[1])]).collect();
        pictures::snapshot(
            &path,
            &Snapshot {
                t_s: 0.0,
                map: &self.map,
                grid: &self.central,
                names: &self.names,
                trajectories: &starts,
                links: &self.r.net.edges,
                hub: self.r.net.hub,
                title: Some("The prior, and the robots at their starts".into()),
                detection: None,
                person: None,
            },
        )
    }

    fn finish(mut self) -> Result<MonitorReport, MonitorError> {
        let t_end = self.cycles.saturating_sub(1) as f64 * self.r.s.period_s;
        if self.r.s.output.pictures && self.cycles > 0 {
            self.snapshot(t_end)?;
            let pk: Vec<Vec<(f64, f64)>> = self.watched.iter().map(|w| w.pk.clone()).collect();
            let aff: Vec<Vec<(f64, f64)>> = self.watched.iter().map(|w| w.affinity.clone()).collect();
            let sends: Vec<Vec<(f64, f64)>> = self.watched.iter().map(|w| w.sends.clone()).collect();
            let s = &self.r.s;
            // Outages, cycles a live node did not run, and each robot lost from its death until the
            // tree re-formed without it.
            let mut shaded: Vec<(f64, f64)> = s.network.outages.iter().map(|o| (o.from_s, o.until_s)).collect();
            shaded.extend_from_slice(&self.missed);
            for &f in &self.follower_of {
                if let Some(g) = self.members.gone_at(f) {
                    let t = g as f64 * s.period_s;
                    shaded.push((t, t + s.failures.grace_s));
                }
            }
            let marks = pictures::Marks {
                reference: Some(("centralized", &self.central_pk)),
                shaded: &shaded,
                ..Default::default()
            };
            pictures::curves(
                &self.out.join("pk.png"),
                "Cumulative probability of detection P_k",
                "P_k",
                &self.names,
                &pk,
                Some(0.75 * t_end),
                &marks,
            )?;
            pictures::curves(
                &self.out.join("affinity.png"),
                "Hellinger affinity of each node's estimate to its channels' (0: they agree)",
                "D",
                &self.names,
                &aff,
                None,
                &pictures::Marks {
                    shaded: &shaded,
                    level: Some(("d_thresh", self.r.s.filter.d_thresh)),
                    points: &sends,
                    ..Default::default()
                },
            )?;
            // The team's sensors (one picture per distinct model, the first robot's name on it).
            let mut drawn: Vec<&asn_search::detection::DetectionModel> = Vec::new();
            for (i, d) in self.det.iter().enumerate() {
                if drawn.contains(&d) {
                    continue;
                }
                let name = if drawn.is_empty() {
                    "detection_model.png".to_string()
                } else {
                    format!("detection_model_{}.png", self.names[i])
                };
                pictures::detection_model(&self.out.join(name), d)?;
                drawn.push(d);
            }
        }
        if let Some(view) = self.view.take() {
            view.finish()?;
        }
        Ok(MonitorReport {
            cycles: self.cycles,
            pk_final_per_node: self
                .names
                .iter()
                .zip(&self.watched)
                .filter_map(|(n, w)| Some((n.clone(), w.last?.pk)))
                .collect(),
            pk_central_final: self.central.pk(),
            affinity_to_central_min: self.affinity_min,
            hub_over_central_max: Some(self.hub_over_central_max).filter(|v| v.is_finite()),
            node_over_central_max: Some(self.node_over_central_max).filter(|v| v.is_finite()),
            detected: self.detection.is_some(),
            detection_time_s: self.detection.map(|d| d.0),
            detected_by: self.detection.map(|d| self.names[d.1].clone()),
            snapshots: self.snapshots,
            bad_messages: self.bad_messages,
            late_messages: self.late_messages,
            unfused_detections: self.unfused_detections,
        })
    }
}

/// The monitor's stage: at cycle k it works on cycle k − 1, everything of which is published.
struct Watch;

impl Stage<Monitor> for Watch {
    fn name(&self) -> &'static str {
        "monitor"
    }

    fn process(&mut self, m: &mut Monitor, c: &CycleInfo) -> Result<(), StageError> {
        if c.cycle > 0 {
            m.process(c.cycle - 1).map_err(|e| StageError::failed("monitor", e))?;
        }
        Ok(())
    }
}

/// How the monitor process was asked to run.
pub struct MonitorOptions {
    pub scenario: Resolved,
    /// The run's map and prior image, as its launcher read them.
    pub maps: asn_world::inputs::MapInputs,
    pub run_prefix: String,
    /// Lockstep followers in order: the nodes, then the monitor.
    pub participants: Vec<String>,
    pub out: PathBuf,
    /// Zenoh endpoints, for the topics that leave this host (the placement is the scenario's).
    pub remote: asn_runtime::transport::RemoteConfig,
    /// Where every node's estimate also goes (ROS 2); None: nowhere.
    pub estimates: Option<Box<dyn EstimateSink>>,
}

/// How long the monitor waits for readers over Zenoh, and for a node's messages of a cycle.
const REMOTE_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// Runs the monitor until the run ends (or it is stopped: what is written is finished as at a normal
/// end), and writes `monitor.json`.
pub fn run(o: MonitorOptions, domain: &Domain) -> Result<MonitorReport, MonitorError> {
    let remote = asn_runtime::transport::RemoteConfig {
        placement: asn_wire::hosts::placement(&o.scenario, asn_wire::hosts::MONITOR),
        ..o.remote.clone()
    };
    let mut p = Participant::start_with(domain, &o.run_prefix, asn_wire::hosts::MONITOR, &remote)?;
    let r = o.scenario;
    let s = &r.s;
    let map = setup::filter_map(s, &o.maps.map)?;
    let prior = setup::prior(s, &map, o.maps.prior_image.as_ref())?;
    let det = (0..s.robots.len())
        .map(|i| setup::detection_model(s, i))
        .collect::<Result<Vec<_>, _>>()?;
    let motion = Reference::new(&map, setup::random_walk(s))?;
    let me = o
        .participants
        .iter()
        .position(|p| p == "monitor")
        .ok_or(MonitorError::NotAParticipant)?;
    let total = (s.duration_s / s.period_s).round() as u64;
    let cells = map.geom.len();
    let t = p.transport();
    let mut watched = Vec::new();
    for rb in &s.robots {
        watched.push(Watched {
            observations: t.cycle_reader(&topics::observation(&rb.name))?,
            estimates: t.cycle_reader(&topics::estimate(&rb.name, cells))?,
            scans: if (s.output.record || s.output.live.is_some())
                && asn_wire::hosts::scans_reach(&r, asn_wire::hosts::MONITOR, &rb.name)
            {
                Some(t.cycle_reader(&topics::scan(&rb.name, s.laser.beams))?)
            } else {
                None
            },
            last: None,
            estimate: prior.clone(),
            trajectory: Vec::with_capacity(total as usize),
            pk: Vec::with_capacity(total as usize),
            affinity: Vec::with_capacity(total as usize),
            sends: Vec::with_capacity(total as usize),
            messages_sent: 0,
            silent: 0,
        });
    }
    let names: Vec<String> = s.robots.iter().map(|rb| rb.name.clone()).collect();
    let recording = o.out.join("run.mcap");
    let sinks = ViewSinks {
        record: s.output.record.then_some(recording.as_path()),
        live: s.output.live.as_deref(),
    };
    let view = if sinks.record.is_some() || sinks.live.is_some() {
        // Recorded and live times are the wall clock's, from the run's start.
        crate::view::start_clock_now();
        let mut v = View::open(&sinks, &names, &names[r.net.hub], s.platform.radius_m)?;
        v.map(&map);
        Some(v)
    } else {
        None
    };
    let scene_robots = s
        .robots
        .iter()
        .map(|rb| RobotState {
            pose: Pose2::new(rb.start[0], rb.start[1], rb.start[2]),
            alive: true,
            sent_grid: false,
        })
        .collect();
    let scene_links = r.net.edges.iter().map(|&e| (e, LinkState::Idle)).collect();
    if s.output.pictures {
        let dir = o.out.join("snapshots");
        std::fs::create_dir_all(&dir).map_err(|e| asn_runtime::output::OutputError::new(&dir, e))?;
    }
    let realtime = s.clock == ClockMode::Realtime;
    let mut clock = LockstepFollower::new(t, me as u32, o.participants.len(), realtime, p.stop())?;
    clock.connect_while_waiting(p.shared_transport());
    let mut m = Monitor {
        footprint: det.iter().map(|d| Footprint::new(d, &map)).collect(),
        central: prior.clone(),
        incoming: prior,
        pending_snapshots: s.output.snapshots_s.clone(),
        csv: RowFile::create(&o.out.join("pk.csv"), "t_s,node,pk,affinity_to_channel_min,pk_central")?,
        map,
        det,
        motion,
        watched,
        names,
        view,
        scene_robots,
        scene_links,
        out: o.out.clone(),
        affinity_min: 0.0,
        hub_over_central_max: f64::NEG_INFINITY,
        node_over_central_max: f64::NEG_INFINITY,
        detection: None,
        snapshots: Vec::new(),
        cycles: 0,
        total,
        bad_messages: 0,
        late_messages: 0,
        unfused_detections: 0,
        members: Membership::open(t, o.participants.len())?,
        central_pk: Vec::with_capacity(total as usize),
        missed: Vec::with_capacity(64),
        estimates_out: o.estimates,
        follower_of: s
            .robots
            .iter()
            .map(|rb| o.participants.iter().position(|p| *p == rb.name).unwrap_or(usize::MAX))
            .collect(),
        r,
    };
    if m.r.s.output.pictures {
        m.prior_picture()?;
    }
    p.transport().wait_matched(REMOTE_WAIT)?;
    clock.ready().map_err(RunError::from)?;
    let mut ex = Executor::new(std::time::Duration::from_secs_f64(m.r.s.period_s));
    ex.add(Box::new(Watch), ex.period);
    let result = p.run(&mut ex, &mut m, &mut clock);
    // Stopped or at the end: the last cycle the nodes ran is finished as at a normal end.
    let last = clock.last_cycle();
    let finished = match (&result, last) {
        (Ok(()), Some(k)) => m.process(k),
        _ => Ok(()),
    };
    let report = finished.and_then(|()| m.finish());
    let written = report
        .as_ref()
        .ok()
        .map(|rep| asn_runtime::role::write_report(&o.out.join("monitor.json"), rep));
    p.finish();
    result?;
    let report = report?;
    if let Some(w) = written {
        w?;
    }
    Ok(report)
}
