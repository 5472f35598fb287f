//! Stages and the executor that runs them in order each cycle, within per-stage budgets.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use serde::{Deserialize, Serialize};

use crate::latency::{LatencyHistogram, LatencySummary};

/// One cycle's identity: its index and its time stamp (simulated or wall, in ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleInfo {
    /// The cycle's index, from 0.
    pub cycle: u64,
    /// Its time stamp in ns: `cycle · period` in lockstep and on the mock clock, the monotonic
    /// deadline on a `WallClock`.
    pub stamp_ns: u64,
}

/// A stage's cycle failed: the run of its process ends with this error.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// A sample could not be sent.
    #[error(transparent)]
    Send(#[from] crate::transport::SendError),
    /// A sample could not be received.
    #[error(transparent)]
    Receive(#[from] crate::transport::ReceiveError),
    /// The stage's own work failed (its state cannot go on).
    #[error("{stage}: {source}")]
    Failed {
        /// The stage's name.
        stage: &'static str,
        /// What went wrong, as the stage's own error type (a caller can downcast it).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl StageError {
    /// A `Failed` error of `stage`, caused by `source` (an error of its own type, or a message).
    pub fn failed(stage: &'static str, source: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        StageError::Failed {
            stage,
            source: source.into(),
        }
    }
}

/// A step of the cycle. Only `process` must be written; it must not allocate once running.
pub trait Stage<Ctx> {
    /// The stage's name in reports and logs.
    fn name(&self) -> &'static str;
    /// Called once before the first cycle: the place to allocate. Does nothing by default.
    fn start(&mut self, _ctx: &mut Ctx) -> Result<(), StageError> {
        Ok(())
    }
    /// The stage's work in one cycle; an error ends the process's run.
    fn process(&mut self, ctx: &mut Ctx, cycle: &CycleInfo) -> Result<(), StageError>;
    /// Called once after the last cycle, also when a cycle failed. Does nothing by default.
    fn stop(&mut self, _ctx: &mut Ctx) {}
}

/// What the cycle thread hands to the log thread, so that no formatting or I/O happens on it.
#[derive(Debug, Clone, Copy)]
pub enum CycleEvent {
    /// A stage took longer than its budget (sent for its first overrun only).
    StageOverrun {
        /// The stage's name.
        stage: &'static str,
        /// The cycle it overran in.
        cycle: u64,
        /// Time the stage took.
        took: Duration,
        /// The stage's budget.
        budget: Duration,
    },
    /// A cycle ran past its period (sent for the first miss only).
    DeadlineMiss {
        /// The cycle that missed.
        cycle: u64,
        /// Time its stages took, without the wake-up lateness.
        took: Duration,
        /// Slots the clock skipped to reach this cycle.
        skipped: u64,
    },
    /// A message from another process failed its checks and was dropped.
    Rejected {
        /// The cycle that dropped it.
        cycle: u64,
        /// The kind of message ("grid", "pose", "scan").
        what: &'static str,
        /// The check it failed.
        why: &'static str,
    },
    /// Something a cycle went on without, or could not do, that is not a refused message.
    Warning {
        /// The cycle it happened in.
        cycle: u64,
        /// What it concerns ("link frame", "detection").
        what: &'static str,
        /// What happened.
        why: &'static str,
    },
}

struct Slot<Ctx> {
    stage: Box<dyn Stage<Ctx>>,
    budget: Duration,
    hist: LatencyHistogram,
    overruns: u64,
}

/// A process's stages, run once per cycle in the order added, and their timing.
pub struct Executor<Ctx> {
    slots: Vec<Slot<Ctx>>,
    /// The cycle period: a cycle that takes longer is a deadline miss.
    pub period: Duration,
    cycle_hist: LatencyHistogram,
    lateness_hist: LatencyHistogram,
    /// Cycles run so far.
    pub cycles: u64,
    /// Cycles whose work ran past the end of their period.
    pub deadline_misses: u64,
    /// Slots not run because an overrun pushed past them (realigned, never replayed), or because
    /// the process was not running when they came (stopped, paused by a debugger).
    pub skipped_slots: u64,
    /// On the wall clock a cycle's deadline is its slot plus one period, so a cycle that starts late
    /// (the process was paused) and then runs past it is a miss too. Off in lockstep, where nothing
    /// waits on the wall clock.
    pub wall_deadlines: bool,
    events: Arc<ArrayQueue<CycleEvent>>,
}

/// One stage's timing over the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageReport {
    /// The stage's name.
    pub name: String,
    /// Its budget per cycle, in ms.
    pub budget_ms: f64,
    /// Cycles in which it took longer than its budget.
    pub overruns: u64,
    /// Time it took per cycle (µs).
    pub compute: LatencySummary,
    /// The histogram behind `compute`, as (ns, count) pairs, for merging across processes.
    pub counts: Vec<(u64, u64)>,
}

/// A participant's cycle timing over the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecutorReport {
    /// The cycle period, in ms.
    pub period_ms: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles whose work ran past the end of their period.
    pub deadline_misses: u64,
    /// Slots not run: an overrun pushed past them, or the process was not running.
    pub skipped_slots: u64,
    /// Cycles that missed their deadline or were not run at all: the figure users read.
    pub missed_cycles: u64,
    /// Stage overruns, summed over the stages.
    pub stage_overruns: u64,
    /// Time all the stages took per cycle (µs).
    pub cycle: LatencySummary,
    /// The histogram behind `cycle`, as (ns, count) pairs.
    pub cycle_counts: Vec<(u64, u64)>,
    /// How late each cycle woke against its due time (µs).
    pub wakeup_lateness: LatencySummary,
    /// The histogram behind `wakeup_lateness`, as (ns, count) pairs.
    pub wakeup_counts: Vec<(u64, u64)>,
    /// Each stage's timing, in the order they run.
    pub stages: Vec<StageReport>,
}

impl<Ctx> Executor<Ctx> {
    /// An executor with no stages, for cycles of `period`.
    pub fn new(period: Duration) -> Self {
        Self {
            slots: Vec::new(),
            period,
            cycle_hist: LatencyHistogram::for_cycles(),
            lateness_hist: LatencyHistogram::for_cycles(),
            cycles: 0,
            deadline_misses: 0,
            skipped_slots: 0,
            wall_deadlines: false,
            events: Arc::new(ArrayQueue::new(256)),
        }
    }

    /// Appends `stage`, to run after those already added; a cycle in which it takes longer than
    /// `budget` counts as an overrun.
    pub fn add(&mut self, stage: Box<dyn Stage<Ctx>>, budget: Duration) {
        self.slots.push(Slot {
            stage,
            budget,
            hist: LatencyHistogram::for_cycles(),
            overruns: 0,
        });
    }

    /// Reports overruns and misses to `events` (shared with whoever drains it) instead of its own queue.
    pub fn use_events(&mut self, events: Arc<ArrayQueue<CycleEvent>>) {
        self.events = events;
    }

    /// Starts the stages in order; the first error ends it and is returned.
    pub fn start(&mut self, ctx: &mut Ctx) -> Result<(), StageError> {
        for s in &mut self.slots {
            s.stage.start(ctx)?;
        }
        Ok(())
    }

    /// Stops every stage, in order.
    pub fn stop(&mut self, ctx: &mut Ctx) {
        for s in &mut self.slots {
            s.stage.stop(ctx);
        }
    }

    /// Runs every stage once; `lateness` is how late the cycle woke against its deadline.
    pub fn run_cycle(&mut self, ctx: &mut Ctx, info: &CycleInfo, lateness: Duration) -> Result<Duration, StageError> {
        let t0 = Instant::now();
        self.lateness_hist.record(lateness);
        for s in &mut self.slots {
            let ts = Instant::now();
            s.stage.process(ctx, info)?;
            let took = ts.elapsed();
            s.hist.record(took);
            if took > s.budget {
                s.overruns += 1;
                if s.overruns == 1 {
                    let _ = self.events.push(CycleEvent::StageOverrun {
                        stage: s.stage.name(),
                        cycle: info.cycle,
                        took,
                        budget: s.budget,
                    });
                }
            }
        }
        let took = t0.elapsed();
        self.cycle_hist.record(took);
        self.cycles += 1;
        Ok(took)
    }

    /// Accounts a finished cycle against its period, and the slots the clock skipped to reach it.
    pub fn account(&mut self, cycle: u64, took: Duration, lateness: Duration, skipped: u64) {
        self.skipped_slots += skipped;
        let used = if self.wall_deadlines { took + lateness } else { took };
        if used > self.period {
            self.deadline_misses += 1;
            if self.deadline_misses == 1 {
                let _ = self.events.push(CycleEvent::DeadlineMiss { cycle, took, skipped });
            }
        }
    }

    /// The timing so far: each histogram summarised, with its counts.
    pub fn report(&self) -> ExecutorReport {
        ExecutorReport {
            period_ms: self.period.as_secs_f64() * 1e3,
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            skipped_slots: self.skipped_slots,
            missed_cycles: self.deadline_misses + self.skipped_slots,
            stage_overruns: self.slots.iter().map(|s| s.overruns).sum(),
            cycle: self.cycle_hist.summary(),
            cycle_counts: self.cycle_hist.counts(),
            wakeup_lateness: self.lateness_hist.summary(),
            wakeup_counts: self.lateness_hist.counts(),
            stages: self
                .slots
                .iter()
                .map(|s| StageReport {
                    name: s.stage.name().to_string(),
                    budget_ms: s.budget.as_secs_f64() * 1e3,
                    overruns: s.overruns,
                    compute: s.hist.summary(),
                    counts: s.hist.counts(),
                })
                .collect(),
        }
    }
}

impl std::fmt::Display for CycleEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CycleEvent::StageOverrun {
                stage,
                cycle,
                took,
                budget,
            } => write!(
                f,
                "stage {stage} ran over its budget in cycle {cycle}: {:.3} ms > {:.3} ms (logged once; all are counted)",
                took.as_secs_f64() * 1e3,
                budget.as_secs_f64() * 1e3
            ),
            CycleEvent::DeadlineMiss { cycle, took, .. } => write!(
                f,
                "cycle {cycle} took {:.3} ms, past its period; the next cycle realigns to the next free slot (logged once; all are counted)",
                took.as_secs_f64() * 1e3
            ),
            CycleEvent::Rejected { cycle, what, why } => write!(
                f,
                "cycle {cycle}: a {what} was dropped: {why} (the first few are logged; all are counted as bad_messages)"
            ),
            CycleEvent::Warning { cycle, what, why } => write!(f, "cycle {cycle}: {what}: {why}"),
        }
    }
}
