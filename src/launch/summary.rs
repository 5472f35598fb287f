//! Assembles a run's `summary.json`, `latency.json` and `latency.hgrm` from what each process wrote.

use std::collections::BTreeMap;
use std::path::Path;

use asn_report::summary::{
    FaultTotals, LatencyReport, LinkTotals, Ms, NodeLatency, RadioEmulation, StageLatency, Summary,
};
use asn_runtime::LatencyHistogram;
use asn_runtime::launcher::LaunchReport;
use asn_sim::process::SimReport;
use asn_world::scenario::Scenario;

use asn_monitor::MonitorReport;
use asn_onboard::NodeReport;

use crate::Failure;
use crate::launch::roles::write_json;

/// A process's report (`asn_report::read`), its failure a failure of the run.
pub fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>, Failure> {
    asn_report::read(path).map_err(crate::fail)
}

fn ms(h: &LatencyHistogram) -> Ms {
    let s = h.summary();
    Ms {
        p50: s.p50_us / 1000.0,
        p99: s.p99_us / 1000.0,
        max: s.max_us / 1000.0,
    }
}

pub fn assemble(
    s: &Scenario,
    out: &Path,
    wall_s: f64,
    launch: &LaunchReport,
    kernel: Option<asn_runtime::netns::RadioCounters>,
    elsewhere: &[String],
) -> Result<Summary, Failure> {
    // Robots on other computers report there; the monitor's pk.csv has their P_k.
    let last_pk = if elsewhere.is_empty() {
        BTreeMap::new()
    } else {
        last_pk_rows(&out.join("pk.csv"))
    };
    let mut missing = Vec::new();
    let sim: Option<SimReport> = read(&out.join("sim.json"))?;
    if sim.is_none() {
        missing.push("sim".to_string());
    }
    let monitor: Option<MonitorReport> = read(&out.join("monitor.json"))?;
    if monitor.is_none() {
        missing.push("monitor".to_string());
    }
    let mut cycle = LatencyHistogram::new();
    let mut stages: BTreeMap<String, LatencyHistogram> = BTreeMap::new();
    let (mut misses, mut bad, mut most_cycles) = (0, 0, 0);
    let mut security = asn_onboard::security::Security::default();
    let mut per_node = BTreeMap::new();
    let mut pk_nodes = BTreeMap::new();
    let (mut team_msgs, mut team_bytes, mut msgs, mut bytes) = (0, 0, 0, 0);
    let mut faults = FaultTotals::default();
    let mut links = LinkTotals {
        transport: match s.network.links_remote() {
            true => "zenoh".into(),
            false => "iceoryx2".into(),
        },
        encoding: match s.network.link_encoding() {
            asn_world::scenario::Encoding::Raw => "raw".into(),
            asn_world::scenario::Encoding::Quantised => "quantised".into(),
        },
        ..Default::default()
    };
    for r in &s.robots {
        let Some(n) = read::<NodeReport>(&out.join("nodes").join(format!("{}.json", r.name)))? else {
            match last_pk.get(&r.name) {
                Some(&pk) if elsewhere.contains(&r.name) => {
                    pk_nodes.insert(r.name.clone(), pk);
                }
                _ => missing.push(r.name.clone()),
            }
            continue;
        };
        let ex = &n.participant.executor;
        cycle.merge(&LatencyHistogram::from_counts(&ex.cycle_counts));
        misses += ex.missed_cycles;
        most_cycles = most_cycles.max(ex.cycles + ex.skipped_slots);
        for st in &ex.stages {
            stages
                .entry(st.name.clone())
                .or_default()
                .merge(&LatencyHistogram::from_counts(&st.counts));
        }
        pk_nodes.insert(r.name.clone(), n.pk_final);
        team_msgs += n.team_messages_sent;
        team_bytes += n.team_bytes_sent;
        msgs += n.messages_sent;
        bytes += n.bytes_sent;
        bad += n.bad_messages;
        security.merge(&n.security);
        add_traffic(&mut links.traffic, &n.traffic);
        faults.add_node(&n, s.period_s);
        links.frames_late += n.frames_late;
        per_node.insert(
            r.name.clone(),
            NodeLatency {
                cycle: ex.cycle,
                wakeup_lateness: ex.wakeup_lateness,
                deadline_misses: ex.missed_cycles,
                stage_overruns: ex.stage_overruns,
                stages: ex
                    .stages
                    .iter()
                    .map(|st| StageLatency {
                        name: st.name.clone(),
                        budget_ms: st.budget_ms,
                        overruns: st.overruns,
                        compute: st.compute,
                    })
                    .collect(),
                rt: n.rt.clone(),
            },
        );
    }
    let hub = s.network_tree().map_err(crate::fail)?.hub;
    let pk_final = pk_nodes
        .get(&s.robots[hub].name)
        .copied()
        .or_else(|| (!pk_nodes.is_empty()).then(|| pk_nodes.values().sum::<f64>() / pk_nodes.len() as f64));
    let (lo, hi) = pk_nodes
        .values()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let summary = Summary {
        schema_version: asn_report::SCHEMA_VERSION,
        scenario: s.name.clone(),
        seed: s.seed,
        map: s.map.display().to_string(),
        robots: s.robots.len(),
        duration_s: s.duration_s,
        hub: s.robots[hub].name.clone(),
        pk_final,
        pk_spread: if hi >= lo { hi - lo } else { 0.0 },
        pk_final_per_node: pk_nodes,
        affinity_to_central_min: monitor.as_ref().map(|m| m.affinity_to_central_min),
        pk_central_final: monitor.as_ref().map(|m| m.pk_central_final),
        hub_over_central_max: monitor.as_ref().and_then(|m| m.hub_over_central_max),
        node_over_central_max: monitor.as_ref().and_then(|m| m.node_over_central_max),
        detected: monitor.as_ref().is_some_and(|m| m.detected),
        detection_time_s: monitor.as_ref().and_then(|m| m.detection_time_s),
        cycles: sim.as_ref().map_or(most_cycles, |r| r.cycles),
        deadline_misses: misses,
        collisions: sim.as_ref().map(|r| r.collisions),
        bad_messages: bad,
        security,
        radio: RadioEmulation {
            emulation: if s.network.hosts == asn_world::scenario::Hosts::Netns {
                "kernel".into()
            } else {
                "sender".into()
            },
            kernel_dropped_packets: kernel.map(|k| k.dropped_packets),
            kernel_packets: kernel.map(|k| k.packets),
            kernel_bytes: kernel.map(|k| k.bytes),
            kernel_resent_segments: kernel.map(|k| k.tcp_resent_segments),
        },
        messages_sent: msgs,
        bytes_sent: bytes,
        team_messages_sent: team_msgs,
        team_bytes_sent: team_bytes,
        links: LinkTotals {
            bytes_per_grid: if msgs > 0 { bytes as f64 / msgs as f64 } else { 0.0 },
            ..links
        },
        faults: faults
            .with_sim(s, sim.as_ref(), sim.as_ref().map_or(most_cycles, |r| r.cycles))
            .with_launch(s, launch),
        cycle_ms: ms(&cycle),
        stage_ms: stages.iter().map(|(k, h)| (k.clone(), ms(h))).collect(),
        wall_s,
        wall_ms_per_cycle: 1e3 * wall_s / sim.as_ref().map_or(most_cycles, |r| r.cycles).max(1) as f64,
        cpu_s: launch.cpu_s,
        crashed: launch.crashed.clone(),
        interrupted: launch.interrupted,
        missing_reports: missing,
    };
    write_json(&out.join("summary.json"), &summary)?;
    let latency = LatencyReport {
        schema_version: asn_report::SCHEMA_VERSION,
        cycle: cycle.summary(),
        stages: stages.iter().map(|(k, h)| (k.clone(), h.summary())).collect(),
        nodes: per_node,
    };
    write_json(&out.join("latency.json"), &latency)?;
    let mut hgrm = Vec::new();
    cycle.write_hgrm(&mut hgrm)?;
    asn_runtime::output::write_atomic(&out.join("latency.hgrm"), &hgrm)?;
    Ok(summary)
}

/// Each node's P_k in the last row of pk.csv that names it.
fn last_pk_rows(path: &Path) -> BTreeMap<String, f64> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut last = BTreeMap::new();
    for l in text.lines().skip(1) {
        let mut f = l.split(',');
        if let (Some(_), Some(node), Some(Ok(pk))) = (f.next(), f.next(), f.next().map(str::parse::<f64>)) {
            last.insert(node.to_string(), pk);
        }
    }
    last
}

fn add_traffic(sum: &mut asn_onboard::Traffic, t: &asn_onboard::Traffic) {
    sum.grids_sent += t.grids_sent;
    sum.passes_sent += t.passes_sent;
    sum.sent_again += t.sent_again;
    sum.duplicates += t.duplicates;
    sum.radio.add(&t.radio);
    sum.team_radio.add(&t.team_radio);
    sum.transport_dropped += t.transport_dropped;
}

pub fn print_table(s: &Summary, out: &Path) {
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "–".into());
    asn_runtime::outln!();
    let hub_reported = s.pk_final_per_node.contains_key(&s.hub);
    asn_runtime::outln!(
        "  {:<28} {}",
        if hub_reported || s.pk_final.is_none() {
            "P_k (hub) at the end"
        } else {
            "P_k (survivors' mean)"
        },
        or_dash(s.pk_final.map(|p| format!("{p:.4}")))
    );
    let spread = (!s.pk_final_per_node.is_empty()).then(|| format!("{:.4}", s.pk_spread));
    asn_runtime::outln!("  {:<28} {}", "P_k spread over nodes", or_dash(spread));
    let lowest = match s.affinity_to_central_min {
        Some(lowest) if lowest.is_finite() => format!("{lowest:.4}"),
        _ => "–".into(),
    };
    asn_runtime::outln!("  {:<28} {lowest}", "lowest affinity to central");
    if let Some(c) = s.pk_central_final {
        asn_runtime::outln!("  {:<28} {c:.4}", "P_k (centralized filter)");
    }
    asn_runtime::outln!(
        "  {:<28} {}",
        "detection",
        s.detection_time_s
            .map(|t| format!("at {t:.0} s"))
            .unwrap_or_else(|| "none".into())
    );
    asn_runtime::outln!(
        "  {:<28} {:.3} ms (p50 {:.3} ms)",
        "cycle latency p99",
        s.cycle_ms.p99,
        s.cycle_ms.p50
    );
    asn_runtime::outln!("  {:<28} {}", "deadline misses", s.deadline_misses);
    asn_runtime::outln!(
        "  {:<28} {}",
        "collisions",
        or_dash(s.collisions.map(|c| format!(
            "{} (robot–robot {}, robot–wall {}, robot–person {})",
            c.total(),
            c.robot_robot,
            c.robot_wall,
            c.robot_person
        )))
    );
    if s.bad_messages > 0 {
        asn_runtime::outln!("  {:<28} {} (dropped, never fused)", "bad messages", s.bad_messages);
    }
    asn_runtime::outln!(
        "  {:<28} {} ({:.1} MB)",
        "grids sent",
        s.messages_sent,
        s.bytes_sent as f64 / 1e6
    );
    if s.messages_sent > 0 {
        asn_runtime::outln!(
            "  {:<28} {:.1} KB ({}, over {})",
            "bytes per grid",
            s.links.bytes_per_grid / 1e3,
            s.links.encoding,
            s.links.transport
        );
    }
    let r = &s.links.traffic.radio;
    if r.dropped + r.delayed + r.refused > 0 {
        asn_runtime::outln!(
            "  {:<28} {} dropped, {} delayed, {} refused (busy) of {}",
            "radio",
            r.dropped,
            r.delayed,
            r.refused,
            r.offered
        );
    }
    if let (Some(d), Some(p)) = (s.radio.kernel_dropped_packets, s.radio.kernel_packets) {
        asn_runtime::outln!(
            "  {:<28} {d} of {p} packets dropped, {} TCP segments resent ({:.1} MB on the air)",
            "radio (the kernel's)",
            s.radio.kernel_resent_segments.unwrap_or(0),
            s.radio.kernel_bytes.unwrap_or(0) as f64 / 1e6
        );
    }
    if s.team_messages_sent > 0 {
        asn_runtime::outln!(
            "  {:<28} {} ({:.1} MB)",
            "team tables sent",
            s.team_messages_sent,
            s.team_bytes_sent as f64 / 1e6
        );
    }
    asn_runtime::outln!(
        "  {:<28} {} cycles in {:.1} s wall ({:.2} ms a cycle), {:.2} CPU-seconds",
        "run",
        s.cycles,
        s.wall_s,
        s.wall_ms_per_cycle,
        s.cpu_s
    );
    if !s.missing_reports.is_empty() {
        asn_runtime::outln!(
            "  {:<28} {} (they died; the figures come from the others)",
            "reports missing",
            s.missing_reports.join(", ")
        );
    }
    for (name, t) in &s.faults.died_s {
        asn_runtime::outln!(
            "  {:<28} {name} at {t:.0} s, not back ({:.0} s down)",
            "robot died",
            s.faults.down_s.get(name).copied().unwrap_or(0.0)
        );
    }
    for r in &s.faults.rejoins {
        asn_runtime::outln!(
            "  {:<28} {} at {:.0} s, back at {:.0} s ({} cycle{} missed)",
            "robot restarted",
            r.robot,
            r.failed_s,
            r.back_s,
            r.cycles_missed,
            if r.cycles_missed == 1 { "" } else { "s" }
        );
    }
    if s.faults.tree_changes > 0 {
        asn_runtime::outln!(
            "  {:<28} {} ({} conservative fusions on new links)",
            "tree re-formed",
            s.faults.tree_changes,
            s.faults.conservative_fusions
        );
    }
    asn_runtime::outln!();
    asn_runtime::outln!("outputs in {}", out.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node_report_text() -> String {
        let report = asn_onboard::NodeReport {
            name: "hornet".into(),
            pk_final: 0.5,
            detected: false,
            detection_cycle: None,
            messages_sent: 3,
            bytes_sent: 300,
            team_messages_sent: 0,
            team_bytes_sent: 0,
            bad_messages: 0,
            security: Default::default(),
            unfused_detections: 0,
            teammates_known: 2,
            frames_late: 0,
            robot_stopped: true,
            traffic: Default::default(),
            faults: Default::default(),
            resumed: None,
            rt: Default::default(),
            participant: asn_runtime::ParticipantReport {
                name: "hornet".into(),
                executor: asn_runtime::Executor::<()>::new(std::time::Duration::from_secs(1)).report(),
                metrics: Default::default(),
                run_cpu_s: 0.0,
                startup_ms: Vec::new(),
                host_nodes: None,
            },
        };
        serde_json::to_string_pretty(&report).unwrap_or_default()
    }

    #[test]
    fn a_renamed_or_missing_report_field_is_an_error_that_names_it() {
        let dir = std::env::temp_dir().join(format!("asn-report-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("hornet.json");
        let text = node_report_text();
        std::fs::write(&path, &text).unwrap_or_else(|e| panic!("{e}"));
        let read_back = read::<NodeReport>(&path).unwrap_or_else(|e| panic!("{}", e.msg));
        assert_eq!(read_back.map(|r| r.pk_final), Some(0.5));
        std::fs::write(&path, text.replace("\"pk_final\"", "\"pk_finale\"")).unwrap_or_else(|e| panic!("{e}"));
        let err = read::<NodeReport>(&path).err().map(|e| e.msg).unwrap_or_default();
        assert!(err.contains("pk_finale") && err.contains("pk_final"), "{err}");
        assert!(err.contains("hornet.json"), "{err}");
        let without: String = text.lines().filter(|l| !l.contains("\"bad_messages\"")).collect();
        std::fs::write(&path, without).unwrap_or_else(|e| panic!("{e}"));
        let err = read::<NodeReport>(&path).err().map(|e| e.msg).unwrap_or_default();
        assert!(err.contains("missing field `bad_messages`"), "{err}");
        assert!(read::<NodeReport>(&dir.join("nowhere.json")).is_ok_and(|r| r.is_none()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
