//! Which regions to search, in what order, by whom. The free space is cut once into regions: squares
//! of `size_m`, each split into its connected parts, so a wall through a square makes two regions.
//! Each cycle a robot weighs the regions it is nearer to than any teammate heard of (its Voronoi
//! share, in travel distance over the regions' adjacency graph) and takes the first region of the
//! best short tour over them. A tour's value is Σ mᵢ · 2^(−tᵢ / t_half): mᵢ a region's mass, tᵢ the
//! time the robot reaches it after travelling to and sweeping the regions before it. A sweep takes the
//! area that would hold the region's mass at the uniform density (at most its whole area) over the
//! sensor's width and the speed. The region the robot stands in is done once it has stayed that long,
//! until it leaves. The lookahead steers for the best box of mass inside the chosen region, and
//! eq. 11 searches on the way.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use asn_world::GridGeometry;

use crate::filter_map::FilterMap;
use crate::grid::DensityGrid;

/// A little loyalty to the current target, so that robots do not dither between two (the lookahead's
/// target cell and the region planner's region alike).
pub(crate) const LOYALTY: f64 = 1.2;

const NONE: u32 = u32::MAX;
/// Regions weighed for a tour (the best by discounted mass), and the longest tour.
const CANDIDATES: usize = 8;
pub const MAX_TOUR: usize = asn_world::scenario::MAX_TOUR_REGIONS;
/// Travel between two regions' centres is longer than the straight line by about this much.
const DETOUR: f64 = 1.3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TourModel {
    pub speed_m_s: f64,
    /// A region's value halves over the time it takes to travel this far.
    pub half_distance_m: f64,
    /// How wide a strip the sensor searches as the robot drives: the time a region takes is its
    /// mass-equivalent area over this width and the speed.
    pub sweep_width_m: f64,
    /// Time between two choices (the cycle's period).
    pub period_s: f64,
    /// Regions in a tour, 1 to `MAX_TOUR`: 1 heads for the best region by discounted mass alone.
    pub tour_regions: usize,
}

pub struct Regions {
    geom: GridGeometry,
    /// Region of each free cell; NONE on blocked cells.
    label: Vec<u32>,
    /// Per region: a passable cell to steer for (NONE when it has none), its centre, its area.
    target_cell: Vec<usize>,
    centre: Vec<[f64; 2]>,
    area_m2: Vec<f64>,
    /// Adjacency as compressed rows: region r's neighbours are `adj[adj_start[r]..adj_start[r + 1]]`.
    adj_start: Vec<usize>,
    adj: Vec<(u32, f64)>,
    pub mass: Vec<f64>,
    dist_me: Vec<f64>,
    dist_others: Vec<f64>,
    heap: BinaryHeap<Reverse<(u64, u32)>>,
    candidates: Vec<(f64, u32)>,
    /// The region chosen last cycle, kept unless another tour is clearly better.
    chosen: Option<u32>,
    /// The region the robot is in and how long it has been there: once it has stayed a sweep's
    /// time, the region is done until the robot leaves it (without this, a receding-horizon choice
    /// would start the same sweep afresh every cycle and never leave).
    here: Option<u32>,
    dwell_s: f64,
    free_area_m2: f64,
}

impl Regions {
    /// `passable`: cells a robot centre may cross; a region without one is weighed but never steered to.
    pub fn new(map: &FilterMap, passable: &[bool], size_m: f64) -> Self {
        let g = map.geom;
        let (w, h) = (g.width, g.height);
        let side = ((size_m / g.resolution_m).round() as usize).max(1);
        let free = |i: usize| !map.blocked()[i];
        let mut label = vec![NONE; g.len()];
        let mut cells_of: Vec<Vec<usize>> = Vec::new();
        let mut stack = Vec::new();
        for i in 0..g.len() {
            if !free(i) || label[i] != NONE {
                continue;
            }
            // Flood the free cells of this cell's square.
            let block = |j: usize| ((j % w) / side, (j / w) / side);
            let home = block(i);
            let id = cells_of.len() as u32;
            let mut cells = Vec::new();
            label[i] = id;
            stack.push(i);
            while let Some(j) = stack.pop() {
                cells.push(j);
                let (c, r) = (j % w, j / w);
                let mut visit = |k: usize| {
                    if free(k) && label[k] == NONE && block(k) == home {
                        label[k] = id;
                        stack.push(k);
                    }
                };
                if c > 0 {
                    visit(j - 1);
                }
                if c + 1 < w {
                    visit(j + 1);
                }
                if r > 0 {
                    visit(j - w);
                }
                if r + 1 < h {
                    visit(j + w);
                }
            }
            cells_of.push(cells);
        }
        let n = cells_of.len();
        let mut target_cell = vec![NONE as usize; n];
        let mut centre = vec![[0.0; 2]; n];
        for (r, cells) in cells_of.iter().enumerate() {
            let k = cells.len() as f64;
            let mean = cells.iter().fold([0.0, 0.0], |m, &j| {
                let p = g.cell_center(j % w, j / w);
                [m[0] + p[0] / k, m[1] + p[1] / k]
            });
            centre[r] = mean;
            // The passable cell nearest the mean; ties to the lower index.
            let mut best = f64::INFINITY;
            for &j in cells.iter().filter(|&&j| passable[j]) {
                let p = g.cell_center(j % w, j / w);
                let d = (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2);
                if d < best {
                    (best, target_cell[r]) = (d, j);
                }
            }
            if target_cell[r] != NONE as usize {
                centre[r] = g.cell_center(target_cell[r] % w, target_cell[r] / w);
            }
        }
        let mut pairs = Vec::new();
        for i in 0..g.len() {
            let a = label[i];
            if a == NONE {
                continue;
            }
            for j in [(i % w + 1 < w).then(|| i + 1), (i / w + 1 < h).then(|| i + w)]
                .into_iter()
                .flatten()
            {
                let b = label[j];
                if b != NONE && b != a {
                    pairs.push((a.min(b), a.max(b)));
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut adj_lists: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for &(a, b) in &pairs {
            let (p, q) = (centre[a as usize], centre[b as usize]);
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            adj_lists[a as usize].push((b, d));
            adj_lists[b as usize].push((a, d));
        }
        let mut adj_start = Vec::with_capacity(n + 1);
        let mut adj = Vec::with_capacity(2 * pairs.len());
        for list in &adj_lists {
            adj_start.push(adj.len());
            adj.extend_from_slice(list);
        }
        adj_start.push(adj.len());
        let edges = adj.len();
        Self {
            geom: g,
            label,
            target_cell,
            centre,
            area_m2: cells_of
                .iter()
                .map(|c| c.len() as f64 * g.resolution_m * g.resolution_m)
                .collect(),
            adj_start,
            adj,
            mass: vec![0.0; n],
            dist_me: vec![f64::INFINITY; n],
            dist_others: vec![f64::INFINITY; n],
            // Lazy deletion pushes at most once per edge relaxation, plus the sources.
            heap: BinaryHeap::with_capacity(edges + n + 1),
            candidates: Vec::with_capacity(n),
            chosen: None,
            here: None,
            dwell_s: 0.0,
            free_area_m2: map.free_count() as f64 * g.resolution_m * g.resolution_m,
        }
    }

    pub fn len(&self) -> usize {
        self.centre.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centre.is_empty()
    }

    /// The region of the free cell at a point, or of the nearest free cell within a metre.
    pub fn region_at(&self, x_m: f64, y_m: f64) -> Option<u32> {
        region_at(&self.label, self.geom, x_m, y_m)
    }

    /// The region of a cell; None on blocked cells.
    pub fn label(&self, cell: usize) -> Option<u32> {
        self.label.get(cell).copied().filter(|&l| l != NONE)
    }

    /// Travel distances from the given points to every region, the least over the points, into `out`.
    fn distances(&mut self, from: &[[f64; 2]], mine: bool) {
        let out = if mine { &mut self.dist_me } else { &mut self.dist_others };
        out.iter_mut().for_each(|d| *d = f64::INFINITY);
        self.heap.clear();
        for p in from {
            let Some(r) = region_at(&self.label, self.geom, p[0], p[1]) else {
                continue;
            };
            let c = self.centre[r as usize];
            let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt();
            if d < out[r as usize] {
                out[r as usize] = d;
                self.heap.push(Reverse((micrometres(d), r)));
            }
        }
        while let Some(Reverse((d_um, r))) = self.heap.pop() {
            let d = out[r as usize];
            if micrometres(d) != d_um {
                continue;
            }
            for &(s, step) in &self.adj[self.adj_start[r as usize]..self.adj_start[r as usize + 1]] {
                let nd = d + step * DETOUR;
                if nd < out[s as usize] {
                    out[s as usize] = nd;
                    self.heap.push(Reverse((micrometres(nd), s)));
                }
            }
        }
    }

    /// Chooses the region to head for: the first of the best tour over this robot's share.
    /// Never allocates: every buffer was sized in `new`.
    pub fn choose(&mut self, grid: &DensityGrid, me: [f64; 2], others: &[[f64; 2]], m: &TourModel) -> Option<u32> {
        self.mass.iter_mut().for_each(|v| *v = 0.0);
        for (i, &v) in grid.cells().iter().enumerate() {
            let l = self.label[i];
            if l != NONE {
                self.mass[l as usize] += v as f64;
            }
        }
        let vol = grid.volume();
        self.mass.iter_mut().for_each(|v| *v *= vol);
        let here = self.region_at(me[0], me[1]);
        if here == self.here {
            self.dwell_s += m.period_s;
        } else {
            (self.here, self.dwell_s) = (here, 0.0);
        }
        self.distances(&[me], true);
        self.distances(others, false);
        let ln2 = std::f64::consts::LN_2;
        let t_half = m.half_distance_m / m.speed_m_s;
        let discount = |t: f64| (-ln2 * t / t_half).exp();
        // What sweeping a region costs in time: the area that holds its mass at the uniform
        // density (all of it, at most).
        let free_area = self.free_area_m2;
        let search_s = |r: usize| self.area_m2[r].min(self.mass[r] * free_area) / (m.sweep_width_m * m.speed_m_s);
        self.candidates.clear();
        for r in 0..self.len() {
            let (d, d_other) = (self.dist_me[r], self.dist_others[r]);
            if !d.is_finite() || d > d_other || self.target_cell[r] == NONE as usize || self.mass[r] <= 0.0 {
                continue;
            }
            if self.here == Some(r as u32) && self.dwell_s >= search_s(r) {
                continue;
            }
            self.candidates
                .push((self.mass[r] * discount(d / m.speed_m_s), r as u32));
        }
        // The best few by discounted mass; ties to the lower region (determinism).
        self.candidates
            .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        self.candidates.truncate(CANDIDATES);
        let mut best: (f64, Option<u32>) = (0.0, None);
        let mut order = [0usize; MAX_TOUR];
        let len = m.tour_regions.clamp(1, MAX_TOUR);
        self.best_tour(&mut order, 0, len, m, &discount, &search_s, &mut best);
        self.chosen = best.1;
        best.1
    }

    /// Every tour of up to `len` distinct candidates that starts with `order[..depth]`, depth first;
    /// the best value and its first region into `best`.
    #[allow(clippy::too_many_arguments)]
    fn best_tour(
        &self,
        order: &mut [usize; MAX_TOUR],
        depth: usize,
        len: usize,
        m: &TourModel,
        discount: &impl Fn(f64) -> f64,
        search_s: &impl Fn(usize) -> f64,
        best: &mut (f64, Option<u32>),
    ) {
        for pick in 0..self.candidates.len() {
            if order[..depth].contains(&pick) {
                continue;
            }
            order[depth] = pick;
            let first = self.candidates[order[0]].1;
            let value = self.tour_value(&order[..=depth], m, discount, search_s);
            let value = if Some(first) == self.chosen {
                value * LOYALTY
            } else {
                value
            };
            if value > best.0 {
                *best = (value, Some(first));
            }
            if depth + 1 < len {
                self.best_tour(order, depth + 1, len, m, discount, search_s, best);
            }
        }
    }

    fn tour_value(
        &self,
        order: &[usize],
        m: &TourModel,
        discount: &impl Fn(f64) -> f64,
        search_s: &impl Fn(usize) -> f64,
    ) -> f64 {
        let mut t = 0.0;
        let mut value = 0.0;
        let mut at: Option<usize> = None;
        for &i in order {
            let r = self.candidates[i].1 as usize;
            t += match at {
                None => self.dist_me[r] / m.speed_m_s,
                Some(p) => {
                    let (a, b) = (self.centre[p], self.centre[r]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() * DETOUR / m.speed_m_s
                }
            };
            value += self.mass[r] * discount(t);
            t += search_s(r);
            if self.here == Some(r as u32) {
                t -= self.dwell_s;
            }
            at = Some(r);
        }
        value
    }
}

/// See `Regions::region_at`.
fn region_at(label: &[u32], g: GridGeometry, x_m: f64, y_m: f64) -> Option<u32> {
    let (c, r) = g.cell_of(x_m, y_m)?;
    let reach = (1.0 / g.resolution_m).ceil() as i64;
    let mut best = (i64::MAX, None);
    for dr in -reach..=reach {
        for dc in -reach..=reach {
            let (cc, rr) = (c as i64 + dc, r as i64 + dr);
            if cc < 0 || rr < 0 || cc >= g.width as i64 || rr >= g.height as i64 {
                continue;
            }
            let l = label[rr as usize * g.width + cc as usize];
            let d = dc * dc + dr * dr;
            if l != NONE && d < best.0 {
                best = (d, Some(l));
            }
        }
    }
    best.1
}

/// Distances as whole micrometres, for the heap's order.
fn micrometres(d: f64) -> u64 {
    (d * 1e6) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 12 m x 8 m floor of 0.1 m cells, cut at x = 6 m by a wall with a door at its top metre.
    fn floor() -> FilterMap {
        let geom = GridGeometry {
            width: 120,
            height: 80,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let blocked = (0..geom.len())
            .map(|i| {
                let (c, r) = (i % geom.width, i / geom.width);
                (59..=60).contains(&c) && r < 70
            })
            .collect();
        FilterMap::from_mask(geom, blocked)
    }

    fn model() -> TourModel {
        TourModel {
            speed_m_s: 0.15,
            half_distance_m: 10.0,
            sweep_width_m: 4.0,
            period_s: 1.0,
            tour_regions: 1,
        }
    }

    /// Mass `heavy` times denser east of the wall than west of it.
    fn grid(map: &FilterMap, heavy: f32) -> DensityGrid {
        let w = map.geom.width;
        let weights = (0..map.geom.len())
            .map(|i| match (map.blocked()[i], i % w > 60) {
                (true, _) => 0.0,
                (false, true) => heavy,
                (false, false) => 1.0,
            })
            .collect();
        DensityGrid::from_weights(map.geom, weights).unwrap_or_else(|e| panic!("{e}"))
    }

    fn neighbours(regions: &Regions, r: Option<u32>) -> Vec<u32> {
        let r = r.unwrap_or(NONE) as usize;
        regions.adj[regions.adj_start[r]..regions.adj_start[r + 1]]
            .iter()
            .map(|&(s, _)| s)
            .collect()
    }

    #[test]
    fn squares_cut_by_walls_make_regions_joined_where_open() {
        let map = floor();
        let regions = Regions::new(&map, &vec![true; map.geom.len()], 4.0);
        // Six 4 m squares; the wall splits the lower middle one, whose halves the door does not join.
        assert_eq!(regions.len(), 7);
        let (west, east) = (regions.region_at(5.0, 2.0), regions.region_at(7.0, 2.0));
        assert!(west.is_some() && east.is_some() && west != east);
        assert!(!neighbours(&regions, west).contains(&east.unwrap_or(NONE)));
        // Each half meets the square above it, which the door holds together.
        let above = regions.region_at(6.0, 7.5);
        assert_eq!(regions.region_at(5.0, 5.0), above);
        assert_eq!(regions.region_at(7.0, 5.0), above);
        for half in [west, east] {
            assert!(neighbours(&regions, half).contains(&above.unwrap_or(NONE)));
        }
        let total: f64 = regions.area_m2.iter().sum();
        let free = map.free_count() as f64 * 0.01;
        assert!((total - free).abs() < 1e-6, "{total} vs {free}");
    }

    #[test]
    fn a_robot_heads_for_heavy_regions_unless_a_teammate_is_nearer_to_them() {
        let map = floor();
        let g = grid(&map, 20.0);
        let density = |regions: &Regions, r: Option<u32>| {
            let r = r.unwrap_or(0) as usize;
            regions.mass[r] / regions.area_m2[r]
        };
        let me = [1.0, 2.0];
        let mut regions = Regions::new(&map, &vec![true; map.geom.len()], 4.0);
        let light = density(&regions, regions.region_at(me[0], me[1]));
        let chosen = regions.choose(&g, me, &[], &model());
        let light = light.max(density(&regions, regions.region_at(me[0], me[1])));
        assert!(density(&regions, chosen) > 5.0 * light, "chose {chosen:?}");
        // A tour of three sweeps the light square it stands in first: with little mass left in it
        // its sweep is short, and delays the heavy squares little.
        let mut regions = Regions::new(&map, &vec![true; map.geom.len()], 4.0);
        let tour = TourModel {
            tour_regions: 3,
            ..model()
        };
        assert_eq!(regions.choose(&g, me, &[], &tour), regions.region_at(me[0], me[1]));
        // A teammate in the east has the east to itself: this robot keeps to its own side.
        let mut regions = Regions::new(&map, &vec![true; map.geom.len()], 4.0);
        let other = [10.0, 4.0];
        let chosen = regions.choose(&g, me, &[other], &model());
        let [x, y] = regions.centre[chosen.unwrap_or(0) as usize];
        let d = |p: [f64; 2]| ((x - p[0]).powi(2) + (y - p[1]).powi(2)).sqrt();
        assert!(chosen.is_some() && d(me) < d(other), "chose a region at ({x}, {y})");
    }

    #[test]
    fn a_robot_sweeps_where_it_is_then_moves_on() {
        let map = floor();
        let mut regions = Regions::new(&map, &vec![true; map.geom.len()], 4.0);
        // Even mass: the square it stands in comes first, for about its sweep's time.
        let g = grid(&map, 1.0);
        let me = [2.0, 2.0];
        let here = regions.region_at(me[0], me[1]);
        let sweep_s = regions.area_m2[here.unwrap_or(0) as usize] / (4.0 * 0.15);
        let mut stayed = 0;
        for _ in 0..200 {
            if regions.choose(&g, me, &[], &model()) != here {
                break;
            }
            stayed += 1;
        }
        assert!(
            (stayed as f64 - sweep_s).abs() <= 1.0,
            "stayed {stayed} cycles for a {sweep_s:.0} s sweep"
        );
    }
}
