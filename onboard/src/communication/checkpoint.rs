//! The node's checkpoint (`on_crash = "restart"`): written every cycle by communication once the
//! cycle's messages are decided and before any is published, so that a node started again resends
//! exactly what its peers may have had from it (a copy they drop), never a different message under
//! the same number. It holds the estimate, the pose, each link's protocol state (channel estimate,
//! numbers, the unacknowledged grid), its radio and the frames it delays, the team table, the tree
//! in force and the counts of the report. What the other stages keep from cycle to cycle is
//! nothing but the estimate's cycle (`Fusion::resumed`).

use asn_runtime::checkpoint::{Checkpoint, CheckpointError, Saved};
use asn_world::Pose2;
use asn_world::msg::{LinkHeader, TeamEntry, TeamHeader};

use super::Communication;
use crate::belief::NodeCtx;
use crate::opener::{Link, TeamLink};
use crate::radio::{DelayLine, RadioState};

fn put_delayed<H: asn_runtime::topic::Wire, E: asn_runtime::topic::Wire>(
    ck: &mut Checkpoint,
    d: &DelayLine<H, E>,
) -> Result<(), CheckpointError> {
    let frames = d.frames();
    ck.put(&frames.len())?;
    for (at, h, payload) in frames {
        ck.put(&at)?;
        ck.put_pod(std::slice::from_ref(h));
        ck.put_pod(payload);
    }
    Ok(())
}

fn take_delayed<H: asn_runtime::topic::Wire, E: asn_runtime::topic::Wire>(
    s: &mut Saved,
    d: &mut DelayLine<H, E>,
    max_len: usize,
) -> Result<(), CheckpointError> {
    let n: usize = s.take()?;
    for _ in 0..n.min(1024) {
        let at: u64 = s.take()?;
        let h: H = s.take_one()?;
        let payload: Vec<E> = s.take_pod()?;
        if payload.len() > max_len {
            return Err(CheckpointError::Mismatch("a delayed frame longer than its topic"));
        }
        d.hold(at, h, &payload);
    }
    Ok(())
}

impl Communication {
    /// Writes the checkpoint of `cycle`, if this node keeps one.
    pub(super) fn save(&mut self, ctx: &NodeCtx, cycle: u64) -> Result<(), CheckpointError> {
        let Some(mut ck) = self.checkpoint.take() else {
            return Ok(());
        };
        let written = self.write(&mut ck, ctx, cycle);
        self.checkpoint = Some(ck);
        written
    }

    fn write(&self, ck: &mut Checkpoint, ctx: &NodeCtx, cycle: u64) -> Result<(), CheckpointError> {
        ck.begin(cycle);
        ck.put(&self.me)?;
        let b = &ctx.belief;
        ck.put(&b.grid)?;
        ck.put(&(b.pose.x_m, b.pose.y_m, b.pose.heading_rad, b.detected))?;
        ck.put(&(&ctx.tally, &ctx.traffic, &ctx.faults, &ctx.links))?;
        ck.put(&(self.last_cycle, &self.retired, self.retired_conservative))?;
        ck.put(&self.tree.as_ref().map(|(v, _)| v.state()))?;
        ck.put(&self.links.len())?;
        for l in &self.links {
            ck.put(&(l.peer, l.epoch, l.first_frame))?;
            ck.put(&l.proto)?;
            ck.put(&l.radio.state())?;
            put_delayed(ck, &l.delayed)?;
            ck.put_pod(std::slice::from_ref(&l.last_grid.0));
            ck.put_pod(&l.last_grid.1);
        }
        ck.put(&self.team.is_some())?;
        if let Some(team) = &self.team {
            ck.put_pod(team.entries());
        }
        ck.put(&self.team_links.len())?;
        for l in &self.team_links {
            ck.put(&(l.peer, l.first_frame))?;
            ck.put(&l.radio.state())?;
            put_delayed(ck, &l.delayed)?;
        }
        ck.commit()
    }

    /// Takes back the state a checkpoint kept, into `ctx` and this stage: the links it had are
    /// opened again as they were. Frames its peers sent before the node's first cycle are dropped
    /// then (whether one came depends on how fast the restart was): the protocol sends them again.
    pub fn restore(&mut self, ctx: &mut NodeCtx, s: &mut Saved) -> Result<(), CheckpointError> {
        let me: u32 = s.take()?;
        if me != self.me {
            return Err(CheckpointError::Mismatch("it is another robot's"));
        }
        let grid: asn_search::grid::DensityGrid = s.take()?;
        if grid.geom != ctx.belief.grid.geom {
            return Err(CheckpointError::Mismatch("its estimate has another grid"));
        }
        let (x, y, heading, detected): (f64, f64, f64, bool) = s.take()?;
        if !(x.is_finite() && y.is_finite() && heading.is_finite()) {
            return Err(CheckpointError::Mismatch("its pose is not finite"));
        }
        ctx.belief.grid = grid;
        ctx.belief.pose = Pose2::new(x, y, heading);
        ctx.belief.detected = detected;
        (ctx.tally, ctx.traffic, ctx.faults, ctx.links) = s.take()?;
        (self.last_cycle, self.retired, self.retired_conservative) = s.take()?;
        let tree: Option<(Vec<bool>, u32, u64)> = s.take()?;
        if let (Some((view, _)), Some((dead, epoch, changes))) = (&mut self.tree, tree)
            && !view.restore(dead, epoch, changes)
        {
            return Err(CheckpointError::Mismatch("its team is another"));
        }
        let cells = ctx.belief.grid.cells().len();
        let n: usize = s.take()?;
        // The ports of the links opened at start go first: a topic admits one writer.
        self.links.clear();
        for _ in 0..n.min(self.robots()) {
            let (peer, epoch, first_frame): (u32, u32, u64) = s.take()?;
            let mut l = self.open_link(peer, epoch, first_frame)?;
            l.proto = s.take()?;
            if l.proto.channel.common.geom != ctx.belief.grid.geom {
                return Err(CheckpointError::Mismatch("a channel estimate has another grid"));
            }
            l.radio.restore(s.take::<RadioState>()?);
            take_delayed(s, &mut l.delayed, cells)?;
            l.last_grid.0 = s.take_one::<LinkHeader>()?;
            let words: Vec<f32> = s.take_pod()?;
            if words.len() > cells {
                return Err(CheckpointError::Mismatch("a kept grid message longer than a grid"));
            }
            l.last_grid.1.clear();
            l.last_grid.1.extend_from_slice(&words);
            self.links.push(l);
        }
        let has_team: bool = s.take()?;
        if has_team != self.team.is_some() {
            return Err(CheckpointError::Mismatch("it shares positions where this run does not"));
        }
        if let Some(team) = &mut self.team {
            let entries: Vec<TeamEntry> = s.take_pod()?;
            if !team.restore(&entries) {
                return Err(CheckpointError::Mismatch("its team table is not this team's"));
            }
        }
        let n: usize = s.take()?;
        self.team_links.clear();
        for _ in 0..n.min(self.robots()) {
            let (peer, first_frame): (u32, u64) = s.take()?;
            let mut l = self.open_team_link(peer, first_frame)?;
            l.radio.restore(s.take::<RadioState>()?);
            take_delayed::<TeamHeader, TeamEntry>(s, &mut l.delayed, self.robots())?;
            self.team_links.push(l);
        }
        if !s.is_done() {
            return Err(CheckpointError::Mismatch("it holds more than this node keeps"));
        }
        self.resumed = true;
        Ok(())
    }

    fn robots(&self) -> usize {
        self.tree.as_ref().map_or(0, |(v, _)| v.robots())
    }

    /// The opener of links to `peer`, a robot of the team other than this one.
    fn opener_for(&self, peer: u32) -> Result<&crate::opener::LinkOpener, CheckpointError> {
        match &self.tree {
            Some((view, opener)) if (peer as usize) < view.robots() && peer != self.me => Ok(opener),
            Some(_) => Err(CheckpointError::Mismatch("a link to a robot not in the team")),
            None => Err(CheckpointError::Mismatch("no tree to open links in")),
        }
    }

    fn open_link(&self, peer: u32, epoch: u32, first_frame: u64) -> Result<Link, CheckpointError> {
        self.opener_for(peer)?
            .link(peer as usize, epoch, first_frame)
            .map_err(|_| CheckpointError::Mismatch("a link of it could not be opened"))
    }

    fn open_team_link(&self, peer: u32, first_frame: u64) -> Result<TeamLink, CheckpointError> {
        self.opener_for(peer)?
            .team_link(peer as usize, first_frame)
            .ok()
            .flatten()
            .ok_or(CheckpointError::Mismatch("a team link of it could not be opened"))
    }
}
