//! Channel filters: the common information a node shares with one tree neighbour (paper Sec. 2.3).
//!
//! Receiving p_i from neighbour i: p_j ← p_j · p_i / p_ij, then p_ij ← p_i; sending sets p_ij ← p_j.
//! Pseudo-PDFs are divided as they are (volumes included), with 0/0 = 0. The two ends of an edge take
//! turns (alternate cycles), so two messages never cross on a channel: a crossing pair would each
//! divide by a common estimate the other end no longer holds.

use crate::grid::{DensityGrid, hellinger};

pub struct Channel {
    pub peer: u32,
    pub common: DensityGrid,
    /// D(p_node ‖ p_channel) after the last check.
    pub divergence: f64,
    /// True on the cycles on which this end may send.
    sends_on_even: bool,
    pub messages_sent: u64,
}

impl Channel {
    pub fn new(me: u32, peer: u32, prior: &DensityGrid) -> Self {
        Self {
            peer,
            common: prior.clone(),
            divergence: 0.0,
            sends_on_even: me < peer,
            messages_sent: 0,
        }
    }

    pub fn my_turn(&self, cycle: u64) -> bool {
        cycle.is_multiple_of(2) == self.sends_on_even
    }

    /// Channel manager rule: send when the node has drifted from the common estimate.
    pub fn wants_to_send(&mut self, node: &DensityGrid, d_thresh: f64, cycle: u64) -> bool {
        self.divergence = hellinger(node.cells(), self.common.cells());
        self.my_turn(cycle) && self.divergence < d_thresh
    }

    /// Fuses an incoming estimate (already predicted to the node's time) into `node`.
    pub fn receive(&mut self, node: &mut DensityGrid, incoming: &DensityGrid) {
        fuse(node, incoming, &self.common);
        self.common.copy_from(incoming);
    }

    /// Records that `node` was sent: both ends now hold it as common information.
    pub fn sent(&mut self, node: &DensityGrid) {
        self.common.copy_from(node);
        self.messages_sent += 1;
    }
}

/// p ← p · a / c for pseudo-PDFs stored as normalised cells and a volume; 0/0 = 0.
pub fn fuse(p: &mut DensityGrid, a: &DensityGrid, c: &DensityGrid) {
    let scale = p.volume() * a.volume() / c.volume();
    for ((f, &x), &y) in p.cells_mut().iter_mut().zip(a.cells()).zip(c.cells()) {
        *f = if y > 0.0 { *f * x / y } else { 0.0 };
    }
    if scale.is_finite() {
        p.set_volume(scale);
        p.renormalise();
    } else {
        p.set_volume(0.0);
        p.renormalise();
    }
}

pub use asn_world::tree::check_tree;
