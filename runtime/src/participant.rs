//! The harness every process of a run lives in: its transport, its stop flag, its watchdog (which
//! also prints the cycle thread's events), its start-up timing, and the loop that runs an executor's
//! stages on a clock. The simulator, every node and the monitor are participants; so is anyone's
//! own process built on this runtime.

use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use crossbeam::queue::ArrayQueue;
use serde::{Deserialize, Serialize};

use crate::clock::{ClockError, CycleClock, process_cpu_s};
use crate::domain::Domain;
use crate::metrics::ProcessMetrics;
use crate::signals::Stop;
use crate::stage::{CycleEvent, Executor, ExecutorReport, StageError};
use crate::transport::{Backend, OpenError, RemoteConfig, Transport};
use crate::watchdog::{STOP_GRACE, Watchdog};

/// Running a participant's cycles failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The clock could not hand out or close a cycle.
    #[error(transparent)]
    Clock(#[from] ClockError),
    /// A stage failed to start or to process a cycle.
    #[error(transparent)]
    Stage(#[from] StageError),
}

/// Starting a participant failed.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The participant's iceoryx2 node could not be created, or its name was refused.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The domain's folder or prefix cannot be used.
    #[error(transparent)]
    Domain(#[from] crate::domain::DomainError),
    /// The watchdog thread could not be spawned.
    #[error("cannot start the watchdog thread: {0}")]
    Watchdog(std::io::Error),
}

/// What a participant reports at its end, besides what it does.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ParticipantReport {
    /// The participant's name, as given at start.
    pub name: String,
    /// Cycle timing, misses and each stage's compute time.
    pub executor: ExecutorReport,
    /// CPU and memory of the process when the report was made.
    pub metrics: ProcessMetrics,
    /// CPU seconds from the first cycle to the end: the run without the start-up.
    pub run_cpu_s: f64,
    /// Wall and CPU milliseconds of each start-up step, in order, and the peak RSS after it: where a
    /// slow or heavy start goes.
    pub startup_ms: Vec<(String, f64, f64, f64)>,
    /// The iceoryx2 nodes of its run this participant saw in its domain as its cycles began (with
    /// `survey_host`): on an emulated host, only its own host's participants.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_nodes: Option<Vec<String>>,
}

/// One process of a run.
pub struct Participant {
    name: String,
    transport: Rc<Transport>,
    stop: Stop,
    events: Arc<ArrayQueue<CycleEvent>>,
    watchdog: Option<Watchdog>,
    laps: Vec<(String, f64, f64, f64)>,
    last_lap: (Instant, f64),
    cpu_at_start: Option<f64>,
    survey: bool,
    host_nodes: Option<Vec<String>>,
}

impl Participant {
    /// A participant of the run `run_prefix` in `domain`, between processes: it answers SIGINT and
    /// SIGTERM, and its watchdog ends it within `STOP_GRACE` of a stop whatever it is doing.
    pub fn start(domain: &Domain, run_prefix: &str, name: &str) -> Result<Self, StartError> {
        Self::start_with(domain, run_prefix, name, &RemoteConfig::default())
    }

    /// Like `start`, with a Zenoh session for the topics `remote.placement` sends to other hosts.
    pub fn start_with(
        domain: &Domain,
        run_prefix: &str,
        name: &str,
        remote: &RemoteConfig,
    ) -> Result<Self, StartError> {
        crate::signals::install_stop_handler();
        let events = Arc::new(ArrayQueue::new(256));
        let watchdog = Watchdog::start(name, Some(events.clone()), STOP_GRACE).map_err(StartError::Watchdog)?;
        let transport = Transport::with_remote(domain, run_prefix, name, remote)?;
        Ok(Self::of(name, transport, Stop::process(), events, Some(watchdog)))
    }

    /// A participant inside this process (over `Backend::Local`), with a stop flag of its own and no
    /// signal handling: several can run side by side in one test.
    pub fn in_process(domain: &Domain, run_prefix: &str, name: &str) -> Result<Self, StartError> {
        let transport = Transport::with_backend(domain, run_prefix, name, Backend::Local)?;
        Ok(Self::of(
            name,
            transport,
            Stop::detached(),
            Arc::new(ArrayQueue::new(256)),
            None,
        ))
    }

    fn of(
        name: &str,
        transport: Transport,
        stop: Stop,
        events: Arc<ArrayQueue<CycleEvent>>,
        watchdog: Option<Watchdog>,
    ) -> Self {
        Self {
            name: name.to_string(),
            transport: Rc::new(transport),
            stop,
            events,
            watchdog,
            laps: Vec::new(),
            last_lap: (Instant::now(), process_cpu_s() * 1e3),
            cpu_at_start: None,
            survey: false,
            host_nodes: None,
        }
    }

    /// Where this participant opens its topics and events.
    pub fn transport(&self) -> &Transport {
        &self.transport
    }

    /// The transport, for a stage that opens ports while it runs (a link to a new neighbour).
    pub fn shared_transport(&self) -> Rc<Transport> {
        self.transport.clone()
    }

    /// The flag that ends this participant's loop.
    pub fn stop(&self) -> Stop {
        self.stop
    }

    /// Where stages report what they drop or overrun (printed by the watchdog thread).
    pub fn events(&self) -> Arc<ArrayQueue<CycleEvent>> {
        self.events.clone()
    }

    /// Lists the iceoryx2 nodes of the domain once the cycles begin (every participant is up then),
    /// for the report: what shares this host's shared memory.
    pub fn survey_host(&mut self) {
        self.survey = true;
    }

    /// Marks the end of a start-up step.
    pub fn lap(&mut self, step: &str) {
        let now = (Instant::now(), process_cpu_s() * 1e3);
        tracing::debug!(
            "start-up: {step} in {:.1} ms",
            (now.0 - self.last_lap.0).as_secs_f64() * 1e3
        );
        self.laps.push((
            step.to_string(),
            (now.0 - self.last_lap.0).as_secs_f64() * 1e3,
            now.1 - self.last_lap.1,
            ProcessMetrics::peak_rss_mb(),
        ));
        self.last_lap = now;
    }

    /// Runs `ex`'s stages on `clock` until the clock ends the run or a stop is asked for: starts the
    /// stages, then each cycle runs them in order and accounts it, then stops them.
    pub fn run<C>(&mut self, ex: &mut Executor<C>, ctx: &mut C, clock: &mut dyn CycleClock) -> Result<(), RunError> {
        ex.use_events(self.events.clone());
        ex.wall_deadlines = clock.on_wall_clock();
        ex.start(ctx)?;
        if self.survey {
            let run = self.transport.run_prefix().to_string() + "/";
            let mut ours = self.transport.alive_nodes();
            ours.retain(|n| n.starts_with(&run));
            self.host_nodes = Some(ours);
        }
        self.cpu_at_start = Some(process_cpu_s());
        let result = self.cycles(ex, ctx, clock);
        ex.stop(ctx);
        result
    }

    fn cycles<C>(&mut self, ex: &mut Executor<C>, ctx: &mut C, clock: &mut dyn CycleClock) -> Result<(), RunError> {
        while !self.stop.requested() {
            let Some(w) = clock.next_cycle()? else { break };
            let took = ex.run_cycle(ctx, &w.info, w.lateness)?;
            ex.account(w.info.cycle, took, w.lateness, w.skipped);
            clock.cycle_done(&w.info)?;
        }
        Ok(())
    }

    /// The report of a participant whose cycles ran on `ex`.
    pub fn report<C>(&self, ex: &Executor<C>) -> ParticipantReport {
        ParticipantReport {
            name: self.name.clone(),
            executor: ex.report(),
            metrics: ProcessMetrics::now(),
            run_cpu_s: self.cpu_at_start.map_or(0.0, |c| process_cpu_s() - c),
            startup_ms: self.laps.clone(),
            host_nodes: self.host_nodes.clone(),
        }
    }

    /// The participant is done (its reports are written): the watchdog prints what is left and ends.
    pub fn finish(mut self) {
        if let Some(w) = self.watchdog.take() {
            w.finish();
        }
    }
}
