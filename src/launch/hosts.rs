//! The launcher's side of hosts: which emulated host each child runs in, and the Zenoh endpoints
//! each child listens on and connects to. Per-robot hosts stay on loopback: host h listens on its
//! own 127.x address (host 0 on 127.0.0.1). Hosts with network stacks of their own (`netns`) listen
//! on their LAN address, which only the LAN's namespaces can reach.

use std::collections::HashMap;
use std::ffi::OsString;
use std::net::{Ipv4Addr, TcpListener};

use asn_runtime::Domain;
use asn_runtime::host::EmulatedHost;
use asn_runtime::netns::{KernelRadio, Lan, LanHost, LanSpec};
use asn_wire::hosts::{self, MONITOR, SIM};
use asn_world::scenario::{Hosts, Resolved};

use crate::{Failure, UserError};

/// The address host `h` listens on: on its LAN with `netns` (host 0, the simulator's, off the
/// radio; robot i's, host i + 1, on it), else on loopback.
pub fn address(hosts: Hosts, h: usize) -> Ipv4Addr {
    if hosts == Hosts::Netns {
        return asn_runtime::netns::host_address(h.saturating_sub(1), h != 0);
    }
    loopback_address(h)
}

/// The loopback address of host `h`, as per-robot hosts use.
pub fn loopback_address(h: usize) -> Ipv4Addr {
    if h == 0 {
        return Ipv4Addr::LOCALHOST;
    }
    let h = h as u32;
    Ipv4Addr::new(127, 1, (h >> 8) as u8, (h & 0xff) as u8)
}

/// A child's Zenoh endpoints, as command-line arguments.
#[derive(Debug, Default, Clone)]
pub struct Endpoints {
    pub listen: Option<String>,
    pub connect: Vec<String>,
}

impl Endpoints {
    pub fn to_args(&self) -> Vec<OsString> {
        let mut v = Vec::new();
        if let Some(l) = &self.listen {
            v.extend(["--listen".into(), l.into()]);
        }
        for c in &self.connect {
            v.extend(["--connect".into(), c.into()]);
        }
        v
    }
}

/// Endpoints for every participant that talks over Zenoh: each listens on a free port of its
/// host's address, and connects to those before it (simulator, monitor, robots in order), so that
/// every pair that talks has one connection.
pub fn endpoints(r: &Resolved, monitor: bool, tls: bool) -> Result<HashMap<String, Endpoints>, Failure> {
    let protocol = match (tls, r.s.network.zenoh_protocol) {
        (true, _) => "tls",
        (false, asn_world::network::ZenohProtocol::Udp) => "udp",
        (false, asn_world::network::ZenohProtocol::Tcp) => "tcp",
    };
    let mut order = vec![SIM.to_string()];
    if monitor {
        order.push(MONITOR.to_string());
    }
    order.extend(r.s.robots.iter().map(|x| x.name.clone()));
    let mut plan: HashMap<String, Endpoints> = HashMap::new();
    // Held until every port is chosen, so that no two are the same.
    let mut held = Vec::new();
    let robots: Vec<String> = r.s.robots.iter().map(|x| x.name.clone()).collect();
    for (k, name) in order.iter().enumerate() {
        if hosts::remote_peers(r, name, monitor).is_empty() {
            continue;
        }
        let listen = if let Some(e) = r.s.computers.endpoint(name, &robots) {
            // A computer's own address and the port the table gives it.
            format!("{protocol}/{e}")
        } else {
            let ip = address(r.s.network.hosts, hosts::host_of(r, name));
            format!("{protocol}/{ip}:{}", free_port(r, k, ip, name, &mut held)?)
        };
        plan.insert(
            name.clone(),
            Endpoints {
                listen: Some(listen),
                connect: Vec::new(),
            },
        );
    }
    for (k, name) in order.iter().enumerate() {
        let peers = hosts::remote_peers(r, name, monitor);
        let connect: Vec<String> = order[..k]
            .iter()
            .filter(|p| peers.contains(p))
            .filter_map(|p| plan.get(p).and_then(|e| e.listen.clone()))
            .collect();
        if let Some(e) = plan.get_mut(name) {
            e.connect = connect;
        }
    }
    Ok(plan)
}

/// The port `name` (the `k`-th participant) listens on at `ip`: on a LAN its own to take, on
/// loopback a free one, held until every port is chosen so that no two are the same.
fn free_port(r: &Resolved, k: usize, ip: Ipv4Addr, name: &str, held: &mut Vec<TcpListener>) -> Result<u16, Failure> {
    if r.s.network.hosts == Hosts::Netns {
        return Ok(LAN_PORT + k as u16);
    }
    let l = TcpListener::bind((ip, 0))
        .map_err(|e| crate::fail(format!("cannot find a free port on {ip} for {name}: {e}")))?;
    let port = l.local_addr().map_err(crate::fail)?.port();
    held.push(l);
    Ok(port)
}

/// Zenoh's own port: the first participant's on a LAN, the next one's one above, and so on.
const LAN_PORT: u16 = 7447;

/// The emulated host a participant runs in, if it is not the launcher's: with `netns` the
/// simulator's host too has a network of its own (sharing the launcher's memory).
pub fn emulated(r: &Resolved, participant: &str, domain: &Domain, lan: Option<&Lan>) -> Option<EmulatedHost> {
    // On computers of their own (`asn robot`) the host is real: what runs here shares it.
    if !r.s.computers.is_empty() {
        return None;
    }
    let h = hosts::host_of(r, participant);
    let network = lan.map(|l| l.netns_path(h));
    if h == 0 {
        return network.map(|network| EmulatedHost {
            name: "host 0".into(),
            private: Vec::new(),
            network: Some(network),
        });
    }
    Some(EmulatedHost {
        name: format!("host {h}"),
        private: vec!["/dev/shm".into(), domain.root().to_path_buf()],
        network,
    })
}

/// The LAN of a `netns` run: the simulator's host off the radio, one host per robot on it, the
/// scenario's radio applied by the kernel.
pub fn lan_spec(r: &Resolved) -> LanSpec {
    let net = &r.s.network;
    let mut hosts = vec![LanHost { radio: false }];
    hosts.extend(r.s.robots.iter().map(|_| LanHost { radio: true }));
    let mut pair_loss = Vec::new();
    for rl in &net.radio_links {
        let [a, b] = &rl.between;
        if let (Some(ia), Some(ib)) = (r.net.robot_index(a), r.net.robot_index(b)) {
            pair_loss.push(((ia + 1, ib + 1), rl.loss));
        }
    }
    LanSpec {
        hosts,
        radio: KernelRadio {
            loss: net.radio.loss,
            pair_loss,
            rate_kbps: net.radio.bandwidth_kbps,
        },
    }
}

/// Emulated hosts need mount namespaces, and with `netns` network namespaces and the tools that
/// make them: refused up front, in one line, without them.
pub fn check(s: &asn_world::scenario::Scenario) -> Result<(), UserError> {
    let flag = match s.network.hosts {
        Hosts::Single => return Ok(()),
        Hosts::PerRobot => "per-robot",
        Hosts::Netns => "netns",
    };
    if let (Hosts::Netns, Some(addr)) = (s.network.hosts, &s.output.live) {
        return Err(UserError(format!(
            "--live ({addr}) with --hosts netns: the live view would listen inside the simulator's network namespace, which this machine cannot reach; leave one of them out"
        )));
    }
    asn_runtime::host::check_privilege().map_err(|e| UserError(format!("--hosts {flag} (network.hosts): {e}")))?;
    if s.network.hosts == Hosts::Netns {
        asn_runtime::netns::check_tools(s.network.radio.bandwidth_kbps > 0.0)
            .map_err(|e| UserError(format!("--hosts netns (network.hosts): {e}")))?;
    }
    Ok(())
}
