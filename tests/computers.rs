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

/// The test's namespaces: `asnt-<pid>-lan` holds the bridge, `asnt-<pid>-<k>` a computer each.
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
    fn new(addresses: &[String]) -> Self {
        let tag = format!("asnt-{}", std::process::id());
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
        .arg("mount -t tmpfs tmpfs /dev/shm && exec \"$@\"")
        .arg("sh")
        .arg(env!("CARGO_BIN_EXE_asn"))
        .args(args)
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
    let lan = Lan::new(&addresses);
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
    let mut children = Vec::new();
    for (k, step) in robots.iter().enumerate() {
        let addr = &addresses[k];
        let own = at(addr);
        let own: Vec<&str> = own.iter().map(String::as_str).collect();
        let dir = computer_dir(&root, &format!("computer-{k}"), &keeper.join("keys"), &own);
        children.push((dir.clone(), start(&lan.names[k + 1], &dir, &step.args)));
    }
    let mut outs = Vec::new();
    for (dir, mut child) in children {
        let status = common::wait_or_kill(&mut child, Duration::from_secs(300));
        let text = std::fs::read_to_string(dir.join("console.txt")).unwrap_or_default();
        assert!(status.success(), "{}: {status}\n{text}", dir.display());
        outs.push(dir);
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
    let table = "\n[computers]\nsim = \"192.168.50.1\"\nhornet = \"192.168.50.1\"\nmozzy = \"192.168.50.2\"\ndragonfly = \"192.168.50.3\"\n";
    let real = common::config_in(&dir, "acfr-ros2.toml", "real", |t| t + table);
    let cases = [
        (real.to_string_lossy().into_owned(), "mozzy", "robots[1].driver"),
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
