//! Helpers for the tests that run `asn` as a user would: real processes over iceoryx2, each run with
//! its own service prefix (the launcher derives it from its pid) and its own output folder.
#![allow(dead_code)]

pub mod peer;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use asn_monitor::MonitorReport;
use asn_onboard::NodeReport;
use asn_report::summary::LatencyReport;
use asn_report::{StressReport, Summary};
use asn_sim::process::SimReport;
use serde::de::DeserializeOwned;
use serde_json::Value;

pub fn asn() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_asn"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// A test's folder under the temporary directory: removed when the test passes, kept for a look
/// when it fails.
pub struct TestDir(PathBuf);

impl std::ops::Deref for TestDir {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TestDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

pub fn out_dir(name: &str) -> TestDir {
    let d = std::env::temp_dir().join(format!("asn-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    TestDir(d)
}

/// A report asn wrote, read as asn reads it (`asn_report::read`): panics naming the file when it was
/// not written or is not such a report.
pub fn report<T: DeserializeOwned>(path: &Path) -> T {
    match asn_report::read::<T>(path) {
        Ok(Some(r)) => r,
        Ok(None) => panic!("{}: not written", path.display()),
        Err(e) => panic!("{e}"),
    }
}

/// `summary.json` of the run in `dir`.
pub fn summary(dir: &Path) -> Summary {
    report(&dir.join("summary.json"))
}

/// `latency.json` of the run in `dir`.
pub fn latency(dir: &Path) -> LatencyReport {
    report(&dir.join("latency.json"))
}

/// `stress.json` of the stress run in `dir`.
pub fn stress(dir: &Path) -> StressReport {
    report(&dir.join("stress.json"))
}

/// `nodes/<name>.json` of the run in `dir`.
pub fn node(dir: &Path, name: &str) -> NodeReport {
    report(&dir.join("nodes").join(format!("{name}.json")))
}

/// `sim.json` of the run in `dir`.
pub fn sim(dir: &Path) -> SimReport {
    report(&dir.join("sim.json"))
}

/// `monitor.json` of the run in `dir`.
pub fn monitor(dir: &Path) -> MonitorReport {
    report(&dir.join("monitor.json"))
}

/// A JSON file as it is, untyped: only for tests that look at the file itself (its keys, its nulls,
/// that it is whole), never to read a report's figures.
pub fn raw_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A report as JSON, to compare two whole reports whose types have no `PartialEq`.
pub fn as_json<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or_else(|e| panic!("{e}"))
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
            terminate(child);
            panic!("the process did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Ends `child` as a user would: SIGTERM, so that an asn launcher stops and reaps its own children
/// (a SIGKILL would leave them running), then SIGKILL if it is still there after 10 s.
pub fn terminate(child: &mut std::process::Child) {
    if child.try_wait().ok().flatten().is_some() {
        return;
    }
    signal(child.id() as i32, "TERM");
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_secs(10) {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Children that are ended (`terminate`) if the test fails before it waited for them: a panic
/// must not leave a team of launchers waiting for peers that will never come.
pub struct Children(pub Vec<(PathBuf, std::process::Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            terminate(c);
        }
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

/// Whether this test may go on: it needs `what`, and `there` says whether it is here. When it is not,
/// one line says what is missing and how to get it, and the test skips; under CI (`CI` set, as
/// `.ci/run` runs), which installs everything, a skip is a failure instead.
pub fn needs(what: &str, there: bool, how: &str) -> bool {
    if there {
        return true;
    }
    let line = format!("skipped: this test needs {what}: {how}");
    if std::env::var_os("CI").is_some_and(|v| !v.is_empty() && v != "false") {
        panic!("{line} (under CI no test may skip)");
    }
    eprintln!("{line}");
    false
}

pub fn is_root() -> bool {
    nix::unistd::geteuid().is_root()
}
