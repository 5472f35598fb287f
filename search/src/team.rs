//! The team table: where each robot was last heard of. Every node sends its table to its tree
//! neighbours every cycle and keeps, per robot, the newest report it has seen, so news of a robot h
//! hops away is h cycles old. Robots share positions, never plans: the lookahead gives each robot
//! the targets it is nearer to than anyone else (a Voronoi share of the map), which keeps them from
//! all heading for the same room.

use asn_world::msg::TeamEntry;

/// A robot not heard of for this many cycles no longer claims its share (it may have stopped).
pub const MAX_AGE_CYCLES: u64 = 20;

/// How many of the nearest teammates the planner weighs: the neighbours of a Voronoi cell.
pub const NEAREST: usize = 8;

/// Why a team table was not merged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MergeError {
    Length,
    NotFinite,
    HeardFromTheFuture,
}

impl MergeError {
    /// The reason in words, for a log line that must not allocate.
    pub fn why(self) -> &'static str {
        match self {
            Self::Length => "its length is not the team's",
            Self::NotFinite => "a position is not finite",
            Self::HeardFromTheFuture => "a robot was heard of after the table was sent",
        }
    }
}

pub struct Team {
    me: usize,
    entries: Vec<TeamEntry>,
}

impl Team {
    pub fn new(me: usize, robots: usize) -> Self {
        Self {
            me,
            entries: vec![TeamEntry::default(); robots],
        }
    }

    pub fn entries(&self) -> &[TeamEntry] {
        &self.entries
    }

    /// Takes back a table this node kept (a checkpoint): false, and nothing changed, when its
    /// length is not the team's or a position is not finite.
    pub fn restore(&mut self, entries: &[TeamEntry]) -> bool {
        let fine =
            entries.len() == self.entries.len() && entries.iter().all(|e| e.x_m.is_finite() && e.y_m.is_finite());
        if fine {
            self.entries.copy_from_slice(entries);
        }
        fine
    }

    /// Teammates heard of at least once.
    pub fn known(&self) -> usize {
        self.entries
            .iter()
            .enumerate()
            .filter(|(i, e)| *i != self.me && e.heard != 0)
            .count()
    }

    pub fn report_own(&mut self, cycle: u64, x_m: f64, y_m: f64) {
        self.entries[self.me] = TeamEntry::report(cycle, x_m, y_m);
    }

    /// Keeps the newer of each robot's report from a table sent in cycle `sent`; an error (and
    /// nothing changed) for a table of the wrong length, with positions that are not finite, or with
    /// a report heard after `sent` (no robot can have heard of one then; kept, it would stay the
    /// newest for the whole run).
    pub fn merge(&mut self, incoming: &[TeamEntry], sent: u64) -> Result<(), MergeError> {
        if incoming.len() != self.entries.len() {
            return Err(MergeError::Length);
        }
        if !incoming
            .iter()
            .all(|e| e.heard == 0 || (e.x_m.is_finite() && e.y_m.is_finite()))
        {
            return Err(MergeError::NotFinite);
        }
        if incoming.iter().any(|e| e.heard > sent.saturating_add(1)) {
            return Err(MergeError::HeardFromTheFuture);
        }
        for (i, (mine, theirs)) in self.entries.iter_mut().zip(incoming).enumerate() {
            if theirs.heard > mine.heard && i != self.me {
                *mine = *theirs;
            }
        }
        Ok(())
    }

    /// The positions of up to `NEAREST` teammates nearest to (x, y) heard of within `MAX_AGE_CYCLES`,
    /// into `out` (cleared first; it never grows past `NEAREST`).
    pub fn nearest_others(&self, cycle: u64, x_m: f64, y_m: f64, out: &mut Vec<[f64; 2]>) {
        let mut best: [(f64, usize); NEAREST] = [(f64::INFINITY, usize::MAX); NEAREST];
        for (i, e) in self.entries.iter().enumerate() {
            let recent = e.cycle().is_some_and(|c| cycle.saturating_sub(c) <= MAX_AGE_CYCLES);
            if i == self.me || !recent {
                continue;
            }
            let d2 = (e.x_m as f64 - x_m).powi(2) + (e.y_m as f64 - y_m).powi(2);
            // Insertion into the sorted short list; ties keep the lower robot index (determinism).
            if d2 < best[NEAREST - 1].0 {
                let mut k = NEAREST - 1;
                while k > 0 && best[k - 1].0 > d2 {
                    best[k] = best[k - 1];
                    k -= 1;
                }
                best[k] = (d2, i);
            }
        }
        out.clear();
        out.extend(
            best.iter()
                .filter(|(_, i)| *i != usize::MAX)
                .map(|&(_, i)| [self.entries[i].x_m as f64, self.entries[i].y_m as f64]),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(team: &Team) -> Vec<TeamEntry> {
        team.entries().to_vec()
    }

    #[test]
    fn news_travels_along_a_chain_one_hop_per_cycle() {
        // a - b - c: c learns where a is through b, one cycle per hop.
        let (mut a, mut b, mut c) = (Team::new(0, 3), Team::new(1, 3), Team::new(2, 3));
        let mut out = Vec::with_capacity(NEAREST);
        for cycle in 0..3u64 {
            let (ta, tb, tc) = (table(&a), table(&b), table(&c));
            // The tables of the cycle before.
            let sent = cycle.saturating_sub(1);
            assert_eq!(b.merge(&ta, sent), Ok(()));
            assert_eq!(b.merge(&tc, sent), Ok(()));
            assert_eq!(a.merge(&tb, sent), Ok(()));
            assert_eq!(c.merge(&tb, sent), Ok(()));
            a.report_own(cycle, 1.0, cycle as f64);
            b.report_own(cycle, 5.0, 0.0);
            c.report_own(cycle, 9.0, 0.0);
            c.nearest_others(cycle, 9.0, 0.0, &mut out);
            match cycle {
                0 => assert!(out.is_empty()),
                1 => assert_eq!(out, vec![[5.0, 0.0]]),
                _ => assert_eq!(out, vec![[5.0, 0.0], [1.0, 0.0]]),
            }
        }
        assert_eq!((a.known(), b.known(), c.known()), (2, 2, 2));
    }

    #[test]
    fn an_older_report_never_replaces_a_newer_one_nor_my_own() {
        let mut me = Team::new(0, 2);
        me.report_own(10, 0.0, 0.0);
        let mut other = Team::new(1, 2);
        other.report_own(8, 3.0, 3.0);
        assert_eq!(me.merge(other.entries(), 8), Ok(()));
        let mut stale = table(&other);
        stale[1] = TeamEntry::report(5, -1.0, -1.0);
        stale[0] = TeamEntry::report(99, 7.0, 7.0);
        assert_eq!(me.merge(&stale, 99), Ok(()));
        assert_eq!(me.entries()[1].x_m, 3.0);
        assert_eq!(me.entries()[0].x_m, 0.0);
    }

    #[test]
    fn malformed_tables_are_refused_whole() {
        let mut me = Team::new(0, 3);
        let mut other = Team::new(1, 3);
        other.report_own(1, 2.0, 2.0);
        assert_eq!(me.merge(&other.entries()[..2], 1), Err(MergeError::Length));
        let mut nan = table(&other);
        nan[2] = TeamEntry::report(1, f64::NAN, 0.0);
        assert_eq!(me.merge(&nan, 1), Err(MergeError::NotFinite));
        assert_eq!(me.known(), 0);
    }

    #[test]
    fn a_report_heard_after_its_table_was_sent_is_refused_with_the_table() {
        let mut me = Team::new(0, 3);
        let mut other = Team::new(1, 3);
        other.report_own(7, 2.0, 2.0);
        let mut forged = table(&other);
        forged[2] = TeamEntry {
            heard: u64::MAX,
            x_m: 1.0,
            y_m: 1.0,
        };
        assert_eq!(me.merge(&forged, 7), Err(MergeError::HeardFromTheFuture));
        // A report of the table's own cycle is the newest one may have.
        assert_eq!(me.merge(other.entries(), 7), Ok(()));
        assert_eq!(me.known(), 1);
    }

    #[test]
    fn the_nearest_recent_teammates_are_kept_in_order() {
        let n = 20;
        let mut me = Team::new(0, n);
        let mut incoming: Vec<TeamEntry> = (0..n).map(|i| TeamEntry::report(100, i as f64, 0.0)).collect();
        incoming[3] = TeamEntry::report(100 - MAX_AGE_CYCLES - 1, 3.0, 0.0);
        assert_eq!(me.merge(&incoming, 100), Ok(()));
        let mut out = Vec::with_capacity(NEAREST);
        me.nearest_others(100, 0.0, 0.0, &mut out);
        let xs: Vec<f64> = out.iter().map(|p| p[0]).collect();
        assert_eq!(xs, vec![1.0, 2.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        assert_eq!(out.capacity(), NEAREST);
    }
}
