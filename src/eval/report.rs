//! What `asn eval` writes once its runs are done: `eval.csv`, `eval.md`, `pk.png`, `detection.png`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use asn_report::Summary;
use serde_json::Value;

use super::Job;
use super::stats::{self, KaplanMeier};
use crate::Failure;

/// One finished run: its summary, and P_k over time (the mean over its nodes).
struct RunResult<'a> {
    job: &'a Job,
    summary: Summary,
    pk: Vec<(f64, f64)>,
}

/// A run's results; None when it wrote no summary (it failed, and its log says why). A summary
/// that is there but not one this asn reads stops the evaluation: a figure must not be guessed.
fn read_run(job: &Job) -> Result<Option<RunResult<'_>>, Failure> {
    let Some(summary) = asn_report::read::<Summary>(&job.dir.join("summary.json")).map_err(crate::input)? else {
        return Ok(None);
    };
    // A run whose monitor died has a summary but no P_k over time: its curve is left out, said so.
    let pk_csv = job.dir.join("pk.csv");
    let text = std::fs::read_to_string(&pk_csv).unwrap_or_else(|e| {
        tracing::warn!("{}: {e}; this run is left out of pk.png", pk_csv.display());
        String::new()
    });
    let mut by_t: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if let (Some(t), Some(pk)) = (
            f.first().and_then(|t| t.parse::<f64>().ok()),
            f.get(2).and_then(|p| p.parse::<f64>().ok()),
        ) {
            let e = by_t.entry((t * 1000.0).round() as u64).or_default();
            e.0 += pk;
            e.1 += 1;
        }
    }
    let pk = by_t
        .into_iter()
        .map(|(t, (s, n))| (t as f64 / 1000.0, s / n as f64))
        .collect();
    Ok(Some(RunResult { job, summary, pk }))
}

/// Every leaf of a JSON value under a dotted name; arrays stay JSON text.
fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, x, out);
            }
        }
        Value::Null => {
            out.insert(prefix.to_string(), String::new());
        }
        Value::String(s) => {
            out.insert(prefix.to_string(), s.clone());
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv(runs: &[RunResult]) -> String {
    let rows: Vec<BTreeMap<String, String>> = runs
        .iter()
        .map(|r| {
            let mut m = BTreeMap::new();
            flatten("", &serde_json::to_value(&r.summary).unwrap_or(Value::Null), &mut m);
            m
        })
        .collect();
    let mut columns: Vec<String> = rows.iter().flat_map(|m| m.keys().cloned()).collect();
    columns.sort();
    columns.dedup();
    let mut text = String::from("scenario,seed");
    for c in &columns {
        text.push(',');
        text.push_str(&csv_field(c));
    }
    text.push('\n');
    for (r, m) in runs.iter().zip(&rows) {
        let _ = write!(text, "{},{}", csv_field(&r.job.label), r.job.seed);
        for c in &columns {
            text.push(',');
            text.push_str(&csv_field(m.get(c).map_or("", String::as_str)));
        }
        text.push('\n');
    }
    text
}

/// Whether a cell's runs all end alike: the same final P_k and the same detection, to the bit. Then
/// the seeds did not vary what they should (robots' starts, the person), and no difference between
/// cells can be told from noise.
fn alike(runs: &[&RunResult]) -> bool {
    runs.len() > 1
        && runs.windows(2).all(|w| {
            let (a, b) = (&w[0].summary, &w[1].summary);
            a.pk_final.map(f64::to_bits) == b.pk_final.map(f64::to_bits)
                && a.detection_time_s.map(f64::to_bits) == b.detection_time_s.map(f64::to_bits)
        })
}

/// What eval.md and the terminal say of a cell whose runs do not differ.
pub const ALIKE_WARNING: &str = "the runs of this cell do not differ";

/// P_k at `t`: the last value at or before it.
fn pk_at(pk: &[(f64, f64)], t: f64) -> Option<f64> {
    pk.iter().take_while(|p| p.0 <= t + 1e-9).last().map(|p| p.1)
}

fn fmt(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

pub fn write(
    out: &Path,
    labels: &[String],
    seeds: &[u64],
    jobs: &[Job],
    durations: &[f64],
    times: &[f64],
) -> Result<(), Failure> {
    let mut runs: Vec<RunResult> = Vec::new();
    for job in jobs {
        runs.extend(read_run(job)?);
    }
    asn_runtime::output::write_atomic(&out.join("eval.csv"), csv(&runs).as_bytes())?;
    fn of<'a, 'b>(runs: &'a [RunResult<'b>], label: &'a str) -> impl Iterator<Item = &'a RunResult<'b>> {
        runs.iter().filter(move |r| r.job.label == label)
    }
    let mut md = String::new();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let _ = writeln!(md, "# asn eval\n\n`asn {}`\n", args.join(" "));
    let _ = writeln!(
        md,
        "{} runs of {} scenario(s) over seeds {}; every run a lockstep `asn run` (folders in `runs/`, one row each in `eval.csv`).\n",
        runs.len(),
        labels.len(),
        seed_text(seeds)
    );
    let head: String = times.iter().map(|t| format!(" P_k at {t:.0} s |")).collect();
    let _ = writeln!(
        md,
        "| scenario | runs | final P_k: mean | 95% interval (t) | min | max |{head} detected | median time to detection (Kaplan–Meier) | mean time to detection (restricted to the run) | contacts per run (robot–robot, –wall, –person) |"
    );
    let _ = writeln!(
        md,
        "|---|---|---|---|---|---|{}---|---|---|---|",
        "---|".repeat(times.len())
    );
    let mut curves = Vec::new();
    let mut kms = Vec::new();
    for (label, &horizon) in labels.iter().zip(durations) {
        let pks: Vec<f64> = of(&runs, label).filter_map(|r| r.summary.pk_final).collect();
        let (m, h) = stats::mean_ci(&pks);
        let lo = pks.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = pks.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let at: String = times
            .iter()
            .map(|&t| {
                let v: Vec<f64> = of(&runs, label).filter_map(|r| pk_at(&r.pk, t)).collect();
                format!(" {} |", fmt(stats::mean_ci(&v).0, 3))
            })
            .collect();
        let ttd: Vec<Option<f64>> = of(&runs, label)
            .map(|r| r.summary.detected.then_some(r.summary.detection_time_s).flatten())
            .collect();
        let km = KaplanMeier::new(&ttd, horizon);
        let coll: Vec<f64> = of(&runs, label)
            .filter_map(|r| {
                let c = r.summary.collisions.as_ref()?;
                Some((c.robot_robot + c.robot_wall + c.robot_person) as f64)
            })
            .collect();
        let _ = writeln!(
            md,
            "| {label} | {} | {} | ± {} | {} | {} |{at} {}/{} ({:.0}%) | {} | {} s | {} |",
            pks.len(),
            fmt(m, 4),
            fmt(h, 4),
            fmt(lo, 4),
            fmt(hi, 4),
            km.events,
            km.runs,
            100.0 * km.rate(),
            km.median().map_or("not reached".into(), |t| format!("{t:.0} s")),
            fmt(km.restricted_mean(), 0),
            fmt(stats::mean_ci(&coll).0, 1),
        );
        curves.push(band(of(&runs, label).map(|r| r.pk.as_slice()).collect()));
        kms.push(km);
    }
    // What the searches cost: every process of a run, start-up included.
    let _ = writeln!(
        md,
        "\n| scenario | CPU-seconds per search (all processes): mean | 95% interval (t) | wall ms a cycle: mean |\n|---|---|---|---|"
    );
    for label in labels {
        let cpu: Vec<f64> = of(&runs, label).map(|r| r.summary.cpu_s).filter(|c| *c > 0.0).collect();
        let wall: Vec<f64> = of(&runs, label)
            .map(|r| r.summary.wall_ms_per_cycle)
            .filter(|w| *w > 0.0)
            .collect();
        let (m, h) = stats::mean_ci(&cpu);
        let _ = writeln!(
            md,
            "| {label} | {} | ± {} | {} |",
            fmt(m, 3),
            fmt(h, 3),
            fmt(stats::mean_ci(&wall).0, 2)
        );
    }
    let alike_cells: Vec<&String> = labels
        .iter()
        .filter(|l| alike(&of(&runs, l).collect::<Vec<_>>()))
        .collect();
    for label in &alike_cells {
        let line = format!(
            "`{label}`: {ALIKE_WARNING} (every seed gave the same final P_k and detection): the seeds \
             varied nothing that matters; `--robots N` places the robots from the seed, and a person \
             with no fixed start starts where the seed draws it"
        );
        asn_runtime::errln!("warning: {}", line.replace('`', ""));
        let _ = writeln!(
            md,
            "\n**Warning**: {line}. No difference to this cell is called larger than its noise."
        );
    }
    if let Some(base) = labels.first()
        && labels.len() > 1
    {
        let _ = writeln!(
            md,
            "\nPaired against `{base}` (the same seeds, so the same person and starts): the mean of the paired differences of final P_k, with a percentile bootstrap 95% interval ({} resamples of the pairs). A difference is larger than its noise when its interval leaves out 0.\n",
            stats::BOOTSTRAP_RESAMPLES
        );
        let _ = writeln!(
            md,
            "| scenario | pairs | difference in final P_k | 95% interval | larger than its noise |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|");
        let by_seed = |label: &str| -> BTreeMap<u64, f64> {
            of(&runs, label)
                .filter_map(|r| Some((r.job.seed, r.summary.pk_final?)))
                .collect()
        };
        let a = by_seed(base);
        for label in &labels[1..] {
            let b = by_seed(label);
            let (xs, ys): (Vec<f64>, Vec<f64>) = a.iter().filter_map(|(s, x)| Some((*x, *b.get(s)?))).unzip();
            let (d, lo, hi) = stats::paired_bootstrap(&xs, &ys);
            let verdict = if alike_cells.contains(&base) || alike_cells.contains(&label) {
                "not told: a cell's runs do not differ"
            } else if lo > 0.0 || hi < 0.0 {
                "yes"
            } else {
                "no"
            };
            let _ = writeln!(
                md,
                "| {label} | {} | {} | [{}, {}] | {verdict} |",
                xs.len(),
                fmt(d, 4),
                fmt(lo, 4),
                fmt(hi, 4)
            );
        }
    }
    let _ = writeln!(
        md,
        "\nRuns that never detect are censored at the run's end: the median is the Kaplan–Meier one (\"not reached\" when fewer than half detect), and the mean is the area under the survival curve up to the run's end. `pk.png`: the mean over seeds, with a band from the 10th to the 90th percentile; `detection.png`: the share of runs that detected by each time."
    );
    asn_runtime::output::write_atomic(&out.join("eval.md"), md.as_bytes())?;
    let names: Vec<String> = labels.to_vec();
    asn_monitor::pictures::bands(
        &out.join("pk.png"),
        "P_k over seeds (mean, 10th–90th percentile)",
        "P_k",
        &names,
        &curves,
    )?;
    let cdfs: Vec<Vec<(f64, f64)>> = kms
        .iter()
        .map(|km| {
            let mut pts = Vec::new();
            for w in km.steps.windows(2) {
                pts.push((w[1].0, 1.0 - w[0].1));
                pts.push((w[1].0, 1.0 - w[1].1));
            }
            let last = km.steps.last().map_or(1.0, |s| s.1);
            pts.insert(0, (0.0, 0.0));
            pts.push((km.horizon, 1.0 - last));
            pts
        })
        .collect();
    asn_monitor::pictures::curves(
        &out.join("detection.png"),
        "Share of runs that detected the person (Kaplan–Meier)",
        "detected",
        &names,
        &cdfs,
        None,
        &Default::default(),
    )?;
    Ok(())
}

/// Mean, 10th and 90th percentile over runs at each time the runs share.
fn band(runs: Vec<&[(f64, f64)]>) -> Vec<(f64, f64, f64, f64)> {
    let mut by_t: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for r in &runs {
        for &(t, v) in r.iter() {
            by_t.entry((t * 1000.0).round() as u64).or_default().push(v);
        }
    }
    by_t.into_iter()
        .filter(|(_, v)| v.len() == runs.len())
        .map(|(t, v)| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (t as f64 / 1000.0, m, stats::quantile(&v, 0.1), stats::quantile(&v, 0.9))
        })
        .collect()
}

fn seed_text(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(a), Some(b)) if (b - a) as usize + 1 == seeds.len() => format!("{a}–{b}"),
        _ => seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","),
    }
}
