//! `asn bench load`: asn's cycle next to a CPU hog on every core, the way cyclictest is run under
//! load. 3 and 100 nodes at 1 Hz and 3 nodes at 100 Hz, each under SCHED_OTHER and SCHED_FIFO (alone,
//! with `--pin`, with `--pin --lock-memory`), quiet and loaded side by side. Every run is `asn stress`
//! as a child; the simulator gets the nodes' policy (not their pinning), since its ticks are the clock.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use clap::Args;
use serde::Serialize;

use crate::Failure;
use asn_report::StressReport;

#[derive(Args)]
pub struct LoadArgs {
    /// Folder for `load.md`, `load.json` and every run's outputs (default runs/load-<date-time>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seconds of each run (24 runs in all).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// The SCHED_FIFO priority of the real-time cases (1-99).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub priority: i32,
}

/// One CPU-bound worker per core at nice 0: stress-ng's where it is installed (or can be, as root
/// with apt), else this program's own.
struct Hog {
    workers: Vec<Child>,
}

/// The hog this machine can have, in words for the table.
fn hog_kind() -> &'static str {
    let have = || {
        Command::new("stress-ng")
            .arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if have() {
        return "stress-ng";
    }
    tracing::info!("bench load: stress-ng is not installed; trying apt-get install stress-ng");
    let installed = Command::new("apt-get")
        .args(["install", "-y", "-q", "stress-ng"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if installed && have() {
        "stress-ng"
    } else {
        tracing::warn!("bench load: stress-ng cannot be installed here; using asn's own busy loops");
        "asn bench-hog"
    }
}

/// A hog worker that the kernel ends (SIGTERM) if this process dies, however it dies.
fn worker(mut cmd: Command) -> std::io::Result<Child> {
    use std::os::unix::process::CommandExt;
    cmd.stdout(Stdio::null()).stderr(Stdio::null());
    // SAFETY: prctl is async-signal-safe.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM).map_err(std::io::Error::from)
        });
    }
    cmd.spawn()
}

impl Hog {
    fn start(kind: &str, cores: usize) -> Result<Self, Failure> {
        // Built up one by one: if a later worker fails to start, dropping the hog ends the earlier.
        let mut hog = Self { workers: Vec::new() };
        if kind == "stress-ng" {
            let mut cmd = Command::new("stress-ng");
            cmd.args(["--cpu", &cores.to_string(), "--cpu-method", "matrixprod", "--quiet"]);
            hog.workers.push(worker(cmd)?);
        } else {
            let exe = std::env::current_exe()?;
            for _ in 0..cores {
                let mut cmd = Command::new(&exe);
                cmd.arg("bench-hog");
                hog.workers.push(worker(cmd)?);
            }
        }
        // A moment for every worker to be spinning before the run starts.
        std::thread::sleep(std::time::Duration::from_millis(500));
        Ok(hog)
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        for w in &mut self.workers {
            // stress-ng ends its workers on SIGTERM; ours are killed outright.
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(w.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
            let _ = w.wait();
        }
    }
}

/// `asn bench-hog`: spins until it is killed.
pub fn hog() -> ! {
    let mut x = 0u64;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
    }
}

#[derive(Debug, Serialize)]
struct Case {
    nodes: usize,
    rate_hz: f64,
    policy: &'static str,
    loaded: bool,
    report: Option<StressReport>,
    error: Option<String>,
}

const POLICIES: [(&str, &[&str]); 4] = [
    ("SCHED_OTHER", &[]),
    ("SCHED_FIFO", &["--fifo-priority"]),
    ("FIFO + pin", &["--fifo-priority", "--pin"]),
    ("FIFO + pin + lock", &["--fifo-priority", "--pin", "--lock-memory"]),
];

fn ms(x: f64) -> String {
    if x >= 100.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.2}")
    }
}

fn cells(c: &Case) -> String {
    match (&c.report, &c.error) {
        (Some(r), _) => format!(
            "{} | {} / {} / {} / {} | {}",
            r.deadline_misses,
            ms(r.cycle_ms.p50),
            ms(r.cycle_ms.p99),
            ms(r.cycle_ms.p999),
            ms(r.cycle_ms.max),
            ms(r.wakeup_lateness_ms.p99)
        ),
        (None, e) => format!("failed: {} | | ", e.as_deref().unwrap_or("?")),
    }
}

pub fn run(a: LoadArgs) -> Result<u8, Failure> {
    if !(a.duration.is_finite() && (2.0..=3600.0).contains(&a.duration)) {
        return Err(crate::UserError(format!("--duration must be in [2, 3600] s, got {}", a.duration)).into());
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("load-{}", crate::launch::run::timestamp())));
    if std::fs::read_dir(&out).is_ok_and(|mut d| d.next().is_some()) {
        return Err(crate::UserError(format!("{}: already holds files; choose another --out", out.display())).into());
    }
    std::fs::create_dir_all(&out).map_err(|e| crate::fail(format!("{}: {e}", out.display())))?;
    // A stop (Ctrl-C, SIGTERM) ends the bench between runs, hog stopped and the table of the runs
    // done written; the `asn stress` child in progress gets the same stop from the terminal.
    asn_runtime::signals::install_stop_handler();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let kind = hog_kind();
    let shapes = [(3usize, 1.0f64), (100, 1.0), (3, 100.0)];
    let mut progress = super::common::Progress::new(shapes.len() * POLICIES.len() * 2);
    let mut cases = Vec::new();
    'runs: for (nodes, rate) in shapes {
        for (policy, flags) in POLICIES {
            for loaded in [false, true] {
                if asn_runtime::signals::stop_requested() {
                    tracing::warn!("bench load: stopped; the table holds the runs done");
                    break 'runs;
                }
                let quiet = if loaded { "loaded" } else { "quiet" };
                progress.step("bench load", &format!("{nodes} nodes at {rate} Hz, {policy}, {quiet}"));
                let dir = out.join(format!(
                    "{nodes}n-{rate}hz-{}-{}",
                    policy.replace([' ', '+'], "").to_lowercase(),
                    if loaded { "loaded" } else { "quiet" }
                ));
                let mut args: Vec<String> = ["stress", "--nodes", &nodes.to_string(), "--rate", &rate.to_string()]
                    .map(String::from)
                    .to_vec();
                args.extend([
                    "--duration".into(),
                    a.duration.to_string(),
                    "--topology".into(),
                    "star".into(),
                ]);
                for f in flags {
                    args.push(f.to_string());
                    if *f == "--fifo-priority" {
                        args.push(a.priority.to_string());
                    }
                }
                // A policy that cannot be had is an error here, not a quiet fallback.
                if !flags.is_empty() {
                    args.push("--rt".into());
                }
                args.extend(["--out".into(), dir.display().to_string()]);
                let hog = if loaded { Some(Hog::start(kind, cores)?) } else { None };
                let result = super::common::run_child(&args).map(|_| ());
                drop(hog);
                let (report, error) = match result.and_then(|()| {
                    crate::launch::summary::read::<StressReport>(&dir.join("stress.json"))
                        .map_err(|e| e.msg)?
                        .ok_or_else(|| "stress.json not written".to_string())
                }) {
                    Ok(r) => (Some(r), None),
                    Err(e) => (None, Some(e)),
                };
                cases.push(Case {
                    nodes,
                    rate_hz: rate,
                    policy,
                    loaded,
                    report,
                    error,
                });
            }
        }
    }
    let mut md = vec![
        format!(
            "{} s a run, star, a hog of {cores} CPU-bound workers ({kind}, this process's nice value) in the loaded runs; FIFO at priority {}.\n",
            a.duration, a.priority
        ),
        "| nodes @ rate | policy | quiet: misses | cycle p50 / p99 / p99.9 / max (ms) | lateness p99 (ms) | loaded: misses | cycle p50 / p99 / p99.9 / max (ms) | lateness p99 (ms) |".into(),
        "|---|---|---|---|---|---|---|---|".into(),
    ];
    for pair in cases.chunks(2) {
        if let [quiet, loaded] = pair {
            md.push(format!(
                "| {} @ {} Hz | {} | {} | {} |",
                quiet.nodes,
                quiet.rate_hz,
                quiet.policy,
                cells(quiet),
                cells(loaded)
            ));
        }
    }
    let table = md.join("\n");
    asn_runtime::output::write_atomic(&out.join("load.md"), table.as_bytes())?;
    let json = serde_json::to_string_pretty(
        &serde_json::json!({ "schema_version": asn_report::SCHEMA_VERSION, "cases": cases }),
    )?;
    asn_runtime::output::write_atomic(&out.join("load.json"), json.as_bytes())?;
    asn_runtime::outln!("{table}");
    asn_runtime::outln!("outputs in {}", out.display());
    Ok(asn_runtime::signals::stop_exit_code().map_or(0, |c| c as u8))
}
