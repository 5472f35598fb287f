//! Cycle clocks. `WallClock` sleeps to absolute deadlines; `MockClock` hands out cycles at once, for
//! unit tests. The lockstep clocks, driven by one participant's ticks, are in `lockstep.rs`.

use std::time::Duration;

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

use crate::signals::Stop;
use crate::stage::CycleInfo;
use crate::transport::{OpenError, ReceiveError, SendError};

/// Monotonic time in ns, shared by all processes of the machine (a common start time for a run).
pub fn monotonic_ns() -> u64 {
    clock_gettime(ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

/// CPU time this process has used, all threads, in seconds.
pub fn process_cpu_s() -> f64 {
    clock_gettime(ClockId::CLOCK_PROCESS_CPUTIME_ID)
        .map(|t| t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9)
        .unwrap_or(0.0)
}

/// Sleeps to an absolute monotonic time; false when a signal cut the sleep short.
pub(crate) fn sleep_until_ns(t_ns: u64) -> bool {
    let ts = TimeSpec::new((t_ns / 1_000_000_000) as i64, (t_ns % 1_000_000_000) as i64);
    clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts).is_ok()
}

/// Sleeps until `t_ns` in slices of a tenth of a second, so that a stop is seen within one.
pub(crate) fn sleep_until_ns_or_stop(t_ns: u64, stop: &Stop) {
    while monotonic_ns() < t_ns && !stop.requested() {
        sleep_until_ns(t_ns.min(monotonic_ns() + 100_000_000));
    }
}

/// A clock failed: its messages could not be read or sent.
#[derive(Debug, thiserror::Error)]
pub enum ClockError {
    /// A control message could not be read, or its wake-up not waited for.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// A tick, its wake-up or a done report could not be sent.
    #[error(transparent)]
    Send(#[from] SendError),
    /// A control topic or event could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
}

/// A cycle the clock hands out, with how late it woke and how many slots it skipped to get there.
#[derive(Debug, Clone, Copy)]
pub struct Wakeup {
    /// The cycle to run.
    pub info: CycleInfo,
    /// How late the clock woke against the cycle's due time (its deadline, or its tick's send
    /// time plus the follower's phase); zero where nothing waits on time.
    pub lateness: Duration,
    /// Cycles passed over since the previous one, because it ran past them; never replayed.
    pub skipped: u64,
}

impl Wakeup {
    /// Cycle `k` of a clock that waits on nothing (simulated time: `k` periods of `period_ns`).
    pub fn on_time(k: u64, period_ns: u64) -> Self {
        Self {
            info: CycleInfo {
                cycle: k,
                stamp_ns: k * period_ns,
            },
            lateness: Duration::ZERO,
            skipped: 0,
        }
    }
}

/// What paces a participant's cycles.
pub trait CycleClock {
    /// Blocks until the next cycle; None when the run is over (or a stop was asked for).
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError>;
    /// Tells the clock the cycle's work is done.
    fn cycle_done(&mut self, _info: &CycleInfo) -> Result<(), ClockError> {
        Ok(())
    }
    /// Whether a cycle's deadline is on the wall clock (a late start then counts against it).
    fn on_wall_clock(&self) -> bool {
        false
    }
}

/// Deadlines at start + k·period, slept to with `clock_nanosleep(TIMER_ABSTIME)`: no drift. A cycle
/// that ran past the next deadline skips the missed slots instead of bursting to catch up.
pub struct WallClock {
    start_ns: u64,
    period_ns: u64,
    next: u64,
    last_cycle: Option<u64>,
    end_cycle: Option<u64>,
    stop: Stop,
}

impl WallClock {
    /// Cycle k's deadline is `start_ns + k · period` (monotonic ns, as `monotonic_ns` gives); the run
    /// ends after `cycles` cycles, or with None at a stop only.
    pub fn new(start_ns: u64, period: Duration, cycles: Option<u64>, stop: Stop) -> Self {
        Self {
            start_ns,
            period_ns: period.as_nanos().max(1) as u64,
            next: 0,
            last_cycle: None,
            end_cycle: cycles,
            stop,
        }
    }
}

impl CycleClock for WallClock {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError> {
        let now = monotonic_ns();
        // Slots whose deadline passed while the previous cycle still ran are skipped.
        let mut skipped = 0;
        if self.last_cycle.is_some() {
            let due = self.start_ns + self.next * self.period_ns;
            if now > due + self.period_ns / 1000 {
                let behind = (now - due) / self.period_ns + 1;
                skipped = behind;
                self.next += behind;
            }
        }
        let k = self.next;
        if self.end_cycle.is_some_and(|end| k >= end) || self.stop.requested() {
            return Ok(None);
        }
        let deadline = self.start_ns + k * self.period_ns;
        // A sleep cut short by a signal is resumed unless the signal was a stop.
        while !sleep_until_ns(deadline) && monotonic_ns() < deadline {
            if self.stop.requested() {
                return Ok(None);
            }
        }
        let woke = monotonic_ns();
        self.last_cycle = Some(k);
        self.next = k + 1;
        Ok(Some(Wakeup {
            info: CycleInfo {
                cycle: k,
                stamp_ns: deadline,
            },
            lateness: Duration::from_nanos(woke.saturating_sub(deadline)),
            skipped,
        }))
    }

    fn on_wall_clock(&self) -> bool {
        true
    }
}

/// Cycles 0..n handed out at once, stamped `k · period`: a clock for unit tests.
pub struct MockClock {
    next: u64,
    cycles: u64,
    period_ns: u64,
    /// The cycles reported done, in order.
    pub done: Vec<u64>,
}

impl MockClock {
    /// Hands out cycles `0..cycles`, cycle k stamped `k · period`.
    pub fn new(cycles: u64, period: Duration) -> Self {
        Self {
            next: 0,
            cycles,
            period_ns: period.as_nanos() as u64,
            done: Vec::new(),
        }
    }
}

impl CycleClock for MockClock {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError> {
        if self.next >= self.cycles {
            return Ok(None);
        }
        let k = self.next;
        self.next += 1;
        Ok(Some(Wakeup::on_time(k, self.period_ns)))
    }

    fn cycle_done(&mut self, info: &CycleInfo) -> Result<(), ClockError> {
        self.done.push(info.cycle);
        Ok(())
    }
}
