//! The small commands and the names that moved: `asn check`, `asn map`'s refusal to overwrite,
//! `asn stress`'s old `--scenario` flag.

mod common;
use common::{asn, out_dir};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).to_string()
}

#[test]
fn check_accepts_a_good_scenario_and_starts_and_writes_nothing() {
    let dir = out_dir("check-ok");
    let out = asn()
        .args(["check", "configs/acfr.toml", "--robots", "4", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("a valid scenario"), "{}", text(&out.stdout));
    assert!(text(&out.stdout).contains("4 robots"), "{}", text(&out.stdout));
    assert!(!dir.exists(), "asn check wrote {}", dir.display());
}

#[test]
fn check_refuses_what_run_refuses_with_the_same_line_and_code() {
    let dir = out_dir("check-bad");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let bad = common::scenario_in(&dir, "bad.toml", |s| s.replace("duration_s = 231", "duration_s = -1"));
    let bad = bad.to_string_lossy().to_string();
    for args in [
        vec![bad.as_str()],
        vec!["configs/acfr.toml", "--robots", "0"],
        vec!["configs/acfr.toml", "--map", "configs/maps/none.yaml"],
    ] {
        let check = asn()
            .arg("check")
            .args(&args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let run = asn()
            .arg("run")
            .args(&args)
            .arg("--out")
            .arg(dir.join("never"))
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(check.status.code(), Some(2), "{args:?}: {}", text(&check.stderr));
        assert_eq!(check.status.code(), run.status.code(), "{args:?}");
        assert_eq!(text(&check.stderr), text(&run.stderr), "{args:?}");
        assert_eq!(
            text(&check.stderr).lines().count(),
            1,
            "{args:?}: {}",
            text(&check.stderr)
        );
    }
    assert!(!dir.join("never").exists());
}

#[test]
fn map_writes_where_told_and_replaces_a_file_only_with_force() {
    let dir = out_dir("map-force");
    let yaml = dir.join("floor.yaml");
    let office = |extra: &[&str]| {
        asn()
            .args([
                "map", "office", "--width", "20", "--height", "15", "--rooms", "4", "--out",
            ])
            .arg(&yaml)
            .args(extra)
            .output()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    assert!(office(&[]).status.success());
    let pgm = std::fs::read(dir.join("floor.pgm")).unwrap_or_default();
    assert!(pgm.starts_with(b"P5"), "no PGM beside the YAML");
    std::fs::write(&yaml, "kept").unwrap_or_else(|e| panic!("{e}"));

    let again = office(&["--seed", "2"]);
    assert_eq!(again.status.code(), Some(2), "{}", text(&again.stderr));
    assert!(text(&again.stderr).contains("--force"), "{}", text(&again.stderr));
    assert_eq!(std::fs::read_to_string(&yaml).unwrap_or_default(), "kept");

    assert!(office(&["--seed", "2", "--force"]).status.success());
    assert!(
        std::fs::read_to_string(&yaml)
            .unwrap_or_default()
            .contains("resolution")
    );

    // No default output: a tracked map is never written by accident.
    let none = asn().args(["map", "acfr"]).output().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(none.status.code(), Some(2));
}

#[test]
fn stress_takes_its_scenario_as_run_does_and_the_old_flag_with_a_warning() {
    // A grid too fine is refused after the scenario is read: the command ends before any process.
    let new = asn()
        .args(["stress", "configs/acfr.toml", "--nodes", "3", "--grid-res", "1e-6"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let old = asn()
        .args([
            "stress",
            "--scenario",
            "configs/acfr.toml",
            "--nodes",
            "3",
            "--grid-res",
            "1e-6",
        ])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(new.status.code(), Some(2), "{}", text(&new.stderr));
    assert_eq!(old.status.code(), Some(2), "{}", text(&old.stderr));
    assert!(!text(&new.stderr).contains("asn stress FILE"), "{}", text(&new.stderr));
    assert!(
        text(&old.stderr).contains("is now `asn stress FILE`"),
        "{}",
        text(&old.stderr)
    );
    assert!(text(&old.stderr).contains("--grid-res"), "{}", text(&old.stderr));
}

#[test]
fn the_example_scenario_checks_and_runs() {
    let check = asn()
        .args(["check", "examples/own-scenario.toml"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(check.status.success(), "{}", text(&check.stderr));
    let dir = out_dir("own-scenario");
    common::run(&["examples/own-scenario.toml", "--duration", "20"], &dir);
    let s = common::summary(&dir);
    assert_eq!(s.robots, 3);
    assert!(s.pk_final.is_some_and(|p| p > 0.0 && p < 1.0), "{:?}", s.pk_final);
}

#[test]
fn a_fifo_given_as_the_scenario_or_the_map_is_refused_at_once() {
    let dir = out_dir("fifo");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let fifo = dir.join("x.toml");
    nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::S_IRWXU).unwrap_or_else(|e| panic!("{e}"));
    let map = dir.join("m.yaml");
    nix::unistd::mkfifo(&map, nix::sys::stat::Mode::S_IRWXU).unwrap_or_else(|e| panic!("{e}"));
    for args in [
        vec![fifo.to_string_lossy().to_string()],
        vec![
            "configs/acfr.toml".into(),
            "--map".into(),
            map.to_string_lossy().to_string(),
        ],
    ] {
        // Nobody opens the FIFOs' other end: a blocking open would never return.
        let mut child = asn()
            .arg("check")
            .args(&args)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"));
        let t0 = std::time::Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap_or_else(|e| panic!("{e}")) {
                break Some(s);
            }
            if t0.elapsed() > std::time::Duration::from_secs(60) {
                let _ = child.kill();
                break None;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        let err = child.wait_with_output().map(|o| text(&o.stderr)).unwrap_or_default();
        assert_eq!(status.and_then(|s| s.code()), Some(2), "{args:?}: {err}");
        assert!(err.contains("not a regular file"), "{args:?}: {err}");
    }
}

#[test]
fn a_live_view_address_of_another_machine_is_refused_before_anything_starts() {
    let dir = out_dir("live-far");
    for cmd in ["check", "run"] {
        let out = asn()
            .args([cmd, "configs/acfr.toml", "--live-addr", "192.0.2.1:8765", "--out"])
            .arg(&dir)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {err}");
        assert!(
            err.contains("cannot listen there") && err.lines().count() == 1,
            "{cmd}: {err}"
        );
    }
    assert!(!dir.exists());
}

#[test]
fn a_plaintext_link_beyond_loopback_is_refused_unless_asked_for() {
    let dir = out_dir("plaintext");
    // 192.0.2.0/24 is for documentation: nothing is ever sent there.
    let node = |extra: &[&str]| {
        asn()
            .args([
                "node",
                "--config",
                "configs/acfr.toml",
                "--run",
                "asn-test/plaintext",
                "--name",
                "hornet",
            ])
            .args(["--connect", "tcp/192.0.2.7:7447", "--out"])
            .arg(&dir)
            .args(extra)
            .output()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let out = node(&[]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("plaintext") && err.contains("--insecure-plaintext"),
        "{err}"
    );
    assert!(err.lines().count() == 1, "{err}");
}
