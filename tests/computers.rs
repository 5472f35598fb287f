//! The README's team on three computers, run as written: three network namespaces that the test
//! makes (joined by a bridge in a fourth, removed at the end), each with the README's address, its
//! own /dev/shm and iceoryx2 folder, and only its own keys.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod common;
use common::{is_root, out_dir};

/// One command of the README's block, and the address of the computer it runs on (None: the
/// computer that keeps the authority).
struct Step {
    on: Option<String>,
    args: Vec<String>,
}

/// The `sh` block after "A team on three computers" in the README.
fn readme_steps() -> Vec<Step> {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap_or_default();
    let from = readme
        .find("A team on three computers")
        .unwrap_or_else(|| panic!("README: no three-computer team"));
    let block = readme[from..]
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .unwrap_or_default();
    let mut on = None;
    let mut steps = Vec::new();
    for line in block.lines() {
        if let Some(c) = line.strip_prefix("# on ") {
            on = c.split([' ', ',']).next().map(String::from);
            continue;
        }
        let command = line.split('#').next().unwrap_or_default();
        let mut words = command.split_whitespace().map(String::from);
        if words.next().as_deref() == Some("asn") {
            steps.push(Step {
                on: on.clone(),
                args: words.collect(),
            });
        }
    }
    steps
}

/// The test's namespaces: `asnt-<pid>-<test>-lan` holds the bridge, `…-<k>` a computer each.
struct Lan {
    names: Vec<String>,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("ip: {e}"));
    assert!(
        out.status.success(),
        "ip {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Lan {
    /// The test's namespaces, named `asnt-<pid>-<test>-…` (the tests of this file run at once).
    fn new(test: &str, addresses: &[String]) -> Self {
        let tag = format!("asnt-{}-{test}", std::process::id());
        let bridge = format!("{tag}-lan");
        let mut lan = Lan {
            names: vec![bridge.clone()],
        };
        ip(&["netns", "add", &bridge]);
        ip(&["-n", &bridge, "link", "add", "br0", "type", "bridge"]);
        ip(&["-n", &bridge, "link", "set", "br0", "up"]);
        for (k, a) in addresses.iter().enumerate() {
            let ns = format!("{tag}-{k}");
            ip(&["netns", "add", &ns]);
            lan.names.push(ns.clone());
            let end = format!("c{k}");
            ip(&[
                "-n", &bridge, "link", "add", &end, "type", "veth", "peer", "name", "eth0", "netns", &ns,
            ]);
            ip(&["-n", &bridge, "link", "set", &end, "master", "br0"]);
            ip(&["-n", &bridge, "link", "set", &end, "up"]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
            ip(&["-n", &ns, "addr", "add", &format!("{a}/24"), "dev", "eth0"]);
            ip(&["-n", &ns, "link", "set", "eth0", "up"]);
        }
        lan
    }
}

impl Drop for Lan {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

/// A computer's folder: the checkout's configs, and only the keys it is handed.
fn computer_dir(root: &Path, name: &str, keys_from: &Path, own: &[&str]) -> PathBuf {
    let dir = root.join(name);
    std::fs::create_dir_all(dir.join("keys")).unwrap_or_else(|e| panic!("{e}"));
    std::os::unix::fs::symlink(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs"),
        dir.join("configs"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut files = vec!["ca.pem".to_string()];
    files.extend(own.iter().flat_map(|p| [format!("{p}.pem"), format!("{p}.key")]));
    for f in files {
        std::fs::copy(keys_from.join(&f), dir.join("keys").join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    dir
}

/// Starts `asn ARGS` in namespace `ns`, in `dir`, with a /dev/shm and an iceoryx2 folder of its own.
fn start(ns: &str, dir: &Path, args: &[String]) -> Child {
    let asn = std::iter::once(env!("CARGO_BIN_EXE_asn").to_string()).chain(args.iter().cloned());
    start_in(ns, dir, "", &asn.collect::<Vec<_>>())
}

/// Starts `argv` in namespace `ns` as `start` does, after the shell commands `setup`.
fn start_in(ns: &str, dir: &Path, setup: &str, argv: &[String]) -> Child {
    Command::new("ip")
        .args([
            "netns",
            "exec",
            ns,
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
        ])
        .arg(format!("mount -t tmpfs tmpfs /dev/shm && {setup} exec \"$@\""))
        .arg("sh")
        .args(argv)
        .current_dir(dir)
        .env("HOME", dir)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("ASN_IPC_DIR")
        .env_remove("ASN_IPC_PREFIX")
        .stdout(console(dir))
        .stderr(console(dir))
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"))
}

/// What a computer's command printed, kept in its folder.
fn console(dir: &Path) -> Stdio {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("console.txt"))
        .map(Stdio::from)
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_readmes_three_computers_finish_a_search_and_agree() {
    if !common::needs(
        "root and iproute2 for network namespaces",
        is_root() && Command::new("ip").arg("-V").output().is_ok(),
        "run the tests as root after `apt-get install iproute2`",
    ) {
        return;
    }
    let steps = readme_steps();
    let root = out_dir("three-computers");
    std::fs::create_dir_all(&root).unwrap_or_else(|e| panic!("{e}"));
    let keeper = root.join("keeper");
    std::fs::create_dir_all(&keeper).unwrap_or_else(|e| panic!("{e}"));
    std::os::unix::fs::symlink(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs"),
        keeper.join("configs"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    // The keeper runs `asn keys` where ca.key stays.
    let keys_step = steps
        .iter()
        .find(|s| s.on.is_none() && s.args.first().map(String::as_str) == Some("keys"))
        .unwrap_or_else(|| panic!("README: no `asn keys` line before the computers"));
    let made = Command::new(env!("CARGO_BIN_EXE_asn"))
        .args(&keys_step.args)
        .current_dir(&keeper)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let robots: Vec<&Step> = steps
        .iter()
        .filter(|s| s.on.is_some() && s.args.first().map(String::as_str) == Some("robot"))
        .collect();
    assert_eq!(robots.len(), 3, "the README's block has three computers");
    let addresses: Vec<String> = robots.iter().filter_map(|s| s.on.clone()).collect();
    let lan = Lan::new("readme", &addresses);
    // Which participants each computer runs, by the scenario's [computers] table.
    let scenario = asn_world::scenario::Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/three-computers.toml"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<String> = scenario.robots.iter().map(|r| r.name.clone()).collect();
    let at = |addr: &str| -> Vec<String> {
        ["sim", "monitor"]
            .into_iter()
            .map(String::from)
            .chain(names.iter().cloned())
            .filter(|p| {
                scenario
                    .computers
                    .endpoint(p, &names)
                    .is_some_and(|e| e.ip().to_string() == addr)
            })
            .collect()
    };
    let mut children = common::Children(Vec::new());
    for (k, step) in robots.iter().enumerate() {
        let addr = &addresses[k];
        let own = at(addr);
        let own: Vec<&str> = own.iter().map(String::as_str).collect();
        let dir = computer_dir(&root, &format!("computer-{k}"), &keeper.join("keys"), &own);
        children
            .0
            .push((dir.clone(), start(&lan.names[k + 1], &dir, &step.args)));
    }
    let mut outs = Vec::new();
    for (dir, child) in &mut children.0 {
        let status = common::wait_or_kill(child, Duration::from_secs(300));
        let text = std::fs::read_to_string(dir.join("console.txt")).unwrap_or_default();
        assert!(status.success(), "{}: {status}\n{text}", dir.display());
        outs.push(dir.clone());
    }
    drop(lan);
    // The out folder each command named.
    let out_of = |k: usize| -> PathBuf {
        let args = &robots[k].args;
        let i = args
            .iter()
            .position(|a| a == "--out")
            .unwrap_or_else(|| panic!("no --out"));
        outs[k].join(&args[i + 1])
    };
    let s = common::summary(&out_of(0));
    assert_eq!(s.cycles, 231);
    assert_eq!(s.pk_final_per_node.len(), 3, "{:?}", s.pk_final_per_node);
    assert!(s.missing_reports.is_empty(), "{:?}", s.missing_reports);
    assert!(s.pk_spread < 0.01, "the team disagrees: {:?}", s.pk_final_per_node);
    assert!(s.pk_final.is_some_and(|p| p > 0.9), "{:?}", s.pk_final);
    assert_eq!(s.bad_messages, 0);
    // The same team on one machine, its links over Zenoh as between the computers: the same run.
    let one = root.join("one-machine");
    common::run(&["configs/three-computers.toml", "--transport", "zenoh"], &one);
    let pk = |d: &Path| std::fs::read_to_string(d.join("pk.csv")).unwrap_or_default();
    assert!(pk(&out_of(0)) == pk(&one), "pk.csv differs from the one-machine run's");
    for (k, name) in [(1, "mozzy"), (2, "dragonfly")] {
        let n = common::node(&out_of(k), name);
        assert_eq!(n.participant.executor.cycles, 231, "{name}");
        // What the robot's own computer reported is what the monitor saw of it (pk.csv keeps
        // five digits).
        let seen = s.pk_final_per_node.get(name).copied().unwrap_or(f64::NAN);
        assert!(
            (n.pk_final - seen).abs() < 1e-5,
            "{name}: {} reported, {seen} seen",
            n.pk_final
        );
        assert_eq!(n.bad_messages, 0, "{name}");
    }
}

#[test]
fn asn_robot_refuses_in_one_line_what_it_cannot_run() {
    let dir = out_dir("computers-refused");
    let emulated = common::config_in(&dir, "three-computers.toml", "emulated", |t| {
        t.replace("[network]\n", "[network]\nhosts = \"per-robot\"\n")
    });
    let cases = [
        (emulated.to_string_lossy().into_owned(), "mozzy", "network.hosts"),
        ("configs/acfr.toml".to_string(), "hornet", "no [computers] table"),
        ("configs/three-computers.toml".to_string(), "wasp", "--name wasp"),
    ];
    for (scenario, name, expected) in cases {
        let out = common::asn()
            .args(["robot", &scenario, "--name", name])
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{scenario}: {err}");
        assert!(err.contains(expected), "{scenario}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

/// The README's computers, as a `[computers]` table.
const TABLE: &str = "\n[computers]\nsim = \"192.168.50.1\"\nhornet = \"192.168.50.1\"\nmozzy = \"192.168.50.2\"\ndragonfly = \"192.168.50.3\"\n";

#[test]
fn a_real_robot_on_a_computer_of_its_own_searches_with_the_team() {
    if !common::needs(
        "root and iproute2 for network namespaces",
        is_root() && Command::new("ip").arg("-V").output().is_ok(),
        "run the tests as root after `apt-get install iproute2`",
    ) {
        return;
    }
    let Some(python) = common::peer::python() else {
        return;
    };
    let root = out_dir("computers-real");
    // configs/acfr-ros2.toml (mozzy real) for 20 s, on the README's three computers.
    let scenario = common::config_in(&root, "acfr-ros2.toml", "mixed", |t| {
        t.replace("duration_s = 231", "duration_s = 20") + TABLE
    });
    let scenario = scenario.display().to_string();
    let keeper = root.join("keeper");
    let made = common::asn()
        .args(["keys", &scenario, "--out"])
        .arg(keeper.join("keys"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let computers = [
        ("192.168.50.1", "sim", &["sim", "monitor", "hornet"][..]),
        ("192.168.50.2", "mozzy", &["mozzy"][..]),
        ("192.168.50.3", "dragonfly", &["dragonfly"][..]),
    ];
    let lan = Lan::new("real", &computers.map(|c| c.0.to_string()));
    let mut children = common::Children(Vec::new());
    for (k, (_, name, own)) in computers.iter().enumerate() {
        let dir = computer_dir(&root, &format!("computer-{k}"), &keeper.join("keys"), own);
        let asn: Vec<String> = [env!("CARGO_BIN_EXE_asn"), "robot", &scenario, "--name", name]
            .into_iter()
            .chain(["--tls", "keys", "--out", "run"])
            .map(String::from)
            .collect();
        let child = if *name == "mozzy" {
            // The robot itself, on DDS inside its computer (multicast on loopback only), as
            // tests/ros2.rs has it in the corridor.
            let setup = "ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && \
                 export CYCLONEDDS_URI='<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces></General></Domain></CycloneDDS>' &&";
            let peer = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/peer.py");
            let mut argv = vec![python.display().to_string(), peer.display().to_string()];
            argv.extend(
                [
                    "robot", "--robot", "mozzy", "--start", "5", "7", "3.14159", "--room", "1", "6.05", "15", "7.9",
                    "--rate", "10", "--out", "run", "--",
                ]
                .map(String::from),
            );
            argv.extend(asn);
            start_in(&lan.names[k + 1], &dir, setup, &argv)
        } else {
            start_in(&lan.names[k + 1], &dir, "", &asn)
        };
        children.0.push((dir, child));
    }
    let mut dirs = Vec::new();
    for (dir, child) in &mut children.0 {
        let status = common::wait_or_kill(child, Duration::from_secs(180));
        let text = std::fs::read_to_string(dir.join("console.txt")).unwrap_or_default();
        assert!(status.success(), "{}: {status}\n{text}", dir.display());
        dirs.push(dir.clone());
    }
    drop(lan);
    // What the robot saw: the driver's commands moved it.
    let console = std::fs::read_to_string(dirs[1].join("console.txt")).unwrap_or_default();
    let line = console.lines().rev().find(|l| l.starts_with('{')).unwrap_or_default();
    let seen: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {console}"));
    assert_eq!(seen["asn_exit"], 0, "{seen}");
    let end = &seen["end_pose"];
    let moved = (end[0].as_f64().unwrap_or(5.0) - 5.0).hypot(end[1].as_f64().unwrap_or(7.0) - 7.0);
    assert!(moved > 0.5, "the real robot moved {moved} m");
    let run = |k: usize| dirs[k].join("run");
    let d: asn_ros2::driver::DriverReport = common::report(&run(1).join("drivers/mozzy.json"));
    assert!(d.scans.forwarded >= 150 && d.poses.forwarded >= 150, "{d:?}");
    assert_eq!(
        d.scans.bad + d.scans.wrong_frame + d.poses.bad + d.poses.wrong_frame,
        0,
        "{d:?}"
    );
    assert_eq!(d.safety_stops + d.twists_failed + d.commands_bad, 0, "{d:?}");
    // The simulator's computer saw the whole team, and played only the simulated robots.
    let s = common::summary(&run(0));
    assert_eq!(s.pk_final_per_node.len(), 3, "{:?}", s.pk_final_per_node);
    assert!(s.missing_reports.is_empty(), "{:?}", s.missing_reports);
    assert!(s.pk_spread <= 0.02, "the team disagrees: {:?}", s.pk_final_per_node);
    assert!(
        s.pk_final_per_node.values().all(|p| *p > 0.0),
        "{:?}",
        s.pk_final_per_node
    );
    assert_eq!(s.bad_messages, 0);
    let truth = std::fs::read_to_string(run(0).join("ground_truth.csv")).unwrap_or_default();
    assert!(
        truth.contains(",hornet,") && !truth.contains(",mozzy,"),
        "{}",
        &truth[..truth.len().min(300)]
    );
    let m = common::node(&run(1), "mozzy");
    assert_eq!(m.bad_messages, 0, "{m:?}");
    let seen_pk = s.pk_final_per_node.get("mozzy").copied().unwrap_or(f64::NAN);
    assert!(
        (m.pk_final - seen_pk).abs() < 1e-5,
        "mozzy: {} reported, {seen_pk} seen",
        m.pk_final
    );
    let _ = std::fs::remove_dir_all(&root);
}
