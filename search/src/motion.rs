//! Constrained random-walk prediction (eq. 1).
//!
//! The target's zero-mean Gaussian walk (σ per axis) is separable, so the transition is two 1-D passes,
//! along rows then along columns. In a pass, mass from a free cell spreads with a sampled Gaussian only
//! over the run of free cells that contains it, renormalised over that run: no mass reaches a blocked
//! cell, none jumps through a wall (even one cell thick), and mass is conserved. In open space the
//! product of the passes is the 2-D Gaussian kernel itself.
//!
//! A pass is a diagonal scaling (each source's 1 / kept kernel mass) followed by a plain convolution
//! inside each run, so it runs as a short fixed-tap loop the compiler vectorises; the column pass runs
//! on a transposed copy so that both passes stream through memory. `tabulated` holds the same operator
//! as explicit sparse matrices (faer), the independent reference that the monitor's centralized filter
//! uses. Choice and measured error: ARCHITECTURE.md.

pub mod tabulated;

use crate::filter_map::FilterMap;
use crate::grid::{DensityGrid, sum_f64};

pub use tabulated::TabulatedMotion;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomWalk {
    pub sigma_m_s: f64,
    pub dt_s: f64,
}

/// The motion model cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error("motion model: the target's step must be a positive number of cells, got {0}")]
    NoSpread(f64),
    #[error("motion model: cannot build the transition matrices: {0}")]
    Matrix(String),
}

/// The sampled kernel g(d), d = 0..=radius, radius 3.5σ (the tails beyond hold 5e-4 of the mass).
pub(crate) fn kernel(map: &FilterMap, walk: RandomWalk) -> Result<(Vec<f64>, f64), MotionError> {
    let sigma_cells = walk.sigma_m_s * walk.dt_s / map.geom.resolution_m;
    if !(sigma_cells.is_finite() && sigma_cells > 0.0) {
        return Err(MotionError::NoSpread(sigma_cells));
    }
    let radius = (3.5 * sigma_cells).ceil() as usize;
    let k = (0..=radius)
        .map(|d| (-0.5 * (d as f64 / sigma_cells).powi(2)).exp())
        .collect();
    Ok((k, sigma_cells))
}

/// Free runs of the lines of one pass, and the per-source scaling that keeps each run's mass.
struct Pass {
    /// `[start, end)` flat indices in the pass's layout, in increasing order.
    runs: Vec<(u32, u32)>,
    inv_kept: Vec<f32>,
}

impl Pass {
    /// `lines` lines of `len` cells; `blocked(line, k)` for cell k of a line.
    fn new(len: usize, lines: usize, kernel: &[f64], blocked: impl Fn(usize, usize) -> bool) -> Self {
        let radius = kernel.len() - 1;
        let mut runs = Vec::new();
        let mut inv_kept = vec![0.0; len * lines];
        for line in 0..lines {
            let mut k = 0;
            while k < len {
                if blocked(line, k) {
                    k += 1;
                    continue;
                }
                let start = k;
                while k < len && !blocked(line, k) {
                    k += 1;
                }
                for src in start..k {
                    let lo = src.saturating_sub(radius).max(start);
                    let hi = (src + radius).min(k - 1);
                    let kept: f64 = (lo..=hi).map(|t| kernel[t.abs_diff(src)]).sum();
                    inv_kept[line * len + src] = (1.0 / kept) as f32;
                }
                runs.push(((line * len + start) as u32, (line * len + k) as u32));
            }
        }
        Self { runs, inv_kept }
    }

    /// One pass in place; blocked cells come out zero whatever they held.
    fn apply(&self, data: &mut [f32], taps: &[f32], pad: &mut [f32], avx2: bool) {
        self.apply_from(None, data, taps, pad, avx2)
    }

    /// One pass from `src` (or from `data` itself) into `data`.
    fn apply_from(&self, src: Option<&[f32]>, data: &mut [f32], taps: &[f32], pad: &mut [f32], avx2: bool) {
        let r = taps.len() / 2;
        let mut next = 0;
        for &(a, b) in &self.runs {
            let (a, b) = (a as usize, b as usize);
            data[next..a].fill(0.0);
            next = b;
            let n = b - a;
            let scale = &self.inv_kept[a..b];
            let src = match src {
                Some(s) => &s[a..b],
                None => &data[a..b],
            };
            let (lead, rest) = pad.split_at_mut(r);
            let (body, rest) = rest.split_at_mut(n);
            lead.fill(0.0);
            rest[..r + BLOCK_AVX2].fill(0.0);
            body.iter_mut()
                .zip(src.iter().zip(scale))
                .for_each(|(p, (&v, &s))| *p = v * s);
            convolve(pad, taps, &mut data[a..b], avx2);
        }
        data[next..].fill(0.0);
    }
}

/// Outputs computed together: enough independent sums to hide the adder's latency, few enough that
/// short runs waste little (64 with AVX2 measured no faster on the office map).
const BLOCK: usize = 32;
const BLOCK_AVX2: usize = 32;

/// `out[j] = Σ_k taps[k] pad[j + k]` (taps symmetric about the centre) in blocks of `B` outputs
/// held in registers across the taps.
/// `pad` extends at least `B` zeros past the last tap of the last output.
#[inline(always)]
fn convolve_in<const B: usize>(pad: &[f32], taps: &[f32], out: &mut [f32]) {
    let n = out.len();
    let r = taps.len() / 2;
    // Taps farther than the run is long only ever meet the zero padding.
    let reach = r.min(n - 1);
    // The kernel is symmetric: one product per pair of taps at ±d.
    let half = &taps[r..=r + reach];
    let pad = &pad[r - reach..];
    for (jb, chunk) in out.chunks_mut(B).enumerate() {
        let j = jb * B + reach;
        let mut acc = [0.0f32; B];
        let centre = &pad[j..j + B];
        for l in 0..B {
            acc[l] = half[0] * centre[l];
        }
        for (d, &t) in half.iter().enumerate().skip(1) {
            let (lo, hi) = (&pad[j - d..j - d + B], &pad[j + d..j + d + B]);
            for l in 0..B {
                acc[l] += t * (lo[l] + hi[l]);
            }
        }
        chunk.copy_from_slice(&acc[..chunk.len()]);
    }
}

/// The same code compiled for AVX2: twice the lanes. Without FMA, so results are bit-identical to the
/// baseline build.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn convolve_avx2(pad: &[f32], taps: &[f32], out: &mut [f32]) {
    convolve_in::<BLOCK_AVX2>(pad, taps, out)
}

fn convolve(pad: &[f32], taps: &[f32], out: &mut [f32], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is only true when the CPU reported the feature (see `MotionModel::new`).
        return unsafe { convolve_avx2(pad, taps, out) };
    }
    let _ = avx2;
    convolve_in::<BLOCK>(pad, taps, out)
}

pub struct MotionModel {
    width: usize,
    height: usize,
    /// The full symmetric kernel, 2 radius + 1 taps.
    taps: Vec<f32>,
    rows: Pass,
    /// Runs of the columns, indexed in the transposed layout.
    cols: Pass,
    pub sigma_cells: f64,
    avx2: bool,
}

/// Buffers a prediction needs besides the grid; one per caller, reused every cycle.
pub struct MotionScratch {
    transposed: Vec<f32>,
    pad: Vec<f32>,
}

impl MotionModel {
    pub fn new(map: &FilterMap, walk: RandomWalk) -> Result<Self, MotionError> {
        let (kernel, sigma_cells) = kernel(map, walk)?;
        let (w, h) = (map.geom.width, map.geom.height);
        let radius = kernel.len() - 1;
        let taps = (0..=2 * radius).map(|i| kernel[i.abs_diff(radius)] as f32).collect();
        let b = map.blocked();
        Ok(Self {
            width: w,
            height: h,
            taps,
            rows: Pass::new(w, h, &kernel, |line, k| b[line * w + k]),
            cols: Pass::new(h, w, &kernel, |line, k| b[k * w + line]),
            sigma_cells,
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            avx2: false,
        })
    }

    pub fn scratch(&self) -> MotionScratch {
        let line = self.width.max(self.height) + self.taps.len() + 2 * BLOCK_AVX2;
        MotionScratch {
            transposed: vec![0.0; self.width * self.height],
            pad: vec![0.0; line],
        }
    }

    /// Predicts `grid` one step in place.
    pub fn predict(&self, grid: &mut DensityGrid, scratch: &mut MotionScratch) {
        self.apply(grid.cells_mut(), scratch);
        self.normalise(grid);
    }

    fn normalise(&self, grid: &mut DensityGrid) {
        let s = sum_f64(grid.cells());
        if s > 0.0 {
            // Only rounding separates s from one: the mass itself is conserved by the transition.
            let inv = (1.0 / s) as f32;
            grid.cells_mut().iter_mut().for_each(|v| *v *= inv);
        }
    }

    /// Predicts `src` (cells of a grid of this map, e.g. a message read in place from shared
    /// memory) one step into `grid`, with `volume` as its volume: no copy of `src` first.
    pub fn predict_from(&self, src: &[f32], volume: f64, grid: &mut DensityGrid, scratch: &mut MotionScratch) {
        self.apply_from(Some(src), grid.cells_mut(), scratch);
        grid.set_volume(volume);
        self.normalise(grid);
    }

    /// The raw transition in place: rows, then columns on a transposed copy.
    pub fn apply(&self, cells: &mut [f32], scratch: &mut MotionScratch) {
        self.apply_from(None, cells, scratch)
    }

    fn apply_from(&self, src: Option<&[f32]>, cells: &mut [f32], scratch: &mut MotionScratch) {
        let (w, h) = (self.width, self.height);
        self.rows
            .apply_from(src, cells, &self.taps, &mut scratch.pad, self.avx2);
        transpose(cells, w, h, &mut scratch.transposed, self.avx2);
        self.cols
            .apply(&mut scratch.transposed, &self.taps, &mut scratch.pad, self.avx2);
        transpose(&scratch.transposed, h, w, cells, self.avx2);
    }
}

/// `src` is `rows x cols` row-major; `dst` becomes its transpose. Tiled so both sides stay in cache.
fn transpose(src: &[f32], cols: usize, rows: usize, dst: &mut [f32], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is only true when the CPU reported the feature (see `MotionModel::new`).
        return unsafe { transpose_avx2(src, cols, rows, dst) };
    }
    let _ = avx2;
    transpose_tiles(src, cols, rows, dst, 0, 0)
}

/// The scalar transpose of the rows from `r_from` on, and of the columns from `c_from` on above them.
fn transpose_tiles(src: &[f32], cols: usize, rows: usize, dst: &mut [f32], r_from: usize, c_from: usize) {
    const T: usize = 16;
    let mut tiles = |rs: std::ops::Range<usize>, cs: std::ops::Range<usize>| {
        for r0 in rs.clone().step_by(T) {
            for c0 in cs.clone().step_by(T) {
                for r in r0..(r0 + T).min(rs.end) {
                    for c in c0..(c0 + T).min(cs.end) {
                        dst[c * rows + r] = src[r * cols + c];
                    }
                }
            }
        }
    };
    tiles(r_from..rows, 0..cols);
    tiles(0..r_from, c_from..cols);
}

/// 8 x 8 blocks in registers (a pure data move, so the bits equal the scalar version's); the
/// ragged edges go through the scalar loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn transpose_avx2(src: &[f32], cols: usize, rows: usize, dst: &mut [f32]) {
    use std::arch::x86_64::*;
    assert!(src.len() >= rows * cols && dst.len() >= rows * cols);
    let (rb, cb) = (rows / 8 * 8, cols / 8 * 8);
    for r0 in (0..rb).step_by(8) {
        for c0 in (0..cb).step_by(8) {
            // SAFETY: rows r0..r0+8 and columns c0..c0+8 lie inside both slices (asserted above).
            unsafe {
                let row = |i: usize| _mm256_loadu_ps(src.as_ptr().add((r0 + i) * cols + c0));
                let (a0, a1, a2, a3, a4, a5, a6, a7) = (row(0), row(1), row(2), row(3), row(4), row(5), row(6), row(7));
                let (b0, b1) = (_mm256_unpacklo_ps(a0, a1), _mm256_unpackhi_ps(a0, a1));
                let (b2, b3) = (_mm256_unpacklo_ps(a2, a3), _mm256_unpackhi_ps(a2, a3));
                let (b4, b5) = (_mm256_unpacklo_ps(a4, a5), _mm256_unpackhi_ps(a4, a5));
                let (b6, b7) = (_mm256_unpacklo_ps(a6, a7), _mm256_unpackhi_ps(a6, a7));
                let c0_ = _mm256_shuffle_ps::<0x44>(b0, b2);
                let c1_ = _mm256_shuffle_ps::<0xEE>(b0, b2);
                let c2_ = _mm256_shuffle_ps::<0x44>(b1, b3);
                let c3_ = _mm256_shuffle_ps::<0xEE>(b1, b3);
                let c4_ = _mm256_shuffle_ps::<0x44>(b4, b6);
                let c5_ = _mm256_shuffle_ps::<0xEE>(b4, b6);
                let c6_ = _mm256_shuffle_ps::<0x44>(b5, b7);
                let c7_ = _mm256_shuffle_ps::<0xEE>(b5, b7);
                let out = [
                    _mm256_permute2f128_ps::<0x20>(c0_, c4_),
                    _mm256_permute2f128_ps::<0x20>(c1_, c5_),
                    _mm256_permute2f128_ps::<0x20>(c2_, c6_),
                    _mm256_permute2f128_ps::<0x20>(c3_, c7_),
                    _mm256_permute2f128_ps::<0x31>(c0_, c4_),
                    _mm256_permute2f128_ps::<0x31>(c1_, c5_),
                    _mm256_permute2f128_ps::<0x31>(c2_, c6_),
                    _mm256_permute2f128_ps::<0x31>(c3_, c7_),
                ];
                for (i, v) in out.into_iter().enumerate() {
                    _mm256_storeu_ps(dst.as_mut_ptr().add((c0 + i) * rows + r0), v);
                }
            }
        }
    }
    transpose_tiles(src, cols, rows, dst, rb, cb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;

    fn geom(w: usize, h: usize) -> GridGeometry {
        GridGeometry {
            width: w,
            height: h,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        }
    }

    const WALK: RandomWalk = RandomWalk {
        sigma_m_s: 0.35,
        dt_s: 1.0,
    };

    fn delta(map: &FilterMap, col: usize, row: usize) -> DensityGrid {
        let mut w = vec![0.0; map.geom.len()];
        w[row * map.geom.width + col] = 1.0;
        DensityGrid::from_weights(map.geom, w).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn open_space_matches_the_gaussian() {
        let map = FilterMap::from_mask(geom(81, 81), vec![false; 81 * 81]);
        let model = MotionModel::new(&map, WALK).unwrap_or_else(|e| panic!("{e}"));
        let mut g = delta(&map, 40, 40);
        let mut scratch = model.scratch();
        let steps = 4;
        for _ in 0..steps {
            model.predict(&mut g, &mut scratch);
        }
        let s2 = steps as f64 * 3.5f64.powi(2);
        let (mut var_x, mut var_y) = (0.0, 0.0);
        for (i, &v) in g.cells().iter().enumerate() {
            var_x += v as f64 * ((i % 81) as f64 - 40.0).powi(2);
            var_y += v as f64 * ((i / 81) as f64 - 40.0).powi(2);
        }
        assert!((var_x / s2 - 1.0).abs() < 0.01, "variance x {var_x} vs {s2}");
        assert!((var_y / s2 - 1.0).abs() < 0.01, "variance y {var_y} vs {s2}");
        // L1 distance to the analytic Gaussian sampled at cell centres.
        let mut analytic: Vec<f64> = (0..map.geom.len())
            .map(|i| {
                let (dx, dy) = ((i % 81) as f64 - 40.0, (i / 81) as f64 - 40.0);
                (-(dx * dx + dy * dy) / (2.0 * s2)).exp()
            })
            .collect();
        let z: f64 = analytic.iter().sum();
        analytic.iter_mut().for_each(|v| *v /= z);
        let l1: f64 = g
            .cells()
            .iter()
            .zip(&analytic)
            .map(|(&a, b)| (a as f64 - b).abs())
            .sum();
        assert!(l1 < 0.01, "L1 {l1}");
    }

    #[test]
    fn a_one_cell_wall_blocks_and_mass_is_conserved() {
        let n = 40;
        let mut blocked = vec![false; n * n];
        for r in 0..n {
            blocked[r * n + 20] = true;
        }
        let map = FilterMap::from_mask(geom(n, n), blocked);
        let model = MotionModel::new(&map, WALK).unwrap_or_else(|e| panic!("{e}"));
        let mut g = delta(&map, 19, 20);
        let mut scratch = model.scratch();
        for _ in 0..50 {
            let before = sum_f64(g.cells());
            model.apply(g.cells_mut(), &mut scratch);
            let after = sum_f64(g.cells());
            assert!((after / before - 1.0).abs() < 1e-6, "mass {before} -> {after}");
        }
        for r in 0..n {
            for c in 20..n {
                assert_eq!(g.cells()[r * n + c], 0.0, "mass crossed the wall at ({c}, {r})");
            }
        }
    }

    #[test]
    fn the_avx2_build_gives_the_same_bits() {
        let taps: Vec<f32> = (0..25).map(|i: i32| 1.0 / (1.0 + (i - 12).abs() as f32)).collect();
        for n in [1, 3, 31, 32, 33, 100] {
            let mut pad = vec![0.0f32; n + taps.len() + 2 * BLOCK_AVX2];
            for (i, p) in pad.iter_mut().enumerate().skip(12).take(n) {
                *p = (i as f32 * 0.37).sin().abs();
            }
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            convolve(&pad, &taps, &mut a, false);
            convolve(&pad, &taps, &mut b, std::arch::is_x86_feature_detected!("avx2"));
            assert_eq!(a, b, "run of {n}");
        }
    }

    #[test]
    fn predicting_from_a_slice_equals_copying_then_predicting() {
        let (w, h) = (41, 23);
        let blocked: Vec<bool> = (0..w * h).map(|i| i % 7 == 3 || (i / w == 11 && i % w != 20)).collect();
        let map = FilterMap::from_mask(geom(w, h), blocked);
        let model = MotionModel::new(&map, WALK).unwrap_or_else(|e| panic!("{e}"));
        let src: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 101) as f32 / 5000.0).collect();
        let mut a = DensityGrid::from_parts(map.geom, src.clone(), 0.7);
        let mut b = DensityGrid::from_parts(map.geom, vec![0.0; w * h], 0.0);
        let mut scratch = model.scratch();
        model.predict(&mut a, &mut scratch);
        model.predict_from(&src, 0.7, &mut b, &mut scratch);
        assert_eq!(a.cells(), b.cells());
        assert_eq!(a.volume(), b.volume());
    }

    #[test]
    fn the_avx2_transpose_equals_the_scalar_one() {
        for (cols, rows) in [(8, 8), (53, 37), (16, 9), (7, 20), (160, 140)] {
            let src: Vec<f32> = (0..cols * rows).map(|i| i as f32).collect();
            let (mut a, mut b) = (vec![-1.0; cols * rows], vec![-1.0; cols * rows]);
            transpose(&src, cols, rows, &mut a, false);
            transpose(&src, cols, rows, &mut b, std::arch::is_x86_feature_detected!("avx2"));
            assert_eq!(a, b, "{cols} x {rows}");
            assert_eq!(a[cols * rows - 1], src[cols * rows - 1]);
            assert_eq!(a[1], src[cols], "{cols} x {rows}");
        }
    }

    #[test]
    fn equals_the_tabulated_matrices_on_a_cluttered_map() {
        // A non-square map with scattered obstacles, runs of every length, and mass on blocked cells
        // (which both forms must drop).
        let (w, h) = (53, 37);
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as f64 / (1u64 << 31) as f64
        };
        let blocked: Vec<bool> = (0..w * h).map(|_| next() < 0.2).collect();
        let map = FilterMap::from_mask(geom(w, h), blocked);
        let fast = MotionModel::new(&map, WALK).unwrap_or_else(|e| panic!("{e}"));
        let reference = TabulatedMotion::new(&map, WALK).unwrap_or_else(|e| panic!("{e}"));
        let bound = TabulatedMotion::nonzeros_at_most(&map, WALK).unwrap_or(0);
        assert!(reference.nonzeros() <= bound, "{} > {bound}", reference.nonzeros());
        let cells: Vec<f32> = (0..w * h).map(|_| next() as f32).collect();
        let (mut a, mut b) = (cells.clone(), cells);
        let mut scratch = fast.scratch();
        let mut flat = vec![0.0; w * h];
        for _ in 0..5 {
            fast.apply(&mut a, &mut scratch);
            reference.apply(&mut b, &mut flat);
        }
        let scale = b.iter().fold(0.0f32, |m, &v| m.max(v));
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() <= 1e-5 * scale, "cell {i}: {x} vs {y}");
            if map.blocked()[i] {
                assert_eq!(*x, 0.0, "mass left on blocked cell {i}");
            }
        }
    }
}
