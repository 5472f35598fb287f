//! Robots that fail: the faults a scenario injects into a real run, how long the team waits for a
//! robot that went silent, and the tree the survivors re-form once it is given up for dead. Every
//! node works the new tree out alone from the same facts (the scenario's tree and who is dead), so
//! they all agree without talking.

use serde::{Deserialize, Serialize};

use crate::limits::Invalid;

/// What a fault does to the robot's node process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL at the start of the cycle: the process dies without a word, its report unwritten.
    #[default]
    Crash,
    /// As `Crash`, and its checkpoint is lost with it (a wiped disk): a restart starts without state.
    CrashWithoutState,
}

/// A fault injected into a run: robot `robot`'s node suffers `kind` at the cycle of `at_s`. Cycles,
/// not wall time, so that a test means the same on any machine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    pub robot: String,
    pub at_s: f64,
    #[serde(default)]
    pub kind: FaultKind,
}

/// How the team treats a robot that died.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailuresConfig {
    /// Seconds from a robot's death until the survivors re-form the tree without it.
    #[serde(default = "grace")]
    pub grace_s: f64,
    /// In lockstep, how long a cycle waits for a node that is alive but silent (hung) before it
    /// goes on without it; none (the default): for ever, so that runs repeat exactly.
    #[serde(default)]
    pub lockstep_timeout_s: Option<f64>,
}

fn grace() -> f64 {
    5.0
}

impl Default for FailuresConfig {
    fn default() -> Self {
        Self {
            grace_s: grace(),
            lockstep_timeout_s: None,
        }
    }
}

/// How a crashed node is started again under `on_crash = "restart"`: the n-th restart of a node
/// waits `backoff_s · 2^(n−1)` (at most 30 s); after `max` restarts its next crash is for good.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartConfig {
    #[serde(default = "restart_max")]
    pub max: u32,
    #[serde(default = "restart_backoff")]
    pub backoff_s: f64,
}

fn restart_max() -> u32 {
    3
}

fn restart_backoff() -> f64 {
    0.2
}

impl Default for RestartConfig {
    fn default() -> Self {
        Self {
            max: restart_max(),
            backoff_s: restart_backoff(),
        }
    }
}

/// The longest base back-off (the launcher caps every wait at 30 s).
pub const MAX_BACKOFF_S: f64 = 30.0;

/// Checks the restart policy's numbers.
pub fn check_restart(r: &RestartConfig) -> Result<(), Invalid> {
    use crate::limits::*;
    let ranges = Ranges;
    ranges.range("restart.max", f64::from(r.max), Closed(0.0), Closed(100.0))?;
    ranges.range("restart.backoff_s", r.backoff_s, Closed(0.0), Closed(MAX_BACKOFF_S))?;
    Ok(())
}

/// The most faults a scenario may inject.
pub const MAX_FAULTS: usize = 10_000;

/// Checks the faults against the robots, and the grace period.
/// A fault after the run's end never happens (a run shortened by `--duration` keeps its faults).
pub fn check(faults: &[Fault], failures: &FailuresConfig, robots: &[&str]) -> Result<(), Invalid> {
    use crate::limits::*;
    let r = Ranges;
    r.range("failures.grace_s", failures.grace_s, Closed(0.0), Closed(3600.0))?;
    if let Some(t) = failures.lockstep_timeout_s {
        r.range("failures.lockstep_timeout_s", t, Closed(0.01), Closed(3600.0))?;
    }
    if faults.len() > MAX_FAULTS {
        return Err(invalid("faults", format!("at most {MAX_FAULTS} entries")));
    }
    for (k, f) in faults.iter().enumerate() {
        if !robots.contains(&f.robot.as_str()) {
            return Err(invalid(
                format!("faults[{k}].robot"),
                format!("unknown robot `{}`", f.robot),
            ));
        }
        r.range(
            &format!("faults[{k}].at_s"),
            f.at_s,
            Closed(0.0),
            Closed(MAX_DURATION_S),
        )?;
    }
    Ok(())
}

/// The tree over the robots still alive: every link between two live robots is kept, and each group
/// of adjacent dead robots gives way to links from its live neighbours to the lowest-numbered of them.
/// Contracting a connected group to one of its neighbours keeps a tree, so the result spans the live
/// robots. Edges come out as (lower, higher), sorted.
pub fn reformed(n: usize, edges: &[(usize, usize)], dead: &[bool]) -> Vec<(usize, usize)> {
    let is_dead = |i: usize| dead.get(i).copied().unwrap_or(false);
    let mut group: Vec<usize> = (0..n).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for &(a, b) in edges {
        if a < n && b < n && is_dead(a) && is_dead(b) {
            let (ra, rb) = (root(&mut group, a), root(&mut group, b));
            group[ra.max(rb)] = ra.min(rb);
        }
    }
    let mut out = Vec::new();
    let mut around: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for &(a, b) in edges {
        if a >= n || b >= n {
            continue;
        }
        match (is_dead(a), is_dead(b)) {
            (false, false) => out.push((a.min(b), a.max(b))),
            (true, false) => around.entry(root(&mut group, a)).or_default().push(b),
            (false, true) => around.entry(root(&mut group, b)).or_default().push(a),
            (true, true) => {}
        }
    }
    for live in around.values_mut() {
        live.sort_unstable();
        live.dedup();
        if let Some((&first, rest)) = live.split_first() {
            out.extend(rest.iter().map(|&o| (first, o)));
        }
    }
    out.sort_unstable();
    out
}

/// A name for the tree of a set of dead robots, carried by every link message: two ends fuse only
/// what was sent within the same tree. 0 while nobody is dead.
pub fn epoch(dead: &[bool]) -> u32 {
    if !dead.iter().any(|&d| d) {
        return 0;
    }
    // FNV-1a over the dead robots' indices.
    let mut h: u32 = 0x811c_9dc5;
    for (i, _) in dead.iter().enumerate().filter(|(_, d)| **d) {
        for b in (i as u32).to_le_bytes() {
            h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
        }
    }
    h.max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spans(n: usize, edges: &[(usize, usize)], dead: &[bool]) -> bool {
        let live: Vec<usize> = (0..n).filter(|&i| !dead[i]).collect();
        if live.is_empty() {
            return edges.is_empty();
        }
        let mut seen = vec![false; n];
        let mut stack = vec![live[0]];
        seen[live[0]] = true;
        while let Some(i) = stack.pop() {
            for &(a, b) in edges {
                for (x, y) in [(a, b), (b, a)] {
                    if x == i && !seen[y] {
                        seen[y] = true;
                        stack.push(y);
                    }
                }
            }
        }
        edges.len() + 1 == live.len()
            && live.iter().all(|&i| seen[i])
            && edges.iter().all(|&(a, b)| !dead[a] && !dead[b])
    }

    #[test]
    fn a_star_without_its_hub_joins_the_leaves_to_the_first_of_them() {
        let star = [(0, 1), (0, 2), (0, 3)];
        assert_eq!(reformed(4, &star, &[true, false, false, false]), vec![(1, 2), (1, 3)]);
        assert_eq!(reformed(4, &star, &[false; 4]), vec![(0, 1), (0, 2), (0, 3)]);
        assert_eq!(reformed(4, &star, &[false, false, true, false]), vec![(0, 1), (0, 3)]);
    }

    #[test]
    fn every_set_of_dead_robots_leaves_a_tree_over_the_living() {
        // A balanced tree of 13 (branching 3) and a chain of 9, every subset of their robots dead.
        let tree: Vec<(usize, usize)> = (1..13).map(|j| ((j - 1) / 3, j)).collect();
        let chain: Vec<(usize, usize)> = (1..9).map(|j| (j - 1, j)).collect();
        for (n, edges) in [(13usize, tree), (9, chain)] {
            for mask in 0u32..(1 << n) {
                let dead: Vec<bool> = (0..n).map(|i| mask & (1 << i) != 0).collect();
                let e = reformed(n, &edges, &dead);
                assert!(spans(n, &e, &dead), "n = {n}, dead = {dead:?}: {e:?}");
            }
        }
    }

    #[test]
    fn the_epoch_names_the_set_of_the_dead() {
        assert_eq!(epoch(&[false; 5]), 0);
        let a = epoch(&[true, false, false]);
        assert_ne!(a, 0);
        assert_eq!(a, epoch(&[true, false, false]));
        assert_ne!(a, epoch(&[false, true, false]));
        assert_ne!(epoch(&[true, true, false]), a);
    }

    #[test]
    fn faults_name_robots_and_times_within_the_run() {
        let f = |robot: &str, at_s| Fault {
            robot: robot.into(),
            at_s,
            kind: FaultKind::Crash,
        };
        let ok = FailuresConfig::default();
        assert!(check(&[f("a", 10.0)], &ok, &["a", "b"]).is_ok());
        let err = |faults: &[Fault], c: &FailuresConfig| {
            check(faults, c, &["a", "b"])
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(err(&[f("c", 10.0)], &ok).contains("faults[0].robot"));
        assert!(err(&[f("a", -1.0)], &ok).contains("faults[0].at_s"));
        assert!(err(&[f("a", f64::NAN)], &ok).contains("faults[0].at_s"));
        let bad = |grace_s, lockstep_timeout_s| FailuresConfig {
            grace_s,
            lockstep_timeout_s,
        };
        assert!(err(&[], &bad(-1.0, None)).contains("failures.grace_s"));
        assert!(err(&[], &bad(5.0, Some(0.0))).contains("failures.lockstep_timeout_s"));
    }
}
