//! Starts a run's processes, prefixes their log lines with their names, stops them all on Ctrl-C, on a
//! crash (by policy) or at the end, reaps every child and removes what dead iceoryx2 nodes left.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::signals::stop_requested;

#[derive(Debug, Clone)]
pub struct ChildSpec {
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<String>,
    /// When this child ends, the run ends (the simulator).
    pub primary: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CrashPolicy {
    StopAll,
    KeepRunning,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChildEnd {
    Exited(i32),
    Signalled(i32),
}

#[derive(Debug, Clone)]
pub struct LaunchReport {
    pub ends: Vec<(String, ChildEnd)>,
    pub crashed: Vec<String>,
    pub interrupted: bool,
    pub stale_nodes_removed: usize,
}

impl LaunchReport {
    /// 0: all fine; 130: interrupted; 3: a child crashed.
    pub fn exit_code(&self) -> i32 {
        if self.interrupted {
            130
        } else if !self.crashed.is_empty() {
            3
        } else {
            0
        }
    }
}

struct Running {
    name: String,
    child: Child,
    primary: bool,
    end: Option<ChildEnd>,
    pipes: Vec<JoinHandle<()>>,
}

fn forward(name: String, reader: impl std::io::Read + Send + 'static, to_stderr: bool) -> JoinHandle<()> {
    std::thread::Builder::new()
        .name(format!("log-{name}"))
        .spawn(move || {
            for line in BufReader::new(reader).lines().map_while(Result::ok) {
                if to_stderr {
                    let _ = writeln!(std::io::stderr().lock(), "[{name}] {line}");
                } else {
                    let _ = writeln!(std::io::stdout().lock(), "[{name}] {line}");
                }
            }
        })
        .unwrap_or_else(|_| std::thread::spawn(|| {}))
}

fn spawn(spec: &ChildSpec) -> std::io::Result<Running> {
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // Own process group: Ctrl-C reaches the launcher, which stops the children in order. If the
    // launcher itself dies, the kernel sends each child SIGTERM.
    cmd.process_group(0);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)?;
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    let mut pipes = Vec::new();
    if let Some(out) = child.stdout.take() {
        pipes.push(forward(spec.name.clone(), out, false));
    }
    if let Some(err) = child.stderr.take() {
        pipes.push(forward(spec.name.clone(), err, true));
    }
    Ok(Running {
        name: spec.name.clone(),
        child,
        primary: spec.primary,
        end: None,
        pipes,
    })
}

fn end_of(status: std::process::ExitStatus) -> ChildEnd {
    match (status.code(), status.signal()) {
        (Some(c), _) => ChildEnd::Exited(c),
        (None, Some(s)) => ChildEnd::Signalled(s),
        _ => ChildEnd::Exited(-1),
    }
}

/// Runs the children until the primary ends, Ctrl-C, or a crash under `StopAll`. `on_poll` is called
/// about every 50 ms on the launcher thread (progress display).
pub fn run(
    specs: &[ChildSpec],
    policy: CrashPolicy,
    grace: Duration,
    mut on_poll: impl FnMut(),
) -> std::io::Result<LaunchReport> {
    let mut running: Vec<Running> = Vec::new();
    for spec in specs {
        match spawn(spec) {
            Ok(r) => running.push(r),
            Err(e) => {
                stop_all(&mut running, grace);
                return Err(std::io::Error::new(
                    e.kind(),
                    format!("cannot start {}: {e}", spec.name),
                ));
            }
        }
    }
    let mut crashed = Vec::new();
    let mut interrupted = false;
    loop {
        let mut primary_ended = false;
        let mut must_stop = false;
        for r in running.iter_mut().filter(|r| r.end.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                let end = end_of(status);
                if end != ChildEnd::Exited(0) {
                    eprintln!("[asn] {} ended abnormally: {end:?}", r.name);
                    crashed.push(r.name.clone());
                    must_stop |= policy == CrashPolicy::StopAll || r.primary;
                }
                primary_ended |= r.primary;
                r.end = Some(end);
            }
        }
        if stop_requested() {
            interrupted = true;
            break;
        }
        if primary_ended || must_stop || running.iter().all(|r| r.end.is_some()) {
            break;
        }
        on_poll();
        std::thread::sleep(Duration::from_millis(50));
    }
    if !interrupted && crashed.is_empty() {
        // A normal end: the others finish their last cycle and write their reports on their own.
        linger(&mut running, grace);
    }
    stop_all(&mut running, grace);
    let stale_nodes_removed = crate::transport::remove_stale_resources();
    let ends = running
        .iter()
        .map(|r| (r.name.clone(), r.end.clone().unwrap_or(ChildEnd::Exited(-1))))
        .collect();
    Ok(LaunchReport {
        ends,
        crashed,
        interrupted,
        stale_nodes_removed,
    })
}

/// Waits up to `grace` for the children to exit by themselves.
fn linger(running: &mut [Running], grace: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < grace && !stop_requested() {
        for r in running.iter_mut().filter(|r| r.end.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                r.end = Some(end_of(status));
            }
        }
        if running.iter().all(|r| r.end.is_some()) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGTERM to every child still running, SIGKILL after `grace`, then reap all and join their pipes.
fn stop_all(running: &mut [Running], grace: Duration) {
    let signal = |r: &Running, s: Signal| {
        let _ = kill(Pid::from_raw(r.child.id() as i32), s);
    };
    for r in running.iter().filter(|r| r.end.is_none()) {
        signal(r, Signal::SIGTERM);
    }
    let t0 = Instant::now();
    loop {
        for r in running.iter_mut().filter(|r| r.end.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                r.end = Some(end_of(status));
            }
        }
        if running.iter().all(|r| r.end.is_some()) {
            break;
        }
        if t0.elapsed() > grace {
            for r in running.iter_mut().filter(|r| r.end.is_none()) {
                eprintln!("[asn] {} did not stop within {:?}: killed", r.name, grace);
                signal(r, Signal::SIGKILL);
                if let Ok(status) = r.child.wait() {
                    r.end = Some(end_of(status));
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for r in running.iter_mut() {
        for p in r.pipes.drain(..) {
            let _ = p.join();
        }
    }
}
