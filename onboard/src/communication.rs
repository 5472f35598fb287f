//! Stage 3, communication: the links to the tree neighbours, their channel filters and the team table.
//! Each link runs the channel protocol of `asn_search::link` through the link's radio: neighbours'
//! frames from earlier cycles are checked and their grids fused; ours is offered to the radio when
//! its channel's Hellinger affinity has fallen below the threshold; the team table travels every
//! cycle. In lockstep every directed link carries one frame a cycle (empty when the radio carries
//! nothing), and a cycle starts only once the neighbours' frames of the last one are here.

use std::sync::Arc;
use std::time::Duration;

use asn_runtime::prelude::*;
use asn_search::codec::Codec;
use asn_search::grid::{DensityGrid, check_cells};
use asn_search::link::{Kind, LinkError, Receipt};
use asn_search::motion::{MotionModel, MotionScratch};
use asn_search::team::{MergeError, Team};
use asn_world::msg::{GridHeader, LinkHeader, TeamHeader, frame};
use asn_world::scenario::Encoding;

use crate::belief::{LinkSummary, NodeCtx};
use crate::frames::{self, Content, Decoder};
use crate::opener::{Link, LinkOpener, TeamLink};
use crate::radio::Verdict;
use crate::security::Refusal;
use crate::tree_view::TreeView;

mod checkpoint;

/// How long a lockstep cycle waits for a neighbour's frame of the last cycle (it was sent before
/// the neighbour reported that cycle done, so only a transport that failed takes this long).
const FRAME_WAIT: Duration = Duration::from_secs(10);

pub struct Communication {
    me: u32,
    lockstep: bool,
    d_thresh: f64,
    encoding: Encoding,
    motion: Arc<MotionModel>,
    scratch: MotionScratch,
    links: Vec<Link>,
    /// Empty unless robots share positions.
    team_links: Vec<TeamLink>,
    team: Option<Team>,
    /// A received grid, predicted to this cycle.
    incoming: DensityGrid,
    /// Where a fusion is computed before it replaces the estimate (kept only if it is a pseudo-PDF).
    fused: DensityGrid,
    /// Our grid as it travelled, decoded (quantised links): what both ends keep.
    sent: DensityGrid,
    codec: Codec,
    decoder: Decoder,
    /// Who is alive and the tree in force, and what opens the links it adds (None: the
    /// scenario's tree for the whole run, as in tests of the stage alone).
    tree: Option<(TreeView, LinkOpener)>,
    /// What the links dropped with a tree change did, so that the report keeps it.
    retired: crate::belief::Traffic,
    retired_conservative: u64,
    last_cycle: Option<u64>,
    /// What each link sends this cycle, decided before anything is published.
    sends: Vec<Send>,
    /// Where the node's state is kept every cycle (`on_crash = "restart"`).
    checkpoint: Option<asn_runtime::checkpoint::Checkpoint>,
    /// Restored from a checkpoint, and not run since.
    resumed: bool,
    /// The first cycle run after a restart: frames sent before it are dropped.
    drop_before: Option<u64>,
}

/// What a link publishes this cycle, besides a delayed frame that is due.
#[derive(Clone, Copy)]
enum Send {
    /// Nothing went on the air now.
    Nothing,
    /// A pass.
    Pass(LinkHeader),
    /// A raw grid: the estimate (fresh) or the kept grid (sent again), published straight from it.
    Estimate(LinkHeader),
    Pending(LinkHeader),
    /// An encoded grid, in the link's `last_grid`.
    Encoded(LinkHeader),
}

impl Communication {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        me: u32,
        lockstep: bool,
        d_thresh: f64,
        encoding: Encoding,
        motion: Arc<MotionModel>,
        links: Vec<Link>,
        team: Option<(Team, Vec<TeamLink>)>,
        prior: &DensityGrid,
        tree: Option<(TreeView, LinkOpener)>,
    ) -> Self {
        let (team, team_links) = match team {
            Some((t, l)) => (Some(t), l),
            None => (None, Vec::new()),
        };
        let cells = prior.cells().len();
        Self {
            me,
            lockstep,
            d_thresh,
            encoding,
            scratch: motion.scratch(),
            motion,
            links,
            team_links,
            team,
            incoming: prior.clone(),
            fused: prior.clone(),
            sent: prior.clone(),
            codec: Codec::with_capacity(cells),
            decoder: Decoder::new(cells),
            tree,
            retired: Default::default(),
            retired_conservative: 0,
            last_cycle: None,
            sends: Vec::with_capacity(16),
            checkpoint: None,
            resumed: false,
            drop_before: None,
        }
    }

    /// Keeps the node's state in `checkpoint` every cycle, before anything is published.
    pub fn with_checkpoint(mut self, checkpoint: asn_runtime::checkpoint::Checkpoint) -> Self {
        self.checkpoint = Some(checkpoint);
        self
    }

    /// Follows the membership; when the tree changes, drops the links to robots given up for dead
    /// and opens the new ones (allocating: a tree changes a handful of times in a run).
    fn follow_tree(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let Some((view, opener)) = &mut self.tree else {
            return Ok(());
        };
        let wait = if self.lockstep { FRAME_WAIT } else { Duration::ZERO };
        let (changed, arrived) = view.update(c.cycle, wait)?;
        if self.lockstep && !arrived {
            ctx.tally.frames_late += 1;
        }
        let Some(neighbours) = changed else { return Ok(()) };
        let keep = |p: u32| neighbours.contains(&(p as usize));
        for l in self.links.iter().filter(|l| !keep(l.peer)) {
            link_traffic(l, &mut self.retired);
            self.retired_conservative += l.proto.counts.conservative;
        }
        for l in self.team_links.iter().filter(|l| !keep(l.peer)) {
            team_traffic(l, &mut self.retired);
        }
        self.links.retain(|l| keep(l.peer));
        self.team_links.retain(|l| keep(l.peer));
        let first = c.cycle + 1;
        for &p in &neighbours {
            if !self.links.iter().any(|l| l.peer as usize == p) {
                self.links.push(
                    opener
                        .link(p, view.epoch, first)
                        .map_err(|e| StageError::failed("communication", e))?,
                );
            }
            if self.team.is_some() && !self.team_links.iter().any(|l| l.peer as usize == p) {
                let t = opener
                    .team_link(p, first)
                    .map_err(|e| StageError::failed("communication", e))?;
                self.team_links.extend(t);
            }
        }
        ctx.faults.tree_changes = view.changes;
        Ok(())
    }

    /// Whether `peer` sent frames of `cycle`: it was alive then and the link existed.
    fn expects(tree: &Option<(TreeView, LinkOpener)>, peer: u32, first_frame: u64, cycle: u64) -> bool {
        cycle >= first_frame && tree.as_ref().is_none_or(|(v, _)| v.alive_through(peer as usize, cycle))
    }

    /// Reads: `belief.grid`, `belief.pose`, the neighbours' link and team topics. Writes:
    /// `belief.grid` (fused), our link and team topics, `teammates` and `links` for the later stages.
    pub fn communicate(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        if std::mem::take(&mut self.resumed) {
            self.drop_before = Some(c.cycle);
        }
        ctx.first_cycle.get_or_insert(c.cycle);
        self.follow_tree(ctx, c)?;
        // One step per cycle since the last one run, as the estimate (both ends predict alike).
        let steps = self.last_cycle.map_or(1, |l| c.cycle.saturating_sub(l).max(1));
        self.last_cycle = Some(c.cycle);
        for l in &mut self.links {
            for _ in 0..steps {
                l.proto.predict(&self.motion, &mut self.scratch);
            }
        }
        self.receive_frames(ctx, c)?;
        self.send_frames(ctx, c)?;
        self.exchange_team(ctx, c)?;
        ctx.links.affinity_to_channel_min = self.links.iter().map(|l| l.proto.channel.affinity).fold(0.0, f64::min);
        ctx.traffic = self.traffic();
        ctx.faults.conservative_fusions =
            self.retired_conservative + self.links.iter().map(|l| l.proto.counts.conservative).sum::<u64>();
        Ok(())
    }

    /// Whether cycle `cycle` waits for the frame `peer` sent in the last one: in lockstep, on a link
    /// that existed then, and not when that frame went to a process that has since died (a restart).
    fn waits_for(
        (lockstep, drop_before): (bool, Option<u64>),
        tree: &Option<(TreeView, LinkOpener)>,
        peer: u32,
        first_frame: u64,
        cycle: u64,
    ) -> bool {
        lockstep
            && cycle > 0
            && drop_before.is_none_or(|f| cycle > f)
            && Self::expects(tree, peer, first_frame, cycle - 1)
    }

    fn receive_frames(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let geom = ctx.belief.grid.geom;
        let cells = geom.len();
        for i in 0..self.links.len() {
            let (peer, first) = (self.links[i].peer, self.links[i].first_frame);
            let waits = Self::waits_for((self.lockstep, self.drop_before), &self.tree, peer, first, c.cycle);
            let l = &mut self.links[i];
            if waits && !l.rx.wait_through(c.cycle - 1, FRAME_WAIT) {
                ctx.tally.frames_late += 1;
                ctx.warn(
                    c.cycle,
                    "link frame",
                    "the peer's frame of the cycle before did not come within 10 s; the cycle went on without it",
                );
            }
            while let Some(sample) = next_frame(&mut l.rx, self.lockstep, c.cycle)? {
                let h = *sample.header();
                if self.drop_before.is_some_and(|first| h.cycle < first) {
                    continue;
                }
                if h.epoch != l.epoch {
                    drop(sample);
                    ctx.faults.other_tree_frames += 1;
                    continue;
                }
                let message = match frames::check(&h, sample.payload().len(), &geom, l.peer, c.cycle) {
                    Ok(Content::Empty) => continue,
                    Ok(Content::Message(m)) => m,
                    Err((kind, why)) => {
                        drop(sample);
                        ctx.reject(c.cycle, "link frame", kind, why);
                        continue;
                    }
                };
                let grid = if message.kind == Kind::Grid {
                    let read = if h.encoding == frame::QUANTISED {
                        self.decoder.decode(&h, sample.payload(), &mut self.incoming)
                    } else {
                        self.decoder.check_raw(sample.payload(), cells).map(|()| {
                            // Read in place: the first prediction (or the copy) reads the sample.
                            if h.grid_cycle < c.cycle {
                                self.motion.predict_from(
                                    sample.payload(),
                                    h.volume,
                                    &mut self.incoming,
                                    &mut self.scratch,
                                );
                            } else {
                                self.incoming.copy_from_slice(sample.payload(), h.volume);
                            }
                        })
                    };
                    drop(sample);
                    if let Err(why) = read {
                        ctx.reject(c.cycle, "link frame", Refusal::BadGrid, why);
                        continue;
                    }
                    // A raw grid had its first step above; a decoded one has all of them here.
                    let first = if h.encoding == frame::RAW && h.grid_cycle < c.cycle {
                        1
                    } else {
                        0
                    };
                    for _ in (h.grid_cycle + first)..c.cycle {
                        self.motion.predict(&mut self.incoming, &mut self.scratch);
                    }
                    // Checked again in our own memory: what was read in place could have changed.
                    if check_cells(self.incoming.cells()).is_err() {
                        ctx.reject(
                            c.cycle,
                            "link frame",
                            Refusal::BadGrid,
                            "its grid changed while it was read",
                        );
                        continue;
                    }
                    Some(&self.incoming)
                } else {
                    drop(sample);
                    None
                };
                match l.proto.receive(message, &mut ctx.belief.grid, grid, &mut self.fused) {
                    Ok(Receipt::Fused | Receipt::Passed | Receipt::Duplicate) => {}
                    Err(LinkError::OutOfOrder { .. }) => ctx.reject(
                        c.cycle,
                        "link frame",
                        Refusal::OutOfOrder,
                        "its number is out of the link's order",
                    ),
                    Err(LinkError::NoGrid) => ctx.reject(
                        c.cycle,
                        "link frame",
                        Refusal::Malformed,
                        "a grid message without its grid",
                    ),
                    Err(LinkError::Fusion(_)) => ctx.reject(
                        c.cycle,
                        "link frame",
                        Refusal::BadGrid,
                        "its fusion is no pseudo-PDF (no mass, or not finite)",
                    ),
                }
            }
        }
        Ok(())
    }

    /// The message link `i` sends this cycle, offered to its radio: what is left to publish now (a
    /// message the radio delays is held in the link's delay line instead).
    fn offer(&mut self, i: usize, grid: &DensityGrid, cycle: u64, summary: &mut LinkSummary) -> Send {
        let l = &mut self.links[i];
        let Some(out) = l.proto.outgoing(grid, self.d_thresh, cycle, !l.down.down_at(cycle)) else {
            return Send::Nothing;
        };
        let m = out.message;
        let raw_grid = |g: &DensityGrid| frames::header(self.me, m, cycle, Some((g, cycle)), Encoding::Raw);
        // The frame as it goes on the air.
        let (send, payload_words) = match (m.kind, out.again, self.encoding) {
            (Kind::Pass, ..) => (Send::Pass(frames::header(self.me, m, cycle, None, self.encoding)), 0),
            // A raw grid sent again is the kept one as it is now: the receiver then holds it exactly.
            (Kind::Grid, true, Encoding::Raw) => match l.proto.pending() {
                Some(p) => (Send::Pending(raw_grid(p)), p.cells().len()),
                None => return Send::Nothing,
            },
            // An encoded one goes again as it went, from its own cycle: predicted by the receiver
            // as the sender predicted what it kept.
            (Kind::Grid, true, Encoding::Quantised) => {
                let h = LinkHeader { cycle, ..l.last_grid.0 };
                (Send::Encoded(h), l.last_grid.1.len())
            }
            (Kind::Grid, false, Encoding::Raw) => (Send::Estimate(raw_grid(grid)), grid.cells().len()),
            (Kind::Grid, false, Encoding::Quantised) => {
                let bytes = self.codec.encode(grid);
                let n = bytes.len() as u32;
                let (h, words) = &mut l.last_grid;
                frames::pack(bytes, words);
                *h = frames::header(self.me, m, cycle, Some((grid, cycle)), Encoding::Quantised);
                h.bytes = n;
                (Send::Encoded(*h), words.len())
            }
        };
        let bytes = payload_words * 4 + std::mem::size_of::<LinkHeader>();
        let verdict = l.radio.offer(cycle, bytes);
        if verdict == Verdict::Busy {
            return Send::Nothing;
        }
        // What the receiver will hold of a fresh grid: the estimate, or its decoded encoding.
        let travels = match send {
            Send::Estimate(_) => Some(grid),
            Send::Encoded(h) if !out.again => match self.decoder.decode(&h, &l.last_grid.1, &mut self.sent) {
                Ok(()) => Some(&self.sent),
                // Cannot happen for an estimate that is a pseudo-PDF: nothing is sent then.
                Err(_) => return Send::Nothing,
            },
            _ => None,
        };
        l.proto.sent(out, travels, cycle);
        if m.kind == Kind::Grid {
            summary.messages_sent += 1;
            summary.bytes_sent += bytes as u64;
        }
        let at = match verdict {
            Verdict::Deliver { at } => at,
            _ => return Send::Nothing,
        };
        if at == cycle && l.delayed.is_empty() {
            return send;
        }
        match send {
            Send::Pass(h) => l.delayed.hold(at, h, &[]),
            Send::Estimate(h) => l.delayed.hold(at, h, grid.cells()),
            Send::Pending(h) => {
                if let Some(p) = l.proto.pending() {
                    l.delayed.hold(at, h, p.cells())
                }
            }
            Send::Encoded(h) => l.delayed.hold(at, h, &l.last_grid.1),
            Send::Nothing => {}
        }
        Send::Nothing
    }

    /// Decides every link's message, keeps the checkpoint, then publishes: a node restarted from
    /// it sends again what it may have sent, never something else under the same number.
    fn send_frames(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.sends.clear();
        for i in 0..self.links.len() {
            let send = if c.cycle < self.links[i].first_frame {
                Send::Nothing
            } else {
                self.offer(i, &ctx.belief.grid, c.cycle, &mut ctx.links)
            };
            self.sends.push(send);
        }
        if let Err(e) = self.save(ctx, c.cycle) {
            return Err(StageError::failed("communication", format!("checkpoint: {e}")));
        }
        for i in 0..self.links.len() {
            let first = self.links[i].first_frame;
            if c.cycle < first {
                continue;
            }
            // A peer that died meanwhile will never read: not waited for.
            let peer = self.links[i].peer;
            if c.cycle == first && first > 0 && Self::expects(&self.tree, peer, 0, c.cycle - 1) {
                wait_matched(&self.links[i].tx);
            }
            let send = self.sends[i];
            let l = &mut self.links[i];
            let epoch = l.epoch;
            let tx = &l.tx;
            let publish = |h: LinkHeader, p: &[f32]| tx.publish(LinkHeader { epoch, ..h }, p);
            // A delayed frame due now goes first; a fresh one due now was held for the next cycle.
            let released = l
                .delayed
                .release(c.cycle, |h, p| publish(LinkHeader { cycle: c.cycle, ..*h }, p));
            let empty = frames::empty(self.me, c.cycle);
            match (released, send) {
                (Some(r), _) => r?,
                (None, Send::Pass(h)) => publish(h, &[])?,
                (None, Send::Estimate(h)) => publish(h, ctx.belief.grid.cells())?,
                (None, Send::Pending(h)) => match l.proto.pending() {
                    Some(p) => publish(h, p.cells())?,
                    None => publish(empty, &[])?,
                },
                (None, Send::Encoded(h)) => publish(h, &l.last_grid.1)?,
                (None, Send::Nothing) if self.lockstep => publish(empty, &[])?,
                (None, Send::Nothing) => {}
            }
        }
        Ok(())
    }

    /// Merges the neighbours' team tables from earlier cycles, then sends ours (with this cycle's
    /// pose) to every neighbour, and leaves the nearest teammates for planning.
    fn exchange_team(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        let (drop_before, lockstep) = (self.drop_before, self.lockstep);
        let Some(team) = &mut self.team else { return Ok(()) };
        for i in 0..self.team_links.len() {
            let (peer, first) = (self.team_links[i].peer, self.team_links[i].first_frame);
            let waits = Self::waits_for((lockstep, drop_before), &self.tree, peer, first, c.cycle);
            let l = &mut self.team_links[i];
            if waits && !l.rx.wait_through(c.cycle - 1, FRAME_WAIT) {
                ctx.tally.frames_late += 1;
                ctx.warn(
                    c.cycle,
                    "team table",
                    "the peer's table of the cycle before did not come within 10 s; the cycle went on without it",
                );
            }
            while let Some(sample) = next_frame(&mut l.rx, lockstep, c.cycle)? {
                if drop_before.is_some_and(|first| sample.header().cycle < first) {
                    continue;
                }
                let h = *sample.header();
                if h.sender != l.peer {
                    ctx.reject(
                        c.cycle,
                        "team table",
                        Refusal::WrongSender,
                        "its sender is not the link's peer",
                    );
                    continue;
                }
                if h.cycle > c.cycle {
                    ctx.reject(
                        c.cycle,
                        "team table",
                        Refusal::FromTheFuture,
                        "its cycle is from the future",
                    );
                    continue;
                }
                // An empty table only marks the cycle.
                if sample.payload().is_empty() {
                    continue;
                }
                if let Err(e) = team.merge(sample.payload(), h.cycle) {
                    let kind = match e {
                        MergeError::HeardFromTheFuture => Refusal::HeardFromTheFuture,
                        MergeError::Length | MergeError::NotFinite => Refusal::Malformed,
                    };
                    ctx.reject(c.cycle, "team table", kind, e.why());
                }
            }
        }
        let pose = ctx.belief.pose;
        team.report_own(c.cycle, pose.x_m, pose.y_m);
        let header = TeamHeader {
            sender: self.me,
            _pad: 0,
            cycle: c.cycle,
        };
        let bytes = std::mem::size_of_val(team.entries()) + std::mem::size_of::<TeamHeader>();
        for l in &mut self.team_links {
            if c.cycle < l.first_frame {
                continue;
            }
            if c.cycle == l.first_frame && l.first_frame > 0 && Self::expects(&self.tree, l.peer, 0, c.cycle - 1) {
                wait_matched(&l.tx);
            }
            let verdict = (!l.down.down_at(c.cycle)).then(|| l.radio.offer(c.cycle, bytes));
            if matches!(verdict, Some(Verdict::Deliver { .. } | Verdict::Lost)) {
                ctx.tally.team_messages_sent += 1;
                ctx.tally.team_bytes_sent += bytes as u64;
            }
            if let Some(Verdict::Deliver { at }) = verdict {
                if at == c.cycle && l.delayed.is_empty() {
                    l.tx.publish(header, team.entries())?;
                    continue;
                }
                l.delayed.hold(at, header, team.entries());
            }
            let released = l
                .delayed
                .release(c.cycle, |h, p| l.tx.publish(TeamHeader { cycle: c.cycle, ..*h }, p));
            match released {
                Some(r) => r?,
                // An empty table marks the cycle.
                None if self.lockstep => l.tx.publish(header, &[])?,
                None => {}
            }
        }
        team.nearest_others(c.cycle, pose.x_m, pose.y_m, &mut ctx.teammates);
        ctx.tally.teammates_known = team.known();
        Ok(())
    }

    /// What the links and their radios did over the run.
    pub fn traffic(&self) -> crate::belief::Traffic {
        let mut t = self.retired;
        for l in &self.links {
            link_traffic(l, &mut t);
        }
        for l in &self.team_links {
            team_traffic(l, &mut t);
        }
        t
    }
}

impl Stage<NodeCtx> for Communication {
    fn name(&self) -> &'static str {
        "communication"
    }

    fn process(&mut self, ctx: &mut NodeCtx, c: &CycleInfo) -> Result<(), StageError> {
        self.communicate(ctx, c)
    }
}

fn link_traffic(l: &Link, t: &mut crate::belief::Traffic) {
    let c = l.proto.counts;
    t.grids_sent += c.grids_sent;
    t.passes_sent += c.passes_sent;
    t.sent_again += c.sent_again;
    t.duplicates += c.duplicates;
    t.radio.add(&l.radio.counts);
    transport_traffic(&l.rx, t);
}

fn team_traffic(l: &TeamLink, t: &mut crate::belief::Traffic) {
    t.team_radio.add(&l.radio.counts);
    transport_traffic(&l.rx, t);
}

/// What a link's transport dropped: samples a full queue lost, and what it refused (payloads that
/// did not fit, samples stamped far ahead), which the report counts with the node's refusals.
fn transport_traffic<E: Wire, H: Wire>(rx: &CycleReader<E, H>, t: &mut crate::belief::Traffic) {
    let (malformed, overflowed) = rx.reader().losses();
    t.transport_dropped += overflowed;
    t.malformed += malformed;
    t.beyond_horizon += rx.beyond_horizon();
}

/// How long a link made while the run goes on waits for its reader over Zenoh before its first
/// frame (the peer made it a cycle ago; a sample sent before it is known would be lost).
const MATCH_WAIT: Duration = Duration::from_secs(10);

/// The next frame `rx` holds for cycle `cycle`: in lockstep one sent before it, else any.
fn next_frame<E: Wire, H: Wire>(
    rx: &mut CycleReader<E, H>,
    lockstep: bool,
    cycle: u64,
) -> Result<Option<Received<E, H>>, asn_runtime::transport::ReceiveError> {
    if lockstep { rx.next_before(cycle) } else { rx.next_any() }
}

fn wait_matched<E: Wire, H: Wire>(tx: &Writer<E, H>) {
    let t0 = std::time::Instant::now();
    while !tx.matched() && t0.elapsed() < MATCH_WAIT {
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The header of an estimate a node publishes in cycle `c` (for the monitor).
pub fn grid_header(sender: u32, grid: &DensityGrid, c: &CycleInfo) -> GridHeader {
    let g = grid.geom;
    GridHeader {
        sender,
        width: g.width as u32,
        cycle: c.cycle,
        stamp_ns: c.stamp_ns,
        height: g.height as u32,
        resolution_m: g.resolution_m as f32,
        origin_m: [g.origin_m[0] as f32, g.origin_m[1] as f32],
        volume: grid.volume(),
    }
}
