//! Refusals of what came from other processes, counted by reason: the node report's `security`
//! object, summed into the summary's. What fails a check is never fused, and never holds up what
//! comes after it.

use serde::{Deserialize, Serialize};

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Its sender field is not the origin its topic names (the link's peer, or this robot).
    WrongSender,
    /// Stamped with a cycle this node has not reached, or far beyond it.
    FromTheFuture,
    /// A team entry heard after the table's own cycle (it would stay "newest" for the run).
    HeardFromTheFuture,
    /// A grid of another size or geometry, with cells not finite, negative or without mass, or
    /// changed while it was read in place.
    BadGrid,
    /// A payload that does not fit its topic (over Zenoh), or a field out of its range.
    Malformed,
    /// Out of the channel protocol's order.
    OutOfOrder,
}

/// Refusals by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Security {
    pub wrong_sender: u64,
    pub from_the_future: u64,
    pub heard_from_the_future: u64,
    pub bad_grid: u64,
    pub malformed: u64,
    pub out_of_order: u64,
}

impl Security {
    pub fn count(&mut self, r: Refusal) {
        self.add(r, 1);
    }

    pub fn add(&mut self, r: Refusal, n: u64) {
        let c = match r {
            Refusal::WrongSender => &mut self.wrong_sender,
            Refusal::FromTheFuture => &mut self.from_the_future,
            Refusal::HeardFromTheFuture => &mut self.heard_from_the_future,
            Refusal::BadGrid => &mut self.bad_grid,
            Refusal::Malformed => &mut self.malformed,
            Refusal::OutOfOrder => &mut self.out_of_order,
        };
        *c += n;
    }

    /// Every refusal: the report's `bad_messages`.
    pub fn total(&self) -> u64 {
        self.wrong_sender
            + self.from_the_future
            + self.heard_from_the_future
            + self.bad_grid
            + self.malformed
            + self.out_of_order
    }

    pub fn merge(&mut self, o: &Security) {
        self.wrong_sender += o.wrong_sender;
        self.from_the_future += o.from_the_future;
        self.heard_from_the_future += o.heard_from_the_future;
        self.bad_grid += o.bad_grid;
        self.malformed += o.malformed;
        self.out_of_order += o.out_of_order;
    }
}
