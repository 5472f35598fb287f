//! The node process: its stages built from the resolved scenario, run as a participant of the run on
//! the lockstep (or wall-clock) ticks, and its report.

use std::sync::Arc;

use asn_runtime::participant::{ParticipantReport, RunError};
use asn_runtime::prelude::*;
use asn_runtime::rt::{RtReport, RtSettings};
use asn_runtime::transport::RemoteConfig;
use asn_search::grid::DensityGrid;
use asn_search::motion::{MotionError, MotionModel};
use asn_search::setup::{self, SetupError};
use asn_search::team::Team;
use asn_wire::topics;
use asn_world::Pose2;
use asn_world::scenario::{ClockMode, Resolved};
use serde::{Deserialize, Serialize};

use crate::belief::{Belief, NodeCtx, Prediction};
use crate::opener::LinkOpener;
use crate::tree_view::TreeView;
use crate::{Communication, Fusion, Planning, Sensing, Telemetry};
use asn_runtime::lockstep::Membership;
use std::rc::Rc;

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("no robot named `{0}` in the scenario")]
    NotARobot(String),
    #[error("`{0}` is not among the run's participants")]
    NotAParticipant(String),
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error(transparent)]
    Motion(#[from] MotionError),
    #[error(transparent)]
    Checkpoint(#[from] asn_runtime::checkpoint::CheckpointError),
    #[error(transparent)]
    Harness(#[from] asn_runtime::role::HarnessError),
    #[error("restarted without its state (its checkpoint is gone); the team goes on without it")]
    LostState,
}

asn_runtime::harness_errors!(NodeError);

/// Where a node keeps its state between a crash and its restart (`on_crash = "restart"`).
pub struct Resume {
    /// The checkpoint to write every cycle.
    pub checkpoint: asn_runtime::checkpoint::Checkpoint,
    /// The one to start from (a restart).
    pub from: Option<asn_runtime::checkpoint::Saved>,
    /// A restart found no usable checkpoint: the node tells the team and ends.
    pub lost_state: bool,
}

/// How a node process was asked to run.
pub struct NodeOptions {
    /// Shared with the link opener, which keeps it for the run: one copy of the team's config.
    pub scenario: Rc<Resolved>,
    /// The run's map and prior image, as its launcher read them.
    pub maps: asn_world::inputs::MapInputs,
    pub run_prefix: String,
    pub name: String,
    /// Lockstep followers in order: the nodes, then the monitor.
    pub participants: Vec<String>,
    /// Publish observations and estimates for the monitor.
    pub monitor: bool,
    /// Real time only: run each cycle this many nanoseconds after its tick.
    pub phase_ns: u64,
    pub rt: RtSettings,
    /// The run's folder: the report goes to `nodes/<name>.json` in it.
    pub out: std::path::PathBuf,
    /// Zenoh endpoints, for the topics that leave this host (the placement is the scenario's).
    pub remote: RemoteConfig,
}

/// How long a participant waits for the readers of its topics over Zenoh to connect.
pub const MATCH_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// What a node process writes at its end: `nodes/<name>.json`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeReport {
    pub name: String,
    pub pk_final: f64,
    pub detected: bool,
    pub detection_cycle: Option<u64>,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub team_messages_sent: u64,
    pub team_bytes_sent: u64,
    /// Messages from other processes that failed their checks: dropped, never fused.
    pub bad_messages: u64,
    /// The same, by reason.
    pub security: crate::security::Security,
    /// Detections the estimate could not take (no mass where the person was seen).
    pub unfused_detections: u64,
    /// Teammates whose position reached this node through the tree (none without coordination).
    pub teammates_known: usize,
    /// Lockstep cycles that started without a neighbour's frame of the cycle before.
    pub frames_late: u64,
    /// The robot was told to stand still at the end (its last command had speed 0).
    pub robot_stopped: bool,
    /// What the links and their radios did.
    pub traffic: crate::Traffic,
    /// What robots that failed did to this node.
    pub faults: crate::Faults,
    /// Set when this process is a restart of the node (`on_crash = "restart"`).
    pub resumed: Option<Resumed>,
    pub rt: RtReport,
    pub participant: ParticipantReport,
}

/// How a restarted node came back.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resumed {
    /// Restarts of the node so far.
    pub restarts: u32,
    /// The cycle of the checkpoint it started from; None: it had none and started without its state.
    pub checkpoint_cycle: Option<u64>,
    /// The first cycle it ran; the ones between were missed.
    pub first_cycle: Option<u64>,
}

/// The stages of robot `robot` over `t`, and the context they share, from the node's options. The
/// node follows the team's membership (the lockstep followers) and re-forms its links when robots die.
pub fn build(
    o: &NodeOptions,
    robot: usize,
    t: &Rc<Transport>,
    events: Option<Arc<crossbeam::queue::ArrayQueue<asn_runtime::stage::CycleEvent>>>,
    resume: Option<Resume>,
) -> Result<(Executor<NodeCtx>, NodeCtx), NodeError> {
    let (r, maps, followers, monitor) = (&o.scenario, &o.maps, &o.participants[..], o.monitor);
    let s = &r.s;
    let map = Arc::new(setup::filter_map(s, &maps.map)?);
    let prior = setup::prior(s, &map, maps.prior_image.as_ref())?;
    let detection = setup::detection_model(s, robot)?;
    let motion = Arc::new(MotionModel::new(&map, setup::random_walk(s))?);
    let name = s.robots[robot].name.clone();
    let cells = map.geom.len();
    let me = robot as u32;
    let encoding = s.network.link_encoding();
    let opener = LinkOpener::new(t.clone(), r, robot, &prior);
    let mut links = Vec::new();
    let mut team_links = Vec::new();
    for &peer in r.net.neighbours(robot) {
        team_links.extend(opener.team_link(peer, 0)?);
        links.push(opener.link(peer, 0, 0)?);
    }
    let tree = Some((
        TreeView::new(r, robot, followers, Membership::open(t, followers.len())?),
        opener,
    ));
    let team = s
        .shares_positions()
        .then(|| (Team::new(robot, s.robots.len()), team_links));
    let start = s.robots[robot].start;
    let mut ctx = NodeCtx::new(
        belief_at(&prior, Pose2::new(start[0], start[1], start[2].to_radians())),
        events,
    );
    let lockstep = s.clock == ClockMode::Lockstep;
    let ms = |v: f64| std::time::Duration::from_secs_f64(v / 1000.0);
    let b = &s.budgets_ms;
    let mut ex = Executor::new(std::time::Duration::from_secs_f64(s.period_s));
    ex.add(
        Box::new(Sensing::new(
            me,
            lockstep,
            s.laser.beams,
            s.detection_of(robot).range_max_m,
            t.reader(&topics::scan(&name, s.laser.beams))?,
            t.reader(&topics::pose(&name))?,
            map.clone(),
        )),
        ms(b.sensing),
    );
    let mut comm = Communication::new(
        me,
        lockstep,
        s.filter.d_thresh,
        encoding,
        motion.clone(),
        links,
        team,
        &prior,
        tree,
    );
    let mut fusion = Fusion::new(motion.clone(), detection, map.clone());
    if let Some(resume) = resume {
        if let Some(mut saved) = resume.from {
            comm.restore(&mut ctx, &mut saved)?;
            fusion = fusion.resumed(saved.cycle);
        }
        comm = comm.with_checkpoint(resume.checkpoint);
    }
    ex.add(Box::new(fusion), ms(b.fusion));
    ex.add(Box::new(comm), ms(b.communication));
    let planner = setup::planner(s, robot, &detection, &map);
    ex.add(
        Box::new(Planning::new(
            me,
            planner,
            detection,
            map.clone(),
            motion,
            t.writer(&topics::cmd(&name))?,
        )),
        ms(b.planning),
    );
    if monitor {
        ex.add(
            Box::new(Telemetry::new(
                me,
                t.writer(&topics::observation(&name))?,
                t.writer(&topics::estimate(&name, cells))?,
            )),
            ms(b.telemetry),
        );
    }
    Ok((ex, ctx))
}

/// Runs a node process until the run ends or it is asked to stop, and writes its report (also when
/// its cycles failed, so that the run's figures keep what it did).
pub fn run(o: NodeOptions, domain: &Domain) -> Result<NodeReport, NodeError> {
    let r = &o.scenario;
    let remote = RemoteConfig {
        placement: asn_wire::hosts::placement(r, &o.name),
        ..o.remote.clone()
    };
    let mut p = Participant::start_with(domain, &o.run_prefix, &o.name, &remote)?;
    if asn_wire::hosts::spans_hosts(r) {
        p.survey_host();
    }
    let robot = r
        .net
        .robot_index(&o.name)
        .ok_or_else(|| NodeError::NotARobot(o.name.clone()))?;
    let me = o
        .participants
        .iter()
        .position(|n| *n == o.name)
        .ok_or_else(|| NodeError::NotAParticipant(o.name.clone()))?;
    p.lap("scenario");
    let t = p.shared_transport();
    let resume = resume(&o)?;
    let resumed_at = resume.as_ref().and_then(|r| r.from.as_ref()).map(|s| s.cycle);
    let lost_state = resume.as_ref().is_some_and(|r| r.lost_state);
    let checkpoint_path = resume.as_ref().map(|r| r.checkpoint.path().to_path_buf());
    let (mut ex, mut ctx) = build(&o, robot, &t, Some(p.events()), resume)?;
    if let Some(c) = resumed_at {
        tracing::info!("restarted from the checkpoint of cycle {c}");
    }
    p.lap("node");
    let realtime = r.s.clock == ClockMode::Realtime;
    let mut clock = LockstepFollower::new(p.transport(), me as u32, o.participants.len(), realtime, p.stop())?;
    clock.phase_ns = o.phase_ns;
    clock.connect_while_waiting(t.clone());
    p.lap("clock");
    let rt = asn_runtime::rt::apply(&o.rt)?;
    for w in &rt.warnings {
        tracing::warn!("{w}; running with {}", rt.policy);
    }
    p.transport().wait_matched(MATCH_WAIT)?;
    p.lap("stages");
    if lost_state {
        // Rejoining with a blank estimate would let its neighbours' shared news come back to them
        // through it a second time: it is given up instead, and the team re-forms without it.
        clock.lost_state();
        clock.ready().map_err(RunError::from)?;
        let mut members = Membership::open(&t, o.participants.len())?;
        let t0 = std::time::Instant::now();
        while members.gone_at(me).is_none() && t0.elapsed() < MATCH_WAIT && !p.stop().requested() {
            let _ = members.update(u64::MAX, std::time::Duration::from_millis(100));
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        p.finish();
        return Err(NodeError::LostState);
    }
    clock.ready().map_err(RunError::from)?;
    let mut clock = crate::faults::WithFaults::new(&mut clock, r, &o.name, checkpoint_path);
    let result = p.run(&mut ex, &mut ctx, &mut clock);
    // What the transport refused is counted with the node's own refusals.
    let mut security = ctx.tally.security;
    security.add(crate::security::Refusal::Malformed, ctx.traffic.malformed);
    security.add(crate::security::Refusal::FromTheFuture, ctx.traffic.beyond_horizon);
    let report = NodeReport {
        name: o.name.clone(),
        pk_final: ctx.belief.grid.pk(),
        detected: ctx.tally.first_detection_cycle.is_some(),
        detection_cycle: ctx.tally.first_detection_cycle,
        messages_sent: ctx.links.messages_sent,
        bytes_sent: ctx.links.bytes_sent,
        team_messages_sent: ctx.tally.team_messages_sent,
        team_bytes_sent: ctx.tally.team_bytes_sent,
        bad_messages: security.total(),
        security,
        unfused_detections: ctx.tally.unfused_detections,
        teammates_known: ctx.tally.teammates_known,
        frames_late: ctx.tally.frames_late,
        robot_stopped: ctx.tally.stop_sent,
        traffic: ctx.traffic,
        faults: ctx.faults,
        resumed: resumed_at.map(|c| Resumed {
            restarts: asn_runtime::launcher::restart_count(),
            checkpoint_cycle: Some(c),
            first_cycle: ctx.first_cycle,
        }),
        rt,
        participant: p.report(&ex),
    };
    asn_runtime::role::write_report(&o.out.join("nodes").join(format!("{}.json", o.name)), &report)?;
    p.finish();
    result?;
    Ok(report)
}

/// The checkpoint this node keeps, and on a restart the one it starts from.
fn resume(o: &NodeOptions) -> Result<Option<Resume>, NodeError> {
    if o.scenario.s.on_crash != asn_world::scenario::OnCrash::Restart {
        return Ok(None);
    }
    let dir = o.out.join("checkpoints");
    let checkpoint = asn_runtime::checkpoint::Checkpoint::new(&dir, &o.name)?;
    let (mut from, mut lost_state) = (None, false);
    if asn_runtime::launcher::restart_count() > 0 {
        // Without its state a node must not fuse against channel estimates its peers no longer
        // share: it starts from the prior, and every link opens anew on both ends.
        let why = match asn_runtime::checkpoint::Saved::load(&dir, &o.name) {
            Ok(Some(s)) => {
                from = Some(s);
                None
            }
            Ok(None) => Some(format!("{} is missing", checkpoint.path().display())),
            Err(e) => Some(e.to_string()),
        };
        if let Some(why) = why {
            tracing::warn!("{why}");
            lost_state = true;
        }
    }
    Ok(Some(Resume {
        checkpoint,
        from,
        lost_state,
    }))
}

/// A belief that knows only the prior, at `pose`.
pub fn belief_at(prior: &DensityGrid, pose: Pose2) -> Belief {
    Belief {
        grid: prior.clone(),
        prediction: Prediction {
            grid: prior.clone(),
            for_cycle: None,
        },
        pose,
        detected: false,
    }
}
