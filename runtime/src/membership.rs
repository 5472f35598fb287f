//! Who of the lockstep followers is alive: the driver decides it at its barriers and publishes it
//! with every tick (`ctl/members`); a follower reads it with `Membership`. In lockstep every
//! follower sees the same membership for the same cycle, so what it decides from it repeats.

use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;

use crate::topic::{Limits, Topic};
use crate::transport::{OpenError, Reader, ReceiveError, Transport};

/// A follower's entry when the barrier before this tick went on without it (a lockstep timeout).
pub const LATE: u32 = u32::MAX;

/// A follower's state as the driver's own stages see it (`LockstepDriver::follower_states`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FollowerState {
    /// Alive and in time.
    Alive = 0,
    /// Dead: no longer waited for.
    Gone = 1,
    /// Passed over by the last barrier's timeout.
    Late = 2,
}

/// Header of the driver's membership sample (one `u32` per follower: 0 while it is alive, `LATE`
/// when the last barrier went on without it, else the cycle it failed to finish plus one),
/// published with every tick.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::MembersHeader")]
pub struct MembersHeader {
    /// The cycle of the tick it came with.
    pub cycle: u64,
}

/// Driver to followers: which followers died, and in which cycle (a part of `lockstep::Control`, sized
/// as its tick for one driver and `followers` followers).
pub fn members_topic(followers: usize) -> Topic<u32, MembersHeader> {
    let limits = Limits {
        max_publishers: 1,
        max_subscribers: followers + 1,
        max_nodes: followers + 2,
        buffer: 2,
        max_held: 1,
        max_loaned: 2,
    };
    Topic::new("ctl/members", followers, limits).stamped(|h, _| h.cycle)
}

/// A follower's view of who is alive, from the driver's membership samples: a stage that works with
/// other followers (a node and its neighbours) asks it each cycle. In lockstep every follower sees
/// the same membership for the same cycle, so decisions made from it repeat exactly.
pub struct Membership {
    reader: Reader<u32, MembersHeader>,
    gone_at: Vec<Option<u64>>,
    /// The barrier cycle each follower was last passed over at (a lockstep timeout).
    late_at: Vec<Option<u64>>,
}

impl Membership {
    /// For `followers` followers, as the driver's `Control::new(followers)` sized it.
    pub fn open(t: &Transport, followers: usize) -> Result<Self, OpenError> {
        Ok(Self {
            reader: t.reader(&members_topic(followers))?,
            gone_at: vec![None; followers],
            late_at: vec![None; followers],
        })
    }

    /// Takes the membership published with tick `cycle` (over Zenoh, waiting up to `timeout` for
    /// it). A malformed sample is skipped. False when it had not come in time.
    pub fn update(&mut self, cycle: u64, timeout: Duration) -> Result<bool, ReceiveError> {
        let arrived = self.reader.wait_through(cycle, timeout);
        while let Some(s) = self.reader.receive()? {
            // In lockstep none newer than `cycle` exists yet; on the wall clock the newest wins.
            if s.payload().len() != self.gone_at.len() {
                continue;
            }
            let tick = s.header().cycle;
            for (f, &x) in s.payload().iter().enumerate() {
                if x == LATE {
                    self.late_at[f] = tick.checked_sub(1);
                } else {
                    self.gone_at[f] = x.checked_sub(1).map(u64::from);
                }
            }
        }
        Ok(arrived)
    }

    /// The cycle follower `f` failed to finish, if it died.
    pub fn gone_at(&self, f: usize) -> Option<u64> {
        self.gone_at.get(f).copied().flatten()
    }

    /// Whether follower `f` finished `cycle` in time: alive then, and not passed over by a
    /// lockstep timeout (its messages of that cycle are then to be waited for).
    pub fn finished(&self, f: usize, cycle: u64) -> bool {
        self.gone_at(f).is_none_or(|g| cycle < g) && self.late_at.get(f).copied().flatten() != Some(cycle)
    }
}
