//! A lockstep follower's report to the driver, carried as the id of the `ctl/done` event. An id
//! notified before the driver looks is kept in the listener's shared memory until it does, so a
//! report is not lost, and the driver holds no port per follower: a done topic cost the simulator
//! a connection and a mapped data segment per follower, two of about 21 descriptors a robot,
//! which kept 1000 robots under a hard limit of 20,000 out of reach.
//!
//! Id `participant · KINDS + kind`: kind 0 is ready, 1 ready without state (`LOST_STATE`), and
//! 2 + (cycle mod `CYCLE_RESIDUES`) a cycle done. The driver reads a cycle back as the latest one
//! at or before the cycle it waits for with that residue. That is wrong only for a report
//! `CYCLE_RESIDUES` or more cycles old, which needs barriers that went on without the follower
//! (a timeout): a follower does not send a report once a newer tick came, and the driver does not
//! count as done the first report of one it passed over that long (`ambiguous`).
//!
//! The listener's bitset is swept whole at each wait: few kinds keep that short at 1000 followers.

/// A follower's report: it finished cycle `cycle` (or, with `READY`, its ports exist).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DoneMsg {
    /// The follower's index, `0..followers`.
    pub participant: u32,
    /// With `READY`: `LOST_STATE` when a restarted follower came back without its state.
    pub flags: u32,
    /// The cycle finished, or `READY`.
    pub cycle: u64,
}

/// The cycle a follower reports once all its ports exist: the driver waits for it before tick 0.
pub const READY: u64 = u64::MAX;

/// A `DoneMsg` flag: the follower was restarted and lost its state (no usable checkpoint). What the
/// others share with it is no longer known, so the driver gives it up for dead at the cycle it
/// failed, as if it had not come back.
pub const LOST_STATE: u32 = 1;

/// Cycles told apart by a done report.
const CYCLE_RESIDUES: u64 = 4;

/// Ids per follower: ready, ready without state, one per cycle residue.
const KINDS: usize = 2 + CYCLE_RESIDUES as usize;

/// The ids the done event needs for `followers` followers.
pub fn ids(followers: usize) -> usize {
    followers.max(1) * KINDS
}

/// The id that carries `d`.
pub fn encode(d: DoneMsg) -> usize {
    let kind = if d.cycle == READY {
        usize::from(d.flags & LOST_STATE != 0)
    } else {
        2 + (d.cycle % CYCLE_RESIDUES) as usize
    };
    d.participant as usize * KINDS + kind
}

/// Whether a report read as `cycle` may be of a cycle a multiple of the residues before it, from a
/// follower silent since barrier `lag_from`.
pub fn ambiguous(lag_from: u64, cycle: u64) -> bool {
    cycle >= lag_from.saturating_add(CYCLE_RESIDUES)
}

/// The report id `id` carries, read while the driver waits for cycle `waiting_for` (`READY`:
/// before the first tick). None for a cycle that cannot have been run yet.
pub fn decode(id: usize, waiting_for: u64) -> Option<DoneMsg> {
    let participant = u32::try_from(id / KINDS).ok()?;
    let kind = id % KINDS;
    if kind < 2 {
        return Some(DoneMsg {
            participant,
            flags: if kind == 1 { LOST_STATE } else { 0 },
            cycle: READY,
        });
    }
    let residue = (kind - 2) as u64;
    let cycle = if waiting_for == READY {
        // No tick was sent: a cycle report now is stale, and only its being one counts.
        residue
    } else {
        let back = (waiting_for % CYCLE_RESIDUES + CYCLE_RESIDUES - residue) % CYCLE_RESIDUES;
        waiting_for.checked_sub(back)?
    };
    Some(DoneMsg {
        participant,
        flags: 0,
        cycle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn done(participant: u32, cycle: u64) -> DoneMsg {
        DoneMsg {
            participant,
            flags: 0,
            cycle,
        }
    }

    #[test]
    fn every_report_within_reach_reads_back_as_sent() {
        for p in [0, 1, 999] {
            for waiting in [0, 1, 7, 8, 9, 230, 1_000_003] {
                for back in 0..CYCLE_RESIDUES.min(waiting + 1) {
                    let d = done(p, waiting - back);
                    let id = encode(d);
                    assert!(id < ids(p as usize + 1), "{d:?}");
                    assert_eq!(decode(id, waiting), Some(d));
                }
            }
            for flags in [0, LOST_STATE] {
                let d = DoneMsg {
                    participant: p,
                    flags,
                    cycle: READY,
                };
                assert_eq!(decode(encode(d), 5), Some(d));
                assert_eq!(decode(encode(d), READY), Some(d));
            }
        }
    }

    #[test]
    fn a_report_never_reads_as_a_later_cycle_or_as_ready() {
        // Before tick 0 a cycle report is still a cycle report, not a ready.
        for c in 0..20 {
            let got = decode(encode(done(3, c)), READY).map(|d| d.cycle);
            assert!(got.is_some_and(|g| g != READY), "{c}: {got:?}");
        }
        // Waiting for cycle 2, a report of residue 3 would be cycle −1: dropped.
        assert_eq!(decode(encode(done(0, 3)), 2), None);
        for waiting in 0..40 {
            for c in 0..40 {
                if let Some(d) = decode(encode(done(1, c)), waiting) {
                    assert!(d.cycle <= waiting && d.cycle % CYCLE_RESIDUES == c % CYCLE_RESIDUES);
                }
            }
        }
    }

    #[test]
    fn a_report_after_a_long_lag_is_ambiguous_only_when_it_could_alias() {
        // Silent since barrier 10: a report read as 12 can only be 12; one read as 14 could be 10.
        assert!(!ambiguous(10, 12));
        assert!(!ambiguous(10, 10 + CYCLE_RESIDUES - 1));
        assert!(ambiguous(10, 10 + CYCLE_RESIDUES));
        assert!(!ambiguous(u64::MAX - 1, u64::MAX - 1));
    }

    #[test]
    fn ids_of_different_followers_and_kinds_do_not_collide() {
        let mut seen = std::collections::HashSet::new();
        for p in 0..50 {
            for c in (0..CYCLE_RESIDUES).chain([READY]) {
                assert!(seen.insert(encode(done(p, c))));
            }
            let lost = DoneMsg {
                participant: p,
                flags: LOST_STATE,
                cycle: READY,
            };
            assert!(seen.insert(encode(lost)));
        }
        assert_eq!(seen.len(), ids(50));
    }
}
