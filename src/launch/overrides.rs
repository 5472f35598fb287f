//! Command-line overrides of a scenario: seed, duration, clock, map, number of robots.

use std::path::PathBuf;

use asn_world::OccupancyMap;
use asn_world::scenario::{PersonModel, PriorConfig, PriorKind, RobotConfig, Scenario, Topology};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::UserError;

#[derive(Debug, Default, Clone)]
pub struct Overrides {
    pub seed: Option<u64>,
    pub duration_s: Option<f64>,
    pub realtime: bool,
    pub record: bool,
    /// Serve the live view on this `host:port`.
    pub live: Option<String>,
    /// Simulated seconds per wall second of a lockstep run.
    pub pace: Option<f64>,
    pub map: Option<PathBuf>,
    pub robots: Option<usize>,
    /// Least distance between placed robots' centres (default 1 m; a stress test packs them tighter).
    pub spacing_m: Option<f64>,
    pub links: LinkOverrides,
    /// The person's model, in place of the scenario's (`--person`).
    pub person: Option<String>,
}

/// `--person`'s choices, as `[person] model` spells them.
pub const PERSON_MODELS: [&str; 3] = ["none", "random_walk", "wanderer"];

/// How the robots' links are carried, from the command line (`[network]` in the scenario).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct LinkOverrides {
    /// What carries the robot-to-robot links: iceoryx2 (shared memory, one host) or zenoh.
    #[arg(long, value_parser = ["iceoryx2", "zenoh"])]
    pub transport: Option<String>,
    /// Where the processes run: single (one host), per-robot (each robot in its own emulated
    /// host: private mount namespaces, so only Zenoh joins them) or netns (as per-robot, each host
    /// also with a network stack of its own, the radio's loss and rate the kernel's). Both need root.
    #[arg(long, value_parser = ["single", "per-robot", "netns"])]
    pub hosts: Option<String>,
    /// How grids travel on the links: raw f32 cells, or quantised (8-bit log, LZ4).
    #[arg(long, value_parser = ["raw", "quantised"])]
    pub radio_encoding: Option<String>,
    /// How the ends of a channel agree on their common estimate: acknowledged, or the paper's
    /// commit-on-send (for comparison).
    #[arg(long, value_parser = ["acknowledged", "commit-on-send"])]
    pub channel_rule: Option<String>,
    /// What Zenoh's links run on: tcp (reliable; TLS with --tls) or udp (best effort, plaintext).
    #[arg(long, value_parser = ["tcp", "udp"])]
    pub zenoh_protocol: Option<String>,
    /// Share of robot-to-robot messages the radio loses, in [0, 1).
    #[arg(long)]
    pub radio_loss: Option<f64>,
    /// The tree of links: star, chain or tree:K (K children a node); with `--robots` above 5 a
    /// star becomes tree:2 unless this is given.
    #[arg(long, value_parser = topology)]
    pub topology: Option<Topology>,
}

/// `--topology`'s value, as `[network] topology` spells it.
fn topology(v: &str) -> Result<Topology, String> {
    match v.parse::<Topology>() {
        Ok(Topology::Edges) => Err("edges are listed in the scenario file ([network] edges), not here".into()),
        Ok(t) => Ok(t),
        Err(asn_world::network::TopologyError::Unknown(_)) => Err(format!("`{v}` is not one of star, chain, tree:K")),
        Err(e) => Err(e.to_string()),
    }
}

/// The most robots `--robots` links in a star. A star's hub predicts one channel estimate per
/// teammate every cycle, so above this a binary tree (tree:2) keeps every node at three links.
pub const MAX_STAR_ROBOTS: usize = 5;

/// The tree of a team of `n` robots when none is asked for (`asn run --robots`, `asn stress`): a
/// star up to `MAX_STAR_ROBOTS`, a binary tree above.
pub fn default_topology(n: usize) -> Topology {
    if n > MAX_STAR_ROBOTS {
        Topology::Tree(2)
    } else {
        Topology::Star
    }
}

impl LinkOverrides {
    pub fn apply(&self, n: &mut asn_world::scenario::NetworkConfig) {
        use asn_world::scenario::{ChannelRule, Encoding, Hosts, LinkTransport};
        match self.transport.as_deref() {
            Some("zenoh") => n.transport = LinkTransport::Zenoh,
            Some(_) => n.transport = LinkTransport::Iceoryx2,
            None => {}
        }
        match self.hosts.as_deref() {
            Some("per-robot") => n.hosts = Hosts::PerRobot,
            Some("netns") => n.hosts = Hosts::Netns,
            Some(_) => n.hosts = Hosts::Single,
            None => {}
        }
        match self.radio_encoding.as_deref() {
            Some("raw") => n.radio_encoding = Some(Encoding::Raw),
            Some(_) => n.radio_encoding = Some(Encoding::Quantised),
            None => {}
        }
        match self.zenoh_protocol.as_deref() {
            Some("udp") => n.zenoh_protocol = asn_world::network::ZenohProtocol::Udp,
            Some(_) => n.zenoh_protocol = asn_world::network::ZenohProtocol::Tcp,
            None => {}
        }
        match self.channel_rule.as_deref() {
            Some("commit-on-send") => n.channel_rule = ChannelRule::CommitOnSend,
            Some(_) => n.channel_rule = ChannelRule::Acknowledged,
            None => {}
        }
        if let Some(loss) = self.radio_loss {
            n.radio.loss = loss;
        }
        if let Some(t) = self.topology {
            n.topology = t;
        }
    }
}

const NAMES: [&str; 3] = ["hornet", "mozzy", "dragonfly"];

pub fn apply(s: &mut Scenario, o: &Overrides) -> Result<(), UserError> {
    // A real robot stands where it stands, on its own map: neither is drawn again.
    if let Some(r) = s.robots.iter().find(|r| r.driver.is_some())
        && (o.robots.is_some() || o.map.is_some())
    {
        let flag = if o.robots.is_some() { "--robots" } else { "--map" };
        return Err(UserError(format!(
            "{flag}: robot `{}` is real (it has a driver); place robots and choose the map in the scenario file",
            r.name
        )));
    }
    o.links.apply(&mut s.network);
    if let Some(seed) = o.seed {
        s.seed = seed;
    }
    if let Some(d) = o.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(UserError(format!(
                "--duration must be a positive number of seconds, got {d}"
            )));
        }
        s.duration_s = d;
    }
    if o.realtime {
        s.clock = asn_world::scenario::ClockMode::Realtime;
    }
    if o.record {
        s.output.record = true;
    }
    if let Some(addr) = &o.live {
        s.output.live = Some(addr.clone());
    }
    if let Some(pace) = o.pace {
        s.pace = Some(pace);
    }
    match o.person.as_deref() {
        Some("random_walk") => s.person.model = PersonModel::RandomWalk,
        Some("wanderer") => s.person.model = PersonModel::Wanderer,
        Some(_) => s.person.model = PersonModel::None,
        None => {}
    }
    if let Some(map) = &o.map {
        s.map = map.clone();
        // A person's start belongs to the scenario's map: on another, it is drawn from the prior.
        s.person.start = None;
        // The scenario's prior was drawn for its own map.
        s.prior = PriorConfig {
            kind: PriorKind::Uniform,
            components: Vec::new(),
            image: None,
        };
    }
    if o.map.is_none() && o.robots.is_none() {
        return s.validate().map_err(crate::input);
    }
    let n = o.robots.unwrap_or(s.robots.len());
    check_robot_count(n)?;
    if let Some(sp) = o.spacing_m
        && !(sp.is_finite() && (0.1..=100.0).contains(&sp))
    {
        return Err(UserError(format!("--spacing must be in [0.1, 100] m, got {sp}")));
    }
    let map = OccupancyMap::load(&s.map).map_err(crate::input)?;
    let names = robot_names(s, n);
    let mut placed = place_robots(&map, &names, s.platform.radius_m, o.spacing_m.unwrap_or(1.0), s.seed)?;
    // New starts, the same robots: one of the scenario keeps its own speed, turn rate and sensor.
    for r in &mut placed {
        if let Some(old) = s.robots.iter().find(|o| o.name == r.name) {
            (r.speed_m_s, r.max_rate_deg_s, r.detection) = (old.speed_m_s, old.max_rate_deg_s, old.detection);
        }
    }
    s.robots = placed;
    s.network.hub = Some(names[0].clone());
    // Outages name the scenario's robots, which these replace.
    s.network.outages.clear();
    // Faults follow the robots that keep their names (the first ones), and go with the others.
    s.faults.retain(|f| names.contains(&f.robot));
    if s.network.topology == Topology::Edges {
        s.network.topology = Topology::Star;
        s.network.edges.clear();
    }
    if s.network.topology == Topology::Star && o.links.topology.is_none() {
        s.network.topology = default_topology(n);
    }
    s.validate().map_err(crate::input)?;
    Ok(())
}

/// `--robots` within its range.
pub fn check_robot_count(n: usize) -> Result<(), UserError> {
    let max = asn_world::scenario::limits::MAX_ROBOTS;
    if !(1..=max).contains(&n) {
        return Err(UserError(format!("--robots must be in [1, {max}], got {n}")));
    }
    Ok(())
}

/// Robot i is named as in the scenario, else as the paper's robot i, else `robot<i>`; a name the
/// scenario already uses gets a suffix.
fn robot_names(s: &Scenario, n: usize) -> Vec<String> {
    let mut taken: std::collections::HashSet<String> = s.robots.iter().take(n).map(|r| r.name.clone()).collect();
    (0..n)
        .map(|i| match s.robots.get(i) {
            Some(r) => r.name.clone(),
            None => {
                let base = NAMES.get(i).map_or_else(|| format!("robot{i}"), |n| n.to_string());
                let name = std::iter::once(base.clone())
                    .chain((1..).map(|k| format!("{base}_{k}")))
                    .find(|c| !taken.contains(c))
                    .unwrap_or(base);
                taken.insert(name.clone());
                name
            }
        })
        .collect()
}

/// Free start poses drawn from the seed: each robot fits with a margin and keeps 1 m from the others.
fn place_robots(
    map: &OccupancyMap,
    names: &[String],
    radius_m: f64,
    spacing_m: f64,
    seed: u64,
) -> Result<Vec<RobotConfig>, UserError> {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x005e_ed0f_5747);
    let mut out: Vec<RobotConfig> = Vec::new();
    // Robots placed so far, bucketed by cells of `spacing_m`: a new one is compared with its 3 x 3 cells.
    let mut buckets: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    let bucket = |x: f64, y: f64| ((x / spacing_m).floor() as i64, (y / spacing_m).floor() as i64);
    for name in names {
        let mut placed = false;
        for attempt in 0..200_000u32 {
            if attempt % 1024 == 0 && asn_runtime::signals::stop_requested() {
                return Err(UserError("interrupted while placing robots".into()));
            }
            let x = map.origin_m[0] + rng.random_range(0.0..map.width_m());
            let y = map.origin_m[1] + rng.random_range(0.0..map.height_m());
            if !asn_sim::person::body_fits(map, x, y, radius_m + 0.3f64.min(spacing_m - 2.0 * radius_m).max(0.02)) {
                continue;
            }
            let (bx, by) = bucket(x, y);
            let crowded = (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    buckets.get(&(bx + dx, by + dy)).is_some_and(|v| {
                        v.iter()
                            .any(|&k| (out[k].start[0] - x).hypot(out[k].start[1] - y) < spacing_m)
                    })
                })
            });
            if crowded {
                continue;
            }
            buckets.entry((bx, by)).or_default().push(out.len());
            let heading = rng.random_range(-180.0..180.0);
            out.push(RobotConfig {
                name: name.clone(),
                start: [x, y, heading],
                speed_m_s: None,
                max_rate_deg_s: None,
                detection: None,
                driver: None,
            });
            placed = true;
            break;
        }
        if !placed {
            // Random placement jams at about half the density a lattice reaches; try the lattice.
            if let Some(lattice) = lattice_poses(map, names, radius_m, spacing_m, &mut rng) {
                return Ok(lattice);
            }
            return Err(UserError(format!(
                "{}: found no free start pose for robot `{name}` ({} robots may not fit)",
                map.source.display(),
                names.len()
            )));
        }
    }
    Ok(out)
}

/// Free points of a square lattice of `spacing_m` where a robot of `radius_m` fits.
fn lattice_points(map: &OccupancyMap, radius_m: f64, spacing_m: f64) -> Option<Vec<(f64, f64)>> {
    let margin = radius_m + 0.3f64.min(spacing_m - 2.0 * radius_m).max(0.02);
    let (nx, ny) = (
        (map.width_m() / spacing_m) as usize,
        (map.height_m() / spacing_m) as usize,
    );
    if nx.saturating_mul(ny) > 1 << 26 {
        return None;
    }
    Some(
        (0..nx * ny)
            .map(|i| {
                let x = map.origin_m[0] + (0.5 + (i % nx) as f64) * spacing_m;
                let y = map.origin_m[1] + (0.5 + (i / nx) as f64) * spacing_m;
                (x, y)
            })
            .filter(|&(x, y)| asn_sim::person::body_fits(map, x, y, margin))
            .collect(),
    )
}

/// The largest start spacing, from 1 m down to just over a body's width in 5 cm steps, at which
/// `n` robots fit: with room for twice as many where it can (random placement jams at about half
/// a lattice's density), else just enough for the lattice. None: they do not fit at all.
pub fn spacing_that_fits(map: &OccupancyMap, radius_m: f64, n: usize) -> Option<f64> {
    let least = 2.0 * radius_m + 0.02;
    // A body wider than 1 m starts from its own width.
    let widest = least.max(1.0);
    let steps = ((widest - least) / 0.05).floor() as usize;
    let candidates: Vec<f64> = (0..=steps).map(|k| widest - 0.05 * k as f64).chain([least]).collect();
    let room = |d: f64| lattice_points(map, radius_m, d).map_or(0, |p| p.len());
    let rooms: Vec<(f64, usize)> = candidates.iter().map(|&d| (d, room(d))).collect();
    rooms
        .iter()
        .find(|&&(_, r)| r >= 2 * n)
        .or_else(|| rooms.iter().find(|&&(_, r)| r >= n))
        .map(|&(d, _)| d)
}

/// Start poses on a square lattice of `spacing_m` over the free space, in a seeded random order;
/// None when even the lattice has too few free points.
fn lattice_poses(
    map: &OccupancyMap,
    names: &[String],
    radius_m: f64,
    spacing_m: f64,
    rng: &mut StdRng,
) -> Option<Vec<RobotConfig>> {
    use rand::seq::SliceRandom;
    let mut points = lattice_points(map, radius_m, spacing_m)?;
    if points.len() < names.len() {
        return None;
    }
    points.shuffle(rng);
    Some(
        names
            .iter()
            .zip(points)
            .map(|(name, (x, y))| RobotConfig {
                name: name.clone(),
                start: [x, y, rng.random_range(-180.0..180.0)],
                speed_m_s: None,
                max_rate_deg_s: None,
                detection: None,
                driver: None,
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_apart_and_clear(map: &OccupancyMap, placed: &[RobotConfig], radius: f64, spacing: f64) {
        for (i, a) in placed.iter().enumerate() {
            assert!(asn_sim::person::body_fits(map, a.start[0], a.start[1], radius));
            for b in &placed[i + 1..] {
                let d = (a.start[0] - b.start[0]).hypot(a.start[1] - b.start[1]);
                assert!(d >= spacing - 1e-9, "{} and {} are {d} m apart", a.name, b.name);
            }
        }
    }

    #[test]
    fn lattice_poses_are_apart_clear_and_seeded() {
        let map = asn_world::acfr::draw();
        let names: Vec<String> = (0..400).map(|i| format!("robot{i}")).collect();
        let (radius, spacing) = (0.25, 0.5);
        let lattice = |seed| lattice_poses(&map, &names, radius, spacing, &mut StdRng::seed_from_u64(seed));
        let placed = lattice(1).unwrap_or_default();
        assert_eq!(placed.len(), 400);
        assert_apart_and_clear(&map, &placed, radius, spacing);
        let again = lattice(1).unwrap_or_default();
        assert!(placed.iter().zip(&again).all(|(a, b)| a.start == b.start));
    }

    #[test]
    fn many_robots_are_placed_apart_and_clear() {
        let map = asn_world::acfr::draw();
        let names: Vec<String> = (0..300).map(|i| format!("robot{i}")).collect();
        let placed = place_robots(&map, &names, 0.25, 0.5, 1).unwrap_or_else(|e| panic!("{}", e.0));
        assert_eq!(placed.len(), 300);
        assert_apart_and_clear(&map, &placed, 0.25, 0.5);
    }

    #[test]
    fn robots_that_cannot_fit_even_on_the_lattice_are_refused() {
        let map = asn_world::acfr::draw();
        let names: Vec<String> = (0..2000).map(|i| format!("robot{i}")).collect();
        let err = place_robots(&map, &names, 0.25, 0.5, 1)
            .err()
            .map(|e| e.0)
            .unwrap_or_default();
        assert!(err.contains("may not fit"), "{err}");
    }

    #[test]
    fn the_default_spacing_is_the_widest_at_which_the_team_fits() {
        let map = asn_world::acfr::draw();
        let radius = 0.25;
        // Three robots keep the 1 m of a normal run.
        assert_eq!(spacing_that_fits(&map, radius, 3), Some(1.0));
        // 300 do not fit at stress's old 0.6 m default, but at the spacing chosen for them.
        let names: Vec<String> = (0..300).map(|i| format!("robot{i}")).collect();
        assert!(place_robots(&map, &names, radius, 0.6, 1).is_err());
        let d = spacing_that_fits(&map, radius, 300).unwrap_or(0.0);
        assert!((2.0 * radius..0.6).contains(&d), "{d}");
        let placed = place_robots(&map, &names, radius, d, 1).unwrap_or_else(|e| panic!("{}", e.0));
        assert_apart_and_clear(&map, &placed, radius, d);
        // Wider spacings give fewer lattice points; too many robots fit nowhere.
        assert!(lattice_points(&map, radius, d + 0.05).map_or(0, |p| p.len()) < 600);
        assert_eq!(spacing_that_fits(&map, radius, 5000), None);
    }

    #[test]
    fn a_large_team_from_a_star_scenario_gets_a_binary_tree_unless_told_otherwise() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acfr.toml");
        let with = |robots: usize, topology: Option<Topology>| {
            let mut s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let mut o = Overrides {
                robots: Some(robots),
                ..Overrides::default()
            };
            o.links.topology = topology;
            apply(&mut s, &o).unwrap_or_else(|e| panic!("{}", e.0));
            let net = s.network_tree().unwrap_or_else(|e| panic!("{e}"));
            let most = (0..robots).map(|i| net.neighbours(i).len()).max().unwrap_or(0);
            (s.network.topology, most)
        };
        assert_eq!(with(3, None), (Topology::Star, 2));
        assert_eq!(with(MAX_STAR_ROBOTS, None), (Topology::Star, MAX_STAR_ROBOTS - 1));
        assert_eq!(with(10, None), (Topology::Tree(2), 3));
        assert_eq!(with(10, Some(Topology::Star)), (Topology::Star, 9));
        assert_eq!(with(10, Some(Topology::Chain)), (Topology::Chain, 2));
    }

    #[test]
    fn topology_flag_takes_the_scenario_spellings_but_not_edges() {
        assert_eq!(topology("tree:2"), Ok(Topology::Tree(2)));
        assert_eq!(topology("star"), Ok(Topology::Star));
        assert!(topology("edges").is_err_and(|e| e.contains("[network] edges")));
        assert!(topology("ring").is_err_and(|e| e.contains("not one of star, chain, tree:K")));
        assert!(topology("tree:0").is_err_and(|e| e.contains("branching factor")));
    }
}
