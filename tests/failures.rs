//! Robots that fail, injected into whole multi-process runs as a user starts them: the hub of the
//! paper's star killed for good at 29 s (`configs/acfr-hub-lost.toml`), the survivors re-forming the
//! tree after the grace period, over shared memory and across hosts; the hub crashing and restarted
//! from its checkpoint (`configs/acfr-restart.toml`); a node that hangs.

use std::collections::BTreeMap;
use std::path::Path;

mod common;
use common::{as_json, asn, assert_no_children_left, out_dir, run, signal, summary, wait_for_roles, wait_or_kill};

/// As in `tests/links.rs`: how far a node's P_k may rise above the centralized filter's.
const EPSILON: f64 = 0.003;

/// P_k of each node at each time, from pk.csv.
fn pk_by_time(dir: &Path) -> BTreeMap<u64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    let mut out: BTreeMap<u64, BTreeMap<String, f64>> = BTreeMap::new();
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if let (Some(t), Some(pk)) = (
            f.first().and_then(|t| t.parse::<f64>().ok()),
            f.get(2).and_then(|p| p.parse().ok()),
        ) {
            out.entry(t as u64).or_default().insert(f[1].to_string(), pk);
        }
    }
    out
}

/// `configs/acfr-hub-lost.toml` with its map path made absolute, no pictures, and `grace` in place
/// of its grace period, written into `dir`.
fn hub_lost(dir: &Path, grace: &str) -> std::path::PathBuf {
    common::config_in(dir, "acfr-hub-lost.toml", "scenario", |t| {
        t.replace("pictures = true", "pictures = false")
            .replace("grace_s = 5", grace)
    })
}

fn spread(v: &BTreeMap<String, f64>) -> f64 {
    let (lo, hi) = v
        .values()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &p| (l.min(p), h.max(p)));
    hi - lo
}

#[test]
fn a_hub_lost_for_good_leaves_a_team_that_re_forms_and_never_counts_twice() {
    let dir = out_dir("hub-lost");
    let scenario = hub_lost(&dir, "grace_s = 5");
    let scenario = scenario.to_string_lossy().to_string();
    let out = run(&[&scenario], &dir);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("hornet crashed as the scenario asked"), "{text}");
    let s = summary(&dir);
    let f = &s.faults;
    assert_eq!(f.died_s.get("hornet").copied(), Some(29.0), "{f:?}");
    assert_eq!(f.tree_changes, 1, "{f:?}");
    assert!(f.conservative_fusions >= 1, "{f:?}");
    assert_eq!(s.missing_reports, ["hornet"]);
    let survivors = s.pk_final_per_node.clone();
    assert_eq!(survivors.keys().collect::<Vec<_>>(), ["dragonfly", "mozzy"]);
    // Every survivor at every cycle stays at or below the centralized filter of all observations
    // (the dead hub's included), up to ε.
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= EPSILON, "a survivor rose {over} above the centralized filter");
    // The tree re-forms 5 s after the death; within 10 cycles of it the survivors agree within 0.02,
    // and at the end within 0.01.
    let pk = pk_by_time(&dir);
    let reform = 29 + 5;
    let agreed = (reform..=reform + 10).find(|t| pk.get(t).is_some_and(|v| v.len() == 2 && spread(v) <= 0.02));
    assert!(
        agreed.is_some(),
        "no agreement within 10 cycles of the re-formed tree: {:?}",
        pk.range(reform..reform + 11).collect::<Vec<_>>()
    );
    assert!(s.pk_spread < 0.01, "{}", s.pk_spread);

    // The same run, never re-formed (a grace period longer than the run): the survivors stay cut
    // off from each other, and search far worse.
    let alone_dir = out_dir("hub-lost-alone");
    let alone = hub_lost(&alone_dir, "grace_s = 3600");
    run(&[&alone.to_string_lossy()], &alone_dir);
    let (with, without) = (s.pk_final.unwrap_or(0.0), summary(&alone_dir).pk_final.unwrap_or(1.0));
    assert!(with > without + 0.2, "re-formed {with} against cut off {without}");

    // Deterministic: the same seed, the same figures.
    let again_dir = out_dir("hub-lost-again");
    run(&[&scenario], &again_dir);
    assert_eq!(summary(&again_dir).pk_final_per_node, survivors);
    for d in [&dir, &alone_dir, &again_dir] {
        assert_no_children_left(d);
    }
}

#[test]
fn a_hub_lost_across_hosts_gives_the_shared_memory_results() {
    let dir = out_dir("hub-lost-shm");
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr-hub-lost.toml");
    let scenario = scenario.to_string_lossy().to_string();
    let base = [&scenario[..], "--duration", "60", "--radio-encoding", "raw"];
    run(&base, &dir);
    // Across emulated hosts the simulator learns of the death through Zenoh liveliness; without
    // root, over Zenoh on one host.
    let remote = common::far_hosts();
    let far = out_dir("hub-lost-far");
    run(&[&base[..], remote].concat(), &far);
    let (a, b) = (summary(&dir), summary(&far));
    assert_eq!(a.pk_final_per_node, b.pk_final_per_node, "{remote:?}");
    assert_eq!(as_json(&a.faults), as_json(&b.faults));
    assert_eq!(b.links.frames_late, 0);
    for d in [&dir, &far] {
        assert_no_children_left(d);
    }
}

#[test]
fn a_hung_node_is_passed_over_with_a_lockstep_timeout_and_rejoins() {
    let dir = out_dir("hung");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("configs/acfr.toml"))
        .unwrap_or_default()
        .replace(
            "map = \"maps/acfr.yaml\"",
            &format!("map = \"{}\"", root.join("configs/maps/acfr.yaml").display()),
        )
        .replace("pictures = true", "pictures = false")
        + "\n[failures]\nlockstep_timeout_s = 0.5\n";
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, text).unwrap_or_else(|e| panic!("{e}"));
    let mut child = asn()
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let procs = wait_for_roles(&dir, &["sim", "mozzy", "monitor"]);
    let mozzy = procs.iter().find(|(_, r)| r == "mozzy").map_or(0, |p| p.0);
    // Once the cycles run, mozzy hangs for 10 s.
    let rows = || std::fs::read_to_string(dir.join("pk.csv")).map_or(0, |t| t.lines().count());
    let t0 = std::time::Instant::now();
    while rows() < 4 && t0.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    signal(mozzy, "STOP");
    std::thread::sleep(std::time::Duration::from_secs(10));
    signal(mozzy, "CONT");
    let status = wait_or_kill(&mut child, std::time::Duration::from_secs(180));
    assert_eq!(status.code(), Some(0));
    let s = summary(&dir);
    // The team went on without it for a while (0.5 s a cycle), then it caught up and rejoined.
    let passed = s.faults.passed_over;
    assert!(passed >= 5, "passed over {passed} node-cycles");
    assert!(s.deadline_misses >= 5, "{}", s.deadline_misses);
    assert_eq!(s.pk_final_per_node.len(), 3);
    assert!(s.pk_spread < 0.01, "{}", s.pk_spread);
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= EPSILON, "a node rose {over} above the centralized filter");
    assert_no_children_left(&dir);
}

/// `configs/acfr-restart.toml` with its map path made absolute and no pictures, edited by `edit`.
fn restart_scenario(dir: &Path, edit: impl Fn(String) -> String) -> std::path::PathBuf {
    common::config_in(dir, "acfr-restart.toml", "scenario", |t| {
        edit(t.replace("pictures = true", "pictures = false"))
    })
}

#[test]
fn a_crashed_hub_restarts_from_its_checkpoint_and_rejoins_without_counting_twice() {
    let dir = out_dir("restart");
    let scenario = restart_scenario(&dir, |t| t);
    let scenario = scenario.to_string_lossy().to_string();
    let args = [&scenario[..], "--duration", "60"];
    let out = run(&args, &dir);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("robot restarted              hornet at 29 s, back at 30 s"),
        "{text}"
    );
    let s = summary(&dir);
    let f = &s.faults;
    assert_eq!(f.restarts.get("hornet").copied(), Some(1), "{f:?}");
    // Killed at the start of cycle 29, back for cycle 30: the barrier waited for it.
    let missed = f.rejoins.first().map_or(u64::MAX, |r| r.cycles_missed);
    assert!(missed <= 3, "{f:?}");
    assert!(f.died_s.is_empty(), "{f:?}");
    assert_eq!(f.tree_changes, 0, "the tree is kept: {f:?}");
    assert_eq!(f.conservative_fusions, 0, "{f:?}");
    assert_eq!(s.deadline_misses, 0);
    assert_eq!(s.bad_messages, 0);
    assert_eq!(s.pk_final_per_node.len(), 3, "every node wrote its report");
    // Resynchronised through the acknowledgements: nobody ever rises above the centralized filter
    // of all observations (double counting would), and the team agrees again.
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= EPSILON, "a node rose {over} above the centralized filter");
    let pk = pk_by_time(&dir);
    let agreed = (30..=45).find(|t| pk.get(t).is_some_and(|v| v.len() == 3 && spread(v) <= 0.02));
    assert!(agreed.is_some(), "{:?}", pk.range(29..46).collect::<Vec<_>>());
    let hornet = common::node(&dir, "hornet");
    assert_eq!(
        hornet.resumed.and_then(|r| r.checkpoint_cycle),
        Some(28),
        "{:?}",
        hornet.resumed
    );
    assert!(dir.join("checkpoints/hornet.ckpt").exists());

    // The same seed, the same run: the restart repeats exactly.
    let again = out_dir("restart-again");
    run(&args, &again);
    let csv = |d: &Path| std::fs::read_to_string(d.join("pk.csv")).unwrap_or_default();
    assert_eq!(csv(&dir), csv(&again));
    for d in [&dir, &again] {
        assert_no_children_left(d);
    }
}

#[test]
fn on_the_wall_clock_a_node_killed_at_any_moment_is_back_within_three_cycles() {
    let dir = out_dir("restart-wall");
    // No injected fault: the test kills it from outside, wherever in its cycle it is.
    let scenario = restart_scenario(&dir, |t| {
        t.replace("[[faults]]\nrobot = \"hornet\"\nat_s = 29\nkind = \"crash\"\n", "")
    });
    let mut child = asn()
        .arg("run")
        .arg(&scenario)
        .args(["--realtime", "--duration", "16", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    wait_for_roles(&dir, &["sim", "hornet", "monitor"]);
    let rows = || std::fs::read_to_string(dir.join("pk.csv")).map_or(0, |t| t.lines().count());
    let t0 = std::time::Instant::now();
    while rows() < 1 + 3 * 5 && t0.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(37));
    }
    common::kill_node_of_run(&dir, "hornet");
    let status = wait_or_kill(&mut child, std::time::Duration::from_secs(120));
    assert_eq!(status.code(), Some(0));
    let s = summary(&dir);
    let f = &s.faults;
    assert_eq!(f.restarts.get("hornet").copied(), Some(1), "{f:?}");
    let missed = f.rejoins.first().map_or(u64::MAX, |r| r.cycles_missed);
    assert!(missed <= 3, "back after {missed} cycles: {f:?}");
    // Its neighbours kept their rate.
    let latency = common::latency(&dir);
    for n in ["mozzy", "dragonfly"] {
        let m = latency.nodes.get(n).map(|l| l.deadline_misses);
        assert_eq!(m, Some(0), "{n}: {m:?}");
    }
    assert_eq!(f.tree_changes, 0, "{f:?}");
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= EPSILON, "a node rose {over} above the centralized filter");
    assert_no_children_left(&dir);
}

#[test]
fn when_the_monitor_dies_the_search_goes_on_and_the_outputs_say_what_is_missing() {
    let dir = out_dir("restart-monitor");
    let scenario = restart_scenario(&dir, |t| t.replace("duration_s = 231", "duration_s = 400"));
    let mut child = asn()
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let procs = wait_for_roles(&dir, &["sim", "monitor"]);
    let monitor = procs.iter().find(|(_, r)| r == "monitor").map_or(0, |p| p.0);
    let rows = || std::fs::read_to_string(dir.join("pk.csv")).map_or(0, |t| t.lines().count());
    let t0 = std::time::Instant::now();
    while rows() < 1 + 3 * 40 && t0.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    signal(monitor, "KILL");
    let status = wait_or_kill(&mut child, std::time::Duration::from_secs(180));
    // The monitor is not restarted (it keeps no checkpoint): a crash, reported as one.
    assert_eq!(status.code(), Some(3));
    let s = summary(&dir);
    assert_eq!(s.cycles, 400, "the search ran to its end");
    assert_eq!(s.missing_reports, ["monitor"]);
    assert_eq!(s.pk_final_per_node.len(), 3);
    assert_eq!(s.crashed, ["monitor"]);
    // Hornet still crashed at 29 s and came back, the monitor gone or not.
    assert_eq!(s.faults.restarts.get("hornet").copied(), Some(1));
    assert_no_children_left(&dir);
}

#[test]
fn a_node_restarted_without_its_state_is_given_up_and_the_team_re_forms() {
    let dir = out_dir("restart-no-state");
    let lose = |t: String| t.replace("kind = \"crash\"", "kind = \"crash-without-state\"");
    let scenario = restart_scenario(&dir, lose);
    let run_it = |d: &Path| {
        asn()
            .arg("run")
            .arg(&scenario)
            .args(["--duration", "60", "--out"])
            .arg(d)
            .output()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let out = run_it(&dir);
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("restarted without its state"), "{text}");
    // Hornet did not come back: a failure of the run, after all its cycles.
    assert_eq!(out.status.code(), Some(3), "{text}");
    assert!(text.contains("the others ran all 60 cycles"), "{text}");
    let s = summary(&dir);
    let f = &s.faults;
    assert_eq!(f.died_s.get("hornet").copied(), Some(29.0), "{f:?}");
    assert_eq!(f.tree_changes, 1, "{f:?}");
    assert!(f.restarts.get("hornet").copied().unwrap_or(0) >= 1, "{f:?}");
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= EPSILON, "a survivor rose {over} above the centralized filter");
    assert_eq!(s.pk_final_per_node.keys().collect::<Vec<_>>(), ["dragonfly", "mozzy"]);
    let again = out_dir("restart-no-state-again");
    run_it(&again);
    assert_eq!(summary(&again).pk_final_per_node, s.pk_final_per_node);
    for d in [&dir, &again] {
        assert_no_children_left(d);
    }
}

#[test]
fn a_restart_across_hosts_gives_the_shared_memory_results() {
    let dir = out_dir("restart-shm");
    let scenario = restart_scenario(&dir, |t| t);
    let scenario = scenario.to_string_lossy().to_string();
    let base = [&scenario[..], "--duration", "60", "--radio-encoding", "raw"];
    run(&base, &dir);
    // Across emulated hosts the simulator learns of the death through Zenoh liveliness, and the
    // new process declares its token again; without root, over Zenoh on one host.
    let remote = common::far_hosts();
    let far = out_dir("restart-far");
    run(&[&base[..], remote].concat(), &far);
    let csv = |d: &Path| std::fs::read_to_string(d.join("pk.csv")).unwrap_or_default();
    assert_eq!(csv(&dir), csv(&far), "{remote:?}");
    let (a, b) = (summary(&dir), summary(&far));
    assert_eq!(as_json(&a.faults), as_json(&b.faults));
    assert_eq!(b.faults.restarts.get("hornet").copied(), Some(1));
    assert_eq!(b.links.frames_late, 0);
    for d in [&dir, &far] {
        assert_no_children_left(d);
    }
}
