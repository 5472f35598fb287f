//! A stranger on the team's network, as an attacker would be one: a Zenoh session of its own that
//! connects to a robot's endpoint and puts forged frames, forged team tables and garbage on the keys
//! the robot reads. Over plain TCP the robot refuses each by kind and goes on; over mutual TLS with
//! access control nothing of it arrives, whatever certificate the stranger holds, and the team's
//! results are bit for bit those of a run without it.

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use asn_world::msg::{LinkHeader, TeamEntry, TeamHeader, frame};
use common::{asn, out_dir, wait_for_roles, wait_or_kill};
use zenoh::Wait;

/// Slow enough for the strangers to connect and put while the team searches.
const RUN: [&str; 7] = [
    "configs/acfr.toml",
    "--transport",
    "zenoh",
    "--pace",
    "25",
    "--seed",
    "3",
];
const LIMIT: Duration = Duration::from_secs(240);

fn cmdline(pid: i32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| {
            b.split(|c| *c == 0)
                .map(|a| String::from_utf8_lossy(a).to_string())
                .collect()
        })
        .unwrap_or_default()
}

fn after(args: &[String], flag: &str) -> String {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| panic!("no {flag} in {args:?}"))
}

/// The run's key prefix and the endpoint `robot` listens on.
fn target(dir: &Path, robot: &str) -> (String, String) {
    let procs = wait_for_roles(dir, &["sim", "hornet", "mozzy", "dragonfly", "monitor"]);
    let pid = procs.iter().find(|(_, r)| r == robot).map_or(0, |p| p.0);
    let args = cmdline(pid);
    (after(&args, "--run"), after(&args, "--listen"))
}

/// How a stranger's session is set up.
enum Stranger {
    /// Zenoh over TCP, no certificate.
    Plain,
    /// Mutual TLS with this authority, certificate and key.
    Tls(PathBuf, PathBuf, PathBuf),
}

fn session(endpoint: &str, how: &Stranger) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| c.insert_json5(k, v).unwrap_or_else(|e| panic!("{k}: {e}"));
    set(&mut c, "mode", "\"peer\"");
    set(&mut c, "connect/endpoints", &format!("[\"{endpoint}\"]"));
    set(&mut c, "connect/timeout_ms", "-1");
    set(&mut c, "connect/exit_on_failure", "false");
    set(&mut c, "scouting/multicast/enabled", "false");
    set(&mut c, "scouting/gossip/enabled", "false");
    if let Stranger::Tls(ca, cert, key) = how {
        let tls = format!(
            "{{ root_ca_certificate: {ca:?}, listen_certificate: {cert:?}, listen_private_key: {key:?}, \
             connect_certificate: {cert:?}, connect_private_key: {key:?}, enable_mtls: true, verify_name_on_connect: true }}"
        );
        set(&mut c, "transport/link/tls", &tls);
    }
    zenoh::open(c).wait().unwrap_or_else(|e| panic!("{e}"))
}

fn acfr_grid() -> asn_world::GridGeometry {
    asn_search::filter_map::FilterMap::from_map(&asn_world::acfr::draw(), 0.1).geom
}

fn bytes_of(header: &impl bytemuck::Pod, elements: &[impl bytemuck::Pod]) -> Vec<u8> {
    let mut b = bytemuck::bytes_of(header).to_vec();
    b.extend_from_slice(bytemuck::cast_slice(elements));
    b
}

/// What a stranger puts on mozzy's keys: every kind of bad message, each claiming the hub.
fn forgeries(hub: u32, other: u32) -> Vec<(&'static str, Vec<u8>)> {
    let g = acfr_grid();
    let n = g.len();
    let grid = |sender: u32, number: u32| LinkHeader {
        sender,
        kind: frame::GRID,
        cycle: 1,
        grid_cycle: 1,
        number,
        encoding: frame::RAW,
        width: g.width as u32,
        height: g.height as u32,
        resolution_m: g.resolution_m as f32,
        origin_m: [g.origin_m[0] as f32, g.origin_m[1] as f32],
        volume: 0.01,
        ..Default::default()
    };
    let uniform = vec![1.0 / n as f32; n];
    let mut nan = uniform.clone();
    nan[17] = f32::NAN;
    let mut out = Vec::new();
    for number in 0..4 {
        // A grid that passes every check: the attack of the issue (the search "over").
        out.push(("link", bytes_of(&grid(hub, number), &uniform)));
    }
    out.push(("link", bytes_of(&grid(hub, 9), &nan)));
    out.push(("link", bytes_of(&grid(hub, 9), &uniform[..n / 2])));
    out.push(("link", bytes_of(&grid(other, 9), &uniform)));
    out.push(("link", vec![7u8; 3]));
    let entries = [
        TeamEntry::report(0, 1.0, 1.0),
        TeamEntry {
            heard: u64::MAX,
            x_m: 2.0,
            y_m: 2.0,
        },
        TeamEntry::report(0, 3.0, 3.0),
    ];
    let table = TeamHeader {
        sender: hub,
        _pad: 0,
        cycle: 1,
    };
    out.push(("team", bytes_of(&table, &entries)));
    out
}

/// Puts the forgeries on mozzy's incoming keys, over and over, until told to stop.
fn attack(endpoint: String, how: Stranger, run: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let s = session(&endpoint, &how);
        let mut puts = 0;
        // hornet is robot 0 (the hub of the star), dragonfly robot 2.
        let msgs = forgeries(0, 2);
        while !stop.load(Ordering::Relaxed) {
            for (kind, bytes) in &msgs {
                let key = format!("{}/t/{kind}/hornet/mozzy", run.trim_matches('/'));
                if s.put(key, bytes.clone()).wait().is_ok() {
                    puts += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = s.close().wait();
        puts
    })
}

fn keys(dir: &Path) -> PathBuf {
    let keys = dir.join("keys");
    let out = asn()
        .args(["keys", "configs/acfr.toml", "--out"])
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    keys
}

/// A run of `RUN` with `extra` flags, attacked by `strangers` once its processes are up.
fn attacked_run(dir: &Path, extra: &[&str], strangers: Vec<Stranger>) -> u64 {
    let mut child = asn()
        .arg("run")
        .args(RUN)
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    if !strangers.is_empty() {
        let (run, endpoint) = target(dir, "mozzy");
        for how in strangers {
            threads.push(attack(endpoint.clone(), how, run.clone(), stop.clone()));
        }
    }
    let status = wait_or_kill(&mut child, LIMIT);
    stop.store(true, Ordering::Relaxed);
    let puts = threads.into_iter().map(|t| t.join().unwrap_or(0)).sum();
    assert_eq!(status.code(), Some(0), "the run in {} failed", dir.display());
    puts
}

#[test]
fn over_plain_tcp_every_forgery_is_refused_by_kind_and_the_link_goes_on() {
    let dir = out_dir("sec-plain");
    let puts = attacked_run(&dir, &[], vec![Stranger::Plain]);
    assert!(puts > 0);
    let m = common::node(&dir, "mozzy");
    let sec = m.security;
    // What a check can tell is refused, each by its kind.
    assert!(sec.heard_from_the_future > 0, "{sec:?}");
    assert!(sec.bad_grid > 0, "{sec:?}");
    assert!(sec.wrong_sender > 0, "{sec:?}");
    assert!(sec.malformed > 0, "{sec:?}");
    assert_eq!(
        m.bad_messages,
        sec.wrong_sender
            + sec.from_the_future
            + sec.heard_from_the_future
            + sec.bad_grid
            + sec.malformed
            + sec.out_of_order
    );
    // And what was refused held up nothing: the hub's grids still came and went.
    assert!(m.traffic.grids_sent > 0, "{:?}", m.traffic);
    let s = common::summary(&dir);
    assert_eq!(s.security.heard_from_the_future, sec.heard_from_the_future);
}

#[test]
fn over_tls_no_stranger_reaches_a_node_and_the_results_do_not_move() {
    let dir = out_dir("sec-tls");
    let keys = keys(&dir);
    // Another team's authority, and a certificate it signed for the same name.
    let other = out_dir("sec-tls-other");
    let other_keys = self::keys(&other);
    let reference = dir.join("reference");
    attacked_run(&reference, &["--tls", &keys.to_string_lossy()], Vec::new());
    let attacked = dir.join("attacked");
    let strangers = vec![
        // No certificate: plain Zenoh to a TLS port.
        Stranger::Plain,
        // A certificate from another authority.
        Stranger::Tls(
            other_keys.join("ca.pem"),
            other_keys.join("hornet.pem"),
            other_keys.join("hornet.key"),
        ),
        // A valid certificate of the team (dragonfly's), putting on the hub's keys.
        Stranger::Tls(
            keys.join("ca.pem"),
            keys.join("dragonfly.pem"),
            keys.join("dragonfly.key"),
        ),
    ];
    let puts = attacked_run(&attacked, &["--tls", &keys.to_string_lossy()], strangers);
    assert!(puts > 0);
    for name in ["hornet", "mozzy", "dragonfly"] {
        let n = common::node(&attacked, name);
        assert_eq!(n.bad_messages, 0, "{name}: {:?}", n.security);
        assert_eq!(n.pk_final, common::node(&reference, name).pk_final, "{name}");
    }
    let pk = |d: &Path| std::fs::read(d.join("pk.csv")).unwrap_or_default();
    assert!(!pk(&reference).is_empty());
    assert_eq!(pk(&attacked), pk(&reference), "the attack moved the team's P_k");
}

#[test]
fn keys_are_private_never_replaced_and_one_more_is_signed_by_the_kept_authority() {
    use std::os::unix::fs::PermissionsExt;
    let dir = out_dir("sec-keys");
    let keys = keys(&dir);
    let mode = |p: &Path| {
        std::fs::metadata(p)
            .map(|m| m.permissions().mode() & 0o777)
            .unwrap_or(0)
    };
    for name in ["ca", "hornet", "mozzy", "dragonfly", "sim", "monitor"] {
        assert_eq!(mode(&keys.join(format!("{name}.key"))), 0o600, "{name}.key");
        assert!(keys.join(format!("{name}.pem")).is_file());
    }
    let before = std::fs::read(keys.join("hornet.key")).unwrap_or_default();
    let again = asn()
        .args(["keys", "configs/acfr.toml", "--out"])
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already there"));
    assert_eq!(std::fs::read(keys.join("hornet.key")).unwrap_or_default(), before);
    // A participant whose pair is gone is signed again by the authority kept in the folder.
    let ca = std::fs::read(keys.join("ca.pem")).unwrap_or_default();
    std::fs::remove_file(keys.join("mozzy.pem")).unwrap_or_else(|e| panic!("{e}"));
    std::fs::remove_file(keys.join("mozzy.key")).unwrap_or_else(|e| panic!("{e}"));
    let add = asn()
        .args(["keys", "configs/acfr.toml", "--add", "mozzy", "--out"])
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(add.status.success(), "{}", String::from_utf8_lossy(&add.stderr));
    assert_eq!(std::fs::read(keys.join("ca.pem")).unwrap_or_default(), ca);
    assert_eq!(mode(&keys.join("mozzy.key")), 0o600);
    // And the team runs with it.
    let run = dir.join("run");
    attacked_run(&run, &["--tls", &keys.to_string_lossy()], Vec::new());
    assert_eq!(common::summary(&run).bad_messages, 0);
}

#[test]
fn robots_on_hosts_of_their_own_run_over_tls_as_over_tcp() {
    // Every robot in its own emulated host: the simulator's ticks, the robots' sensors and commands
    // and the monitor's feeds all cross hosts, each under the access control's grants.
    if !common::needs(
        "root for --hosts per-robot",
        common::is_root(),
        "emulated hosts need mount namespaces; run the tests as root",
    ) {
        return;
    }
    let dir = out_dir("sec-hosts");
    let keys = keys(&dir);
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let done = common::run(
            &[&["configs/acfr.toml", "--hosts", "per-robot", "--seed", "3"], extra].concat(),
            &out,
        );
        assert!(
            done.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&done.stderr)
        );
        out
    };
    let tcp = run("tcp", &[]);
    let tls = run("tls", &["--tls", &keys.to_string_lossy()]);
    let s = common::summary(&tls);
    assert_eq!((s.bad_messages, s.links.frames_late), (0, 0));
    let pk = |d: &Path| std::fs::read(d.join("pk.csv")).unwrap_or_default();
    assert!(!pk(&tcp).is_empty());
    assert_eq!(pk(&tls), pk(&tcp));
}

#[test]
fn a_certificate_that_does_not_name_its_hosts_address_is_refused_before_the_run() {
    if !common::needs(
        "root for --hosts per-robot",
        common::is_root(),
        "emulated hosts need mount namespaces; run the tests as root",
    ) {
        return;
    }
    let dir = out_dir("sec-san");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    // The same team in another order: hornet's certificate names the second host's address.
    let other = common::scenario_in(&dir, "swapped.toml", |s| {
        s.replace("name = \"hornet\"", "name = \"tmp\"")
            .replace("name = \"mozzy\"", "name = \"hornet\"")
            .replace("name = \"tmp\"", "name = \"mozzy\"")
    });
    let keys = dir.join("keys");
    let made = asn()
        .arg("keys")
        .arg(&other)
        .arg("--out")
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let out = asn()
        .args(["check", "configs/acfr.toml", "--hosts", "per-robot", "--tls"])
        .arg(&keys)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("does not name 127.1.0.1"), "{err}");
}

/// A stranger's subscriber on the hub's link to mozzy: how many samples it heard.
fn eavesdrop(endpoint: String, how: Stranger, run: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let s = session(&endpoint, &how);
        let key = format!("{}/t/link/hornet/mozzy", run.trim_matches('/'));
        let heard = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let count = heard.clone();
        let sub = s
            .declare_subscriber(key)
            .callback(move |_| {
                count.fetch_add(1, Ordering::Relaxed);
            })
            .wait();
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
        }
        drop(sub);
        let _ = s.close().wait();
        heard.load(Ordering::Relaxed)
    })
}

/// A run of `RUN` with `extra` flags and a stranger listening in at the hub: what it heard.
fn overheard_run(dir: &Path, extra: &[&str], how: Stranger) -> u64 {
    let mut child = asn()
        .arg("run")
        .args(RUN)
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let stop = Arc::new(AtomicBool::new(false));
    let (run, endpoint) = target(dir, "hornet");
    let listener = eavesdrop(endpoint, how, run, stop.clone());
    let status = wait_or_kill(&mut child, LIMIT);
    stop.store(true, Ordering::Relaxed);
    let heard = listener.join().unwrap_or(0);
    assert_eq!(status.code(), Some(0), "the run in {} failed", dir.display());
    heard
}

#[test]
fn a_team_member_hears_no_link_that_is_not_sent_to_it() {
    let dir = out_dir("sec-overheard");
    // Without the access control anyone connected hears the hub's grids to mozzy: the test can fail.
    let plain = overheard_run(&dir.join("plain"), &[], Stranger::Plain);
    assert!(
        plain > 0,
        "a plain subscriber heard nothing, so the check below proves nothing"
    );
    let keys = keys(&dir);
    // Over TLS, dragonfly's own valid certificate may subscribe to the links to dragonfly only.
    let tls = overheard_run(
        &dir.join("tls"),
        &["--tls", &keys.to_string_lossy()],
        Stranger::Tls(
            keys.join("ca.pem"),
            keys.join("dragonfly.pem"),
            keys.join("dragonfly.key"),
        ),
    );
    assert_eq!(tls, 0, "dragonfly's certificate heard the hub's link to mozzy");
}
