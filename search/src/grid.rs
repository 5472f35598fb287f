//! The density grid: a pseudo-PDF kept as normalised cells plus its volume in f64, so that the volume
//! Q_k can shrink by many orders of magnitude without the cells underflowing.

use asn_world::GridGeometry;

/// Why a grid cannot stand for a pseudo-PDF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum GridError {
    /// No mass left, or less than an f32 cell holds: renormalising would divide by zero (and call
    /// the search complete).
    #[error("the grid holds no mass")]
    NoMass,
    /// A cell (or the sum) is NaN or infinite.
    #[error("the grid holds a value that is not finite")]
    NotFinite,
    #[error("the grid holds a negative value")]
    Negative,
    #[error("the grid has {got} cells, not {expected}")]
    WrongSize { expected: usize, got: usize },
}

/// Checks cells that came from elsewhere: each finite and non-negative, with some mass.
pub fn check_cells(cells: &[f32]) -> Result<(), GridError> {
    // One pass, eight lanes; NaN is in no range.
    let fine = |v: f32| (0.0..f32::INFINITY).contains(&v);
    let mut ok = true;
    let mut chunks = cells.chunks_exact(8);
    for c in &mut chunks {
        let mut lanes = true;
        for &v in c {
            lanes &= fine(v);
        }
        ok &= lanes;
    }
    for &v in chunks.remainder() {
        ok &= fine(v);
    }
    if !ok {
        return Err(if cells.iter().any(|v| !v.is_finite()) {
            GridError::NotFinite
        } else {
            GridError::Negative
        });
    }
    if cells.iter().all(|&v| v == 0.0) {
        return Err(GridError::NoMass);
    }
    Ok(())
}

#[derive(Debug, Clone, PartialEq)]
pub struct DensityGrid {
    pub geom: GridGeometry,
    /// Normalised: sums to 1 while `volume > 0`.
    cells: Vec<f32>,
    /// Mass of the pseudo-PDF (Q_k, the probability the target is still undetected).
    volume: f64,
}

/// Sum of f32 cells in f64, in eight interleaved partial sums (a serial sum waits on every add).
pub fn sum_f64(cells: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = cells.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] += c[l] as f64;
        }
    }
    let tail: f64 = chunks.remainder().iter().map(|&v| v as f64).sum();
    acc.iter().sum::<f64>() + tail
}

impl DensityGrid {
    /// A PDF of volume one from unnormalised non-negative weights; blocked cells must already be zero.
    pub fn from_weights(geom: GridGeometry, weights: Vec<f32>) -> Result<Self, GridError> {
        if weights.len() != geom.len() {
            return Err(GridError::WrongSize {
                expected: geom.len(),
                got: weights.len(),
            });
        }
        check_cells(&weights)?;
        let mut g = Self {
            geom,
            cells: weights,
            volume: 1.0,
        };
        g.renormalise()?;
        g.volume = 1.0;
        Ok(g)
    }

    pub fn from_parts(geom: GridGeometry, cells: Vec<f32>, volume: f64) -> Self {
        Self { geom, cells, volume }
    }

    /// A grid read back from elsewhere (a checkpoint): its cells the geometry's count, finite and
    /// non-negative, its volume in [0, 1].
    pub fn checked(geom: GridGeometry, cells: Vec<f32>, volume: f64) -> Result<Self, GridError> {
        if cells.len() != geom.len() {
            return Err(GridError::WrongSize {
                expected: geom.len(),
                got: cells.len(),
            });
        }
        if !(0.0..=1.0).contains(&volume) {
            return Err(GridError::NotFinite);
        }
        match check_cells(&cells) {
            Ok(()) | Err(GridError::NoMass) => Ok(Self { geom, cells, volume }),
            Err(e) => Err(e),
        }
    }

    pub fn cells(&self) -> &[f32] {
        &self.cells
    }

    /// Mutable cells: the caller must restore the invariant with `renormalise` or `set_volume`.
    pub fn cells_mut(&mut self) -> &mut [f32] {
        &mut self.cells
    }

    pub fn volume(&self) -> f64 {
        self.volume
    }

    pub fn set_volume(&mut self, volume: f64) {
        self.volume = volume;
    }

    /// Cumulative probability of detection P_k = 1 − Q_k.
    pub fn pk(&self) -> f64 {
        1.0 - self.volume
    }

    /// Rescales the cells to sum to one and moves their mass into the volume. Returns that mass. With
    /// no mass, or a sum that is not finite, nothing changes and the caller learns why: a grid of zeros
    /// must never become "volume 0", which reads as P_k = 1, the search complete.
    pub fn renormalise(&mut self) -> Result<f64, GridError> {
        let s = sum_f64(&self.cells);
        let volume = self.volume * s;
        if !s.is_finite() || !volume.is_finite() {
            return Err(GridError::NotFinite);
        }
        // Below f32's normal range the cells have lost their precision, and 1/s is no f32: scaled
        // by it they became infinities and NaN (a fusion of two nearly disjoint estimates at 1000
        // nodes). As good as no mass.
        if s < f32::MIN_POSITIVE as f64 {
            return Err(GridError::NoMass);
        }
        let inv = (1.0 / s) as f32;
        if inv.is_normal() {
            self.cells.iter_mut().for_each(|v| *v *= inv);
        } else {
            // A sum beyond 1 / f32::MIN_POSITIVE (a division by a nearly empty common estimate).
            let inv = 1.0 / s;
            self.cells.iter_mut().for_each(|v| *v = (*v as f64 * inv) as f32);
        }
        self.volume = volume;
        Ok(s)
    }

    /// Copies another grid of the same geometry without allocating.
    pub fn copy_from(&mut self, other: &DensityGrid) {
        self.cells.copy_from_slice(&other.cells);
        self.volume = other.volume;
    }

    /// Copies normalised cells and a volume (a received message) without allocating.
    pub fn copy_from_slice(&mut self, cells: &[f32], volume: f64) {
        self.cells.copy_from_slice(cells);
        self.volume = volume;
    }

    /// Point value of the pseudo-PDF's mass in one cell.
    pub fn mass_at(&self, index: usize) -> f64 {
        self.cells[index] as f64 * self.volume
    }
}

/// Hellinger affinity D(p‖q) = 2 ln Σ sqrt(p q) of two normalised grids (eq. 5): 0 when equal, ≤ 0,
/// −∞ when disjoint.
pub fn hellinger(p: &[f32], q: &[f32]) -> f64 {
    debug_assert_eq!(p.len(), q.len());
    let mut acc = [0.0f64; 8];
    let (pc, qc) = (p.chunks_exact(8), q.chunks_exact(8));
    let tail: f64 = pc
        .remainder()
        .iter()
        .zip(qc.remainder())
        .map(|(&a, &b)| ((a as f64) * (b as f64)).sqrt())
        .sum();
    for (a, b) in pc.zip(qc) {
        for l in 0..8 {
            acc[l] += ((a[l] as f64) * (b[l] as f64)).sqrt();
        }
    }
    let bc = acc.iter().sum::<f64>() + tail;
    if bc <= 0.0 {
        f64::NEG_INFINITY
    } else {
        (2.0 * bc.ln()).min(0.0)
    }
}

/// A grid is written as its geometry, its volume and its cells as bytes (one copy, no per-cell
/// calls), and read back checked.
impl serde::Serialize for DensityGrid {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        struct Bytes<'a>(&'a [u8]);
        impl serde::Serialize for Bytes<'_> {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_bytes(self.0)
            }
        }
        let mut t = s.serialize_tuple(3)?;
        t.serialize_element(&self.geom)?;
        t.serialize_element(&self.volume)?;
        t.serialize_element(&Bytes(bytemuck::cast_slice(&self.cells)))?;
        t.end()
    }
}

impl<'de> serde::Deserialize<'de> for DensityGrid {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ByteBuf(Vec<u8>);
        impl<'de> serde::Deserialize<'de> for ByteBuf {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct V;
                impl<'de> serde::de::Visitor<'de> for V {
                    type Value = ByteBuf;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("the bytes of a grid's cells")
                    }
                    fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<ByteBuf, E> {
                        Ok(ByteBuf(v.to_vec()))
                    }
                    fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<ByteBuf, E> {
                        Ok(ByteBuf(v))
                    }
                }
                d.deserialize_bytes(V)
            }
        }
        let (geom, volume, ByteBuf(bytes)) = <(GridGeometry, f64, ByteBuf)>::deserialize(d)?;
        if !bytes.len().is_multiple_of(4) {
            return Err(serde::de::Error::custom("a grid's cells are not whole f32s"));
        }
        let cells: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        DensityGrid::checked(geom, cells, volume).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn geom(n: usize) -> GridGeometry {
        GridGeometry {
            width: n,
            height: 1,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        }
    }

    proptest! {
        #[test]
        fn hellinger_properties(a in prop::collection::vec(0.0f32..1.0, 16), b in prop::collection::vec(0.0f32..1.0, 16)) {
            let (Ok(pa), Ok(pb)) = (DensityGrid::from_weights(geom(16), a), DensityGrid::from_weights(geom(16), b)) else {
                return Ok(());
            };
            let dab = hellinger(pa.cells(), pb.cells());
            let dba = hellinger(pb.cells(), pa.cells());
            prop_assert!(dab <= 0.0);
            prop_assert!((dab - dba).abs() < 1e-9 || (dab.is_infinite() && dba.is_infinite()));
            prop_assert!(hellinger(pa.cells(), pa.cells()).abs() < 1e-6);
        }
    }

    #[test]
    fn disjoint_is_minus_infinity() {
        let a = DensityGrid::from_weights(geom(4), vec![1.0, 0.0, 0.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
        let b = DensityGrid::from_weights(geom(4), vec![0.0, 0.0, 1.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(hellinger(a.cells(), b.cells()), f64::NEG_INFINITY);
    }

    #[test]
    fn a_grid_without_mass_or_with_nan_is_an_error_not_a_finished_search() {
        let mut g = DensityGrid::from_parts(geom(4), vec![0.0; 4], 0.5);
        assert_eq!(g.renormalise(), Err(GridError::NoMass));
        assert_eq!(g.volume(), 0.5, "the volume is left as it was");
        let mut g = DensityGrid::from_parts(geom(4), vec![0.1, f32::NAN, 0.2, 0.0], 0.5);
        assert_eq!(g.renormalise(), Err(GridError::NotFinite));
        assert_eq!(g.volume(), 0.5);
        assert_eq!(
            DensityGrid::from_weights(geom(4), vec![0.0; 4]).err(),
            Some(GridError::NoMass)
        );
    }

    #[test]
    fn a_sum_below_the_range_of_f32_is_no_mass_and_one_above_it_is_scaled_in_f64() {
        // Cells that underflowed to subnormals: 1/s is no f32, and scaled by it they were inf and NaN.
        let mut g = DensityGrid::from_parts(geom(4), vec![4e-44, 0.0, 1e-44, 0.0], 0.5);
        assert_eq!(g.renormalise(), Err(GridError::NoMass));
        assert_eq!(g.volume(), 0.5);
        let mut g = DensityGrid::from_parts(geom(4), vec![3e38, 3e38, 1.0, 0.0], 1e-40);
        assert!(g.renormalise().is_ok());
        assert!(g.cells().iter().all(|v| v.is_finite()), "{:?}", g.cells());
        assert!((sum_f64(g.cells()) - 1.0).abs() < 1e-6);
        // A volume that would overflow is refused.
        let mut g = DensityGrid::from_parts(geom(4), vec![3e38, 3e38, 1.0, 0.0], 1e300);
        assert_eq!(g.renormalise(), Err(GridError::NotFinite));
    }

    #[test]
    fn received_cells_are_checked() {
        assert_eq!(check_cells(&[0.5, 0.5, 0.0]), Ok(()));
        assert_eq!(
            check_cells(&[0.5; 20].iter().copied().chain([f32::NAN]).collect::<Vec<_>>()),
            Err(GridError::NotFinite)
        );
        let mut v = vec![0.1f32; 17];
        v[9] = f32::INFINITY;
        assert_eq!(check_cells(&v), Err(GridError::NotFinite));
        v[9] = -1e-30;
        assert_eq!(check_cells(&v), Err(GridError::Negative));
        assert_eq!(check_cells(&[0.0; 9]), Err(GridError::NoMass));
    }
}
