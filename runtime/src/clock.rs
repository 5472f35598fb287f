//! Cycle clocks: a wall clock that sleeps to absolute deadlines, and a lockstep clock driven by the
//! simulator's ticks (tick k → every participant runs cycle k and reports done → tick k+1).

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

use crate::signals::stop_requested;
use crate::stage::CycleInfo;
use crate::transport::{Ipc, Limits, Transport, TransportError, wait_event};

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

/// A cycle the clock hands out, with how late it woke and how many slots it skipped to get there.
#[derive(Debug, Clone, Copy)]
pub struct Wakeup {
    pub info: CycleInfo,
    pub lateness: Duration,
    pub skipped: u64,
}

pub trait CycleClock {
    /// Blocks until the next cycle; None when the run is over.
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, TransportError>;
    /// Tells the clock the cycle's work is done.
    fn cycle_done(&mut self, _info: &CycleInfo) -> Result<(), TransportError> {
        Ok(())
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
}

impl WallClock {
    pub fn new(start_ns: u64, period: Duration, cycles: Option<u64>) -> Self {
        Self {
            start_ns,
            period_ns: period.as_nanos().max(1) as u64,
            next: 0,
            last_cycle: None,
            end_cycle: cycles,
        }
    }
}

impl CycleClock for WallClock {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, TransportError> {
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
        if self.end_cycle.is_some_and(|end| k >= end) || stop_requested() {
            return Ok(None);
        }
        let deadline = self.start_ns + k * self.period_ns;
        let ts = TimeSpec::new((deadline / 1_000_000_000) as i64, (deadline % 1_000_000_000) as i64);
        loop {
            match clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts) {
                Ok(_) => break,
                Err(nix::errno::Errno::EINTR) if !stop_requested() => continue,
                Err(nix::errno::Errno::EINTR) => return Ok(None),
                Err(e) => return Err(TransportError(format!("clock_nanosleep: {e}"))),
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
}

/// The tick the driver publishes: run cycle `cycle` (simulated time `stamp_ns`), or stop.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("asn::TickMsg")]
pub struct TickMsg {
    pub cycle: u64,
    pub stamp_ns: u64,
    /// Monotonic time of publication, for the followers' wake-up lateness.
    pub sent_ns: u64,
    pub stop: u32,
    pub _pad: u32,
}

#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("asn::DoneMsg")]
pub struct DoneMsg {
    pub participant: u32,
    pub _pad: u32,
    pub cycle: u64,
}

pub const TICK: &str = "ctl/tick";
pub const DONE: &str = "ctl/done";
/// The cycle a follower reports once all its ports exist: the driver waits for it before tick 0.
pub const READY: u64 = u64::MAX;

/// Service limits of the control services for `participants` followers.
pub fn control_limits(participants: usize) -> (Limits, Limits) {
    let tick = Limits {
        max_publishers: 1,
        max_subscribers: participants + 1,
        max_nodes: participants + 2,
        buffer: 4,
        max_held: 2,
        max_loaned: 2,
    };
    let done = Limits {
        max_publishers: participants + 1,
        max_subscribers: 1,
        max_nodes: participants + 2,
        buffer: 4,
        max_held: 2,
        max_loaned: 2,
    };
    (tick, done)
}

/// The longest a staggered follower sleeps without listening for ticks (see `sleep_to_expected_slot`).
const MAX_BLIND_SLEEP_NS: u64 = 2_000_000_000;

/// A participant's side of lockstep: sleeps on the tick event, reports done.
pub struct LockstepFollower {
    participant: u32,
    ticks: Subscriber<Ipc, TickMsg, ()>,
    tick_event: Listener<Ipc>,
    done: Publisher<Ipc, DoneMsg, ()>,
    done_event: Notifier<Ipc>,
    last_cycle: Option<u64>,
    /// The last tick run, for guessing when the next one comes (staggered real time).
    last_tick: Option<TickMsg>,
    stop_pending: bool,
    /// Real time only: run each cycle this long after its tick, so that many followers do not all
    /// wake at once (`--stagger`).
    pub phase_ns: u64,
}

impl LockstepFollower {
    pub fn new(t: &Transport, participant: u32, participants: usize) -> Result<Self, TransportError> {
        let (tick_l, done_l) = control_limits(participants);
        Ok(Self {
            participant,
            ticks: t.subscriber(TICK, tick_l)?,
            tick_event: t.listener(TICK, tick_l)?,
            done: t.publisher(DONE, done_l)?,
            done_event: t.notifier(DONE, done_l)?,
            last_cycle: None,
            last_tick: None,
            stop_pending: false,
            phase_ns: 0,
        })
    }
}

impl LockstepFollower {
    /// Staggered real time: sleep until this follower's slot after the tick expected next (the last
    /// tick's send time plus one period), so that a thousand followers are not all woken by the tick
    /// event only to sleep again. A tick later than expected is still waited for on the event.
    fn sleep_to_expected_slot(&self) {
        let Some(t) = self.last_tick.filter(|t| self.phase_ns > 0 && t.cycle > 0) else {
            return;
        };
        let period_ns = t.stamp_ns / t.cycle;
        if period_ns > MAX_BLIND_SLEEP_NS {
            // A stop sent meanwhile would be seen only after the sleep: too late for the launcher.
            return;
        }
        let due = t.sent_ns + period_ns + self.phase_ns;
        if due > monotonic_ns() {
            let ts = TimeSpec::new((due / 1_000_000_000) as i64, (due % 1_000_000_000) as i64);
            let _ = clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts);
        }
    }

    /// Reports that every port of this participant exists.
    pub fn ready(&mut self) -> Result<(), TransportError> {
        self.cycle_done(&CycleInfo {
            cycle: READY,
            stamp_ns: 0,
        })
    }
}

impl CycleClock for LockstepFollower {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, TransportError> {
        self.sleep_to_expected_slot();
        loop {
            if self.stop_pending {
                return Ok(None);
            }
            // The newest tick to run; a stop that came with it is acted on at the next call, so the
            // last cycle still runs.
            let mut newest: Option<TickMsg> = None;
            while let Some(s) = self
                .ticks
                .receive()
                .map_err(|e| TransportError(format!("tick: {e:?}")))?
            {
                if s.stop != 0 {
                    self.stop_pending = true;
                } else if self.last_cycle.is_none_or(|l| s.cycle > l) {
                    newest = Some(*s);
                }
            }
            if let Some(t) = newest {
                let due = t.sent_ns + self.phase_ns;
                if self.phase_ns > 0 {
                    let ts = TimeSpec::new((due / 1_000_000_000) as i64, (due % 1_000_000_000) as i64);
                    let _ = clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts);
                }
                let lateness = Duration::from_nanos(monotonic_ns().saturating_sub(due));
                // Ticks that came while the last cycle still ran (real time only) are skipped.
                let skipped = self.last_cycle.map_or(0, |l| t.cycle.saturating_sub(l + 1));
                self.last_cycle = Some(t.cycle);
                self.last_tick = Some(t);
                let info = CycleInfo {
                    cycle: t.cycle,
                    stamp_ns: t.stamp_ns,
                };
                return Ok(Some(Wakeup {
                    info,
                    lateness,
                    skipped,
                }));
            }
            if self.stop_pending {
                return Ok(None);
            }
            if stop_requested() {
                return Ok(None);
            }
            let woke = wait_event(&self.tick_event, Duration::from_millis(200))?;
            // Until the first tick, repeat READY: the driver's subscriber may not have existed when
            // it was first sent, and samples are not kept for late subscribers.
            if !woke && self.last_cycle.is_none() {
                self.ready()?;
            }
        }
    }

    fn cycle_done(&mut self, info: &CycleInfo) -> Result<(), TransportError> {
        self.done
            .send_copy(DoneMsg {
                participant: self.participant,
                _pad: 0,
                cycle: info.cycle,
            })
            .map_err(|e| TransportError(format!("done: {e:?}")))?;
        self.done_event
            .notify()
            .map_err(|e| TransportError(format!("done event: {e:?}")))?;
        Ok(())
    }
}

/// The driver's side: publishes ticks and waits until every live participant is done.
pub struct LockstepDriver {
    ticks: Publisher<Ipc, TickMsg, ()>,
    tick_event: Notifier<Ipc>,
    done: Subscriber<Ipc, DoneMsg, ()>,
    done_event: Listener<Ipc>,
    done_flags: Vec<bool>,
    /// Participants that died: no longer waited for.
    pub gone: Vec<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Barrier {
    AllDone,
    Stopped,
}

impl LockstepDriver {
    pub fn new(t: &Transport, participants: usize) -> Result<Self, TransportError> {
        let (tick_l, done_l) = control_limits(participants);
        Ok(Self {
            ticks: t.publisher(TICK, tick_l)?,
            tick_event: t.notifier(TICK, tick_l)?,
            done: t.subscriber(DONE, done_l)?,
            done_event: t.listener(DONE, done_l)?,
            done_flags: vec![false; participants],
            gone: vec![false; participants],
        })
    }

    pub fn tick(&mut self, cycle: u64, stamp_ns: u64) -> Result<(), TransportError> {
        self.done_flags.iter_mut().for_each(|d| *d = false);
        self.publish(TickMsg {
            cycle,
            stamp_ns,
            sent_ns: monotonic_ns(),
            stop: 0,
            _pad: 0,
        })
    }

    pub fn stop(&mut self) -> Result<(), TransportError> {
        self.publish(TickMsg {
            stop: 1,
            sent_ns: monotonic_ns(),
            ..Default::default()
        })
    }

    fn publish(&mut self, msg: TickMsg) -> Result<(), TransportError> {
        self.ticks
            .send_copy(msg)
            .map_err(|e| TransportError(format!("tick: {e:?}")))?;
        self.tick_event
            .notify()
            .map_err(|e| TransportError(format!("tick event: {e:?}")))?;
        Ok(())
    }

    /// Waits for every participant not marked gone to report `cycle` done. `check_alive` is called
    /// after each quiet interval and returns the indices of participants that died.
    pub fn wait_done(
        &mut self,
        cycle: u64,
        mut check_alive: impl FnMut() -> Vec<usize>,
    ) -> Result<Barrier, TransportError> {
        let mut quiet_since = Instant::now();
        loop {
            while let Some(s) = self
                .done
                .receive()
                .map_err(|e| TransportError(format!("done: {e:?}")))?
            {
                let p = s.participant as usize;
                if s.cycle == cycle && p < self.done_flags.len() {
                    self.done_flags[p] = true;
                }
            }
            if self.done_flags.iter().zip(&self.gone).all(|(d, g)| *d || *g) {
                return Ok(Barrier::AllDone);
            }
            if stop_requested() {
                return Ok(Barrier::Stopped);
            }
            if wait_event(&self.done_event, Duration::from_millis(100))? {
                quiet_since = Instant::now();
            } else if quiet_since.elapsed() > Duration::from_millis(500) {
                for p in check_alive() {
                    if p < self.gone.len() {
                        self.gone[p] = true;
                    }
                }
                quiet_since = Instant::now();
            }
        }
    }
}
