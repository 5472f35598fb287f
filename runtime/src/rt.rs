//! Optional real-time settings: SCHED_FIFO, CPU affinity, locked memory. Without privileges the
//! process runs on with one warning (or fails with `required`); the report states what is in force.

use serde::{Deserialize, Serialize};

/// The real-time settings asked for; the default asks for none.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RtSettings {
    /// SCHED_FIFO priority (1–99) for the calling thread; None keeps SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    /// CPU to pin the calling thread to (0-based); None leaves it free.
    pub cpu: Option<usize>,
    /// Lock every current and future page of the process in RAM (mlockall).
    pub lock_memory: bool,
    /// `--rt`: a missing privilege is an error.
    pub required: bool,
}

/// The real-time settings in force after `apply`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RtReport {
    /// The scheduling policy: `SCHED_OTHER` or `SCHED_FIFO <priority>`.
    pub policy: String,
    /// The CPU pinned to, when pinning worked.
    pub cpu: Option<usize>,
    /// Whether mlockall succeeded.
    pub memory_locked: bool,
    /// Settings that could not be applied, and why (only without `required`).
    pub warnings: Vec<String>,
}

/// A real-time setting asked for with `required` could not be applied.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RtError(String);

/// Makes the calling thread a background one: SCHED_OTHER at nice 10, whatever policy it
/// inherited, so that housekeeping yields to the cycles and still moves on a loaded machine.
/// Lowering needs no privilege; a refusal leaves the thread as it was.
pub fn as_background() {
    let param = nix::libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscalls on the calling thread (0) with a valid parameter struct.
    unsafe {
        nix::libc::sched_setscheduler(0, nix::libc::SCHED_OTHER, &param);
        nix::libc::setpriority(nix::libc::PRIO_PROCESS, 0, 10);
    }
}

/// Applies `settings`: scheduling and pinning to the calling thread (threads it starts later
/// inherit them), locked memory to the whole process. A setting that fails is a warning in the
/// report, or with `required` the error.
pub fn apply(settings: &RtSettings) -> Result<RtReport, RtError> {
    let mut report = RtReport {
        policy: "SCHED_OTHER".into(),
        ..Default::default()
    };
    let fail = |report: &mut RtReport, msg: String| -> Result<(), RtError> {
        if settings.required {
            Err(RtError(msg))
        } else {
            report.warnings.push(msg);
            Ok(())
        }
    };
    if let Some(prio) = settings.fifo_priority {
        let param = nix::libc::sched_param { sched_priority: prio };
        // SAFETY: plain syscall on this process with a valid parameter struct.
        let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_FIFO, &param) };
        if rc == 0 {
            report.policy = format!("SCHED_FIFO {prio}");
        } else {
            let e = std::io::Error::last_os_error();
            fail(
                &mut report,
                format!(
                    "SCHED_FIFO {prio} refused ({e}): grant CAP_SYS_NICE, an `rtprio` entry in /etc/security/limits.conf, or run the container with --cap-add SYS_NICE"
                ),
            )?;
        }
    }
    if let Some(cpu) = settings.cpu {
        let mut set = nix::sched::CpuSet::new();
        let ok = set.set(cpu).is_ok() && nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).is_ok();
        if ok {
            report.cpu = Some(cpu);
        } else {
            fail(
                &mut report,
                format!("cannot pin to CPU {cpu}: it is not in this process's allowed set"),
            )?;
        }
    }
    if settings.lock_memory {
        // mlockall(MCL_FUTURE) under a low RLIMIT_MEMLOCK succeeds and then aborts later allocations.
        let (soft, _) = nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_MEMLOCK).unwrap_or((0, 0));
        let unlimited = soft == nix::sys::resource::RLIM_INFINITY;
        let is_root = nix::unistd::geteuid().is_root();
        if unlimited || is_root {
            use nix::sys::mman::{MlockAllFlags, mlockall};
            match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
                Ok(()) => report.memory_locked = true,
                Err(e) => fail(&mut report, format!("mlockall failed: {e}"))?,
            }
        } else {
            fail(
                &mut report,
                format!(
                    "memory not locked: RLIMIT_MEMLOCK is {} KiB; raise it (ulimit -l unlimited, or `memlock` in limits.conf) or grant CAP_IPC_LOCK",
                    soft / 1024
                ),
            )?;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_background_thread_runs_under_sched_other_at_nice_10_or_lower() {
        let got = std::thread::spawn(|| {
            super::as_background();
            // SAFETY: plain syscalls on the calling thread.
            unsafe {
                (
                    nix::libc::sched_getscheduler(0),
                    nix::libc::getpriority(nix::libc::PRIO_PROCESS, 0),
                )
            }
        })
        .join();
        let Ok((policy, nice)) = got else {
            panic!("the thread panicked")
        };
        assert_eq!(policy, nix::libc::SCHED_OTHER);
        assert!(nice >= 10, "nice {nice}");
    }
}
