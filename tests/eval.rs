//! `asn eval` as a user runs it: two planners, three seeds, short runs; its CSV, its tables, its
//! pictures, and a second call that finds every run done.

use std::path::Path;

mod common;
use common::{asn, assert_no_children_left, out_dir};

fn eval(dir: &Path) -> std::process::Output {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    asn()
        .arg("eval")
        .arg(root.join("configs/acfr.toml"))
        .arg(root.join("configs/acfr-one-step.toml"))
        .args([
            "--seeds",
            "1-3",
            "--robots",
            "3",
            "--duration",
            "30",
            "--jobs",
            "2",
            "--times",
            "10,30",
        ])
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn two_planners_over_three_seeds_give_a_row_per_run_a_table_and_pictures() {
    let dir = out_dir("eval");
    let out = eval(&dir);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("6 runs, 0 already done"), "{text}");
    assert!(text.contains("[eval] 6/6"), "{text}");

    let csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 7, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    for col in [
        "scenario",
        "seed",
        "pk_final",
        "detected",
        "faults.tree_changes",
        "cycle_ms.p99",
    ] {
        assert!(header.contains(&col), "no column {col}: {}", lines[0]);
    }
    let pk = header.iter().position(|c| *c == "pk_final").unwrap_or(0);
    let mut rows: Vec<(String, u64, f64)> = lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].to_string(),
                f[1].parse().unwrap_or(0),
                f[pk].parse().unwrap_or(f64::NAN),
            )
        })
        .collect();
    rows.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
    let seeds: Vec<(&str, u64)> = rows.iter().map(|r| (r.0.as_str(), r.1)).collect();
    assert_eq!(
        seeds,
        [
            ("acfr", 1),
            ("acfr", 2),
            ("acfr", 3),
            ("acfr-one-step", 1),
            ("acfr-one-step", 2),
            ("acfr-one-step", 3)
        ]
    );
    // Each row is its run's summary.
    for (label, seed, p) in &rows {
        let s = common::summary(&dir.join(format!("runs/{label}/seed-{seed}")));
        assert_eq!(s.pk_final, Some(*p), "{label} {seed}");
        assert_eq!(s.seed, *seed);
    }

    let md = std::fs::read_to_string(dir.join("eval.md")).unwrap_or_default();
    let mean = |label: &str| {
        let v: Vec<f64> = rows.iter().filter(|r| r.0 == label).map(|r| r.2).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    for label in ["acfr", "acfr-one-step"] {
        let row = md
            .lines()
            .find(|l| l.starts_with(&format!("| {label} | 3 |")))
            .unwrap_or_else(|| panic!("no row for {label}:\n{md}"));
        assert!(row.contains(&format!("{:.4}", mean(label))), "{row}");
    }
    assert!(md.contains("P_k at 10 s") && md.contains("P_k at 30 s"), "{md}");
    assert!(md.contains("Kaplan–Meier") && md.contains("bootstrap"), "{md}");
    // Placed from the seed, the runs differ: no warning.
    assert!(!md.contains("do not differ"), "{md}");
    let paired_table = md.split("difference in final P_k").nth(1).unwrap_or_default();
    let paired = paired_table
        .lines()
        .find(|l| l.starts_with("| acfr-one-step | 3 | "))
        .unwrap_or_else(|| panic!("no paired row:\n{md}"));
    assert!(
        paired.contains(&format!("{:.4}", mean("acfr-one-step") - mean("acfr"))),
        "{paired}"
    );
    for png in ["pk.png", "detection.png"] {
        let bytes = std::fs::read(dir.join(png)).unwrap_or_default();
        assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "{png}");
    }

    // Resumed: nothing is run again, and the tables are the same.
    let again = eval(&dir);
    let text = String::from_utf8_lossy(&again.stdout).to_string();
    assert!(
        again.status.success() && text.contains("6 runs, 6 already done"),
        "{text}"
    );
    assert!(!text.contains("[eval] 1/"), "{text}");
    assert_eq!(std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default(), csv);

    // A run written by another layout of the reports is not mixed in: the resume is refused.
    let one = dir.join("runs/acfr/seed-2/summary.json");
    let text = std::fs::read_to_string(&one).unwrap_or_default();
    let older = text.replacen(
        &format!("\"schema_version\": {}", asn_report::SCHEMA_VERSION),
        "\"schema_version\": 0",
        1,
    );
    assert_ne!(older, text, "no schema_version in {}", one.display());
    std::fs::write(&one, older).unwrap_or_else(|e| panic!("{e}"));
    let refused = eval(&dir);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("schema_version 0") && err.contains("seed-2"), "{err}");
    assert_no_children_left(&dir);
}

#[test]
fn a_cell_whose_runs_do_not_differ_is_said_so_and_no_difference_is_called_significant() {
    // No --robots and the paper's fixed person: the seed changes nothing that shows in P_k.
    let dir = out_dir("eval-alike");
    let out = asn()
        .arg("eval")
        .args([
            "configs/acfr.toml",
            "configs/acfr-one-step.toml",
            "--seeds",
            "1-3",
            "--duration",
            "8",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    let md = std::fs::read_to_string(dir.join("eval.md")).unwrap_or_default();
    let pks = |label: &str| -> Vec<Option<f64>> {
        (1..=3)
            .map(|seed| common::summary(&dir.join(format!("runs/{label}/seed-{seed}"))).pk_final)
            .collect()
    };
    let (a, b) = (pks("acfr"), pks("acfr-one-step"));
    assert!(
        a.windows(2).all(|w| w[0] == w[1]) && b.windows(2).all(|w| w[0] == w[1]),
        "{a:?} {b:?}"
    );
    assert!(err.contains("the runs of this cell do not differ"), "{err}");
    assert!(md.contains("the runs of this cell do not differ"), "{md}");
    let paired = md.split("difference in final P_k").nth(1).unwrap_or_default();
    assert!(!paired.contains("| yes |"), "{md}");
    assert!(paired.contains("not told"), "{md}");
    assert_no_children_left(&dir);
}

#[test]
fn bad_seeds_and_unknown_scenarios_are_refused_in_one_line() {
    let dir = out_dir("eval-bad");
    for (args, says) in [
        (vec!["configs/acfr.toml", "--seeds", "1..20"], "--seeds: `1..20`"),
        (vec!["configs/nope.toml"], "nope.toml"),
    ] {
        let out = asn()
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg("eval")
            .args(&args)
            .arg("--out")
            .arg(&dir)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(says), "{err}");
    }
}
