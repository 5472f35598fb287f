//! Starts a run's processes, prefixes their log lines with their names, stops them all on Ctrl-C, on a
//! crash (by policy) or at the end, reaps every child and removes what dead iceoryx2 nodes left.
//! Ctrl-Z stops the children with the launcher and `fg` continues them (they run in their own
//! process groups, so the terminal's job control reaches only the launcher).

use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::domain::Domain;
use crate::signals::{stop_exit_code, stop_requested};

/// The file descriptor under which every child finds the launcher's `SharedBlob`.
pub const BLOB_FD: i32 = 3;
/// The path a child opens to read the `SharedBlob`.
pub const BLOB_PATH: &str = "/proc/self/fd/3";

/// Bytes every child reads at start (the run's configuration): a sealed memory file, so that no one,
/// the launcher included, can change it once the run started, and no other run can touch it.
pub struct SharedBlob {
    fd: OwnedFd,
}

impl SharedBlob {
    /// Seals `bytes` in a new memory file; `name` is only a label (it shows in `/proc/<pid>/fd`).
    pub fn new(name: &str, bytes: &[u8]) -> std::io::Result<Self> {
        use nix::libc;
        let cname = std::ffi::CString::new(name).map_err(std::io::Error::other)?;
        // SAFETY: plain syscalls on a descriptor this function owns.
        unsafe {
            let raw = libc::memfd_create(cname.as_ptr(), libc::MFD_CLOEXEC | libc::MFD_ALLOW_SEALING);
            if raw < 0 {
                return Err(std::io::Error::last_os_error());
            }
            let fd = OwnedFd::from_raw_fd(raw);
            let mut file = std::fs::File::from(fd.try_clone()?);
            file.write_all(bytes)?;
            let seals = libc::F_SEAL_WRITE | libc::F_SEAL_GROW | libc::F_SEAL_SHRINK | libc::F_SEAL_SEAL;
            if libc::fcntl(raw, libc::F_ADD_SEALS, seals) < 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Self { fd })
        }
    }
}

/// What a launch needs besides the children: the iceoryx2 domain they share and the blob they read.
pub struct LaunchOptions<'a> {
    /// What a child's crash does to the rest of the run.
    pub policy: CrashPolicy,
    /// How long children have to end after they are asked to, before they are killed.
    pub grace: Duration,
    /// The iceoryx2 domain the children open, passed in their environment.
    pub domain: &'a Domain,
    /// What every child finds at `BLOB_FD`, if anything.
    pub blob: Option<&'a SharedBlob>,
    /// Where each child's lines are also kept, as `<name>.log` (appended to across restarts).
    pub log_dir: Option<&'a std::path::Path>,
    /// Only the children's stderr (warnings and errors) reaches the terminal; their log files
    /// still get every line.
    pub quiet: bool,
}

/// A child's log file, written by the threads that read its stdout and stderr.
type LogFile = std::sync::Arc<std::sync::Mutex<std::fs::File>>;

fn open_log(dir: &std::path::Path, name: &str) -> std::io::Result<LogFile> {
    std::fs::create_dir_all(dir)?;
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(format!("{name}.log")))?;
    Ok(std::sync::Arc::new(std::sync::Mutex::new(file)))
}

/// One process of a run: what to start and what to call it.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    /// Prefix of its log lines, and its name in the report.
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments, without the program name.
    pub args: Vec<std::ffi::OsString>,
    /// When this child ends, the run ends (the simulator).
    pub primary: bool,
    /// It serves the others and ends only when stopped (a robot's driver): the run does not wait
    /// for it to end, and stops it last.
    pub helper: bool,
    /// Under `CrashPolicy::Restart`, whether it is started again (a process that keeps a
    /// checkpoint); one that is not runs under `KeepRunning`.
    pub restartable: bool,
    /// The emulated host it runs in; None: this host, as the launcher.
    pub host: Option<crate::host::EmulatedHost>,
}

/// What the launcher does when a child ends abnormally (the primary's end always ends the run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CrashPolicy {
    /// Stop every other child and end the run.
    StopAll,
    /// Let the others run on.
    KeepRunning,
    /// Start a child that crashed again (not the primary), at most `max` times, waiting
    /// `backoff · 2^(n−1)` (at most `MAX_BACKOFF`) before its n-th restart; then as `KeepRunning`.
    /// Before it starts, what its dead iceoryx2 node left is removed, so that its ports can be
    /// made anew.
    Restart {
        /// Restarts allowed per child.
        max: u32,
        /// The wait before the first restart.
        backoff: Duration,
    },
}

/// The longest wait before a restart, however many came before.
pub const MAX_BACKOFF: Duration = Duration::from_secs(30);

/// The wait before restart number `n` (1 for the first) under a base back-off of `backoff`.
pub fn restart_backoff(backoff: Duration, n: u32) -> Duration {
    backoff
        .saturating_mul(1u32 << n.saturating_sub(1).min(20))
        .min(MAX_BACKOFF)
}

/// The environment variable that tells a child it was restarted, and how many times.
pub const RESTART_ENV: &str = "ASN_RESTART";

/// How many times this process was restarted by the launcher (0: its first start).
pub fn restart_count() -> u32 {
    std::env::var(RESTART_ENV)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// How a child process ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChildEnd {
    /// It exited with this code (-1 when its status was not known).
    Exited(i32),
    /// A signal ended it; holds the signal number.
    Signalled(i32),
}

/// How a run's children ended.
#[derive(Debug, Clone)]
pub struct LaunchReport {
    /// Each child's name and end, in the order they were started.
    pub ends: Vec<(String, ChildEnd)>,
    /// Children that ended other than with exit code 0 while the run went on, in the order seen.
    pub crashed: Vec<String>,
    /// The last `error: …` line of each crashed child, in the order they crashed: why it failed.
    pub errors: Vec<(String, String)>,
    /// A stop (Ctrl-C, SIGTERM) ended the run.
    pub interrupted: bool,
    /// Dead iceoryx2 nodes whose leftovers were removed after the run.
    pub stale_nodes_removed: usize,
    /// Each child's name and how many times it was restarted, in the order they were started.
    pub restarts: Vec<(String, u32)>,
    /// CPU seconds (user and system) of the launcher and every child it reaped, their own
    /// children included: what the run cost the machine.
    pub cpu_s: f64,
}

/// The CPU seconds counted before this process's own work began: an exec keeps the counts of the
/// image before it (`cargo run` execs asn after reaping its compilers).
static CPU_AT_START: std::sync::OnceLock<f64> = std::sync::OnceLock::new();

/// Marks where this process's CPU count starts; call it first thing in `main`. Without it the
/// count starts at the first `run`.
pub fn mark_process_start() {
    CPU_AT_START.get_or_init(cpu_seconds);
}

/// User and system CPU seconds of this process and of every child it has reaped, since the start
/// (`mark_process_start`).
fn cpu_since_start() -> f64 {
    cpu_seconds() - CPU_AT_START.get().copied().unwrap_or(0.0)
}

/// User and system CPU seconds of this process and of every child it has reaped, as the kernel
/// counts them (across an exec too).
pub fn cpu_seconds() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    let secs = |who| {
        getrusage(who).map_or(0.0, |u| {
            let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
            t(u.user_time()) + t(u.system_time())
        })
    };
    secs(UsageWho::RUSAGE_SELF) + secs(UsageWho::RUSAGE_CHILDREN)
}

impl LaunchReport {
    /// 0: all fine; 130 or 143: stopped by Ctrl-C or SIGTERM; 3: a child crashed.
    pub fn exit_code(&self) -> i32 {
        if self.interrupted {
            stop_exit_code().unwrap_or(130)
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
    helper: bool,
    restartable: bool,
    end: Option<ChildEnd>,
    pipes: Vec<JoinHandle<()>>,
    last_error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    restarts: u32,
    /// When it is to be started again, and how it ended (it crashed, and the policy restarts it).
    /// Its process is reaped then: nothing may be sent to its pid.
    restart_at: Option<(Instant, ChildEnd)>,
}

fn forward(
    name: String,
    reader: impl std::io::Read + Send + 'static,
    to_stderr: bool,
    last_error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    log: Option<LogFile>,
    quiet: bool,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new().name(format!("log-{name}")).spawn(move || {
        for line in BufReader::new(reader).lines().map_while(Result::ok) {
            if let Some(Ok(mut f)) = log.as_ref().map(|l| l.lock()) {
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0.0, |d| d.as_secs_f64());
                // A full disk loses log lines, never the run.
                let _ = writeln!(f, "[{t:.6}] {line}");
            }
            if let Some(e) = line.strip_prefix("error: ")
                && let Ok(mut last) = last_error.lock()
            {
                *last = Some(e.to_string());
            }
            // A closed terminal or pipe (`asn run | head`) must not end the run: lines are dropped.
            if quiet && !to_stderr {
                continue;
            }
            if to_stderr {
                let _ = writeln!(std::io::stderr().lock(), "[{name}] {line}");
            } else {
                let _ = writeln!(std::io::stdout().lock(), "[{name}] {line}");
            }
        }
    })
}

fn spawn(spec: &ChildSpec, opts: &LaunchOptions, restarts: u32) -> std::io::Result<Running> {
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .envs(opts.domain.env());
    if restarts > 0 {
        cmd.env(RESTART_ENV, restarts.to_string());
    }
    // Own process group: Ctrl-C reaches the launcher, which stops the children in order. If the
    // launcher itself dies, the kernel sends each child SIGTERM.
    cmd.process_group(0);
    let blob = opts.blob.map(|b| b.fd.as_raw_fd());
    let host = match &spec.host {
        Some(h) => Some(crate::host::HostEntry::new(h).map_err(std::io::Error::other)?),
        None => None,
    };
    // SAFETY: only async-signal-safe calls (prctl, unshare, mount, dup2, fcntl) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)?;
            if let Some(h) = &host {
                h.enter()?;
            }
            if let Some(fd) = blob {
                use nix::libc;
                // dup2 clears close-on-exec on the copy; the blob already at BLOB_FD keeps it.
                let rc = if fd == BLOB_FD {
                    libc::fcntl(fd, libc::F_SETFD, 0)
                } else {
                    libc::dup2(fd, BLOB_FD)
                };
                if rc < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    let mut pipes = Vec::new();
    let mut forward_or_kill = |pipe: std::io::Result<JoinHandle<()>>, child: &mut Child| match pipe {
        Ok(p) => {
            pipes.push(p);
            Ok(())
        }
        Err(e) => {
            let _ = child.kill();
            let _ = child.wait();
            Err(std::io::Error::new(
                e.kind(),
                format!("cannot start a thread for its output: {e}"),
            ))
        }
    };
    let last_error = std::sync::Arc::new(std::sync::Mutex::new(None));
    let log = match opts.log_dir {
        Some(dir) => match open_log(dir, &spec.name) {
            Ok(f) => Some(f),
            Err(e) => {
                tracing::warn!("{}: no log file in {}: {e}", spec.name, dir.display());
                None
            }
        },
        None => None,
    };
    if let Some(out) = child.stdout.take() {
        let pipe = forward(
            spec.name.clone(),
            out,
            false,
            last_error.clone(),
            log.clone(),
            opts.quiet,
        );
        forward_or_kill(pipe, &mut child)?;
    }
    if let Some(err) = child.stderr.take() {
        let pipe = forward(spec.name.clone(), err, true, last_error.clone(), log, opts.quiet);
        forward_or_kill(pipe, &mut child)?;
    }
    Ok(Running {
        name: spec.name.clone(),
        child,
        primary: spec.primary,
        helper: spec.helper,
        restartable: spec.restartable && !spec.primary,
        end: None,
        pipes,
        last_error,
        restarts,
        restart_at: None,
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
pub fn run(specs: &[ChildSpec], opts: &LaunchOptions, mut on_poll: impl FnMut()) -> std::io::Result<LaunchReport> {
    mark_process_start();
    let (policy, grace) = (opts.policy, opts.grace);
    crate::signals::install_suspend_handler();
    let mut running: Vec<Running> = Vec::new();
    for spec in specs {
        let started = if stop_requested() {
            Err(std::io::Error::new(std::io::ErrorKind::Interrupted, "interrupted"))
        } else {
            spawn(spec, opts, 0)
        };
        match started {
            Ok(r) => running.push(r),
            Err(e) => {
                stop_all(&mut running, grace);
                crate::transport::remove_stale_resources(opts.domain);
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
        for r in running.iter_mut().filter(|r| r.end.is_none() && r.restart_at.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                let end = end_of(status);
                if end != ChildEnd::Exited(0) {
                    tracing::warn!("{} ended abnormally: {end:?}", r.name);
                    match policy {
                        CrashPolicy::Restart { max, backoff } if r.restartable && r.restarts < max => {
                            let wait = restart_backoff(backoff, r.restarts + 1);
                            tracing::info!("{} restarts in {:.1} s", r.name, wait.as_secs_f64());
                            r.restart_at = Some((Instant::now() + wait, end));
                            continue;
                        }
                        _ => {}
                    }
                    crashed.push(r.name.clone());
                    must_stop |= policy == CrashPolicy::StopAll || r.primary;
                }
                primary_ended |= r.primary;
                r.end = Some(end);
            }
        }
        restart_due(&mut running, specs, opts, &mut crashed);
        if stop_requested() {
            interrupted = true;
            break;
        }
        if primary_ended || must_stop || running.iter().all(|r| r.end.is_some() || r.helper) {
            break;
        }
        if crate::signals::take_suspend_request() {
            suspend_with(&running);
        }
        on_poll();
        std::thread::sleep(Duration::from_millis(50));
    }
    // A child still waiting for its restart when the run ends has crashed for good.
    for r in running.iter_mut() {
        if let Some((_, end)) = r.restart_at.take() {
            crashed.push(r.name.clone());
            r.end = Some(end);
        }
    }
    if !interrupted && crashed.is_empty() {
        // A normal end: the others finish their last cycle and write their reports on their own.
        linger(&mut running, grace, &mut crashed);
    }
    stop_all(&mut running, grace);
    let stale_nodes_removed = crate::transport::remove_stale_resources(opts.domain);
    let restarts = running.iter().map(|r| (r.name.clone(), r.restarts)).collect();
    let ends = running
        .iter()
        .map(|r| (r.name.clone(), r.end.clone().unwrap_or(ChildEnd::Exited(-1))))
        .collect();
    let errors = crashed
        .iter()
        .filter_map(|name| {
            let r = running.iter().find(|r| &r.name == name)?;
            let e = r.last_error.lock().ok()?.clone()?;
            Some((name.clone(), e))
        })
        .collect();
    Ok(LaunchReport {
        ends,
        crashed,
        errors,
        interrupted,
        stale_nodes_removed,
        restarts,
        cpu_s: cpu_since_start(),
    })
}

/// Starts again the children whose restart is due, once what their dead iceoryx2 nodes left is
/// removed (a service admits one publisher of a grid: the dead one's port would hold its place).
/// One that cannot be started has crashed for good.
fn restart_due(running: &mut [Running], specs: &[ChildSpec], opts: &LaunchOptions, crashed: &mut Vec<String>) {
    let now = Instant::now();
    let due: Vec<usize> = (0..running.len())
        .filter(|&i| running[i].restart_at.as_ref().is_some_and(|(t, _)| *t <= now))
        .collect();
    if due.is_empty() {
        return;
    }
    crate::transport::remove_stale_resources(opts.domain);
    for i in due {
        let old = &mut running[i];
        for p in old.pipes.drain(..) {
            let _ = p.join();
        }
        let n = old.restarts + 1;
        match specs.iter().find(|s| s.name == old.name).map(|s| spawn(s, opts, n)) {
            Some(Ok(new)) => {
                tracing::info!("{} restarted ({n} of the restarts allowed)", new.name);
                running[i] = new;
            }
            found => {
                if let Some(Err(e)) = found {
                    tracing::error!("{} could not be restarted: {e}", old.name);
                }
                old.end = old.restart_at.take().map(|(_, end)| end);
                crashed.push(old.name.clone());
            }
        }
    }
}

/// Ctrl-Z: stops every child's process group, then the launcher; on `fg` continues them all.
fn suspend_with(running: &[Running]) {
    let groups = |s: Signal| {
        for r in running.iter().filter(|r| r.end.is_none() && r.restart_at.is_none()) {
            let _ = nix::sys::signal::killpg(Pid::from_raw(r.child.id() as i32), s);
        }
    };
    groups(Signal::SIGSTOP);
    crate::signals::suspend_self();
    groups(Signal::SIGCONT);
}

/// Waits up to `grace` for the children to exit by themselves.
/// One that fails meanwhile (it could not write its outputs) has crashed as surely as one that
/// failed during the run.
fn linger(running: &mut [Running], grace: Duration, crashed: &mut Vec<String>) {
    let t0 = Instant::now();
    while t0.elapsed() < grace && !stop_requested() {
        for r in running.iter_mut().filter(|r| r.end.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                let end = end_of(status);
                if end != ChildEnd::Exited(0) {
                    tracing::warn!("{} ended abnormally: {end:?}", r.name);
                    crashed.push(r.name.clone());
                }
                r.end = Some(end);
            }
        }
        if running.iter().all(|r| r.end.is_some() || r.helper) {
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
        // A child stopped by the user (SIGSTOP, a debugger) acts on the SIGTERM only once continued.
        signal(r, Signal::SIGCONT);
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
                tracing::warn!("{} did not stop within {:?}: killed", r.name, grace);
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

/// What a run will take from the machine, checked before anything starts.
#[derive(Debug, Clone, Copy, Default)]
pub struct Needs {
    /// Processes of the run, the launcher included.
    pub processes: u64,
    /// Threads of all the processes together (the launcher's included).
    pub threads: u64,
    /// File descriptors the launcher holds at once.
    pub launcher_fds: u64,
    /// File descriptors the busiest child holds (the simulator: shared memory of three ports per
    /// robot). Children inherit the launcher's limit.
    pub child_fds: u64,
    /// Memory of all the processes together, checked against MemAvailable.
    pub memory_bytes: u64,
    /// Shared memory of the run's topics, checked against the free space of /dev/shm.
    pub shm_bytes: u64,
}

/// A limit of the machine that a run would pass.
#[derive(Debug, thiserror::Error)]
#[error("needs about {need} {what}, {limit} is {have}; {hint}")]
pub struct ShortOf {
    /// What the run needs, as the message words it ("processes and threads", "of memory").
    pub what: &'static str,
    /// The limit it would pass (`RLIMIT_NPROC`, `MemAvailable`, …).
    pub limit: &'static str,
    /// How much the run needs: a count, or MB.
    pub need: String,
    /// What the limit allows, in the same form.
    pub have: String,
    /// How to raise the limit or shrink the run.
    pub hint: &'static str,
}

fn proc_number(path: &str) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

fn mem_available_bytes() -> Option<u64> {
    crate::metrics::proc_field_mb("/proc/meminfo", "MemAvailable:").map(|mb| (mb * 1024.0 * 1024.0) as u64)
}

/// Checks `needs` against the process, thread, file and memory limits and the free shared memory.
pub fn check_needs(needs: &Needs) -> Result<(), ShortOf> {
    use nix::sys::resource::{RLIM_INFINITY, Resource, getrlimit, setrlimit};
    let short = |what, limit, need: u64, have: u64, hint| ShortOf {
        what,
        limit,
        need: need.to_string(),
        have: have.to_string(),
        hint,
    };
    // RLIMIT_NPROC counts every thread of the user, root's excepted.
    let root = nix::unistd::geteuid().is_root();
    if let Ok((soft, _)) = getrlimit(Resource::RLIMIT_NPROC)
        && !root
        && soft != RLIM_INFINITY
        && soft < needs.threads
    {
        return Err(short(
            "processes and threads",
            "RLIMIT_NPROC",
            needs.threads,
            soft,
            "raise it with `ulimit -u`",
        ));
    }
    for (path, limit) in [
        ("/proc/sys/kernel/threads-max", "kernel.threads-max"),
        ("/proc/sys/kernel/pid_max", "kernel.pid_max"),
    ] {
        if let Some(max) = proc_number(path)
            && max < needs.threads
        {
            return Err(short(
                "processes and threads",
                limit,
                needs.threads,
                max,
                "raise it with sysctl",
            ));
        }
    }
    let fds = needs.launcher_fds.max(needs.child_fds);
    if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE)
        && soft != RLIM_INFINITY
        && soft < fds
    {
        // Raised for this process and so for every child: up to the hard limit, or past it where
        // the privilege allows (root).
        let raised = if hard == RLIM_INFINITY || hard >= fds {
            setrlimit(Resource::RLIMIT_NOFILE, fds, hard).is_ok()
        } else {
            setrlimit(Resource::RLIMIT_NOFILE, fds, fds).is_ok()
        };
        if !raised {
            // The hard limit is what stood in the way: the soft one was raised up to it if it could be.
            return Err(short(
                "file descriptors per process",
                "the hard RLIMIT_NOFILE",
                fds,
                hard,
                "raise it with `ulimit -Hn` (needs CAP_SYS_RESOURCE)",
            ));
        }
    }
    let mb = |b: u64| format!("{:.0} MB", b as f64 / 1e6);
    if let Some(avail) = mem_available_bytes()
        && avail < needs.memory_bytes
    {
        return Err(ShortOf {
            what: "of memory",
            limit: "MemAvailable",
            need: mb(needs.memory_bytes),
            have: mb(avail),
            hint: "run fewer or smaller processes",
        });
    }
    if let Ok(st) = nix::sys::statvfs::statvfs("/dev/shm") {
        let free = st.blocks_available() * st.fragment_size();
        if free < needs.shm_bytes {
            return Err(ShortOf {
                what: "of shared memory",
                limit: "the free space of /dev/shm",
                need: mb(needs.shm_bytes),
                have: mb(free),
                hint: "free /dev/shm or make it larger",
            });
        }
    }
    Ok(())
}
