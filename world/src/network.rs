//! The robots' communication tree: the topology a scenario names, and the network resolved once from
//! it (hub, edges, each robot's neighbours, each link's outages) for every process of a run to use.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::limits::{Invalid, invalid};

/// How the tree is built over the robots, hub first.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Topology {
    /// Every robot linked to the hub.
    #[default]
    Star,
    /// Hub, then the others in file order.
    Chain,
    /// A balanced tree of this branching factor (`tree:3`).
    Tree(usize),
    /// The links listed in `network.edges`.
    Edges,
}

/// A topology word that names none.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    #[error("`{0}` needs a branching factor from 1 to 10000, as in tree:3")]
    Branching(String),
    #[error("`{0}` is not one of star, chain, tree:K, edges")]
    Unknown(String),
}

impl TryFrom<String> for Topology {
    type Error = TopologyError;

    fn try_from(s: String) -> Result<Self, TopologyError> {
        match s.as_str() {
            "star" => Ok(Topology::Star),
            "chain" => Ok(Topology::Chain),
            "edges" => Ok(Topology::Edges),
            t => match t.strip_prefix("tree:").map(str::parse::<usize>) {
                Some(Ok(k)) if (1..=10_000).contains(&k) => Ok(Topology::Tree(k)),
                Some(_) => Err(TopologyError::Branching(t.into())),
                None => Err(TopologyError::Unknown(t.into())),
            },
        }
    }
}

impl From<Topology> for String {
    fn from(t: Topology) -> String {
        match t {
            Topology::Star => "star".into(),
            Topology::Chain => "chain".into(),
            Topology::Tree(k) => format!("tree:{k}"),
            Topology::Edges => "edges".into(),
        }
    }
}

impl std::str::FromStr for Topology {
    type Err = TopologyError;

    fn from_str(s: &str) -> Result<Self, TopologyError> {
        Topology::try_from(s.to_string())
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    #[serde(default)]
    pub topology: Topology,
    /// Centre of a star, root of a tree, first of a chain; the robot whose estimate the pictures show.
    #[serde(default)]
    pub hub: Option<String>,
    #[serde(default)]
    pub edges: Vec<[String; 2]>,
    /// Radio outages: tree links that carry nothing for a while.
    #[serde(default)]
    pub outages: Vec<Outage>,
    /// What carries the robot-to-robot links: shared memory on one host, or Zenoh.
    #[serde(default)]
    pub transport: LinkTransport,
    /// Where the processes run: one host, or each robot on its own (emulated) host.
    #[serde(default)]
    pub hosts: Hosts,
    /// The radio of every robot-to-robot link: losses, latency, bandwidth.
    #[serde(default)]
    pub radio: RadioConfig,
    /// Per-link radios, in place of `radio` for the links they name.
    #[serde(default)]
    pub radio_links: Vec<RadioLinkConfig>,
    /// How grids travel on the links; default: raw on shared memory, quantised over Zenoh.
    #[serde(default)]
    pub radio_encoding: Option<Encoding>,
    /// How the ends of a channel agree on their common estimate.
    #[serde(default)]
    pub channel_rule: ChannelRule,
    /// The team's keys (`asn keys`), relative to the scenario file: every Zenoh link mutual TLS
    /// with access control (as `--tls`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<std::path::PathBuf>,
    /// What Zenoh's links run on: TCP (reliable, and TLS with `tls`), or UDP (best effort,
    /// plaintext: for emulated hosts and loopback).
    #[serde(default)]
    pub zenoh_protocol: ZenohProtocol,
}

/// What a Zenoh link runs on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohProtocol {
    #[default]
    Tcp,
    /// Best effort: a lost datagram loses its message. No TLS.
    Udp,
}

impl NetworkConfig {
    /// How grids travel on the links: as asked, else quantised where a link leaves the host's
    /// shared memory, raw where it does not.
    pub fn link_encoding(&self) -> Encoding {
        self.radio_encoding.unwrap_or(if self.links_remote() {
            Encoding::Quantised
        } else {
            Encoding::Raw
        })
    }

    /// Whether the robot-to-robot links go over Zenoh.
    pub fn links_remote(&self) -> bool {
        self.transport == LinkTransport::Zenoh || self.hosts.separate()
    }

    /// On real network stacks the kernel applies the radio from start to end, and one token bucket
    /// per robot limits all it sends to the others: no time windows, one bandwidth for all links.
    /// UDP has no TLS: the two are not asked for together.
    pub fn check_protocol(&self) -> Result<(), Invalid> {
        if self.zenoh_protocol == ZenohProtocol::Udp && self.tls.is_some() {
            return Err(invalid(
                "network.zenoh_protocol",
                "\"udp\" carries no TLS; with `tls` the links are \"tcp\"",
            ));
        }
        Ok(())
    }

    pub fn check_kernel_radio(&self) -> Result<(), Invalid> {
        let all = std::iter::once(("network.radio".to_string(), self.radio)).chain(
            self.radio_links
                .iter()
                .enumerate()
                .map(|(k, rl)| (format!("network.radio_links[{k}]"), rl.radio())),
        );
        for (field, r) in all {
            if r.from_s > 0.0 || r.until_s < forever() {
                return Err(invalid(
                    format!("{field}.from_s"),
                    "with hosts = \"netns\" the kernel applies the radio for the whole run; time windows need hosts \"single\" or \"per-robot\"",
                ));
            }
            if r.bandwidth_kbps != self.radio.bandwidth_kbps {
                return Err(invalid(
                    format!("{field}.bandwidth_kbps"),
                    format!(
                        "with hosts = \"netns\" every robot sends at network.radio's {} kbps (one token bucket each); per-link bandwidths need hosts \"single\" or \"per-robot\"",
                        self.radio.bandwidth_kbps
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The radio a robot's sender applies on the link to a peer: all of `radio` on one machine's
    /// network; on real network stacks (`hosts = "netns"`) the kernel loses and limits instead, and
    /// only the latency stays at the sender.
    pub fn sender_radio(&self, radio: RadioConfig) -> RadioConfig {
        if self.hosts == Hosts::Netns {
            RadioConfig {
                loss: 0.0,
                bandwidth_kbps: 0.0,
                ..radio
            }
        } else {
            radio
        }
    }
}

/// What carries the robot-to-robot links.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkTransport {
    /// iceoryx2 shared memory (every robot on this host).
    #[default]
    Iceoryx2,
    /// Zenoh over TCP: the links a team on separate computers would use.
    Zenoh,
}

/// Where the processes of a run are placed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Hosts {
    /// All on this host.
    #[default]
    Single,
    /// The simulator and the monitor on one host, each robot on its own: on one machine, each host
    /// is emulated by private mount namespaces (its own /dev/shm and iceoryx2 folder).
    #[serde(alias = "per_robot")]
    PerRobot,
    /// As `PerRobot`, and each host also has a network namespace of its own, joined to the others
    /// by a Linux bridge: links cross real network stacks, whose kernel applies the radio's loss
    /// (nftables) and bandwidth (a token bucket).
    Netns,
}

impl Hosts {
    /// Whether each robot runs on a host of its own.
    pub fn separate(self) -> bool {
        matches!(self, Hosts::PerRobot | Hosts::Netns)
    }
}

/// How a grid travels on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// f32 cells as they are.
    Raw,
    /// Log-quantised to 8 bits and LZ4-compressed (about a tenth of the size).
    Quantised,
}

/// How the two ends of a channel agree on the information they share.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChannelRule {
    /// Numbered messages, one at a time; what was sent is common once the peer answered.
    #[default]
    Acknowledged,
    /// The paper's: turns by cycle parity; what was sent is common at once, lost or not.
    #[serde(alias = "commit_on_send")]
    CommitOnSend,
}

/// A radio's behaviour, applied at the sender of every message (seeded, so lockstep runs repeat).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioConfig {
    /// Share of messages lost, in [0, 1).
    #[serde(default)]
    pub loss: f64,
    /// Delay of every message, in simulated milliseconds.
    #[serde(default)]
    pub latency_ms: f64,
    /// Throughput; 0 for unlimited. A message occupies the link for its bytes' time, and one sent on
    /// a busy link is refused.
    #[serde(default)]
    pub bandwidth_kbps: f64,
    /// When this radio applies (the link is perfect outside): from `from_s`, until `until_s`.
    #[serde(default)]
    pub from_s: f64,
    #[serde(default = "forever")]
    pub until_s: f64,
}

fn forever() -> f64 {
    crate::limits::MAX_DURATION_S
}

impl Default for RadioConfig {
    fn default() -> Self {
        Self {
            loss: 0.0,
            latency_ms: 0.0,
            bandwidth_kbps: 0.0,
            from_s: 0.0,
            until_s: forever(),
        }
    }
}

impl RadioConfig {
    /// Each number against its range; `field` names the table for the error.
    pub fn range_check(&self, field: &str) -> Result<(), Invalid> {
        use crate::limits::*;
        let r = Ranges;
        r.range(&format!("{field}.loss"), self.loss, Closed(0.0), Open(1.0))?;
        r.range(
            &format!("{field}.latency_ms"),
            self.latency_ms,
            Closed(0.0),
            Closed(60_000.0),
        )?;
        r.range(
            &format!("{field}.bandwidth_kbps"),
            self.bandwidth_kbps,
            Closed(0.0),
            Closed(1e7),
        )?;
        if self.bandwidth_kbps > 0.0 && self.bandwidth_kbps < 1.0 {
            return Err(invalid(
                format!("{field}.bandwidth_kbps"),
                "is 0 for unlimited, or at least 1 kbps",
            ));
        }
        r.range(
            &format!("{field}.from_s"),
            self.from_s,
            Closed(0.0),
            Closed(MAX_DURATION_S),
        )?;
        r.range(
            &format!("{field}.until_s"),
            self.until_s,
            Closed(self.from_s),
            Closed(MAX_DURATION_S),
        )?;
        Ok(())
    }

    /// Whether this radio changes anything at all.
    pub fn is_perfect(&self) -> bool {
        self.loss == 0.0 && self.latency_ms == 0.0 && self.bandwidth_kbps == 0.0
    }
}

/// A radio for one link (the fields of `RadioConfig`, and the link).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
// The fields repeat `RadioConfig`'s: serde's `flatten` would drop `deny_unknown_fields`.
pub struct RadioLinkConfig {
    pub between: [String; 2],
    #[serde(default)]
    pub loss: f64,
    #[serde(default)]
    pub latency_ms: f64,
    #[serde(default)]
    pub bandwidth_kbps: f64,
    #[serde(default)]
    pub from_s: f64,
    #[serde(default = "forever")]
    pub until_s: f64,
}

impl RadioLinkConfig {
    pub fn radio(&self) -> RadioConfig {
        RadioConfig {
            loss: self.loss,
            latency_ms: self.latency_ms,
            bandwidth_kbps: self.bandwidth_kbps,
            from_s: self.from_s,
            until_s: self.until_s,
        }
    }
}

/// A tree link that is down from `from_s` until `until_s`: the radio reports no link, so neither end
/// sends on it, and each keeps its channel estimate as it was until the link is back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outage {
    pub between: [String; 2],
    pub from_s: f64,
    pub until_s: f64,
}

/// The cycles [first, end) in which one tree link is down; worked out once, asked every cycle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkOutages(Vec<(u64, u64)>);

impl LinkOutages {
    pub fn down_at(&self, cycle: u64) -> bool {
        self.0.iter().any(|&(first, end)| (first..end).contains(&cycle))
    }
}

/// A network resolved from a scenario: checked once, asked by every process.
#[derive(Debug, Clone, Default)]
pub struct Network {
    pub hub: usize,
    /// The tree as index pairs.
    pub edges: Vec<(usize, usize)>,
    neighbours: Vec<Vec<usize>>,
    outages: HashMap<(usize, usize), LinkOutages>,
    radios: HashMap<(usize, usize), RadioConfig>,
    index: HashMap<String, usize>,
}

impl Network {
    /// Works out the tree of the team `robots` (their names, in the scenario's order; outages in
    /// cycles of `period_s`) and checks it: known robots, no loop, everyone connected; outages on
    /// tree links only.
    pub fn resolve(robots: &[String], net: &NetworkConfig, period_s: f64) -> Result<Self, Invalid> {
        let n = robots.len();
        let index: HashMap<String, usize> = robots.iter().enumerate().map(|(i, r)| (r.clone(), i)).collect();
        let name = |n: &String, field: &str| {
            index
                .get(n)
                .copied()
                .ok_or_else(|| invalid(field, format!("unknown robot `{n}`")))
        };
        let hub = match &net.hub {
            None => 0,
            Some(h) => name(h, "network.hub")?,
        };
        // Order with the hub first, the others in file order.
        let order: Vec<usize> = std::iter::once(hub).chain((0..n).filter(|&i| i != hub)).collect();
        let edges: Vec<(usize, usize)> = match net.topology {
            Topology::Star => order[1..].iter().map(|&i| (hub, i)).collect(),
            Topology::Chain => order.windows(2).map(|w| (w[0], w[1])).collect(),
            Topology::Tree(k) => (1..n).map(|j| (order[(j - 1) / k], order[j])).collect(),
            Topology::Edges => {
                let mut out = Vec::new();
                for (k, [a, b]) in net.edges.iter().enumerate() {
                    let field = format!("network.edges[{k}]");
                    out.push((name(a, &field)?, name(b, &field)?));
                }
                out
            }
        };
        crate::tree::check_tree(n, &edges).map_err(|e| invalid("network", e.to_string()))?;
        if edges.len() + 1 != n {
            return Err(invalid(
                "network",
                format!("{} edges do not connect {n} robots into one tree", edges.len()),
            ));
        }
        let mut neighbours = vec![Vec::new(); n];
        for &(a, b) in &edges {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        let key = |a: usize, b: usize| (a.min(b), a.max(b));
        let mut outages: HashMap<(usize, usize), LinkOutages> = HashMap::new();
        let cycle = |t: f64| (t / period_s - 1e-9).ceil().max(0.0) as u64;
        for (k, o) in net.outages.iter().enumerate() {
            let field = format!("network.outages[{k}].between");
            let [a, b] = &o.between;
            let (ia, ib) = (name(a, &field)?, name(b, &field)?);
            if !neighbours[ia].contains(&ib) {
                return Err(invalid(field, format!("`{a}` and `{b}` are not linked in the tree")));
            }
            outages
                .entry(key(ia, ib))
                .or_default()
                .0
                .push((cycle(o.from_s), cycle(o.until_s)));
        }
        let mut radios = HashMap::new();
        for (k, rl) in net.radio_links.iter().enumerate() {
            let field = format!("network.radio_links[{k}].between");
            let [a, b] = &rl.between;
            let (ia, ib) = (name(a, &field)?, name(b, &field)?);
            if !neighbours[ia].contains(&ib) {
                return Err(invalid(field, format!("`{a}` and `{b}` are not linked in the tree")));
            }
            radios.insert(key(ia, ib), rl.radio());
        }
        Ok(Self {
            hub,
            edges,
            neighbours,
            outages,
            radios,
            index,
        })
    }

    /// Robot `i`'s neighbours in the tree, in the order its links were made.
    pub fn neighbours(&self, i: usize) -> &[usize] {
        self.neighbours.get(i).map_or(&[], Vec::as_slice)
    }

    /// When the link between robots `a` and `b` is down.
    pub fn outages_between(&self, a: usize, b: usize) -> LinkOutages {
        self.outages.get(&(a.min(b), a.max(b))).cloned().unwrap_or_default()
    }

    /// The radio of the link between robots `a` and `b`: its own, else the scenario's.
    pub fn radio_between(&self, a: usize, b: usize, default: &RadioConfig) -> RadioConfig {
        self.radios.get(&(a.min(b), a.max(b))).copied().unwrap_or(*default)
    }

    pub fn robot_index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }
}
