//! Whole runs of `asn run`: real processes over iceoryx2. Each run gets its own service prefix (the
//! launcher derives it from its pid) and its own output folder, so these tests run in parallel.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use asn_report::TransportReport;
use asn_sim::robot::Contacts;

mod common;
use common::{asn, assert_no_children_left, kill_node_of_run, out_dir, run, summary};

/// No contact of any kind.
const NO_CONTACTS: Contacts = Contacts {
    robot_robot: 0,
    robot_wall: 0,
    robot_person: 0,
};

#[test]
fn short_paper_scenario_writes_every_output() {
    let dir = out_dir("short");
    let out = run(&["configs/acfr.toml", "--duration", "45"], &dir);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("outputs in"), "{text}");
    // Raw: the file's own keys, nulls included (a typed read takes a missing Option for None).
    let raw = common::raw_json(&dir.join("summary.json"));
    for key in [
        "scenario",
        "seed",
        "map",
        "robots",
        "duration_s",
        "pk_final",
        "pk_final_per_node",
        "pk_spread",
        "affinity_to_central_min",
        "detected",
        "detection_time_s",
        "cycles",
        "deadline_misses",
        "collisions",
        "messages_sent",
        "bytes_sent",
        "cycle_ms",
        "stage_ms",
    ] {
        assert!(raw.get(key).is_some(), "summary.json lacks {key}");
    }
    let s = summary(&dir);
    assert_eq!(s.schema_version, asn_report::SCHEMA_VERSION);
    assert_eq!(s.cycles, 45);
    assert_eq!(s.robots, 3);
    // The star's 4 directed links carry a table of 3 entries (16 bytes each, header 16) every cycle.
    assert_eq!(s.team_messages_sent, 45 * 4);
    assert_eq!(s.team_bytes_sent, 45 * 4 * (3 * 16 + 16));
    assert_eq!(s.collisions, Some(NO_CONTACTS));
    assert!(!s.detected, "no person in the paper's scenario");
    let pk = s.pk_final.unwrap_or(-1.0);
    assert!(pk > 0.1 && pk < 1.0, "P_k {pk}");
    assert!(s.pk_spread < 0.05);
    assert!(
        s.affinity_to_central_min.is_some_and(|a| a <= 0.0),
        "{:?}",
        s.affinity_to_central_min
    );
    for stage in ["sensing", "fusion", "communication", "planning"] {
        assert!(s.stage_ms.contains_key(stage), "stage {stage}");
    }
    for f in [
        "pk.csv",
        "latency.json",
        "latency.hgrm",
        "config.toml",
        "ground_truth.csv",
        "pk.png",
        "affinity.png",
        "snapshots/t12.png",
        "snapshots/t40.png",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let pk_rows = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    assert_eq!(pk_rows.lines().count(), 1 + 45 * 3);
    // The team table crossed the star both ways: every node heard of both others, and no table was bad.
    for name in ["hornet", "mozzy", "dragonfly"] {
        let n = common::node(&dir, name);
        assert_eq!(n.teammates_known, 2, "{name}");
        assert_eq!(n.bad_messages, 0, "{name}");
    }
    assert!(
        std::fs::read_to_string(dir.join("latency.hgrm"))
            .unwrap_or_default()
            .contains("Percentile")
    );
    assert_no_children_left(&dir);
}

#[test]
fn same_seed_same_results() {
    let (a, b) = (out_dir("det-a"), out_dir("det-b"));
    run(&["configs/acfr.toml", "--duration", "40", "--seed", "9"], &a);
    run(&["configs/acfr.toml", "--duration", "40", "--seed", "9"], &b);
    let (sa, sb) = (summary(&a), summary(&b));
    assert_eq!(
        sa.pk_final, sb.pk_final,
        "pk_final differs between two runs with one seed"
    );
    assert_eq!(
        sa.pk_final_per_node, sb.pk_final_per_node,
        "pk_final_per_node differs between two runs with one seed"
    );
    assert_eq!(
        sa.pk_spread, sb.pk_spread,
        "pk_spread differs between two runs with one seed"
    );
    assert_eq!(
        sa.affinity_to_central_min, sb.affinity_to_central_min,
        "affinity_to_central_min differs between two runs with one seed"
    );
    assert_eq!(
        sa.detected, sb.detected,
        "detected differs between two runs with one seed"
    );
    assert_eq!(sa.cycles, sb.cycles, "cycles differs between two runs with one seed");
    assert_eq!(
        sa.collisions, sb.collisions,
        "collisions differs between two runs with one seed"
    );
    assert_eq!(
        sa.messages_sent, sb.messages_sent,
        "messages_sent differs between two runs with one seed"
    );
    assert_eq!(
        sa.bytes_sent, sb.bytes_sent,
        "bytes_sent differs between two runs with one seed"
    );
    let ta = std::fs::read_to_string(a.join("ground_truth.csv")).unwrap_or_default();
    let tb = std::fs::read_to_string(b.join("ground_truth.csv")).unwrap_or_default();
    assert_eq!(ta, tb, "trajectories differ");
}

#[test]
fn a_person_near_a_robot_is_found_within_a_few_cycles() {
    let dir = out_dir("person");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let base =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr.toml")).unwrap_or_default();
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/acfr.yaml");
    // The person stands 1.2 m ahead of hornet, in the corridor.
    let text = base
        .replace("map = \"maps/acfr.yaml\"", &format!("map = \"{}\"", map.display()))
        .replace("model = \"none\"", "model = \"random_walk\"\nstart = [9.2, 7.0]");
    let scenario = dir.join("person.toml");
    std::fs::write(&scenario, text).unwrap_or_else(|e| panic!("{e}"));
    let out = dir.join("run");
    run(&[scenario.to_str().unwrap_or(""), "--duration", "10"], &out);
    let s = summary(&out);
    assert!(s.detected, "{s:?}");
    assert!(s.detection_time_s.unwrap_or(99.0) <= 4.0, "{s:?}");
}

#[test]
fn the_person_flag_puts_a_person_in_a_scenario_without_one() {
    let out = out_dir("person-flag");
    run(&["configs/acfr.toml", "--person", "wanderer", "--duration", "5"], &out);
    let truth = std::fs::read_to_string(out.join("ground_truth.csv")).unwrap_or_default();
    let rows: Vec<&str> = truth
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("person"))
        .collect();
    assert_eq!(rows.len(), 5, "a person row per tick:\n{truth}");
    // Drawn from the prior by the seed: the same start again, inside the map.
    let again = out_dir("person-flag-again");
    run(
        &["configs/acfr.toml", "--person", "wanderer", "--duration", "5"],
        &again,
    );
    let truth_again = std::fs::read_to_string(again.join("ground_truth.csv")).unwrap_or_default();
    assert_eq!(truth, truth_again);
    let bad = asn()
        .args(["run", "configs/acfr.toml", "--person", "ghost"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(bad.status.code(), Some(2));
}

fn run_and_interrupt(name: &str, kill_node: bool) -> (i32, common::TestDir) {
    let dir = out_dir(name);
    let mut child = asn()
        .args(["run", "configs/acfr.toml", "--duration", "100000", "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    std::thread::sleep(Duration::from_millis(2500));
    let pid = child.id() as i32;
    if kill_node {
        // Crash one node: the launcher's default policy stops the whole run.
        kill_node_of_run(&dir, "mozzy");
    } else {
        let _ = Command::new("kill").args(["-INT", &pid.to_string()]).status();
    }
    let status = child.wait().unwrap_or_else(|e| panic!("{e}"));
    (status.code().unwrap_or(-1), dir)
}

#[test]
fn ctrl_c_stops_everything_and_leaves_nothing() {
    let (code, dir) = run_and_interrupt("sigint", false);
    assert_eq!(code, 130);
    assert_no_children_left(&dir);
    assert!(dir.join("summary.json").exists(), "the outputs written so far are kept");
    assert!(dir.join("ground_truth.csv").exists());
    assert!(
        dir.join("monitor.json").exists() && dir.join("pk.png").exists(),
        "the monitor finished"
    );
}

#[test]
fn a_crashed_node_stops_the_run_with_its_own_exit_code() {
    let (code, dir) = run_and_interrupt("crash", true);
    assert_eq!(code, 3);
    assert_no_children_left(&dir);
    let s = summary(&dir);
    assert!(s.crashed.iter().any(|n| n == "mozzy"), "{s:?}");
    assert!(
        dir.join("monitor.json").exists(),
        "the monitor finished although a node crashed"
    );
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let cases: [(&[&str], &str); 4] = [
        (&["run", "configs/nothere.toml"], "nothere.toml"),
        (
            &["run", "configs/acfr.toml", "--map", "configs/maps/nothere.yaml"],
            "nothere.yaml",
        ),
        (&["run", "configs/acfr.toml", "--duration=-3"], "--duration"),
        (&["run", "configs/acfr.toml", "--robots", "0"], "--robots"),
    ];
    for (args, expect) in cases {
        let out = asn().args(args).output().unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: `{err}` should mention {expect}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line, got `{err}`");
        assert!(!err.contains("panicked"));
    }
}

/// P_k of every node at each time, from pk.csv.
fn pk_by_time(dir: &Path) -> Vec<(f64, std::collections::BTreeMap<String, f64>)> {
    let text = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    let mut rows: Vec<(f64, std::collections::BTreeMap<String, f64>)> = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (t, pk) = (f[0].parse().unwrap_or(f64::NAN), f[2].parse().unwrap_or(f64::NAN));
        match rows.last_mut() {
            Some((last, m)) if *last == t => {
                m.insert(f[1].into(), pk);
            }
            _ => rows.push((t, [(f[1].to_string(), pk)].into())),
        }
    }
    rows
}

#[test]
fn a_radio_outage_splits_the_estimates_and_they_rejoin_when_it_ends() {
    // Mozzy's link to the hub is down from 20 s to 50 s of a 70 s search.
    let dir = out_dir("outage");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = root.join("configs/maps/acfr.yaml");
    let text = std::fs::read_to_string(root.join("configs/acfr.toml"))
        .unwrap_or_default()
        .replace("map = \"maps/acfr.yaml\"", &format!("map = \"{}\"", map.display()))
        .replace(
            "hub = \"hornet\"",
            "hub = \"hornet\"\noutages = [{ between = [\"hornet\", \"mozzy\"], from_s = 20, until_s = 50 }]",
        )
        .replace("pictures = true", "pictures = false");
    let cfg = dir.join("outage.toml");
    std::fs::write(&cfg, text).unwrap_or_else(|e| panic!("{e}"));
    let out = dir.join("run");
    run(&[cfg.to_str().unwrap_or_default(), "--duration", "70"], &out);
    let rows = pk_by_time(&out);
    assert_eq!(rows.len(), 70);
    let gap = |t: f64| {
        let m = &rows
            .iter()
            .find(|(rt, _)| *rt == t)
            .unwrap_or_else(|| panic!("no row at {t} s"))
            .1;
        (m["hornet"] - m["mozzy"]).abs()
    };
    // Cut off, mozzy knows only what it sees itself, and the others only what they see.
    assert!(
        gap(49.0) > 0.05,
        "hub and mozzy differ by only {} at the outage's end",
        gap(49.0)
    );
    // Back on the air, the channel filters bring both sides together again, without counting twice.
    let s = summary(&out);
    assert!(s.pk_spread < 0.01, "spread {}", s.pk_spread);
    let monitor = common::monitor(&out);
    let (hub, central) = (s.pk_final.unwrap_or(f64::NAN), monitor.pk_central_final);
    assert!(
        hub <= central + 1e-3 && central - hub < 0.03,
        "hub {hub}, central {central}"
    );
    assert_no_children_left(&out);
}

#[test]
fn every_scenario_in_configs_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut names: Vec<String> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("{e}"))
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.ends_with(".toml"))
        // A team with a real robot speaks DDS, whose discovery is multicast: tests/ros2.rs runs
        // those inside a network namespace of their own, beside a ROS 2 peer.
        .filter(|n| {
            let text = std::fs::read_to_string(root.join(n)).unwrap_or_default();
            let robots = text.parse::<toml::Table>().ok().and_then(|t| t.get("robots").cloned());
            let robots = robots.and_then(|r| r.as_array().cloned()).unwrap_or_default();
            !robots.iter().any(|r| r.get("driver").is_some())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 3, "{names:?}");
    for name in names {
        let dir = out_dir(&format!("configs-{name}"));
        run(&[&format!("configs/{name}"), "--duration", "3"], &dir);
        assert_eq!(summary(&dir).cycles, 3, "{name}");
        assert_no_children_left(&dir);
    }
}

#[test]
fn bad_scenarios_name_the_field() {
    let dir = out_dir("badcfg");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let base =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr.toml")).unwrap_or_default();
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/acfr.yaml");
    let base = base.replace("map = \"maps/acfr.yaml\"", &format!("map = \"{}\"", map.display()));
    let cases = [
        ("unknown", base.replace("[filter]", "[filter]\nresolutoin_m = 0.1"), "resolutoin_m"),
        ("wall", base.replace("start = [8.0, 7.0, 0.0]", "start = [5.0, 8.0, 0.0]"), "inside or touching a wall"),
        ("speed", base.replace("speed_m_s = 0.15", "speed_m_s = -1.0"), "platform.speed_m_s"),
        ("person", base.replace("model = \"none\"", "model = \"random_walk\"\nstart = [4.0, 8.0]"), "person.start"),
        ("hub", base.replace("hub = \"hornet\"", "hub = \"wasp\""), "wasp"),
        ("cycle", base.replace("topology = \"star\"", "topology = \"edges\"\nedges = [[\"hornet\", \"mozzy\"], [\"mozzy\", \"dragonfly\"], [\"dragonfly\", \"hornet\"]]"), "cycle"),
        ("outage_robot", base.replace("hub = \"hornet\"", "hub = \"hornet\"\noutages = [{ between = [\"hornet\", \"wasp\"], from_s = 5, until_s = 9 }]"), "network.outages[0].between"),
        ("outage_link", base.replace("hub = \"hornet\"", "hub = \"hornet\"\noutages = [{ between = [\"mozzy\", \"dragonfly\"], from_s = 5, until_s = 9 }]"), "not linked"),
        ("outage_times", base.replace("hub = \"hornet\"", "hub = \"hornet\"\noutages = [{ between = [\"hornet\", \"mozzy\"], from_s = 9, until_s = 5 }]"), "from_s < until_s"),
        ("sensor", base.replace("start = [5.0, 7.0, 180.0]", "start = [5.0, 7.0, 180.0]\ndetection = { range_full_m = 3.0 }"), "robots[1].detection.range_full_m"),
        ("turn", base.replace("start = [5.0, 7.0, 180.0]", "start = [5.0, 7.0, 180.0]\nmax_rate_deg_s = 0"), "robots[1].max_rate_deg_s"),
    ];
    for (name, text, expect) in cases {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        let out = asn()
            .arg("run")
            .arg(&path)
            .arg("--out")
            .arg(dir.join(name))
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(
            err.contains(expect) && err.contains(&format!("{name}.toml")),
            "{name}: `{err}` should name the file and mention {expect}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{name}: `{err}`");
    }
}

#[test]
fn the_depot_map_with_five_robots_runs_to_completion() {
    let depot = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/depot.yaml");
    let dir = out_dir("depot");
    run(
        &[
            "configs/acfr.toml",
            "--map",
            depot.to_str().unwrap_or(""),
            "--robots",
            "5",
            "--duration",
            "60",
        ],
        &dir,
    );
    let s = summary(&dir);
    assert_eq!(s.robots, 5);
    assert_eq!(s.cycles, 60);
    assert_eq!(s.collisions, Some(NO_CONTACTS));
    assert!(
        !s.detected,
        "no person on the depot map: a detection is a false positive"
    );
    let pk = s.pk_final.unwrap_or(-1.0);
    assert!(pk > 0.05 && pk < 1.0, "P_k {pk}");
    assert_no_children_left(&dir);
}

#[test]
fn the_transport_benchmark_reports_every_figure() {
    let dir = out_dir("bench");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let file = dir.join("transport.json");
    let out = asn()
        .args([
            "bench",
            "transport",
            "--messages",
            "50",
            "--lateness-s",
            "0.3",
            "--payload",
            "4k,1m",
            "--out",
        ])
        .arg(&file)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: TransportReport = common::report(&file);
    assert_eq!(v.payload_bytes, 89600);
    for (kind, row) in [("asn", v.asn), ("iceoryx2", v.iceoryx2), ("tcp", v.tcp)] {
        let row = row.unwrap_or_else(|| panic!("no {kind} in {v:?}"));
        for (mode, l) in [("polled", row.polled), ("woken", row.woken)] {
            for (f, x) in [
                ("p50_us", l.p50_us),
                ("p99_us", l.p99_us),
                ("p999_us", l.p999_us),
                ("max_us", l.max_us),
            ] {
                assert!(x > 0.0, "{kind}.{mode}.{f} in {v:?}");
            }
        }
        assert!(row.cpu_us_per_grid > 0.0, "{kind} cpu");
    }
    assert!(v.wakeup_lateness.hz100.p99_us.is_finite());
    // The sweep: one entry a size, both latencies for every transport, the memory bound, a picture.
    let sweep = v.payload_sweep.as_deref().unwrap_or_default();
    let sizes: Vec<usize> = sweep.iter().map(|e| e.payload_bytes).collect();
    assert_eq!(sizes, [4096, 1 << 20], "{v:?}");
    for e in sweep {
        for (kind, row) in [
            ("asn", e.asn),
            ("iceoryx2", e.iceoryx2),
            ("zenoh", e.zenoh),
            ("tcp", e.tcp),
        ] {
            let row = row.unwrap_or_else(|| panic!("no {kind} in {e:?}"));
            for (mode, l, l_end) in [
                ("polled", row.polled, row.polled_end_to_end),
                ("woken", row.woken, row.woken_end_to_end),
            ] {
                let (t, end) = (l.p50_us, l_end.p50_us);
                // Each grid's end-to-end span holds its transport-only one.
                assert!(t > 0.0 && end >= t, "{kind}.{mode}: {t} then {end} in {e:?}");
            }
        }
        assert!(e.memory.write_us > 0.0, "{e:?}");
    }
    let png = std::fs::read(dir.join("transport-payload.png")).unwrap_or_default();
    assert!(png.starts_with(b"\x89PNG"), "no sweep picture");
    // A size that is not one: a one-line refusal, exit 2.
    let bad = asn()
        .args(["bench", "transport", "--payload", "3"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("multiple of 4 bytes"));
}

#[test]
fn realtime_runs_on_the_wall_clock() {
    let dir = out_dir("realtime");
    let t0 = std::time::Instant::now();
    run(&["configs/acfr.toml", "--realtime", "--duration", "3"], &dir);
    let s = summary(&dir);
    assert_eq!(s.cycles, 3);
    // Three 1 Hz ticks: the first at once, the last two seconds later.
    assert!(t0.elapsed() >= Duration::from_millis(1900), "{:?}", t0.elapsed());
    assert_no_children_left(&dir);
}

#[test]
fn a_small_stress_run_reports_every_field_and_leaves_nothing() {
    let dir = out_dir("stress");
    let out = asn()
        .args(["stress", "--nodes", "20", "--duration", "3", "--rate", "4", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Raw: the file's own keys, as any reader of stress.json sees them.
    let raw = common::raw_json(&dir.join("stress.json"));
    for key in [
        "nodes",
        "topology",
        "rate_hz",
        "duration_s",
        "cycles",
        "deadline_misses",
        "stage_overruns",
        "cycle_ms",
        "wakeup_lateness_ms",
        "startup_s",
        "cpu_percent",
        "rss_mb_total",
        "shm_mb",
        "messages_sent",
        "bytes_sent",
        "pk_spread",
        "sim_cpu_percent",
        "pss_mb_per_node",
        "rss_peak_mb_max",
    ] {
        assert!(raw.get(key).is_some(), "stress.json lacks {key}: {raw}");
    }
    let v = common::stress(&dir);
    assert_eq!(v.nodes, 20);
    assert_eq!(v.schema_version, asn_report::SCHEMA_VERSION);
    // Above five nodes the default tree is binary, as for `asn run --robots`.
    assert_eq!(v.topology, "tree:2");
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    assert!(config.contains("topology = \"tree:2\""), "{config}");
    assert!(v.cpu_percent > 0.0, "{v:?}");
    let (rss, pss) = (v.rss_mb_per_node, v.pss_mb_per_node);
    assert!(pss > 0.0 && pss <= rss, "{v:?}");
    // Every node runs every one of the 12 cycles, or the cycles it missed are counted.
    let run = v.cycles + v.deadline_misses;
    assert!(run >= 20 * 12, "{v:?}");
    assert!(v.cycle_ms.p99 > 0.0);
    assert!(dir.join("stress.hgrm").exists());
    assert_no_children_left(&dir);
}

#[test]
fn a_stress_staggers_by_default_runs_every_cycle_and_leaves_nothing() {
    // Staggered followers sleep to their own slot after the expected tick instead of waking on it.
    let dir = out_dir("stress-stagger");
    let out = asn()
        .args(["stress", "--nodes", "6", "--duration", "3", "--rate", "4", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = common::stress(&dir);
    assert!(v.stagger, "{v:?}");
    let run = v.cycles + v.deadline_misses;
    assert!(run >= 6 * 12, "{v:?}");
    assert_no_children_left(&dir);
}

#[test]
fn a_stress_the_machine_cannot_hold_is_refused_before_starting() {
    // Ten thousand nodes on a 0.02 m grid of the office: about 700 GB of memory.
    let out = asn()
        .args(["stress", "--nodes", "10000", "--grid-res", "0.02", "--duration", "1"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("10000 robots") && err.contains("needs about"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn a_team_of_unlike_robots_fuses_each_look_with_its_own_sensor() {
    let dir = out_dir("hetero");
    // Hornet sees twice as far, mozzy turns twice as fast, dragonfly is slower.
    let scenario = common::scenario_in(&dir, "hetero", |t| {
        t.replace(
            "start = [8.0, 7.0, 0.0]",
            "start = [8.0, 7.0, 0.0]\ndetection = { range_full_m = 2.0, range_max_m = 4.0, peak = 0.95 }",
        )
        .replace(
            "start = [5.0, 7.0, 180.0]",
            "start = [5.0, 7.0, 180.0]\nmax_rate_deg_s = 40",
        )
        .replace("start = [11.0, 7.0, 0.0]", "start = [11.0, 7.0, 0.0]\nspeed_m_s = 0.1")
        .replace("pictures = true", "pictures = false")
    });
    let scenario = scenario.to_string_lossy().to_string();
    run(&[&scenario, "--duration", "60"], &dir);
    let s = summary(&dir);
    // The monitor applies every look with the model of the robot that made it: had it used one
    // model for all, the nodes (which use their own) would part from it.
    let over = s.node_over_central_max.unwrap_or(f64::INFINITY);
    assert!(over <= 0.003, "a node rose {over} above the centralized filter");
    let same = out_dir("hetero-same");
    let plain = common::scenario_in(&same, "plain", |t| t.replace("pictures = true", "pictures = false"));
    run(&[&plain.to_string_lossy(), "--duration", "60"], &same);
    // A sensor of twice the reach covers more with its first looks (later the searches part ways).
    let central_at = |d: &Path, t: f64| {
        std::fs::read_to_string(d.join("pk.csv"))
            .unwrap_or_default()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
            .find(|f| f[0].parse::<f64>().ok() == Some(t))
            .and_then(|f| f[4].parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    let (a, b) = (central_at(&dir, 10.0), central_at(&same, 10.0));
    assert!(a > 1.5 * b, "at 10 s: unlike team {a}, like team {b}");
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    assert!(config.contains("range_max_m = 4.0"), "{config}");
    for d in [&dir, &same] {
        assert_no_children_left(d);
    }
}

#[test]
fn the_default_scenario_is_found_from_any_folder() {
    let dir = out_dir("elsewhere");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let out = asn()
        .current_dir(&dir)
        .args(["run", "--duration", "3", "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(summary(&dir.join("run")).scenario, "acfr");
    assert_no_children_left(&dir);
}

#[test]
fn a_stress_keeps_the_tree_it_is_given() {
    // A star of eight is what was asked: the placement of the robots must not re-form it.
    let dir = out_dir("stress-star");
    let out = asn()
        .args([
            "stress",
            "--nodes",
            "8",
            "--topology",
            "star",
            "--duration",
            "2",
            "--rate",
            "4",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(common::stress(&dir).topology, "star");
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    assert!(config.contains("topology = \"star\""), "{config}");
    assert_no_children_left(&dir);
}
