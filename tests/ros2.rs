//! asn on ROS 2, tested against an independent ROS 2 peer: Cyclone DDS's Python binding (the
//! middleware of rmw_cyclonedds_cpp), `tests/ros2/peer.py`. DDS discovery is multicast, so every
//! test runs the peer and asn inside a network namespace of its own with only loopback up; the
//! namespace goes when its last process ends, and no packet can leave the machine.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use asn_ros2::driver::DriverReport;
use common::*;
use serde_json::Value;

/// Runs the peer (`role`, its flags) in a new network namespace with only loopback up, and the asn
/// command `asn` beside it; returns what the peer saw. Untyped: the Python peer's own JSON, no
/// report of asn's, with what asn wrote on stderr as `stderr`.
fn peer(role: &[&str], asn: &[&str]) -> Option<Value> {
    peer_with(role, asn, &[])
}

/// `peer`, with `env` set for both.
fn peer_with(role: &[&str], asn: &[&str], env: &[(&str, &str)]) -> Option<Value> {
    let python = common::peer::python()?;
    let setup = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$@\"";
    let cyclone = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces></General></Domain></CycloneDDS>";
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("unshare")
        .args(["--net", "sh", "-c", setup, "sh"])
        .arg(python)
        .arg(root.join("tests/ros2/peer.py"))
        .args(role)
        .arg("--")
        .arg(env!("CARGO_BIN_EXE_asn"))
        .args(asn)
        .current_dir(root)
        .env("CYCLONEDDS_URI", cyclone)
        .envs(env.iter().copied())
        .output()
        .unwrap_or_else(|e| panic!("unshare: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().rev().find(|l| l.starts_with('{')).unwrap_or_else(|| {
        panic!(
            "the peer printed no result ({}):\n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let mut seen: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    seen["stderr"] = String::from_utf8_lossy(&out.stderr).into_owned().into();
    Some(seen)
}

/// `drivers/<robot>.json` of the run in `dir`.
fn driver(dir: &Path, robot: &str) -> DriverReport {
    report(&dir.join("drivers").join(format!("{robot}.json")))
}

/// The twists the peer received: (seconds since it started, linear.x, angular.z).
fn twists(seen: &Value) -> Vec<(f64, f64, f64)> {
    seen["twists"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|t| {
                    (
                        t[0].as_f64().unwrap_or(-1.0),
                        t[1].as_f64().unwrap_or(-1.0),
                        t[2].as_f64().unwrap_or(-1.0),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The paper's office as `configs/acfr-ros2.toml` has it (mozzy real), for `duration_s` on the wall
/// clock, with `on_crash`.
fn mixed_team(dir: &Path, duration_s: u32, on_crash: &str) -> PathBuf {
    config_in(dir, "acfr-ros2.toml", "mixed", |t| {
        t.replace("duration_s = 231", &format!("duration_s = {duration_s}"))
            .replace("on_crash = \"stop_all\"", &format!("on_crash = \"{on_crash}\""))
    })
}

/// mozzy's start and the room it is in, for the peer: the office's corridor (y 6.0 to 7.9 m).
const ROBOT: [&str; 14] = [
    "robot", "--robot", "mozzy", "--start", "5", "7", "3.14159", "--room", "1", "6.05", "15", "7.9", "--rate", "10",
];

const SPEED: f64 = 0.15;
const MAX_RATE: f64 = 20.0 * std::f64::consts::PI / 180.0;

#[test]
fn a_real_robot_on_ros2_searches_with_two_simulated_teammates() {
    let dir = out_dir("ros2-mixed");
    let scenario = mixed_team(&dir, 20, "stop_all");
    let out = dir.join("run");
    let (s, o) = (scenario.display().to_string(), out.display().to_string());
    let role: Vec<&str> = ROBOT.iter().copied().chain(["--out", &o]).collect();
    let Some(seen) = peer(&role, &["run", &s, "--out", &o]) else {
        return;
    };
    assert_eq!(seen["asn_exit"], 0, "{seen}");
    let tw = twists(&seen);
    let moving: Vec<_> = tw.iter().filter(|t| t.1 != 0.0).collect();
    let (first, last) = (moving.first().map_or(0.0, |t| t.0), moving.last().map_or(0.0, |t| t.0));
    assert!(last - first > 15.0, "moving commands from {first} to {last} s");
    // A Twist every period (they go out at 10 Hz) while the node commands.
    for w in tw.windows(2).filter(|w| w[0].0 >= first && w[1].0 <= last) {
        assert!(w[1].0 - w[0].0 <= 0.5, "no Twist between {} and {} s", w[0].0, w[1].0);
    }
    for t in &moving {
        assert!(
            (t.1 - SPEED).abs() < 1e-9,
            "linear.x {} against the platform's {SPEED}",
            t.1
        );
        assert!(t.2.abs() <= MAX_RATE + 1e-9, "angular.z {} over the turn rate", t.2);
    }
    assert!(moving.iter().any(|t| t.2 != 0.0), "the node steers");
    // The loop is closed: the peer's robot went where the commands took it.
    let end = &seen["end_pose"];
    let moved = (end[0].as_f64().unwrap_or(5.0) - 5.0).hypot(end[1].as_f64().unwrap_or(7.0) - 7.0);
    assert!(moved > 0.5, "the real robot moved {moved} m");
    let d = driver(&out, "mozzy");
    assert!(d.scans.forwarded >= 180, "{d:?}");
    assert!(d.poses.forwarded >= 180, "{d:?}");
    for (k, scans, poses) in [
        ("stale", d.scans.stale, d.poses.stale),
        ("wrong_frame", d.scans.wrong_frame, d.poses.wrong_frame),
        ("bad", d.scans.bad, d.poses.bad),
    ] {
        assert_eq!(scans, 0, "scans {k}: {d:?}");
        assert_eq!(poses, 0, "poses {k}: {d:?}");
    }
    for (k, n) in [
        ("safety_stops", d.safety_stops),
        ("twists_failed", d.twists_failed),
        ("commands_bad", d.commands_bad),
        ("commands_stale", d.commands_stale),
    ] {
        assert_eq!(n, 0, "{k}: {d:?}");
    }
    // The node may command before DDS has matched the peer: held until the sensors come.
    assert!(d.sensor_stops <= 10, "{d:?}");
    // The real robot's node fuses with its teammates: all nodes agree at the end.
    let pk: Vec<f64> = ["hornet", "mozzy", "dragonfly"]
        .iter()
        .map(|n| node(&out, n).pk_final)
        .collect();
    let spread = pk.iter().cloned().fold(f64::MIN, f64::max) - pk.iter().cloned().fold(f64::MAX, f64::min);
    assert!(pk.iter().all(|p| *p > 0.0), "{pk:?}");
    eprintln!("nodes' P_k at the end: {pk:?}");
    assert!(spread <= 0.02, "nodes' P_k {pk:?}");
    let m = node(&out, "mozzy");
    assert_eq!(m.bad_messages, 0, "{m:?}");
    // The simulator played only the two others.
    let truth = std::fs::read_to_string(out.join("ground_truth.csv")).unwrap_or_default();
    assert!(
        truth.contains(",hornet,") && !truth.contains(",mozzy,"),
        "{}",
        &truth[..truth.len().min(300)]
    );
    assert_no_children_left(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_driver_stops_the_robot_when_its_sensors_or_its_node_fail() {
    let dir = out_dir("ros2-stop");
    let scenario = mixed_team(&dir, 20, "keep_running");
    let out = dir.join("run");
    let (s, o) = (scenario.display().to_string(), out.display().to_string());
    let role: Vec<&str> = ROBOT
        .iter()
        .copied()
        .chain(["--out", &o, "--mute-sensors-at", "4", "--unmute-sensors-at", "6"])
        .chain(["--stop-node-at", "8", "--cont-node-at", "11.5", "--kill-node-at", "15"])
        .collect();
    let Some(seen) = peer(&role, &["run", &s, "--out", &o]) else {
        return;
    };
    let ev = &seen["events"];
    for e in ["mute", "unmute", "stop", "cont", "kill"] {
        assert_eq!(ev[e][1], 1, "{e}: {seen}");
    }
    let at = |e: &str| ev[e][0].as_f64().unwrap_or(f64::NAN);
    let tw = twists(&seen);
    let zero_after = |t0: f64| {
        tw.iter()
            .find(|t| t.0 > t0 && t.1 == 0.0)
            .map_or(f64::INFINITY, |t| t.0 - t0)
    };
    let moving_after = |t0: f64| {
        tw.iter()
            .find(|t| t.0 > t0 && t.1 > 0.0)
            .map_or(f64::INFINITY, |t| t.0 - t0)
    };
    let moving_before = |t0: f64| tw.iter().any(|t| t.0 < t0 && t.1 > 0.0);
    // No scan or pose: the node's command is held once the last ones are 1.25 periods old (counted
    // from their arrival, before the peer went quiet), within a driver period or two after that.
    assert!(moving_before(at("mute")), "moving before the sensors went quiet");
    let blind = zero_after(at("mute"));
    assert!(blind <= 1.25 + 0.5, "zero {blind} s after the sensors went quiet");
    let seeing = moving_after(at("unmute"));
    assert!(seeing <= 1.5, "moving again {seeing} s after the sensors came back");
    // Hung: zero within one period after the deadline it missed (the command lives 1.25 periods,
    // counted from when it came, which was before the signal).
    assert!(moving_before(at("stop")), "moving before the node stopped");
    let hung = zero_after(at("stop"));
    assert!(hung <= 1.25 + 0.5, "zero {hung} s after the node stopped");
    for t in tw.iter().filter(|t| t.0 > at("stop") + hung && t.0 < at("cont")) {
        assert_eq!(t.1, 0.0, "moving at {} s while the node is stopped", t.0);
    }
    let resumed = moving_after(at("cont"));
    assert!(resumed <= 2.0, "commands resumed {resumed} s after SIGCONT");
    // Dead: zero within one period, and zero from then on at the driver's rate.
    let dead = zero_after(at("kill"));
    assert!(dead <= 1.0, "zero {dead} s after the node was killed");
    let after: Vec<_> = tw.iter().filter(|t| t.0 > at("kill") + dead).collect();
    assert!(
        after.iter().all(|t| t.1 == 0.0 && t.2 == 0.0),
        "moving after the node died"
    );
    assert!(after.len() >= 30, "zero kept coming: {} twists", after.len());
    let d = driver(&out, "mozzy");
    assert_eq!(d.node_deaths, 1, "{d:?}");
    assert!(d.safety_stops >= 2, "{d:?}");
    assert!(d.sensor_stops >= 1, "{d:?}");
    assert_no_children_left(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The driver's peak memory while a peer floods it: its own, about 20 MB, and what RustDDS may hold
/// for the flooding writer's incomplete samples (`asn_ros2::dds::MAX_PENDING_BYTES_PER_WRITER`,
/// 8 MiB) with room to spare. Unbounded, the flood below took it over 300 MB, the forged fragment to
/// 4 GB.
const FLOOD_PEAK_RSS_MB: f64 = 80.0;

#[test]
fn a_flood_of_oversized_samples_leaves_the_driver_s_memory_bounded() {
    let dir = out_dir("ros2-flood");
    let scenario = mixed_team(&dir, 15, "stop_all");
    let out = dir.join("run");
    let (s, o) = (scenario.display().to_string(), out.display().to_string());
    // 16 MB scans at 5 Hz from a second writer on /scan beside the robot's own, and at 5 s one forged
    // DATAFRAG that announces a sample of 4 GiB.
    let role: Vec<&str> = ROBOT
        .iter()
        .copied()
        .chain(["--out", &o, "--flood-mb", "16", "--flood-hz", "5"])
        .chain(["--forge-datafrag-at", "5"])
        .collect();
    let Some(seen) = peer(&role, &["run", &s, "--out", &o]) else {
        return;
    };
    assert_eq!(seen["asn_exit"], 0, "{seen}");
    let sent = seen["flood"]["sent"].as_u64().unwrap_or(0);
    assert!(sent >= 50, "{sent} oversized scans sent");
    assert!(seen["events"]["forge"].is_array(), "no forged DATAFRAG sent");
    let peak = seen["driver"]["hwm_mb"].as_f64().unwrap_or(0.0);
    eprintln!("the driver's peak RSS under the flood: {peak:.1} MB");
    assert!(peak > 0.0, "the driver's memory was not seen: {}", seen["driver"]);
    assert!(peak < FLOOD_PEAK_RSS_MB, "the driver's peak RSS {peak:.1} MB");
    let d = driver(&out, "mozzy");
    let reported = d.participant.metrics.max_rss_mb;
    assert!(
        reported < FLOOD_PEAK_RSS_MB,
        "the driver reports a peak RSS {reported:.1} MB"
    );
    // The robot's own scans still came through, and not one oversized scan reached the driver.
    assert!(d.scans.forwarded >= 100, "{d:?}");
    assert_eq!(d.scans.bad, 0, "{d:?}");
    assert!(d.poses.forwarded >= 100, "{d:?}");
    assert_no_children_left(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_simulator_s_robots_are_ros2_robots_with_ros2() {
    let dir = out_dir("ros2-sim");
    let o = dir.join("run").display().to_string();
    // The domain as ROS 2 nodes take it, from ROS_DOMAIN_ID.
    let Some(seen) = peer_with(
        &["watch", "--domain", "7", "--robots", "hornet", "mozzy", "dragonfly"],
        &[
            "run",
            "configs/acfr.toml",
            "--realtime",
            "--duration",
            "8",
            "--ros2",
            "--out",
            &o,
        ],
        &[("ROS_DOMAIN_ID", "7")],
    ) else {
        return;
    };
    assert_eq!(seen["asn_exit"], 0, "{seen}");
    for r in ["hornet", "mozzy", "dragonfly"] {
        let v = &seen["robots"][r];
        let times = |k: &str| -> Vec<f64> {
            v[k].as_array()
                .map(|a| a.iter().filter_map(|t| t.as_f64()).collect())
                .unwrap_or_default()
        };
        let (scans, poses) = (times("scans"), times("poses"));
        assert!(scans.len() >= 7 && poses.len() >= 7, "{r}: {v}");
        // At the scan rate: one a period.
        for w in scans.windows(2) {
            assert!((w[1] - w[0] - 1.0).abs() < 0.3, "{r}: scans {} s apart", w[1] - w[0]);
        }
        assert_eq!(v["beams"], 181, "{r}");
        assert_eq!(v["scan_frame"], format!("{r}/base_scan"));
        assert_eq!(v["pose_frame"], "map");
        // REP-105: map -> odom -> base_link each cycle, the laser on base_link in /tf_static.
        let tf = |pair: &str| seen["tf"][pair].as_array().cloned().unwrap_or_default();
        let odom = tf(&format!("map {r}/odom"));
        let base = tf(&format!("{r}/odom {r}/base_link"));
        assert!(odom.len() >= 7 && base.len() >= 7, "{r}: {}", seen["tf"]);
        assert!(
            odom.iter().all(|t| t[1] == 0.0 && t[2] == 0.0),
            "{r}: odom is the map's frame"
        );
        let xy = |t: &Value| (t[1].as_f64().unwrap_or(-1.0), t[2].as_f64().unwrap_or(-1.0));
        assert!(
            base.iter()
                .map(xy)
                .all(|(x, y)| (0.0..16.0).contains(&x) && (0.0..14.0).contains(&y)),
            "{r}: {base:?}"
        );
        let (first, last) = (xy(&base[0]), xy(&base[base.len() - 1]));
        assert!((last.0 - first.0).hypot(last.1 - first.1) > 0.1, "{r} moved in /tf");
        assert_eq!(
            seen["tf_static"][format!("{r}/base_link {r}/base_scan")],
            serde_json::json!([0.0, 0.0, 0.0, 1.0]),
            "{r}: {}",
            seen["tf_static"]
        );
    }
    // /map as map_server has it, read by a reader that came after it was published.
    let map = asn_world::map::OccupancyMap::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/acfr.yaml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let g = &seen["map"];
    assert_eq!(g["frame"], "map", "{g}");
    assert_eq!(g["width"], map.width as u64);
    assert_eq!(g["height"], map.height as u64);
    assert_eq!(g["len"], (map.width * map.height) as u64);
    assert!(
        (g["resolution"].as_f64().unwrap_or(0.0) - map.resolution_m).abs() < 1e-6,
        "{g}"
    );
    assert_eq!(g["origin"], serde_json::json!(map.origin_m));
    let count = |v: i8| {
        (0..map.height)
            .flat_map(|row| (0..map.width).map(move |col| (col, row)))
            .filter(|&(c, r)| map.occupancy(c, r) == v)
            .count() as u64
    };
    assert_eq!(
        (g["unknown"].as_u64(), g["free"].as_u64(), g["occupied"].as_u64()),
        (Some(count(-1)), Some(count(0)), Some(count(100))),
        "{g}"
    );
    let row0: Vec<i64> = (0..map.width).map(|c| map.occupancy(c, 0) as i64).collect();
    assert_eq!(g["first_row"], serde_json::json!(row0));
    // Every node's estimate as a map layer on the filter's grid (0.1 m over the office).
    for r in ["hornet", "mozzy", "dragonfly"] {
        let e = &seen["estimates"][r];
        assert!(e["count"].as_u64().unwrap_or(0) >= 6, "{r}: {e}");
        assert_eq!(e["frame"], "map", "{r}: {e}");
        assert!((e["resolution"].as_f64().unwrap_or(0.0) - 0.1).abs() < 1e-6, "{r}: {e}");
        let cells = e["width"].as_u64().unwrap_or(0) * e["height"].as_u64().unwrap_or(0);
        assert!(cells > 20_000 && e["len"].as_u64() == Some(cells), "{r}: {e}");
        assert_eq!((e["max"].as_i64(), e["min"].as_i64()), (Some(100), Some(0)), "{r}: {e}");
        assert!(e["nonzero"].as_u64().unwrap_or(0) > 1000, "{r}: {e}");
    }
    // /clock: the stamps' time, once a cycle.
    let clock: Vec<f64> = seen["clock"]
        .as_array()
        .map(|a| a.iter().filter_map(|t| t.as_f64()).collect())
        .unwrap_or_default();
    assert!(clock.len() >= 7, "{clock:?}");
    assert!(clock.windows(2).all(|w| (w[1] - w[0] - 1.0).abs() < 0.3), "{clock:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_laser_in_another_frame_is_named_once_and_a_robot_that_never_moved_exits_5() {
    let dir = out_dir("ros2-frame");
    let scenario = mixed_team(&dir, 8, "stop_all");
    let out = dir.join("run");
    let (s, o) = (scenario.display().to_string(), out.display().to_string());
    let role: Vec<&str> = ROBOT
        .iter()
        .copied()
        .chain(["--laser-frame", "laser", "--out", &o])
        .collect();
    // The scenario's domain_id (0) wins over the environment's.
    let Some(seen) = peer_with(&role, &["run", &s, "--out", &o], &[("ROS_DOMAIN_ID", "9")]) else {
        return;
    };
    assert_eq!(seen["asn_exit"], 5, "{seen}");
    let d = driver(&out, "mozzy");
    assert!(d.scans.wrong_frame >= 40 && d.scans.forwarded == 0, "{d:?}");
    assert!(d.poses.forwarded >= 40, "the poses came on domain 0: {d:?}");
    assert!(d.never_moved(), "{d:?}");
    let log = std::fs::read_to_string(out.join("logs/mozzy.driver.log")).unwrap_or_default();
    let warned: Vec<&str> = log.lines().filter(|l| l.contains("in frame `laser`")).collect();
    assert_eq!(warned.len(), 1, "{log}");
    assert!(
        warned[0].contains("robots[1].driver.laser_frame = \"laser\""),
        "{}",
        warned[0]
    );
    let stderr = seen["stderr"].as_str().unwrap_or_default();
    let last: Vec<&str> = stderr.lines().filter(|l| l.contains("never moved")).collect();
    assert_eq!(last.len(), 1, "{stderr}");
    assert!(
        last[0].contains("mozzy") && last[0].contains("another frame"),
        "{}",
        last[0]
    );
    assert_no_children_left(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_driver_places_the_laser_where_the_robot_s_tf_static_says() {
    let dir = out_dir("ros2-tf-static");
    let scenario = mixed_team(&dir, 12, "stop_all");
    let out = dir.join("run");
    let (s, o) = (scenario.display().to_string(), out.display().to_string());
    // A laser named `laser` (not the scenario's `base_scan`), 0.12 m ahead of the base.
    let role: Vec<&str> = ROBOT
        .iter()
        .copied()
        .chain(["--laser-frame", "laser", "--tf-static", "0.12", "0", "0", "--out", &o])
        .collect();
    let Some(seen) = peer(&role, &["run", &s, "--out", &o]) else {
        return;
    };
    assert_eq!(seen["asn_exit"], 0, "{seen}");
    let d = driver(&out, "mozzy");
    assert_eq!(d.laser_from_tf.as_deref(), Some("laser"), "{d:?}");
    // Scans that came before the latched /tf_static did cannot be placed yet: a few at most.
    assert!(d.scans.forwarded >= 90 && d.scans.wrong_frame <= 10, "{d:?}");
    assert!(!d.never_moved(), "{d:?}");
    assert_no_children_left(&out);
}

#[test]
fn a_real_robot_in_a_lockstep_run_is_refused_in_one_line() {
    let dir = out_dir("ros2-lockstep");
    let scenario = config_in(&dir, "acfr-ros2.toml", "lockstep", |t| {
        t.replace("clock = \"realtime\"", "clock = \"lockstep\"")
    });
    let out = asn()
        .arg("run")
        .arg(&scenario)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("robots[1].driver") && err.contains("realtime"), "{err}");
    let bad = config_in(&dir, "acfr-ros2.toml", "topic", |t| {
        t.replace("cmd_vel = \"/cmd_vel\"", "cmd_vel = \"cmd vel\"")
    });
    let out = asn().arg("run").arg(&bad).output().unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("robots[1].driver.cmd_vel"), "{err}");
    // Two real robots on the same topics would drive each other's bases.
    let twins = config_in(&dir, "acfr-ros2.toml", "twins", |t| {
        let d = "driver = { kind = \"ros2\", scan = \"/scan\", pose = \"/amcl_pose\", cmd_vel = \"/cmd_vel\" }";
        t.replace("start = [11.0, 7.0, 0.0]", &format!("start = [11.0, 7.0, 0.0]\n{d}"))
    });
    let refused = |args: &[&str], want: &str| {
        let out = asn().arg("run").args(args).output().unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(want), "{args:?}: {err}");
    };
    refused(&[&twins.display().to_string()], "robots[2].driver.scan");
    let real = config_in(&dir, "acfr-ros2.toml", "real", |t| t);
    refused(&[&real.display().to_string(), "--robots", "4"], "--robots");
    refused(&["configs/acfr.toml", "--ros2"], "--realtime");
    let clash = scenario_in(&dir, "clash", |t| {
        t.replace("name = \"mozzy\"", "name = \"a-b\"")
            .replace("name = \"dragonfly\"", "name = \"a_b\"")
    });
    refused(
        &[&clash.display().to_string(), "--realtime", "--ros2"],
        "would share the topics",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
