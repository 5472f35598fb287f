//! `asn`: an active sensor network for coordinated search. `asn run` starts the simulator, one
//! process per robot and a monitor, all over iceoryx2 shared memory.

mod bench;
mod eval;
mod launch;

use launch::{roles, run, stress};

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "asn",
    version,
    about = "Decentralized coordinated search over iceoryx2 shared memory",
    after_help = "Every field of a scenario, its range and its default: configs/README.md.\nPlumbing, started by `asn run` and usable by hand: `asn sim`, `asn node`, `asn monitor` (each has --help)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// More messages: -v debug, -vv trace (RUST_LOG, when set, chooses instead).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
}

/// The crates whose messages -v and -q govern; others show warnings unless RUST_LOG asks for more.
const OWN_CRATES: [&str; 8] = [
    "asn",
    "asn_ros2",
    "asn_runtime",
    "asn_world",
    "asn_search",
    "asn_onboard",
    "asn_sim",
    "asn_monitor",
];

/// RustDDS warns of every UDP datagram over 1500 bytes (loopback and IP fragments carry them), and
/// ros2-client 0.12 drops its DDS participant before its discovery writer, so a clean exit logs
/// "Cannot remove Writer" from `rustdds::dds::pubsub`. Zenoh's peer routing warns at every session
/// that gossip is off, which asn's remote config chooses (peers are listed), and its orchestrator
/// when a peer listed is not up yet (it is tried again). None is news to a user.
const QUIETER: [&str; 4] = [
    "rustdds=error",
    "rustdds::dds::pubsub=off",
    "zenoh::net::routing::hat::peer=error",
    "zenoh::net::runtime::orchestrator=error",
];

static VERBOSITY: std::sync::OnceLock<asn_runtime::log::Verbosity> = std::sync::OnceLock::new();

/// The flags that give a launched child this process's verbosity. A quiet launcher's children
/// still log normally: their log files keep every line, and the launcher keeps them off the terminal.
pub fn verbosity_args() -> Vec<std::ffi::OsString> {
    match VERBOSITY.get().copied().unwrap_or(0) {
        v if v <= 0 => Vec::new(),
        v => vec![format!("-{}", "v".repeat(v as usize)).into()],
    }
}

/// `-q`: only warnings and errors on the terminal.
pub fn quiet() -> bool {
    VERBOSITY.get().is_some_and(|v| *v < 0)
}

#[derive(Subcommand)]
enum Command {
    /// Run a search scenario: simulator, one node process per robot, a monitor.
    #[command(after_help = SCENARIO_HELP)]
    Run(run::RunArgs),
    /// Check a scenario, with the flags of `asn run`, without running it: the same errors and exit
    /// code as `asn run`, and nothing started or written.
    #[command(after_help = SCENARIO_HELP)]
    Check(run::RunArgs),
    /// One computer of a team on computers of its own: starts the participants that the scenario's
    /// `[computers]` table puts at NAME's address and joins the others over Zenoh.
    #[command(after_help = SCENARIO_HELP)]
    Robot(launch::computer::RobotArgs),
    /// Stress test: N node processes at a fixed rate on the wall clock; writes stress.json.
    #[command(after_help = SCENARIO_HELP)]
    Stress(stress::StressArgs),
    /// The team's keys for TLS links: a certificate authority and one key and certificate per
    /// participant (`asn run --tls DIR`).
    #[command(after_help = SCENARIO_HELP)]
    Keys(launch::keys::KeysArgs),
    /// Compare planners: scenarios x seeds in parallel, resumable; writes eval.md, eval.csv, pictures.
    #[command(after_help = SCENARIO_HELP)]
    Eval(eval::EvalArgs),
    /// The simulator alone, for nodes started by hand (`asn node`) on another terminal.
    #[command(hide = true)]
    Sim(roles::SimArgs),
    /// One search node (a robot's onboard process).
    #[command(hide = true)]
    Node(roles::NodeArgs),
    /// The monitor: a centralized reference filter over every node's observations; writes the outputs.
    #[command(hide = true)]
    Monitor(roles::MonitorArgs),
    /// A real robot's driver: `asn driver ros2` serves a node the robot's scan, pose and command over
    /// ROS 2 (started by `asn run` for every robot with a `driver`).
    Driver {
        #[command(subcommand)]
        what: DriverCommand,
    },
    /// Benchmarks: `asn bench transport [--out FILE]`, `asn bench all [--out DIR]`.
    Bench {
        #[command(subcommand)]
        what: bench::BenchCommand,
    },
    /// The receiving process of `asn bench transport`.
    #[command(hide = true)]
    BenchPeer(bench::transport::PeerArgs),
    /// One CPU-bound worker of `asn bench load`'s hog, where stress-ng is not to be had.
    #[command(hide = true)]
    BenchHog,
    /// Write a generated map as a ROS map_server YAML + PGM: `acfr` (our drawing of the paper's
    /// office) or `office` (a floor of any size from a seed: corridors, rooms with doors, furniture).
    Map {
        /// Which map: `acfr` or `office`.
        name: String,
        /// The map's YAML; its PGM is written beside it.
        #[arg(long, value_name = "FILE.yaml")]
        out: PathBuf,
        /// Replace the YAML and PGM if they are there (never without it).
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        office: OfficeArgs,
    },
}

#[derive(Subcommand)]
enum DriverCommand {
    /// A ROS 2 robot: LaserScan and PoseWithCovarianceStamped in, Twist or TwistStamped out (DDS).
    Ros2(roles::DriverArgs),
}

/// Where every command that takes a scenario sends its reader.
const SCENARIO_HELP: &str = "SCENARIO is a TOML file; every field, its range and its default: configs/README.md.";

/// The size of a generated office floor (`asn map office`).
#[derive(clap::Args)]
struct OfficeArgs {
    /// Width in metres (office).
    #[arg(long, default_value_t = 60.0)]
    width: f64,
    /// Height in metres (office).
    #[arg(long, default_value_t = 40.0)]
    height: f64,
    /// Rooms, spread over both sides of every corridor (office).
    #[arg(long, default_value_t = 24)]
    rooms: usize,
    /// The floor's seed (office).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Cell size in metres (office).
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
}

/// Bad input (a file, a field, a flag): one line naming it, exit code 2.
pub struct UserError(pub String);

/// Exit codes (the README has the table).
pub mod exit {
    pub const BAD_INPUT: u8 = 2;
    /// The run failed on its own: a process, the disk, the shared memory.
    pub const FAILED: u8 = 4;
    /// The run finished, but a real robot never moved.
    pub const ROBOT_STILL: u8 = 5;
}

/// What ends a command early: one line on stderr and its exit code. Anything not marked as bad input
/// is a failure of the run, not of the user.
pub struct Failure {
    pub code: u8,
    pub msg: String,
}

impl<E: std::fmt::Display> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure {
            code: exit::FAILED,
            msg: e.to_string(),
        }
    }
}

impl From<UserError> for Failure {
    fn from(e: UserError) -> Self {
        Failure {
            code: exit::BAD_INPUT,
            msg: e.0,
        }
    }
}

/// A failure of the run (code 4) with this message.
pub fn fail(msg: impl std::fmt::Display) -> Failure {
    Failure {
        code: exit::FAILED,
        msg: msg.to_string(),
    }
}

/// Marks an error as the user's input.
pub fn input(e: impl std::fmt::Display) -> UserError {
    UserError(e.to_string())
}

fn main() -> ExitCode {
    // What the run costs counts from here, not from what an exec'ing parent (`cargo run`) reaped.
    asn_runtime::launcher::mark_process_start();
    // SIGPIPE stays ignored (Rust's default) and every line goes out through outln!/errln!, so a
    // closed pipe (`asn run | head`) drops lines instead of panicking.
    let cli = Cli::parse();
    let verbosity = if cli.quiet { -1 } else { cli.verbose.min(2) as i8 };
    let _ = VERBOSITY.set(verbosity);
    // A launched child's lines get their `[name]` from the launcher; the launcher's own, `[asn]`.
    let child = matches!(
        cli.command,
        Command::Sim(_)
            | Command::Node(_)
            | Command::Monitor(_)
            | Command::Driver { .. }
            | Command::BenchPeer(_)
            | Command::BenchHog
    );
    asn_runtime::log::init_with(verbosity, (!child).then_some("asn"), &OWN_CRATES, &QUIETER);
    let result = match cli.command {
        Command::Run(a) => run::run(a),
        Command::Check(a) => run::check(a),
        Command::Stress(a) => stress::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Keys(a) => launch::keys::run(a),
        Command::Robot(a) => launch::computer::run(a),
        Command::Sim(a) => roles::sim(a),
        Command::Node(a) => roles::node(a),
        Command::Monitor(a) => roles::monitor(a),
        Command::Driver {
            what: DriverCommand::Ros2(a),
        } => roles::driver(a),
        Command::Map {
            name,
            out,
            force,
            office,
        } => write_map(&name, &out, force, &office),
        Command::Bench { what } => bench::run(what),
        Command::BenchPeer(a) => bench::transport::peer(a),
        Command::BenchHog => bench::load::hog(),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(Failure { code, msg }) => {
            let _ = writeln!(std::io::stderr(), "error: {msg}");
            ExitCode::from(code)
        }
    }
}

fn write_map(name: &str, out: &std::path::Path, force: bool, o: &OfficeArgs) -> Result<u8, Failure> {
    if out.extension().is_none_or(|e| e != "yaml") {
        return Err(UserError(format!("--out {}: expected a file name ending in .yaml", out.display())).into());
    }
    let pgm = out.with_extension("pgm");
    if !force && let Some(there) = [out, pgm.as_path()].into_iter().find(|p| p.exists()) {
        return Err(UserError(format!(
            "--out {}: {} is already there; choose another --out, or add --force to replace it",
            out.display(),
            there.display()
        ))
        .into());
    }
    let map = match name {
        "acfr" => asn_world::acfr::draw(),
        "office" => asn_world::office::generate(&asn_world::office::OfficeSpec {
            width_m: o.width,
            height_m: o.height,
            rooms: o.rooms,
            seed: o.seed,
            resolution_m: o.resolution,
        })
        .map_err(UserError)?,
        _ => return Err(UserError(format!("unknown map `{name}`: `acfr` or `office`")).into()),
    };
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| UserError(format!("{}: {e}", dir.display())))?;
    }
    asn_world::map::save_pgm_map(&map, out).map_err(|e| UserError(format!("{}: {e}", out.display())))?;
    asn_runtime::outln!("wrote {} and its .pgm", out.display());
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every option and argument of every command, hidden plumbing included, says what it is.
    fn undocumented(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
        let path = format!("{path} {}", cmd.get_name());
        if cmd.get_about().is_none() && path != " asn" {
            out.push(format!("{path}: the command"));
        }
        for arg in cmd.get_arguments() {
            let id = arg.get_id().as_str();
            if id == "help" || id == "version" {
                continue;
            }
            if arg.get_help().is_none() && arg.get_long_help().is_none() {
                out.push(format!("{path}: {id}"));
            }
        }
        for sub in cmd.get_subcommands() {
            if sub.get_name() != "help" {
                undocumented(sub, &path, out);
            }
        }
    }

    #[test]
    fn every_option_of_every_command_has_help_text() {
        let mut missing = Vec::new();
        undocumented(&Cli::command(), "", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
    }

    #[test]
    fn the_child_processes_are_kept_out_of_the_top_level_help() {
        let help = Cli::command().render_help().to_string();
        for child in ["sim", "node", "monitor", "bench-peer"] {
            assert!(
                !help.lines().any(|l| l.trim_start().starts_with(&format!("{child} "))),
                "{help}"
            );
        }
        assert!(help.contains("Plumbing"), "{help}");
    }
}
