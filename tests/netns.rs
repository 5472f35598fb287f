//! Robots on real network stacks (`--hosts netns`): each host a network namespace of its own on a
//! bridge that the run makes and removes, the radio's loss the kernel's. Whole runs of `asn run`.

use std::path::Path;

mod common;
use common::{asn, assert_no_children_left, is_root, out_dir, run, summary};

/// ε: how far the hub's P_k may rise above the centralized filter's at a cycle (as in links.rs).
const EPSILON: f64 = 0.003;

/// The paper's P_k after 231 s, seed 1, as the shared-memory run gives it.
const PAPER_PK: f64 = 0.961_166_831_315_518_8;

fn can_make_namespaces() -> bool {
    let tools = ["ip", "nft", "tc"].iter().all(|t| {
        std::process::Command::new(t)
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    common::needs(
        "root, iproute2 and nftables for --hosts netns",
        is_root() && tools,
        "run the tests as root after `apt-get install iproute2 nftables` (.ci/run installs them)",
    )
}

/// The network namespaces a launcher of pid `pid` made (named `asn-<pid>-…`).
fn namespaces_of(pid: u32) -> Vec<String> {
    let prefix = format!("asn-{pid}-");
    std::fs::read_dir("/run/netns")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

/// `asn run ARGS --out DIR`, its pid kept to look for what it left.
fn run_keeping_pid(args: &[&str], dir: &Path) -> u32 {
    let child = asn()
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let pid = child.id();
    let out = child.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
    assert!(
        out.status.success(),
        "asn run failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    pid
}

#[test]
fn the_papers_run_over_tls_across_network_namespaces_gives_the_shared_memory_pk() {
    if !can_make_namespaces() {
        return;
    }
    let dir = out_dir("netns-tls");
    let keys = dir.join("keys");
    let made = asn()
        .args(["keys", "configs/acfr.toml", "--out"])
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let shm = dir.join("shm");
    run(&["configs/acfr.toml"], &shm);
    let lan = dir.join("lan");
    let keys_arg = keys.to_string_lossy().into_owned();
    let pid = run_keeping_pid(
        &[
            "configs/acfr.toml",
            "--hosts",
            "netns",
            "--radio-encoding",
            "raw",
            "--tls",
            &keys_arg,
        ],
        &lan,
    );
    let s = summary(&lan);
    assert_eq!(s.pk_final, Some(PAPER_PK));
    assert_eq!(summary(&shm).pk_final, Some(PAPER_PK));
    let pk = |d: &Path| std::fs::read_to_string(d.join("pk.csv")).unwrap_or_default();
    assert!(pk(&lan) == pk(&shm), "pk.csv differs from the shared-memory run's");
    assert_eq!(s.radio.emulation, "kernel");
    assert_eq!(s.radio.kernel_dropped_packets, Some(0));
    // Every grid crossed the bridge: the kernel saw at least the bytes asn sent.
    assert!(
        s.radio.kernel_bytes.unwrap_or(0) >= s.bytes_sent,
        "{:?} for {} bytes sent",
        s.radio,
        s.bytes_sent
    );
    assert_eq!(s.bad_messages, 0);
    assert!(namespaces_of(pid).is_empty(), "left behind: {:?}", namespaces_of(pid));
    assert_no_children_left(&lan);
}

#[test]
fn under_30_percent_kernel_loss_the_run_completes_and_the_hub_stays_under_the_centralized_filter() {
    if !can_make_namespaces() {
        return;
    }
    let dir = out_dir("netns-loss");
    let pid = run_keeping_pid(
        &[
            "configs/acfr.toml",
            "--hosts",
            "netns",
            "--radio-loss",
            "0.3",
            "--duration",
            "80",
        ],
        &dir,
    );
    let s = summary(&dir);
    assert_eq!(s.cycles, 80);
    let dropped = s.radio.kernel_dropped_packets.unwrap_or(0);
    let seen = s.radio.kernel_packets.unwrap_or(0);
    // 30% of what arrived, give or take: the kernel drew the losses.
    assert!(seen > 200, "{:?}", s.radio);
    let share = dropped as f64 / seen as f64;
    assert!(
        (0.2..0.4).contains(&share),
        "the kernel dropped {share:.3} ({:?})",
        s.radio
    );
    assert!(s.radio.kernel_resent_segments.unwrap_or(0) > 0, "TCP resent nothing");
    // asn's own radio lost nothing: the loss was the kernel's.
    assert_eq!(s.links.traffic.radio.dropped, 0);
    let text = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    let mut hub_rows = 0;
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f.get(1) != Some(&"hornet") {
            continue;
        }
        let (pk, central): (f64, f64) = (
            f[2].parse().unwrap_or(f64::NAN),
            f.get(4).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
        );
        assert!(
            pk <= central + EPSILON,
            "{l}: the hub is above the centralized filter + ε"
        );
        hub_rows += 1;
    }
    assert_eq!(hub_rows, 80);
    assert_eq!(s.bad_messages, 0);
    assert!(namespaces_of(pid).is_empty());
    assert_no_children_left(&dir);
}

#[test]
fn the_namespaces_of_a_killed_run_are_removed_by_the_next() {
    if !can_make_namespaces() {
        return;
    }
    let dir = out_dir("netns-killed");
    let mut first = asn()
        .args(["run", "configs/acfr.toml", "--hosts", "netns", "--pace", "5", "--out"])
        .arg(dir.join("killed"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let pid = first.id();
    let t0 = std::time::Instant::now();
    while namespaces_of(pid).len() < 5 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let made = namespaces_of(pid);
    // The LAN's own and one per host: the simulator's and three robots'.
    assert_eq!(made.len(), 5, "{made:?}");
    common::signal(pid as i32, "KILL");
    let _ = first.wait();
    assert_eq!(namespaces_of(pid), made, "a killed launcher removes nothing");
    run(
        &["configs/acfr.toml", "--hosts", "netns", "--duration", "5"],
        &dir.join("next"),
    );
    assert!(namespaces_of(pid).is_empty(), "left: {:?}", namespaces_of(pid));
    // The killed run's children ended with it (they are sent SIGTERM when it dies).
    let t0 = std::time::Instant::now();
    while !common::processes_of_run(&dir.join("killed")).is_empty() && t0.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_no_children_left(&dir.join("killed"));
}

#[test]
fn what_the_kernel_cannot_emulate_is_refused_in_one_line() {
    let dir = out_dir("netns-refused");
    let windowed = common::scenario_in(&dir, "windowed", |t| {
        t.replace(
            "[network]\n",
            "[network]\nhosts = \"netns\"\nradio = { loss = 0.3, until_s = 100 }\n",
        )
    });
    let live = ["configs/acfr.toml", "--hosts", "netns", "--live"];
    let udp_tls = [
        "configs/acfr.toml",
        "--transport",
        "zenoh",
        "--zenoh-protocol",
        "udp",
        "--tls",
        "keys",
    ];
    let cases: [(Vec<&str>, &str); 3] = [
        (vec![windowed.to_str().unwrap_or_default()], "network.radio.from_s"),
        (live.to_vec(), "--live"),
        (udp_tls.to_vec(), "UDP carries no TLS"),
    ];
    for (args, field) in cases {
        let out = asn()
            .arg("check")
            .args(&args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(field), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

#[test]
fn a_slow_radio_is_the_kernels_token_bucket() {
    if !can_make_namespaces() {
        return;
    }
    let dir = out_dir("netns-slow");
    let cfg = common::scenario_in(&dir, "slow", |t| {
        t.replace("[network]\n", "[network]\nradio = { bandwidth_kbps = 500 }\n")
    });
    let out = dir.join("run");
    run(
        &[
            cfg.to_str().unwrap_or_default(),
            "--hosts",
            "netns",
            "--radio-encoding",
            "raw",
            "--duration",
            "30",
        ],
        &out,
    );
    let s = summary(&out);
    assert_eq!(s.cycles, 30);
    // What crossed the bridge (the frames of the last cycles may still have been queued at the end).
    let bytes = s.radio.kernel_bytes.unwrap_or(0) as f64;
    assert!(
        bytes > 0.5 * s.bytes_sent as f64,
        "{:?} for {} bytes sent",
        s.radio,
        s.bytes_sent
    );
    // Three robots, each at most 500 kbit/s: the run cannot be quicker than a third of those bytes at
    // that rate (without the bucket these 30 cycles take a fraction of a second).
    let least_s = bytes * 8.0 / 500e3 / 3.0;
    assert!(
        s.wall_s >= least_s,
        "{:.1} s for {bytes} bytes: faster than the radio",
        s.wall_s
    );
    // asn's own model did not also limit it.
    assert_eq!(s.links.traffic.radio.refused, 0);
    assert_eq!(s.links.traffic.radio.delayed, 0);
}
