//! `asn bench transport`: an f32 grid from one process to another over (a) asn's transport, (b) raw
//! iceoryx2 with the same payload and settings, (c) asn's transport over Zenoh, (d) the zenoh crate
//! alone with the same settings (`zenoh_raw.rs`), (e) a TCP loopback socket; between two network
//! namespaces, asn over Zenoh on TCP, TLS and UDP (`netns.rs`). For each: one-way latency with the receiver polling and with it asleep (event / blocking
//! read), transport only and end to end, and CPU per grid; with `--payload`, the same across sizes
//! (`sweep.rs`). Also the wake-up lateness of idle 1 Hz and 100 Hz loops.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use asn_runtime::LatencyHistogram;
use asn_runtime::clock::{CycleClock, WallClock, monotonic_ns};
use asn_runtime::transport::Transport;
use asn_runtime::{Event, Limits, Topic};
use clap::Args;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

use asn_report::transport::{Latency, Lateness, TransportRow, WakeupLateness};

use crate::Failure;

/// The grid of the fixed-size measurement: the office's 160 x 140 cells.
pub const CELLS: usize = 160 * 140;
const LIMITS: Limits = Limits {
    max_publishers: 1,
    max_subscribers: 1,
    max_nodes: 2,
    buffer: 4,
    max_held: 2,
    max_loaned: 2,
};

/// What a measured message carries ahead of its cells: when the sender began writing them and when
/// it handed the written sample over.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::bench::Stamps")]
pub struct Stamps {
    written_ns: u64,
    published_ns: u64,
}

impl Stamps {
    pub fn new(written_ns: u64, published_ns: u64) -> Self {
        Self {
            written_ns,
            published_ns,
        }
    }
}

/// The cells' values, so the receiver can check what it read.
pub fn cell(i: usize) -> f32 {
    (i % 97) as f32 * 0.01
}

/// Reads every cell once, in eight lanes so that it runs at memory speed, not at one add a cycle.
pub fn read_all(cells: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let mut chunks = cells.chunks_exact(8);
    for c in &mut chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
}

#[derive(Args)]
pub struct TransportArgs {
    /// Also write the figures as JSON to this file (they always go to stdout); with `--payload`, the
    /// sweep's log-log picture goes next to it (`<name>-payload.png`).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Grids per measurement (1 to 1,000,000); the sweep sends fewer of its large payloads.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub messages: u64,
    /// Seconds of the idle-loop wake-up measurement, each loop run side by side (0 to 3600).
    #[arg(long, default_value_t = 60.0, value_parser = super::common::seconds)]
    pub lateness_s: f64,
    /// Measure only this transport (the zenoh_netns_* rows need root, iproute2 and nftables).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(
        KINDS.into_iter().chain(super::netns::KINDS.map(|(kind, _)| kind))
    ))]
    pub only: Option<String>,
    /// Also sweep these payload sizes, comma-separated bytes with k or m for KiB or MiB
    /// (e.g. 1k,64k,1m,4m); each a multiple of 4 bytes, from 4 B to 64 MiB.
    #[arg(long, value_delimiter = ',', value_parser = super::common::payload_size)]
    pub payload: Vec<usize>,
}

/// The transports measured, in the report's order.
pub const KINDS: [&str; 5] = ["asn", "iceoryx2", "zenoh", "zenoh_raw", "tcp"];

/// The receiving side, run as `asn bench-peer KIND MODE ARG MESSAGES CELLS`.
#[derive(Args)]
pub struct PeerArgs {
    /// The transport measured: asn, iceoryx2, tcp, zenoh, zenoh_raw (or zenoh-send, a sender).
    pub kind: String,
    /// polled or woken.
    pub mode: String,
    /// Where to meet the sender: a service name or an address.
    pub arg: String,
    /// Grids to receive.
    pub messages: usize,
    /// Cells (f32) of each grid.
    pub cells: usize,
}

fn cpu_ns() -> u64 {
    (asn_runtime::clock::process_cpu_s() * 1e9) as u64
}

/// What the receiving process reports.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeerResult {
    pub transport: Latency,
    pub end_to_end: Latency,
    pub cpu_ns: u64,
    pub received: u64,
    /// Grids whose cells were not what the sender wrote.
    pub corrupt: u64,
}

/// Every transport of `kinds` with grids of `cells`: its row, in `KINDS`' order.
pub fn rows(
    exe: &std::path::Path,
    kinds: &[&str],
    cells: usize,
    messages: usize,
) -> Result<[Option<TransportRow>; 5], Failure> {
    let mut rows = [None, None, None, None, None];
    for (k, kind) in KINDS.into_iter().enumerate() {
        if !kinds.contains(&kind) {
            continue;
        }
        let polled = measure(exe, kind, "polled", cells, messages)?;
        // A polling receiver spins between grids, so CPU per grid is taken where it sleeps.
        let woken = measure(exe, kind, "woken", cells, messages)?;
        asn_runtime::errln!(
            "{kind:>8}, {:>8} B: polled p50 {:.1} µs (end to end {:.1}), woken p50 {:.1} µs, cpu {:.1} µs/grid",
            cells * 4,
            polled.transport.p50_us,
            polled.end_to_end.p50_us,
            woken.transport.p50_us,
            woken.cpu_us
        );
        rows[k] = Some(TransportRow {
            polled: polled.transport,
            woken: woken.transport,
            cpu_us_per_grid: woken.cpu_us,
            polled_end_to_end: polled.end_to_end,
            woken_end_to_end: woken.end_to_end,
        });
    }
    Ok(rows)
}

/// One transport in one mode: both latencies, and the CPU time per grid of both processes.
struct Measured {
    transport: Latency,
    end_to_end: Latency,
    cpu_us: f64,
}

/// Starts the receiver process and sends it the grids.
fn measure(exe: &std::path::Path, kind: &str, mode: &str, cells: usize, messages: usize) -> Result<Measured, Failure> {
    let grid: Vec<f32> = (0..cells).map(cell).collect();
    let prefix = format!("asn-bench/{}-{kind}-{mode}-{cells}", std::process::id());
    let listener = if kind == "tcp" || kind == "zenoh" || kind == "zenoh_raw" {
        Some(TcpListener::bind("127.0.0.1:0")?)
    } else {
        None
    };
    let arg = match (&listener, kind) {
        (Some(l), "zenoh") => format!("{prefix}|tcp/{}", l.local_addr()?),
        (Some(l), "zenoh_raw") => format!("tcp/{}", l.local_addr()?),
        (Some(l), _) => l.local_addr()?.to_string(),
        (None, _) => prefix.clone(),
    };
    // Zenoh listens on the port itself.
    let listener = match kind {
        "zenoh" | "zenoh_raw" => {
            drop(listener);
            None
        }
        _ => listener,
    };
    let child = Command::new(exe)
        .args([
            "bench-peer",
            kind,
            mode,
            &arg,
            &messages.to_string(),
            &cells.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()?;
    let cpu0 = cpu_ns();
    match kind {
        "tcp" => {
            let (mut s, _) = listener.as_ref().ok_or_else(|| crate::fail("no listener"))?.accept()?;
            s.set_nodelay(true)?;
            // Four f32 words of stamps, then the cells: the same copy into a buffer as into a sample.
            let mut buf = vec![0f32; 4 + cells];
            for _ in 0..messages {
                std::thread::sleep(Duration::from_micros(500));
                let written_ns = monotonic_ns();
                buf[4..].copy_from_slice(&grid);
                let stamps = Stamps {
                    written_ns,
                    published_ns: monotonic_ns(),
                };
                buf[..4].copy_from_slice(bytemuck::cast_slice(std::slice::from_ref(&stamps)));
                s.write_all(bytemuck::cast_slice(&buf))?;
            }
        }
        "asn" | "zenoh" => send_over(kind, &arg, &grid, messages)?,
        "zenoh_raw" => super::zenoh_raw::send(&arg, &grid, messages)?,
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
                .initial_max_slice_len(cells)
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
    if v.corrupt > 0 {
        return Err(crate::fail(format!(
            "bench peer: {kind} delivered {} of {} grids with other cells than were sent",
            v.corrupt, v.received
        )));
    }
    // The peer's CPU excludes its start-up and its wait for the first grid.
    let cpu = (sender_cpu as f64 + v.cpu_ns as f64) / messages as f64 / 1000.0;
    Ok(Measured {
        transport: v.transport,
        end_to_end: v.end_to_end,
        cpu_us: cpu,
    })
}

use iceoryx2::port::update_connections::UpdateConnections;

/// Sends `messages` grids over asn's transport (`kind` asn or zenoh) once the receiver is there.
pub fn send_over(kind: &str, arg: &str, grid: &[f32], messages: usize) -> Result<(), Failure> {
    let t = bench_transport(kind, arg, "sender")?;
    let p = t.writer(&grid_topic(grid.len()))?;
    let n = t.notifier(&grid_event())?;
    wait_for_peer(|| {
        p.update_connections() && p.matched() && n.matched() && n.notify().map(|c| c > 0).unwrap_or(false)
    });
    for _ in 0..messages {
        std::thread::sleep(Duration::from_micros(500));
        let written_ns = monotonic_ns();
        p.publish_stamped(grid, || Stamps {
            written_ns,
            published_ns: monotonic_ns(),
        })?;
        n.notify()?;
    }
    Ok(())
}

/// asn's transport for the bench: on iceoryx2 (`asn`), or over Zenoh with `arg` as
/// `<prefix>|<endpoint>` (the sender listens, the receiver connects).
fn bench_transport(kind: &str, arg: &str, who: &str) -> Result<Transport, Failure> {
    let domain = asn_runtime::Domain::current()?;
    if kind != "zenoh" {
        return Ok(Transport::new(&domain, arg, who)?);
    }
    // `<prefix>|<endpoint>`, and `|<keys folder>` when the link is TLS.
    let mut parts = arg.split('|');
    let (prefix, endpoint) = match (parts.next(), parts.next()) {
        (Some(p), Some(e)) => (p, e),
        _ => return Err(crate::fail("bench peer: no endpoint")),
    };
    let security = parts.next().map(|dir| {
        let dir = std::path::Path::new(dir);
        let grant = |name: &str| asn_runtime::transport::Grant {
            name: name.into(),
            puts: vec!["**".into()],
            reads: vec!["**".into()],
        };
        asn_runtime::transport::LinkSecurity {
            ca: dir.join("ca.pem"),
            certificate: dir.join(format!("{who}.pem")),
            key: dir.join(format!("{who}.key")),
            grants: vec![grant("sender"), grant("receiver")],
        }
    });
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
        security,
        ..Default::default()
    };
    Ok(Transport::with_remote(&domain, prefix, who, &remote)?)
}

/// The measured grid's topic and its wake-up event, as both sides open them.
fn grid_topic(cells: usize) -> Topic<f32, Stamps> {
    Topic::new("grid", cells, LIMITS)
}

fn grid_event() -> Event {
    Event::new("grid", LIMITS)
}

/// Sends `messages` grids at 2 kHz, stamped at publication, each followed by a wake-up event.
fn send_grids(
    p: &iceoryx2::port::publisher::Publisher<ipc::Service, [f32], Stamps>,
    n: &iceoryx2::port::notifier::Notifier<ipc::Service>,
    grid: &[f32],
    messages: usize,
) -> Result<(), Failure> {
    for _ in 0..messages {
        std::thread::sleep(Duration::from_micros(500));
        let written_ns = monotonic_ns();
        let s = p
            .loan_slice_uninit(grid.len())
            .map_err(|e| crate::fail(format!("{e:?}")))?;
        let mut s = s.write_from_slice(grid);
        *s.user_header_mut() = Stamps {
            written_ns,
            published_ns: monotonic_ns(),
        };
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
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], Stamps>,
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
        .user_header::<Stamps>()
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

/// The receiver's tally: both latencies of each grid, and whether its cells were the sender's.
pub struct Tally {
    transport: LatencyHistogram,
    end_to_end: LatencyHistogram,
    corrupt: u64,
    cpu_start: Option<u64>,
    expected_sum: f32,
}

impl Tally {
    fn new(cells: usize) -> Self {
        let grid: Vec<f32> = (0..cells).map(cell).collect();
        Self {
            transport: LatencyHistogram::new(),
            end_to_end: LatencyHistogram::new(),
            corrupt: 0,
            cpu_start: None,
            expected_sum: read_all(&grid),
        }
    }

    /// Called as soon as the reader holds a grid: it reads every cell, then stamps the end.
    pub fn record(&mut self, stamps: &Stamps, cells: &[f32]) {
        let held = monotonic_ns();
        self.transport.record_ns(held.saturating_sub(stamps.published_ns));
        let sum = read_all(cells);
        self.end_to_end
            .record_ns(monotonic_ns().saturating_sub(stamps.written_ns));
        let last = cells.len().wrapping_sub(1);
        if sum.to_bits() != self.expected_sum.to_bits() || cells.last().copied() != Some(cell(last)) {
            self.corrupt += 1;
        }
        self.cpu_start.get_or_insert_with(cpu_ns);
    }
}

pub fn peer(a: PeerArgs) -> Result<u8, Failure> {
    asn_runtime::transport::init_logging();
    let polled = a.mode == "polled";
    let mut tally = Tally::new(a.cells);
    match a.kind.as_str() {
        "zenoh-send" => {
            // The sending end in a namespace of its own (`netns.rs`): it reports its CPU only.
            let grid: Vec<f32> = (0..a.cells).map(cell).collect();
            let cpu0 = cpu_ns();
            send_over("zenoh", &a.arg, &grid, a.messages)?;
            asn_runtime::outln!("{}", serde_json::json!({ "cpu_ns": cpu_ns() - cpu0 }));
            return Ok(0);
        }
        "zenoh_raw" => super::zenoh_raw::receive(&a.arg, polled, a.messages, a.cells, &mut tally)?,
        "tcp" => {
            let mut s = TcpStream::connect(&a.arg)?;
            s.set_nodelay(true)?;
            s.set_nonblocking(polled)?;
            let mut buf = vec![0f32; 4 + a.cells];
            for _ in 0..a.messages {
                let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut buf);
                let mut got = 0;
                while got < bytes.len() {
                    match s.read(&mut bytes[got..]) {
                        Ok(0) => return Err(crate::fail("sender closed")),
                        Ok(n) => got += n,
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::hint::spin_loop(),
                        Err(e) => return Err(e.into()),
                    }
                }
                let stamps: Stamps = bytemuck::pod_read_unaligned(bytemuck::cast_slice(&buf[..4]));
                tally.record(&stamps, &buf[4..]);
            }
        }
        kind => {
            // Keep whichever node owns the ports alive for the whole measurement.
            if kind == "asn" || kind == "zenoh" {
                let t = bench_transport(kind, &a.arg, "receiver")?;
                let sub = t.reader(&grid_topic(a.cells))?;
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
                        tally.record(s.header(), s.payload());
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
                        tally.record(s.user_header(), s.payload());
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
        transport: Latency::of(&tally.transport),
        end_to_end: Latency::of(&tally.end_to_end),
        cpu_ns: cpu_ns() - tally.cpu_start.unwrap_or(0),
        received: tally.transport.len(),
        corrupt: tally.corrupt,
    };
    asn_runtime::outln!("{}", serde_json::to_string(&result)?);
    Ok(0)
}

/// Wake-up lateness of an idle loop at 1 Hz and one at 100 Hz, side by side, on absolute deadlines.
pub fn lateness(seconds: f64) -> WakeupLateness {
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
