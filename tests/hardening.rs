//! asn tried as an attacker and as a careless user would: paused processes, two runs on one folder,
//! a hostile local user, absurd numbers, poisoned grids, full disks and killed writers. Every case is
//! injected into a real multi-process run; exit codes and what is left behind are checked.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::{
    asn, assert_no_children_left, is_root, needs, out_dir, processes_of_run, run, scenario_in, signal, state_of,
    summary, wait_for_roles, wait_or_kill,
};

const LIMIT: Duration = Duration::from_secs(180);

fn spawn_run(args: &[&str], dir: &Path) -> std::process::Child {
    asn()
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        // Its own process group, as a shell gives a job: Ctrl-Z then stops the launcher.
        .process_group(0)
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"))
}

use std::os::unix::process::CommandExt;

#[test]
fn paused_processes_are_waited_for_and_the_results_do_not_change() {
    // SIGSTOP for 200 ms then SIGCONT, what a debugger attaching or Ctrl-Z does to a process, on the
    // simulator, a node and the monitor in turn: the run goes on, and a lockstep run gives the very
    // figures an undisturbed run with the same seed gives.
    let (paused, quiet) = (out_dir("paused"), out_dir("paused-ref"));
    let args = ["configs/acfr.toml", "--duration", "1500", "--seed", "4"];
    let mut child = spawn_run(&args, &paused);
    let procs = wait_for_roles(&paused, &["sim", "hornet", "mozzy", "monitor"]);
    for round in 0..3 {
        for role in ["sim", "mozzy", "monitor"] {
            let Some((pid, _)) = procs.iter().find(|(_, r)| r == role) else {
                continue;
            };
            signal(*pid, "STOP");
            std::thread::sleep(Duration::from_millis(200));
            signal(*pid, "CONT");
            std::thread::sleep(Duration::from_millis(100 + 50 * round));
        }
    }
    let status = wait_or_kill(&mut child, LIMIT);
    assert_eq!(status.code(), Some(0), "a paused process ended the run");
    run(&args, &quiet);
    let (a, b) = (summary(&paused), summary(&quiet));
    assert_eq!(a.cycles, 1500);
    assert_eq!(a.pk_final_per_node, b.pk_final_per_node, "pk_final_per_node");
    assert_eq!(a.messages_sent, b.messages_sent, "messages_sent");
    assert_eq!(a.collisions, b.collisions, "collisions");
    assert_eq!(
        a.affinity_to_central_min, b.affinity_to_central_min,
        "affinity_to_central_min"
    );
    assert_no_children_left(&paused);
}

#[test]
fn ctrl_z_stops_the_whole_run_and_fg_continues_it() {
    let dir = out_dir("ctrl-z");
    let mut child = spawn_run(&["configs/acfr.toml", "--duration", "1500"], &dir);
    let procs = wait_for_roles(&dir, &["sim", "hornet", "mozzy", "dragonfly", "monitor"]);
    std::thread::sleep(Duration::from_millis(500));
    signal(child.id() as i32, "TSTP");
    let all_stopped = || procs.iter().all(|(pid, _)| state_of(*pid) == Some('T'));
    let mut stopped = false;
    for _ in 0..100 {
        if all_stopped() && state_of(child.id() as i32) == Some('T') {
            stopped = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(stopped, "not every process stopped: {procs:?}");
    std::thread::sleep(Duration::from_millis(300));
    signal(child.id() as i32, "CONT");
    let status = wait_or_kill(&mut child, LIMIT);
    assert_eq!(status.code(), Some(0));
    assert_eq!(summary(&dir).cycles, 1500);
    assert_no_children_left(&dir);
}

#[test]
fn a_node_stopped_on_the_wall_clock_counts_the_cycles_it_missed() {
    let dir = out_dir("stall");
    let cfg = scenario_in(&dir, "fast", |t| {
        t.replace("period_s = 1.0", "period_s = 0.2")
            .replace("pictures = true", "pictures = false")
    });
    let out = dir.join("run");
    let mut child = spawn_run(
        &[cfg.to_str().unwrap_or_default(), "--realtime", "--duration", "6"],
        &out,
    );
    let procs = wait_for_roles(&out, &["mozzy", "sim"]);
    std::thread::sleep(Duration::from_millis(1500));
    let mozzy = procs.iter().find(|(_, r)| r == "mozzy").map(|p| p.0).unwrap_or(0);
    signal(mozzy, "STOP");
    std::thread::sleep(Duration::from_millis(1200));
    signal(mozzy, "CONT");
    let status = wait_or_kill(&mut child, LIMIT);
    assert_eq!(status.code(), Some(0), "a stalled node ended the run");
    let node = common::node(&out, "mozzy");
    let ex = &node.participant.executor;
    let missed = ex.missed_cycles;
    assert!(missed >= 3, "1.2 s stopped at 5 Hz, yet {missed} missed cycles: {ex:?}");
    let s = summary(&out);
    assert!(s.deadline_misses >= missed, "{s:?}");
    assert_no_children_left(&out);
}

#[test]
fn ctrl_c_and_sigterm_in_lockstep_leave_a_summary_of_the_cycles_run() {
    for (sig, code) in [("INT", 130), ("TERM", 143)] {
        let dir = out_dir(&format!("stop-{sig}"));
        let mut child = spawn_run(&["configs/acfr.toml", "--duration", "100000"], &dir);
        wait_for_roles(&dir, &["sim", "monitor"]);
        std::thread::sleep(Duration::from_millis(2500));
        signal(child.id() as i32, sig);
        let status = wait_or_kill(&mut child, LIMIT);
        assert_eq!(status.code(), Some(code), "SIG{sig}");
        let s = summary(&dir);
        let cycles = s.cycles;
        assert!(cycles > 50, "SIG{sig}: the summary says {cycles} cycles: {s:?}");
        assert!(s.interrupted);
        assert!(common::sim(&dir).stopped);
        let rows = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
        assert!(rows.lines().count() as u64 > 3 * (cycles - 2), "pk.csv is short");
        assert_no_children_left(&dir);
    }
}

#[test]
fn two_runs_never_share_an_output_folder() {
    let (dir, reference) = (out_dir("shared-out"), out_dir("shared-out-ref"));
    let args = ["configs/acfr.toml", "--duration", "600", "--seed", "3"];
    let mut first = spawn_run(&args, &dir);
    wait_for_roles(&dir, &["sim"]);
    let second = asn()
        .args(["run", "configs/acfr.toml", "--duration", "600", "--seed", "8", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(err.contains("another asn run"), "{err}");
    assert_eq!(wait_or_kill(&mut first, LIMIT).code(), Some(0));
    // The first run's figures are its own seed's, not the other's.
    run(&args, &reference);
    let (a, b) = (summary(&dir), summary(&reference));
    assert_eq!(a.seed, 3);
    assert_eq!(a.pk_final_per_node, b.pk_final_per_node);
    // A finished folder is refused as well.
    let again = asn()
        .args(["run", "configs/acfr.toml", "--duration", "5", "--out"])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds a finished run"));
}

#[test]
fn runs_started_in_the_same_second_get_their_own_folders() {
    let root = out_dir("same-second");
    std::fs::create_dir_all(&root).unwrap_or_else(|e| panic!("{e}"));
    let start = |_: usize| {
        Command::new(env!("CARGO_BIN_EXE_asn"))
            .current_dir(&root)
            .args(["run"])
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr.toml"))
            .args(["--duration", "3"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let mut kids: Vec<_> = (0..2).map(start).collect();
    for k in &mut kids {
        assert_eq!(wait_or_kill(k, LIMIT).code(), Some(0));
    }
    let folders: Vec<_> = std::fs::read_dir(root.join("runs"))
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    assert_eq!(folders.len(), 2, "{folders:?}");
    for f in folders {
        assert_eq!(summary(&f).cycles, 3);
    }
}

/// Bad numbers in a scenario: each is refused at load time, in one line naming the field, with
/// exit code 2, fast, and with nothing started or left behind.
#[test]
fn out_of_range_numbers_are_refused_before_anything_starts() {
    let dir = out_dir("ranges");
    let maps = dir.join("maps");
    std::fs::create_dir_all(&maps).unwrap_or_else(|e| panic!("{e}"));
    let pgm = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/acfr.pgm");
    let map_with = |name: &str, res: &str| {
        let yaml = maps.join(format!("{name}.yaml"));
        let text = format!(
            "image: {}\nresolution: {res}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
            pgm.display()
        );
        std::fs::write(&yaml, text).unwrap_or_else(|e| panic!("{e}"));
        yaml
    };
    let (huge_res, tiny_res) = (map_with("huge", "1e9"), map_with("tiny", "1e-9"));
    let acfr_map = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/acfr.yaml");
    let acfr_map = acfr_map.to_string_lossy().to_string();
    let acfr_map2 = acfr_map.clone();
    let acfr_map3 = acfr_map.clone();
    let acfr_map4 = acfr_map.clone();
    // A PNG that says it is 20000 x 20000 (its header is all that is read before it is refused).
    let huge_png = maps.join("huge.png");
    let chunk = |kind: &[u8], data: &[u8]| {
        // Length, type, data, and the CRC-32 of type and data, as PNG wants them.
        let mut c: u32 = !0;
        for &b in kind.iter().chain(data) {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend(kind);
        out.extend(data);
        out.extend((!c).to_be_bytes());
        out
    };
    let mut ihdr = 20000u32.to_be_bytes().to_vec();
    ihdr.extend(20000u32.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(b"IDAT", &[]));
    png.extend(chunk(b"IEND", &[]));
    std::fs::write(&huge_png, &png).unwrap_or_else(|e| panic!("{e}"));
    let depot = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/maps/depot.yaml")
        .to_string_lossy()
        .to_string();
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "budget-neg",
            Box::new(|t| t.replace("fusion = 150", "fusion = -1")),
            "budgets_ms.fusion",
        ),
        (
            "budget-nan",
            Box::new(|t| t.replace("fusion = 150", "fusion = nan")),
            "budgets_ms.fusion",
        ),
        (
            "budget-inf",
            Box::new(|t| t.replace("planning = 400", "planning = inf")),
            "budgets_ms.planning",
        ),
        (
            "speed",
            Box::new(|t| t.replace("speed_m_s = 0.15", "speed_m_s = 1e9")),
            "platform.speed_m_s",
        ),
        (
            "beams",
            Box::new(|t| t.replace("beams = 181", "beams = 100000000")),
            "laser.beams",
        ),
        (
            "grid",
            Box::new(|t| t.replace("resolution_m = 0.1", "resolution_m = 0.0001")),
            "filter.resolution_m",
        ),
        (
            "grid-cells",
            Box::new(move |t| {
                t.replace(&acfr_map3, &depot)
                    .replace("resolution_m = 0.1", "resolution_m = 0.01")
                    .replace("sigma_m_s = 0.35\nd_thresh", "sigma_m_s = 0.2\nd_thresh")
            }),
            "cells are allowed",
        ),
        (
            "horizon",
            Box::new(|t| {
                t.replace(
                    "half_distance_m = 10.0",
                    "half_distance_m = 10.0\nhorizon_steps = 1000000",
                )
            }),
            "planner.horizon_steps",
        ),
        (
            "forever",
            Box::new(|t| {
                t.replace("duration_s = 231", "duration_s = 1e300")
                    .replace("period_s = 1.0", "period_s = 1e-9")
            }),
            "period_s",
        ),
        (
            "long",
            Box::new(|t| {
                t.replace("duration_s = 231", "duration_s = 900000")
                    .replace("period_s = 1.0", "period_s = 0.01")
            }),
            "cycles",
        ),
        (
            "noise",
            Box::new(|t| t.replace("noise_sigma_m = 0.01", "noise_sigma_m = inf")),
            "laser.noise_sigma_m",
        ),
        (
            "range",
            Box::new(|t| t.replace("range_max_m = 10.0", "range_max_m = 1e9")),
            "laser.range_max_m",
        ),
        (
            "weight",
            Box::new(|t| {
                t.replace(
                    "sigma_m = 1.0, weight = 1.0 },  # lab",
                    "sigma_m = 1.0, weight = nan },",
                )
            }),
            "prior.components[0].weight",
        ),
        (
            "snapshot",
            Box::new(|t| t.replace("snapshots_s = [12, 40, 148, 208]", "snapshots_s = [12, nan]")),
            "output.snapshots_s[1]",
        ),
        (
            "map-huge",
            Box::new(move |t| t.replace(&acfr_map, huge_res.to_str().unwrap_or_default())),
            "resolution",
        ),
        (
            "map-tiny",
            Box::new(move |t| t.replace(&acfr_map2, tiny_res.to_str().unwrap_or_default())),
            "resolution",
        ),
        (
            "map-device",
            Box::new(move |t| t.replace(&acfr_map4, "/dev/zero")),
            "not a regular file",
        ),
        (
            "prior-image-huge",
            Box::new(move |t| {
                let head = t.split("[prior]").next().unwrap_or_default().to_string();
                let tail = t.split("# \"one_step\"").nth(1).unwrap_or_default().to_string();
                format!(
                    "{head}[prior]\nkind = \"image\"\nimage = \"{}\"\n\n# \"one_step\"{tail}",
                    huge_png.display()
                )
            }),
            "pixels",
        ),
        (
            "prior-mixed",
            Box::new(|t| t.replace("kind = \"gaussians\"", "kind = \"uniform\"")),
            "prior.components",
        ),
        (
            "laser-tiny",
            Box::new(|t| t.replace("range_max_m = 10.0", "range_max_m = 1e-300")),
            "got 1e-300",
        ),
        (
            "no-cycle",
            Box::new(|t| t.replace("duration_s = 231", "duration_s = 0.5")),
            "duration_s",
        ),
    ];
    for (name, edit, field) in cases {
        let cfg = scenario_in(&dir, name, edit);
        let mut child = asn()
            .arg("run")
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join(format!("out-{name}")))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"));
        let status = wait_or_kill(&mut child, Duration::from_secs(60));
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        assert_eq!(status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(field), "{name}: `{err}` should name {field}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: one line, got `{err}`");
        assert!(!err.contains("panicked"), "{name}");
        assert!(
            !dir.join(format!("out-{name}/config.toml")).exists(),
            "{name}: nothing is written"
        );
    }
    // Flags as well.
    for (args, flag) in [
        (vec!["run", "configs/acfr.toml", "--robots", "100000"], "--robots"),
        (vec!["run", "configs/acfr.toml", "--duration", "1e12"], "duration_s"),
        (vec!["stress", "--nodes", "100000"], "--nodes"),
        (vec!["stress", "--nodes", "3", "--rate", "1e9"], "--rate"),
        (vec!["stress", "--nodes", "3", "--grid-res", "1e-6"], "--grid-res"),
        (vec!["stress", "--nodes", "3", "--topology", "ring"], "--topology"),
        (vec!["stress", "--nodes", "3", "--spacing", "0"], "--spacing"),
    ] {
        let out = asn().args(&args).output().unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: `{err}` should name {flag}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn a_robot_name_check_of_ten_thousand_robots_is_quick_and_names_the_twin() {
    let dir = out_dir("names");
    let mut robots = String::new();
    for i in 0..10_000 {
        let name = if i == 9_999 { "r17".to_string() } else { format!("r{i}") };
        robots.push_str(&format!("\n[[robots]]\nname = \"{name}\"\nstart = [8.0, 7.0, 0.0]\n"));
    }
    let cfg = scenario_in(&dir, "twins", |t| {
        let head = t.split("[[robots]]").next().unwrap_or_default().to_string();
        let tail = t.split("[network]").nth(1).unwrap_or_default().to_string();
        format!("{head}{robots}\n[network]{tail}")
    });
    let out = asn()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("field `robots[9999].name`: `r17` is used twice (first by robots[17])"),
        "{err}"
    );
}

/// Overwrites `cells` grid cells with NaN in every grid sample `sender` has in shared memory, as a
/// buggy or hostile neighbour would; returns how many samples it poisoned.
fn poison_grids(prefix: &str, sender: u32, cells: usize) -> usize {
    use std::os::fd::AsFd;
    let mut poisoned = 0;
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !name.starts_with(prefix) || !name.ends_with(".data") {
            continue;
        }
        let Ok(f) = std::fs::OpenOptions::new().read(true).write(true).open(e.path()) else {
            continue;
        };
        let len = f.metadata().map(|m| m.len() as usize).unwrap_or(0);
        let Some(size) = std::num::NonZeroUsize::new(len) else {
            continue;
        };
        // SAFETY: a shared mapping of a file we opened; only u32/f32 words inside it are touched.
        let Ok(base) = (unsafe {
            nix::sys::mman::mmap(
                None,
                size,
                nix::sys::mman::ProtFlags::PROT_READ | nix::sys::mman::ProtFlags::PROT_WRITE,
                nix::sys::mman::MapFlags::MAP_SHARED,
                f.as_fd(),
                0,
            )
        }) else {
            continue;
        };
        let words = base.as_ptr() as *mut u32;
        let n = len / 4;
        for i in 0..n.saturating_sub(18 + 1100) {
            // SAFETY: i + 18 + 1100 < n words of the mapping.
            unsafe {
                let w = |k: usize| *words.add(i + k);
                // A link frame's LinkHeader (18 words): sender, kind 2 (a grid), cycle, grid cycle,
                // number, encoding 0 (raw), width 160, height 140, resolution 0.1, ...
                let link_grid = w(0) == sender
                    && w(1) == 2
                    && w(7) == 0
                    && w(8) == 160
                    && w(9) == 140
                    && f32::from_bits(w(10)) == 0.1;
                if link_grid {
                    for k in 0..cells {
                        *words.add(i + 18 + 1000 + k) = f32::NAN.to_bits();
                    }
                    poisoned += 1;
                }
            }
        }
        // SAFETY: unmapping what was mapped above.
        let _ = unsafe { nix::sys::mman::munmap(base, len) };
    }
    poisoned
}

#[test]
fn a_poisoned_grid_is_counted_and_dropped_never_fused() {
    let dir = out_dir("poison");
    let mut child = spawn_run(&["configs/acfr.toml", "--duration", "300"], &dir);
    let procs = wait_for_roles(&dir, &["sim", "hornet", "monitor"]);
    let hornet = procs.iter().find(|(_, r)| r == "hornet").map(|p| p.0).unwrap_or(0);
    let env = std::fs::read(format!("/proc/{hornet}/environ")).unwrap_or_default();
    let prefix = String::from_utf8_lossy(&env)
        .split('\0')
        .find_map(|v| v.strip_prefix("ASN_IPC_PREFIX=").map(String::from))
        .unwrap_or_else(|| panic!("the node has no ASN_IPC_PREFIX"));
    let mut poisoned = 0;
    while child.try_wait().ok().flatten().is_none() {
        poisoned += poison_grids(&prefix, 0, 50);
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = wait_or_kill(&mut child, LIMIT);
    assert_eq!(status.code(), Some(0), "a poisoned grid crashed the run");
    assert!(poisoned > 0, "no grid sample of hornet was found to poison");
    let s = summary(&dir);
    assert!(s.bad_messages > 0, "nothing was rejected: {s:?}");
    assert!(
        s.security.bad_grid > 0,
        "the poisoned grids were not counted as such: {:?}",
        s.security
    );
    // No node can know more than the centralized filter of every observation (NaN spread as
    // "P_k = 1" did).
    let central = common::monitor(&dir).pk_central_final;
    assert!(central.is_finite() && central < 0.999, "central P_k {central}");
    for (name, &pk) in &s.pk_final_per_node {
        assert!(
            pk.is_finite() && pk <= central + 1e-3,
            "{name}: P_k {pk} after poisoned grids, central {central}"
        );
    }
    let rows = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    assert!(!rows.to_lowercase().contains("nan"), "a NaN reached pk.csv");
    assert_no_children_left(&dir);
}

#[test]
fn a_killed_simulator_leaves_the_figures_of_those_that_reported() {
    let dir = out_dir("sim-killed");
    let mut child = spawn_run(&["configs/acfr.toml", "--duration", "100000"], &dir);
    let procs = wait_for_roles(&dir, &["sim", "monitor"]);
    std::thread::sleep(Duration::from_millis(2500));
    let sim = procs.iter().find(|(_, r)| r == "sim").map(|p| p.0).unwrap_or(0);
    signal(sim, "KILL");
    let status = wait_or_kill(&mut child, LIMIT);
    assert_eq!(status.code(), Some(3));
    let s = summary(&dir);
    assert!(s.cycles > 50, "{s:?}");
    assert!(s.collisions.is_none(), "unknown without the simulator: {s:?}");
    assert_eq!(s.missing_reports, ["sim"]);
    assert!(s.pk_final.is_some_and(|p| p > 0.0));
    // Every node told its robot to stand still, wrote its report and ended.
    for n in ["hornet", "mozzy", "dragonfly"] {
        assert!(common::node(&dir, n).robot_stopped, "{n}");
    }
    let rows = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    assert!(rows.lines().count() > 100 && rows.ends_with('\n'));
    assert_no_children_left(&dir);
}

#[test]
fn a_killed_monitor_leaves_every_row_it_wrote() {
    let dir = out_dir("monitor-killed");
    let mut child = spawn_run(&["configs/acfr.toml", "--duration", "100000"], &dir);
    let procs = wait_for_roles(&dir, &["sim", "monitor"]);
    std::thread::sleep(Duration::from_millis(2500));
    let monitor = procs.iter().find(|(_, r)| r == "monitor").map(|p| p.0).unwrap_or(0);
    signal(monitor, "KILL");
    assert_eq!(wait_or_kill(&mut child, LIMIT).code(), Some(3));
    let rows = std::fs::read_to_string(dir.join("pk.csv")).unwrap_or_default();
    assert!(rows.lines().count() > 100, "pk.csv has {} lines", rows.lines().count());
    assert!(rows.ends_with('\n') && rows.lines().skip(1).all(|l| l.split(',').count() == 5));
    assert_eq!(summary(&dir).missing_reports, ["monitor"]);
    assert_no_children_left(&dir);
}

/// A tmpfs mounted on a folder for one test, unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_ends_the_run_in_one_line_and_leaves_only_whole_files() {
    if !needs("root", is_root(), "it mounts a small disk; run the tests as root") {
        return;
    }
    let dir = out_dir("full-disk");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=192k", "tmpfs"])
        .arg(&dir)
        .status()
        .is_ok_and(|s| s.success());
    if !needs(
        "a tmpfs it can mount",
        mounted,
        "run the tests as root where mount(8) works",
    ) {
        return;
    }
    let _disk = SmallDisk(dir.clone());
    let out = dir.join("run");
    let mut child = asn()
        .args(["run", "configs/acfr.toml", "--duration", "3000", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let status = wait_or_kill(&mut child, LIMIT);
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
    assert_eq!(status.code(), Some(4), "{err}");
    let last = err.trim().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error:") && last.contains("No space left"),
        "last line: `{last}`\n{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // Whatever was written under a final name is whole.
    let mut files = Vec::new();
    let mut stack = vec![out.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                files.push(e.path());
            }
        }
    }
    for f in &files {
        let name = f.to_string_lossy().to_string();
        assert!(!name.contains(".partial"), "a temporary file is left: {name}");
        match f.extension().and_then(|e| e.to_str()) {
            // Raw: any JSON file left must be whole JSON, whatever it reports.
            Some("json") => {
                let _ = common::raw_json(f);
            }
            Some("png") => assert!(image_is_whole(f), "{name} is not a whole PNG"),
            Some("csv") => {
                let text = std::fs::read_to_string(f).unwrap_or_default();
                let cols = text.lines().next().map(|h| h.split(',').count()).unwrap_or(0);
                assert!(text.is_empty() || text.ends_with('\n'), "{name} ends in half a row");
                assert!(
                    text.lines().all(|l| l.split(',').count() == cols),
                    "{name} has a short row"
                );
            }
            _ => {}
        }
    }
    assert_no_children_left(&out);
}

/// A PNG ends with its IEND chunk.
fn image_is_whole(path: &Path) -> bool {
    let b = std::fs::read(path).unwrap_or_default();
    b.starts_with(b"\x89PNG") && b.ends_with(&[0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82])
}

#[test]
fn another_local_user_can_neither_block_nor_corrupt_asn() {
    if !needs(
        "root",
        is_root(),
        "it acts as a second local user; run the tests as root",
    ) {
        return;
    }
    // Its own domain, so that the new prefix this test forces does not meet other tests' runs.
    let dir = out_dir("second-user");
    let ipc = dir.join("ipc");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let run_here = |name: &str| {
        let out = asn()
            .env("ASN_IPC_DIR", &ipc)
            .args(["run", "configs/acfr.toml", "--duration", "5", "--out"])
            .arg(dir.join(name))
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        (out.status.code(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    assert_eq!(run_here("first").0, Some(0));
    let prefix = std::fs::read_to_string(ipc.join("prefix"))
        .unwrap_or_default()
        .trim()
        .to_string();
    assert!(prefix.starts_with("asn_"), "{prefix}");
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let mode = std::fs::metadata(&ipc)
        .map(|m| m.permissions().mode() & 0o777)
        .unwrap_or(0);
    assert_eq!(mode, 0o700, "the domain folder is private");
    // What a run left (iceoryx2's management segment) is ours alone.
    for e in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let m = e.metadata().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(m.mode() & 0o077, 0, "{:?} is open to others", e.path());
        }
    }
    // A user of uid 54321 writes 16 bytes into, truncates and removes every file of ours it finds,
    // makes one of its own under our prefix, and tries our folder.
    let script = format!(
        "for f in /dev/shm/{prefix}*; do printf 0123456789abcdef > \"$f\"; truncate -s 0 \"$f\"; rm -f \"$f\"; done; \
         : > /dev/shm/{prefix}intruder; mkdir {ipc}/intruder; echo asn_ffffffffffffffff_ > {ipc}/prefix; exit 0",
        ipc = ipc.display()
    );
    let attack = Command::new("sh")
        .args(["-c", &script])
        .uid(54321)
        .gid(54321)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(attack.success());
    let intruder = Path::new("/dev/shm").join(format!("{prefix}intruder"));
    assert!(
        intruder.exists(),
        "the second user could not even make a file in /dev/shm"
    );
    let (code, err) = run_here("after");
    let _ = std::fs::remove_file(&intruder);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("using a new one"),
        "the prefix another user took is replaced: {err}"
    );
    let fresh = std::fs::read_to_string(ipc.join("prefix"))
        .unwrap_or_default()
        .trim()
        .to_string();
    assert_ne!(fresh, prefix);
    assert_eq!(summary(&dir.join("after")).cycles, 5);
    // A management segment of ours that is damaged (here: by us) is made anew, not a dead end.
    let segment = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .find(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            n.starts_with(&fresh) && n.ends_with(".global_mgmt")
        })
        .map(|e| e.path())
        .unwrap_or_else(|| panic!("no management segment under {fresh}"));
    std::fs::write(&segment, b"garbage garbage!").unwrap_or_else(|e| panic!("{e}"));
    let (code, err) = run_here("damaged");
    assert_eq!(code, Some(0), "{err}");
    std::fs::write(&segment, b"").unwrap_or_else(|e| panic!("{e}"));
    let (code, err) = run_here("truncated");
    assert_eq!(code, Some(0), "{err}");
    assert!(processes_of_run(&dir).is_empty());
    // The old prefix's files of ours went when it was given up; this test's domain goes now.
    let left = |p: &str| {
        std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(p))
            .map(|e| e.path())
            .collect::<Vec<_>>()
    };
    assert!(
        left(&prefix)
            .iter()
            .all(|p| std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() != 0)),
        "files of ours under the abandoned prefix: {:?}",
        left(&prefix)
    );
    for p in left(&fresh) {
        let _ = std::fs::remove_file(p);
    }
}

#[test]
fn a_killed_launcher_leaves_no_process_behind_and_the_next_run_cleans_up() {
    let dir = out_dir("launcher-killed");
    let mut child = spawn_run(&["configs/acfr.toml", "--duration", "100000"], &dir);
    wait_for_roles(&dir, &["sim", "hornet", "mozzy", "dragonfly", "monitor"]);
    std::thread::sleep(Duration::from_millis(1000));
    signal(child.id() as i32, "KILL");
    let _ = wait_or_kill(&mut child, LIMIT);
    // Each child learns of its launcher's death (SIGTERM) and ends, whatever it was doing.
    assert_no_children_left(&dir);
    let next = out_dir("launcher-killed-next");
    run(&["configs/acfr.toml", "--duration", "3"], &next);
    assert_no_children_left(&next);
}

#[test]
fn a_run_past_the_process_limit_is_refused_in_one_line() {
    if !needs(
        "root",
        is_root(),
        "it runs as another user with a process limit; run the tests as root",
    ) {
        return;
    }
    let dir = out_dir("nproc");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let _ = nix::unistd::chown(
        dir.as_path(),
        Some(nix::unistd::Uid::from_raw(54321)),
        Some(nix::unistd::Gid::from_raw(54321)),
    );
    let mut cmd = asn();
    cmd.env("HOME", &dir)
        .env("ASN_IPC_DIR", dir.join("ipc"))
        .args(["run", "configs/acfr.toml", "--duration", "3", "--out"])
        .arg(dir.join("out"))
        .uid(54321)
        .gid(54321);
    // SAFETY: setrlimit is async-signal-safe.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NPROC, 8, 8)
                .map_err(std::io::Error::from)
        });
    }
    let out = cmd.output().unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("RLIMIT_NPROC") && err.contains("ulimit -u"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn a_child_asked_to_stop_by_someone_else_ends_the_run_as_a_crash() {
    // SIGTERM to one process (not through the launcher): it ends cleanly, with 143, and the run stops
    // instead of waiting for it, or passing for a finished run.
    for role in ["mozzy", "monitor", "sim"] {
        let dir = out_dir(&format!("sigterm-{role}"));
        let mut child = spawn_run(&["configs/acfr.toml", "--duration", "100000"], &dir);
        let procs = wait_for_roles(&dir, &["sim", "mozzy", "monitor"]);
        std::thread::sleep(Duration::from_millis(1500));
        let pid = procs.iter().find(|(_, r)| r == role).map(|p| p.0).unwrap_or(0);
        signal(pid, "TERM");
        let status = wait_or_kill(&mut child, LIMIT);
        assert_eq!(status.code(), Some(3), "{role}");
        let s = summary(&dir);
        assert!(s.crashed.iter().any(|n| n == role), "{role}: {s:?}");
        assert_no_children_left(&dir);
    }
}

#[test]
fn a_shared_folder_is_never_taken_for_the_shared_memory_files() {
    let dir = out_dir("ipc-shared");
    let shared = dir.join("shared");
    std::fs::create_dir_all(&shared).unwrap_or_else(|e| panic!("{e}"));
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap_or_else(|e| panic!("{e}"));
    let out = asn()
        .env("ASN_IPC_DIR", &shared)
        .args(["run", "configs/acfr.toml", "--duration", "2", "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("mode 1777") && err.contains("ASN_IPC_DIR"), "{err}");
    let mode = std::fs::metadata(&shared)
        .map(|m| m.permissions().mode() & 0o7777)
        .unwrap_or(0);
    assert_eq!(mode, 0o1777, "left as it was");
    assert_eq!(
        std::fs::read_dir(&shared).map(|d| d.count()).unwrap_or(1),
        0,
        "nothing written into it"
    );
    assert!(
        !dir.join("out").exists(),
        "no output folder for a run that never started"
    );
}
