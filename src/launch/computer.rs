//! `asn robot SCENARIO --name NAME`: one computer of a team on computers of its own. The scenario's
//! `[computers]` table gives each participant's address; this command starts, here, every
//! participant the table puts at NAME's address (a robot's node and, for a real robot, its driver; on
//! the simulator's computer the simulator and the monitor too), on iceoryx2 inside the computer, and joins the
//! others over Zenoh at the table's addresses. Every computer derives the same endpoints and the
//! same run prefix from the scenario, so the commands can start in any order.

use std::path::PathBuf;
use std::time::Instant;

use asn_runtime::{Domain, outln};
use asn_wire::hosts::{MONITOR, SIM};
use asn_world::scenario::{Hosts, LinkTransport};
use clap::Args;

use crate::launch::overrides::Overrides;
use crate::launch::run::{self, Launched, Team};
use crate::{Failure, UserError, input};

#[derive(Args)]
pub struct RobotArgs {
    /// Scenario file with a `[computers]` table (each participant's address).
    pub scenario: PathBuf,
    /// This computer's participant: a robot's name, or `sim`. Every participant the table puts at
    /// its address runs here.
    #[arg(long)]
    pub name: String,
    /// Output folder of this computer (default runs/<date-time>-NAME/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of every random draw; every computer of the team must give the same.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulated seconds to search; every computer of the team must give the same.
    #[arg(long)]
    pub duration: Option<f64>,
    /// The team's keys (`asn keys`): this computer needs `ca.pem` and the pairs of the
    /// participants that run here, never `ca.key` (as `[network] tls`).
    #[arg(long, value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// Plain TCP between the computers, for a network you trust.
    #[arg(long)]
    pub insecure_plaintext: bool,
    #[command(flatten)]
    pub rt: crate::launch::roles::RtArgs,
}

/// The Zenoh key prefix every computer of the team derives from the scenario.
fn team_prefix(name: &str, seed: u64) -> String {
    let name: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '-' })
        .collect();
    format!("asn/team-{name}-{seed}")
}

pub fn run(a: RobotArgs) -> Result<u8, Failure> {
    asn_runtime::signals::install_stop_handler();
    let watchdog = run::preparation_watchdog()?;
    let path = run::scenario_path(&a.scenario)?;
    let o = Overrides {
        seed: a.seed,
        duration_s: a.duration,
        ..Default::default()
    };
    let (mut s, files) = run::resolve(&path, &o)?;
    let at = |why: String| UserError(format!("{}: {why}", path.display()));
    if s.computers.is_empty() {
        return Err(at(
            "no [computers] table: asn robot needs every participant's address (configs/README.md); `asn run` runs a team on this machine".into(),
        )
        .into());
    }
    if s.network.hosts != Hosts::Single {
        return Err(at(
            "field `network.hosts`: emulated hosts are for one machine (`asn run`); on computers of their own leave it \"single\"".into(),
        )
        .into());
    }
    // Between computers the robots' links go over Zenoh, as every computer derives.
    s.network.transport = LinkTransport::Zenoh;
    let robots: Vec<String> = s.robots.iter().map(|r| r.name.clone()).collect();
    let mine = s.computers.endpoint(&a.name, &robots).ok_or_else(|| {
        UserError(format!(
            "--name {}: no participant of that name in {}'s [computers] (sim, monitor, {})",
            a.name,
            path.display(),
            robots.join(", ")
        ))
    })?;
    let here: Vec<String> = [SIM, MONITOR]
        .into_iter()
        .map(String::from)
        .chain(robots.iter().cloned())
        .filter(|p| s.computers.endpoint(p, &robots).is_some_and(|e| e.ip() == mine.ip()))
        .collect();
    let r = asn_world::scenario::Resolved::new(s.clone()).map_err(input)?;
    let tls = match a.tls.as_ref().or(s.network.tls.as_ref()) {
        Some(dir) => {
            let names: Vec<&str> = here.iter().map(String::as_str).collect();
            Some(run::check_keys(dir, &s, &r, &names)?)
        }
        None => None,
    };
    let domain = Domain::current().map_err(input)?;
    let folder = run::OutFolder::take(a.out.as_deref(), &format!("{}-{}", run::timestamp(), a.name))?;
    let out = folder.path.clone();
    let mut prepared = run::prepare(&s, files, &out, domain)?;
    prepared.tls = tls;
    watchdog.finish();
    if asn_runtime::signals::stop_requested() {
        return Err(run::interrupted());
    }
    outln!(
        "asn robot: {} of team `{}` on this computer ({}), seed {}, {} s; writing to {}",
        here.join(", "),
        s.name,
        mine.ip(),
        s.seed,
        s.duration_s,
        out.display()
    );
    let team = Team {
        prefix: team_prefix(&s.name, s.seed),
        here: here.clone(),
        allow_plaintext: a.insecure_plaintext,
    };
    let t0 = Instant::now();
    let plan = run::Plan {
        monitor: true,
        team: Some(&team),
        ..Default::default()
    };
    let Launched { report, radio } = run::launch(&s, &prepared, &out, &a.rt, &plan)?;
    let wall_s = t0.elapsed().as_secs_f64();
    if here.iter().any(|p| p == SIM) {
        let elsewhere: Vec<String> = robots.iter().filter(|r| !here.contains(r)).cloned().collect();
        let summary = crate::launch::summary::assemble(&s, &out, wall_s, &report, radio, &elsewhere)?;
        crate::launch::summary::print_table(&summary, &out);
    } else {
        for name in robots.iter().filter(|r| here.contains(r)) {
            let path = out.join("nodes").join(format!("{name}.json"));
            if let Some(n) = crate::launch::summary::read::<asn_onboard::NodeReport>(&path)? {
                outln!(
                    "  {name}: {} cycles, P_k {:.4} at the end, {} bad messages; its report: {}",
                    n.participant.executor.cycles,
                    n.pk_final,
                    n.bad_messages,
                    path.display()
                );
            }
        }
    }
    if let Some(e) = run::failed_child(&report) {
        return Err(e);
    }
    match report.exit_code() as u8 {
        0 => run::still_robots(&s, &out, |name| here.iter().any(|h| h == name)),
        code => Ok(code),
    }
}
