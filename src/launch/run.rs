//! `asn run`: resolves the scenario, takes the output folder, checks what the run needs, starts
//! simulator, nodes and monitor as OS processes, waits, and assembles the run's outputs.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use asn_runtime::launcher::{ChildSpec, CrashPolicy, LaunchOptions, SharedBlob};
use asn_runtime::signals::{stop_exit_code, stop_requested};
use asn_runtime::{Domain, errln, outln};
use asn_world::inputs::RunFiles;
use asn_world::scenario::{OnCrash, Scenario};
use clap::Args;

use crate::launch::overrides::{self, Overrides};
use crate::{Failure, UserError, input};

#[derive(Args)]
pub struct RunArgs {
    /// Scenario file (TOML).
    #[arg(default_value = DEFAULT_SCENARIO)]
    pub scenario: PathBuf,
    /// Output folder (default runs/<date-time>/); one run at a time writes to it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of every random draw (laser noise, person, robot placement).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Another map (ROS map_server YAML): the prior becomes uniform, robots are placed from the seed,
    /// and a person starts where the seed draws it from that prior.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Number of robots, placed at free poses chosen from the seed; the tree is rebuilt.
    #[arg(long)]
    pub robots: Option<usize>,
    /// Simulated seconds to search.
    #[arg(long)]
    pub duration: Option<f64>,
    /// 1 Hz wall clock instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Also write run.mcap: map, estimates, poses, scans and status, for Foxglove or Lichtblick.
    #[arg(long)]
    pub record: bool,
    /// Serve the run live to Foxglove or Lichtblick (its WebSocket protocol) while it runs.
    #[arg(long)]
    pub live: bool,
    /// Where the live view listens, host:port (port 0: any free one; implies --live).
    #[arg(long, value_name = "ADDR")]
    pub live_addr: Option<String>,
    /// Slow a lockstep run to X simulated seconds per wall second, to watch it.
    #[arg(long, value_name = "X")]
    pub pace: Option<f64>,
    /// The person's model in place of the scenario's; with no start given, it starts where the
    /// seed draws it from the prior.
    #[arg(long, value_parser = overrides::PERSON_MODELS)]
    pub person: Option<String>,
    /// The team's keys (`asn keys`): every Zenoh link mutual TLS with access control, each
    /// participant its own certificate (as `[network] tls`). Needs Zenoh links (`--transport zenoh`
    /// or per-robot hosts).
    #[arg(long, value_name = "DIR")]
    pub tls: Option<PathBuf>,
    #[command(flatten)]
    pub links: overrides::LinkOverrides,
    #[command(flatten)]
    pub rt: crate::launch::roles::RtArgs,
    #[command(flatten)]
    pub ros2: crate::launch::roles::Ros2SimArgs,
}

/// UTC date-time for folder names, e.g. 2026-12-12T21-30-05.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}-{:02}-{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Where the live view listens unless told: loopback only, Foxglove's usual port.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

/// The scenario `asn run` and `asn stress` take when none is given.
pub const DEFAULT_SCENARIO: &str = "configs/acfr.toml";

/// The scenario file to read: `path`, or for the default one when it is not in the current folder,
/// the checkout's that this `asn` was built from; else an error that says where to run from.
pub fn scenario_path(path: &Path) -> Result<PathBuf, UserError> {
    if path != Path::new(DEFAULT_SCENARIO) || path.exists() {
        return Ok(path.to_path_buf());
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_SCENARIO);
    if built.exists() {
        return Ok(built);
    }
    let here = std::env::current_dir()
        .map(|d| d.display().to_string())
        .unwrap_or_default();
    Err(UserError(format!(
        "{DEFAULT_SCENARIO}: not found in {here}; run asn from its checkout's folder, or give a scenario file"
    )))
}

/// Loads a scenario file (paths in it relative to it), applies the overrides and checks it.
pub fn resolve(path: &Path, o: &Overrides) -> Result<(Scenario, RunFiles), UserError> {
    let s = Scenario::load(path).map_err(input)?;
    resolve_scenario(s, o).map_err(|e| UserError(format!("{}: {}", path.display(), e.0)))
}

/// Applies the overrides and checks the scenario against its map before any process starts: every
/// path made absolute, the map, the grid's size, the prior, the robots' and the person's places. The
/// map and the prior image are read here, once, and handed to the run's processes (`prepare`).
pub fn resolve_scenario(mut s: Scenario, o: &Overrides) -> Result<(Scenario, RunFiles), UserError> {
    overrides::apply(&mut s, o)?;
    for p in std::iter::once(&s.map).chain(s.prior.image.as_ref()) {
        if p.to_str().is_none() {
            return Err(UserError(format!(
                "{}: asn needs file paths in UTF-8 (the scenario its processes read is text)",
                p.display()
            )));
        }
    }
    s.map = std::fs::canonicalize(&s.map).map_err(|e| UserError(format!("{}: {e}", s.map.display())))?;
    if let Some(img) = s.prior.image.take() {
        s.prior.image = Some(std::fs::canonicalize(&img).map_err(|e| UserError(format!("{}: {e}", img.display())))?);
    }
    let files = RunFiles::read(&s).map_err(input)?;
    let (map, warnings) = asn_world::OccupancyMap::from_files(&files.map).map_err(input)?;
    for w in warnings {
        tracing::warn!("{w}");
    }
    check_against_map(&s, &map)?;
    for robot in 0..s.robots.len() {
        asn_search::setup::detection_model(&s, robot).map_err(input)?;
    }
    let fm = asn_search::filter_map::FilterMap::from_map(&map, s.filter.resolution_m);
    let image = files.prior_image().map_err(input)?;
    asn_search::setup::prior(&s, &fm, image.as_ref()).map_err(input)?;
    asn_sim::SimWorld::new(&s, map, asn_sim::process::prior_sampler(&s, image)).map_err(input)?;
    Ok((s, files))
}

/// What depends on the map: the filter grid's size and the robot's size in map pixels.
fn check_against_map(s: &Scenario, map: &asn_world::OccupancyMap) -> Result<(), UserError> {
    use asn_world::scenario::limits::MAX_GRID_CELLS;
    let res = s.filter.resolution_m;
    let (w, h) = ((map.width_m() / res).ceil(), (map.height_m() / res).ceil());
    if w * h > MAX_GRID_CELLS as f64 {
        return Err(UserError(format!(
            "field `filter.resolution_m` = {res} makes a {w} x {h} grid on this map; at most {MAX_GRID_CELLS} cells are allowed"
        )));
    }
    if s.prior.kind == asn_world::scenario::PriorKind::Gaussians {
        let terms = w * h * s.prior.components.len() as f64;
        if terms > asn_world::scenario::limits::MAX_PRIOR_TERMS {
            return Err(UserError(format!(
                "field `prior.components`: {} Gaussians over a {w} x {h} grid make {terms:.1e} terms to evaluate; at most {:.0e} are allowed (use fewer components or a coarser `filter.resolution_m`)",
                s.prior.components.len(),
                asn_world::scenario::limits::MAX_PRIOR_TERMS
            )));
        }
    }
    let body_px = s.platform.radius_m / map.resolution_m;
    if body_px > MAX_BODY_PIXELS {
        return Err(UserError(format!(
            "{}: a robot of radius {} m is {body_px:.0} pixels of this map (resolution {} m); at most {MAX_BODY_PIXELS} are allowed",
            s.map.display(),
            s.platform.radius_m,
            map.resolution_m
        )));
    }
    Ok(())
}

/// A robot's radius in map pixels: what a body check costs grows with its square.
const MAX_BODY_PIXELS: f64 = 200.0;

/// The output folder, held for the run: an exclusive lock on `<out>/.asn-run.lock`, released when the
/// launcher exits (however it exits), so that two runs can never write into one folder.
pub struct OutFolder {
    pub path: PathBuf,
    _lock: nix::fcntl::Flock<std::fs::File>,
}

const LOCK_FILE: &str = ".asn-run.lock";

/// The part of the period over which staggered nodes' slots are spread (see `launch`).
const STAGGER_SPAN: f64 = 0.75;

impl OutFolder {
    /// `--out DIR`, or a new `runs/<date-time>` (with a suffix when one of that second exists).
    pub fn take(given: Option<&Path>, default_stem: &str) -> Result<Self, UserError> {
        let path = match given {
            Some(p) => {
                if std::fs::symlink_metadata(p).is_ok_and(|m| !m.is_dir() && !p.is_dir()) {
                    return Err(UserError(format!("--out {}: is a file, not a folder", p.display())));
                }
                std::fs::create_dir_all(p).map_err(|e| UserError(format!("--out {}: {e}", p.display())))?;
                p.to_path_buf()
            }
            None => new_folder(default_stem)?,
        };
        let lock_path = path.join(LOCK_FILE);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(|e| UserError(format!("{}: {e}", lock_path.display())))?;
        let mut lock =
            nix::fcntl::Flock::lock(file, nix::fcntl::FlockArg::LockExclusiveNonblock).map_err(|(f, _)| {
                let holder = std::io::read_to_string(&f).unwrap_or_default();
                UserError(format!(
                    "{}: another asn run (pid {}) is writing to this folder; choose another --out",
                    path.display(),
                    holder.trim()
                ))
            })?;
        if path.join("summary.json").exists() {
            return Err(UserError(format!(
                "{}: already holds a finished run; choose another --out",
                path.display()
            )));
        }
        use std::io::{Seek, Write};
        let _ = lock.set_len(0);
        let _ = lock.rewind();
        let _ = write!(lock, "{}", std::process::id());
        Ok(Self { path, _lock: lock })
    }
}

fn new_folder(stem: &str) -> Result<PathBuf, UserError> {
    let base = PathBuf::from("runs");
    std::fs::create_dir_all(&base).map_err(|e| UserError(format!("{}: {e}", base.display())))?;
    for k in 0..1000 {
        let p = if k == 0 {
            base.join(stem)
        } else {
            base.join(format!("{stem}-{k}"))
        };
        match std::fs::create_dir(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(UserError(format!("{}: {e}", p.display()))),
        }
    }
    Err(UserError(format!("{}: no free folder name for {stem}", base.display())))
}

/// A stop (Ctrl-C, SIGTERM) that came while the launcher was still checking.
pub fn interrupted() -> Failure {
    Failure {
        code: stop_exit_code().unwrap_or(130) as u8,
        msg: "interrupted before the run started".into(),
    }
}

/// What every launch shares: the scenario as the children read it, the domain they meet in.
pub struct Prepared {
    pub blob: SharedBlob,
    pub domain: Domain,
    /// The team's keys, when Zenoh links use TLS.
    pub tls: Option<PathBuf>,
}

/// Writes `<out>/config.toml`, seals the scenario and the files it names for the children (they read
/// no file of their own) and makes the iceoryx2 domain ready. What the run needs is checked before
/// (`needs::check`), so a refused run leaves no folder.
pub fn prepare(s: &Scenario, files: RunFiles, out: &Path, mut domain: Domain) -> Result<Prepared, Failure> {
    let files = RunFiles {
        scenario: toml::to_string(s)?,
        ..files
    };
    asn_runtime::output::write_atomic(&out.join("config.toml"), files.scenario.as_bytes())?;
    let bytes = files.to_bytes().map_err(crate::fail)?;
    let blob = SharedBlob::new("asn-run-files", &bytes)
        .map_err(|e| crate::fail(format!("cannot keep the scenario for the run's processes: {e}")))?;
    let prepared = asn_runtime::transport::prepare_domain(&mut domain)?;
    if let Some(old) = &prepared.secured.replaced_prefix {
        tracing::warn!(
            "files of another user carried this user's shared-memory prefix `{old}`: using a new one, `{}`",
            domain.prefix()
        );
    }
    if prepared.management_segment_renewed {
        tracing::warn!("iceoryx2's management segment of this user was damaged: made anew");
    }
    if prepared.stale_nodes_removed > 0 {
        tracing::info!(
            "removed the shared memory of {} dead iceoryx2 node(s) left by an earlier run",
            prepared.stale_nodes_removed
        );
    }
    Ok(Prepared {
        blob,
        domain,
        tls: None,
    })
}

/// Until the children start, a stop ends the launcher within seconds whatever it is busy with.
pub fn preparation_watchdog() -> Result<asn_runtime::watchdog::Watchdog, Failure> {
    Ok(asn_runtime::watchdog::Watchdog::start(
        "asn",
        None,
        asn_runtime::watchdog::STOP_GRACE,
    )?)
}

/// The scenario `a` asks for, resolved and checked as far as it can be without starting anything:
/// what `asn run` refuses, `asn check` refuses the same way.
fn checked(a: &RunArgs) -> Result<(Scenario, RunFiles), Failure> {
    let o = Overrides {
        seed: a.seed,
        duration_s: a.duration,
        realtime: a.realtime,
        record: a.record,
        live: a.live_addr.clone().or(a.live.then(|| DEFAULT_LIVE_ADDR.to_string())),
        pace: a.pace,
        map: a.map.clone(),
        robots: a.robots,
        spacing_m: None,
        links: a.links.clone(),
        person: a.person.clone(),
    };
    let scenario = scenario_path(&a.scenario)?;
    // A team too large for the machine is refused before its robots are placed.
    if let Some(n) = a.robots {
        overrides::check_robot_count(n)?;
        let mut probe = Scenario::load(&scenario).map_err(input)?;
        if let Some(m) = &a.map {
            probe.map = m.clone();
        }
        crate::launch::needs::check(&probe, n, true)?;
    }
    let (mut s, files) = match resolve(&scenario, &o) {
        Err(_) if stop_requested() => return Err(interrupted()),
        other => other?,
    };
    if !s.computers.is_empty() {
        tracing::info!(
            "the scenario's [computers] are for `asn robot`: this run keeps every participant on this machine"
        );
        s.computers = Default::default();
    }
    crate::launch::needs::check(&s, s.robots.len(), true)?;
    crate::launch::hosts::check(&s)?;
    if let Some(addr) = &s.output.live {
        // An address of another machine resolves, but the monitor could not serve there.
        std::net::TcpListener::bind(addr.as_str()).map_err(|e| {
            UserError(format!(
                "field `output.live` (--live-addr) {addr}: the live view cannot listen there on this machine: {e}"
            ))
        })?;
    }
    if a.ros2.ros2 && s.clock != asn_world::scenario::ClockMode::Realtime {
        return Err(UserError(
            "--ros2: ROS 2 tools see the robots on the wall clock; add --realtime (or clock = \"realtime\")".into(),
        )
        .into());
    }
    if a.ros2.ros2 {
        asn_ros2::sim_bridge::check_names(s.robots.iter().map(|r| &r.name))
            .map_err(|why| UserError(format!("--ros2: {why}")))?;
        a.ros2.domain()?;
    }
    Ok((s, files))
}

/// The keys folder of `--tls`, made absolute, once every participant's key and certificate is
/// found there and the run has links over Zenoh to secure.
fn keys_for(a: &RunArgs, s: &Scenario) -> Result<Option<PathBuf>, UserError> {
    let Some(dir) = a.tls.as_ref().or(s.network.tls.as_ref()) else {
        return Ok(None);
    };
    if s.network.zenoh_protocol == asn_world::network::ZenohProtocol::Udp {
        return Err(UserError(
            "--tls with --zenoh-protocol udp (network.zenoh_protocol): UDP carries no TLS; leave one out".into(),
        ));
    }
    let r = asn_world::scenario::Resolved::new(s.clone()).map_err(input)?;
    if !asn_wire::hosts::spans_hosts(&r) && !s.network.links_remote() {
        return Err(UserError(
            "--tls: this run has no Zenoh links to secure; add --transport zenoh or per-robot hosts".into(),
        ));
    }
    let names: Vec<&str> = s
        .robots
        .iter()
        .map(|r| r.name.as_str())
        .chain([asn_wire::hosts::SIM, asn_wire::hosts::MONITOR])
        .collect();
    check_keys(dir, s, &r, &names).map(Some)
}

/// The keys folder made absolute, once the keys and certificates of `names` are there, each valid
/// and naming the address its participant listens on.
pub fn check_keys(
    dir: &Path,
    s: &Scenario,
    r: &asn_world::scenario::Resolved,
    names: &[&str],
) -> Result<PathBuf, UserError> {
    let dir =
        std::fs::canonicalize(dir).map_err(|e| UserError(format!("--tls ([network] tls) {}: {e}", dir.display())))?;
    for file in
        std::iter::once("ca.pem".to_string()).chain(names.iter().flat_map(|n| [format!("{n}.pem"), format!("{n}.key")]))
    {
        if !dir.join(&file).is_file() {
            return Err(UserError(format!(
                "--tls ([network] tls) {}: no `{file}`; make the team's keys with `asn keys SCENARIO --out {}`",
                dir.display(),
                dir.display()
            )));
        }
    }
    let robots: Vec<String> = s.robots.iter().map(|x| x.name.clone()).collect();
    for &name in names {
        let listens_on = match s.computers.endpoint(name, &robots) {
            Some(e) => e.ip(),
            None => crate::launch::hosts::address(s.network.hosts, asn_wire::hosts::host_of(r, name)).into(),
        };
        crate::launch::keys::check_certificate(&dir.join(format!("{name}.pem")), name, listens_on)?;
    }
    Ok(dir)
}

/// `asn check`: the checks of `asn run`, and nothing started or written.
pub fn check(a: RunArgs) -> Result<u8, Failure> {
    let (s, _) = checked(&a)?;
    keys_for(&a, &s)?;
    Domain::current().map_err(input)?;
    outln!(
        "{}: a valid scenario: `{}`, {} robots, {} s, seed {}, {} clock",
        a.scenario.display(),
        s.name,
        s.robots.len(),
        s.duration_s,
        s.seed,
        format!("{:?}", s.clock).to_lowercase()
    );
    Ok(0)
}

pub fn run(a: RunArgs) -> Result<u8, Failure> {
    asn_runtime::signals::install_stop_handler();
    let watchdog = preparation_watchdog()?;
    let (s, files) = checked(&a)?;
    let tls = keys_for(&a, &s)?;
    let domain = Domain::current().map_err(input)?;
    let folder = OutFolder::take(a.out.as_deref(), &timestamp())?;
    let out = folder.path.clone();
    let mut prepared = prepare(&s, files, &out, domain)?;
    prepared.tls = tls;
    watchdog.finish();
    if stop_requested() {
        return Err(interrupted());
    }
    outln!(
        "asn: scenario `{}`, {} robots, {} s, seed {}, {:?} clock; writing to {}",
        s.name,
        s.robots.len(),
        s.duration_s,
        s.seed,
        s.clock,
        out.display()
    );
    let t0 = Instant::now();
    let Launched { report: launch, radio } = launch(
        &s,
        &prepared,
        &out,
        &a.rt,
        &Plan {
            monitor: true,
            ros2: a.ros2.clone(),
            ..Default::default()
        },
    )?;
    let wall_s = t0.elapsed().as_secs_f64();
    if launch.stale_nodes_removed > 0 {
        tracing::info!(
            "removed the shared memory of {} iceoryx2 node(s) that died in this run",
            launch.stale_nodes_removed
        );
    }
    let recording = out.join("run.mcap");
    if s.output.record && recording.exists() {
        // A recording that is not whole (its writer was killed) is kept as it is.
        if let Err(e) = asn_monitor::record::add_ground_truth(&recording, &out.join("ground_truth.csv")) {
            tracing::warn!("ground truth not added to the recording: {e}");
        }
    }
    let summary = crate::launch::summary::assemble(&s, &out, wall_s, &launch, radio, &[])?;
    crate::launch::summary::print_table(&summary, &out);
    if let Some(e) = failed_child(&launch) {
        return Err(e);
    }
    // A crash the scenario injected is what was asked for, not a failure of the run.
    let (injected, crashed): (Vec<String>, Vec<String>) = launch.crashed.iter().cloned().partition(|name| {
        let killed = launch
            .ends
            .iter()
            .any(|(n, e)| n == name && *e == asn_runtime::launcher::ChildEnd::Signalled(9));
        killed && s.faults.iter().any(|f| &f.robot == name)
    });
    let cycles_planned = (s.duration_s / s.period_s).round() as u64;
    let all_ran = summary.cycles >= cycles_planned;
    // Under on_crash = "stop_all" an injected crash still ends the run: then it is a crash.
    let (injected, crashed) = if all_ran {
        (injected, crashed)
    } else {
        (Vec::new(), [injected, crashed].concat())
    };
    if !injected.is_empty() {
        outln!(
            "asn: {} crashed as the scenario asked (faults); the run went on without {}",
            injected.join(", "),
            if injected.len() == 1 { "it" } else { "them" }
        );
    }
    if !crashed.is_empty() {
        if all_ran {
            errln!(
                "asn: {} failed (see above); the others ran all {} cycles",
                crashed.join(", "),
                summary.cycles
            );
        } else {
            errln!(
                "asn: the run stopped early: {} failed (see above); the figures cover the {} cycles before",
                crashed.join(", "),
                summary.cycles
            );
        }
    } else if launch.interrupted {
        errln!("asn: interrupted; the figures cover the {} cycles run", summary.cycles);
    }
    let counted = asn_runtime::launcher::LaunchReport { crashed, ..launch };
    match counted.exit_code() as u8 {
        0 => still_robots(&s, &out, |_| true),
        code => Ok(code),
    }
}

/// After a run that finished: every real robot run here whose driver saw it never move is named in
/// one line, and the exit code is 5 (a search with a robot that stood still is not a search).
pub fn still_robots(s: &Scenario, out: &Path, here: impl Fn(&str) -> bool) -> Result<u8, Failure> {
    let mut code = 0;
    for r in s.robots.iter().filter(|r| r.driver.is_some() && here(&r.name)) {
        let path = out.join("drivers").join(format!("{}.json", r.name));
        let Some(d) = crate::launch::summary::read::<asn_ros2::driver::DriverReport>(&path)? else {
            continue;
        };
        if d.never_moved() {
            errln!(
                "asn: the real robot {} never moved ({}); see {}",
                r.name,
                d.why_still(),
                path.display()
            );
            code = crate::exit::ROBOT_STILL;
        }
    }
    Ok(code)
}

/// A child that ended with the failure code (its disk full, say): the run failed for the same reason,
/// given last so that it is the line a user reads.
pub fn failed_child(launch: &asn_runtime::launcher::LaunchReport) -> Option<Failure> {
    use asn_runtime::launcher::ChildEnd;
    let (name, e) = launch.errors.iter().find(|(name, _)| {
        launch
            .ends
            .iter()
            .any(|(n, end)| n == name && *end == ChildEnd::Exited(i32::from(crate::exit::FAILED)))
    })?;
    Some(crate::fail(format!("{name} failed: {e}")))
}

/// Starts the simulator, one node per robot and (with `monitor`) the monitor; waits for the end.
pub fn launch(
    s: &Scenario,
    prepared: &Prepared,
    out: &Path,
    rt: &crate::launch::roles::RtArgs,
    plan: &Plan,
) -> Result<Launched, Failure> {
    let Plan {
        monitor,
        stagger,
        ref ros2,
        team,
    } = *plan;
    let exe = std::env::current_exe().map_err(|e| crate::fail(format!("cannot find the asn executable: {e}")))?;
    let run = match team {
        Some(t) => t.prefix.clone(),
        None => format!(
            "asn/{}-{}",
            std::process::id(),
            asn_runtime::clock::monotonic_ns() % 1_000_000_000
        ),
    };
    let here = |name: &str| team.is_none_or(|t| t.here.iter().any(|h| h == name));
    let mut participants: Vec<String> = s.robots.iter().map(|r| r.name.clone()).collect();
    if monitor {
        participants.push("monitor".into());
    }
    let resolved = asn_world::scenario::Resolved::new(s.clone()).map_err(crate::fail)?;
    // What a killed run left (its network namespaces) goes first.
    asn_runtime::netns::sweep();
    let lan = match s.network.hosts {
        asn_world::scenario::Hosts::Netns => {
            let tag = run.rsplit('-').next().unwrap_or_default();
            let spec = crate::launch::hosts::lan_spec(&resolved);
            Some(asn_runtime::netns::Lan::create(tag, &spec).map_err(|e| crate::fail(format!("--hosts netns: {e}")))?)
        }
        _ => None,
    };
    let endpoints = crate::launch::hosts::endpoints(&resolved, monitor, prepared.tls.is_some())?;
    let zenoh_args = |name: &str| endpoints.get(name).map(|e| e.to_args()).unwrap_or_default();
    let host = |name: &str| crate::launch::hosts::emulated(&resolved, name, &prepared.domain, lan.as_ref());
    let role = asn_runtime::role::Role {
        config: asn_runtime::launcher::BLOB_PATH.into(),
        run_prefix: run.clone(),
        out: out.to_path_buf(),
        participants: Some(participants.clone()),
        remote: asn_runtime::transport::RemoteConfig {
            allow_plaintext: team.is_some_and(|t| t.allow_plaintext),
            ..Default::default()
        },
        domain: prepared.domain.clone(),
        tls: prepared.tls.clone(),
    };
    // Arguments as the OS has them: a folder's name need not be UTF-8.
    let common = |name: &str| -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![name.into()];
        args.extend(crate::verbosity_args());
        args.extend(role.to_args());
        args
    };
    let mut sim_args = common("sim");
    sim_args.extend(zenoh_args("sim"));
    // The simulator's ticks are the run's clock: it runs under the nodes' policy, unpinned (its
    // scans use every core).
    let sim_rt = crate::launch::roles::RtArgs {
        pin: false,
        cpu: None,
        ..rt.clone()
    };
    sim_args.extend(sim_rt.to_args(0).into_iter().map(OsString::from));
    sim_args.extend(ros2.to_args()?.into_iter().map(OsString::from));
    let mut specs = vec![ChildSpec {
        name: "sim".into(),
        program: exe.clone(),
        args: sim_args,
        primary: true,
        helper: false,
        restartable: false,
        host: host("sim"),
    }];
    specs.retain(|c| here(&c.name));
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    for (i, r) in s.robots.iter().enumerate().filter(|(_, r)| here(&r.name)) {
        let mut args = common("node");
        args.extend(["--name".into(), r.name.clone().into()]);
        if monitor {
            args.push("--monitor".into());
        }
        args.extend(rt.to_args(i % cpus).into_iter().map(OsString::from));
        if stagger {
            // Phases spread over 75% of the period, counted from when the tick was sent: the rest is
            // left to the jitter of the ticks (sent after the simulator's world stage, 0.15–0.6 s
            // at 1000 robots). A slot later than the next tick is skipped, and over 90% of the
            // period the last slots were.
            let phase = (STAGGER_SPAN * s.period_s * 1e9 * i as f64 / s.robots.len() as f64) as u64;
            args.extend(["--phase-ns".into(), phase.to_string().into()]);
        }
        args.extend(zenoh_args(&r.name));
        specs.push(ChildSpec {
            name: r.name.clone(),
            program: exe.clone(),
            args,
            primary: false,
            helper: false,
            restartable: true,
            host: host(&r.name),
        });
    }
    // A real robot's driver runs on its node's host, beside it.
    for r in s.robots.iter().filter(|r| r.driver.is_some() && here(&r.name)) {
        let mut args = common("driver");
        args.insert(1, "ros2".into());
        args.extend(["--name".into(), r.name.clone().into()]);
        let name = asn_ros2::driver::participant_name(&r.name);
        specs.push(ChildSpec {
            name,
            program: exe.clone(),
            args,
            primary: false,
            // It keeps the robot safe until the run is over; the nodes end the run.
            helper: true,
            restartable: false,
            host: host(&r.name),
        });
    }
    if monitor && here("monitor") {
        let mut args = common("monitor");
        args.extend(zenoh_args("monitor"));
        args.extend(ros2.to_args()?.into_iter().map(OsString::from));
        specs.push(ChildSpec {
            name: "monitor".into(),
            program: exe,
            args,
            primary: false,
            helper: false,
            restartable: false,
            host: host("monitor"),
        });
    }
    let policy = match s.on_crash {
        OnCrash::StopAll => CrashPolicy::StopAll,
        OnCrash::KeepRunning => CrashPolicy::KeepRunning,
        OnCrash::Restart => CrashPolicy::Restart {
            max: s.restart.max,
            backoff: std::time::Duration::from_secs_f64(s.restart.backoff_s),
        },
    };
    let opts = LaunchOptions {
        policy,
        grace: std::time::Duration::from_secs(5),
        domain: &prepared.domain,
        blob: Some(&prepared.blob),
        log_dir: Some(&out.join("logs")),
        quiet: crate::quiet(),
    };
    let report = asn_runtime::launcher::run(&specs, &opts, || {}).map_err(|e| {
        if stop_requested() {
            interrupted()
        } else {
            crate::fail(e)
        }
    })?;
    let radio = match &lan {
        Some(l) => match l.counters() {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::warn!("the kernel's radio counters could not be read: {e}");
                None
            }
        },
        None => None,
    };
    Ok(Launched { report, radio })
}

/// What a launch starts beside the simulator and the nodes, and how.
#[derive(Default)]
pub struct Plan<'a> {
    /// The monitor (its reference filter and the run's outputs).
    pub monitor: bool,
    /// Nodes' phases spread over the period (a stress test on the wall clock).
    pub stagger: bool,
    /// The simulated robots as ROS 2 robots.
    pub ros2: crate::launch::roles::Ros2SimArgs,
    /// Only this computer's part of a team on computers of its own.
    pub team: Option<&'a Team>,
}

/// A team on computers of its own (`asn robot`): the run prefix every computer shares, and the
/// participants that run on this one.
pub struct Team {
    pub prefix: String,
    pub here: Vec<String>,
    /// Plain TCP between computers, asked for by name (`--insecure-plaintext`).
    pub allow_plaintext: bool,
}

/// How a launch ended, and on real network stacks what the kernel counted on the radio.
pub struct Launched {
    pub report: asn_runtime::launcher::LaunchReport,
    pub radio: Option<asn_runtime::netns::RadioCounters>,
}
