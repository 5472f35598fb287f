//! A robot dies and its neighbours are joined by new links whose common information is unknown:
//! they may both hold what went through the dead robot. On lossy links, with a static target, every
//! survivor must stay at or above the centralized density (all observations, the dead robot's
//! included) in every cell, whatever the radio does; both ends of a new link must end up holding
//! the same common estimate bit for bit; and once the links are clean the survivors agree. Plain
//! channel filters on the same new links count shared information twice, and the check catches it.

use asn_search::grid::DensityGrid;
use asn_search::link::{Kind, Link, Message, Rule};
use asn_world::GridGeometry;
use asn_world::failures::reformed;

const GEOM: GridGeometry = GridGeometry {
    width: 10,
    height: 8,
    resolution_m: 0.5,
    origin_m: [0.0, 0.0],
};

/// 1 is the hub of 0, 2 and 3; 0 also has 4.
const EDGES: [(usize, usize); 4] = [(0, 1), (1, 2), (1, 3), (0, 4)];
const N: usize = 5;
const DEAD: usize = 1;

struct Draw(u64);

impl Draw {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct InFlight {
    arrives: u64,
    to: usize,
    from: usize,
    message: Message,
    grid: Option<DensityGrid>,
}

struct Node {
    grid: DensityGrid,
    links: Vec<(usize, Link)>,
    alive: bool,
}

/// What a run saw.
struct Seen {
    /// The lowest ratio of a survivor's mass to the centralized mass, over every cell and cycle.
    lowest_ratio: f64,
    /// The largest difference of two survivors' P_k at the end.
    spread: f64,
    /// Whether both ends of every new link held the same common estimate at the end.
    common_equal: bool,
    conservative_fusions: u64,
    new_links: usize,
}

/// Lossy links until `clean_from`, the dead robot gone at `dies`, the tree re-formed at `reform`;
/// new links are `Link::opening` when `opening`, plain channel filters otherwise.
fn run(seed: u64, opening: bool, loss: f64, max_delay: u64) -> Seen {
    let (dies, reform, clean_from, end) = (12u64, 17u64, 40u64, 80u64);
    let mut draw = Draw(seed);
    let prior = DensityGrid::from_weights(GEOM, vec![1.0; GEOM.len()]).unwrap_or_else(|e| panic!("{e}"));
    let retry = 2 * (max_delay + 1) + 1;
    let link = |me: usize, peer: usize, new: bool| {
        if new && opening {
            Link::opening(me as u32, peer as u32, &prior, Rule::Acknowledged, retry)
        } else {
            Link::new(me as u32, peer as u32, &prior, Rule::Acknowledged, retry)
        }
    };
    let neighbours = |edges: &[(usize, usize)], i: usize| -> Vec<usize> {
        edges
            .iter()
            .filter_map(|&(a, b)| (a == i).then_some(b).or((b == i).then_some(a)))
            .collect()
    };
    let mut nodes: Vec<Node> = (0..N)
        .map(|i| Node {
            grid: prior.clone(),
            links: neighbours(&EDGES, i)
                .into_iter()
                .map(|p| (p, link(i, p, false)))
                .collect(),
            alive: true,
        })
        .collect();
    let mut central = prior.clone();
    let mut air: Vec<InFlight> = Vec::new();
    let mut scratch = prior.clone();
    let mut lowest_ratio = f64::INFINITY;
    let mut new_edges = Vec::new();
    let mut common_equal = false;
    for cycle in 0..end {
        if cycle == dies {
            nodes[DEAD].alive = false;
            air.retain(|m| m.to != DEAD && m.from != DEAD);
        }
        if cycle == reform {
            let dead: Vec<bool> = (0..N).map(|i| i == DEAD).collect();
            let tree = reformed(N, &EDGES, &dead);
            for (i, node) in nodes.iter_mut().enumerate().filter(|(_, n)| n.alive) {
                let keep = neighbours(&tree, i);
                node.links.retain(|(p, _)| keep.contains(p));
                for p in keep {
                    if !node.links.iter().any(|(q, _)| *q == p) {
                        node.links.push((p, link(i, p, true)));
                        new_edges.push((i.min(p), i.max(p)));
                    }
                }
            }
            new_edges.sort_unstable();
            new_edges.dedup();
            air.retain(|m| nodes[m.to].links.iter().any(|(p, _)| *p == m.from));
        }
        let (loss, max_delay) = if cycle < clean_from {
            (loss, max_delay)
        } else {
            (0.0, 0)
        };
        let mut arrived: Vec<InFlight> = Vec::new();
        air.retain_mut(|m| {
            if m.arrives > cycle {
                return true;
            }
            arrived.push(InFlight {
                grid: m.grid.take(),
                ..*m
            });
            false
        });
        arrived.sort_by_key(|m| m.arrives);
        for m in arrived {
            let node = &mut nodes[m.to];
            let Some((_, l)) = node.links.iter_mut().find(|(p, _)| *p == m.from) else {
                continue;
            };
            if let Err(e) = l.receive(m.message, &mut node.grid, m.grid.as_ref(), &mut scratch) {
                panic!("cycle {cycle}: {} from {}: {e}", m.to, m.from);
            }
        }
        // Between an answer and the next message, both ends of a link hold the same agreed grid.
        if cycle == end - 1 {
            let agreed = |a: usize, b: usize| {
                nodes[a]
                    .links
                    .iter()
                    .find(|(p, _)| *p == b)
                    .map(|(_, l)| l.agreed().clone())
            };
            common_equal = new_edges.iter().all(|&(a, b)| {
                let (x, y) = (agreed(a, b), agreed(b, a));
                x.is_some() && x == y
            });
        }
        // Every live node looks, until the links are clean.
        for node in nodes.iter_mut().filter(|n| n.alive && cycle < clean_from) {
            let l: Vec<f32> = (0..GEOM.len()).map(|_| (0.3 + 0.7 * draw.next()) as f32).collect();
            for g in [&mut node.grid, &mut central] {
                for (x, v) in g.cells_mut().iter_mut().zip(&l) {
                    *x *= v;
                }
                g.renormalise().unwrap_or_else(|e| panic!("{e}"));
            }
        }
        for (i, node) in nodes.iter_mut().enumerate().filter(|(_, n)| n.alive) {
            for (peer, l) in node.links.iter_mut() {
                let Some(out) = l.outgoing(&node.grid, -1e-9, cycle, true) else {
                    continue;
                };
                let grid = match (out.message.kind, out.again) {
                    (Kind::Grid, true) => l.pending().cloned(),
                    (Kind::Grid, false) => Some(node.grid.clone()),
                    (Kind::Pass, _) => None,
                };
                l.sent(out, grid.as_ref(), cycle);
                if draw.next() < loss {
                    continue;
                }
                let delay = (draw.next() * (max_delay + 1) as f64) as u64;
                air.push(InFlight {
                    arrives: cycle + 1 + delay,
                    to: *peer,
                    from: i,
                    message: out.message,
                    grid,
                });
            }
        }
        for node in nodes.iter().filter(|n| n.alive) {
            for c in 0..GEOM.len() {
                lowest_ratio = lowest_ratio.min(node.grid.mass_at(c) / central.mass_at(c));
            }
        }
    }
    let pks: Vec<f64> = nodes.iter().filter(|n| n.alive).map(|n| n.grid.pk()).collect();
    let spread =
        pks.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - pks.iter().cloned().fold(f64::INFINITY, f64::min);
    let conservative_fusions = nodes
        .iter()
        .flat_map(|n| &n.links)
        .map(|(_, l)| l.counts.conservative)
        .sum();
    Seen {
        lowest_ratio,
        spread,
        common_equal,
        conservative_fusions,
        new_links: new_edges.len(),
    }
}

#[test]
fn new_links_never_count_twice_and_both_ends_rebase_on_the_same_grid() {
    for seed in 1..=20 {
        for (loss, delay) in [(0.0, 0), (0.3, 2)] {
            let s = run(seed, true, loss, delay);
            assert!(
                s.lowest_ratio >= 1.0 - 1e-3,
                "seed {seed}, loss {loss}: a survivor claims more than the centralized filter knows ({})",
                s.lowest_ratio
            );
            assert!(
                s.common_equal,
                "seed {seed}, loss {loss}: the ends of a new link disagree"
            );
            assert_eq!(
                s.new_links, 2,
                "the hub's three live neighbours are joined by two links"
            );
            assert_eq!(
                s.conservative_fusions, 4,
                "seed {seed}: on each new link, each end fuses its first grid conservatively"
            );
            assert!(
                s.spread < 1e-4,
                "seed {seed}, loss {loss}: survivors apart by {}",
                s.spread
            );
        }
    }
}

#[test]
fn plain_channel_filters_on_new_links_count_what_went_through_the_dead_robot_twice() {
    let worst = (1..=5)
        .map(|seed| run(seed, false, 0.0, 0).lowest_ratio)
        .fold(f64::INFINITY, f64::min);
    assert!(worst < 0.9, "expected double counting, lowest ratio {worst}");
}
