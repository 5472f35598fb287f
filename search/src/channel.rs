//! Channel filters: the common information a node shares with one tree neighbour (paper Sec. 2.3).
//!
//! Receiving p_i from neighbour i: p_j ← p_j · p_i / p_ij, then p_ij ← p_i; sending sets p_ij ← p_j.
//! Pseudo-PDFs are divided as they are (volumes included), with 0/0 = 0. The two ends of an edge take
//! turns (alternate cycles), so two messages never cross on a channel: a crossing pair would each
//! divide by a common estimate the other end no longer holds.

use crate::grid::{DensityGrid, GridError};

#[derive(serde::Serialize, serde::Deserialize)]
pub struct Channel {
    pub peer: u32,
    pub common: DensityGrid,
    /// The Hellinger affinity of the node's estimate to this channel's, after the last check: 0 when
    /// they agree, falling toward −∞ as they part.
    pub affinity: f64,
    /// True on the cycles on which this end may send.
    sends_on_even: bool,
}

impl Channel {
    pub fn new(me: u32, peer: u32, prior: &DensityGrid) -> Self {
        Self {
            peer,
            common: prior.clone(),
            affinity: 0.0,
            sends_on_even: me < peer,
        }
    }

    pub fn my_turn(&self, cycle: u64) -> bool {
        cycle.is_multiple_of(2) == self.sends_on_even
    }

    /// Fuses an incoming estimate (already predicted to the node's time) into `node`, through
    /// `scratch` (a grid of the same geometry). If the result is no pseudo-PDF (no mass left, or not
    /// finite), `node` and the channel are left as they were.
    pub fn receive(
        &mut self,
        node: &mut DensityGrid,
        incoming: &DensityGrid,
        scratch: &mut DensityGrid,
    ) -> Result<(), GridError> {
        fuse_into(node, incoming, &self.common, scratch)?;
        std::mem::swap(node, scratch);
        self.common.copy_from(incoming);
        Ok(())
    }

    /// Records that `node` was sent: both ends now hold it as common information.
    pub fn sent(&mut self, node: &DensityGrid) {
        self.common.copy_from(node);
    }
}

/// out ← p · a / c for pseudo-PDFs stored as normalised cells and a volume; 0/0 = 0.
pub fn fuse_into(p: &DensityGrid, a: &DensityGrid, c: &DensityGrid, out: &mut DensityGrid) -> Result<(), GridError> {
    let scale = p.volume() * a.volume() / c.volume();
    if !scale.is_finite() {
        return Err(GridError::NotFinite);
    }
    let cells = p.cells().iter().zip(a.cells()).zip(c.cells());
    for (o, ((&f, &x), &y)) in out.cells_mut().iter_mut().zip(cells) {
        *o = if y > 0.0 { f * x / y } else { 0.0 };
    }
    out.set_volume(scale);
    out.renormalise().map(|_| ())
}

pub use asn_world::tree::check_tree;

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;

    const GEOM: GridGeometry = GridGeometry {
        width: 16,
        height: 14,
        resolution_m: 0.1,
        origin_m: [0.0, 0.0],
    };

    #[test]
    fn a_fusion_that_is_no_pseudo_pdf_leaves_the_estimate_and_the_channel_as_they_were() {
        let uniform = DensityGrid::from_weights(GEOM, vec![1.0; GEOM.len()]).unwrap_or_else(|e| panic!("{e}"));
        let mut ch = Channel::new(0, 1, &uniform);
        let mut scratch = uniform.clone();
        // Disjoint from the node's estimate: the product has no mass.
        let mut w = vec![0.0; GEOM.len()];
        w[3] = 1.0;
        let mut only3 = DensityGrid::from_weights(GEOM, w.clone()).unwrap_or_else(|e| panic!("{e}"));
        w[3] = 0.0;
        w[4] = 1.0;
        let mut node = DensityGrid::from_weights(GEOM, w).unwrap_or_else(|e| panic!("{e}"));
        let before = node.clone();
        assert_eq!(ch.receive(&mut node, &only3, &mut scratch), Err(GridError::NoMass));
        assert_eq!(node, before);
        assert_eq!(ch.common, uniform, "the channel still holds what both ends last shared");
        only3.set_volume(f64::INFINITY);
        assert!(ch.receive(&mut node, &only3, &mut scratch).is_err());
        assert_eq!(node, before);
    }

    #[test]
    fn nearly_disjoint_estimates_are_refused_not_fused_into_infinities() {
        let uniform = DensityGrid::from_weights(GEOM, vec![1.0; GEOM.len()]).unwrap_or_else(|e| panic!("{e}"));
        let mut ch = Channel::new(0, 1, &uniform);
        let mut scratch = uniform.clone();
        // They share only cell 4, with 1e-22 each: the product, 1e-44 a cell, is an f32 subnormal.
        let mut w = vec![0.0; GEOM.len()];
        w[3] = 1.0;
        w[4] = 1e-22;
        let mut node = DensityGrid::from_weights(GEOM, w.clone()).unwrap_or_else(|e| panic!("{e}"));
        w[3] = 0.0;
        w[5] = 1.0;
        let incoming = DensityGrid::from_weights(GEOM, w).unwrap_or_else(|e| panic!("{e}"));
        let before = node.clone();
        assert_eq!(ch.receive(&mut node, &incoming, &mut scratch), Err(GridError::NoMass));
        assert_eq!(node, before);
    }
}
