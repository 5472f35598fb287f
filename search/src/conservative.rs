//! Fusion when the common information is unknown: over a link that did not exist before (the tree
//! re-formed after a robot died), the two ends may share information that went through the dead
//! robot, so the channel filter's division would count it twice. The weighted geometric mean of
//! the two pseudo-PDFs (Chernoff fusion, the analogue of covariance intersection for densities)
//! never does: for a static target every node's unnormalised density is the prior times a subset of
//! the team's likelihoods, so each is at or above the centralized one cell by cell, and so is any
//! geometric mean of them. ARCHITECTURE.md, "Robots that fail", gives the argument in full.

use crate::grid::{DensityGrid, GridError};

/// Golden-section steps for ω: the interval shrinks to 0.618^40 ≈ 4e-9 of [0, 1].
const STEPS: usize = 40;

/// ln Σ_i a_i^ω b_i^(1−ω) over the normalised cells (0 where either is 0).
fn log_overlap(a: &[f32], b: &[f32], w: f64) -> f64 {
    let mut sum = 0.0f64;
    for (&x, &y) in a.iter().zip(b) {
        if x > 0.0 && y > 0.0 {
            sum += (w * (x as f64).ln() + (1.0 - w) * (y as f64).ln()).exp();
        }
    }
    sum.ln()
}

/// ln of the fused grid's volume for weight `w` on `a`.
fn log_volume(a: &DensityGrid, b: &DensityGrid, w: f64) -> f64 {
    w * a.volume().ln() + (1.0 - w) * b.volume().ln() + log_overlap(a.cells(), b.cells(), w)
}

/// The ω in [0, 1] for which a^ω b^(1−ω) has the least mass (the most information either end can
/// claim without double counting). The volume is log-convex in ω, so golden-section search finds it;
/// it depends only on the two grids, so both ends of a link would find the same one.
pub fn best_weight(a: &DensityGrid, b: &DensityGrid) -> f64 {
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut x1 = hi - phi * (hi - lo);
    let mut x2 = lo + phi * (hi - lo);
    let (mut f1, mut f2) = (log_volume(a, b, x1), log_volume(a, b, x2));
    for _ in 0..STEPS {
        if f1 <= f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - phi * (hi - lo);
            f1 = log_volume(a, b, x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + phi * (hi - lo);
            f2 = log_volume(a, b, x2);
        }
    }
    let mid = 0.5 * (lo + hi);
    // The ends of the interval are candidates too: one grid may know everything the other does.
    [0.0, mid, 1.0]
        .into_iter()
        .map(|w| (w, log_volume(a, b, w)))
        .filter(|(_, v)| v.is_finite())
        .fold(
            (mid, f64::INFINITY),
            |best, (w, v)| if v < best.1 { (w, v) } else { best },
        )
        .0
}

/// out ← a^ω b^(1−ω) (volumes included) with ω from `best_weight`; returns ω. A result with no mass
/// or not finite is an error and leaves `out` undefined. Runs only when a link is made, so it may
/// take its time (40 passes over the grid).
pub fn chernoff_into(a: &DensityGrid, b: &DensityGrid, out: &mut DensityGrid) -> Result<f64, GridError> {
    let w = best_weight(a, b);
    for ((o, &x), &y) in out.cells_mut().iter_mut().zip(a.cells()).zip(b.cells()) {
        *o = if x > 0.0 && y > 0.0 {
            (w * (x as f64).ln() + (1.0 - w) * (y as f64).ln()).exp() as f32
        } else {
            0.0
        };
    }
    let volume = (w * a.volume().ln() + (1.0 - w) * b.volume().ln()).exp();
    if !volume.is_finite() || volume <= 0.0 {
        return Err(GridError::NotFinite);
    }
    out.set_volume(volume);
    out.renormalise()?;
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;
    use proptest::prelude::*;

    const GEOM: GridGeometry = GridGeometry {
        width: 6,
        height: 5,
        resolution_m: 0.1,
        origin_m: [0.0, 0.0],
    };

    /// The prior times the likelihoods `which` of `looks`, as a pseudo-PDF.
    fn knowing(prior: &[f32], looks: &[Vec<f32>], which: &[usize]) -> DensityGrid {
        let mut g = DensityGrid::from_weights(GEOM, prior.to_vec()).unwrap_or_else(|e| panic!("{e}"));
        for &k in which {
            for (c, &l) in g.cells_mut().iter_mut().zip(&looks[k]) {
                *c *= l;
            }
            g.renormalise().unwrap_or_else(|e| panic!("{e}"));
        }
        g
    }

    proptest! {
        /// Two nodes that share some looks (the ones made through a robot that died) and know others
        /// alone: the fusion stays at or above the centralized density in every cell.
        #[test]
        fn the_fusion_never_claims_more_than_the_centralized_filter_knows(
            prior in prop::collection::vec(0.05f32..1.0, 30),
            looks in prop::collection::vec(prop::collection::vec(0.05f32..1.0, 30), 6),
            split in 0usize..3,
        ) {
            let common: Vec<usize> = (0..split).collect();
            let a_only = [3usize, 4];
            let b_only = [5usize];
            let a = knowing(&prior, &looks, &[&common[..], &a_only].concat());
            let b = knowing(&prior, &looks, &[&common[..], &b_only].concat());
            let central = knowing(&prior, &looks, &[&common[..], &a_only, &b_only].concat());
            let mut f = a.clone();
            let w = chernoff_into(&a, &b, &mut f).unwrap_or_else(|e| panic!("{e}"));
            prop_assert!((0.0..=1.0).contains(&w));
            prop_assert!(f.volume() >= central.volume() * (1.0 - 1e-5), "{} < {}", f.volume(), central.volume());
            for i in 0..GEOM.len() {
                prop_assert!(f.mass_at(i) >= central.mass_at(i) * (1.0 - 1e-4), "cell {i}");
            }
            // The chosen weight gives no more mass than either grid alone or an even split.
            for other in [0.0, 0.5, 1.0] {
                prop_assert!(log_volume(&a, &b, w) <= log_volume(&a, &b, other) + 1e-9);
            }
        }
    }

    #[test]
    fn a_grid_fused_with_itself_is_itself() {
        let looks = vec![vec![0.5f32; 30], (0..30).map(|i| 0.1 + i as f32 / 40.0).collect()];
        let a = knowing(&[1.0; 30], &looks, &[0, 1]);
        let mut f = a.clone();
        chernoff_into(&a, &a, &mut f).unwrap_or_else(|e| panic!("{e}"));
        assert!((f.volume() - a.volume()).abs() < 1e-6 * a.volume());
        for (x, y) in f.cells().iter().zip(a.cells()) {
            assert!((x - y).abs() <= 1e-6 * y.max(1e-30));
        }
    }

    #[test]
    fn one_grid_that_knows_all_the_other_does_wins_outright() {
        let looks: Vec<Vec<f32>> = (0..3)
            .map(|k| (0..30).map(|i| 0.2 + ((i * (k + 3)) % 7) as f32 / 10.0).collect())
            .collect();
        let more = knowing(&[1.0; 30], &looks, &[0, 1, 2]);
        let less = knowing(&[1.0; 30], &looks, &[0]);
        assert!(best_weight(&more, &less) > 0.99);
        assert!(best_weight(&less, &more) < 0.01);
    }
}
