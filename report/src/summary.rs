//! `summary.json` and `latency.json`: what `asn run` writes of a whole run.

use std::collections::BTreeMap;

use asn_onboard::NodeReport;
use asn_runtime::LatencySummary;
use asn_runtime::launcher::LaunchReport;
use asn_sim::process::SimReport;
use asn_world::scenario::Scenario;
use serde::{Deserialize, Serialize};

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ms {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// The links of all nodes, summed.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkTotals {
    /// `iceoryx2` or `zenoh`.
    pub transport: String,
    /// `raw` or `quantised`.
    pub encoding: String,
    pub traffic: asn_onboard::Traffic,
    /// Mean bytes of a grid message on the air (header included).
    pub bytes_per_grid: f64,
    /// Lockstep cycles that started without a neighbour's frame (a transport that failed).
    pub frames_late: u64,
}

/// What failures did to the run.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultTotals {
    /// Robots whose process died: the time of the cycle each failed to finish.
    pub died_s: BTreeMap<String, f64>,
    /// Seconds each of them was down, to the end of the run.
    pub down_s: BTreeMap<String, f64>,
    /// Crashes the scenario injected (`[[faults]]`).
    pub injected: usize,
    /// The most times a survivor re-formed its tree.
    pub tree_changes: u64,
    /// Grids fused conservatively on links made by a re-formed tree.
    pub conservative_fusions: u64,
    /// Frames dropped because they came from another tree.
    pub other_tree_frames: u64,
    /// Node-cycles the lockstep went on without (a hung node, `failures.lockstep_timeout_s`).
    pub passed_over: u64,
    /// Times each robot's node was restarted after a crash (`on_crash = "restart"`).
    pub restarts: BTreeMap<String, u32>,
    /// Each restarted node's last return, as the node saw it.
    pub rejoins: Vec<RejoinTotals>,
    /// Messages from other processes that failed their checks: dropped, never fused.
    pub messages_rejected: u64,
    /// Messages a radio lost or the transport dropped (the protocol sends grids again).
    pub messages_dropped: u64,
}

/// A node back from a restart.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RejoinTotals {
    pub robot: String,
    /// The time of the cycle it failed to finish.
    pub failed_s: f64,
    /// The time of the first cycle it ran again.
    pub back_s: f64,
    /// Cycles it did not run.
    pub cycles_missed: u64,
}

impl FaultTotals {
    /// Adds what a node's report says.
    pub fn add_node(&mut self, n: &NodeReport, period_s: f64) {
        let f = &n.faults;
        self.tree_changes = self.tree_changes.max(f.tree_changes);
        self.conservative_fusions += f.conservative_fusions;
        self.other_tree_frames += f.other_tree_frames;
        self.messages_rejected += n.bad_messages;
        let t = &n.traffic;
        self.messages_dropped += t.radio.dropped + t.team_radio.dropped + t.transport_dropped;
        // The node's own account: the driver's on the wall clock is only as fine as its looks.
        if let Some(r) = &n.resumed
            && let (Some(first), Some(checkpoint_cycle)) = (r.first_cycle, r.checkpoint_cycle)
        {
            let missed = first.saturating_sub(checkpoint_cycle + 1);
            self.rejoins.push(RejoinTotals {
                robot: n.name.clone(),
                failed_s: (checkpoint_cycle + 1) as f64 * period_s,
                back_s: first as f64 * period_s,
                cycles_missed: missed,
            });
            *self.down_s.entry(n.name.clone()).or_default() += missed as f64 * period_s;
        }
    }

    /// Adds the restarts the launcher made.
    pub fn with_launch(mut self, s: &Scenario, launch: &LaunchReport) -> Self {
        for (name, &n) in launch.restarts.iter().map(|(name, n)| (name, n)) {
            if n > 0 && s.robots.iter().any(|r| &r.name == name) {
                self.restarts.insert(name.clone(), n);
            }
        }
        self
    }

    /// Adds who died and when (the simulator's report), out of `cycles` run.
    pub fn with_sim(mut self, s: &Scenario, sim: Option<&SimReport>, cycles: u64) -> Self {
        for (name, &g) in sim.iter().flat_map(|r| &r.gone_at) {
            if s.robots.iter().any(|r| &r.name == name) {
                self.died_s.insert(name.clone(), g as f64 * s.period_s);
                self.down_s
                    .insert(name.clone(), cycles.saturating_sub(g) as f64 * s.period_s);
            }
        }
        // A node back without its state has no account of its own: the driver's.
        for r in sim.iter().flat_map(|r| &r.rejoins) {
            if self.rejoins.iter().any(|j| j.robot == r.name) {
                continue;
            }
            let missed = r.back_at_cycle.saturating_sub(r.failed_cycle);
            *self.down_s.entry(r.name.clone()).or_default() += missed as f64 * s.period_s;
            self.rejoins.push(RejoinTotals {
                robot: r.name.clone(),
                failed_s: r.failed_cycle as f64 * s.period_s,
                back_s: r.back_at_cycle as f64 * s.period_s,
                cycles_missed: missed,
            });
        }
        self.injected = s.faults.iter().filter(|f| f.at_s < s.duration_s).count();
        self.passed_over = sim.map_or(0, |r| r.passed_over);
        self
    }
}

/// The radio a run had, and on real network stacks what the kernel counted of it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioEmulation {
    /// `sender`: every sender applies the scenario's radio to its messages (seeded, one machine's
    /// network); `kernel`: robots on network stacks of their own, whose kernels lose packets and
    /// limit the rate (`--hosts netns`).
    pub emulation: String,
    /// Packets of robot-to-robot traffic that the kernel dropped on arrival (the loss).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernel_dropped_packets: Option<u64>,
    /// Packets of robot-to-robot traffic that reached a robot's host, before the loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernel_packets: Option<u64>,
    /// Their bytes, IP headers included: what the robots put on the air.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernel_bytes: Option<u64>,
    /// TCP segments the robots' hosts sent again (a lost packet on TCP or TLS is resent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernel_resent_segments: Option<u64>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    /// The layout of this file (`SCHEMA_VERSION`); a reader refuses another.
    pub schema_version: u32,
    pub scenario: String,
    pub seed: u64,
    pub map: String,
    pub robots: usize,
    pub duration_s: f64,
    /// The robot whose estimate `pk_final` is while it lives (the tree's hub).
    pub hub: String,
    /// The hub's P_k at the end; the mean of the nodes that reported (the survivors) when the hub
    /// did not; null when none did.
    pub pk_final: Option<f64>,
    pub pk_final_per_node: BTreeMap<String, f64>,
    pub pk_spread: f64,
    /// The lowest Hellinger affinity of a node's estimate to the centralized filter's over the run
    /// (0: equal; lower: further apart).
    /// Null without the monitor.
    pub affinity_to_central_min: Option<f64>,
    /// The centralized filter's P_k at the end (the monitor fuses every robot's look at once):
    /// what the team's filters approach; null without the monitor.
    pub pk_central_final: Option<f64>,
    /// The most the hub's P_k exceeded the centralized filter's at any cycle (≤ ε when no
    /// information is counted twice); null without the monitor.
    pub hub_over_central_max: Option<f64>,
    /// The same over every node (the survivors, when robots died).
    pub node_over_central_max: Option<f64>,
    pub detected: bool,
    pub detection_time_s: Option<f64>,
    /// Cycles the simulator ran; without its report, the most any node reported.
    pub cycles: u64,
    /// Cycles the nodes missed (overran, or did not run because they were stopped), summed.
    pub deadline_misses: u64,
    /// Contacts of the robots by kind, each counted once (unknown without the simulator's report).
    pub collisions: Option<asn_sim::robot::Contacts>,
    /// Messages every node dropped because they failed their checks.
    pub bad_messages: u64,
    /// The same, by reason (what Zenoh's access control denied never reaches a node).
    pub security: asn_onboard::security::Security,
    /// Which radio ran: asn's model at each sender, or the kernel's on real network stacks.
    pub radio: RadioEmulation,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Team tables (robot positions), sent every cycle on every link when robots share positions.
    pub team_messages_sent: u64,
    pub team_bytes_sent: u64,
    /// What the robot-to-robot links carried: the channel protocol's messages, the radios' drops,
    /// delays and refusals, and the bytes a grid takes on the air.
    pub links: LinkTotals,
    pub faults: FaultTotals,
    pub cycle_ms: Ms,
    pub stage_ms: BTreeMap<String, Ms>,
    pub wall_s: f64,
    /// Wall time a cycle: `wall_s` over the cycles run, start-up included.
    #[serde(default)]
    pub wall_ms_per_cycle: f64,
    /// CPU seconds of every process of the run (user and system): what one search costs.
    #[serde(default)]
    pub cpu_s: f64,
    pub crashed: Vec<String>,
    pub interrupted: bool,
    /// Processes that wrote no report (they died); the figures above come from the others.
    pub missing_reports: Vec<String>,
}

/// `latency.json`: the merged cycle and stage latencies, and each node's.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatencyReport {
    /// The layout of this file (`SCHEMA_VERSION`); a reader refuses another.
    pub schema_version: u32,
    pub cycle: LatencySummary,
    pub stages: BTreeMap<String, LatencySummary>,
    pub nodes: BTreeMap<String, NodeLatency>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeLatency {
    pub cycle: LatencySummary,
    pub wakeup_lateness: LatencySummary,
    pub deadline_misses: u64,
    pub stage_overruns: u64,
    pub stages: Vec<StageLatency>,
    pub rt: asn_runtime::rt::RtReport,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageLatency {
    pub name: String,
    pub budget_ms: f64,
    pub overruns: u64,
    pub compute: LatencySummary,
}
