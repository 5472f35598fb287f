//! Lockstep's done reports, carried as event ids, inside one process (iceoryx2's process-local
//! service type): every follower is waited for, one passed over by the timeout is marked late, its
//! stale report is neither sent nor counted for a later cycle, and it comes back in step.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use asn_runtime::lockstep::{Control, DoneMsg, FollowerState};
use asn_runtime::prelude::*;
use asn_runtime::transport::Backend;

fn transport(run: &str, name: &str) -> Transport {
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    Transport::with_backend(&domain, run, name, Backend::Local).unwrap_or_else(|e| panic!("{e}"))
}

fn next(c: &mut dyn CycleClock) -> u64 {
    match c.next_cycle().unwrap_or_else(|e| panic!("{e}")) {
        Some(w) => w.info.cycle,
        None => panic!("the clock ended"),
    }
}

fn done(c: &mut dyn CycleClock, cycle: u64) {
    c.cycle_done(&CycleInfo { cycle, stamp_ns: 0 })
        .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_follower_passed_over_is_late_and_its_stale_report_is_not_taken_for_a_later_cycle() {
    let run = format!("asn-test/lockstep-{}", std::process::id());
    let (td, ta, tb) = (transport(&run, "sim"), transport(&run, "a"), transport(&run, "b"));
    let stop = Stop::detached();
    let mut d = LockstepDriver::new(
        &td,
        2,
        Duration::from_millis(10),
        20,
        None,
        Box::new(|| (Vec::new(), Instant::now())),
        stop,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    d.timeout = Some(Duration::from_millis(30));
    let states = d.follower_states();
    let state = |p: usize| states[p].load(Ordering::Relaxed);
    let mut a = LockstepFollower::new(&ta, 0, 2, false, stop).unwrap_or_else(|e| panic!("{e}"));
    let mut b = LockstepFollower::new(&tb, 1, 2, false, stop).unwrap_or_else(|e| panic!("{e}"));
    a.ready().unwrap_or_else(|e| panic!("{e}"));
    b.ready().unwrap_or_else(|e| panic!("{e}"));
    d.wait_ready().unwrap_or_else(|e| panic!("{e}"));

    // Cycle 0 for both; then b stalls on cycle 1 while the driver goes on to cycle 5.
    assert_eq!(next(&mut d), 0);
    done(&mut d, 0);
    for f in [&mut a, &mut b] {
        assert_eq!(next(f), 0);
        done(f, 0);
    }
    assert_eq!(next(&mut d), 1);
    done(&mut d, 1);
    assert_eq!(next(&mut b), 1, "b takes cycle 1 and stalls in it");
    for k in 1..5 {
        assert_eq!(next(&mut a), k);
        done(&mut a, k);
        assert_eq!(next(&mut d), k + 1, "the barrier of {k} went on without b");
        done(&mut d, k + 1);
        assert_eq!(state(1), FollowerState::Late as u8);
        assert_eq!(state(0), FollowerState::Alive as u8);
    }
    assert_eq!(d.passed_over, 4);
    // b finishes cycle 1 now: tick 5 is there, so its report is not sent (it would read as 5).
    done(&mut b, 1);
    assert_eq!(next(&mut a), 5);
    done(&mut a, 5);
    assert_eq!(next(&mut d), 6, "the barrier of 5 went on without b again");
    assert_eq!(d.passed_over, 5, "b's report of 1 did not count as 5");
    done(&mut d, 6);

    // A report of a cycle 4 back (the same residue) is sent anyway, as a follower descheduled
    // between its look at the ticks and its report would: the driver does not count it either.
    let c = Control::new(2);
    let stray = tb.notifier(&c.done_event).unwrap_or_else(|e| panic!("{e}"));
    stray
        .notify_id(asn_runtime::done::encode(DoneMsg {
            participant: 1,
            flags: 0,
            cycle: 2,
        }))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(next(&mut a), 6);
    done(&mut a, 6);
    assert_eq!(next(&mut d), 7);
    assert_eq!(d.passed_over, 6, "a stale report of 2 is not taken for 6");
    done(&mut d, 7);

    // b runs the newest tick and is in step again.
    assert_eq!(next(&mut b), 7, "b skips to the newest tick");
    done(&mut b, 7);
    assert_eq!(next(&mut a), 7);
    done(&mut a, 7);
    assert_eq!(next(&mut d), 8);
    assert_eq!(d.passed_over, 6);
    assert_eq!(state(1), FollowerState::Alive as u8);
}

#[test]
fn on_the_wall_clock_the_stop_comes_one_period_after_the_last_tick() {
    let run = format!("asn-test/lockstep-end-{}", std::process::id());
    let (td, ta) = (transport(&run, "sim"), transport(&run, "a"));
    let stop = Stop::detached();
    let period = Duration::from_millis(150);
    let mut d = LockstepDriver::new(
        &td,
        1,
        period,
        2,
        Some(asn_runtime::clock::monotonic_ns()),
        Box::new(|| (Vec::new(), Instant::now())),
        stop,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut a = LockstepFollower::new(&ta, 0, 1, true, stop).unwrap_or_else(|e| panic!("{e}"));
    a.ready().unwrap_or_else(|e| panic!("{e}"));
    d.wait_ready().unwrap_or_else(|e| panic!("{e}"));
    // Started once everyone is ready; a slot skipped on a busy machine changes nothing below.
    d.start_wall_clock_at(asn_runtime::clock::monotonic_ns());
    let mut last_tick = None;
    while let Some(w) = d.next_cycle().unwrap_or_else(|e| panic!("{e}")) {
        // Taken before the tick is sent: the wait counts from later than this.
        last_tick = Some(Instant::now());
        d.cycle_done(&w.info).unwrap_or_else(|e| panic!("{e}"));
        let k = next(&mut a);
        done(&mut a, k);
    }
    d.stop_followers().unwrap_or_else(|e| panic!("{e}"));
    let waited = last_tick.unwrap_or_else(|| panic!("no cycle ran")).elapsed();
    assert!(waited >= period, "the stop came {waited:?} after the last tick");
    assert!(
        a.next_cycle().unwrap_or_else(|e| panic!("{e}")).is_none(),
        "the follower stops"
    );
}
