//! Detection likelihood p(D|x; pose) (paper Fig. 3): smooth in range and bearing, zero beyond the
//! cut-offs and behind obstacles, evaluated only on the window around the sensor.

use asn_world::Pose2;

use crate::filter_map::FilterMap;
use crate::grid::{DensityGrid, GridError};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionModel {
    /// Highest probability of detection, reached near the sensor and straight ahead.
    pub peak: f64,
    /// Range up to which the likelihood stays at its peak, then falls smoothly to zero at `range_max_m`.
    pub range_full_m: f64,
    pub range_max_m: f64,
    /// Half-angle with full likelihood, falling smoothly to zero at `bearing_max_rad`.
    pub bearing_full_rad: f64,
    pub bearing_max_rad: f64,
}

impl Default for DetectionModel {
    fn default() -> Self {
        Self {
            peak: 0.9,
            range_full_m: 1.0,
            range_max_m: 2.0,
            bearing_full_rad: 60f64.to_radians(),
            bearing_max_rad: 90f64.to_radians(),
        }
    }
}

/// 1 up to `full`, a raised-cosine fall to 0 at `max`: continuous with a continuous slope.
fn taper(x: f64, full: f64, max: f64) -> f64 {
    if x <= full {
        1.0
    } else if x >= max {
        0.0
    } else {
        0.5 * (1.0 + (std::f64::consts::PI * (x - full) / (max - full)).cos())
    }
}

/// atan2 within 1e-7 rad (a polynomial on [0, 1] and the octant symmetries), continuous like
/// atan2 itself; several times cheaper than libm's, and a footprint needs one per cell.
pub(crate) fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    // Abramowitz & Stegun 4.4.49: |error| <= 2e-8 on [0, 1].
    let c = [
        -0.333_331_452_8,
        0.199_935_508_5,
        -0.142_088_994_4,
        0.106_562_639_3,
        -0.075_289_640_0,
        0.042_909_613_8,
        -0.016_165_736_7,
        0.002_866_225_7,
    ];
    let poly = c.iter().rev().fold(0.0, |acc, &k| acc * s + k);
    let mut r = a + a * s * poly;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

/// A detection model whose numbers cannot stand for a sensor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("peak must be in (0, 1), got {0}")]
    Peak(f64),
    #[error("need 0 <= range_full_m < range_max_m, got {0} and {1}")]
    Range(f64, f64),
    #[error("need 0 <= bearing_full < bearing_max <= 180 degrees")]
    Bearing,
}

impl DetectionModel {
    pub fn validate(&self) -> Result<(), ModelError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(self.peak) && self.peak > 0.0 && self.peak < 1.0) {
            return Err(ModelError::Peak(self.peak));
        }
        if !(ok(self.range_full_m) && self.range_full_m < self.range_max_m && self.range_max_m.is_finite()) {
            return Err(ModelError::Range(self.range_full_m, self.range_max_m));
        }
        if !(ok(self.bearing_full_rad)
            && self.bearing_full_rad < self.bearing_max_rad
            && self.bearing_max_rad <= std::f64::consts::PI)
        {
            return Err(ModelError::Bearing);
        }
        Ok(())
    }

    /// Likelihood of detecting a target at `range_m`, `bearing_rad` (in the sensor frame), ignoring walls.
    pub fn likelihood(&self, range_m: f64, bearing_rad: f64) -> f64 {
        self.peak
            * taper(range_m, self.range_full_m, self.range_max_m)
            * taper(bearing_rad.abs(), self.bearing_full_rad, self.bearing_max_rad)
    }
}

/// p(D|x) on the window of cells around one sensor pose; zero outside it.
#[derive(Debug, Clone)]
pub struct Footprint {
    pub col0: usize,
    pub row0: usize,
    pub cols: usize,
    pub rows: usize,
    /// Row-major `rows x cols`, capacity for the largest window.
    values: Vec<f32>,
    /// Free range per visibility ray, from -bearing_max to +bearing_max.
    visible_m: Vec<f64>,
    ray_step_rad: f64,
    table: LikelihoodTable,
}

/// The model's tapers sampled finely, so a footprint costs no cosines.
#[derive(Debug, Clone)]
pub(crate) struct LikelihoodTable {
    pub(crate) range: Vec<f64>,
    pub(crate) bearing: Vec<f64>,
    pub(crate) range_step: f64,
    pub(crate) bearing_step: f64,
    pub(crate) peak: f64,
}

pub(crate) const TABLE_LEN: usize = 2048;

/// Table `t` at fractional index `x`, linearly interpolated and clamped to the ends.
pub(crate) fn lerp(t: &[f64], x: f64) -> f64 {
    let i = (x.max(0.0) as usize).min(TABLE_LEN - 2);
    let f = (x - i as f64).clamp(0.0, 1.0);
    t[i] + f * (t[i + 1] - t[i])
}

impl LikelihoodTable {
    pub(crate) fn new(m: &DetectionModel) -> Self {
        let range_step = m.range_max_m / (TABLE_LEN - 1) as f64;
        let bearing_step = m.bearing_max_rad / (TABLE_LEN - 1) as f64;
        Self {
            range: (0..TABLE_LEN)
                .map(|i| taper(i as f64 * range_step, m.range_full_m, m.range_max_m))
                .collect(),
            bearing: (0..TABLE_LEN)
                .map(|i| taper(i as f64 * bearing_step, m.bearing_full_rad, m.bearing_max_rad))
                .collect(),
            range_step,
            bearing_step,
            peak: m.peak,
        }
    }

    /// Linear interpolation in both tables: within 1e-6 of the model, and continuous like it.
    fn likelihood(&self, range_m: f64, bearing_rad: f64) -> f64 {
        self.peak
            * lerp(&self.range, range_m / self.range_step)
            * lerp(&self.bearing, bearing_rad.abs() / self.bearing_step)
    }
}

impl Footprint {
    /// Allocates for the largest window the model can touch on this map.
    pub fn new(model: &DetectionModel, map: &FilterMap) -> Self {
        let side = 2 * (model.range_max_m / map.geom.resolution_m).ceil() as usize + 3;
        // Rays half a cell apart at the far edge, so no cell falls between two rays.
        let ray_step_rad = 0.5 * map.geom.resolution_m / model.range_max_m;
        let rays = (2.0 * model.bearing_max_rad / ray_step_rad).ceil() as usize + 1;
        Self {
            col0: 0,
            row0: 0,
            cols: 0,
            rows: 0,
            values: vec![0.0; side * side],
            visible_m: vec![0.0; rays],
            ray_step_rad,
            table: LikelihoodTable::new(model),
        }
    }

    pub fn values(&self) -> &[f32] {
        &self.values[..self.cols * self.rows]
    }

    /// Fills the window for a sensor at `pose`; cells hidden behind blocked cells get zero.
    pub fn compute(&mut self, model: &DetectionModel, map: &FilterMap, pose: &Pose2) {
        let g = map.geom;
        let (x, y, th) = (pose.x_m, pose.y_m, pose.heading_rad);
        // Step the ray direction by a fixed rotation: no trigonometry per ray.
        let first = th - model.bearing_max_rad;
        let (mut dc, mut ds) = (first.cos(), first.sin());
        let (rc, rs) = (self.ray_step_rad.cos(), self.ray_step_rad.sin());
        for v in self.visible_m.iter_mut() {
            *v = map.cast_dir(x, y, [dc, ds], model.range_max_m);
            (dc, ds) = (dc * rc - ds * rs, ds * rc + dc * rs);
        }
        let Some((c0, r0, c1, r1)) = crate::filter_map::window(&g, x, y, model.range_max_m) else {
            (self.cols, self.rows) = (0, 0);
            return;
        };
        (self.col0, self.row0) = (c0, r0);
        self.cols = c1 - c0 + 1;
        self.rows = r1 - r0 + 1;
        let (cols, rows) = (self.cols, self.rows);
        let (ch, sh) = (th.cos(), th.sin());
        let r_max2 = model.range_max_m * model.range_max_m;
        let cos_fov = model.bearing_max_rad.cos();
        for wr in 0..rows {
            for wc in 0..cols {
                let (col, row) = (c0 + wc, r0 + wr);
                let [cx, cy] = g.cell_center(col, row);
                let (dx, dy) = (cx - x, cy - y);
                let r2 = dx * dx + dy * dy;
                // Cheap rejections first: outside the range disc, behind the field of view, a wall cell.
                let ahead = dx * ch + dy * sh;
                let mut p = 0.0;
                if r2 < r_max2 && ahead > cos_fov * r2.sqrt() && !map.is_blocked(col, row) {
                    let range = r2.sqrt();
                    let bearing = fast_atan2(dy * ch - dx * sh, ahead);
                    let ray = ((bearing + model.bearing_max_rad) / self.ray_step_rad + 0.5).max(0.0) as usize;
                    let free = self.visible_m[ray.min(self.visible_m.len() - 1)];
                    // The cell counts as seen when its centre lies before the first blocked cell on the ray.
                    if range <= free + 0.5 * g.resolution_m {
                        p = self.table.likelihood(range, bearing);
                    }
                }
                self.values[wr * cols + wc] = p as f32;
            }
        }
    }

    /// Σ f(x) p(D|x): the probability of detecting the target with this look (eq. 11), in volume units.
    pub fn expected_detection(&self, grid: &DensityGrid) -> f64 {
        let w = grid.geom.width;
        let cells = grid.cells();
        let mut acc = 0.0f64;
        for wr in 0..self.rows {
            let base = (self.row0 + wr) * w + self.col0;
            let row = &cells[base..base + self.cols];
            let pd = &self.values[wr * self.cols..(wr + 1) * self.cols];
            acc += row.iter().zip(pd).map(|(&f, &p)| f as f64 * p as f64).sum::<f64>();
        }
        acc * grid.volume()
    }

    /// No detection (eq. 7): f ← f (1 − p(D|x)). Returns p_k, the probability mass this look removed.
    /// With p(D) < 1 a grid with mass keeps some; an error means the grid was already broken.
    pub fn apply_no_detection(&self, grid: &mut DensityGrid) -> Result<f64, GridError> {
        let q_before = grid.volume();
        let w = grid.geom.width;
        let cells = grid.cells_mut();
        for wr in 0..self.rows {
            let base = (self.row0 + wr) * w + self.col0;
            let row = &mut cells[base..base + self.cols];
            let pd = &self.values[wr * self.cols..(wr + 1) * self.cols];
            row.iter_mut().zip(pd).for_each(|(f, &p)| *f *= 1.0 - p);
        }
        grid.renormalise()?;
        // Each cell only shrank, so Q cannot grow; clamp the rounding of the f64 sums.
        if grid.volume() > q_before {
            grid.set_volume(q_before);
        }
        Ok(q_before - grid.volume())
    }

    /// Detection: the normalised posterior f ∝ f p(D|x); zero outside the window. Q is kept. A
    /// detection where the estimate holds no mass in view (or less than f32 can renormalise) cannot
    /// be fused: the grid is left as it was and the error says so.
    pub fn apply_detection(&self, grid: &mut DensityGrid) -> Result<(), GridError> {
        // The cells' sum as `renormalise` will take it, looked at before they change: below twice
        // f32's smallest normal it would refuse them with the grid already cut to the window.
        let w = grid.geom.width;
        let kept: f64 = (0..self.rows)
            .map(|wr| {
                let row = &grid.cells()[(self.row0 + wr) * w + self.col0..][..self.cols];
                let pd = &self.values[wr * self.cols..(wr + 1) * self.cols];
                row.iter().zip(pd).map(|(&f, &p)| (f * p) as f64).sum::<f64>()
            })
            .sum();
        let volume = grid.volume();
        if volume.is_nan() || volume <= 0.0 || kept.is_nan() || kept < 2.0 * f32::MIN_POSITIVE as f64 {
            return Err(GridError::NoMass);
        }
        let (rows, cols, row0, col0) = (self.rows, self.cols, self.row0, self.col0);
        let cells = grid.cells_mut();
        for (i, f) in cells.iter_mut().enumerate() {
            let (r, c) = (i / w, i % w);
            let inside = r >= row0 && r < row0 + rows && c >= col0 && c < col0 + cols;
            *f = if inside {
                *f * self.values[(r - row0) * cols + (c - col0)]
            } else {
                0.0
            };
        }
        grid.renormalise()?;
        grid.set_volume(volume);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;

    #[test]
    fn smooth_and_bounded() {
        let m = DetectionModel::default();
        assert!(m.validate().is_ok());
        assert!((m.likelihood(0.5, 0.0) - 0.9).abs() < 1e-12);
        assert_eq!(m.likelihood(2.0, 0.0), 0.0);
        assert_eq!(m.likelihood(1.0, 90f64.to_radians()), 0.0);
        // No steps: neighbouring samples differ little everywhere.
        let mut prev = m.likelihood(0.0, 0.0);
        for i in 1..=2000 {
            let v = m.likelihood(i as f64 * 0.001, 0.3);
            assert!((v - prev).abs() < 0.003);
            prev = v;
        }
    }

    #[test]
    fn the_table_matches_the_model() {
        let m = DetectionModel::default();
        let t = LikelihoodTable::new(&m);
        for i in 0..400 {
            let (r, b) = (i as f64 * 0.0051, (i as f64 * 0.37).sin() * 1.6);
            assert!((t.likelihood(r, b) - m.likelihood(r, b)).abs() < 1e-5, "r {r} b {b}");
        }
    }

    #[test]
    fn fast_atan2_is_close_everywhere() {
        for i in 0..10_000 {
            let a = i as f64 * 0.000_7 - 3.5;
            for r in [1e-3, 1.0, 7.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                assert!((fast_atan2(y, x) - y.atan2(x)).abs() < 1e-7, "angle {a}");
            }
        }
    }

    #[test]
    fn cells_behind_a_wall_are_not_seen() {
        let n = 60;
        let mut blocked = vec![false; n * n];
        for r in 0..n {
            blocked[r * n + 35] = true;
        }
        let geom = GridGeometry {
            width: n,
            height: n,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let map = FilterMap::from_mask(geom, blocked);
        let m = DetectionModel::default();
        let mut fp = Footprint::new(&m, &map);
        fp.compute(&m, &map, &Pose2::new(3.0, 3.0, 0.0));
        let at = |x: f64, y: f64| {
            let (c, r) = geom.cell_of(x, y).unwrap_or((0, 0));
            fp.values()[(r - fp.row0) * fp.cols + (c - fp.col0)]
        };
        assert!(at(3.3, 3.0) > 0.8);
        assert_eq!(at(3.7, 3.0), 0.0, "behind the wall");
        assert_eq!(at(2.5, 3.0), 0.0, "behind the sensor");
    }

    #[test]
    fn a_detection_where_the_estimate_holds_almost_no_mass_leaves_it_as_it_was() {
        let n = 60;
        let geom = GridGeometry {
            width: n,
            height: n,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let map = FilterMap::from_mask(geom, vec![false; n * n]);
        let m = DetectionModel::default();
        let mut fp = Footprint::new(&m, &map);
        fp.compute(&m, &map, &Pose2::new(3.0, 3.0, 0.0));
        // The mass far away in a corner; where the robot looks, f32 subnormals (1e-43 a cell).
        let mut cells = vec![1e-43f32; n * n];
        cells[0] = 1.0;
        let mut grid = DensityGrid::from_parts(geom, cells, 0.5);
        let before = grid.clone();
        assert!(fp.expected_detection(&grid) > 0.0, "some mass is seen");
        assert_eq!(fp.apply_detection(&mut grid), Err(GridError::NoMass));
        assert!(grid == before, "the grid was changed");
        // With mass in view the same look is fused.
        let mut cells = vec![1e-3f32; n * n];
        cells[0] = 1.0;
        let mut grid = DensityGrid::from_parts(geom, cells, 0.5);
        assert_eq!(fp.apply_detection(&mut grid), Ok(()));
        assert_eq!(grid.volume(), 0.5);
    }
}
