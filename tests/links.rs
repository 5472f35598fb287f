//! The team across hosts: robot-to-robot links over Zenoh, robots on emulated hosts of their own,
//! and a lossy radio under the channel protocol. Whole runs of `asn run`, as a user starts them.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};

mod common;
use common::{asn, assert_no_children_left, is_root, out_dir, run, summary};

/// ε: how far the hub's P_k may rise above the centralized filter's at a cycle. Prediction does not
/// commute with the channel division, so a fused estimate can be a little ahead of the central one
/// after a long gap; over 20 placements x 231 cycles at 30% loss the most measured was 0.0026.
const EPSILON: f64 = 0.003;

/// The paper's scenario with extra `[network]` lines, written next to the run.
fn scenario_with(dir: &Path, network: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{e}"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = root.join("configs/maps/acfr.yaml");
    let text = std::fs::read_to_string(root.join("configs/acfr.toml"))
        .unwrap_or_default()
        .replace("map = \"maps/acfr.yaml\"", &format!("map = \"{}\"", map.display()))
        .replace("[network]\n", &format!("[network]\n{network}\n"))
        .replace("pictures = true", "pictures = false");
    let cfg = dir.join("scenario.toml");
    std::fs::write(&cfg, text).unwrap_or_else(|e| panic!("{e}"));
    cfg
}

/// (t, node, pk, pk_central) rows of pk.csv.
fn pk_rows(dir: &Path) -> Vec<(f64, String, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((
                f[0].parse().ok()?,
                f[1].to_string(),
                f[2].parse().ok()?,
                f.get(4)?.parse().ok()?,
            ))
        })
        .collect()
}

#[test]
fn raw_grids_over_zenoh_and_across_hosts_give_the_shared_memory_results() {
    let dir = out_dir("zenoh-same");
    let args = ["configs/acfr.toml", "--duration", "60", "--radio-encoding", "raw"];
    let shm = dir.join("shm");
    run(&args, &shm);
    let zenoh = dir.join("zenoh");
    run(&[&args[..], &["--transport", "zenoh"]].concat(), &zenoh);
    let mut runs = vec![zenoh];
    if is_root() {
        let hosts = dir.join("hosts");
        run(&[&args[..], &["--hosts", "per-robot"]].concat(), &hosts);
        // Each robot's host holds its own iceoryx2 node only; the simulator's holds it and the monitor.
        let run_of = |n: &str| n.rsplit('/').next().unwrap_or_default().to_string();
        // Names are `asn/<run>/<participant>`: only this run's are reported.
        for robot in ["hornet", "mozzy", "dragonfly"] {
            let seen = common::node(&hosts, robot).participant.host_nodes;
            let seen: Vec<String> = seen
                .unwrap_or_else(|| panic!("{robot} did not survey its host"))
                .iter()
                .map(|n| run_of(n.as_str()))
                .collect();
            assert_eq!(seen, vec![robot.to_string()], "{robot}'s host");
        }
        let sim = common::sim(&hosts).participant.host_nodes;
        let sim: Vec<String> = sim.iter().flatten().map(|n| run_of(n.as_str())).collect();
        assert_eq!(
            sim,
            vec!["monitor".to_string(), "sim".to_string()],
            "the simulator's host"
        );
        runs.push(hosts);
    } else {
        // The rest of the test holds without root; only this part needs it.
        common::needs(
            "root for --hosts per-robot",
            false,
            "emulated hosts need mount namespaces; run the tests as root",
        );
    }
    let reference = summary(&shm);
    let truth = std::fs::read_to_string(shm.join("ground_truth.csv")).unwrap_or_default();
    assert!(truth.lines().count() > 60);
    for r in &runs {
        let s = summary(r);
        assert_eq!(s.links.transport, "zenoh", "{}", r.display());
        assert_eq!(s.pk_final_per_node, reference.pk_final_per_node, "{}", r.display());
        assert_eq!(s.messages_sent, reference.messages_sent);
        assert_eq!(s.links.frames_late, 0);
        assert_eq!(s.bad_messages, 0);
        let t = std::fs::read_to_string(r.join("ground_truth.csv")).unwrap_or_default();
        assert!(t == truth, "{}: the robots moved differently", r.display());
        assert_no_children_left(r);
    }
}

#[test]
fn a_lossy_radio_keeps_the_hub_under_the_centralized_filter_and_the_team_agrees_once_it_clears() {
    // 30% of the messages lost for the first 150 s of 231, over Zenoh with quantised grids.
    let dir = out_dir("lossy");
    let cfg = scenario_with(&dir, "radio = { loss = 0.3, until_s = 150 }");
    let out = dir.join("run");
    run(&[cfg.to_str().unwrap_or_default(), "--transport", "zenoh"], &out);
    let s = summary(&out);
    assert_eq!(s.cycles, 231);
    let radio = &s.links.traffic.radio;
    assert!(radio.dropped > 30, "the radio lost {radio:?}");
    assert!(s.links.traffic.sent_again > 0);
    assert_eq!(s.links.encoding, "quantised");
    assert!(s.links.bytes_per_grid < 20_000.0);
    let central = s.pk_central_final.unwrap_or(f64::NAN);
    assert!(central > 0.5, "pk_central_final {central}");
    let rows = pk_rows(&out);
    let hub: Vec<_> = rows.iter().filter(|r| r.1 == "hornet").collect();
    assert_eq!(hub.len(), 231);
    for (t, _, pk, pc) in &hub {
        assert!(
            pk <= &(pc + EPSILON),
            "at {t} s the hub's P_k {pk} is above the centralized {pc} + ε"
        );
    }
    assert!(s.pk_spread < 0.01, "spread {}", s.pk_spread);
    assert_eq!(s.bad_messages, 0);
    assert_no_children_left(&out);
}

#[test]
fn commit_on_send_loses_information_that_the_acknowledged_channel_keeps() {
    // The same seeds and losses: the paper's rule leaves the hub further below the centralized
    // filter, because a lost grid is taken for common and divided out of the next exchange.
    let dir = out_dir("rules");
    let gap = |rule: &str, seed: u64| {
        let out = dir.join(format!("{rule}-{seed}"));
        let seed = seed.to_string();
        run(
            &[
                "configs/acfr.toml",
                "--radio-loss",
                "0.3",
                "--seed",
                &seed,
                "--channel-rule",
                rule,
            ],
            &out,
        );
        let s = summary(&out);
        s.pk_central_final.unwrap_or(f64::NAN) - s.pk_final.unwrap_or(f64::NAN)
    };
    for seed in 1..=3 {
        let (ack, cos) = (gap("acknowledged", seed), gap("commit-on-send", seed));
        assert!((-EPSILON..0.01).contains(&ack), "seed {seed}: acknowledged gap {ack}");
        assert!(
            cos > 2.0 * ack + 0.01,
            "seed {seed}: commit-on-send gap {cos}, acknowledged {ack}"
        );
    }
}

#[test]
fn a_slow_radio_delays_and_a_busy_link_refuses() {
    // Two seconds of latency and 200 kbps: a raw grid takes 3.6 s on the air.
    let dir = out_dir("slow-radio");
    let cfg = scenario_with(&dir, "radio = { latency_ms = 2000, bandwidth_kbps = 200 }");
    let radio_of = |rule: &str| {
        let out = dir.join(rule);
        run(
            &[
                cfg.to_str().unwrap_or_default(),
                "--duration",
                "90",
                "--channel-rule",
                rule,
            ],
            &out,
        );
        summary(&out)
    };
    // The protocol keeps one message in flight a link and waits for its answer, so it never
    // offers a grid to a busy link.
    let s = radio_of("acknowledged");
    let radio = &s.links.traffic.radio;
    assert!(radio.delayed > 0, "{radio:?}");
    assert_eq!(radio.refused, 0, "{radio:?}");
    let hub_over = s.hub_over_central_max.unwrap_or(f64::NAN);
    assert!(hub_over <= EPSILON, "hub above central by {hub_over}");
    assert_eq!(s.bad_messages, 0);
    // The paper's rule sends on every turn: a grid offered while the last is on the air is refused.
    let s = radio_of("commit-on-send");
    let radio = &s.links.traffic.radio;
    assert!(radio.refused > 0, "{radio:?}");
}

#[test]
fn emulated_hosts_without_the_privilege_are_refused_in_one_line() {
    if !is_root() {
        // As a user: the same refusal, from this process's own lack of privilege.
        let out = asn()
            .args(["run", "configs/acfr.toml", "--hosts", "per-robot"])
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(out.status.code(), Some(2));
        return;
    }
    let dir = out_dir("hosts-unprivileged");
    let out = asn()
        .args(["run", "configs/acfr.toml", "--hosts", "per-robot", "--out"])
        .arg(dir.join("run"))
        .env("ASN_IPC_DIR", dir.join("ipc"))
        .uid(54321)
        .gid(54321)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--hosts per-robot") && err.contains("CAP_SYS_ADMIN"),
        "{err}"
    );
    assert!(!dir.join("run").exists(), "a refused run leaves no folder");
}
