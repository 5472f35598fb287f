//! `asn bench all`: the README's performance table, measured side by side in one run. Each part is
//! this program run as a child (`bench transport`, `run`, `stress`), so every figure comes from the
//! same code users run; the JSON each child writes is kept next to the table.

use std::path::{Path, PathBuf};

use clap::Args;
use serde::Serialize;

use crate::Failure;
use asn_report::StressReport;
use asn_report::Summary;
use asn_report::TransportReport;

use super::common::{Progress, f, run_child};

#[derive(Args)]
pub struct AllArgs {
    /// Folder for the table (`performance.md`), `all.json` and every child's outputs.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Map of the scaling runs (default: the scenario's, the acfr office).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Filter cell size of the scaling runs, in metres.
    #[arg(long, default_value_t = 0.1)]
    pub grid_res: f64,
    /// Node counts of the scaling table.
    #[arg(long, value_delimiter = ',', default_value = "3,10,100,300,1000")]
    pub nodes: Vec<usize>,
    /// Seconds of each scaling run.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Least distance between robots' start positions in the scaling runs, in metres (default:
    /// what `asn stress` picks for each N).
    #[arg(long, value_name = "M")]
    pub spacing: Option<f64>,
    /// Rates tried with 3 nodes (each 10 s).
    #[arg(long, value_delimiter = ',', default_value = "10,50,100,200,400")]
    pub rates: Vec<f64>,
    /// Seconds of the idle-loop wake-up measurement.
    #[arg(long, default_value_t = 60.0)]
    pub lateness_s: f64,
    /// Payload sizes of the transport sweep (as `bench transport --payload`).
    #[arg(long, value_delimiter = ',', default_value = "1k,64k,1m,4m", value_parser = super::common::payload_size)]
    pub payload: Vec<usize>,
    /// Seconds of each run of the deadlines-under-load table (`bench load`, 24 runs); 0 leaves it out.
    #[arg(long, default_value_t = 20.0, value_parser = super::common::seconds)]
    pub load_duration: f64,
}

fn child(progress: &mut Progress, args: &[String]) -> Result<f64, String> {
    progress.step("bench all", &format!("asn {}", args.join(" ")));
    run_child(args)
}

/// A child's report, typed; an error names the file and what is wrong with it.
fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, String> {
    match crate::launch::summary::read::<T>(path) {
        Ok(Some(r)) => Ok(r),
        Ok(None) => Err(format!("{}: not written", path.display())),
        Err(e) => Err(e.msg),
    }
}

/// `all.json`: every child's report as it was measured.
#[derive(Debug, Serialize)]
struct AllReport {
    schema_version: u32,
    machine: String,
    transport: Option<TransportReport>,
    lockstep: Option<Lockstep>,
    scaling: Vec<Measured>,
    rates: Vec<Rate>,
    /// `bench load`'s cases, as its `load.json` holds them.
    load: Option<serde_json::Value>,
}

#[derive(Debug, Serialize)]
struct Lockstep {
    wall_s: f64,
    summary: Summary,
}

#[derive(Debug, Serialize)]
struct Measured {
    nodes: usize,
    report: Option<StressReport>,
    error: Option<String>,
}

#[derive(Debug, Serialize)]
struct Rate {
    rate_hz: f64,
    held: bool,
    report: Option<StressReport>,
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("model name"))
                .map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    let mem_gib = asn_runtime::metrics::proc_field_mb("/proc/meminfo", "MemTotal:").map_or(0.0, |mb| mb / 1024.0);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    format!("{cores} x {cpu}, {mem_gib:.0} GiB, Linux {}", kernel.trim())
}

pub fn run(a: AllArgs) -> Result<u8, Failure> {
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("bench-{}", crate::launch::run::timestamp())));
    if std::fs::read_dir(&out).is_ok_and(|mut d| d.next().is_some()) {
        return Err(crate::fail(format!(
            "{}: already holds files; choose another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(&out).map_err(|e| crate::fail(format!("{}: {e}", out.display())))?;
    let p = |name: &str| out.join(name).display().to_string();
    let mut md = vec![format!("Machine: {}.\n", machine())];
    let mut all = AllReport {
        schema_version: asn_report::SCHEMA_VERSION,
        machine: machine(),
        transport: None,
        lockstep: None,
        scaling: Vec::new(),
        rates: Vec::new(),
        load: None,
    };

    // Transport: asn vs raw iceoryx2 vs TCP loopback.
    let tr = p("transport.json");
    let lat = a.lateness_s.to_string();
    let load = a.load_duration > 0.0;
    let mut progress = Progress::new(2 + a.nodes.len() + a.rates.len() + usize::from(load));
    let sizes = a.payload.iter().map(|b| b.to_string()).collect::<Vec<_>>().join(",");
    let t = child(
        &mut progress,
        &[
            "bench",
            "transport",
            "--out",
            &tr,
            "--lateness-s",
            &lat,
            "--payload",
            &sizes,
        ]
        .map(String::from),
    )
    .and_then(|_| read::<TransportReport>(Path::new(&tr)));
    md.push(
        "| transport, 89.6 KB grid | polled p50 / p99 / max (µs) | woken p50 / p99 / max (µs) | CPU per grid |".into(),
    );
    md.push("|---|---|---|---|".into());
    match &t {
        Ok(t) => {
            for (kind, row) in [
                ("asn", &t.asn),
                ("iceoryx2", &t.iceoryx2),
                ("zenoh", &t.zenoh),
                ("zenoh_raw", &t.zenoh_raw),
                ("tcp", &t.tcp),
                ("zenoh_netns_tcp", &t.zenoh_netns_tcp),
                ("zenoh_netns_tls", &t.zenoh_netns_tls),
                ("zenoh_netns_udp", &t.zenoh_netns_udp),
            ] {
                let Some(e) = row else { continue };
                let trio =
                    |l: &asn_report::transport::Latency| format!("{} / {} / {}", f(l.p50_us), f(l.p99_us), f(l.max_us));
                md.push(format!(
                    "| {kind} | {} | {} | {} µs |",
                    trio(&e.polled),
                    trio(&e.woken),
                    f(e.cpu_us_per_grid)
                ));
            }
            if let Some(sweep) = &t.payload_sweep {
                md.push(String::new());
                md.extend(crate::bench::sweep::table(sweep));
            }
            all.transport = Some(t.clone());
        }
        Err(e) => md.push(format!("| transport | {e} | | |")),
    }

    // The paper's scenario in lockstep: speed and stage costs.
    let run_dir = p("run");
    let r = child(
        &mut progress,
        &["run", "configs/acfr.toml", "--out", &run_dir].map(String::from),
    )
    .and_then(|wall| Ok((wall, read::<Summary>(&Path::new(&run_dir).join("summary.json"))?)));
    md.push(String::new());
    match r {
        Ok((wall, s)) => {
            let sim_s = s.duration_s;
            let stage = |name: &str| s.stage_ms.get(name).map_or(f64::NAN, |m| m.p50);
            md.push(format!(
                "Lockstep, the paper's scenario (3 robots, {sim_s} s): {wall:.2} s wall, {:.0} simulated s per wall s; P_k {}; node cycle p50 {} ms, p99 {} ms; stage p50: sensing {} ms, fusion {} ms, communication {} ms, planning {} ms.",
                sim_s / wall.max(1e-9),
                f(s.pk_final.unwrap_or(f64::NAN)),
                f(s.cycle_ms.p50),
                f(s.cycle_ms.p99),
                f(stage("sensing")),
                f(stage("fusion")),
                f(stage("communication")),
                f(stage("planning")),
            ));
            all.lockstep = Some(Lockstep {
                wall_s: wall,
                summary: s,
            });
        }
        Err(e) => md.push(format!("Lockstep run failed: {e}")),
    }

    // The scaling table.
    md.push(String::new());
    md.push("| N | cycles | misses | overruns | cycle p50 / p99 / p99.9 / max (ms) | start-up | CPU nodes / simulator (% of a core) | RSS / PSS / private per node | shm |".into());
    md.push("|---|---|---|---|---|---|---|---|---|".into());
    for &n in &a.nodes {
        let dir = p(&format!("stress-{n}"));
        let mut args: Vec<String> = [
            "stress",
            "--nodes",
            &n.to_string(),
            "--duration",
            &a.duration.to_string(),
        ]
        .map(String::from)
        .to_vec();
        args.extend(["--grid-res".to_string(), a.grid_res.to_string()]);
        if let Some(sp) = a.spacing {
            args.extend(["--spacing".to_string(), sp.to_string()]);
        }
        args.extend(["--out".to_string(), dir.clone()]);
        if let Some(m) = &a.map {
            args.extend(["--map".to_string(), m.display().to_string()]);
        }
        match child(&mut progress, &args).and_then(|_| read::<StressReport>(&Path::new(&dir).join("stress.json"))) {
            Ok(s) => {
                let c = &s.cycle_ms;
                md.push(format!(
                    "| {n} | {} | {} | {} | {} / {} / {} / {} | {} s | {} / {} | {} / {} / {} MB | {} MB |",
                    s.cycles,
                    s.deadline_misses,
                    s.stage_overruns,
                    f(c.p50),
                    f(c.p99),
                    f(c.p999),
                    f(c.max),
                    f(s.startup_s),
                    f(s.cpu_percent),
                    f(s.sim_cpu_percent),
                    f(s.rss_mb_per_node),
                    f(s.pss_mb_per_node),
                    f(s.private_mb_per_node),
                    f(s.shm_mb),
                ));
                all.scaling.push(Measured {
                    nodes: n,
                    report: Some(s),
                    error: None,
                });
            }
            Err(e) => {
                md.push(format!("| {n} | {e} | | | | | | | |"));
                all.scaling.push(Measured {
                    nodes: n,
                    report: None,
                    error: Some(e),
                });
            }
        }
    }

    // The highest rate 3 nodes hold (0 misses). Every rate is tried: on a shared VM one stray miss at a
    // lower rate does not mean a higher one fails too.
    let mut held: Option<(f64, f64, f64)> = None;
    let mut tried = Vec::new();
    for &rate in &a.rates {
        let dir = p(&format!("rate-{rate}"));
        let args = [
            "stress",
            "--nodes",
            "3",
            "--topology",
            "star",
            "--duration",
            "10",
            "--rate",
            &rate.to_string(),
            "--out",
            &dir,
        ]
        .map(String::from);
        let s = child(&mut progress, &args)
            .and_then(|_| read::<StressReport>(&Path::new(&dir).join("stress.json")))
            .ok();
        let misses = s.as_ref().map(|s| s.deadline_misses);
        tried.push(format!(
            "{rate} Hz: {}",
            misses.map_or("failed".into(), |m| format!("{m} misses"))
        ));
        if let Some(s) = s.as_ref().filter(|_| misses == Some(0)) {
            held = Some((rate, s.cycle_ms.p50, s.cycle_ms.p99));
        }
        all.rates.push(Rate {
            rate_hz: rate,
            held: misses == Some(0),
            report: s,
        });
    }
    md.push(String::new());
    md.push(match held {
        Some((rate, p50, p99)) => format!(
            "Highest rate tried that 3 nodes hold (star, 10 s, 0 misses): {rate} Hz, cycle p50 {} ms, p99 {} ms.",
            f(p50),
            f(p99)
        ),
        None => "3 nodes held none of the rates tried.".into(),
    });
    md.push(format!("Rates tried: {}.", tried.join(", ")));

    // Deadlines next to a CPU hog: its own table, as `bench load` writes it.
    if load {
        let dir = out.join("load");
        let args = [
            "bench",
            "load",
            "--duration",
            &a.load_duration.to_string(),
            "--out",
            &dir.display().to_string(),
        ]
        .map(String::from);
        md.push(String::new());
        match child(&mut progress, &args).and_then(|_| {
            let table = std::fs::read_to_string(dir.join("load.md")).map_err(|e| format!("load.md: {e}"))?;
            Ok((table, read::<serde_json::Value>(&dir.join("load.json"))?))
        }) {
            Ok((table, json)) => {
                md.push("Deadlines under load (`asn bench load`):\n".into());
                md.push(table);
                all.load = Some(json);
            }
            Err(e) => md.push(format!("Deadlines under load: failed: {e}")),
        }
    }

    let table = md.join("\n") + "\n";
    asn_runtime::output::write_atomic(&out.join("performance.md"), table.as_bytes())?;
    crate::launch::roles::write_json(&out.join("all.json"), &all)?;
    asn_runtime::outln!("{table}");
    asn_runtime::outln!("outputs in {}", out.display());
    Ok(0)
}
