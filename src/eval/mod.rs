//! `asn eval`: a grid of searches (scenarios × seeds), each a normal lockstep `asn run` in its own
//! folder with its own service prefix, run in parallel and resumable, then compared: `eval.csv`
//! (a row per run), `eval.md` (a table per scenario and paired differences against the first) and
//! pictures (P_k over time, time-to-detection curves).

mod report;
mod stats;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use asn_runtime::{errln, outln};

use crate::{Failure, UserError};

#[derive(clap::Args)]
/// Runs every scenario with every seed (lockstep, in parallel) and compares them, paired by seed
pub struct EvalArgs {
    /// Scenario files; each stands for its planner settings. The first is the baseline of the
    /// paired comparisons.
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Seeds: ranges and lists, such as `1-50` or `1-10,20`.
    #[arg(long, default_value = "1-20")]
    pub seeds: String,
    /// Runs at once (default: the number of CPUs).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The folder of the evaluation; runs already in it are not run again.
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    /// Random starts for this many robots, drawn from each seed (the same starts for every scenario).
    #[arg(long)]
    pub robots: Option<usize>,
    /// Every run's length in seconds, in place of the scenarios'.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Times at which the table gives P_k, in seconds (default: a quarter, half and all of the run).
    #[arg(long, value_delimiter = ',')]
    pub times: Vec<f64>,
    /// The person's model in every run, in place of the scenarios' (none, random_walk, wanderer).
    #[arg(long, value_parser = crate::launch::overrides::PERSON_MODELS)]
    pub person: Option<String>,
}

/// The most runs one evaluation may ask for.
const MAX_RUNS: usize = 100_000;

/// `1-50`, `1,3,5`, `1-3,7`: the seeds, in order, without repeats.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, UserError> {
    let bad = |part: &str| UserError(format!("--seeds: `{part}` is not a seed or a range like 1-50"));
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let (a, b): (u64, u64) = (a.parse().map_err(|_| bad(part))?, b.parse().map_err(|_| bad(part))?);
        if b < a || b - a >= MAX_RUNS as u64 {
            return Err(bad(part));
        }
        for s in a..=b {
            if !seeds.contains(&s) {
                seeds.push(s);
            }
        }
    }
    if seeds.is_empty() {
        return Err(UserError("--seeds: no seed given".into()));
    }
    Ok(seeds)
}

/// One search of the grid.
#[derive(Clone)]
pub struct Job {
    pub label: String,
    pub scenario: PathBuf,
    pub seed: u64,
    pub dir: PathBuf,
}

/// Names for the scenarios' tables: their file stems, numbered when two share one.
fn labels(scenarios: &[PathBuf]) -> Vec<String> {
    let stems: Vec<String> = scenarios
        .iter()
        .map(|p| {
            p.file_stem()
                .map_or("scenario".into(), |s| s.to_string_lossy().to_string())
        })
        .collect();
    stems
        .iter()
        .enumerate()
        .map(|(i, s)| {
            if stems.iter().filter(|o| *o == s).count() > 1 {
                format!("{s}-{}", i + 1)
            } else {
                s.clone()
            }
        })
        .collect()
}

pub fn run(a: EvalArgs) -> Result<u8, Failure> {
    let seeds = parse_seeds(&a.seeds)?;
    // Every scenario is checked before anything runs: a typo must not cost an hour of runs.
    let overrides = crate::launch::overrides::Overrides {
        robots: a.robots,
        duration_s: a.duration,
        person: a.person.clone(),
        ..Default::default()
    };
    let mut durations = Vec::new();
    for p in &a.scenarios {
        let (s, _) = crate::launch::run::resolve(p, &overrides)?;
        if s.clock != asn_world::scenario::ClockMode::Lockstep {
            return Err(UserError(format!(
                "{}: asn eval runs lockstep scenarios only (clock = \"lockstep\")",
                p.display()
            ))
            .into());
        }
        durations.push(s.duration_s);
    }
    if seeds.len() * a.scenarios.len() > MAX_RUNS {
        return Err(UserError(format!("at most {MAX_RUNS} runs in one evaluation")).into());
    }
    let jobs_n = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, 256);
    let labels = labels(&a.scenarios);
    let mut jobs = Vec::new();
    for (scenario, label) in a.scenarios.iter().zip(&labels) {
        for &seed in &seeds {
            jobs.push(Job {
                label: label.clone(),
                scenario: scenario.clone(),
                seed,
                dir: a.out.join("runs").join(label).join(format!("seed-{seed}")),
            });
        }
    }
    std::fs::create_dir_all(a.out.join("logs")).map_err(|e| crate::fail(format!("{}: {e}", a.out.display())))?;
    // A folder resumed must hold runs of this layout: mixing two would put unlike figures in a row.
    for done in jobs.iter().map(|j| j.dir.join("summary.json")).filter(|p| p.exists()) {
        if let Err(e) = asn_report::read::<asn_report::Summary>(&done) {
            return Err(UserError(format!("{}: cannot resume: {e}; give a new --out", a.out.display())).into());
        }
    }
    let todo: Vec<&Job> = jobs.iter().filter(|j| !j.dir.join("summary.json").exists()).collect();
    outln!(
        "asn eval: {} scenario(s) x {} seed(s) = {} runs, {} already done; {} at once; writing to {}",
        a.scenarios.len(),
        seeds.len(),
        jobs.len(),
        jobs.len() - todo.len(),
        jobs_n,
        a.out.display()
    );
    let failed = run_all(&todo, &a, jobs_n)?;
    let horizon = durations.iter().copied().fold(0.0, f64::max);
    let times = if a.times.is_empty() {
        vec![0.25 * horizon, 0.5 * horizon, horizon]
    } else {
        a.times.clone()
    };
    report::write(&a.out, &labels, &seeds, &jobs, &durations, &times)?;
    outln!(
        "outputs in {} (eval.md, eval.csv, pk.png, detection.png)",
        a.out.display()
    );
    if failed > 0 {
        errln!(
            "asn eval: {failed} run(s) failed; their logs are in {}",
            a.out.join("logs").display()
        );
        return Ok(3);
    }
    Ok(0)
}

/// Runs the jobs, `jobs_n` at once, with progress and the time left; returns how many failed.
fn run_all(todo: &[&Job], a: &EvalArgs, jobs_n: usize) -> Result<usize, Failure> {
    let exe = std::env::current_exe().map_err(|e| crate::fail(format!("cannot find the asn executable: {e}")))?;
    let next = AtomicUsize::new(0);
    let progress = Mutex::new((0usize, 0usize));
    let t0 = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs_n.min(todo.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = todo.get(i) else { break };
                    let ok = run_one(&exe, job, a);
                    let Ok(mut p) = progress.lock() else { break };
                    p.0 += 1;
                    p.1 += usize::from(!ok);
                    let left = t0.elapsed().as_secs_f64() / p.0 as f64 * (todo.len() - p.0) as f64;
                    outln!(
                        "[eval] {}/{} {} seed {}{}  (about {:.0} s left)",
                        p.0,
                        todo.len(),
                        job.label,
                        job.seed,
                        if ok { "" } else { " FAILED" },
                        left
                    );
                }
            });
        }
    });
    Ok(progress.lock().map(|p| p.1).unwrap_or(0))
}

/// One `asn run`; its output goes to the evaluation's `logs/`. A folder left by an interrupted
/// run is cleared first (a run takes only a folder that is empty).
fn run_one(exe: &Path, job: &Job, a: &EvalArgs) -> bool {
    let _ = std::fs::remove_dir_all(&job.dir);
    if let Some(parent) = job.dir.parent()
        && std::fs::create_dir_all(parent).is_err()
    {
        return false;
    }
    let log = a.out.join("logs").join(format!("{}-seed-{}.log", job.label, job.seed));
    let Ok(file) = std::fs::File::create(&log) else {
        return false;
    };
    let Ok(err) = file.try_clone() else { return false };
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("run")
        .arg(&job.scenario)
        .args(["--seed", &job.seed.to_string()])
        .arg("--out")
        .arg(&job.dir)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err);
    if let Some(n) = a.robots {
        cmd.args(["--robots", &n.to_string()]);
    }
    if let Some(d) = a.duration {
        cmd.args(["--duration", &d.to_string()]);
    }
    if let Some(p) = &a.person {
        cmd.args(["--person", p]);
    }
    cmd.status().is_ok_and(|s| s.success()) && job.dir.join("summary.json").exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_ranges_and_lists() {
        assert_eq!(parse_seeds("1-3,7").ok(), Some(vec![1, 2, 3, 7]));
        assert_eq!(parse_seeds("5").ok(), Some(vec![5]));
        assert_eq!(parse_seeds("2-3,3-4").ok(), Some(vec![2, 3, 4]));
        for bad in ["", "3-1", "a-b", "1..20", "-4"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
    }
}
