//! Eq. 11 for every candidate heading at once. After one step, the arcs of all heading rates end
//! within V δt sin(u_max δt / 2) of each other (2.6 cm for the paper's robots, a quarter of a filter
//! cell), so the planner looks from one position: the straight arc's end. From there the range taper
//! and visibility of each cell are computed once per cycle, and only the bearing taper depends on the
//! candidate's heading: scoring a heading is one pass over the cells in range, no ray casting.

use asn_world::Pose2;

use crate::detection::{DetectionModel, LikelihoodTable, fast_atan2, lerp};
use crate::filter_map::FilterMap;
use crate::grid::DensityGrid;

pub struct HeadingSweep {
    /// World bearing from the sensor of each cell in range and in view, and f(x) times its range taper.
    bearing: Vec<f32>,
    weight: Vec<f32>,
    len: usize,
    /// f's volume times the peak: turns Σ weight · taper into detection probability in volume units.
    scale: f64,
    visible_m: Vec<f64>,
    ray_step_rad: f64,
    table: LikelihoodTable,
}

impl HeadingSweep {
    /// Allocates for the largest window the model can touch on this map.
    pub fn new(model: &DetectionModel, map: &FilterMap) -> Self {
        let side = 2 * (model.range_max_m / map.geom.resolution_m).ceil() as usize + 3;
        let ray_step_rad = 0.5 * map.geom.resolution_m / model.range_max_m;
        let rays = (2.0 * std::f64::consts::PI / ray_step_rad).ceil() as usize + 1;
        Self {
            bearing: vec![0.0; side * side],
            weight: vec![0.0; side * side],
            len: 0,
            scale: 0.0,
            visible_m: vec![0.0; rays],
            ray_step_rad,
            table: LikelihoodTable::new(model),
        }
    }

    /// Sets up scoring of headings within `spread_rad` of `from.heading_rad`, seen from `from`'s position.
    pub fn prepare(
        &mut self,
        model: &DetectionModel,
        map: &FilterMap,
        grid: &DensityGrid,
        from: &Pose2,
        spread_rad: f64,
    ) {
        let g = map.geom;
        let (x, y, th) = (from.x_m, from.y_m, from.heading_rad);
        let half = (model.bearing_max_rad + spread_rad).min(std::f64::consts::PI);
        let rays = ((2.0 * half / self.ray_step_rad).ceil() as usize + 1).min(self.visible_m.len());
        let first = th - half;
        let (mut dc, mut ds) = (first.cos(), first.sin());
        let (rc, rs) = (self.ray_step_rad.cos(), self.ray_step_rad.sin());
        for v in &mut self.visible_m[..rays] {
            *v = map.cast_dir(x, y, [dc, ds], model.range_max_m);
            (dc, ds) = (dc * rc - ds * rs, ds * rc + dc * rs);
        }
        let reach = model.range_max_m;
        self.len = 0;
        self.scale = self.table.peak * grid.volume();
        let Some((c0, r0, c1, r1)) = crate::filter_map::window(&g, x, y, reach) else {
            return;
        };
        let (ch, sh) = (th.cos(), th.sin());
        let cos_half = half.cos();
        let r_max2 = reach * reach;
        let inv_ray = 1.0 / self.ray_step_rad;
        let inv_range = 1.0 / self.table.range_step;
        let cells = grid.cells();
        for row in r0..=r1 {
            for col in c0..=c1 {
                let f = cells[row * g.width + col];
                if f <= 0.0 || map.is_blocked(col, row) {
                    continue;
                }
                let [cx, cy] = g.cell_center(col, row);
                let (dx, dy) = (cx - x, cy - y);
                let r2 = dx * dx + dy * dy;
                let ahead = dx * ch + dy * sh;
                if r2 >= r_max2 || (half < std::f64::consts::PI && ahead <= cos_half * r2.sqrt()) {
                    continue;
                }
                let range = r2.sqrt();
                let rel = fast_atan2(dy * ch - dx * sh, ahead);
                let ray = ((rel + half) * inv_ray + 0.5).max(0.0) as usize;
                if range > self.visible_m[ray.min(rays - 1)] + 0.5 * g.resolution_m {
                    continue;
                }
                self.bearing[self.len] = (rel + th) as f32;
                self.weight[self.len] = f * lerp(&self.table.range, range * inv_range) as f32;
                self.len += 1;
            }
        }
    }

    /// Σ f(x) p(D|x) for the sensor at the prepared position facing `heading_rad` (volume units).
    pub fn utility(&self, heading_rad: f64) -> f64 {
        use std::f32::consts::{PI, TAU};
        let th = heading_rad as f32;
        let inv_step = (1.0 / self.table.bearing_step) as f32;
        let limit = (self.table.bearing.len() - 1) as f32;
        let t = &self.table.bearing;
        let mut acc = 0.0f64;
        for (&b, &w) in self.bearing[..self.len].iter().zip(&self.weight[..self.len]) {
            let mut d = b - th;
            d -= TAU * ((d + PI) / TAU).floor();
            let x = d.abs() * inv_step;
            if x < limit {
                let i = x as usize;
                let f = x - i as f32;
                acc += (w * (t[i] as f32 + f * (t[i + 1] - t[i]) as f32)) as f64;
            }
        }
        acc * self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detection::Footprint;

    #[test]
    fn matches_the_exact_footprint_from_the_same_position() {
        let map = FilterMap::from_map(&asn_world::acfr::draw(), 0.1);
        let model = DetectionModel::default();
        let weights = map
            .blocked()
            .iter()
            .enumerate()
            .map(|(i, &b)| if b { 0.0 } else { 1.0 + (i % 7) as f32 })
            .collect();
        let grid = DensityGrid::from_weights(map.geom, weights).unwrap_or_else(|e| panic!("{e}"));
        let mut sweep = HeadingSweep::new(&model, &map);
        let mut fp = Footprint::new(&model, &map);
        for (x, y, th) in [(2.0, 7.0, 0.3), (8.0, 7.0, 1.57), (6.5, 9.0, -2.9), (15.2, 7.0, 0.0)] {
            let from = Pose2::new(x, y, th);
            sweep.prepare(&model, &map, &grid, &from, 0.35);
            for dth in [-0.35, -0.1, 0.0, 0.2, 0.35] {
                fp.compute(&model, &map, &Pose2::new(x, y, th + dth));
                let exact = fp.expected_detection(&grid);
                let fast = sweep.utility(th + dth);
                // Visibility is cast along other rays, so a few cells on shadow edges may differ.
                assert!(
                    (fast - exact).abs() <= 0.005 * exact + 1e-9,
                    "at ({x}, {y}, {th}) + {dth}: {fast} vs {exact}"
                );
            }
        }
    }
}
