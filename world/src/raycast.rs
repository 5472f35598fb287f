//! Exact grid traversal (Amanatides & Woo): every cell a ray crosses is visited, none skipped.

/// Placement of a regular grid in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin_m: [f64; 2],
}

impl GridGeometry {
    pub fn cell_center(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin_m[0] + (col as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Cell under a world point, or None outside the grid.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let fx = (x_m - self.origin_m[0]) / self.resolution_m;
        let fy = (y_m - self.origin_m[1]) / self.resolution_m;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (c, r) = (fx as usize, fy as usize);
        (c < self.width && r < self.height).then_some((c, r))
    }

    pub fn len(&self) -> usize {
        self.width * self.height
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Distance from (x, y) along `angle_rad` to the first blocked cell (or the grid edge), capped at
    /// `max_range_m`. A ray starting inside a blocked cell has range 0.
    pub fn cast(
        &self,
        blocked: impl Fn(usize, usize) -> bool,
        x_m: f64,
        y_m: f64,
        angle_rad: f64,
        max_range_m: f64,
    ) -> f64 {
        self.cast_dir(blocked, x_m, y_m, [angle_rad.cos(), angle_rad.sin()], max_range_m)
    }

    /// `cast` along a unit direction vector, for callers that step through angles without trigonometry.
    pub fn cast_dir(
        &self,
        blocked: impl Fn(usize, usize) -> bool,
        x_m: f64,
        y_m: f64,
        dir: [f64; 2],
        max_range_m: f64,
    ) -> f64 {
        let res = self.resolution_m;
        let [dx, dy] = dir;
        let gx = (x_m - self.origin_m[0]) / res;
        let gy = (y_m - self.origin_m[1]) / res;
        let (w, h) = (self.width as i64, self.height as i64);
        let (mut cx, mut cy) = (gx.floor() as i64, gy.floor() as i64);
        let inside = |cx: i64, cy: i64| cx >= 0 && cy >= 0 && cx < w && cy < h;
        if !inside(cx, cy) || blocked(cx as usize, cy as usize) {
            return 0.0;
        }
        let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
        let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
        // Distance (in cells) along the ray to the first vertical / horizontal cell boundary.
        let next_boundary = |g: f64, c: i64, d: f64| -> f64 {
            if d > 0.0 {
                (c as f64 + 1.0 - g) / d
            } else if d < 0.0 {
                (g - c as f64) / -d
            } else {
                f64::INFINITY
            }
        };
        let mut t_max_x = next_boundary(gx, cx, dx);
        let mut t_max_y = next_boundary(gy, cy, dy);
        let t_delta_x = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
        let t_delta_y = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
        let max_t = max_range_m / res;
        loop {
            let t = if t_max_x < t_max_y {
                cx += step_x;
                let t = t_max_x;
                t_max_x += t_delta_x;
                t
            } else {
                cy += step_y;
                let t = t_max_y;
                t_max_y += t_delta_y;
                t
            };
            if t >= max_t {
                return max_range_m;
            }
            if !inside(cx, cy) || blocked(cx as usize, cy as usize) {
                return t * res;
            }
        }
    }
}

/// Distance along a ray from `origin` in unit direction `dir` to a circle, if it hits it ahead.
pub fn ray_circle(origin: [f64; 2], dir: [f64; 2], center: [f64; 2], radius: f64) -> Option<f64> {
    let (ox, oy) = (origin[0] - center[0], origin[1] - center[1]);
    let b = ox * dir[0] + oy * dir[1];
    let c = ox * ox + oy * oy - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t0 = -b - s;
    if t0 >= 0.0 {
        return Some(t0);
    }
    let t1 = -b + s;
    (t1 >= 0.0).then_some(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom() -> GridGeometry {
        GridGeometry {
            width: 10,
            height: 10,
            resolution_m: 0.5,
            origin_m: [0.0, 0.0],
        }
    }

    #[test]
    fn hits_a_wall_column_at_the_hand_computed_distance() {
        // Wall in column 6 (x in [3.0, 3.5)); from x = 0.75 the ray along +x travels 2.25 m.
        let r = geom().cast(|c, _| c == 6, 0.75, 1.25, 0.0, 10.0);
        assert!((r - 2.25).abs() < 1e-9, "{r}");
        // Along -x from x = 4.2 with the wall at column 6: it ends at x = 3.5.
        let r = geom().cast(|c, _| c == 6, 4.2, 1.25, std::f64::consts::PI, 10.0);
        assert!((r - 0.7).abs() < 1e-9, "{r}");
    }

    #[test]
    fn diagonal_ray_does_not_slip_between_cells() {
        // A staircase of blocked cells on the anti-diagonal: a 45° ray must stop at it.
        let r = geom().cast(|c, r| c + r == 9, 0.25, 0.25, std::f64::consts::FRAC_PI_4, 10.0);
        assert!(r < 3.6, "{r}");
        assert!(r > 2.5, "{r}");
    }

    #[test]
    fn max_range_and_grid_edge() {
        let r = geom().cast(|_, _| false, 1.0, 1.0, 0.0, 2.0);
        assert_eq!(r, 2.0);
        let r = geom().cast(|_, _| false, 1.0, 1.0, 0.0, 100.0);
        assert!((r - 4.0).abs() < 1e-9);
        assert_eq!(geom().cast(|_, _| true, 1.0, 1.0, 0.0, 5.0), 0.0);
    }

    #[test]
    fn circle_hits() {
        let t = ray_circle([0.0, 0.0], [1.0, 0.0], [2.0, 0.0], 0.5).unwrap_or(f64::NAN);
        assert!((t - 1.5).abs() < 1e-12);
        assert!(ray_circle([0.0, 0.0], [1.0, 0.0], [2.0, 1.0], 0.5).is_none());
        assert!(ray_circle([0.0, 0.0], [-1.0, 0.0], [2.0, 0.0], 0.5).is_none());
    }
}
