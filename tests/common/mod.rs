//! Helpers for the tests that run `asn` as a user would: real processes over iceoryx2, each run with
//! its own service prefix (the launcher derives it from its pid) and its own output folder.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use serde_json::Value;

pub fn asn() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_asn"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("asn-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"))
}

pub fn run(args: &[&str], dir: &Path) -> Output {
    let out = asn()
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        out.status.success(),
        "asn run failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// No process of this test's run is left, whatever happened.
pub fn assert_no_children_left(dir: &Path) {
    let needle = dir.display().to_string();
    for _ in 0..50 {
        let ps = Command::new("ps")
            .args(["-eo", "pid,args"])
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let left: Vec<String> = String::from_utf8_lossy(&ps.stdout)
            .lines()
            .filter(|l| l.contains(&needle) && !l.contains("ps -eo"))
            .map(String::from)
            .collect();
        if left.is_empty() {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("processes of the run in {needle} are still running");
}

/// SIGKILLs the node process `name` of the run writing to `dir`.
pub fn kill_node_of_run(dir: &Path, name: &str) {
    let needle = format!("--name {name}");
    let ps = Command::new("ps")
        .args(["-eo", "pid,args"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let text = String::from_utf8_lossy(&ps.stdout).to_string();
    let line = text
        .lines()
        .find(|l| l.contains(&needle) && l.contains(&dir.display().to_string()))
        .unwrap_or_else(|| panic!("node {name} not found"));
    let pid: i32 = line.split_whitespace().next().and_then(|p| p.parse().ok()).unwrap_or(0);
    let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
}

/// The processes of the run writing to `dir`: (pid, role), where role is `sim`, `monitor` or the
/// robot's name; the launcher is `asn`.
pub fn processes_of_run(dir: &Path) -> Vec<(i32, String)> {
    let needle = dir.display().to_string();
    let ps = Command::new("ps")
        .args(["-eo", "pid,args"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    String::from_utf8_lossy(&ps.stdout)
        .lines()
        .filter(|l| l.contains(&needle) && l.contains(env!("CARGO_BIN_EXE_asn")))
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            let pid: i32 = f.next()?.parse().ok()?;
            let args: Vec<&str> = f.collect();
            let role = match args.get(1).copied() {
                Some("node") => {
                    let i = args.iter().position(|a| *a == "--name")?;
                    args.get(i + 1)?.to_string()
                }
                Some("sim") => "sim".into(),
                Some("monitor") => "monitor".into(),
                _ => "asn".into(),
            };
            Some((pid, role))
        })
        .collect()
}

/// Waits until the run writing to `dir` has every one of `roles` running (at most 30 s).
pub fn wait_for_roles(dir: &Path, roles: &[&str]) -> Vec<(i32, String)> {
    for _ in 0..300 {
        let p = processes_of_run(dir);
        if roles.iter().all(|r| p.iter().any(|(_, n)| n == r)) {
            return p;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("the run in {} never had all of {roles:?}", dir.display());
}

pub fn signal(pid: i32, sig: &str) {
    let _ = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status();
}

/// The scheduler state of a process (`R`, `S`, `T` stopped, …), None once it is gone.
pub fn state_of(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(')')?.1.trim().chars().next()
}

/// Waits for a child, killing it (and failing) after `limit`: a run that hangs must not hang the tests.
pub fn wait_or_kill(child: &mut std::process::Child, limit: Duration) -> std::process::ExitStatus {
    let t0 = std::time::Instant::now();
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return status;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the process did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The paper's scenario with its map path made absolute, edited by `edit`, written into `dir`.
pub fn scenario_in(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    config_in(dir, "acfr.toml", name, edit)
}

/// `configs/<config>` (an office scenario) with its map path made absolute, edited by `edit`,
/// written into `dir` as `<name>.toml`.
pub fn config_in(dir: &Path, config: &str, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(root.join("configs").join(config))
        .unwrap_or_default()
        .replace(
            "map = \"maps/acfr.yaml\"",
            &format!("map = \"{}\"", root.join("configs/maps/acfr.yaml").display()),
        );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, edit(text)).unwrap_or_else(|e| panic!("{e}"));
    path
}

/// What makes a run's robots talk across hosts: emulated hosts as root, else Zenoh on one host.
pub fn far_hosts() -> &'static [&'static str] {
    if nix::unistd::geteuid().is_root() {
        &["--hosts", "per-robot"]
    } else {
        &["--transport", "zenoh"]
    }
}
