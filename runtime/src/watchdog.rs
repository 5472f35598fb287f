//! A process asked to stop ends within a few seconds, even when its cycle is stuck in a long
//! computation: once a stop is requested, a watchdog thread waits a grace period for the process to
//! finish on its own, then ends it. It also drains the cycle thread's events (overruns, misses), so
//! that the cycle thread never formats or writes.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;

use crate::signals::{stop_exit_code, stop_requested};
use crate::stage::CycleEvent;

/// How long a process has to end after a stop is requested before its watchdog ends it.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// Exit code of a process its watchdog ended when no signal asked it to stop.
pub const EXIT_STUCK: i32 = 70;

/// A process's watchdog thread: it prints the cycle events and ends the process if it is still
/// running `grace` after a stop was asked for. It stops at `finish` or on drop.
pub struct Watchdog {
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    /// Starts the watchdog of process `name`; `events`, when given, are printed as they come.
    pub fn start(name: &str, events: Option<Arc<ArrayQueue<CycleEvent>>>, grace: Duration) -> std::io::Result<Self> {
        let done = Arc::new(AtomicBool::new(false));
        let (flag, name) = (done.clone(), name.to_string());
        let thread = std::thread::Builder::new().name("watchdog".into()).spawn(move || {
            let mut stop_seen: Option<Instant> = None;
            loop {
                if let Some(q) = &events {
                    while let Some(e) = q.pop() {
                        tracing::warn!("{e}");
                    }
                }
                if flag.load(Ordering::SeqCst) {
                    return;
                }
                if stop_requested() {
                    let t0 = *stop_seen.get_or_insert_with(Instant::now);
                    if t0.elapsed() > grace {
                        tracing::error!(
                            "{name} still busy {:.0} s after it was asked to stop: ending it",
                            grace.as_secs_f64()
                        );
                        std::process::exit(stop_exit_code().unwrap_or(EXIT_STUCK));
                    }
                }
                // A few wake-ups a second: a thousand processes' watchdogs must cost next to nothing.
                // Parked, not asleep, so that `finish` wakes it and the process ends at once.
                std::thread::park_timeout(Duration::from_millis(200));
            }
        })?;
        Ok(Self {
            done,
            thread: Some(thread),
        })
    }

    /// The process is finishing on its own: the watchdog prints what is left and ends.
    pub fn finish(mut self) {
        self.stop_thread();
    }

    fn stop_thread(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop_thread();
    }
}
