//! Lockstep: a driver hands out cycle k only when every follower reported k − 1 done, so a run
//! repeats exactly whatever the OS does. The driver's ticks and the followers' done reports, the
//! control topics they share (`Control`), and both clocks (`LockstepDriver`, `LockstepFollower`).

use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;

use crate::clock::{ClockError, CycleClock, Wakeup, WallClock, monotonic_ns, sleep_until_ns, sleep_until_ns_or_stop};
pub use crate::done::{DoneMsg, LOST_STATE, READY};
pub use crate::membership::{FollowerState, LATE, MembersHeader, Membership};
use crate::signals::Stop;
use crate::stage::CycleInfo;
use crate::topic::{Event, Limits, Topic};
use crate::transport::{Listener, Notifier, OpenError, Reader, Transport, Writer};

/// The tick the driver publishes: run cycle `cycle` (simulated time `stamp_ns`), or stop.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::TickMsg")]
pub struct TickMsg {
    /// The cycle to run.
    pub cycle: u64,
    /// Simulated time of the cycle, in ns (`cycle · period`).
    pub stamp_ns: u64,
    /// Monotonic time of publication, for the followers' wake-up lateness. Staggered followers
    /// count their slots from it: counted from the cycle's deadline instead, every node whose slot
    /// fell within the driver's own work woke at once when the tick came (cycle p99 35–45 ms at
    /// 880 nodes, against 3.2–3.7 ms).
    pub sent_ns: u64,
    /// Nonzero: stop after the cycle in progress; `cycle` and `stamp_ns` are then unused.
    pub stop: u32,
    /// Explicit padding, so that every byte of the message is defined; always 0.
    pub _pad: u32,
}

/// The control topics, the tick's wake-up and the done reports, for `followers` followers.
pub struct Control {
    /// Driver to followers: the cycle to run, or stop.
    pub tick: Topic<TickMsg>,
    /// Wakes the followers once a tick is published.
    pub tick_event: Event,
    /// Followers to driver: a cycle done, or ready, as the event's id (see `crate::done`).
    pub done_event: Event,
    /// Driver to followers: which followers died, and in which cycle.
    pub members: Topic<u32, MembersHeader>,
}

impl Control {
    /// Sized for one driver and `followers` followers (with room for one port more on the
    /// followers' side); 4 samples queued per reader.
    pub fn new(followers: usize) -> Self {
        let tick = Limits {
            max_publishers: 1,
            max_subscribers: followers + 1,
            max_nodes: followers + 2,
            buffer: 4,
            max_held: 2,
            max_loaned: 2,
        };
        let done = Limits {
            max_publishers: followers + 1,
            max_subscribers: 1,
            ..tick
        };
        Self {
            members: crate::membership::members_topic(followers),
            tick: Topic::single("ctl/tick", tick),
            tick_event: Event::new("ctl/tick", tick),
            done_event: Event::new("ctl/done", done).with_ids(crate::done::ids(followers)),
        }
    }
}

/// The longest a staggered follower sleeps without listening for ticks (see `sleep_to_expected_slot`).
const MAX_BLIND_SLEEP_NS: u64 = 2_000_000_000;

/// A participant's side of lockstep: sleeps on the tick event, reports done.
pub struct LockstepFollower {
    participant: u32,
    ticks: Reader<TickMsg, ()>,
    tick_event: Listener,
    done_event: Notifier,
    last_cycle: Option<u64>,
    /// A tick after `last_cycle` already taken from the queue, to run next.
    newer_tick: Option<TickMsg>,
    /// The last tick run, for guessing when the next one comes (staggered real time).
    last_tick: Option<TickMsg>,
    stop_pending: bool,
    stop: Stop,
    realtime: bool,
    /// Sent with ready (`LOST_STATE`).
    flags: u32,
    /// Real time only: run each cycle this long after its tick, so that many followers do not all
    /// wake at once (staggered, `asn stress`'s default).
    pub phase_ns: u64,
    /// Connected again each time ready is repeated (`connect_while_waiting`).
    connect: Option<Rc<Transport>>,
}

impl LockstepFollower {
    /// Follower number `participant` of `followers`; `realtime` when the driver ticks on the wall
    /// clock and does not wait.
    pub fn new(
        t: &Transport,
        participant: u32,
        followers: usize,
        realtime: bool,
        stop: Stop,
    ) -> Result<Self, OpenError> {
        let c = Control::new(followers);
        Ok(Self {
            participant,
            ticks: t.reader(&c.tick)?,
            tick_event: t.listener(&c.tick_event)?,
            done_event: t.notifier(&c.done_event)?,
            last_cycle: None,
            newer_tick: None,
            last_tick: None,
            stop_pending: false,
            stop,
            realtime,
            flags: 0,
            phase_ns: 0,
            connect: None,
        })
    }

    /// Until the first tick, each time ready is repeated, connects `t`'s ports to the peers that
    /// appeared meanwhile: the team's connections are made before the clock starts, not all at
    /// once in its first cycle.
    pub fn connect_while_waiting(&mut self, t: Rc<Transport>) {
        self.connect = Some(t);
    }

    /// Staggered real time: sleep until this follower's slot after the tick expected next (the last
    /// tick's send time plus one period), so that a thousand followers are not all woken by the tick
    /// event only to sleep again. A tick later than expected is still waited for on the event.
    fn sleep_to_expected_slot(&self) {
        if self.newer_tick.is_some() || self.stop_pending {
            return;
        }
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
            let _ = sleep_until_ns(due);
        }
    }

    /// The last cycle handed out, if any.
    pub fn last_cycle(&self) -> Option<u64> {
        self.last_cycle
    }

    /// Reports that every port of this participant exists.
    pub fn ready(&mut self) -> Result<(), ClockError> {
        self.report(READY)
    }

    /// This follower was restarted without its state: its ready says so.
    pub fn lost_state(&mut self) {
        self.flags |= LOST_STATE;
    }

    fn report(&mut self, cycle: u64) -> Result<(), ClockError> {
        self.done_event.notify_id(crate::done::encode(DoneMsg {
            participant: self.participant,
            flags: if cycle == READY { self.flags } else { 0 },
            cycle,
        }))?;
        Ok(())
    }
}

impl CycleClock for LockstepFollower {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError> {
        self.sleep_to_expected_slot();
        loop {
            // A stop that came with the newest tick is acted on at the next call, so the last cycle
            // still runs.
            self.take_ticks()?;
            if let Some(t) = self.newer_tick.take() {
                let due = t.sent_ns + self.phase_ns;
                if self.phase_ns > 0 {
                    let _ = sleep_until_ns(due);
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
            if self.stop_pending || self.stop.requested() {
                return Ok(None);
            }
            let woke = self.tick_event.wait(Duration::from_millis(200))?;
            // Until the first tick, repeat READY: the driver's listener may not have existed when it
            // was first sent, and a notification reaches only the listeners that exist.
            if !woke && self.last_cycle.is_none() {
                if let Some(t) = &self.connect {
                    t.update_connections();
                }
                self.ready()?;
            }
        }
    }

    fn cycle_done(&mut self, info: &CycleInfo) -> Result<(), ClockError> {
        // In lockstep a newer tick means the driver went on without this cycle (its timeout): the
        // report would be stale, and read as a later cycle of the same residue (`crate::done`).
        if !self.realtime {
            self.take_ticks()?;
            if self.newer_tick.is_some() {
                return Ok(());
            }
        }
        self.report(info.cycle)
    }

    fn on_wall_clock(&self) -> bool {
        self.realtime
    }
}

impl LockstepFollower {
    /// Takes the ticks that came: the newest one after the cycle in hand into `newer_tick`, a stop
    /// into `stop_pending`.
    fn take_ticks(&mut self) -> Result<(), ClockError> {
        while let Some(s) = self.ticks.receive()? {
            let Some(t) = s.value().copied() else { continue };
            if t.stop != 0 {
                self.stop_pending = true;
            } else if self.last_cycle.is_none_or(|l| t.cycle > l) && self.newer_tick.is_none_or(|n| t.cycle > n.cycle) {
                self.newer_tick = Some(t);
            }
        }
        Ok(())
    }
}

/// The driver's side of lockstep: it publishes the ticks and, in lockstep, waits for every live
/// follower before the next cycle. As a clock it is what paces its own participant (the simulator):
/// `next_cycle` returns cycle k once the followers finished k − 1 (or, on the wall clock, at k's
/// deadline), and `cycle_done` publishes tick k.
pub struct LockstepDriver {
    ticks: Writer<TickMsg, ()>,
    tick_event: Notifier,
    done_event: Listener,
    /// Report ids taken by one wait (from iceoryx2 each at most once: no growth past the first
    /// cycles).
    done_ids: Vec<usize>,
    /// Reports over Zenoh that were no id of the event, as last warned of.
    malformed_reports: u64,
    done_flags: Vec<bool>,
    /// Followers that died: no longer waited for.
    pub gone: Vec<bool>,
    /// The cycle each follower that died failed to finish (what the membership sample says).
    pub gone_at: Vec<Option<u64>>,
    members: Writer<u32, MembersHeader>,
    /// Followers the last barrier went on without (its timeout).
    late: Vec<bool>,
    /// Each follower's `FollowerState`, for the driver's own stages (see `follower_states`).
    states: std::sync::Arc<Vec<std::sync::atomic::AtomicU8>>,
    /// How long a barrier waits for a follower that is alive but silent (hung); None: for ever.
    pub timeout: Option<Duration>,
    /// Follower-cycles a barrier went on without (the timeout).
    pub passed_over: u64,
    /// On the wall clock, when the followers were last checked for life.
    last_check: Instant,
    stop: Stop,
    period_ns: u64,
    /// When the last tick was sent: on the wall clock the stop waits one period from it.
    last_sent_ns: u64,
    cycles: u64,
    next: u64,
    /// On the wall clock: ticks at deadlines, no waiting.
    wall: Option<WallClock>,
    check_alive: Box<dyn FnMut() -> (Vec<usize>, Instant)>,
    /// When each follower was last heard from (a report of any kind).
    heard: Vec<Option<Instant>>,
    /// Set when the run ended before its last cycle (a stop).
    pub stopped: bool,
    /// Set when every follower finished the last cycle.
    pub finished: bool,
    /// Followers that die are waited for while they restart (None: a death is for good).
    pub restart: Option<RestartWait>,
    /// Deaths of each follower seen (or told by a new start) so far.
    deaths: Vec<u32>,
    /// Lockstep slowed down to be watched: a cycle starts no earlier than this after the last one.
    pub pace: Option<Duration>,
    /// When the last paced cycle started.
    paced_from: Option<u64>,
    /// Since when, and from which cycle on, each follower has been down and waited for.
    down_since: Vec<Option<(Instant, u64)>>,
    /// Followers that reported ready and no cycle since: a repeated ready is not a new start.
    fresh: Vec<bool>,
    /// Followers that came back in the barrier just ended (their cycle was not run).
    rejoined: Vec<bool>,
    /// The first cycle each follower runs after its last return (0: never came back).
    back_at: Vec<u64>,
    /// Since which barrier each follower has been passed over without reporting.
    lag_from: Vec<Option<u64>>,
    /// Every return of a follower that was restarted, in order.
    pub rejoins: Vec<Rejoin>,
}

/// How long the driver waits for followers that died to come back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RestartWait {
    /// The followers that are restarted; a death of any other is for good.
    pub restarted: Vec<bool>,
    /// Deaths a follower may come back from; the next one is for good.
    pub max: u32,
    /// How long after it was seen dead a follower may take to report ready again.
    pub window: Duration,
}

/// A follower that died came back (a new process reported ready).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rejoin {
    /// The follower's index.
    pub follower: usize,
    /// The cycle it failed to finish.
    pub failed: u64,
    /// The first cycle it runs again.
    pub back_at: u64,
}

/// How the barrier of one cycle ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Barrier {
    /// Every follower not marked gone reported the cycle.
    AllDone,
    /// A stop was asked for before they all had.
    Stopped,
}

impl LockstepDriver {
    /// Drives `cycles` cycles of `period` for `followers` followers. `check_alive` is called after
    /// each quiet interval of a barrier and returns the indices of followers that died, and when it
    /// looked (an answer from a look beside the cycles may be older than a follower's last
    /// report: that follower came back meanwhile, and is not taken for dead). With
    /// `wall_start_ns` the ticks come at wall-clock deadlines from that time and nobody is waited for.
    pub fn new(
        t: &Transport,
        followers: usize,
        period: Duration,
        cycles: u64,
        wall_start_ns: Option<u64>,
        check_alive: Box<dyn FnMut() -> (Vec<usize>, Instant)>,
        stop: Stop,
    ) -> Result<Self, OpenError> {
        let c = Control::new(followers);
        Ok(Self {
            ticks: t.writer(&c.tick)?,
            tick_event: t.notifier(&c.tick_event)?,
            done_event: t.listener(&c.done_event)?,
            done_ids: Vec::with_capacity(crate::done::ids(followers)),
            malformed_reports: 0,
            members: t.writer(&c.members)?,
            done_flags: vec![false; followers],
            gone: vec![false; followers],
            gone_at: vec![None; followers],
            late: vec![false; followers],
            states: std::sync::Arc::new((0..followers).map(|_| Default::default()).collect()),
            timeout: None,
            passed_over: 0,
            last_check: Instant::now(),
            stop,
            period_ns: period.as_nanos() as u64,
            last_sent_ns: 0,
            cycles,
            next: 0,
            wall: wall_start_ns.map(|s| WallClock::new(s, period, Some(cycles), stop)),
            check_alive,
            heard: vec![None; followers],
            stopped: false,
            finished: false,
            restart: None,
            deaths: vec![0; followers],
            pace: None,
            paced_from: None,
            down_since: vec![None; followers],
            fresh: vec![true; followers],
            rejoined: vec![false; followers],
            back_at: vec![0; followers],
            lag_from: vec![None; followers],
            rejoins: Vec::new(),
        })
    }

    /// Takes a follower's report during the barrier of `cycle`: a ready from a follower that ran
    /// cycles since its last is a new process of it, back after a crash.
    fn take_done(&mut self, d: DoneMsg, cycle: u64) {
        let p = d.participant as usize;
        if p >= self.done_flags.len() || self.gone[p] {
            return;
        }
        self.heard[p] = Some(Instant::now());
        if d.cycle != READY {
            // A late report of the process that died does not make the new one's ready stale.
            if d.cycle >= self.back_at[p] {
                self.fresh[p] = false;
            }
            // The first report after a long lag may be of a cycle a multiple of the residues back.
            let lagged = self.lag_from[p].take();
            if d.cycle == cycle && !lagged.is_some_and(|c0| crate::done::ambiguous(c0, d.cycle)) {
                self.done_flags[p] = true;
            }
            return;
        }
        if cycle == READY {
            self.done_flags[p] = true;
            return;
        }
        if self.fresh[p] || self.restart.is_none() {
            return;
        }
        // Back: its cycle in progress is not run; it takes the next tick.
        let failed = match self.down_since[p].take() {
            Some((_, c)) => c,
            None => {
                self.deaths[p] += 1;
                cycle
            }
        };
        if d.flags & LOST_STATE != 0 {
            self.gone[p] = true;
            self.gone_at[p] = Some(failed);
            self.set_state(p, FollowerState::Gone);
            return;
        }
        self.fresh[p] = true;
        self.done_flags[p] = true;
        self.rejoined[p] = true;
        self.back_at[p] = cycle.saturating_add(1);
        self.lag_from[p] = None;
        self.rejoins.push(Rejoin {
            follower: p,
            failed,
            back_at: cycle.saturating_add(1),
        });
    }

    /// Followers waited for past the restart window are given up for dead.
    fn give_up_late_restarts(&mut self) {
        let Some(w) = &self.restart else { return };
        let window = w.window;
        for p in 0..self.down_since.len() {
            if let Some((since, c)) = self.down_since[p]
                && since.elapsed() > window
            {
                self.down_since[p] = None;
                self.gone[p] = true;
                self.gone_at[p] = Some(c);
                self.set_state(p, FollowerState::Gone);
            }
        }
    }

    /// Each follower's `FollowerState` as the driver's own stages may ask (the simulator does not
    /// wait for the command of a robot that died or was passed over). Set before the barrier that
    /// found it ends.
    pub fn follower_states(&self) -> std::sync::Arc<Vec<std::sync::atomic::AtomicU8>> {
        self.states.clone()
    }

    fn set_state(&self, p: usize, s: FollowerState) {
        if let Some(a) = self.states.get(p) {
            a.store(s as u8, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// Waits until every follower has reported its ports ready.
    pub fn wait_ready(&mut self) -> Result<Barrier, ClockError> {
        let b = self.wait_done(READY)?;
        if b == Barrier::AllDone {
            // Everyone is alive now: one look, so that a follower whose traces vanish later (a
            // cleanup by another run of the domain) is still known to have died.
            self.mark_dead(READY);
        }
        Ok(b)
    }

    /// Connects the tick event to every follower's listener now (its writers are connected by
    /// `Transport::update_connections`), so that the first tick does not make a thousand
    /// connections on the clock.
    pub fn connect(&self) {
        self.tick_event.update_connections();
    }

    /// Moves the wall-clock schedule to start at `start_ns` (once everyone is ready).
    pub fn start_wall_clock_at(&mut self, start_ns: u64) {
        if self.wall.is_some() {
            self.wall = Some(WallClock::new(
                start_ns,
                Duration::from_nanos(self.period_ns),
                Some(self.cycles),
                self.stop,
            ));
        }
    }

    fn publish(&mut self, msg: TickMsg) -> Result<(), ClockError> {
        self.ticks.send(msg)?;
        self.tick_event.notify()?;
        Ok(())
    }

    /// On the wall clock, after the last cycle: one period from the last tick, the latest a staggered
    /// follower's last slot can be, before the stop. Told at once, the followers that ran early
    /// exited while the late ones still ran their last cycle (0.5–0.9 s cycles at 1000 nodes).
    fn wait_out_last_period(&self) {
        sleep_until_ns_or_stop(self.last_sent_ns.saturating_add(self.period_ns), &self.stop);
    }

    /// Tells every follower to stop after the cycle it is on.
    pub fn stop_followers(&mut self) -> Result<(), ClockError> {
        self.publish(TickMsg {
            stop: 1,
            sent_ns: monotonic_ns(),
            ..Default::default()
        })
    }

    /// Waits for every follower not marked gone to report `cycle` done.
    fn wait_done(&mut self, cycle: u64) -> Result<Barrier, ClockError> {
        let mut quiet_since = Instant::now();
        let began = Instant::now();
        let mut reported = Instant::now();
        // Later reports are taken by the wait at the end of each round.
        self.take_reports(cycle, None)?;
        loop {
            if cycle == READY && reported.elapsed() >= Duration::from_secs(2) {
                reported = Instant::now();
                let (ready, n) = (self.done_flags.iter().filter(|d| **d).count(), self.done_flags.len());
                let t = began.elapsed().as_secs_f64();
                let left = (n - ready) as f64 * t / ready.max(1) as f64;
                tracing::info!("start-up: {ready} of {n} ready after {t:.0} s, about {left:.0} s left");
            }
            let all = self.done_flags.iter().zip(&self.gone).all(|(d, g)| *d || *g);
            let timed_out = cycle != READY && self.timeout.is_some_and(|t| began.elapsed() > t);
            if timed_out && !all {
                // A short timeout must not hide a death: the silent ones are looked at first.
                self.mark_dead(cycle);
            }
            if all || timed_out {
                for p in 0..self.done_flags.len() {
                    let silent = !self.done_flags[p] && !self.gone[p];
                    self.passed_over += u64::from(silent);
                    if silent && self.lag_from[p].is_none() {
                        self.lag_from[p] = Some(cycle);
                    }
                    // One back from a restart did not run this cycle either.
                    let late = silent || std::mem::take(&mut self.rejoined[p]);
                    self.late[p] = late;
                    if !self.gone[p] {
                        self.set_state(
                            p,
                            if late {
                                FollowerState::Late
                            } else {
                                FollowerState::Alive
                            },
                        );
                    }
                }
                self.done_flags.iter_mut().for_each(|d| *d = false);
                return Ok(Barrier::AllDone);
            }
            if self.stop.requested() {
                return Ok(Barrier::Stopped);
            }
            if self.take_reports(cycle, Some(Duration::from_millis(100)))? {
                quiet_since = Instant::now();
            } else if quiet_since.elapsed() > Duration::from_millis(500) {
                self.mark_dead(cycle);
                quiet_since = Instant::now();
            }
            self.give_up_late_restarts();
        }
    }

    /// Takes the reports that came, during the barrier of `cycle`, after waiting up to `wait` for
    /// one; true when there was one.
    fn take_reports(&mut self, cycle: u64, wait: Option<Duration>) -> Result<bool, ClockError> {
        let mut ids = std::mem::take(&mut self.done_ids);
        ids.clear();
        let taken = match wait {
            Some(t) => self.done_event.wait_ids(t, |id| ids.push(id)),
            None => self.done_event.try_wait_ids(|id| ids.push(id)),
        };
        for &id in &ids {
            if let Some(d) = crate::done::decode(id, cycle) {
                self.take_done(d, cycle);
            }
        }
        let any = !ids.is_empty();
        self.done_ids = ids;
        let malformed = self.done_event.malformed();
        if malformed > self.malformed_reports {
            tracing::warn!("{malformed} done reports were not ids of the done event: dropped");
            self.malformed_reports = malformed;
        }
        taken?;
        Ok(any)
    }

    /// Asks who died; those newly dead failed to finish `cycle` (`READY`: before the first). With a
    /// restart policy, one that may still come back is waited for instead.
    fn mark_dead(&mut self, cycle: u64) {
        self.last_check = Instant::now();
        let (dead, looked_at) = (self.check_alive)();
        for p in dead {
            let heard_since = self.heard.get(p).copied().flatten().is_some_and(|h| h > looked_at);
            if p < self.gone.len() && !self.gone[p] && self.down_since[p].is_none() && !heard_since {
                if let Some(w) = &self.restart
                    && cycle != READY
                    && w.restarted.get(p).copied().unwrap_or(false)
                    && self.deaths[p] < w.max
                {
                    self.deaths[p] += 1;
                    self.fresh[p] = false;
                    self.down_since[p] = Some((Instant::now(), cycle));
                    continue;
                }
                self.gone[p] = true;
                self.gone_at[p] = Some(if cycle == READY { 0 } else { cycle });
                self.set_state(p, FollowerState::Gone);
            }
        }
    }

    /// Publishes who is alive, for the tick of `cycle`.
    fn publish_members(&mut self, cycle: u64) -> Result<(), ClockError> {
        let (gone_at, late) = (&self.gone_at, &self.late);
        self.members.publish_with(gone_at.len(), MembersHeader { cycle }, |m| {
            for ((x, g), &l) in m.iter_mut().zip(gone_at).zip(late) {
                *x = match g {
                    Some(c) => (*c as u32).saturating_add(1).min(LATE - 1),
                    None if l => LATE,
                    None => 0,
                };
            }
        })?;
        Ok(())
    }
}

impl CycleClock for LockstepDriver {
    fn next_cycle(&mut self) -> Result<Option<Wakeup>, ClockError> {
        let k = self.next;
        if self.wall.is_some() {
            // Nobody is waited for on the wall clock; reports are read for followers back from a
            // restart, and the dead are looked for once a second.
            self.take_reports(self.next.saturating_sub(1), None)?;
            self.rejoined.iter_mut().for_each(|r| *r = false);
            self.done_flags.iter_mut().for_each(|d| *d = false);
            if self.last_check.elapsed() > Duration::from_secs(1) {
                self.mark_dead(self.next);
            }
            self.give_up_late_restarts();
        }
        if let Some(wall) = &mut self.wall {
            let w = wall.next_cycle()?;
            if w.is_none() && self.stop.requested() {
                self.stopped = true;
            } else if w.is_none() {
                self.wait_out_last_period();
            }
            if let Some(w) = w {
                self.next = w.info.cycle + 1;
                // A long run on the wall clock says how far it is, ten times or every minute.
                let every = (self.cycles / 10).max(60_000_000_000 / self.period_ns.max(1)).max(1);
                let k = w.info.cycle;
                if k > 0 && k % every == 0 {
                    let left = (self.cycles - k.min(self.cycles)) as f64 * self.period_ns as f64 * 1e-9;
                    tracing::info!("cycle {k} of {}, {left:.0} s left", self.cycles);
                }
            }
            return Ok(w.map(|w| Wakeup {
                info: CycleInfo {
                    cycle: w.info.cycle,
                    stamp_ns: w.info.cycle * self.period_ns,
                },
                ..w
            }));
        }
        if k > 0 && self.wait_done(k - 1)? == Barrier::Stopped {
            self.stopped = true;
            return Ok(None);
        }
        if k >= self.cycles {
            self.finished = true;
            return Ok(None);
        }
        if let Some(pace) = self.pace {
            // Each cycle one pace after the last one started: after a stall the run keeps its pace
            // instead of sprinting to catch up.
            let step = u64::try_from(pace.as_nanos()).unwrap_or(u64::MAX);
            let due = self.paced_from.map_or(0, |last| last.saturating_add(step));
            sleep_until_ns_or_stop(due, &self.stop);
            self.paced_from = Some(monotonic_ns());
        }
        if self.stop.requested() {
            self.stopped = true;
            return Ok(None);
        }
        self.next = k + 1;
        Ok(Some(Wakeup::on_time(k, self.period_ns)))
    }

    fn cycle_done(&mut self, info: &CycleInfo) -> Result<(), ClockError> {
        self.publish_members(info.cycle)?;
        self.last_sent_ns = monotonic_ns();
        self.publish(TickMsg {
            cycle: info.cycle,
            stamp_ns: info.stamp_ns,
            sent_ns: self.last_sent_ns,
            stop: 0,
            _pad: 0,
        })
    }

    fn on_wall_clock(&self) -> bool {
        self.wall.is_some()
    }
}
