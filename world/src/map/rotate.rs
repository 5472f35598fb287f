//! A map whose origin has a yaw, resampled onto an axis-aligned grid of the ROS `map` frame, so that
//! every coordinate elsewhere stays in that frame.

/// An axis-aligned grid and its cells' values.
pub struct Resampled<T> {
    pub width: usize,
    pub height: usize,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin_m: [f64; 2],
    /// Row-major, rows bottom-up.
    pub cells: Vec<T>,
}

/// The grid: `width` x `height` cells, row-major, rows bottom-up, `resolution_m` a side.
pub struct Source<'a, T> {
    pub cells: &'a [T],
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
}

/// Nav2 places the corner of cell (col, row) at `origin + R(yaw) * ((col, row) * resolution)`: the
/// image turns about the origin. The new grid covers the turned image's bounding box at the same
/// resolution; each cell takes the source cell under its centre (nearest), `outside` beyond the image.
/// `None` if it would have more than `max_cells`.
pub fn resample<T: Copy>(
    src: &Source<'_, T>,
    origin_m: [f64; 2],
    yaw: f64,
    outside: T,
    max_cells: usize,
) -> Option<Resampled<T>> {
    let (width, height, resolution_m) = (src.width, src.height, src.resolution_m);
    let (sin, cos) = yaw.sin_cos();
    let (w_m, h_m) = (width as f64 * resolution_m, height as f64 * resolution_m);
    // The corners relative to the origin.
    let xs = [0.0, cos * w_m, -sin * h_m, cos * w_m - sin * h_m];
    let ys = [0.0, sin * w_m, cos * h_m, sin * w_m + cos * h_m];
    let lo = |v: &[f64; 4]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = |v: &[f64; 4]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (x0, y0) = (lo(&xs), lo(&ys));
    // A hair over a whole number of cells is rounding (a 90 degree turn leaves 1e-16), not a sliver.
    let cells = |span: f64| ((span / resolution_m - 1e-9).ceil().max(1.0)) as usize;
    let (new_w, new_h) = (cells(hi(&xs) - x0), cells(hi(&ys) - y0));
    if new_w.checked_mul(new_h).is_none_or(|n| n > max_cells) {
        return None;
    }
    let mut cells = Vec::with_capacity(new_w * new_h);
    for row in 0..new_h {
        let dy = y0 + (row as f64 + 0.5) * resolution_m;
        for col in 0..new_w {
            let dx = x0 + (col as f64 + 0.5) * resolution_m;
            // The centre in the image's own axes, in cells.
            let u = (cos * dx + sin * dy) / resolution_m;
            let v = (-sin * dx + cos * dy) / resolution_m;
            let inside = u >= 0.0 && v >= 0.0 && u < width as f64 && v < height as f64;
            cells.push(if inside {
                src.cells[v as usize * width + u as usize]
            } else {
                outside
            });
        }
    }
    Some(Resampled {
        width: new_w,
        height: new_h,
        origin_m: [origin_m[0] + x0, origin_m[1] + y0],
        cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn indices(width: usize, height: usize, cells: &[i64]) -> Source<'_, i64> {
        Source {
            cells,
            width,
            height,
            resolution_m: 0.5,
        }
    }

    #[test]
    fn a_quarter_turn_is_a_transpose_with_no_sliver() {
        let ids: Vec<i64> = (0..12).collect();
        let r = resample(&indices(4, 3, &ids), [1.0, 2.0], std::f64::consts::FRAC_PI_2, -1, 100)
            .unwrap_or_else(|| panic!("12 cells fit"));
        assert_eq!((r.width, r.height), (3, 4));
        assert!((r.origin_m[0] - (1.0 - 1.5)).abs() < 1e-12 && (r.origin_m[1] - 2.0).abs() < 1e-12);
        assert!(r.cells.iter().all(|&i| i >= 0), "a quarter turn covers its box");
        // New cell (col, row) shows source (row, height - 1 - col).
        for row in 0..4 {
            for col in 0..3 {
                assert_eq!(r.cells[row * 3 + col], ((2 - col) * 4 + row) as i64);
            }
        }
    }

    #[test]
    fn the_box_of_a_turned_map_and_its_limit() {
        let ids: Vec<i64> = (0..100).collect();
        let src = indices(10, 10, &ids);
        let eighth = std::f64::consts::FRAC_PI_4;
        let r = resample(&src, [0.0, 0.0], eighth, -1, 1000).unwrap_or_else(|| panic!("225 cells fit"));
        assert_eq!((r.width, r.height), (15, 15), "10 * sqrt(2) = 14.1 cells");
        assert_eq!(r.cells[0], -1, "a corner of the box is outside the image");
        assert!(resample(&src, [0.0, 0.0], eighth, -1, 200).is_none());
    }
}
