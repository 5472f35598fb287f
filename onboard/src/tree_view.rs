//! The team's tree as this node sees it. Who is alive comes from the lockstep driver's membership
//! (the same for every node in the same cycle); a robot dead for the grace period is given up, and
//! the tree is re-formed over the living by a rule every node applies alone
//! (`asn_world::failures::reformed`), so all agree on it without a word.

use std::time::Duration;

use asn_runtime::lockstep::Membership;
use asn_runtime::transport::ReceiveError;
use asn_world::failures;
use asn_world::scenario::Resolved;

pub struct TreeView {
    me: usize,
    edges: Vec<(usize, usize)>,
    /// Each robot's index among the lockstep followers.
    follower_of: Vec<usize>,
    grace_cycles: u64,
    members: Membership,
    /// The cycle each robot failed to finish, if it died.
    gone_at: Vec<Option<u64>>,
    dead: Vec<bool>,
    /// The tree in force: 0 for the scenario's.
    pub epoch: u32,
    /// Times the tree was re-formed.
    pub changes: u64,
}

impl TreeView {
    /// Robot `me`'s view; `followers` are the lockstep followers' names in order.
    pub fn new(r: &Resolved, me: usize, followers: &[String], members: Membership) -> Self {
        let n = r.s.robots.len();
        let follower_of =
            r.s.robots
                .iter()
                .map(|rb| followers.iter().position(|f| *f == rb.name).unwrap_or(usize::MAX))
                .collect();
        Self {
            me,
            edges: r.net.edges.clone(),
            follower_of,
            grace_cycles: (r.s.failures.grace_s / r.s.period_s).round() as u64,
            members,
            gone_at: vec![None; n],
            dead: vec![false; n],
            epoch: 0,
            changes: 0,
        }
    }

    /// Takes the membership of `cycle` (waiting up to `timeout` for it over Zenoh). Returns this
    /// node's neighbours in the re-formed tree when the tree changed in this cycle. False in the
    /// second place when the membership had not come in time.
    pub fn update(&mut self, cycle: u64, timeout: Duration) -> Result<(Option<Vec<usize>>, bool), ReceiveError> {
        let arrived = self.members.update(cycle, timeout)?;
        let mut changed = false;
        for (robot, &f) in self.follower_of.iter().enumerate() {
            let at = self.members.gone_at(f);
            self.gone_at[robot] = at;
            let dead = at.is_some_and(|g| cycle >= g + self.grace_cycles);
            changed |= dead != self.dead[robot];
            self.dead[robot] = dead;
        }
        if !changed {
            return Ok((None, arrived));
        }
        self.epoch = failures::epoch(&self.dead);
        self.changes += 1;
        let tree = failures::reformed(self.dead.len(), &self.edges, &self.dead);
        let me = self.me;
        let mut mine: Vec<usize> = tree
            .iter()
            .filter_map(|&(a, b)| (a == me).then_some(b).or((b == me).then_some(a)))
            .collect();
        mine.sort_unstable();
        Ok((Some(mine), arrived))
    }

    /// Robots in the team.
    pub fn robots(&self) -> usize {
        self.dead.len()
    }

    /// What a checkpoint keeps: who was given up for dead, the tree in force, the changes so far.
    pub fn state(&self) -> (&[bool], u32, u64) {
        (&self.dead, self.epoch, self.changes)
    }

    /// Takes back a kept state; false, and nothing changed, when it is for another team.
    pub fn restore(&mut self, dead: Vec<bool>, epoch: u32, changes: u64) -> bool {
        if dead.len() != self.dead.len() {
            return false;
        }
        self.dead = dead;
        self.epoch = epoch;
        self.changes = changes;
        true
    }

    /// Whether `robot` finished `cycle` (alive then and not passed over by a lockstep timeout), so
    /// that its frame of that cycle is to be waited for.
    pub fn alive_through(&self, robot: usize, cycle: u64) -> bool {
        self.follower_of
            .get(robot)
            .is_none_or(|&f| self.members.finished(f, cycle))
    }
}
