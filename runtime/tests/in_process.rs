//! A whole pipeline inside one process, over iceoryx2's process-local service type and the mock
//! clock: no shared memory, no waiting, the same stages and topics as between processes.

use std::time::Duration;

use asn_runtime::prelude::*;

#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn-test::Reading")]
struct Reading {
    cycle: u64,
    value: f64,
}

fn readings() -> Topic<Reading> {
    Topic::single("sensor/reading", Limits::one_to_one(16)).stamped(|_, r| r.first().map_or(0, |r| r.cycle))
}

fn domain() -> Domain {
    Domain::current().unwrap_or_else(|e| panic!("{e}"))
}

struct Sensor {
    out: Writer<Reading>,
}

impl Stage<()> for Sensor {
    fn name(&self) -> &'static str {
        "sensor"
    }
    fn process(&mut self, _: &mut (), c: &CycleInfo) -> Result<(), StageError> {
        self.out.send(Reading {
            cycle: c.cycle,
            value: c.cycle as f64 * 0.5,
        })?;
        Ok(())
    }
}

/// Sums what it reads under the lockstep rule: cycle k reads what was sent before k.
struct Summer {
    input: CycleReader<Reading>,
    seen: Vec<(u64, u64)>,
}

impl Stage<f64> for Summer {
    fn name(&self) -> &'static str {
        "summer"
    }
    fn process(&mut self, total: &mut f64, c: &CycleInfo) -> Result<(), StageError> {
        while let Some(r) = self.input.next_before(c.cycle)? {
            let r = r.value().copied().unwrap_or_default();
            *total += r.value;
            self.seen.push((c.cycle, r.cycle));
        }
        Ok(())
    }
}

#[test]
fn a_pipeline_runs_inside_one_process_on_the_mock_clock() {
    let run = format!("asn-test/{}-in-process", std::process::id());
    let mut sensor = Participant::in_process(&domain(), &run, "sensor").unwrap_or_else(|e| panic!("{e}"));
    let mut summer = Participant::in_process(&domain(), &run, "summer").unwrap_or_else(|e| panic!("{e}"));
    let out = sensor.transport().writer(&readings()).unwrap_or_else(|e| panic!("{e}"));
    let input = summer
        .transport()
        .cycle_reader(&readings())
        .unwrap_or_else(|e| panic!("{e}"));
    let mut ex = Executor::new(Duration::from_millis(10));
    ex.add(Box::new(Sensor { out }), Duration::from_millis(5));
    let mut clock = MockClock::new(5, Duration::from_millis(10));
    sensor
        .run(&mut ex, &mut (), &mut clock)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(clock.done, vec![0, 1, 2, 3, 4]);
    let report = ex.report();
    assert_eq!(report.cycles, 5);
    assert_eq!(report.missed_cycles, 0);
    assert_eq!(report.stages[0].name, "sensor");
    // The summer's cycle 3 reads the sensor's cycles 0, 1 and 2, and holds 3 and 4 for later.
    let mut summer_ex = Executor::new(Duration::from_millis(10));
    summer_ex.add(
        Box::new(Summer {
            input,
            seen: Vec::new(),
        }),
        Duration::from_millis(5),
    );
    let mut total = 0.0;
    let mut late = MockClock::new(4, Duration::from_millis(10));
    summer
        .run(&mut summer_ex, &mut total, &mut late)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        total,
        0.0 + 0.5 + 1.0,
        "only the readings of cycles before 3 were summed"
    );
}

#[test]
fn a_stop_ends_the_loop_before_its_next_cycle() {
    let run = format!("asn-test/{}-stop", std::process::id());
    let mut p = Participant::in_process(&domain(), &run, "p").unwrap_or_else(|e| panic!("{e}"));
    struct StopAt(u64, Stop);
    impl Stage<u64> for StopAt {
        fn name(&self) -> &'static str {
            "stop-at"
        }
        fn process(&mut self, n: &mut u64, c: &CycleInfo) -> Result<(), StageError> {
            *n += 1;
            if c.cycle == self.0 {
                self.1.request();
            }
            Ok(())
        }
    }
    let mut ex = Executor::new(Duration::from_millis(1));
    ex.add(Box::new(StopAt(2, p.stop())), Duration::from_millis(1));
    let mut ran = 0;
    let mut clock = MockClock::new(100, Duration::from_millis(1));
    p.run(&mut ex, &mut ran, &mut clock).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ran, 3, "cycles 0, 1 and 2 ran; the stop came in 2");
    assert_eq!(clock.done, vec![0, 1, 2]);
}

#[test]
fn a_sample_stamped_far_ahead_is_dropped_and_holds_up_nothing_behind_it() {
    let run = format!("asn-test/{}-horizon", std::process::id());
    let w = Participant::in_process(&domain(), &run, "w").unwrap_or_else(|e| panic!("{e}"));
    let r = Participant::in_process(&domain(), &run, "r").unwrap_or_else(|e| panic!("{e}"));
    let out = w.transport().writer(&readings()).unwrap_or_else(|e| panic!("{e}"));
    let mut input = r
        .transport()
        .cycle_reader(&readings())
        .unwrap_or_else(|e| panic!("{e}"));
    let lead = asn_runtime::transport::MAX_LEAD_CYCLES;
    // A forged stamp far ahead, then honest ones; and one just within the horizon, held.
    for cycle in [u64::MAX, 10 + lead + 1, 3, 4, 10 + lead] {
        out.send(Reading { cycle, value: 1.0 })
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let mut got = Vec::new();
    while let Some(s) = input.next_before(10).unwrap_or_else(|e| panic!("{e}")) {
        got.push(s.value().map_or(0, |v| v.cycle));
    }
    assert_eq!(got, vec![3, 4]);
    assert_eq!(input.beyond_horizon(), 2);
    // The one within the horizon waits for its turn.
    assert!(input.next_before(10 + lead).unwrap_or_else(|e| panic!("{e}")).is_none());
    let held = input.next_before(11 + lead).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(held.and_then(|s| s.value().map(|v| v.cycle)), Some(10 + lead));
}
