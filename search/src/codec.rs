//! Grids sized for a radio. A cell is quantised in the log domain, relative to the grid's largest
//! cell and down to `FLOOR` of it, to 254 levels in 8 bits (a step of 11%, so at most 5.6% off), then
//! each code is replaced by its difference to a prediction from its neighbours (JPEG-LS's median
//! predictor) and the lot compressed with LZ4. A cell that is exactly zero (a wall, or mass
//! that is truly gone) keeps code 0; every other cell decodes to a positive value, so no free cell
//! becomes zero (the fusion's 0/0 = 0 would spread it). Both ends of a channel use the decoded grid,
//! so their channel estimates stay equal.

use asn_world::GridGeometry;

use crate::grid::{DensityGrid, GridError, check_cells};

/// Cells below this fraction of the largest are sent as the floor (not as zero).
pub const FLOOR: f64 = 1e-12;
/// Codes 1..=255 span ln(FLOOR)..0.
const LEVELS: f64 = 254.0;

/// A grid could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("the encoded grid is shorter than its header")]
    Short,
    #[error("the encoded grid does not decompress to the grid's size")]
    Corrupt,
    #[error("the decoded grid: {0}")]
    Grid(GridError),
}

/// Encoder and decoder with their buffers kept, so a link allocates nothing per grid once warm.
#[derive(Default)]
pub struct Codec {
    levels: Vec<u8>,
    codes: Vec<u8>,
    packed: Vec<u8>,
}

/// The LOCO-I (JPEG-LS) median prediction of code `i` from its left, upper and upper-left
/// neighbours in a grid `w` wide.
fn predict(codes: &[u8], i: usize, w: usize) -> u8 {
    let (x, y) = (i % w, i / w);
    let left = if x > 0 { codes[i - 1] } else { 0 };
    let up = if y > 0 { codes[i - w] } else { 0 };
    match (x > 0, y > 0) {
        (false, false) => 0,
        (true, false) => left,
        (false, true) => up,
        (true, true) => {
            let corner = codes[i - w - 1];
            let (a, b, c) = (left as i16, up as i16, corner as i16);
            if c >= a.max(b) {
                a.min(b) as u8
            } else if c <= a.min(b) {
                a.max(b) as u8
            } else {
                (a + b - c) as u8
            }
        }
    }
}

impl Codec {
    /// Buffers for grids of `cells` cells, so that no encoding allocates.
    pub fn with_capacity(cells: usize) -> Self {
        Self {
            levels: Vec::with_capacity(cells),
            codes: Vec::with_capacity(cells),
            packed: Vec::with_capacity(4 + lz4_flex::block::get_maximum_output_size(cells)),
        }
    }

    /// Encodes `grid`'s cells into `self`'s buffer and returns it: a 4-byte header (the largest
    /// cell's log), then the LZ4 block. The volume travels apart, as f64.
    pub fn encode(&mut self, grid: &DensityGrid) -> &[u8] {
        let cells = grid.cells();
        let top = cells.iter().copied().fold(0.0f32, f32::max) as f64;
        let ln_top = if top > 0.0 { top.ln() } else { 0.0 };
        let ln_floor = FLOOR.ln();
        self.levels.clear();
        self.levels.extend(cells.iter().map(|&v| {
            if v > 0.0 {
                let r = ((v as f64).ln() - ln_top).max(ln_floor);
                1 + ((r - ln_floor) / -ln_floor * LEVELS).round().clamp(0.0, LEVELS) as u8
            } else {
                0
            }
        }));
        // Each code less its prediction from the neighbours already coded: a smooth field becomes
        // mostly zeros, which LZ4 finds.
        let w = grid.geom.width.max(1);
        self.codes.clear();
        for i in 0..self.levels.len() {
            let p = predict(&self.levels, i, w);
            self.codes.push(self.levels[i].wrapping_sub(p));
        }
        let bound = lz4_flex::block::get_maximum_output_size(self.codes.len());
        self.packed.clear();
        self.packed.extend_from_slice(&(ln_top as f32).to_le_bytes());
        self.packed.resize(4 + bound, 0);
        let n = lz4_flex::block::compress_into(&self.codes, &mut self.packed[4..]).unwrap_or(0);
        self.packed.truncate(4 + n);
        &self.packed
    }

    /// Decodes `bytes` (as `encode` made them) into `into`, of geometry `geom`, with `volume`.
    pub fn decode(
        &mut self,
        bytes: &[u8],
        geom: GridGeometry,
        volume: f64,
        into: &mut DensityGrid,
    ) -> Result<(), CodecError> {
        let (head, body) = bytes.split_at_checked(4).ok_or(CodecError::Short)?;
        let ln_top = f32::from_le_bytes([head[0], head[1], head[2], head[3]]) as f64;
        if !ln_top.is_finite() {
            return Err(CodecError::Corrupt);
        }
        self.codes.resize(geom.len(), 0);
        let n = lz4_flex::block::decompress_into(body, &mut self.codes).map_err(|_| CodecError::Corrupt)?;
        if n != geom.len() || into.cells().len() != geom.len() {
            return Err(CodecError::Corrupt);
        }
        let ln_floor = FLOOR.ln();
        let w = geom.width.max(1);
        // In place: a prediction reads only codes already restored.
        for i in 0..self.codes.len() {
            let p = predict(&self.codes, i, w);
            self.codes[i] = self.codes[i].wrapping_add(p);
        }
        for (&code, out) in self.codes.iter().zip(into.cells_mut()) {
            *out = if code == 0 {
                0.0
            } else {
                let r = ln_floor + (code - 1) as f64 / LEVELS * -ln_floor;
                (ln_top + r).exp() as f32
            };
        }
        check_cells(into.cells()).map_err(CodecError::Grid)?;
        into.set_volume(volume);
        let v = volume;
        into.renormalise().map_err(CodecError::Grid)?;
        // Renormalising moved the cells' sum into the volume: the volume is the one sent.
        into.set_volume(v);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeros_stay_zero_and_nothing_else_becomes_zero() {
        let geom = GridGeometry {
            width: 6,
            height: 2,
            resolution_m: 0.1,
            origin_m: [0.0, 0.0],
        };
        let w = vec![0.0, 1.0, 1e-20, 0.5, 0.0, 0.25, 1e-3, 1e-13, 2.0, 0.0, 1e-9, 1.5];
        let g = DensityGrid::from_weights(geom, w.clone()).unwrap_or_else(|e| panic!("{e}"));
        let mut codec = Codec::default();
        let bytes = codec.encode(&g).to_vec();
        let mut out = g.clone();
        codec
            .decode(&bytes, geom, 0.7, &mut out)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(out.volume(), 0.7);
        for (i, (&a, &b)) in g.cells().iter().zip(out.cells()).enumerate() {
            if w[i] == 0.0 {
                assert_eq!(b, 0.0, "cell {i}");
            } else {
                assert!(b > 0.0, "cell {i} became zero");
                if (w[i] as f64) > 1e-10 {
                    let rel = (b as f64 / a as f64).ln().abs();
                    assert!(rel < 0.06, "cell {i}: {a} → {b}");
                }
            }
        }
        assert!(codec.decode(&bytes[..3], geom, 0.7, &mut out).is_err());
        assert!(codec.decode(&bytes[..bytes.len() - 2], geom, 0.7, &mut out).is_err());
    }
}
