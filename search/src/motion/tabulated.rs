//! The prediction's operator as explicit sparse matrices (faer), tabulated once from the filter map:
//! one `SparseColMat` per 1-D pass, every column a source's renormalised kernel over its free run. It
//! is the same operator as `MotionModel`, built and applied by independent code, so the monitor's
//! centralized filter uses it as the reference the nodes are compared with.

use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Accum, MatMut, MatRef, Par};

use super::{MotionError, RandomWalk, kernel};
use crate::filter_map::FilterMap;
use crate::grid::{DensityGrid, sum_f64};

pub struct TabulatedMotion {
    along_rows: SparseColMat<u32, f32>,
    along_cols: SparseColMat<u32, f32>,
    pub sigma_cells: f64,
}

impl TabulatedMotion {
    pub fn new(map: &FilterMap, walk: RandomWalk) -> Result<Self, MotionError> {
        let (kernel, sigma_cells) = kernel(map, walk)?;
        let (w, h) = (map.geom.width, map.geom.height);
        let row_pass = pass_matrix(w, h, &kernel, |line, k| line * w + k, w * h, |i| map.blocked()[i]);
        let col_pass = pass_matrix(h, w, &kernel, |line, k| k * w + line, w * h, |i| map.blocked()[i]);
        Ok(Self {
            along_rows: row_pass?,
            along_cols: col_pass?,
            sigma_cells,
        })
    }

    /// Predicts `grid` one step in place; `scratch` must have the grid's length.
    pub fn predict(&self, grid: &mut DensityGrid, scratch: &mut [f32]) {
        self.apply(grid.cells_mut(), scratch);
        let s = sum_f64(grid.cells());
        if s > 0.0 {
            // Only rounding separates s from one: the mass itself is conserved by the transition.
            let inv = (1.0 / s) as f32;
            grid.cells_mut().iter_mut().for_each(|v| *v *= inv);
        }
    }

    /// The raw transition, in place: rows pass into `scratch`, columns pass back.
    pub fn apply(&self, cells: &mut [f32], scratch: &mut [f32]) {
        let n = cells.len();
        sparse_dense_matmul(
            MatMut::from_column_major_slice_mut(scratch, n, 1),
            Accum::Replace,
            self.along_rows.as_ref(),
            MatRef::from_column_major_slice(cells, n, 1),
            1.0f32,
            Par::Seq,
        );
        sparse_dense_matmul(
            MatMut::from_column_major_slice_mut(cells, n, 1),
            Accum::Replace,
            self.along_cols.as_ref(),
            MatRef::from_column_major_slice(scratch, n, 1),
            1.0f32,
            Par::Seq,
        );
    }

    /// An upper bound on `nonzeros` for this map and walk, without building the matrices: every free
    /// cell spreads over at most the kernel's width in each pass.
    pub fn nonzeros_at_most(map: &FilterMap, walk: RandomWalk) -> Result<usize, MotionError> {
        let (kernel, _) = kernel(map, walk)?;
        let free = map.blocked().iter().filter(|b| !**b).count();
        Ok(2 * free * (2 * kernel.len() - 1))
    }

    pub fn nonzeros(&self) -> usize {
        self.along_rows.compute_nnz() + self.along_cols.compute_nnz()
    }
}

/// One 1-D pass: `lines` lines of `len` cells, `index(line, k)` the flat index of cell k of a line.
fn pass_matrix(
    len: usize,
    lines: usize,
    kernel: &[f64],
    index: impl Fn(usize, usize) -> usize,
    n: usize,
    blocked: impl Fn(usize) -> bool,
) -> Result<SparseColMat<u32, f32>, MotionError> {
    let radius = kernel.len() - 1;
    let mut triplets = Vec::new();
    for line in 0..lines {
        let mut k = 0;
        while k < len {
            if blocked(index(line, k)) {
                k += 1;
                continue;
            }
            let start = k;
            while k < len && !blocked(index(line, k)) {
                k += 1;
            }
            // Free run [start, k): spread each source over the run, renormalised.
            for src in start..k {
                let lo = src.saturating_sub(radius).max(start);
                let hi = (src + radius).min(k - 1);
                let total: f64 = (lo..=hi).map(|t| kernel[t.abs_diff(src)]).sum();
                for t in lo..=hi {
                    let wgt = (kernel[t.abs_diff(src)] / total) as f32;
                    triplets.push(Triplet::new(index(line, t) as u32, index(line, src) as u32, wgt));
                }
            }
        }
    }
    SparseColMat::try_new_from_triplets(n, n, &triplets).map_err(|e| MotionError::Matrix(format!("{e:?}")))
}
