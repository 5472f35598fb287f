//! Exact grid traversal (Amanatides & Woo): every cell a ray crosses is visited, none skipped.

/// Placement of a regular grid in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GridGeometry {
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin_m: [f64; 2],
}

/// Chebyshev clearance of every cell: k means every cell within k − 1 cells (in x and in y) is free,
/// cells off the grid counting as blocked; 0 for blocked cells. Two chamfer passes, exact for this
/// metric.
pub fn chebyshev_clearance(geom: &GridGeometry, blocked: impl Fn(usize, usize) -> bool) -> Vec<u16> {
    let (w, h) = (geom.width, geom.height);
    let mut d = vec![0u16; w * h];
    for r in 0..h {
        for c in 0..w {
            if !blocked(c, r) {
                let to_edge = (c + 1).min(w - c).min(r + 1).min(h - r);
                d[r * w + c] = to_edge.min(u16::MAX as usize) as u16;
            }
        }
    }
    let relax = |d: &mut [u16], i: usize, j: usize| {
        let via = d[j].saturating_add(1);
        if via < d[i] {
            d[i] = via;
        }
    };
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if c > 0 {
                relax(&mut d, i, i - 1);
            }
            if r > 0 {
                relax(&mut d, i, i - w);
                if c > 0 {
                    relax(&mut d, i, i - w - 1);
                }
                if c + 1 < w {
                    relax(&mut d, i, i - w + 1);
                }
            }
        }
    }
    for r in (0..h).rev() {
        for c in (0..w).rev() {
            let i = r * w + c;
            if c + 1 < w {
                relax(&mut d, i, i + 1);
            }
            if r + 1 < h {
                relax(&mut d, i, i + w);
                if c + 1 < w {
                    relax(&mut d, i, i + w + 1);
                }
                if c > 0 {
                    relax(&mut d, i, i + w - 1);
                }
            }
        }
    }
    d
}

/// Clearance from which `cast_dir_clear` jumps instead of stepping cell by cell.
const JUMP_CLEARANCE: u16 = 3;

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
        self.trace(blocked, None, x_m, y_m, dir, max_range_m)
    }

    /// `cast_dir` over a grid whose `clearance` (from `chebyshev_clearance` with the same `blocked`)
    /// is known: through open space the ray jumps across the free square around its cell, and steps
    /// cell by cell only near obstacles. Same first blocked cell, so the same range to rounding.
    pub fn cast_dir_clear(
        &self,
        blocked: impl Fn(usize, usize) -> bool,
        clearance: &[u16],
        x_m: f64,
        y_m: f64,
        dir: [f64; 2],
        max_range_m: f64,
    ) -> f64 {
        self.trace(blocked, Some(clearance), x_m, y_m, dir, max_range_m)
    }

    /// Cell-by-cell traversal, jumping across free squares where `clearance` is known.
    fn trace(
        &self,
        blocked: impl Fn(usize, usize) -> bool,
        clearance: Option<&[u16]>,
        x_m: f64,
        y_m: f64,
        dir: [f64; 2],
        max_range_m: f64,
    ) -> f64 {
        let res = self.resolution_m;
        let [dx, dy] = dir;
        let (gx, gy) = ((x_m - self.origin_m[0]) / res, (y_m - self.origin_m[1]) / res);
        let (w, h) = (self.width as i64, self.height as i64);
        let inside = |cx: i64, cy: i64| cx >= 0 && cy >= 0 && cx < w && cy < h;
        let max_t = max_range_m / res;
        // Travel (in cells) that keeps the ray inside the free square of a cell of clearance k,
        // from anywhere in that cell, less a hair for rounding.
        let m = dx.abs().max(dy.abs());
        let jump = |k: u16| (k as f64 - 1.0) / m - 1e-9;
        let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
        let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
        let t_delta_x = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
        let t_delta_y = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
        let clearance_at = |cx: i64, cy: i64| clearance.map_or(0, |k| k[(cy * w + cx) as usize]);
        let mut t_base = 0.0;
        'restart: loop {
            let (px, py) = (gx + t_base * dx, gy + t_base * dy);
            let (mut cx, mut cy) = (px.floor() as i64, py.floor() as i64);
            if !inside(cx, cy) || blocked(cx as usize, cy as usize) {
                return (t_base * res).min(max_range_m);
            }
            let k = clearance_at(cx, cy);
            if k >= JUMP_CLEARANCE {
                t_base += jump(k);
                if t_base >= max_t {
                    return max_range_m;
                }
                continue 'restart;
            }
            let next_boundary = |g: f64, c: i64, d: f64| -> f64 {
                if d > 0.0 {
                    (c as f64 + 1.0 - g) / d
                } else if d < 0.0 {
                    (g - c as f64) / -d
                } else {
                    f64::INFINITY
                }
            };
            let mut t_max_x = t_base + next_boundary(px, cx, dx);
            let mut t_max_y = t_base + next_boundary(py, cy, dy);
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
                let k = clearance_at(cx, cy);
                if k >= JUMP_CLEARANCE {
                    // The ray has just entered this cell: jump from here.
                    t_base = t + jump(k);
                    if t_base >= max_t {
                        return max_range_m;
                    }
                    continue 'restart;
                }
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
    fn clearance_is_the_chebyshev_distance_to_the_nearest_blocked_cell_or_edge() {
        let g = geom();
        let d = chebyshev_clearance(&g, |c, r| c == 6 && r == 4);
        let brute = |c: usize, r: usize| {
            let edge = (c + 1).min(10 - c).min(r + 1).min(10 - r);
            edge.min((c.abs_diff(6)).max(r.abs_diff(4)))
        };
        for r in 0..10 {
            for c in 0..10 {
                assert_eq!(d[r * 10 + c] as usize, brute(c, r), "cell ({c}, {r})");
            }
        }
    }

    #[test]
    fn jumping_through_open_space_finds_the_same_obstacle() {
        // A 300 x 200 map with scattered blocks and walls; thousands of rays from free cells.
        let g = GridGeometry {
            width: 300,
            height: 200,
            resolution_m: 0.05,
            origin_m: [-2.0, 1.0],
        };
        let mut next = crate::test_uniform(12345);
        let mut blocked = vec![false; g.len()];
        for _ in 0..60 {
            let (c0, r0) = ((next() * 290.0) as usize, (next() * 190.0) as usize);
            let (bw, bh) = (1 + (next() * 12.0) as usize, 1 + (next() * 12.0) as usize);
            for r in r0..(r0 + bh).min(200) {
                for c in c0..(c0 + bw).min(300) {
                    blocked[r * 300 + c] = true;
                }
            }
        }
        let is_blocked = |c: usize, r: usize| blocked[r * 300 + c];
        let clearance = chebyshev_clearance(&g, is_blocked);
        let mut jumped = 0;
        for _ in 0..5000 {
            let (x, y) = (-2.0 + next() * 15.0, 1.0 + next() * 10.0);
            let a = next() * std::f64::consts::TAU;
            // Axis-aligned rays too: they exercise the infinite boundary distances.
            let dir = if next() < 0.1 { [1.0, 0.0] } else { [a.cos(), a.sin()] };
            let max = next() * 12.0;
            let exact = g.cast_dir(is_blocked, x, y, dir, max);
            let fast = g.cast_dir_clear(is_blocked, &clearance, x, y, dir, max);
            assert!(
                (exact - fast).abs() < 1e-6,
                "from ({x}, {y}) along {dir:?}: {exact} vs {fast}"
            );
            jumped += (exact > 1.0) as usize;
        }
        assert!(jumped > 1000, "too few long rays to test the jumps: {jumped}");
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
