//! A process asked to stop ends within the watchdog's grace even when its work never returns. The
//! test binary runs itself as the child (the ignored `busy_child` test).

mod common;

use std::time::{Duration, Instant};

use asn_runtime::watchdog::Watchdog;

#[test]
#[ignore = "run by stuck_work_ends_after_a_stop_request as its child process"]
fn busy_child() {
    asn_runtime::signals::install_stop_handler();
    let _w = Watchdog::start("busy", None, Duration::from_millis(500)).unwrap_or_else(|e| panic!("{e}"));
    println!("READY");
    // A computation that never looks at the stop flag.
    let mut x = 0u64;
    loop {
        x = std::hint::black_box(x.wrapping_add(1));
    }
}

#[test]
fn stuck_work_ends_after_a_stop_request() {
    let mut child = common::child_when_ready("busy_child", &[]);
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let t0 = Instant::now();
    let status = loop {
        if let Ok(Some(s)) = child.try_wait() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the busy child outlived its stop request by a minute");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(143), "ended as SIGTERM asked");
}
