//! Beyond the one-step horizon: the paper notes robots "might get stuck circling inside a room instead
//! of getting out and visiting another room with higher payoff". Each cycle this picks the region of the
//! shared estimate with the most reachable mass (mass within sensor range, discounted by distance) and
//! keeps a geodesic distance field to it; the planner adds progress along that field to eq. 11.
//! Regions nearer to a teammate than to this robot are left to the teammate (see `team.rs`).

use asn_world::{GridGeometry, Pose2};

use crate::grid::DensityGrid;
use crate::regions::{LOYALTY, Regions, TourModel};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LookaheadConfig {
    /// Weight of one step of progress toward the target, relative to the target region's mass.
    pub weight: f64,
    /// Distance over which a region's value halves, in metres.
    pub half_distance_m: f64,
    /// Half-side of the square over which mass is summed (about the sensor range).
    pub window_m: f64,
}

impl Default for LookaheadConfig {
    fn default() -> Self {
        Self {
            weight: 0.25,
            half_distance_m: 10.0,
            window_m: 2.0,
        }
    }
}

pub struct Lookahead {
    pub config: LookaheadConfig,
    geom: GridGeometry,
    /// The passable cells with a border of closed cells, row length `width + 2`: the distance field's
    /// neighbours need no edge tests.
    open: Vec<bool>,
    integral: Vec<f64>,
    /// Geodesic distance to the target in chamfer units (2 per straight cell, 3 per diagonal), on
    /// the padded grid; closed cells hold 0 so that no path improves them, and read as none.
    dist: Vec<u32>,
    /// Dial's buckets as stacks of padded indices: any order within a bucket is fine (all entries
    /// share one distance), and a stack only ever touches as much memory as its deepest frontier.
    buckets: [Vec<u32>; 4],
    pub target: Option<usize>,
    pub target_mass: f64,
    /// Where the nearest teammates were last heard of; empty without a team table.
    pub others: Vec<[f64; 2]>,
    /// Targets from a tour over the map's regions (`regions.rs`) instead of the best box.
    pub regions: Option<(Regions, TourModel)>,
}

const FAR: u32 = u32::MAX;

impl Lookahead {
    /// `passable`: cells a robot centre may cross (obstacles grown by the robot radius).
    pub fn new(config: LookaheadConfig, geom: GridGeometry, passable: Vec<bool>) -> Self {
        let (pw, ph) = (geom.width + 2, geom.height + 2);
        let mut open = vec![false; pw * ph];
        for (i, &p) in passable.iter().enumerate() {
            open[(i / geom.width + 1) * pw + i % geom.width + 1] = p;
        }
        Self {
            config,
            geom,
            open,
            integral: vec![0.0; (geom.width + 1) * (geom.height + 1)],
            dist: vec![FAR; pw * ph],
            buckets: std::array::from_fn(|_| Vec::with_capacity(geom.len())),
            target: None,
            target_mass: 0.0,
            others: Vec::with_capacity(crate::team::NEAREST),
            regions: None,
        }
    }

    /// Targets chosen by a tour over `regions` (see `regions.rs`).
    pub fn with_regions(mut self, regions: Regions, tour: TourModel) -> Self {
        self.regions = Some((regions, tour));
        self
    }

    /// Picks the target region for a robot at `pose` and rebuilds the distance field to it.
    pub fn update(&mut self, grid: &DensityGrid, pose: &Pose2) {
        // With regions, targets lie in the region the tour chose (already this robot's share).
        let region = match &mut self.regions {
            Some((regions, tour)) => regions.choose(grid, [pose.x_m, pose.y_m], &self.others, tour),
            None => None,
        };
        let g = self.geom;
        let (w, h) = (g.width, g.height);
        let iw = w + 1;
        for r in 0..h {
            let mut row = 0.0;
            for c in 0..w {
                row += grid.cells()[r * w + c] as f64;
                self.integral[(r + 1) * iw + c + 1] = self.integral[r * iw + c + 1] + row;
            }
        }
        let k = (self.config.window_m / g.resolution_m).round() as usize;
        let box_mass = |c: usize, r: usize| {
            let (c0, r0, c1, r1) = (
                c.saturating_sub(k),
                r.saturating_sub(k),
                (c + k + 1).min(w),
                (r + k + 1).min(h),
            );
            self.integral[r1 * iw + c1] - self.integral[r0 * iw + c1] - self.integral[r1 * iw + c0]
                + self.integral[r0 * iw + c0]
        };
        let ln2 = std::f64::consts::LN_2;
        let mut best = (0.0, None);
        // Candidate targets every other cell: the boxes are tens of cells wide, so nothing is missed.
        for r in (0..h).step_by(2) {
            for c in (0..w).step_by(2) {
                if !self.open[(r + 1) * (w + 2) + c + 1] {
                    continue;
                }
                let loyalty = if self.target == Some(r * w + c) { LOYALTY } else { 1.0 };
                let mass = box_mass(c, r) * loyalty;
                // The distance discount is at most 1: a box lighter than the best score cannot win.
                if mass <= best.0 {
                    continue;
                }
                let [x, y] = g.cell_center(c, r);
                let d2 = (x - pose.x_m).powi(2) + (y - pose.y_m).powi(2);
                match (region, &self.regions) {
                    (Some(chosen), Some((regions, _))) => {
                        if regions.label(r * w + c) != Some(chosen) {
                            continue;
                        }
                    }
                    _ => {
                        if self.others.iter().any(|o| (x - o[0]).powi(2) + (y - o[1]).powi(2) < d2) {
                            continue;
                        }
                    }
                }
                let d = d2.sqrt();
                let score = mass * (-ln2 * d / self.config.half_distance_m).exp();
                if score > best.0 {
                    best = (score, Some(r * w + c));
                }
            }
        }
        self.target_mass = best.1.map(|t| box_mass(t % w, t / w)).unwrap_or(0.0) * grid.volume();

        if best.1 != self.target {
            self.target = best.1;
            if let Some(t) = self.target {
                self.distance_field(t);
            }
        }
    }

    /// Dial's algorithm with chamfer costs 2/3 over passable cells; never allocates. `target` is a
    /// passable cell of the unpadded grid.
    fn distance_field(&mut self, target: usize) {
        let pw = self.geom.width + 2;
        for (d, &o) in self.dist.iter_mut().zip(&self.open) {
            *d = if o { FAR } else { 0 };
        }
        self.buckets.iter_mut().for_each(|b| b.clear());
        let start = (target / self.geom.width + 1) * pw + target % self.geom.width + 1;
        self.dist[start] = 0;
        self.buckets[0].push(start as u32);
        let steps: [(isize, u32); 8] = {
            let w = pw as isize;
            [
                (1, 2),
                (-1, 2),
                (w, 2),
                (-w, 2),
                (w + 1, 3),
                (w - 1, 3),
                (1 - w, 3),
                (-1 - w, 3),
            ]
        };
        let mut current = 0u32;
        let mut empty_rounds = 0;
        while empty_rounds < 4 {
            let slot = (current % 4) as usize;
            let Some(i) = self.buckets[slot].pop() else {
                current += 1;
                empty_rounds += 1;
                continue;
            };
            empty_rounds = 0;
            let i = i as usize;
            if self.dist[i] != current {
                continue;
            }
            // Every popped cell is open, so the closed border keeps its neighbours in the grid.
            for (step, cost) in steps {
                let j = i.wrapping_add_signed(step);
                let nd = current + cost;
                if let Some(d) = self.dist.get_mut(j)
                    && nd < *d
                {
                    *d = nd;
                    self.buckets[(nd % 4) as usize].push(j as u32);
                }
            }
        }
    }

    /// Geodesic distance to the target in metres at a point, bilinear between cell centres;
    /// None off the passable field.
    pub fn distance_at(&self, x_m: f64, y_m: f64) -> Option<f64> {
        let g = self.geom;
        let fx = (x_m - g.origin_m[0]) / g.resolution_m - 0.5;
        let fy = (y_m - g.origin_m[1]) / g.resolution_m - 0.5;
        if fx < 0.0 || fy < 0.0 {
            return None;
        }
        let (c, r) = (fx as usize, fy as usize);
        if c + 1 >= g.width || r + 1 >= g.height {
            return None;
        }
        let (tx, ty) = (fx - c as f64, fy - r as f64);
        let mut acc = 0.0;
        let mut wsum = 0.0;
        for (dc, dr, wgt) in [
            (0, 0, (1.0 - tx) * (1.0 - ty)),
            (1, 0, tx * (1.0 - ty)),
            (0, 1, (1.0 - tx) * ty),
            (1, 1, tx * ty),
        ] {
            let p = (r + dr + 1) * (g.width + 2) + c + dc + 1;
            let d = self.dist[p];
            if self.open[p] && d != FAR {
                acc += wgt * d as f64;
                wsum += wgt;
            }
        }
        (wsum > 0.0).then(|| acc / wsum * 0.5 * g.resolution_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An open 22 m x 10 m floor with two equal blobs of mass, at x = 5 m and x = 17 m.
    fn two_blobs() -> (Lookahead, DensityGrid) {
        let geom = GridGeometry {
            width: 220,
            height: 100,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let weights = (0..geom.len())
            .map(|i| {
                let [x, y] = geom.cell_center(i % geom.width, i / geom.width);
                let blob = |cx: f64| (-((x - cx).powi(2) + (y - 5.0).powi(2)) / 0.5).exp();
                (1e-3 + blob(5.0) + blob(17.0)) as f32
            })
            .collect();
        let config = LookaheadConfig {
            half_distance_m: 10.0,
            ..Default::default()
        };
        let la = Lookahead::new(config, geom, vec![true; geom.len()]);
        (
            la,
            DensityGrid::from_weights(geom, weights).unwrap_or_else(|e| panic!("{e}")),
        )
    }

    /// Dijkstra with bounds checks on the unpadded grid: the field the padded Dial's must equal.
    fn reference_field(w: usize, h: usize, passable: &[bool], target: usize) -> Vec<u32> {
        use std::cmp::Reverse;
        let mut dist = vec![FAR; w * h];
        let mut heap = std::collections::BinaryHeap::from([Reverse((0u32, target))]);
        dist[target] = 0;
        while let Some(Reverse((d, i))) = heap.pop() {
            if d > dist[i] {
                continue;
            }
            let (c, r) = ((i % w) as i64, (i / w) as i64);
            for dr in -1..=1i64 {
                for dc in -1..=1i64 {
                    let (nc, nr) = (c + dc, r + dr);
                    if (dc, dr) == (0, 0) || nc < 0 || nr < 0 || nc >= w as i64 || nr >= h as i64 {
                        continue;
                    }
                    let j = (nr * w as i64 + nc) as usize;
                    let nd = d + if dc != 0 && dr != 0 { 3 } else { 2 };
                    if passable[j] && nd < dist[j] {
                        dist[j] = nd;
                        heap.push(Reverse((nd, j)));
                    }
                }
            }
        }
        dist
    }

    proptest::proptest! {
        #[test]
        fn the_distance_field_is_the_exact_chamfer_distance(
            w in 1usize..24,
            h in 1usize..24,
            seed in proptest::collection::vec(0u8..10, 576),
            pick in 0usize..576,
        ) {
            // About a third of the cells closed; the target is the first open cell from `pick` on.
            let passable: Vec<bool> = (0..w * h).map(|i| seed[i] >= 3).collect();
            let Some(target) = (0..w * h).map(|k| (pick + k) % (w * h)).find(|&i| passable[i]) else {
                return Ok(());
            };
            let geom = GridGeometry { width: w, height: h, resolution_m: 0.1, origin_m: [0.0, 0.0] };
            let mut la = Lookahead::new(LookaheadConfig::default(), geom, passable.clone());
            la.distance_field(target);
            let want = reference_field(w, h, &passable, target);
            for (i, &want) in want.iter().enumerate() {
                let p = (i / w + 1) * (w + 2) + i % w + 1;
                let got = if la.open[p] { la.dist[p] } else { FAR };
                proptest::prop_assert_eq!(got, want, "cell {} of {}x{}", i, w, h);
            }
        }
    }

    fn target_x(la: &Lookahead) -> f64 {
        let t = la.target.unwrap_or(0);
        la.geom.cell_center(t % la.geom.width, t / la.geom.width)[0]
    }

    #[test]
    fn a_robot_heads_for_the_nearer_of_two_equal_regions() {
        let (mut la, grid) = two_blobs();
        la.update(&grid, &Pose2::new(9.0, 5.0, 0.0));
        // Its window (2 m either side) covers the near blob.
        assert!((target_x(&la) - 5.0).abs() < 2.0, "target at x = {}", target_x(&la));
        // On an open floor the geodesic field is the straight-line distance, to the chamfer's 6%.
        let t = la.target.unwrap_or(0);
        let [tx, ty] = la.geom.cell_center(t % la.geom.width, t / la.geom.width);
        let straight = ((tx - 9.0).powi(2) + (ty - 5.0).powi(2)).sqrt();
        let d = la.distance_at(9.0, 5.0).unwrap_or(f64::NAN);
        assert!(
            (d - straight).abs() <= 0.06 * straight + 0.1,
            "distance {d}, straight {straight}"
        );
    }

    #[test]
    fn a_region_nearer_to_a_teammate_is_left_to_it() {
        let (mut la, grid) = two_blobs();
        la.others = vec![[5.0, 5.0]];
        la.update(&grid, &Pose2::new(9.0, 5.0, 0.0));
        assert!((target_x(&la) - 17.0).abs() < 2.0, "target at x = {}", target_x(&la));
        // A teammate farther from both regions than this robot changes nothing.
        la.others = vec![[1.0, 9.5]];
        la.update(&grid, &Pose2::new(9.0, 5.0, 0.0));
        assert!((target_x(&la) - 5.0).abs() < 2.0, "target at x = {}", target_x(&la));
    }
}
