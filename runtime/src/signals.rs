//! Ctrl-C and SIGTERM set a flag that every loop of the process checks; the signal that asked is kept
//! for the exit code (130 for SIGINT, 143 for SIGTERM, as shells report them).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};

static STOP: AtomicBool = AtomicBool::new(false);
static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);
static SUSPEND: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(sig: nix::libc::c_int) {
    let _ = STOP_SIGNAL.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

extern "C" fn on_suspend(_: nix::libc::c_int) {
    SUSPEND.store(true, Ordering::SeqCst);
}

/// Installs the handlers (without SA_RESTART, so blocking sleeps return early) and returns the flag.
/// A wait that returns early for any other signal (SIGCONT after a stop, a debugger attaching) is a
/// spurious wake-up: loops go on unless this flag is set.
pub fn install_stop_handler() -> &'static AtomicBool {
    let action = SigAction::new(SigHandler::Handler(on_signal), SaFlags::empty(), SigSet::empty());
    for sig in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        let _ = unsafe { sigaction(sig, &action) };
    }
    &STOP
}

/// Whether this process was asked to stop (the flag of `Stop::process`).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// The one way a loop learns that it should end: a flag that the process's signal handlers set (or,
/// in tests, one of its own). Clocks and the harness all read the same one.
#[derive(Debug, Clone, Copy)]
pub struct Stop(&'static AtomicBool);

impl Stop {
    /// The flag SIGINT and SIGTERM set (see `install_stop_handler`).
    pub fn process() -> Self {
        Stop(&STOP)
    }

    /// A flag of its own, that only `request` sets: for tests that run participants side by side.
    pub fn detached() -> Self {
        Stop(Box::leak(Box::new(AtomicBool::new(false))))
    }

    /// Whether a stop was asked for.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// Asks every loop that reads this flag to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// The signal that asked this process to stop, if one did.
pub fn stop_signal() -> Option<i32> {
    match STOP_SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The exit code of a process stopped by a signal: 128 + its number (130 Ctrl-C, 143 SIGTERM).
pub fn stop_exit_code() -> Option<i32> {
    stop_signal().map(|s| 128 + s)
}

/// Job control for a launcher whose children run in their own process groups: Ctrl-Z (SIGTSTP) only
/// reaches the launcher, which must stop its children before it stops itself. The handler sets a flag
/// that `take_suspend_request` reads.
pub fn install_suspend_handler() {
    let action = SigAction::new(SigHandler::Handler(on_suspend), SaFlags::empty(), SigSet::empty());
    // SAFETY: the handler only stores to an atomic.
    let _ = unsafe { sigaction(Signal::SIGTSTP, &action) };
}

/// True once per Ctrl-Z.
pub fn take_suspend_request() -> bool {
    SUSPEND.swap(false, Ordering::SeqCst)
}

/// Stops this process as the default SIGTSTP action would, and returns once it is continued.
pub fn suspend_self() {
    let default = SigAction::new(SigHandler::SigDfl, SaFlags::empty(), SigSet::empty());
    // SAFETY: restoring the default disposition and raising a signal at ourselves.
    unsafe {
        let _ = sigaction(Signal::SIGTSTP, &default);
        let _ = nix::sys::signal::raise(Signal::SIGTSTP);
    }
    install_suspend_handler();
}
