//! The channel protocol on a tree of nodes whose links lose, delay, duplicate and reorder messages.
//! The target is static, so the filter is exact: every node's estimate must be the prior times the
//! likelihood of each observation it has learnt of, each exactly once (never one twice, never one
//! lost), at every cycle; and once the links are clean, every node holds all of them. The paper's
//! commit-on-send rule is run on the same links and shown to fail.

use std::collections::BTreeSet;

use asn_search::grid::DensityGrid;
use asn_search::link::{Kind, Link, Receipt, Rule};
use asn_world::GridGeometry;

const GEOM: GridGeometry = GridGeometry {
    width: 12,
    height: 9,
    resolution_m: 0.5,
    origin_m: [0.0, 0.0],
};

/// A 5-node tree: 0 is the hub of 1 and 2; 1 has 3 and 4.
const EDGES: [(usize, usize); 4] = [(0, 1), (0, 2), (1, 3), (1, 4)];

/// A seeded stream of uniform draws in [0, 1).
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

/// What the radio does to each message.
#[derive(Clone, Copy)]
struct Radio {
    loss: f64,
    max_delay: u64,
    duplicate: f64,
}

/// A message in flight, with the observations its grid holds.
struct InFlight {
    arrives: u64,
    to: usize,
    from: usize,
    message: asn_search::link::Message,
    grid: Option<DensityGrid>,
    knows: BTreeSet<usize>,
}

struct Node {
    grid: DensityGrid,
    knows: BTreeSet<usize>,
    /// One link per neighbour, with the observations of the grid it last sent.
    links: Vec<(usize, Link, BTreeSet<usize>)>,
}

fn prior() -> DensityGrid {
    // Two walls: cells that hold no mass, as on a map.
    let w = (0..GEOM.len())
        .map(|i| {
            if i % GEOM.width == 5 && i / GEOM.width < 6 {
                0.0
            } else {
                1.0
            }
        })
        .collect();
    DensityGrid::from_weights(GEOM, w).unwrap_or_else(|e| panic!("{e}"))
}

/// The estimate of one who knows exactly the observations `knows`.
fn expected(prior: &DensityGrid, likelihoods: &[Vec<f32>], knows: &BTreeSet<usize>) -> DensityGrid {
    let mut g = prior.clone();
    for &o in knows {
        for (c, l) in g.cells_mut().iter_mut().zip(&likelihoods[o]) {
            *c *= l;
        }
        let _ = g.renormalise();
    }
    g
}

/// L1 distance of two grids' cells, and their volumes' relative difference.
fn distance(a: &DensityGrid, b: &DensityGrid) -> f64 {
    let l1: f64 = a
        .cells()
        .iter()
        .zip(b.cells())
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .sum();
    l1 + (a.volume() / b.volume() - 1.0).abs()
}

/// Runs the tree for `lossy` cycles on `radio`, then `clean` cycles on perfect links, checking every
/// node against its own knowledge each cycle. Returns the worst distance seen and, at the end, the
/// worst distance of a node to the estimate that knows everything.
fn run(rule: Rule, radio: Radio, seed: u64, lossy: u64, clean: u64) -> (f64, f64) {
    let mut draw = Draw(seed);
    let prior = prior();
    let n = 5;
    let retry = 2 * (radio.max_delay + 1) + 1;
    let mut nodes: Vec<Node> = (0..n)
        .map(|i| Node {
            grid: prior.clone(),
            knows: BTreeSet::new(),
            links: EDGES
                .iter()
                .filter_map(|&(a, b)| {
                    let peer = if a == i {
                        b
                    } else if b == i {
                        a
                    } else {
                        return None;
                    };
                    Some((
                        peer,
                        Link::new(i as u32, peer as u32, &prior, rule, retry),
                        BTreeSet::new(),
                    ))
                })
                .collect(),
        })
        .collect();
    let mut likelihoods: Vec<Vec<f32>> = Vec::new();
    let mut air: Vec<InFlight> = Vec::new();
    let mut scratch = prior.clone();
    let mut worst: f64 = 0.0;
    for cycle in 0..lossy + clean {
        let radio = if cycle < lossy {
            radio
        } else {
            Radio {
                loss: 0.0,
                max_delay: 0,
                duplicate: 0.0,
            }
        };
        // Deliveries, in the order they arrive (copies and late messages may overtake).
        let mut arrived: Vec<InFlight> = Vec::new();
        air.retain_mut(|m| {
            if m.arrives <= cycle {
                arrived.push(InFlight {
                    arrives: m.arrives,
                    to: m.to,
                    from: m.from,
                    message: m.message,
                    grid: m.grid.take(),
                    knows: std::mem::take(&mut m.knows),
                });
                false
            } else {
                true
            }
        });
        arrived.sort_by_key(|m| m.arrives);
        for m in arrived {
            let node = &mut nodes[m.to];
            let Some((_, link, _)) = node.links.iter_mut().find(|(p, _, _)| *p == m.from) else {
                continue;
            };
            match link.receive(m.message, &mut node.grid, m.grid.as_ref(), &mut scratch) {
                Ok(Receipt::Fused) => node.knows.extend(&m.knows),
                Ok(_) => {}
                // The acknowledged rule never gets here; the paper's rule, diverged, can.
                Err(e) if rule == Rule::CommitOnSend => {
                    let _ = e;
                    worst = f64::INFINITY;
                }
                Err(e) => panic!("cycle {cycle}: node {} from {}: {e}", m.to, m.from),
            }
        }
        // Each node observes (while the links are lossy): a likelihood no one else has.
        for node in nodes.iter_mut().filter(|_| cycle < lossy) {
            let l: Vec<f32> = (0..GEOM.len()).map(|_| (0.2 + 0.8 * draw.next()) as f32).collect();
            for (c, v) in node.grid.cells_mut().iter_mut().zip(&l) {
                *c *= v;
            }
            node.grid.renormalise().unwrap_or_else(|e| panic!("{e}"));
            node.knows.insert(likelihoods.len());
            likelihoods.push(l);
        }
        // Each link: what to send, and what the radio makes of it.
        for (i, node) in nodes.iter_mut().enumerate() {
            for (peer, link, sent_knows) in node.links.iter_mut() {
                let Some(out) = link.outgoing(&node.grid, -1e-9, cycle, true) else {
                    continue;
                };
                let (grid, knows) = match (out.message.kind, out.again) {
                    (Kind::Grid, true) => (link.pending().cloned(), sent_knows.clone()),
                    (Kind::Grid, false) => {
                        *sent_knows = node.knows.clone();
                        (Some(node.grid.clone()), node.knows.clone())
                    }
                    (Kind::Pass, _) => (None, BTreeSet::new()),
                };
                link.sent(out, grid.as_ref(), cycle);
                let copies = if draw.next() < radio.duplicate { 2 } else { 1 };
                for _ in 0..copies {
                    if draw.next() < radio.loss {
                        continue;
                    }
                    let delay = (draw.next() * (radio.max_delay + 1) as f64) as u64;
                    air.push(InFlight {
                        arrives: cycle + 1 + delay,
                        to: *peer,
                        from: i,
                        message: out.message,
                        grid: grid.clone(),
                        knows: knows.clone(),
                    });
                }
            }
        }
        for node in &nodes {
            worst = worst.max(distance(&node.grid, &expected(&prior, &likelihoods, &node.knows)));
        }
    }
    let all: BTreeSet<usize> = (0..likelihoods.len()).collect();
    let everything = expected(&prior, &likelihoods, &all);
    let end = nodes.iter().map(|n| distance(&n.grid, &everything)).fold(0.0, f64::max);
    (worst, end)
}

const LOSSY: Radio = Radio {
    loss: 0.3,
    max_delay: 2,
    duplicate: 0.1,
};

#[test]
fn acknowledged_channels_stay_exact_under_loss_delay_duplicates_and_reordering() {
    for seed in 1..=12 {
        let (worst, end) = run(Rule::Acknowledged, LOSSY, seed, 60, 40);
        assert!(
            worst < 1e-3,
            "seed {seed}: a node's estimate left its own knowledge by {worst}"
        );
        assert!(
            end < 1e-3,
            "seed {seed}: once the links were clean, a node still differs by {end}"
        );
    }
}

#[test]
fn acknowledged_channels_are_exact_on_perfect_links_too() {
    let perfect = Radio {
        loss: 0.0,
        max_delay: 0,
        duplicate: 0.0,
    };
    let (worst, end) = run(Rule::Acknowledged, perfect, 7, 40, 20);
    assert!(worst < 1e-3 && end < 1e-3, "{worst} {end}");
}

#[test]
fn commit_on_send_loses_information_on_a_lossy_radio() {
    // The same links, the paper's rule: a sender takes a lost grid for common, and the next
    // exchange divides out observations the other end never had.
    let failures = (1..=12)
        .filter(|&seed| {
            let (worst, end) = run(Rule::CommitOnSend, LOSSY, seed, 60, 40);
            worst > 1e-2 || end > 1e-2
        })
        .count();
    assert!(
        failures >= 10,
        "commit-on-send stayed exact in {} of 12 runs",
        12 - failures
    );
    // On perfect links it is exact, as the paper has it.
    let perfect = Radio {
        loss: 0.0,
        max_delay: 0,
        duplicate: 0.0,
    };
    let (worst, end) = run(Rule::CommitOnSend, perfect, 7, 40, 20);
    assert!(worst < 1e-3 && end < 1e-3, "{worst} {end}");
}
