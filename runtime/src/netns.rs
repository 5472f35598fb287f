//! Hosts with real network stacks on one machine: each host a network namespace of its own, joined
//! by a veth pair to one Linux bridge that lives in a namespace of the LAN's own. Nothing is added
//! to the machine's own namespace, so nothing there routes to the LAN's addresses and no packet for
//! them can leave the machine. The radio between the hosts that are on it is the kernel's: nftables
//! drops a share of what each one receives from the others (its input hook, as a radio loses what
//! it fails to hear), and an HTB token bucket limits what each one sends them.
//!
//! The namespaces are made with iproute2, nftables and tc (`ip`, `nft`, `tc`), named
//! `asn-<pid>-…` after the process that made them; `Lan` removes them when dropped, and `sweep`
//! removes those whose maker died without it.

use std::io::Write;
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// Where iproute2 keeps named network namespaces.
const NETNS_DIR: &str = "/run/netns";

/// The LAN's private range, 10.213.0.0/16: hosts off the radio from 10.213.0.1, radio hosts from
/// 10.213.128.1 (so that one prefix, 10.213.128.0/17, names every radio host).
const NET: [u8; 2] = [10, 213];
const RADIO_PREFIX: &str = "10.213.128.0/17";

/// The most hosts one LAN holds on each side of its range.
pub const MAX_HOSTS: usize = 32_000;

/// One host of a LAN.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LanHost {
    /// On the radio: what it receives from other radio hosts is lost at the radio's rate and what it
    /// sends them is limited to the radio's rate. Off it (a simulator's, say), its links are wired.
    pub radio: bool,
}

/// The radio's loss and rate, applied by the kernel.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KernelRadio {
    /// Share of packets from another radio host that a radio host drops on arrival, in [0, 1).
    pub loss: f64,
    /// Pairs of radio hosts (by index into the LAN's hosts) whose loss is their own.
    pub pair_loss: Vec<((usize, usize), f64)>,
    /// What a radio host may send to the others, in kbit/s; 0 for unlimited.
    pub rate_kbps: f64,
}

/// What a LAN is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct LanSpec {
    /// In order: host k is the LAN's k-th namespace.
    pub hosts: Vec<LanHost>,
    /// What the kernel does to the traffic between radio hosts.
    pub radio: KernelRadio,
}

/// Why a LAN could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum LanError {
    /// A tool is not installed.
    #[error("`{0}` not found: real network stacks need iproute2 and nftables (apt-get install iproute2 nftables)")]
    Missing(String),
    /// A tool refused (the first line of what it said).
    #[error("`{command}` failed: {why}")]
    Command {
        /// The command line.
        command: String,
        /// Why.
        why: String,
    },
    /// More hosts than addresses.
    #[error("a LAN holds at most {MAX_HOSTS} hosts on each side of its range, not {0}")]
    TooMany(usize),
}

/// What the kernel counted on the radio over a run, summed over its hosts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RadioCounters {
    /// Packets that reached a radio host from another (before the loss).
    pub packets: u64,
    /// Their bytes, IP headers included: what went on the air.
    pub bytes: u64,
    /// Packets the loss dropped.
    pub dropped_packets: u64,
    /// TCP segments the radio hosts sent again.
    pub tcp_resent_segments: u64,
}

/// A LAN that exists: removed, namespaces and all, when dropped.
#[derive(Debug)]
pub struct Lan {
    tag: String,
    hosts: Vec<LanHost>,
    addresses: Vec<Ipv4Addr>,
}

/// Whether `ip`, `nft` (and `tc` when `rate` is asked for) can be run.
pub fn check_tools(rate: bool) -> Result<(), LanError> {
    let mut tools = vec![("ip", "-V"), ("nft", "--version")];
    if rate {
        tools.push(("tc", "-V"));
    }
    for (tool, arg) in tools {
        let found = Command::new(tool)
            .arg(arg)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok();
        if !found {
            return Err(LanError::Missing(tool.into()));
        }
    }
    Ok(())
}

/// The address of the `k`-th host off the radio, or on it.
pub fn host_address(k: usize, radio: bool) -> Ipv4Addr {
    let n = k as u32 + 1 + if radio { 1 << 15 } else { 0 };
    Ipv4Addr::new(NET[0], NET[1], (n >> 8) as u8, (n & 0xff) as u8)
}

/// Whether `ip` is in a LAN's range: reachable only from inside the namespaces of a LAN.
pub fn in_lan_range(ip: Ipv4Addr) -> bool {
    ip.octets()[..2] == NET
}

/// Whether every IPv4 route of this process's network stays inside a LAN's range (no default
/// route, no gateway): then nothing it sends to a LAN address can leave for another machine. True
/// in a host of a `Lan`; false on a machine with a network.
pub fn routes_stay_on_lan() -> bool {
    std::fs::read_to_string("/proc/net/route").is_ok_and(|t| routes_inside_lan(&t))
}

fn routes_inside_lan(table: &str) -> bool {
    let hex = |f: &str| u32::from_str_radix(f, 16).ok().map(|v| Ipv4Addr::from(v.swap_bytes()));
    let lan_mask = Ipv4Addr::new(255, 255, 0, 0);
    table.lines().skip(1).all(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        match (
            f.get(1).and_then(|d| hex(d)),
            f.get(2).and_then(|g| hex(g)),
            f.get(7).and_then(|m| hex(m)),
        ) {
            (Some(dest), Some(gw), Some(mask)) => {
                gw.is_unspecified()
                    && in_lan_range(dest)
                    && u32::from(mask) & u32::from(lan_mask) == u32::from(lan_mask)
            }
            _ => false,
        }
    })
}

fn run(mut cmd: Command, stdin: Option<&str>) -> Result<String, LanError> {
    let shown = format!("{cmd:?}").replace('"', "");
    cmd.stdin(if stdin.is_some() { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => LanError::Missing(cmd.get_program().to_string_lossy().into()),
        _ => LanError::Command {
            command: shown.clone(),
            why: e.to_string(),
        },
    })?;
    if let (Some(text), Some(mut pipe)) = (stdin, child.stdin.take()) {
        let _ = pipe.write_all(text.as_bytes());
    }
    let out = child.wait_with_output().map_err(|e| LanError::Command {
        command: shown.clone(),
        why: e.to_string(),
    })?;
    if !out.status.success() {
        let why = String::from_utf8_lossy(&out.stderr);
        return Err(LanError::Command {
            command: shown,
            why: why.lines().next().unwrap_or("no reason given").to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn ip_batch(netns: Option<&str>, lines: &[String]) -> Result<(), LanError> {
    let mut c = Command::new("ip");
    if let Some(ns) = netns {
        c.args(["-n", ns]);
    }
    c.args(["-batch", "-"]);
    run(c, Some(&(lines.join("\n") + "\n"))).map(|_| ())
}

fn in_netns(netns: &str, program: &str, args: &[&str], stdin: Option<&str>) -> Result<String, LanError> {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", netns, program]).args(args);
    run(c, stdin)
}

/// Removes the LANs whose maker is no longer running; returns how many.
pub fn sweep() -> usize {
    let Ok(dir) = std::fs::read_dir(NETNS_DIR) else {
        return 0;
    };
    let mut stale = Vec::new();
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix("asn-")
            .and_then(|r| r.split('-').next())
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        let alive = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None).is_ok();
        if !alive {
            stale.push(name);
        }
    }
    let tags: std::collections::BTreeSet<String> = stale
        .iter()
        .filter_map(|n| n.rsplit_once('-').map(|(t, _)| t.to_string()))
        .collect();
    let removed = stale.len();
    if removed > 0 {
        let lines: Vec<String> = stale.iter().map(|n| format!("netns delete {n}")).collect();
        let _ = ip_batch(None, &lines);
        tracing::info!("removed {} network namespace(s) of {} dead run(s)", removed, tags.len());
    }
    removed
}

impl Lan {
    /// Makes the LAN's namespaces, named after this process and `run` (letters, digits).
    pub fn create(run: &str, spec: &LanSpec) -> Result<Self, LanError> {
        let radio_n = spec.hosts.iter().filter(|h| h.radio).count();
        let wired_n = spec.hosts.len() - radio_n;
        if radio_n.max(wired_n) > MAX_HOSTS {
            return Err(LanError::TooMany(radio_n.max(wired_n)));
        }
        let (mut r, mut w) = (0, 0);
        let addresses: Vec<Ipv4Addr> = spec
            .hosts
            .iter()
            .map(|h| {
                let k = if h.radio { &mut r } else { &mut w };
                *k += 1;
                host_address(*k - 1, h.radio)
            })
            .collect();
        let lan = Self {
            tag: format!("asn-{}-{run}", std::process::id()),
            hosts: spec.hosts.clone(),
            addresses,
        };
        // Dropped on any failure below: what was made is removed.
        let mut lines = vec![format!("netns add {}", lan.bridge())];
        lines.extend((0..lan.hosts.len()).map(|k| format!("netns add {}", lan.netns(k))));
        ip_batch(None, &lines)?;
        let mut lines = vec!["link add br0 type bridge".to_string(), "link set br0 up".into()];
        for k in 0..lan.hosts.len() {
            lines.push(format!("link add h{k} type veth peer name eth0 netns {}", lan.netns(k)));
            lines.push(format!("link set h{k} master br0"));
            lines.push(format!("link set h{k} up"));
        }
        ip_batch(Some(&lan.bridge()), &lines)?;
        for k in 0..lan.hosts.len() {
            let ns = lan.netns(k);
            ip_batch(
                Some(&ns),
                &[
                    "link set lo up".into(),
                    format!("addr add {}/16 dev eth0", lan.addresses[k]),
                    "link set eth0 up".into(),
                ],
            )?;
            if lan.hosts[k].radio {
                in_netns(&ns, "nft", &["-f", "-"], Some(&lan.loss_rules(k, &spec.radio)))?;
                if spec.radio.rate_kbps > 0.0 {
                    in_netns(&ns, "tc", &["-batch", "-"], Some(&shaping(spec.radio.rate_kbps)))?;
                }
            }
        }
        Ok(lan)
    }

    fn bridge(&self) -> String {
        format!("{}-lan", self.tag)
    }

    /// The named network namespace of host `k` (`ip netns exec NAME …` enters it).
    pub fn netns(&self, k: usize) -> String {
        format!("{}-h{k}", self.tag)
    }

    /// The file that holds host `k`'s namespace (setns(2) enters it).
    pub fn netns_path(&self, k: usize) -> PathBuf {
        PathBuf::from(NETNS_DIR).join(self.netns(k))
    }

    /// Host `k`'s address on the LAN.
    pub fn address(&self, k: usize) -> Ipv4Addr {
        self.addresses[k]
    }

    /// Host `k`'s input chain: what comes from another radio host is counted, then lost at the
    /// pair's rate or the radio's.
    fn loss_rules(&self, k: usize, radio: &KernelRadio) -> String {
        let odds = |p: f64| (p.clamp(0.0, 1.0) * 1e6).round() as u64;
        let mut rules = vec![
            "iif lo accept".to_string(),
            format!("ip saddr {RADIO_PREFIX} counter name radio_in"),
        ];
        for &((a, b), p) in &radio.pair_loss {
            let peer = if a == k {
                b
            } else if b == k {
                a
            } else {
                continue;
            };
            let Some(from) = self.addresses.get(peer) else {
                continue;
            };
            rules.push(format!(
                "ip saddr {from} numgen random mod 1000000 < {} counter name radio_dropped drop",
                odds(p)
            ));
            rules.push(format!("ip saddr {from} accept"));
        }
        if radio.loss > 0.0 {
            rules.push(format!(
                "ip saddr {RADIO_PREFIX} numgen random mod 1000000 < {} counter name radio_dropped drop",
                odds(radio.loss)
            ));
        }
        format!(
            "table inet asn {{\n counter radio_in {{ }}\n counter radio_dropped {{ }}\n chain input {{\n  type filter hook input priority 0; policy accept;\n  {}\n }}\n}}\n",
            rules.join("\n  ")
        )
    }

    /// What the kernel counted on the radio, summed over the radio hosts.
    pub fn counters(&self) -> Result<RadioCounters, LanError> {
        let mut c = RadioCounters::default();
        for k in (0..self.hosts.len()).filter(|&k| self.hosts[k].radio) {
            let ns = self.netns(k);
            let json = in_netns(&ns, "nft", &["-j", "list", "counters", "table", "inet", "asn"], None)?;
            let v: serde_json::Value = serde_json::from_str(&json).map_err(|e| LanError::Command {
                command: format!("nft -j list counters in {ns}"),
                why: e.to_string(),
            })?;
            for item in v["nftables"].as_array().into_iter().flatten() {
                let counter = &item["counter"];
                let (p, b) = (
                    counter["packets"].as_u64().unwrap_or(0),
                    counter["bytes"].as_u64().unwrap_or(0),
                );
                match counter["name"].as_str() {
                    Some("radio_in") => {
                        c.packets += p;
                        c.bytes += b;
                    }
                    Some("radio_dropped") => c.dropped_packets += p,
                    _ => {}
                }
            }
            let snmp = in_netns(&ns, "cat", &["/proc/net/snmp"], None)?;
            c.tcp_resent_segments += tcp_field(&snmp, "RetransSegs").unwrap_or(0);
        }
        Ok(c)
    }
}

/// A field of the `Tcp:` lines of /proc/net/snmp (a line of names, then one of values).
fn tcp_field(snmp: &str, field: &str) -> Option<u64> {
    let mut tcp = snmp.lines().filter(|l| l.starts_with("Tcp:"));
    let (names, values) = (tcp.next()?, tcp.next()?);
    let at = names.split_whitespace().position(|n| n == field)?;
    values.split_whitespace().nth(at)?.parse().ok()
}

/// tc commands for eth0: what goes to the radio hosts through one token bucket at `kbps`, the
/// rest (to the wired hosts) unlimited.
fn shaping(kbps: f64) -> String {
    let rate = kbps.round().max(1.0) as u64;
    [
        "qdisc add dev eth0 root handle 1: htb default 2 r2q 1".to_string(),
        format!("class add dev eth0 parent 1: classid 1:1 htb rate {rate}kbit ceil {rate}kbit"),
        "class add dev eth0 parent 1: classid 1:2 htb rate 10gbit".into(),
        format!("filter add dev eth0 parent 1: protocol ip prio 1 u32 match ip dst {RADIO_PREFIX} flowid 1:1"),
    ]
    .join("\n")
        + "\n"
}

impl Drop for Lan {
    fn drop(&mut self) {
        let mut lines = vec![format!("netns delete {}", self.bridge())];
        lines.extend((0..self.hosts.len()).map(|k| format!("netns delete {}", self.netns(k))));
        if let Err(e) = ip_batch(None, &lines) {
            tracing::warn!("the run's network namespaces were not all removed ({e}); the next run removes them");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_keep_the_radio_in_its_own_half() {
        assert_eq!(host_address(0, false), Ipv4Addr::new(10, 213, 0, 1));
        assert_eq!(host_address(0, true), Ipv4Addr::new(10, 213, 128, 1));
        assert_eq!(host_address(300, true), Ipv4Addr::new(10, 213, 129, 45));
        assert!(in_lan_range(host_address(MAX_HOSTS - 1, true)));
        assert!(!in_lan_range(Ipv4Addr::new(10, 0, 0, 1)));
    }

    #[test]
    fn only_routes_inside_the_lan_count_as_staying_on_it() {
        let head = "Iface\tDestination\tGateway \tFlags\tRefCnt\tUse\tMetric\tMask\t\tMTU\tWindow\tIRTT\n";
        let lan = format!("{head}eth0\t0000D50A\t00000000\t0001\t0\t0\t0\t0000FFFF\t0\t0\t0\n");
        assert!(routes_inside_lan(&lan));
        assert!(routes_inside_lan(head), "no route at all reaches nothing");
        let default = format!("{lan}eth0\t00000000\t010200C0\t0003\t0\t0\t0\t00000000\t0\t0\t0\n");
        assert!(!routes_inside_lan(&default));
        let other = format!("{head}eth0\t000200C0\t00000000\t0001\t0\t0\t0\t00FFFFFF\t0\t0\t0\n");
        assert!(!routes_inside_lan(&other));
    }

    #[test]
    fn the_resent_segments_are_read_off_the_tcp_lines() {
        let snmp =
            "Ip: Forwarding DefaultTTL\nIp: 1 64\nTcp: RtoAlgorithm RtoMin RetransSegs InErrs\nTcp: 1 200 17 0\n";
        assert_eq!(tcp_field(snmp, "RetransSegs"), Some(17));
        assert_eq!(tcp_field(snmp, "Nope"), None);
    }
}
