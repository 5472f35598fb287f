//! A participant whose process is killed is seen dead by a watch that looks on its own thread,
//! and one alive is not. The test binary runs itself as the participant (the ignored
//! `participant_child` test).

mod common;

use std::time::{Duration, Instant};

use asn_runtime::prelude::*;

const RUN_ENV: &str = "ASN_TEST_PEER_WATCH_RUN";

#[test]
#[ignore = "run by a_killed_participant_is_seen_dead_in_the_background as its child process"]
fn participant_child() {
    let run = std::env::var(RUN_ENV).unwrap_or_else(|e| panic!("{e}"));
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    let _t = Transport::new(&domain, &run, "child").unwrap_or_else(|e| panic!("{e}"));
    println!("READY");
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn a_killed_participant_is_seen_dead_in_the_background() {
    let run = format!("asn-test/peer-watch-{}", std::process::id());
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    let me = Transport::new(&domain, &run, "watcher").unwrap_or_else(|e| panic!("{e}"));
    let child = common::child_when_ready("participant_child", &[(RUN_ENV, &run)]);
    // Killed whatever happens below.
    struct Reaper(std::process::Child);
    impl Drop for Reaper {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut child = Reaper(child);
    let watch = me
        .peer_watch()
        .and_then(|w| w.in_background(Duration::from_millis(50)).map_err(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    // The first answer is from before any look: wait for one that began after the child was up.
    let started = watch.dead().1;
    let t0 = Instant::now();
    let dead = loop {
        let (dead, at) = watch.dead();
        if at > started {
            break dead;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no look finished");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(dead.is_empty(), "alive: {dead:?}");
    let _ = child.0.kill();
    let _ = child.0.wait();
    let t0 = Instant::now();
    while !watch.dead().0.contains(&"child".to_string()) {
        assert!(t0.elapsed() < Duration::from_secs(20), "never seen dead");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Dropping the watch ends its thread.
    drop(watch);
    // What the killed child left is removed, as a run's start would.
    asn_runtime::transport::remove_stale_resources(&domain);
}
