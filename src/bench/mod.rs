//! `asn bench`: transport latency (`transport`, with a payload sweep in `sweep`), the performance
//! table in one run (`all`), and deadlines under load (`load`).

pub mod all;
pub mod common;
pub mod load;
pub mod netns;
pub mod sweep;
pub mod transport;
pub mod zenoh_raw;

use clap::Subcommand;

use asn_report::TransportReport;
use transport::{CELLS, KINDS, TransportArgs, lateness, rows};

use crate::Failure;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Transport latency and CPU: asn vs raw iceoryx2 vs asn over Zenoh vs TCP loopback.
    Transport(TransportArgs),
    /// The README's performance table in one run: transport, lockstep speed, scaling, highest rate.
    All(all::AllArgs),
    /// Deadlines next to a CPU hog on every core: SCHED_OTHER and SCHED_FIFO, quiet and loaded.
    Load(load::LoadArgs),
}

pub fn run(cmd: BenchCommand) -> Result<u8, Failure> {
    let a = match cmd {
        BenchCommand::Transport(a) => a,
        BenchCommand::All(a) => return all::run(a),
        BenchCommand::Load(a) => return load::run(a),
    };
    if let Some(out) = &a.out
        && (out.is_dir() || out.parent().is_some_and(|p| !p.as_os_str().is_empty() && !p.is_dir()))
    {
        return Err(crate::UserError(format!("--out {}: not a file in an existing folder", out.display())).into());
    }
    let exe = std::env::current_exe()?;
    let kinds: Vec<&str> = KINDS
        .into_iter()
        .filter(|k| a.only.as_deref().is_none_or(|o| o == *k))
        .collect();
    let [asn, iceoryx2, zenoh, zenoh_raw, tcp] = rows(&exe, &kinds, CELLS, a.messages as usize)?;
    let wanted: Vec<&str> = netns::KINDS
        .iter()
        .map(|(k, _)| *k)
        .filter(|k| a.only.as_deref().is_none_or(|o| o == *k))
        .collect();
    let [zenoh_netns_tcp, zenoh_netns_tls, zenoh_netns_udp] = match netns::unavailable() {
        Some(why) if !wanted.is_empty() => {
            asn_runtime::errln!("the rows between network namespaces are left out: {why}");
            [None, None, None]
        }
        _ => netns::rows(&exe, &wanted, CELLS, a.messages as usize)?,
    };
    let payload_sweep = match a.payload.is_empty() {
        true => None,
        false => Some(sweep::sweep(&exe, &kinds, &a.payload, a.messages as usize)?),
    };
    let report = TransportReport {
        schema_version: asn_report::SCHEMA_VERSION,
        payload_bytes: CELLS * 4,
        asn,
        iceoryx2,
        zenoh,
        zenoh_raw,
        tcp,
        zenoh_netns_tcp,
        zenoh_netns_tls,
        zenoh_netns_udp,
        wakeup_lateness: lateness(a.lateness_s),
        payload_sweep,
    };
    let text = serde_json::to_string_pretty(&report)?;
    asn_runtime::outln!("{text}");
    if let Some(out) = a.out {
        asn_runtime::output::write_atomic(&out, text.as_bytes())?;
        if let Some(sweep) = &report.payload_sweep {
            let stem = out
                .file_stem()
                .map_or("transport".into(), |s| s.to_string_lossy().into_owned());
            let png = out.with_file_name(format!("{stem}-payload.png"));
            sweep::picture(&png, sweep)?;
            asn_runtime::errln!("payload sweep picture: {}", png.display());
        }
    }
    Ok(0)
}
