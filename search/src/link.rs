//! The protocol of one channel between two tree neighbours, correct when messages are lost, delayed,
//! duplicated or reordered (ARCHITECTURE.md, "Channel filters under loss").
//!
//! The link carries numbered messages, one at a time: the end that holds the turn sends message n
//! (its grid, or a pass that carries none), and the other end, once it has processed n, holds the
//! turn and sends n + 1. So when a grid arrives, every earlier message of either end was processed
//! by both, and the information the two estimates share is that of the newest grid on the link: the
//! receiver's own last grid (kept, unacknowledged, until the peer's next message proves it arrived)
//! or the last grid it received. That is the channel estimate the division uses, and both ends hold
//! the same one. A message not answered within the retry time is sent again with its number; a copy
//! of one already processed is dropped.
//!
//! A link made after a robot died (`Link::opening`) joins two ends whose common information is
//! unknown: each end's first message is a grid, and the first grid either end receives on it is
//! fused conservatively (`conservative.rs`), the answer to its own first grid included. Once that
//! answer comes, the grid it carried is what both hold as common, and the link works as any other.
//!
//! The paper's rule (`Rule::CommitOnSend`) is kept for comparison: ends take turns by cycle parity,
//! and a sender takes what it sent as common at once, whether it arrived or not.

use crate::channel::Channel;
use crate::grid::{DensityGrid, GridError};
use crate::motion::{MotionModel, MotionScratch};

/// How the two ends agree on their common estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Rule {
    /// Numbered messages, one at a time, the channel estimate committed once the peer answered.
    #[default]
    Acknowledged,
    /// The paper's: turns by cycle parity, the channel estimate set when a grid is sent.
    CommitOnSend,
}

/// What a message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Kind {
    /// The turn, and no grid.
    Pass,
    /// The sender's estimate (its cells travel beside the message).
    Grid,
}

/// A message on a link; its grid, for `Kind::Grid`, travels beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Message {
    /// Position on the link: 1, 2, 3… (0 under `Rule::CommitOnSend`, which does not number).
    pub number: u32,
    pub kind: Kind,
}

/// What receiving a message did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Receipt {
    /// A grid fused into the estimate.
    Fused,
    /// A pass: the turn, nothing to fuse.
    Passed,
    /// A copy of a message already processed: dropped.
    Duplicate,
}

/// What a link refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error("message {got} came where {expected} was next: the link's order is broken")]
    OutOfOrder { expected: u32, got: u32 },
    #[error("a grid message came without its grid")]
    NoGrid,
    #[error("the fusion is no pseudo-PDF: {0}")]
    Fusion(GridError),
}

/// What to send on a link this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outgoing {
    pub message: Message,
    /// A copy of the last message, sent again: its grid is the kept one (`Link::pending`), not the
    /// estimate.
    pub again: bool,
}

/// Counts of a link's traffic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkCounts {
    pub grids_sent: u64,
    pub passes_sent: u64,
    pub sent_again: u64,
    pub duplicates: u64,
    /// Grids fused conservatively, on a link whose common estimate was not known yet.
    pub conservative: u64,
}

/// One end of a channel: the common estimate and what the protocol needs to keep it common.
/// Serialisable whole, so that a node restarted from its checkpoint resumes the protocol where it was.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Link {
    pub channel: Channel,
    rule: Rule,
    /// The number of the next message on the link.
    next: u32,
    holds_turn: bool,
    /// The last message sent, until the peer's answer: sent again if no answer comes in time.
    last_sent: Option<Message>,
    /// The grid of the last message sent (kept and predicted), until it is known to have arrived.
    pending: Option<DensityGrid>,
    /// The common estimate an answer replaced, reused for the next grid kept: no allocation a send.
    #[serde(skip)]
    spare: Option<DensityGrid>,
    sent_at: u64,
    retry_after: u64,
    /// The common estimate is not known yet (a new link): grids only, the first fused conservatively.
    opening: bool,
    /// A grid of ours went on this link (commit-on-send: what ends the opening).
    sent_grid: bool,
    /// A grid of the peer's was fused on this link: only the first is fused conservatively.
    got_grid: bool,
    pub counts: LinkCounts,
}

impl Link {
    /// The end `me` of the link to `peer`, both knowing only `prior`; a message unanswered for
    /// `retry_after` cycles is sent again (it must exceed the worst round trip).
    pub fn new(me: u32, peer: u32, prior: &DensityGrid, rule: Rule, retry_after: u64) -> Self {
        Self {
            channel: Channel::new(me, peer, prior),
            rule,
            next: 1,
            holds_turn: me < peer,
            last_sent: None,
            pending: None,
            spare: None,
            sent_at: 0,
            retry_after: retry_after.max(1),
            opening: false,
            sent_grid: false,
            got_grid: false,
            counts: LinkCounts::default(),
        }
    }

    /// A link made while the run goes on, between ends that may share information they got through
    /// others (a robot that died): nothing is known to be common until the first grids crossed.
    pub fn opening(me: u32, peer: u32, prior: &DensityGrid, rule: Rule, retry_after: u64) -> Self {
        Self {
            opening: true,
            ..Self::new(me, peer, prior, rule, retry_after)
        }
    }

    /// A grid from the peer into `node`: by the channel filter, or, for the first one on a new link
    /// (the answer to our own first grid included), conservatively. Dividing that answer by our
    /// grid would count twice what it shares with the answer on another new link of ours (both may
    /// hold a dead robot's news).
    fn fuse(&mut self, node: &mut DensityGrid, grid: &DensityGrid, scratch: &mut DensityGrid) -> Result<(), LinkError> {
        if self.opening && !self.got_grid {
            self.fuse_conservatively(node, grid, scratch)?;
        } else {
            self.channel.receive(node, grid, scratch).map_err(LinkError::Fusion)?;
        }
        self.got_grid = true;
        Ok(())
    }

    /// The first grid on a new link, fused without a common estimate: the peer's and ours may
    /// overlap, so a weighted geometric mean instead of the division.
    fn fuse_conservatively(
        &mut self,
        node: &mut DensityGrid,
        incoming: &DensityGrid,
        scratch: &mut DensityGrid,
    ) -> Result<(), LinkError> {
        crate::conservative::chernoff_into(node, incoming, scratch).map_err(LinkError::Fusion)?;
        std::mem::swap(node, scratch);
        self.channel.common.copy_from(incoming);
        self.counts.conservative += 1;
        Ok(())
    }

    /// The grid that would travel with a message sent again.
    pub fn pending(&self) -> Option<&DensityGrid> {
        self.pending.as_ref()
    }

    /// One step of the target's motion for every estimate the link reads. While a grid is in
    /// flight the common estimate is not read (`agreed` is the kept grid) and the answer replaces
    /// it (`receive`), so it is left as it is: one prediction a link instead of two.
    pub fn predict(&mut self, motion: &MotionModel, scratch: &mut MotionScratch) {
        match &mut self.pending {
            Some(p) => motion.predict(p, scratch),
            None => motion.predict(&mut self.channel.common, scratch),
        }
    }

    /// The common estimate as both ends will hold it once the message in flight is answered: what
    /// the division and the send rule use.
    pub fn agreed(&self) -> &DensityGrid {
        self.pending.as_ref().unwrap_or(&self.channel.common)
    }

    /// Takes a message from the peer. `incoming` is its grid (predicted to this cycle) for a grid
    /// message; `scratch` is where the fusion is computed before it replaces `node`.
    pub fn receive(
        &mut self,
        message: Message,
        node: &mut DensityGrid,
        incoming: Option<&DensityGrid>,
        scratch: &mut DensityGrid,
    ) -> Result<Receipt, LinkError> {
        if self.rule == Rule::CommitOnSend {
            self.fuse(node, incoming.ok_or(LinkError::NoGrid)?, scratch)?;
            self.opening &= !self.sent_grid;
            return Ok(Receipt::Fused);
        }
        if message.number < self.next {
            self.counts.duplicates += 1;
            // Our answer to it was lost: send it again now rather than after the retry time.
            if !self.holds_turn {
                self.sent_at = 0;
            }
            return Ok(Receipt::Duplicate);
        }
        if message.number > self.next || self.holds_turn {
            return Err(LinkError::OutOfOrder {
                expected: self.next,
                got: message.number,
            });
        }
        // The peer answered: what we sent arrived, and is common now; `replaced` holds the old one.
        let replaced = self.pending.take().map(|mut p| {
            std::mem::swap(&mut self.channel.common, &mut p);
            p
        });
        let fused = match message.kind {
            Kind::Pass => Ok(Receipt::Passed),
            Kind::Grid => incoming
                .ok_or(LinkError::NoGrid)
                .and_then(|g| self.fuse(node, g, scratch))
                .map(|()| Receipt::Fused),
        };
        let receipt = match fused {
            Ok(r) => r,
            Err(e) => {
                // Dropped as if it never came: our grid is still in flight, the common one as it was.
                if let Some(mut old) = replaced {
                    std::mem::swap(&mut self.channel.common, &mut old);
                    self.pending = Some(old);
                }
                return Err(e);
            }
        };
        if replaced.is_some() {
            self.opening = false;
            self.spare = replaced;
        }
        self.next += 1;
        self.holds_turn = true;
        self.last_sent = None;
        Ok(receipt)
    }

    /// What to send this cycle, given the node's estimate; None to stay quiet. The affinity to the
    /// channel is checked every cycle (it is what the log shows), on a link that is down too.
    pub fn outgoing(&mut self, node: &DensityGrid, d_thresh: f64, cycle: u64, link_up: bool) -> Option<Outgoing> {
        self.channel.affinity = crate::grid::hellinger(node.cells(), self.agreed().cells());
        if !link_up {
            return None;
        }
        // While the common estimate is unknown, only grids: the peer needs ours to fuse.
        let wants = self.channel.affinity < d_thresh || self.opening;
        match self.rule {
            Rule::CommitOnSend => (self.channel.my_turn(cycle) && wants).then_some(Outgoing {
                message: Message {
                    number: 0,
                    kind: Kind::Grid,
                },
                again: false,
            }),
            Rule::Acknowledged if self.holds_turn => Some(Outgoing {
                message: Message {
                    number: self.next,
                    kind: if wants { Kind::Grid } else { Kind::Pass },
                },
                again: false,
            }),
            Rule::Acknowledged => {
                let last = self.last_sent?;
                (cycle >= self.sent_at + self.retry_after).then_some(Outgoing {
                    message: last,
                    again: true,
                })
            }
        }
    }

    /// The message was handed to the radio (which may still lose it). `grid` is the grid as it
    /// travels (decoded, if it was encoded on the way): both ends hold that one.
    pub fn sent(&mut self, out: Outgoing, grid: Option<&DensityGrid>, cycle: u64) {
        self.sent_at = cycle;
        if out.again {
            self.counts.sent_again += 1;
            return;
        }
        match (out.message.kind, grid) {
            (Kind::Grid, Some(g)) => {
                self.counts.grids_sent += 1;
                self.sent_grid = true;
                match self.rule {
                    Rule::CommitOnSend => self.channel.sent(g),
                    Rule::Acknowledged => match &mut self.pending {
                        Some(p) => p.copy_from(g),
                        None => {
                            self.pending = Some(match self.spare.take() {
                                Some(mut p) if p.geom == g.geom => {
                                    p.copy_from(g);
                                    p
                                }
                                _ => g.clone(),
                            })
                        }
                    },
                }
            }
            _ => self.counts.passes_sent += 1,
        }
        if self.rule == Rule::Acknowledged {
            self.last_sent = Some(out.message);
            self.holds_turn = false;
            self.next += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asn_world::GridGeometry;

    const GEOM: GridGeometry = GridGeometry {
        width: 8,
        height: 1,
        resolution_m: 1.0,
        origin_m: [0.0, 0.0],
    };

    fn grid(w: &[f32]) -> DensityGrid {
        DensityGrid::from_weights(GEOM, w.to_vec()).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_turn_alternates_and_a_lost_message_is_sent_again_with_its_number() {
        let prior = grid(&[1.0; 8]);
        let (mut a, mut b) = (
            Link::new(0, 1, &prior, Rule::Acknowledged, 3),
            Link::new(1, 0, &prior, Rule::Acknowledged, 3),
        );
        let mut node_a = grid(&[1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        let mut node_b = prior.clone();
        let mut scratch = prior.clone();
        // a holds the turn first and has news: message 1, a grid.
        let out = a.outgoing(&node_a, -1e-6, 0, true).unwrap_or_else(|| panic!("a sends"));
        assert_eq!(
            out.message,
            Message {
                number: 1,
                kind: Kind::Grid
            }
        );
        a.sent(out, Some(&node_a), 0);
        assert!(b.outgoing(&node_b, -1e-6, 0, true).is_none(), "b waits for the turn");
        // Lost. After the retry time a sends message 1 again.
        assert!(a.outgoing(&node_a, -1e-6, 2, true).is_none());
        let again = a
            .outgoing(&node_a, -1e-6, 3, true)
            .unwrap_or_else(|| panic!("sent again"));
        assert!(again.again && again.message.number == 1);
        a.sent(again, a.pending().cloned().as_ref(), 3);
        let pending = a.pending().cloned();
        let r = b.receive(again.message, &mut node_b, pending.as_ref(), &mut scratch);
        assert_eq!(r, Ok(Receipt::Fused));
        assert_eq!(node_b.cells(), node_a.cells());
        // A late copy of message 1 is dropped.
        let r = b.receive(out.message, &mut node_b, Some(&node_a), &mut scratch);
        assert_eq!(r, Ok(Receipt::Duplicate));
        // b answers with a pass; a then holds the common grid it sent, and the turn.
        let pass = b
            .outgoing(&node_b, -1e-6, 4, true)
            .unwrap_or_else(|| panic!("b answers"));
        assert_eq!(
            pass.message,
            Message {
                number: 2,
                kind: Kind::Pass
            }
        );
        b.sent(pass, None, 4);
        assert_eq!(
            a.receive(pass.message, &mut node_a, None, &mut scratch),
            Ok(Receipt::Passed)
        );
        assert_eq!(a.channel.common.cells(), node_a.cells());
        assert_eq!(b.channel.common.cells(), node_a.cells());
        assert!(
            a.outgoing(&node_a, -1e-6, 5, true)
                .is_some_and(|o| o.message.number == 3)
        );
        let _ = &mut node_a;
    }

    #[test]
    fn an_answer_whose_fusion_is_refused_leaves_the_link_as_it_was() {
        let prior = grid(&[1.0; 8]);
        let (mut a, mut b) = (
            Link::new(0, 1, &prior, Rule::Acknowledged, 3),
            Link::new(1, 0, &prior, Rule::Acknowledged, 3),
        );
        let mut node_a = grid(&[1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let (mut node_b, mut scratch) = (prior.clone(), prior.clone());
        let out = a.outgoing(&node_a, -1e-6, 0, true).unwrap_or_else(|| panic!("a sends"));
        a.sent(out, Some(&node_a), 0);
        let r = b.receive(out.message, &mut node_b, Some(&node_a), &mut scratch);
        assert_eq!(r, Ok(Receipt::Fused));
        // b answers with a grid holding mass only where a holds none: a cannot fuse it.
        node_b = grid(&[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        let answer = b
            .outgoing(&node_b, -1e-6, 1, true)
            .unwrap_or_else(|| panic!("b answers"));
        assert_eq!(answer.message.kind, Kind::Grid);
        b.sent(answer, Some(&node_b), 1);
        let before = node_a.clone();
        let r = a.receive(answer.message, &mut node_a, Some(&node_b), &mut scratch);
        assert!(matches!(r, Err(LinkError::Fusion(_))), "{r:?}");
        assert_eq!(node_a, before);
        assert_eq!(a.pending(), Some(&before), "a's grid is still in flight");
        assert_eq!(a.channel.common, prior, "the common estimate is as it was");
        // The same message again, with a grid a can fuse, is taken in its turn.
        let replaced = a.channel.common.cells().as_ptr();
        let r = a.receive(answer.message, &mut node_a, Some(&prior), &mut scratch);
        assert_eq!(r, Ok(Receipt::Fused));
        assert_eq!(a.pending(), None);
        // The next grid a keeps is written into the common estimate the answer replaced.
        let out = a.outgoing(&node_a, 1.0, 2, true).unwrap_or_else(|| panic!("a sends"));
        a.sent(out, Some(&node_a), 2);
        assert_eq!(a.pending(), Some(&node_a));
        assert_eq!(a.pending().map(|p| p.cells().as_ptr()), Some(replaced), "no new grid");
    }

    #[test]
    fn a_grid_in_flight_is_predicted_and_becomes_what_both_ends_hold_when_answered() {
        let map = crate::filter_map::FilterMap::from_mask(GEOM, vec![false; 8]);
        let walk = crate::motion::RandomWalk {
            sigma_m_s: 0.5,
            dt_s: 1.0,
        };
        let motion = MotionModel::new(&map, walk).unwrap_or_else(|e| panic!("{e}"));
        let mut ms = motion.scratch();
        let prior = grid(&[1.0; 8]);
        let (mut a, mut b) = (
            Link::new(0, 1, &prior, Rule::Acknowledged, 10),
            Link::new(1, 0, &prior, Rule::Acknowledged, 10),
        );
        let mut node_a = grid(&[1.0, 6.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        let (mut node_b, mut scratch) = (prior.clone(), prior.clone());
        let out = a.outgoing(&node_a, -1e-6, 0, true).unwrap_or_else(|| panic!("a sends"));
        a.sent(out, Some(&node_a), 0);
        assert_eq!(
            b.receive(out.message, &mut node_b, Some(&node_a), &mut scratch),
            Ok(Receipt::Fused)
        );
        // Three cycles before the answer: every estimate steps, the kept grid with them.
        let mut sent = node_a.clone();
        for _ in 0..3 {
            for g in [&mut node_a, &mut node_b, &mut sent] {
                motion.predict(g, &mut ms);
            }
            a.predict(&motion, &mut ms);
            b.predict(&motion, &mut ms);
        }
        assert_eq!(
            a.agreed().cells(),
            sent.cells(),
            "the send rule reads the kept grid, predicted"
        );
        let pass = b
            .outgoing(&node_b, -1e-6, 3, true)
            .unwrap_or_else(|| panic!("b answers"));
        b.sent(pass, None, 3);
        assert_eq!(
            a.receive(pass.message, &mut node_a, None, &mut scratch),
            Ok(Receipt::Passed)
        );
        // Both ends hold the same common estimate, bit for bit: the grid sent, stepped three times.
        assert_eq!(a.channel.common.cells(), b.channel.common.cells());
        assert_eq!(a.channel.common.cells(), sent.cells());
    }

    #[test]
    fn a_link_restored_from_its_bytes_sends_the_same_message_again_and_goes_on() {
        let prior = grid(&[1.0; 8]);
        let (mut a, mut b) = (
            Link::new(0, 1, &prior, Rule::Acknowledged, 3),
            Link::new(1, 0, &prior, Rule::Acknowledged, 3),
        );
        let node_a = grid(&[1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 3.0, 1.0]);
        let (mut node_b, mut scratch) = (prior.clone(), prior.clone());
        let out = a.outgoing(&node_a, -1e-6, 0, true).unwrap_or_else(|| panic!("a sends"));
        a.sent(out, Some(&node_a), 0);
        // b got message 1; a's process died before it heard the answer, and is restored.
        assert_eq!(
            b.receive(out.message, &mut node_b, Some(&node_a), &mut scratch),
            Ok(Receipt::Fused)
        );
        let bytes = postcard::to_allocvec(&a).unwrap_or_else(|e| panic!("{e}"));
        let mut a: Link = postcard::from_bytes(&bytes).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(postcard::to_allocvec(&a).ok(), Some(bytes));
        // The answer was lost with the dead process: a sends message 1 again, with the kept grid.
        let again = a
            .outgoing(&node_a, -1e-6, 3, true)
            .unwrap_or_else(|| panic!("sent again"));
        assert!(again.again && again.message == out.message);
        assert_eq!(a.pending().map(|p| p.cells().to_vec()), Some(node_a.cells().to_vec()));
        a.sent(again, a.pending().cloned().as_ref(), 3);
        let pending = a.pending().cloned();
        let before = node_b.clone();
        // b drops the copy: nothing is fused twice.
        assert_eq!(
            b.receive(again.message, &mut node_b, pending.as_ref(), &mut scratch),
            Ok(Receipt::Duplicate)
        );
        assert_eq!(node_b.cells(), before.cells());
        let pass = b
            .outgoing(&node_b, -1e-6, 4, true)
            .unwrap_or_else(|| panic!("b answers"));
        b.sent(pass, None, 4);
        let mut node_a = node_a;
        assert_eq!(
            a.receive(pass.message, &mut node_a, None, &mut scratch),
            Ok(Receipt::Passed)
        );
        assert_eq!(a.channel.common.cells(), b.channel.common.cells());
    }

    #[test]
    fn a_grid_read_back_must_be_a_pseudo_pdf_of_its_geometry() {
        let g = grid(&[1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 3.0, 1.0]);
        let bytes = postcard::to_allocvec(&g).unwrap_or_else(|e| panic!("{e}"));
        let back: DensityGrid = postcard::from_bytes(&bytes).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, g);
        let nan = DensityGrid::from_parts(GEOM, vec![f32::NAN; 8], 1.0);
        let bytes = postcard::to_allocvec(&nan).unwrap_or_else(|e| panic!("{e}"));
        assert!(postcard::from_bytes::<DensityGrid>(&bytes).is_err());
        let short = DensityGrid::from_parts(GEOM, vec![0.5; 2], 1.0);
        let bytes = postcard::to_allocvec(&short).unwrap_or_else(|e| panic!("{e}"));
        assert!(postcard::from_bytes::<DensityGrid>(&bytes).is_err());
    }

    #[test]
    fn a_message_out_of_turn_is_refused() {
        let prior = grid(&[1.0; 8]);
        let mut a = Link::new(0, 1, &prior, Rule::Acknowledged, 3);
        let (mut node, mut scratch) = (prior.clone(), prior.clone());
        let err = a.receive(
            Message {
                number: 1,
                kind: Kind::Pass,
            },
            &mut node,
            None,
            &mut scratch,
        );
        assert_eq!(err, Err(LinkError::OutOfOrder { expected: 1, got: 1 }));
    }

    #[test]
    fn two_links_opening_at_once_do_not_count_twice_what_both_peers_share() {
        // A hub died; leaf 0 knew P, leaves 1 and 2 both knew P and Q (Q came through the hub
        // but had not reached 0). 0 opens links to both and sends P on each; each answers P + Q.
        let prior = grid(&[1.0; 8]);
        let p = [0.9f32, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2];
        let q = [0.2f32, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];
        // The prior times likelihoods, volumes kept: P_k as a filter would hold it.
        let know = |looks: &[&[f32; 8]]| {
            let mut g = prior.clone();
            for l in looks {
                g.cells_mut().iter_mut().zip(l.iter()).for_each(|(c, v)| *c *= v);
                g.renormalise().unwrap_or_else(|e| panic!("{e}"));
            }
            g
        };
        let mut node0 = know(&[&p]);
        let both = know(&[&p, &q]);
        let mut scratch = prior.clone();
        let mut links: Vec<(Link, Link, DensityGrid)> = (1..=2)
            .map(|k| {
                (
                    Link::opening(0, k, &prior, Rule::Acknowledged, 3),
                    Link::opening(k, 0, &prior, Rule::Acknowledged, 3),
                    both.clone(),
                )
            })
            .collect();
        let firsts: Vec<DensityGrid> = links.iter().map(|_| node0.clone()).collect();
        for ((a, b, leaf), first) in links.iter_mut().zip(&firsts) {
            let out = a.outgoing(&node0, -1e-6, 0, true).unwrap_or_else(|| panic!("0 sends"));
            assert_eq!(out.message.kind, Kind::Grid, "a new link starts with a grid");
            a.sent(out, Some(first), 0);
            b.receive(out.message, leaf, Some(first), &mut scratch)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        for (a, b, leaf) in links.iter_mut() {
            let out = b
                .outgoing(leaf, -1e-6, 1, true)
                .unwrap_or_else(|| panic!("the leaf answers"));
            assert_eq!(out.message.kind, Kind::Grid);
            b.sent(out, Some(leaf), 1);
            let answer = leaf.clone();
            a.receive(out.message, &mut node0, Some(&answer), &mut scratch)
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(a.agreed(), b.agreed(), "both ends hold the answer as common");
        }
        // Everyone together knows P and Q once each: 0 must not claim Q twice.
        for i in 0..8 {
            assert!(node0.mass_at(i) >= both.mass_at(i) * (1.0 - 1e-4), "cell {i}");
        }
    }
}
