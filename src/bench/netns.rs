//! `asn bench transport`'s rows between two network namespaces (as `--hosts netns` places hosts):
//! the sender in one and the receiver in the other, each with its own network stack, joined by
//! veths and a bridge. asn's topics over Zenoh on TCP, on TLS (mutual, with the access control of a
//! run) and on UDP, the same grid one way.

use std::net::IpAddr;
use std::process::{Command, Stdio};

use asn_report::transport::TransportRow;
use asn_runtime::netns::{KernelRadio, Lan, LanHost, LanSpec};

use super::transport::PeerResult;
use crate::Failure;

/// The rows, in the report's order, and the Zenoh protocol each uses.
pub const KINDS: [(&str, &str); 3] = [
    ("zenoh_netns_tcp", "tcp"),
    ("zenoh_netns_tls", "tls"),
    ("zenoh_netns_udp", "udp"),
];

/// Why the rows cannot be measured here, if they cannot.
pub fn unavailable() -> Option<String> {
    if !nix::unistd::geteuid().is_root() {
        return Some("they need root (network namespaces)".into());
    }
    asn_runtime::netns::check_tools(false).err().map(|e| e.to_string())
}

/// Each row of `KINDS` that `wanted` names, with grids of `cells`.
pub fn rows(
    exe: &std::path::Path,
    wanted: &[&str],
    cells: usize,
    messages: usize,
) -> Result<[Option<TransportRow>; 3], Failure> {
    let mut rows = [None, None, None];
    for (k, (kind, proto)) in KINDS.into_iter().enumerate() {
        if !wanted.contains(&kind) {
            continue;
        }
        let polled = measure(exe, proto, "polled", cells, messages)?;
        let woken = measure(exe, proto, "woken", cells, messages)?;
        asn_runtime::errln!(
            "{kind:>16}, {:>8} B: polled p50 {:.1} µs (p99 {:.1}), woken p50 {:.1} µs, cpu {:.1} µs/grid",
            cells * 4,
            polled.0.transport.p50_us,
            polled.0.transport.p99_us,
            woken.0.transport.p50_us,
            woken.1
        );
        rows[k] = Some(TransportRow {
            polled: polled.0.transport,
            woken: woken.0.transport,
            cpu_us_per_grid: woken.1,
            polled_end_to_end: polled.0.end_to_end,
            woken_end_to_end: woken.0.end_to_end,
        });
    }
    Ok(rows)
}

/// One protocol in one mode: what the receiver measured, and CPU µs per grid of both ends.
fn measure(
    exe: &std::path::Path,
    proto: &str,
    mode: &str,
    cells: usize,
    messages: usize,
) -> Result<(PeerResult, f64), Failure> {
    let tag = format!("b{}{mode}", proto);
    let wired = LanHost { radio: false };
    let lan = Lan::create(
        &tag,
        &LanSpec {
            hosts: vec![wired.clone(), wired],
            radio: KernelRadio::default(),
        },
    )
    .map_err(|e| crate::fail(format!("bench transport, between namespaces: {e}")))?;
    let (sender_ip, receiver_ip) = (lan.address(0), lan.address(1));
    let keys = std::env::temp_dir().join(format!("asn-bench-keys-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&keys);
    let mut arg = format!("asn-bench/{}-{tag}|{proto}/{sender_ip}:7447", std::process::id());
    if proto == "tls" {
        crate::launch::keys::make_team(
            &keys,
            &[
                ("sender", vec![IpAddr::V4(sender_ip)]),
                ("receiver", vec![IpAddr::V4(receiver_ip)]),
            ],
            1,
        )?;
        arg = format!("{arg}|{}", keys.display());
    }
    let start = |ns: String, kind: &str| {
        Command::new("ip")
            .args(["netns", "exec", &ns])
            .arg(exe)
            .args([
                "bench-peer",
                kind,
                mode,
                &arg,
                &messages.to_string(),
                &cells.to_string(),
            ])
            .stdout(Stdio::piped())
            .spawn()
    };
    let receiver = start(lan.netns(1), "zenoh")?;
    let sender = start(lan.netns(0), "zenoh-send")?;
    let sent = sender.wait_with_output()?;
    let got = receiver.wait_with_output()?;
    let _ = std::fs::remove_dir_all(&keys);
    if !sent.status.success() || !got.status.success() {
        return Err(crate::fail(format!(
            "bench transport over {proto} between namespaces: the sender ended {}, the receiver {}",
            sent.status, got.status
        )));
    }
    let v: PeerResult = serde_json::from_slice(&got.stdout).map_err(|e| crate::fail(format!("bench peer: {e}")))?;
    let s: serde_json::Value =
        serde_json::from_slice(&sent.stdout).map_err(|e| crate::fail(format!("bench sender: {e}")))?;
    // UDP is best effort: what it loses is its figure, not a failure.
    if proto == "udp" && v.received < messages as u64 {
        asn_runtime::errln!("{:>16}: {} of {messages} grids arrived", "udp", v.received);
    }
    if v.corrupt > 0 || (proto != "udp" && v.received < messages as u64) {
        return Err(crate::fail(format!(
            "bench transport over {proto} between namespaces: {} of {messages} grids arrived, {} with other cells than were sent",
            v.received, v.corrupt
        )));
    }
    let cpu = (s["cpu_ns"].as_u64().unwrap_or(0) + v.cpu_ns) as f64 / messages as f64 / 1000.0;
    Ok((v, cpu))
}
