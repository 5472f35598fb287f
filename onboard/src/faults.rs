//! Faults a scenario injects into this node (`[[faults]]`): at the start of the named cycle, before
//! any stage runs, the process is killed as a crash would kill it. By cycle, not by wall time, so
//! that a test's "back within N cycles" or "re-formed after the grace period" means the same on any
//! machine.

use asn_runtime::clock::{ClockError, CycleClock, Wakeup};
use asn_runtime::stage::CycleInfo;
use asn_world::scenario::{FaultKind, Resolved};

/// A clock that hands out cycles as `inner` does, and crashes the process on the cycle asked.
pub struct WithFaults<'a> {
    inner: &'a mut dyn CycleClock,
    crash_at: Option<u64>,
    /// The checkpoint to lose with the crash (`crash-without-state`).
    lose: Option<std::path::PathBuf>,
}

impl<'a> WithFaults<'a> {
    /// The faults of robot `name` in the scenario. They strike its first process only: one
    /// restarted after the crash goes on.
    /// `checkpoint` is where the node keeps its state, if it does.
    pub fn new(
        inner: &'a mut dyn CycleClock,
        r: &Resolved,
        name: &str,
        checkpoint: Option<std::path::PathBuf>,
    ) -> Self {
        let first_life = asn_runtime::launcher::restart_count() == 0;
        let first =
            r.s.faults
                .iter()
                .filter(|f| f.robot == name)
                .map(|f| ((f.at_s / r.s.period_s).round() as u64, f.kind))
                .min_by_key(|(at, _)| *at)
                .filter(|_| first_life);
        Self {
            inner,
            crash_at: first.map(|(at, _)| at),
            lose: first
                .filter(|(_, k)| *k == FaultKind::CrashWithoutState)
                .and(checkpoint),
        }
    }
}

impl CycleClock for WithFaults<'_> {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError> {
        let w = self.inner.next_cycle()?;
        // The first cycle at or after the fault's (a node that skipped ticks still crashes).
        if let (Some(w), Some(at)) = (&w, self.crash_at)
            && w.info.cycle >= at
        {
            // As a crash would: no report, no goodbye, ports left for the others to find dead.
            if let Some(p) = &self.lose {
                let _ = std::fs::remove_file(p);
            }
            let _ = nix::sys::signal::raise(nix::sys::signal::Signal::SIGKILL);
        }
        Ok(w)
    }

    fn cycle_done(&mut self, info: &CycleInfo) -> Result<(), ClockError> {
        self.inner.cycle_done(info)
    }

    fn on_wall_clock(&self) -> bool {
        self.inner.on_wall_clock()
    }
}
