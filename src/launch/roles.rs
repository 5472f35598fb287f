//! The child processes of a run, as thin commands: simulator, node, monitor and driver. Each is a
//! library's participant (`asn-sim`, `asn-onboard`, `asn-monitor`, `asn-ros2`) started from the
//! runtime's harness (`asn_runtime::role`); this only parses its flags and decodes the run's files.

use std::path::Path;

pub use asn_runtime::role::RoleArgs;
use asn_runtime::role::{Role, exit_code};
use asn_world::inputs::{MapInputs, RunFiles};
use asn_world::scenario::{Resolved, Scenario};
use clap::Args;

use crate::Failure;

/// Real-time settings of the node processes.
#[derive(Args, Clone, Default)]
pub struct RtArgs {
    /// Run the cycle thread under SCHED_FIFO at this priority (1–99).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub fifo_priority: Option<i32>,
    /// Pin each node to one CPU (node i on CPU i mod the CPU count).
    #[arg(long)]
    pub pin: bool,
    /// Lock the node's memory (mlockall), after checking the memlock limit.
    #[arg(long)]
    pub lock_memory: bool,
    /// A real-time setting that cannot be applied is an error instead of a warning.
    #[arg(long)]
    pub rt: bool,
    /// The CPU to pin to (set by `asn run --pin`).
    #[arg(long, hide = true)]
    pub cpu: Option<usize>,
}

impl RtArgs {
    pub fn to_args(&self, cpu: usize) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(p) = self.fifo_priority {
            v.extend(["--fifo-priority".to_string(), p.to_string()]);
        }
        if self.pin {
            v.extend(["--cpu".to_string(), cpu.to_string()]);
        }
        if self.lock_memory {
            v.push("--lock-memory".into());
        }
        if self.rt {
            v.push("--rt".into());
        }
        v
    }

    pub fn settings(&self) -> asn_runtime::rt::RtSettings {
        asn_runtime::rt::RtSettings {
            fifo_priority: self.fifo_priority,
            cpu: self.cpu,
            lock_memory: self.lock_memory,
            required: self.rt,
        }
    }
}

#[derive(Args, Clone)]
pub struct NodeArgs {
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub role: RoleArgs,
    /// The robot this node runs on.
    #[arg(long)]
    pub name: String,
    /// Publish observations and estimates for the monitor.
    #[arg(long)]
    pub monitor: bool,
    /// Real time only: run each cycle this many nanoseconds after its tick.
    #[arg(long, default_value_t = 0)]
    pub phase_ns: u64,
}

pub fn participants(s: &Scenario, given: &Option<Vec<String>>) -> Vec<String> {
    given.clone().unwrap_or_else(|| {
        s.robots
            .iter()
            .map(|r| r.name.clone())
            .chain(["monitor".to_string()])
            .collect()
    })
}

/// Writes a report whole (a temporary file, then a rename): a reader never sees half a file.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value)?;
    asn_runtime::output::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// The start of participant `name`: its role, and the run's files it was handed (the launcher
/// checked them, so a failure here is the run's); with `--tls`, its links' security.
fn start(a: RoleArgs, name: &str) -> Result<(Role, Resolved, MapInputs), Failure> {
    let mut role = Role::from_args(a)?;
    let files = RunFiles::open(&role.config)?;
    let scenario = files.resolved(&role.config)?;
    let maps = files.maps()?;
    role.remote.security = role.link_security(name, asn_wire::hosts::grants(&scenario));
    if let Some(e) = role.remote.plaintext_beyond_loopback() {
        return Err(crate::UserError(format!(
            "{e}: the team's links in plaintext beyond this machine; give --tls DIR (keys from `asn keys`), or --insecure-plaintext to ask for it"
        ))
        .into());
    }
    Ok((role, scenario, maps))
}

/// A child stopped by a signal says so (130, 143): its launcher, or whoever sent it, sees that it
/// did not finish the run, even though it wrote its report.
fn finished() -> Result<u8, Failure> {
    Ok(exit_code())
}

/// `asn sim`: the role's flags and the real-time settings of its cycle (the clock of the run).
#[derive(Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub ros2: Ros2SimArgs,
}

/// The simulated robots as ROS 2 robots.
#[derive(Args, Clone, Default)]
pub struct Ros2SimArgs {
    /// Also publish every simulated robot's scan (/<robot>/scan) and pose (/<robot>/amcl_pose) over
    /// ROS 2, and let a Twist on /<robot>/cmd_vel drive it while fresh.
    #[arg(long)]
    pub ros2: bool,
    /// The DDS domain of --ros2 [default: ROS_DOMAIN_ID, else 0].
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=asn_world::driver::MAX_DOMAIN_ID as i64))]
    pub ros2_domain: Option<u16>,
}

impl Ros2SimArgs {
    /// The domain: the flag's, else `ROS_DOMAIN_ID`'s, else 0.
    pub fn domain(&self) -> Result<u16, crate::UserError> {
        match self.ros2_domain {
            Some(d) => Ok(d),
            None => Ok(asn_world::driver::env_domain()
                .map_err(|why| crate::UserError(format!("--ros2: {why}")))?
                .unwrap_or(0)),
        }
    }

    /// The flags of the simulator's command, the domain resolved here.
    pub fn to_args(&self) -> Result<Vec<String>, crate::UserError> {
        Ok(if self.ros2 {
            vec!["--ros2".into(), "--ros2-domain".into(), self.domain()?.to_string()]
        } else {
            Vec::new()
        })
    }
}

/// `asn driver ros2`: the driver of one real robot.
#[derive(Args)]
pub struct DriverArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    /// The robot it drives (its `[[robots]]` entry has `driver = { kind = "ros2", … }`).
    #[arg(long)]
    pub name: String,
}

pub fn driver(a: DriverArgs) -> Result<u8, Failure> {
    let (role, scenario, _) = start(a.role, &a.name)?;
    let o = asn_ros2::driver::DriverOptions {
        scenario,
        run_prefix: role.run_prefix,
        robot: a.name,
        out: role.out,
    };
    asn_ros2::driver::run(o, &role.domain)?;
    finished()
}

pub fn sim(s: SimArgs) -> Result<u8, Failure> {
    let rt = s.rt.settings();
    let (role, scenario, maps) = start(s.role, asn_wire::hosts::SIM)?;
    let participants = participants(&scenario.s, &role.participants);
    let mirror: Option<Box<dyn asn_sim::process::Mirror>> = if s.ros2.ros2 {
        let sc = &scenario.s;
        let names: Vec<String> = asn_sim::world::simulated(sc)
            .map(|i| sc.robots[i].name.clone())
            .collect();
        let bridge = asn_ros2::sim_bridge::SimBridge::new(s.ros2.domain()?, &names, &sc.laser, sc.period_s, &maps.map)?;
        Some(Box::new(bridge))
    } else {
        None
    };
    let o = asn_sim::process::SimOptions {
        scenario,
        maps,
        run_prefix: role.run_prefix,
        participants,
        remote: role.remote,
        out: role.out,
        rt,
        mirror,
    };
    asn_sim::process::run(o, &role.domain)?;
    finished()
}

pub fn node(a: NodeArgs) -> Result<u8, Failure> {
    let (role, scenario, maps) = start(a.role, &a.name)?;
    let participants = participants(&scenario.s, &role.participants);
    let o = asn_onboard::NodeOptions {
        scenario: std::rc::Rc::new(scenario),
        maps,
        run_prefix: role.run_prefix,
        name: a.name.clone(),
        participants,
        monitor: a.monitor,
        phase_ns: a.phase_ns,
        rt: a.rt.settings(),
        out: role.out,
        remote: role.remote,
    };
    match asn_onboard::run(o, &role.domain) {
        // Not a failure of the run: the crash it follows was its failure.
        Err(e @ asn_onboard::NodeError::LostState) => {
            tracing::error!("{e}");
            Ok(3)
        }
        r => {
            r?;
            finished()
        }
    }
}

/// `asn monitor`: the role's flags, and with `--ros2` every node's estimate on ROS 2.
#[derive(Args)]
pub struct MonitorArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    #[command(flatten)]
    pub ros2: Ros2SimArgs,
}

/// The nodes' estimates on ROS 2, as the monitor hands them over.
struct RosEstimates(asn_ros2::estimates::EstimateBridge);

impl asn_monitor::EstimateSink for RosEstimates {
    fn estimate(&mut self, robot: usize, geom: &asn_world::GridGeometry, cells: &[f32]) {
        self.0.publish(robot, geom, cells);
    }
}

pub fn monitor(a: MonitorArgs) -> Result<u8, Failure> {
    let (role, scenario, maps) = start(a.role, asn_wire::hosts::MONITOR)?;
    let participants = participants(&scenario.s, &role.participants);
    let estimates: Option<Box<dyn asn_monitor::EstimateSink>> = if a.ros2.ros2 {
        let names: Vec<String> = scenario.s.robots.iter().map(|r| r.name.clone()).collect();
        let bridge = asn_ros2::estimates::EstimateBridge::new(a.ros2.domain()?, &names)?;
        Some(Box::new(RosEstimates(bridge)))
    } else {
        None
    };
    let o = asn_monitor::MonitorOptions {
        estimates,
        scenario,
        maps,
        run_prefix: role.run_prefix,
        participants,
        remote: role.remote,
        out: role.out,
    };
    asn_monitor::run(o, &role.domain)?;
    finished()
}
