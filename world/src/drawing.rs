//! Drawing floor plans onto an occupancy grid: walls, doors and furniture as rectangles in metres.

use crate::map::{Cell, OccupancyMap};

/// Thickness of a wall.
pub const WALL_M: f64 = 0.15;

pub struct Canvas {
    cells: Vec<Cell>,
    w: usize,
    h: usize,
    resolution_m: f64,
}

impl Canvas {
    /// A free floor of `width_m` × `height_m` in cells of `resolution_m`.
    pub fn new(width_m: f64, height_m: f64, resolution_m: f64) -> Self {
        let (w, h) = (
            (width_m / resolution_m).round() as usize,
            (height_m / resolution_m).round() as usize,
        );
        Self {
            cells: vec![Cell::Free; w * h],
            w,
            h,
            resolution_m,
        }
    }

    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, cell: Cell) {
        let to_px = |v: f64| (v / self.resolution_m).round() as i64;
        let (c0, c1) = (to_px(x0.min(x1)).max(0), to_px(x0.max(x1)).min(self.w as i64));
        let (r0, r1) = (to_px(y0.min(y1)).max(0), to_px(y0.max(y1)).min(self.h as i64));
        for r in r0..r1 {
            for c in c0..c1 {
                self.cells[r as usize * self.w + c as usize] = cell;
            }
        }
    }

    /// The outside walls.
    pub fn outline(&mut self, width_m: f64, height_m: f64) {
        self.rect(0.0, 0.0, width_m, WALL_M, Cell::Occupied);
        self.rect(0.0, height_m - WALL_M, width_m, height_m, Cell::Occupied);
        self.rect(0.0, 0.0, WALL_M, height_m, Cell::Occupied);
        self.rect(width_m - WALL_M, 0.0, width_m, height_m, Cell::Occupied);
    }

    /// A wall from (x0, y) to (x1, y), centred on y.
    pub fn hwall(&mut self, x0: f64, x1: f64, y: f64) {
        self.rect(x0, y - WALL_M / 2.0, x1, y + WALL_M / 2.0, Cell::Occupied);
    }

    pub fn vwall(&mut self, x: f64, y0: f64, y1: f64) {
        self.rect(x - WALL_M / 2.0, y0, x + WALL_M / 2.0, y1, Cell::Occupied);
    }

    /// A door of width `w_m` centred at (x, y) in a horizontal wall.
    pub fn hdoor(&mut self, x: f64, y: f64, w_m: f64) {
        self.rect(x - w_m / 2.0, y - WALL_M, x + w_m / 2.0, y + WALL_M, Cell::Free);
    }

    pub fn vdoor(&mut self, x: f64, y: f64, w_m: f64) {
        self.rect(x - WALL_M, y - w_m / 2.0, x + WALL_M, y + w_m / 2.0, Cell::Free);
    }

    pub fn furniture(&mut self, x: f64, y: f64, w: f64, h: f64) {
        self.rect(x, y, x + w, y + h, Cell::Occupied);
    }

    pub fn into_map(self) -> OccupancyMap {
        OccupancyMap::new(self.w, self.h, self.resolution_m, [0.0, 0.0], self.cells)
    }
}
