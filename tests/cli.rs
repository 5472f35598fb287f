//! The command line as a user meets it: messages and their levels, each process's log file, folders
//! of runs started together.

use std::process::Stdio;

mod common;
use common::{asn, assert_no_children_left, out_dir, run};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).to_string()
}

#[test]
fn every_process_keeps_a_log_and_quiet_keeps_progress_off_the_terminal_only() {
    let dir = out_dir("cli-logs");
    let normal = run(&["configs/acfr.toml", "--duration", "12"], &dir);
    let stdout = text(&normal.stdout);
    assert!(stdout.contains("[monitor] t =     6 s"), "{stdout}");
    for name in ["sim", "hornet", "mozzy", "dragonfly", "monitor"] {
        assert!(
            dir.join("logs").join(format!("{name}.log")).is_file(),
            "no log of {name}"
        );
    }
    let monitor_log = std::fs::read_to_string(dir.join("logs/monitor.log")).unwrap_or_default();
    // Stamped with the wall clock, without the terminal's prefix.
    let line = monitor_log
        .lines()
        .find(|l| l.contains("t =     6 s"))
        .unwrap_or_default();
    assert!(line.starts_with('[') && !line.contains("[monitor]"), "{monitor_log}");

    let quiet_dir = out_dir("cli-quiet");
    let quiet = asn()
        .args(["-q", "run", "configs/acfr.toml", "--duration", "12", "--out"])
        .arg(&quiet_dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(quiet.status.success(), "{}", text(&quiet.stderr));
    let stdout = text(&quiet.stdout);
    assert!(!stdout.contains("[monitor]"), "{stdout}");
    // The figures are the command's output, not messages: they stay.
    assert!(stdout.contains("P_k (hub) at the end"), "{stdout}");
    let quiet_log = std::fs::read_to_string(quiet_dir.join("logs/monitor.log")).unwrap_or_default();
    assert!(quiet_log.contains("t =     6 s"), "{quiet_log}");
    assert_no_children_left(&dir);
    assert_no_children_left(&quiet_dir);
}

#[test]
fn verbose_shows_the_children_debug_messages() {
    let dir = out_dir("cli-verbose");
    let out = asn()
        .args(["run", "configs/acfr.toml", "--duration", "2", "-v", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("[hornet] debug: start-up:"), "{stdout}");
    // RUST_LOG chooses instead when set.
    let dir = out_dir("cli-rust-log");
    let out = asn()
        .env("RUST_LOG", "error")
        .args(["run", "configs/acfr.toml", "--duration", "2", "-v", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!text(&out.stdout).contains("debug:"), "{}", text(&out.stdout));
    assert!(!text(&out.stdout).contains("[monitor] t ="), "{}", text(&out.stdout));
}

#[test]
fn runs_started_in_the_same_second_get_folders_of_their_own() {
    let cwd = out_dir("cli-same-second");
    std::fs::create_dir_all(&cwd).unwrap_or_else(|e| panic!("{e}"));
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr.toml");
    let start = || {
        asn()
            .current_dir(&cwd)
            .arg("run")
            .arg(&scenario)
            .args(["--duration", "3"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let (a, b) = (start(), start());
    for child in [a, b] {
        let out = child.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
        assert!(out.status.success(), "{}", text(&out.stderr));
    }
    let mut folders: Vec<_> = std::fs::read_dir(cwd.join("runs"))
        .unwrap_or_else(|e| panic!("{e}"))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    folders.sort();
    assert_eq!(folders.len(), 2, "{folders:?}");
    for f in &folders {
        assert!(f.join("summary.json").is_file(), "{} has no summary", f.display());
    }
}
