//! Invariants of the search filter on the office map.

use asn_search::channel::{Channel, check_tree};
use asn_search::detection::{DetectionModel, Footprint};
use asn_search::filter_map::FilterMap;
use asn_search::grid::{DensityGrid, hellinger, sum_f64};
use asn_search::motion::{MotionModel, RandomWalk};
use asn_search::planner::{HeadingPlanner, PlatformModel};
use asn_world::Pose2;
use proptest::prelude::*;

fn office() -> FilterMap {
    FilterMap::from_map(&asn_world::acfr::draw(), 0.1)
}

fn uniform(map: &FilterMap) -> DensityGrid {
    let w = map.blocked().iter().map(|&b| if b { 0.0 } else { 1.0 }).collect();
    DensityGrid::from_weights(map.geom, w).unwrap_or_else(|e| panic!("{e}"))
}

fn walk() -> RandomWalk {
    RandomWalk {
        sigma_m_s: 0.35,
        dt_s: 1.0,
    }
}

#[test]
fn a_thousand_predictions_conserve_mass_and_keep_walls_empty() {
    let map = office();
    let model = MotionModel::new(&map, walk()).unwrap_or_else(|e| panic!("{e}"));
    // Start with all mass in one room corner.
    let mut w = vec![0.0f32; map.geom.len()];
    let (c, r) = map.geom.cell_of(1.0, 9.0).unwrap_or((0, 0));
    w[r * map.geom.width + c] = 1.0;
    let mut g = DensityGrid::from_weights(map.geom, w).unwrap_or_else(|e| panic!("{e}"));
    let mut scratch = model.scratch();
    for _ in 0..1000 {
        let before = sum_f64(g.cells());
        model.apply(g.cells_mut(), &mut scratch);
        assert!((sum_f64(g.cells()) / before - 1.0).abs() < 1e-6);
        g.renormalise().unwrap_or_else(|e| panic!("{e}"));
    }
    assert!((g.volume() - 1.0).abs() < 1e-5, "volume {}", g.volume());
    for (i, &b) in map.blocked().iter().enumerate() {
        if b {
            assert_eq!(g.cells()[i], 0.0);
        }
    }
    // Mass spread through the doors into the whole floor.
    let (c, r) = map.geom.cell_of(14.0, 2.0).unwrap_or((0, 0));
    assert!(g.cells()[r * map.geom.width + c] > 0.0);
}

#[test]
fn an_hour_of_search_keeps_the_identities() {
    let map = office();
    let model = MotionModel::new(&map, walk()).unwrap_or_else(|e| panic!("{e}"));
    let det = DetectionModel::default();
    let mut fp = Footprint::new(&det, &map);
    let mut g = uniform(&map);
    let mut scratch = model.scratch();
    let mut pk_prev = g.pk();
    let mut pose = Pose2::new(2.0, 7.0, 0.0);
    for k in 0..3600 {
        model.predict(&mut g, &mut scratch);
        // Sweep the corridor back and forth so the grid is searched hard.
        let x = 1.0 + 14.0 * (0.5 - 0.5 * (k as f64 * 0.01).cos());
        pose = Pose2::new(x, 7.0, if k % 2 == 0 { 0.0 } else { std::f64::consts::PI });
        fp.compute(&det, &map, &pose);
        let q_prev = g.volume();
        let p_k = fp.apply_no_detection(&mut g).unwrap_or_else(|e| panic!("{e}"));
        assert!(p_k >= 0.0, "p_k {p_k}");
        assert!((g.volume() - (q_prev - p_k)).abs() <= 1e-15);
        assert!((g.pk() - (1.0 - g.volume())).abs() < 1e-15);
        assert!(g.pk() >= pk_prev, "P_k fell at {k}");
        pk_prev = g.pk();
        assert!(g.cells().iter().all(|v| v.is_finite() && *v >= 0.0));
        assert!(g.volume().is_finite() && g.volume() >= 0.0);
    }
    assert!(pose.x_m.is_finite());
    assert!(
        g.pk() > 0.5,
        "an hour of sweeping must find most of the mass: {}",
        g.pk()
    );
}

#[test]
fn a_three_node_cycle_is_refused() {
    assert!(check_tree(3, &[(0, 1), (1, 2), (2, 0)]).is_err());
    assert!(check_tree(3, &[(0, 1), (1, 2)]).is_ok());
    assert!(check_tree(2, &[(0, 5)]).is_err());
}

/// A node of the in-process network used by the equivalence tests.
struct TestNode {
    grid: DensityGrid,
    channels: Vec<Channel>,
}

const TREE: [(usize, usize); 4] = [(0, 1), (0, 2), (1, 3), (1, 4)];

fn network(prior: &DensityGrid) -> Vec<TestNode> {
    (0..5)
        .map(|i| TestNode {
            grid: prior.clone(),
            channels: TREE
                .iter()
                .filter_map(|&(a, b)| match (a == i, b == i) {
                    (true, _) => Some(b),
                    (_, true) => Some(a),
                    _ => None,
                })
                .map(|peer| Channel::new(i as u32, peer as u32, prior))
                .collect(),
        })
        .collect()
}

fn observe(map: &FilterMap, fp: &mut Footprint, det: &DetectionModel, grid: &mut DensityGrid, pose: &Pose2) {
    fp.compute(det, map, pose);
    fp.apply_no_detection(grid).unwrap_or_else(|e| panic!("{e}"));
}

fn pose_of(node: usize, step: usize) -> Pose2 {
    let x = 1.5 + 3.0 * node as f64 + 0.15 * step as f64;
    Pose2::new(x, 7.0, if node.is_multiple_of(2) { 0.3 } else { -2.5 })
}

fn relative_gap(a: &DensityGrid, b: &DensityGrid) -> f64 {
    let m: Vec<f64> = a
        .cells()
        .iter()
        .zip(b.cells())
        .map(|(&x, &y)| (x as f64 * a.volume() - y as f64 * b.volume()).abs())
        .collect();
    m.iter().sum::<f64>() / b.volume().max(1e-300)
}

/// Delivers one message i → j through the channel filters.
fn deliver(net: &mut [TestNode], from: usize, to: usize) {
    let msg = net[from].grid.clone();
    let ch = net[from]
        .channels
        .iter_mut()
        .position(|c| c.peer == to as u32)
        .unwrap_or(usize::MAX);
    net[from].channels[ch].sent(&msg);
    let node = &mut net[to];
    let ch = node
        .channels
        .iter()
        .position(|c| c.peer == from as u32)
        .unwrap_or(usize::MAX);
    let TestNode { grid, channels } = node;
    let mut scratch = grid.clone();
    channels[ch]
        .receive(grid, &msg, &mut scratch)
        .unwrap_or_else(|e| panic!("{e}"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn decentralized_equals_centralized_static_target(order in prop::collection::vec(0usize..8, 40)) {
        let map = office();
        let det = DetectionModel::default();
        let mut fp = Footprint::new(&det, &map);
        let prior = uniform(&map);
        let mut net = network(&prior);
        let mut central = prior.clone();
        for step in 0..3 {
            for (i, node) in net.iter_mut().enumerate() {
                observe(&map, &mut fp, &det, &mut node.grid, &pose_of(i, step));
                observe(&map, &mut fp, &det, &mut central, &pose_of(i, step));
            }
        }
        // Messages along directed edges in an arbitrary order, then a flush until nothing changes.
        let directed: Vec<(usize, usize)> = TREE.iter().flat_map(|&(a, b)| [(a, b), (b, a)]).collect();
        for &k in &order {
            let (a, b) = directed[k];
            deliver(&mut net, a, b);
        }
        for _ in 0..4 {
            for &(a, b) in &directed {
                deliver(&mut net, a, b);
            }
        }
        for node in &net {
            let gap = relative_gap(&node.grid, &central);
            prop_assert!(gap < 1e-5, "gap {}", gap);
        }
        // Re-sending the same message changes nothing.
        let before = net[3].grid.clone();
        deliver(&mut net, 1, 3);
        deliver(&mut net, 1, 3);
        prop_assert!(relative_gap(&net[3].grid, &before) < 1e-6);
    }
}

#[test]
fn decentralized_equals_centralized_with_a_moving_target() {
    let map = office();
    let model = MotionModel::new(&map, walk()).unwrap_or_else(|e| panic!("{e}"));
    let det = DetectionModel::default();
    let mut fp = Footprint::new(&det, &map);
    let prior = uniform(&map);
    let mut net = network(&prior);
    let mut central = prior.clone();
    let mut scratch = model.scratch();
    for step in 0..20 {
        model.predict(&mut central, &mut scratch);
        for node in net.iter_mut() {
            model.predict(&mut node.grid, &mut scratch);
            for ch in &mut node.channels {
                model.predict(&mut ch.common, &mut scratch);
            }
        }
        for (i, node) in net.iter_mut().enumerate() {
            observe(&map, &mut fp, &det, &mut node.grid, &pose_of(i, step));
            observe(&map, &mut fp, &det, &mut central, &pose_of(i, step));
        }
        // Full flush: leaves to the root, then the root back to the leaves.
        for &(a, b) in TREE.iter().rev() {
            deliver(&mut net, b, a);
        }
        for &(a, b) in TREE.iter() {
            deliver(&mut net, a, b);
        }
        for node in &net {
            let gap = relative_gap(&node.grid, &central);
            assert!(gap < 1e-5, "step {step}: gap {gap}");
            assert!(hellinger(node.grid.cells(), central.cells()) > -1e-6);
        }
    }
}

#[test]
fn planner_utility_is_bounded_and_arcs_are_clear() {
    let map = office();
    let det = DetectionModel::default();
    let mut planner = HeadingPlanner::new(PlatformModel::default(), &det, &map);
    let g = uniform(&map);
    for (x, y, th) in [
        (2.0, 7.0, 0.0),
        (8.0, 7.0, 1.57),
        (6.5, 9.0, -1.0),
        (15.0, 7.0, 0.0),
        (1.0, 12.9, 3.0),
    ] {
        let pose = Pose2::new(x, y, th);
        let plan = planner.plan(&det, &map, &g, &pose);
        assert!(plan.utility >= 0.0 && plan.utility <= g.volume());
        assert!(plan.heading_rate_rad_s.abs() <= 20f64.to_radians() + 1e-12);
        if plan.feasible {
            assert!(
                planner.arc_is_clear(&pose, plan.heading_rate_rad_s),
                "chose a blocked arc at {pose:?}"
            );
        }
        for u in [-0.3, -0.1, 0.0, 0.1, 0.3] {
            if let Some(j) = planner.utility(&det, &map, &g, &pose, u) {
                assert!((0.0..=g.volume()).contains(&j));
                // Coarse search plus refinement around the two best peaks: within 1% of any sampled u.
                assert!(
                    j <= 1.01 * plan.utility + 1e-12 || !plan.feasible,
                    "coarse+refine missed a better u: J({u}) = {j} > {} at {pose:?}",
                    plan.utility
                );
            }
        }
    }
    // Scoring from the straight arc's end is within 3% of eq. 11 evaluated at each arc's own end.
    for (x, y, th) in [(2.0, 7.0, 0.0), (8.0, 7.0, 1.57), (6.5, 9.0, -1.0), (1.0, 12.9, 3.0)] {
        let pose = Pose2::new(x, y, th);
        planner.prepare(&det, &map, &g, &pose);
        for u in [-0.349, -0.2, 0.0, 0.1, 0.349] {
            if let Some(j) = planner.utility(&det, &map, &g, &pose, u) {
                let exact = planner.detection_utility(&det, &map, &g, &pose, u);
                assert!(
                    (j - exact).abs() <= 0.03 * exact + 1e-9,
                    "J({u}) {j} vs exact {exact} at {pose:?}"
                );
            }
        }
    }
    // Facing a wall at close range: going straight on is not clear.
    let pose = Pose2::new(15.4, 7.0, 0.0);
    assert!(!planner.arc_is_clear(&pose, 0.0));
}

#[test]
fn a_longer_horizon_sees_at_least_as_much_and_never_more_than_there_is() {
    let map = office();
    let det = DetectionModel::default();
    let g = uniform(&map);
    let mut one = HeadingPlanner::new(PlatformModel::default(), &det, &map);
    let mut three = HeadingPlanner::new(PlatformModel::default(), &det, &map).with_horizon(3);
    for (x, y, th) in [(2.0, 7.0, 0.0), (8.0, 7.0, 1.57), (6.5, 10.0, -1.0)] {
        let pose = Pose2::new(x, y, th);
        one.prepare(&det, &map, &g, &pose);
        three.prepare(&det, &map, &g, &pose);
        for u in [-0.3, 0.0, 0.2] {
            let j1 = one.utility(&det, &map, &g, &pose, u);
            let j3 = three.utility(&det, &map, &g, &pose, u);
            if let (Some(j1), Some(j3)) = (j1, j3) {
                assert!(j3 >= j1 - 1e-12 && j3 <= g.volume(), "J1 {j1} J3 {j3}");
            }
        }
    }
}
