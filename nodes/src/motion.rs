//! Constrained random-walk prediction (eq. 1) as a tabulated sparse transition.
//!
//! The target's zero-mean Gaussian walk (σ per axis) is separable, so the transition is applied as two
//! 1-D passes, along rows then along columns, each a sparse matrix built once from the map. In a pass,
//! mass from a free cell spreads with a sampled Gaussian only over the run of free cells that contains
//! it, renormalised over that run: no mass reaches a blocked cell, none jumps through a wall (even one
//! cell thick), and every column of the matrix sums to one, so mass is conserved. In open space the
//! product of the passes is the 2-D Gaussian kernel itself. Choice and measured error: ARCHITECTURE.md.

use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Accum, MatMut, MatRef, Par};

use crate::filter_map::FilterMap;
use crate::grid::{DensityGrid, sum_f64};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomWalk {
    pub sigma_m_s: f64,
    pub dt_s: f64,
}

pub struct MotionModel {
    along_rows: SparseColMat<u32, f32>,
    along_cols: SparseColMat<u32, f32>,
    pub sigma_cells: f64,
}

#[derive(Debug, thiserror::Error)]
#[error("motion model: {0}")]
pub struct MotionError(String);

impl MotionModel {
    pub fn new(map: &FilterMap, walk: RandomWalk) -> Result<Self, MotionError> {
        let sigma_cells = walk.sigma_m_s * walk.dt_s / map.geom.resolution_m;
        if !(sigma_cells.is_finite() && sigma_cells > 0.0) {
            return Err(MotionError(format!(
                "sigma per step must be positive, got {sigma_cells} cells"
            )));
        }
        let radius = (3.5 * sigma_cells).ceil() as usize;
        let kernel: Vec<f64> = (0..=radius)
            .map(|d| (-0.5 * (d as f64 / sigma_cells).powi(2)).exp())
            .collect();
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
    SparseColMat::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| MotionError(format!("cannot build the transition: {e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;

    fn open(n: usize) -> FilterMap {
        let geom = GridGeometry {
            width: n,
            height: n,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        FilterMap::from_mask(geom, vec![false; n * n])
    }

    fn delta(map: &FilterMap, col: usize, row: usize) -> DensityGrid {
        let mut w = vec![0.0; map.geom.len()];
        w[row * map.geom.width + col] = 1.0;
        DensityGrid::from_weights(map.geom, w)
    }

    fn variance_x(g: &DensityGrid, mean_col: f64) -> f64 {
        let w = g.geom.width;
        g.cells()
            .iter()
            .enumerate()
            .map(|(i, &v)| v as f64 * ((i % w) as f64 - mean_col).powi(2))
            .sum()
    }

    #[test]
    fn open_space_matches_the_gaussian() {
        let map = open(81);
        let walk = RandomWalk {
            sigma_m_s: 0.35,
            dt_s: 1.0,
        };
        let model = MotionModel::new(&map, walk).unwrap_or_else(|e| panic!("{e}"));
        let mut g = delta(&map, 40, 40);
        let mut scratch = vec![0.0; map.geom.len()];
        let steps = 4;
        for _ in 0..steps {
            model.predict(&mut g, &mut scratch);
        }
        let s2 = steps as f64 * 3.5f64.powi(2);
        let var = variance_x(&g, 40.0);
        assert!((var / s2 - 1.0).abs() < 0.01, "variance {var} vs {s2}");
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
        let geom = GridGeometry {
            width: n,
            height: n,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let map = FilterMap::from_mask(geom, blocked);
        let model = MotionModel::new(
            &map,
            RandomWalk {
                sigma_m_s: 0.35,
                dt_s: 1.0,
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let mut g = delta(&map, 19, 20);
        let mut scratch = vec![0.0; n * n];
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
}
