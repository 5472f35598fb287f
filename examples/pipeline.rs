//! Two processes, one pipeline, on the wall clock: a publisher stage sends a reading every 100 ms, a
//! subscriber stage in another process reads them zero-copy and reports what it got. Run it with
//! `cargo run --release --example pipeline` (from the workspace root, so that it builds with the
//! features `asn` already built): it starts both processes itself through
//! the launcher, as `asn run` starts a search.

use std::time::Duration;

use asn_runtime::clock::monotonic_ns;
use asn_runtime::launcher::{ChildSpec, CrashPolicy, LaunchOptions};
use asn_runtime::prelude::*;

const CYCLES: u64 = 20;
const PERIOD: Duration = Duration::from_millis(100);

/// What travels: a `#[repr(C)]` value with a stable type name.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("example::Reading")]
struct Reading {
    cycle: u64,
    sent_ns: u64,
    value: f64,
}

/// The one declaration both ends open.
fn readings() -> Topic<Reading> {
    Topic::single("example/reading", Limits::one_to_one(4))
}

struct Publish(Writer<Reading>);

impl Stage<()> for Publish {
    fn name(&self) -> &'static str {
        "publish"
    }

    fn process(&mut self, _: &mut (), c: &CycleInfo) -> Result<(), StageError> {
        let value = (c.cycle as f64 * 0.3).sin();
        self.0.send(Reading {
            cycle: c.cycle,
            sent_ns: monotonic_ns(),
            value,
        })?;
        Ok(())
    }
}

/// What the subscriber has read so far: count, newest cycle, and how old the oldest was when read.
#[derive(Default)]
struct Seen {
    count: u64,
    last_cycle: Option<u64>,
    oldest_ms: f64,
}

struct Subscribe(Reader<Reading>);

impl Stage<Seen> for Subscribe {
    fn name(&self) -> &'static str {
        "subscribe"
    }

    fn process(&mut self, seen: &mut Seen, _: &CycleInfo) -> Result<(), StageError> {
        while let Some(s) = self.0.receive()? {
            let Some(r) = s.value() else { continue };
            seen.count += 1;
            seen.last_cycle = Some(r.cycle);
            let ms = monotonic_ns().saturating_sub(r.sent_ns) as f64 / 1e6;
            seen.oldest_ms = seen.oldest_ms.max(ms);
        }
        Ok(())
    }
}

fn participant(run: &str, name: &str) -> Participant {
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    Participant::start(&domain, run, name).unwrap_or_else(|e| panic!("{e}"))
}

/// A start time both processes agree on: the launcher's, passed down, plus a margin for start-up.
fn start_ns() -> u64 {
    std::env::var("EXAMPLE_START_NS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(monotonic_ns)
}

fn publisher(run: &str) {
    let mut p = participant(run, "publisher");
    let writer = p.transport().writer(&readings()).unwrap_or_else(|e| panic!("{e}"));
    let mut ex = Executor::new(PERIOD);
    ex.add(Box::new(Publish(writer)), Duration::from_millis(10));
    let mut clock = WallClock::new(start_ns(), PERIOD, Some(CYCLES), p.stop());
    p.run(&mut ex, &mut (), &mut clock).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "sent {} readings, {} missed cycles",
        ex.report().cycles,
        ex.report().missed_cycles
    );
    p.finish();
}

fn subscriber(run: &str) {
    let mut p = participant(run, "subscriber");
    let reader = p.transport().reader(&readings()).unwrap_or_else(|e| panic!("{e}"));
    let mut ex = Executor::new(PERIOD);
    ex.add(Box::new(Subscribe(reader)), Duration::from_millis(10));
    // Half a period behind the publisher, and one cycle more to read the last reading.
    let start = start_ns() + PERIOD.as_nanos() as u64 / 2;
    let mut clock = WallClock::new(start, PERIOD, Some(CYCLES + 1), p.stop());
    let mut seen = Seen::default();
    p.run(&mut ex, &mut seen, &mut clock).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "read {} of {CYCLES} readings, the last of cycle {:?}; each read half a period after it was sent (at most {:.1} ms)",
        seen.count, seen.last_cycle, seen.oldest_ms
    );
    p.finish();
}

fn main() {
    // The launcher's and the watchdog's messages (a child that crashed, one killed) come as tracing
    // events: a program of its own installs a subscriber to see them.
    asn_runtime::log::init(0, None, &["asn_runtime", "pipeline"]);
    let mut args = std::env::args().skip(1);
    match (args.next().as_deref(), args.next()) {
        (Some("publisher"), Some(run)) => publisher(&run),
        (Some("subscriber"), Some(run)) => subscriber(&run),
        _ => launch(),
    }
}

/// Starts the two processes, prefixes their lines with their names, waits for both.
fn launch() {
    asn_runtime::signals::install_stop_handler();
    let mut domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    asn_runtime::transport::prepare_domain(&mut domain).unwrap_or_else(|e| panic!("{e}"));
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("{e}"));
    let run = format!("example/{}", std::process::id());
    // Safe here: no other thread runs yet.
    unsafe { std::env::set_var("EXAMPLE_START_NS", (monotonic_ns() + 300_000_000).to_string()) };
    let spec = |role: &str, primary| ChildSpec {
        name: role.into(),
        program: exe.clone(),
        args: vec![role.into(), run.clone().into()],
        primary,
        helper: false,
        restartable: false,
        host: None,
    };
    let specs = [spec("subscriber", true), spec("publisher", false)];
    let opts = LaunchOptions {
        policy: CrashPolicy::StopAll,
        grace: Duration::from_secs(3),
        domain: &domain,
        blob: None,
        log_dir: None,
        quiet: false,
    };
    let report = asn_runtime::launcher::run(&specs, &opts, || {}).unwrap_or_else(|e| panic!("{e}"));
    std::process::exit(report.exit_code());
}
