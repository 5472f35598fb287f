//! The filter's own grid over the map: its resolution is independent of the map's, and a filter cell is
//! blocked as soon as any map pixel inside it is not free (conservative down-sampling).

use asn_world::{Cell, GridGeometry, OccupancyMap};

#[derive(Debug, Clone)]
pub struct FilterMap {
    pub geom: GridGeometry,
    blocked: Vec<bool>,
}

impl FilterMap {
    pub fn from_map(map: &OccupancyMap, resolution_m: f64) -> Self {
        let width = (map.width_m() / resolution_m).ceil() as usize;
        let height = (map.height_m() / resolution_m).ceil() as usize;
        let geom = GridGeometry {
            width,
            height,
            resolution_m,
            origin_m: map.origin_m,
        };
        let mut blocked = vec![false; width * height];
        // A pixel belongs to the filter cell its centre falls in; cells past the map's edge are blocked.
        for row in 0..map.height {
            let fy = ((row as f64 + 0.5) * map.resolution_m / resolution_m) as usize;
            for col in 0..map.width {
                if map.cell(col, row) != Cell::Free {
                    let fx = ((col as f64 + 0.5) * map.resolution_m / resolution_m) as usize;
                    blocked[fy.min(height - 1) * width + fx.min(width - 1)] = true;
                }
            }
        }
        let covered = |c: usize, r: usize| {
            ((c + 1) as f64 * resolution_m) <= map.width_m() + 1e-9
                && ((r + 1) as f64 * resolution_m) <= map.height_m() + 1e-9
        };
        for r in 0..height {
            for c in 0..width {
                if !covered(c, r) {
                    blocked[r * width + c] = true;
                }
            }
        }
        Self { geom, blocked }
    }

    /// A map built from a blocked mask directly (tests, synthetic worlds).
    pub fn from_mask(geom: GridGeometry, blocked: Vec<bool>) -> Self {
        assert_eq!(blocked.len(), geom.len());
        Self { geom, blocked }
    }

    pub fn is_blocked(&self, col: usize, row: usize) -> bool {
        self.blocked[row * self.geom.width + col]
    }

    pub fn blocked(&self) -> &[bool] {
        &self.blocked
    }

    pub fn free_count(&self) -> usize {
        self.blocked.iter().filter(|b| !**b).count()
    }

    /// Free at a world point (outside the grid is blocked).
    pub fn is_free_at(&self, x_m: f64, y_m: f64) -> bool {
        self.geom.cell_of(x_m, y_m).is_some_and(|(c, r)| !self.is_blocked(c, r))
    }

    /// `cast` along a unit direction vector.
    pub fn cast_dir(&self, x_m: f64, y_m: f64, dir: [f64; 2], max_range_m: f64) -> f64 {
        self.geom
            .cast_dir(|c, r| self.is_blocked(c, r), x_m, y_m, dir, max_range_m)
    }

    /// Clearance map: true where a disc of `radius_m` around the cell centre touches a blocked cell.
    pub fn inflate(&self, radius_m: f64) -> Vec<bool> {
        let (w, h) = (self.geom.width as i64, self.geom.height as i64);
        let rc = (radius_m / self.geom.resolution_m).ceil() as i64;
        let r2 = (radius_m / self.geom.resolution_m).powi(2);
        let mut out = self.blocked.clone();
        for r in 0..h {
            for c in 0..w {
                if !self.blocked[(r * w + c) as usize] {
                    continue;
                }
                for dr in -rc..=rc {
                    for dc in -rc..=rc {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr >= 0 && cc >= 0 && rr < h && cc < w && ((dr * dr + dc * dc) as f64) <= r2 {
                            out[(rr * w + cc) as usize] = true;
                        }
                    }
                }
            }
        }
        out
    }
}

/// The cells within `reach` of (x, y) along both axes, as an inclusive window (col0, row0, col1, row1);
/// None when the square lies off the grid. What a sensor at (x, y) can see lies inside it.
pub fn window(g: &GridGeometry, x: f64, y: f64, reach: f64) -> Option<(usize, usize, usize, usize)> {
    let to_col = |v: f64| ((v - g.origin_m[0]) / g.resolution_m).floor();
    let to_row = |v: f64| ((v - g.origin_m[1]) / g.resolution_m).floor();
    let c0 = to_col(x - reach).clamp(0.0, g.width as f64) as usize;
    let r0 = to_row(y - reach).clamp(0.0, g.height as f64) as usize;
    let c1 = (to_col(x + reach) as i64).clamp(-1, g.width as i64 - 1);
    let r1 = (to_row(y + reach) as i64).clamp(-1, g.height as i64 - 1);
    if c1 < c0 as i64 || r1 < r0 as i64 {
        return None;
    }
    Some((c0, r0, c1 as usize, r1 as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_blocked_pixel_blocks_the_filter_cell() {
        let mut cells = vec![Cell::Free; 4 * 4];
        cells[5] = Cell::Occupied; // pixel (1, 1)
        cells[10] = Cell::Unknown; // pixel (2, 2)
        let map = OccupancyMap::new(4, 4, 0.05, [0.0, 0.0], cells);
        let fm = FilterMap::from_map(&map, 0.1);
        assert_eq!((fm.geom.width, fm.geom.height), (2, 2));
        assert!(fm.is_blocked(0, 0));
        assert!(fm.is_blocked(1, 1));
        assert!(!fm.is_blocked(1, 0) && !fm.is_blocked(0, 1));
    }
}
