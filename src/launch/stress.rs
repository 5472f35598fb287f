//! `asn stress`: N node processes and the simulator on the wall clock, all four stages each cycle,
//! no monitor and no pictures; reports where the machine holds and where it breaks.

use std::path::PathBuf;

use asn_runtime::LatencyHistogram;
use asn_runtime::clock::monotonic_ns;
use asn_runtime::signals::stop_requested;
use asn_sim::process::SimReport;
use asn_world::scenario::{ClockMode, PersonModel, Scenario};
use clap::Args;

use crate::launch::overrides::Overrides;
use crate::launch::roles::{RtArgs, write_json};
use crate::launch::summary::read;
use asn_report::{Percentiles, StressReport};

use crate::{Failure, UserError};
use asn_onboard::NodeReport;

#[derive(Args)]
pub struct StressArgs {
    /// Number of node processes.
    #[arg(long)]
    pub nodes: usize,
    /// Scenario the robots, models and map come from (default configs/acfr.toml).
    #[arg(value_name = "SCENARIO")]
    pub scenario: Option<PathBuf>,
    /// The old spelling of SCENARIO, kept for one release.
    #[arg(long = "scenario", value_name = "FILE", hide = true, conflicts_with = "scenario")]
    pub scenario_flag: Option<PathBuf>,
    /// The tree: chain, star or tree:K (K children per node); default: a star up to 5 nodes, a
    /// binary tree (tree:2) above, as `asn run --robots`.
    #[arg(long)]
    pub topology: Option<String>,
    /// Seconds to run, on the wall clock.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Cycles per second.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Filter cell size in metres.
    #[arg(long, default_value_t = 0.1)]
    pub grid_res: f64,
    /// Another map (ROS map_server YAML) to place the robots on.
    #[arg(long, value_name = "YAML")]
    pub map: Option<PathBuf>,
    /// Seed of the robots' placement.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Least distance between robots' start positions, in metres (default: the largest up to 1 m
    /// at which N fit on the map).
    #[arg(long, value_name = "M")]
    pub spacing: Option<f64>,
    /// Output folder (default runs/stress-<date-time>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Wake every node at the tick instead of spreading their phases over the period.
    #[arg(long)]
    pub no_stagger: bool,
    #[command(flatten)]
    pub rt: RtArgs,
}

/// Errors about the fields the flags set name the flags: they are what the user can change.
fn flag_names(e: String) -> String {
    e.replace("field `network.topology`", "--topology")
        .replace("field `filter.resolution_m`", "--grid-res")
        .replace("field `period_s`", "--rate (its period)")
}

pub fn run(a: StressArgs) -> Result<u8, Failure> {
    asn_runtime::signals::install_stop_handler();
    let watchdog = crate::launch::run::preparation_watchdog()?;
    if !(1..=asn_world::scenario::limits::MAX_ROBOTS).contains(&a.nodes) {
        return Err(UserError(format!(
            "--nodes must be in [1, {}], got {}",
            asn_world::scenario::limits::MAX_ROBOTS,
            a.nodes
        ))
        .into());
    }
    if !(a.rate.is_finite() && (1.0 / 60.0..=1000.0).contains(&a.rate)) {
        return Err(UserError(format!(
            "--rate must be in [1/60, 1000] cycles per second, got {}",
            asn_world::scenario::limits::number(a.rate)
        ))
        .into());
    }
    if let Some(sp) = a.spacing
        && !(sp.is_finite() && (0.1..=100.0).contains(&sp))
    {
        return Err(UserError(format!("--spacing must be in [0.1, 100] m, got {sp}")).into());
    }
    let mut o = Overrides {
        seed: Some(a.seed),
        duration_s: Some(a.duration),
        realtime: true,
        record: false,
        live: None,
        pace: None,
        map: a.map.clone(),
        robots: Some(a.nodes),
        spacing_m: a.spacing,
        links: Default::default(),
        person: None,
    };
    if a.scenario_flag.is_some() {
        tracing::warn!("`asn stress --scenario FILE` is now `asn stress FILE`; the flag goes in a later release");
    }
    let scenario = a
        .scenario
        .clone()
        .or_else(|| a.scenario_flag.clone())
        .unwrap_or_else(|| PathBuf::from(crate::launch::run::DEFAULT_SCENARIO));
    let mut s = Scenario::load(&crate::launch::run::scenario_path(&scenario)?).map_err(crate::input)?;
    s.network.topology = match &a.topology {
        Some(t) => t.parse().map_err(|e| UserError(format!("--topology: {e}")))?,
        None => crate::launch::overrides::default_topology(a.nodes),
    };
    // The tree chosen here is kept: the placement below must not re-form it.
    o.links.topology = Some(s.network.topology);
    let topology = String::from(s.network.topology);
    s.filter.resolution_m = a.grid_res;
    s.period_s = 1.0 / a.rate;
    // Budgets scale with the period: the same share of each cycle.
    let k = s.period_s;
    let b = &mut s.budgets_ms;
    (b.sensing, b.fusion, b.communication, b.planning) =
        (b.sensing * k, b.fusion * k, b.communication * k, b.planning * k);
    s.person.model = PersonModel::None;
    s.output.pictures = false;
    s.validate().map_err(|e| UserError(flag_names(e.to_string())))?;
    // Refused before the robots are placed: placing ten thousand takes a while.
    let mut probe = s.clone();
    if let Some(m) = &a.map {
        probe.map = m.clone();
    }
    crate::launch::needs::check(&probe, a.nodes, false)?;
    if o.spacing_m.is_none() {
        let map = asn_world::OccupancyMap::load(&probe.map).map_err(crate::input)?;
        let spacing =
            crate::launch::overrides::spacing_that_fits(&map, s.platform.radius_m, a.nodes).ok_or_else(|| {
                UserError(format!(
                    "{}: {} robots do not fit on this map at any spacing; try fewer --nodes or a larger --map",
                    probe.map.display(),
                    a.nodes
                ))
            })?;
        tracing::info!(
            "start spacing {spacing:.2} m: {} robots fit on {}",
            a.nodes,
            probe.map.display()
        );
        o.spacing_m = Some(spacing);
    }
    let (mut s, files) = match crate::launch::run::resolve_scenario(s, &o) {
        Err(_) if stop_requested() => return Err(crate::launch::run::interrupted()),
        Err(UserError(e)) => return Err(UserError(flag_names(e)).into()),
        Ok(checked) => checked,
    };
    s.clock = ClockMode::Realtime;
    let domain = asn_runtime::Domain::current().map_err(crate::input)?;
    let folder =
        crate::launch::run::OutFolder::take(a.out.as_deref(), &format!("stress-{}", crate::launch::run::timestamp()))?;
    let out = folder.path.clone();
    let prepared = crate::launch::run::prepare(&s, files, &out, domain)?;
    watchdog.finish();
    if stop_requested() {
        return Err(crate::launch::run::interrupted());
    }
    asn_runtime::outln!(
        "asn stress: {} nodes, {}, {} Hz, {} s, grid {} m; writing to {}",
        a.nodes,
        topology,
        a.rate,
        a.duration,
        a.grid_res,
        out.display()
    );
    let t0_ns = monotonic_ns();
    let t0 = std::time::Instant::now();
    let launch = crate::launch::run::launch(
        &s,
        &prepared,
        &out,
        &a.rt,
        &crate::launch::run::Plan {
            stagger: !a.no_stagger,
            ..Default::default()
        },
    )?
    .report;
    let wall_s = t0.elapsed().as_secs_f64();
    let mut missing = Vec::new();
    let sim: Option<SimReport> = read(&out.join("sim.json"))?;
    if sim.is_none() {
        missing.push("sim".to_string());
    }
    let (mut cycle, mut wake) = (LatencyHistogram::new(), LatencyHistogram::new());
    let (mut misses, mut overruns, mut cycles, mut cpu_s, mut rss, mut msgs, mut bytes) = (0, 0, 0, 0.0, 0.0, 0, 0);
    let (mut pss, mut private, mut peak, mut bad) = (0.0, 0.0, 0.0f64, 0);
    let mut pks = Vec::new();
    let mut faults = asn_report::summary::FaultTotals::default();
    for r in &s.robots {
        let Some(n) = read::<NodeReport>(&out.join("nodes").join(format!("{}.json", r.name)))? else {
            missing.push(r.name.clone());
            continue;
        };
        let ex = &n.participant.executor;
        cycle.merge(&LatencyHistogram::from_counts(&ex.cycle_counts));
        wake.merge(&LatencyHistogram::from_counts(&ex.wakeup_counts));
        misses += ex.missed_cycles;
        overruns += ex.stage_overruns;
        cycles += ex.cycles;
        cpu_s += n.participant.run_cpu_s;
        rss += n.participant.metrics.rss_mb;
        peak = peak.max(n.participant.metrics.max_rss_mb);
        pss += n.participant.metrics.pss_mb;
        private += n.participant.metrics.private_mb;
        msgs += n.messages_sent;
        bytes += n.bytes_sent;
        bad += n.bad_messages;
        faults.add_node(&n, s.period_s);
        pks.push(n.pk_final);
    }
    let spread =
        pks.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - pks.iter().cloned().fold(f64::INFINITY, f64::min);
    let ready = sim.as_ref().map_or(t0_ns, |r| r.ready_monotonic_ns);
    let per_node = |v: f64| v / a.nodes as f64;
    let report = StressReport {
        schema_version: asn_report::SCHEMA_VERSION,
        nodes: a.nodes,
        topology,
        stagger: !a.no_stagger,
        rate_hz: a.rate,
        duration_s: a.duration,
        cycles,
        deadline_misses: misses,
        stage_overruns: overruns,
        cycle_ms: Percentiles::of(&cycle),
        wakeup_lateness_ms: Percentiles::of(&wake),
        startup_s: ready.saturating_sub(t0_ns) as f64 / 1e9,
        wall_s,
        cpu_percent: 100.0 * cpu_s / a.duration.max(1e-9),
        sim_cpu_percent: 100.0 * sim.as_ref().map_or(0.0, |r| r.participant.run_cpu_s) / a.duration.max(1e-9),
        rss_mb_total: rss,
        rss_mb_per_node: per_node(rss),
        rss_peak_mb_max: peak,
        pss_mb_per_node: per_node(pss),
        private_mb_per_node: per_node(private),
        shm_mb: sim.as_ref().map_or(0.0, |r| r.shm_mb),
        messages_sent: msgs,
        bytes_sent: bytes,
        bad_messages: bad,
        pk_spread: if spread.is_finite() { spread } else { 0.0 },
        crashed: launch.crashed.clone(),
        interrupted: launch.interrupted,
        missing_reports: missing,
        faults: faults
            .with_sim(&s, sim.as_ref(), sim.as_ref().map_or(0, |r| r.cycles))
            .with_launch(&s, &launch),
    };
    write_json(&out.join("stress.json"), &report)?;
    let mut hgrm = Vec::new();
    cycle.write_hgrm(&mut hgrm)?;
    asn_runtime::output::write_atomic(&out.join("stress.hgrm"), &hgrm)?;
    let c = &report.cycle_ms;
    asn_runtime::outln!(
        "  nodes {}  cycles {}  misses {}  overruns {}",
        a.nodes,
        cycles,
        misses,
        overruns
    );
    asn_runtime::outln!("  cycle p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms", c.p50, c.p99, c.max);
    asn_runtime::outln!(
        "  start-up {:.1} s  CPU {:.0}% (simulator {:.0}%)  RSS {:.0} MB ({:.1} MB/node, peak {:.1}; PSS {:.1}, private {:.1})  shm {:.1} MB",
        report.startup_s,
        report.cpu_percent,
        report.sim_cpu_percent,
        rss,
        report.rss_mb_per_node,
        peak,
        report.pss_mb_per_node,
        report.private_mb_per_node,
        report.shm_mb
    );
    if !report.missing_reports.is_empty() {
        asn_runtime::outln!("  reports missing: {}", report.missing_reports.join(", "));
    }
    asn_runtime::outln!("outputs in {}", out.display());
    if let Some(e) = crate::launch::run::failed_child(&launch) {
        return Err(e);
    }
    Ok(launch.exit_code() as u8)
}
