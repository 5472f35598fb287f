//! `asn bench transport`: a 160 x 140 f32 grid from one process to another over (a) asn's transport,
//! (b) raw iceoryx2 with the same payload and settings, (c) a TCP loopback socket. For each: one-way
//! latency with the receiver polling and with it asleep (event / blocking read), and CPU per grid.
//! Also the wake-up lateness of idle 1 Hz and 100 Hz loops.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use asn_runtime::LatencyHistogram;
use asn_runtime::clock::{CycleClock, WallClock, monotonic_ns};
use asn_runtime::transport::Transport;
use asn_runtime::{Event, Limits, Topic};
use asn_world::msg::GridHeader;
use clap::{Args, Subcommand};
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

use crate::Failure;

const CELLS: usize = 160 * 140;
const LIMITS: Limits = Limits {
    max_publishers: 1,
    max_subscribers: 1,
    max_nodes: 2,
    buffer: 4,
    max_held: 2,
    max_loaned: 2,
};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Transport latency and CPU: asn vs raw iceoryx2 vs asn over Zenoh vs TCP loopback.
    Transport(TransportArgs),
    /// The README's performance table in one run: transport, lockstep speed, scaling, highest rate.
    All(crate::bench_all::AllArgs),
    /// Deadlines next to a CPU hog on every core: SCHED_OTHER and SCHED_FIFO, quiet and loaded.
    Load(crate::bench_load::LoadArgs),
}

#[derive(Args)]
pub struct TransportArgs {
    /// Also write the figures as JSON to this file (they always go to stdout).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Grids per measurement (1 to 1,000,000).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub messages: u64,
    /// Seconds of the idle-loop wake-up measurement, each loop run side by side (0 to 3600).
    #[arg(long, default_value_t = 60.0, value_parser = seconds)]
    pub lateness_s: f64,
    /// Measure only this transport.
    #[arg(long, value_parser = KINDS)]
    pub only: Option<String>,
}

/// The transports measured, in the report's order.
const KINDS: [&str; 4] = ["asn", "iceoryx2", "zenoh", "tcp"];

/// A number of seconds in [0, 3600].
fn seconds(v: &str) -> Result<f64, String> {
    let s: f64 = v.parse().map_err(|_| format!("`{v}` is not a number"))?;
    if (0.0..=3600.0).contains(&s) {
        Ok(s)
    } else {
        Err(format!("must be in [0, 3600] seconds, got {v}"))
    }
}

/// The receiving side, run as `asn bench-peer KIND MODE ARG`.
#[derive(Args)]
pub struct PeerArgs {
    /// The transport measured: asn, iceoryx2, tcp or zenoh.
    pub kind: String,
    /// polled or woken.
    pub mode: String,
    /// Where to meet the sender: a service name or an address.
    pub arg: String,
    /// Grids to receive.
    pub messages: usize,
}

fn cpu_ns() -> u64 {
    (asn_runtime::clock::process_cpu_s() * 1e9) as u64
}

/// One-way latency of one transport in one mode, in µs.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Latency {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Latency {
    fn of(h: &LatencyHistogram) -> Self {
        let s = h.summary();
        Self {
            p50_us: s.p50_us,
            p99_us: s.p99_us,
            p999_us: s.p999_us,
            max_us: s.max_us,
        }
    }
}

/// One transport's row: the receiver polling and asleep, and CPU per grid where it sleeps.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransportRow {
    pub polled: Latency,
    pub woken: Latency,
    pub cpu_us_per_grid: f64,
}

/// Wake-up lateness of an idle loop at one rate.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lateness {
    pub hz: f64,
    pub seconds: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// `asn bench transport`'s JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransportReport {
    pub payload_bytes: usize,
    /// Absent when `--only` left it out.
    pub asn: Option<TransportRow>,
    pub iceoryx2: Option<TransportRow>,
    /// asn's typed topics over Zenoh (TCP on loopback), as the links between robots' hosts.
    pub zenoh: Option<TransportRow>,
    pub tcp: Option<TransportRow>,
    pub wakeup_lateness: WakeupLateness,
}

/// Idle loops at 1 Hz and 100 Hz, side by side.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WakeupLateness {
    #[serde(rename = "1hz")]
    pub hz1: Lateness,
    #[serde(rename = "100hz")]
    pub hz100: Lateness,
}

/// What the receiving process reports.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PeerResult {
    latency: Latency,
    cpu_ns: u64,
    received: u64,
}

pub fn run(cmd: BenchCommand) -> Result<u8, Failure> {
    let a = match cmd {
        BenchCommand::Transport(a) => a,
        BenchCommand::All(a) => return crate::bench_all::run(a),
        BenchCommand::Load(a) => return crate::bench_load::run(a),
    };
    if let Some(out) = &a.out
        && (out.is_dir() || out.parent().is_some_and(|p| !p.as_os_str().is_empty() && !p.is_dir()))
    {
        return Err(crate::UserError(format!("--out {}: not a file in an existing folder", out.display())).into());
    }
    let exe = std::env::current_exe()?;
    let messages = a.messages as usize;
    let mut rows = [None, None, None, None];
    for (k, kind) in KINDS.into_iter().enumerate() {
        if a.only.as_deref().is_some_and(|o| o != kind) {
            continue;
        }
        let (polled, _) = measure(&exe, kind, "polled", messages)?;
        // A polling receiver spins between grids, so CPU per grid is taken where it sleeps.
        let (woken, cpu_us_per_grid) = measure(&exe, kind, "woken", messages)?;
        asn_runtime::errln!(
            "{kind:>8}: polled p99 {:.1} µs, woken p99 {:.1} µs, cpu {cpu_us_per_grid:.1} µs/grid",
            polled.p99_us,
            woken.p99_us
        );
        rows[k] = Some(TransportRow {
            polled,
            woken,
            cpu_us_per_grid,
        });
    }
    let [asn, iceoryx2, zenoh, tcp] = rows;
    let report = TransportReport {
        payload_bytes: CELLS * 4,
        asn,
        iceoryx2,
        zenoh,
        tcp,
        wakeup_lateness: lateness(a.lateness_s),
    };
    let text = serde_json::to_string_pretty(&report)?;
    asn_runtime::outln!("{text}");
    if let Some(out) = a.out {
        asn_runtime::output::write_atomic(&out, text.as_bytes())?;
    }
    Ok(0)
}

/// Starts the receiver process, sends the grids, returns the receiver's latency summary and the CPU
/// time per grid of both processes together.
fn measure(exe: &std::path::Path, kind: &str, mode: &str, messages: usize) -> Result<(Latency, f64), Failure> {
    let grid: Vec<f32> = (0..CELLS).map(|i| (i % 97) as f32 * 0.01).collect();
    let prefix = format!("asn-bench/{}-{kind}-{mode}", std::process::id());
    let listener = if kind == "tcp" || kind == "zenoh" {
        Some(TcpListener::bind("127.0.0.1:0")?)
    } else {
        None
    };
    let arg = match (&listener, kind) {
        (Some(l), "zenoh") => format!("{prefix}|tcp/{}", l.local_addr()?),
        (Some(l), _) => l.local_addr()?.to_string(),
        (None, _) => prefix.clone(),
    };
    // Zenoh listens on the port itself.
    let listener = match kind {
        "zenoh" => {
            drop(listener);
            None
        }
        _ => listener,
    };
    let child = Command::new(exe)
        .args(["bench-peer", kind, mode, &arg, &messages.to_string()])
        .stdout(Stdio::piped())
        .spawn()?;
    let cpu0 = cpu_ns();
    match kind {
        "tcp" => {
            let (mut s, _) = listener.as_ref().ok_or_else(|| crate::fail("no listener"))?.accept()?;
            s.set_nodelay(true)?;
            let mut buf = vec![0u8; 8 + CELLS * 4];
            for _ in 0..messages {
                std::thread::sleep(Duration::from_micros(500));
                buf[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
                for (chunk, v) in buf[8..].chunks_exact_mut(4).zip(&grid) {
                    chunk.copy_from_slice(&v.to_le_bytes());
                }
                s.write_all(&buf)?;
            }
        }
        "asn" | "zenoh" => {
            let t = bench_transport(kind, &arg, "sender")?;
            let p = t.writer(&grid_topic())?;
            let n = t.notifier(&grid_event())?;
            wait_for_peer(|| {
                p.update_connections() && p.matched() && n.matched() && n.notify().map(|c| c > 0).unwrap_or(false)
            });
            for _ in 0..messages {
                std::thread::sleep(Duration::from_micros(500));
                p.publish_stamped(&grid, || GridHeader {
                    stamp_ns: monotonic_ns(),
                    ..Default::default()
                })?;
                n.notify()?;
            }
        }
        _ => {
            let node = NodeBuilder::new()
                .config(&raw_config()?)
                .name(&NodeName::new(&format!("{prefix}/sender")).map_err(|e| crate::fail(format!("{e:?}")))?)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(|e| crate::fail(format!("{e:?}")))?;
            let (svc, ev) = raw_services(&node, &prefix)?;
            let p = svc
                .publisher_builder()
                .initial_max_slice_len(CELLS)
                .create()
                .map_err(|e| crate::fail(format!("{e:?}")))?;
            let n = ev
                .notifier_builder()
                .create()
                .map_err(|e| crate::fail(format!("{e:?}")))?;
            wait_for_peer(|| p.update_connections().is_ok() && n.notify().map(|c| c > 0).unwrap_or(false));
            send_grids(&p, &n, &grid, messages)?;
        }
    }
    let sender_cpu = cpu_ns() - cpu0;
    let out = child.wait_with_output()?;
    let v: PeerResult = serde_json::from_slice(&out.stdout).map_err(|e| crate::fail(format!("bench peer: {e}")))?;
    // The peer's CPU excludes its start-up and its wait for the first grid.
    let cpu = (sender_cpu as f64 + v.cpu_ns as f64) / messages as f64 / 1000.0;
    Ok((v.latency, cpu))
}

use iceoryx2::port::update_connections::UpdateConnections;

/// asn's transport for the bench: on iceoryx2 (`asn`), or over Zenoh with `arg` as
/// `<prefix>|<endpoint>` (the sender listens, the receiver connects).
fn bench_transport(kind: &str, arg: &str, who: &str) -> Result<Transport, Failure> {
    let domain = asn_runtime::Domain::current()?;
    if kind != "zenoh" {
        return Ok(Transport::new(&domain, arg, who)?);
    }
    let (prefix, endpoint) = arg
        .split_once('|')
        .ok_or_else(|| crate::fail("bench peer: no endpoint"))?;
    let (listen, connect) = if who == "sender" {
        (vec![endpoint.to_string()], Vec::new())
    } else {
        (Vec::new(), vec![endpoint.to_string()])
    };
    let remote = asn_runtime::transport::RemoteConfig {
        listen,
        connect,
        multicast_scouting: false,
        placement: asn_runtime::transport::Placement::all_remote(),
    };
    Ok(Transport::with_remote(&domain, prefix, who, &remote)?)
}

/// The measured grid's topic and its wake-up event, as both sides open them.
fn grid_topic() -> Topic<f32, GridHeader> {
    Topic::new("grid", CELLS, LIMITS)
}

fn grid_event() -> Event {
    Event::new("grid", LIMITS)
}

/// Sends `messages` grids at 2 kHz, stamped at publication, each followed by a wake-up event.
fn send_grids(
    p: &iceoryx2::port::publisher::Publisher<ipc::Service, [f32], GridHeader>,
    n: &iceoryx2::port::notifier::Notifier<ipc::Service>,
    grid: &[f32],
    messages: usize,
) -> Result<(), Failure> {
    for _ in 0..messages {
        std::thread::sleep(Duration::from_micros(500));
        let s = p.loan_slice_uninit(CELLS).map_err(|e| crate::fail(format!("{e:?}")))?;
        let mut s = s.write_from_slice(grid);
        s.user_header_mut().stamp_ns = monotonic_ns();
        s.send().map_err(|e| crate::fail(format!("{e:?}")))?;
        n.notify().map_err(|e| crate::fail(format!("{e:?}")))?;
    }
    Ok(())
}

fn wait_for_peer(mut connected: impl FnMut() -> bool) {
    for _ in 0..5000 {
        if connected() {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

type RawServices = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], GridHeader>,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
);

/// iceoryx2's default settings in asn's domain: the same root and prefix as asn's own nodes.
fn raw_config() -> Result<Config, Failure> {
    Ok(asn_runtime::Domain::current()?.iceoryx2_config(Config::default())?)
}

fn raw_services(node: &Node<ipc::Service>, prefix: &str) -> Result<RawServices, Failure> {
    let name: ServiceName = format!("{prefix}/grid")
        .as_str()
        .try_into()
        .map_err(|e| crate::fail(format!("{e:?}")))?;
    let svc = node
        .service_builder(&name)
        .publish_subscribe::<[f32]>()
        .user_header::<GridHeader>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .open_or_create()
        .map_err(|e| crate::fail(format!("{e:?}")))?;
    let ev = node
        .service_builder(&name)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .open_or_create()
        .map_err(|e| crate::fail(format!("{e:?}")))?;
    Ok((svc, ev))
}

pub fn peer(a: PeerArgs) -> Result<u8, Failure> {
    asn_runtime::transport::init_logging();
    let mut h = LatencyHistogram::new();
    let polled = a.mode == "polled";
    let mut cpu_start = None;
    let mut record = |stamp: u64, h: &mut LatencyHistogram| {
        h.record_ns(monotonic_ns().saturating_sub(stamp));
        cpu_start.get_or_insert_with(cpu_ns);
    };
    match a.kind.as_str() {
        "tcp" => {
            let mut s = TcpStream::connect(&a.arg)?;
            s.set_nodelay(true)?;
            s.set_nonblocking(polled)?;
            let mut buf = vec![0u8; 8 + CELLS * 4];
            for _ in 0..a.messages {
                let mut got = 0;
                while got < buf.len() {
                    match s.read(&mut buf[got..]) {
                        Ok(0) => return Err(crate::fail("sender closed")),
                        Ok(n) => got += n,
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::hint::spin_loop(),
                        Err(e) => return Err(e.into()),
                    }
                }
                let stamp = u64::from_le_bytes(buf[..8].try_into().unwrap_or([0; 8]));
                record(stamp, &mut h);
            }
        }
        kind => {
            // Keep whichever node owns the ports alive for the whole measurement.
            if kind == "asn" || kind == "zenoh" {
                let t = bench_transport(kind, &a.arg, "receiver")?;
                let sub = t.reader(&grid_topic())?;
                let listener = t.listener(&grid_event())?;
                let mut n = 0;
                let t0 = std::time::Instant::now();
                while n < a.messages && t0.elapsed() < Duration::from_secs(30) {
                    let _ = if polled {
                        listener.try_wait()
                    } else {
                        listener.wait(Duration::from_secs(5))
                    };
                    while let Some(s) = sub.receive()? {
                        record(s.header().stamp_ns, &mut h);
                        n += 1;
                    }
                    if polled {
                        std::hint::spin_loop();
                    }
                }
            } else {
                let node = NodeBuilder::new()
                    .config(&raw_config()?)
                    .name(&NodeName::new(&format!("{}/receiver", a.arg)).map_err(|e| crate::fail(format!("{e:?}")))?)
                    .signal_handling_mode(SignalHandlingMode::Disabled)
                    .create::<ipc::Service>()
                    .map_err(|e| crate::fail(format!("{e:?}")))?;
                let (svc, ev) = raw_services(&node, &a.arg)?;
                let sub = svc
                    .subscriber_builder()
                    .buffer_size(4)
                    .create()
                    .map_err(|e| crate::fail(format!("{e:?}")))?;
                let listener = ev
                    .listener_builder()
                    .create()
                    .map_err(|e| crate::fail(format!("{e:?}")))?;
                let mut n = 0;
                let t0 = std::time::Instant::now();
                while n < a.messages && t0.elapsed() < Duration::from_secs(30) {
                    if !polled {
                        let _ = listener.timed_wait(|_| {}, Duration::from_secs(5));
                    } else {
                        let _ = listener.try_wait(|_| {});
                    }
                    while let Some(s) = sub.receive().map_err(|e| crate::fail(format!("{e:?}")))? {
                        record(s.user_header().stamp_ns, &mut h);
                        n += 1;
                    }
                    if polled {
                        std::hint::spin_loop();
                    }
                }
            }
        }
    }
    let result = PeerResult {
        latency: Latency::of(&h),
        cpu_ns: cpu_ns() - cpu_start.unwrap_or(0),
        received: h.len(),
    };
    asn_runtime::outln!("{}", serde_json::to_string(&result)?);
    Ok(0)
}

/// Wake-up lateness of an idle loop at 1 Hz and one at 100 Hz, side by side, on absolute deadlines.
fn lateness(seconds: f64) -> WakeupLateness {
    let run = |hz: f64| {
        std::thread::spawn(move || {
            let period = Duration::from_secs_f64(1.0 / hz);
            let cycles = (seconds * hz).round() as u64;
            let mut clock = WallClock::new(
                monotonic_ns() + 10_000_000,
                period,
                Some(cycles),
                asn_runtime::Stop::detached(),
            );
            let mut h = LatencyHistogram::new();
            while let Ok(Some(w)) = clock.next_cycle() {
                h.record(w.lateness);
            }
            let s = h.summary();
            Lateness {
                hz,
                seconds,
                p50_us: s.p50_us,
                p99_us: s.p99_us,
                max_us: s.max_us,
            }
        })
    };
    let (a, b) = (run(1.0), run(100.0));
    let lost = |hz| Lateness {
        hz,
        seconds,
        p50_us: f64::NAN,
        p99_us: f64::NAN,
        max_us: f64::NAN,
    };
    WakeupLateness {
        hz1: a.join().unwrap_or(lost(1.0)),
        hz100: b.join().unwrap_or(lost(100.0)),
    }
}
