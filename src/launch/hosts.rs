//! The launcher's side of hosts: which emulated host each child runs in, and the Zenoh endpoints
//! each child listens on and connects to. All of it stays on loopback: host h listens on its own
//! 127.x address (host 0 on 127.0.0.1).

use std::collections::HashMap;
use std::ffi::OsString;
use std::net::{Ipv4Addr, TcpListener};

use asn_runtime::Domain;
use asn_runtime::host::EmulatedHost;
use asn_wire::hosts::{self, MONITOR, SIM};
use asn_world::scenario::{Hosts, Resolved};

use crate::{Failure, UserError};

/// The loopback address of host `h`.
pub fn address(h: usize) -> Ipv4Addr {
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
    let protocol = if tls { "tls" } else { "tcp" };
    let mut order = vec![SIM.to_string()];
    if monitor {
        order.push(MONITOR.to_string());
    }
    order.extend(r.s.robots.iter().map(|x| x.name.clone()));
    let mut plan: HashMap<String, Endpoints> = HashMap::new();
    // Held until every port is chosen, so that no two are the same.
    let mut held = Vec::new();
    for name in &order {
        if hosts::remote_peers(r, name, monitor).is_empty() {
            continue;
        }
        let ip = address(hosts::host_of(r, name));
        let l = TcpListener::bind((ip, 0))
            .map_err(|e| crate::fail(format!("cannot find a free port on {ip} for {name}: {e}")))?;
        let port = l.local_addr().map_err(crate::fail)?.port();
        held.push(l);
        plan.insert(
            name.clone(),
            Endpoints {
                listen: Some(format!("{protocol}/{ip}:{port}")),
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

/// The emulated host a participant runs in, if it is not the launcher's.
pub fn emulated(r: &Resolved, participant: &str, domain: &Domain) -> Option<EmulatedHost> {
    let h = hosts::host_of(r, participant);
    (h != 0).then(|| EmulatedHost {
        name: format!("host {h}"),
        private: vec!["/dev/shm".into(), domain.root().to_path_buf()],
    })
}

/// `--hosts per-robot` needs mount namespaces: refused up front, in one line, without them.
pub fn check(s: &asn_world::scenario::Scenario) -> Result<(), UserError> {
    if s.network.hosts == Hosts::PerRobot {
        asn_runtime::host::check_privilege()
            .map_err(|e| UserError(format!("--hosts per-robot (network.hosts): {e}")))?;
    }
    Ok(())
}
