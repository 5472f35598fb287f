//! Topics between two participants over Zenoh on loopback: samples and events arrive whole and in
//! order, a reader can wait for a cycle, a payload that does not fit is counted and dropped, and
//! what the placement keeps local stays on iceoryx2.

use std::net::TcpListener;
use std::time::Duration;

use asn_runtime::prelude::*;
use asn_runtime::transport::{Placement, RemoteConfig};
use zenoh::Wait;

#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn-test::FrameHeader")]
struct FrameHeader {
    cycle: u64,
    volume: f64,
}

fn frames() -> Topic<f32, FrameHeader> {
    Topic::new("frames", 1000, Limits::one_to_one(16)).stamped(|h, _| h.cycle)
}

fn free_endpoint() -> String {
    let l = TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let port = l.local_addr().unwrap_or_else(|e| panic!("{e}")).port();
    format!("tcp/127.0.0.1:{port}")
}

fn pair(run: &str, placement: Placement) -> (Transport, Transport, String) {
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    let (a, b) = (free_endpoint(), free_endpoint());
    let cfg = |listen: &str, connect: &str| RemoteConfig {
        listen: vec![listen.to_string()],
        connect: vec![connect.to_string()],
        multicast_scouting: false,
        placement: placement.clone(),
        ..Default::default()
    };
    let ta = Transport::with_remote(&domain, run, "a", &cfg(&a, &b)).unwrap_or_else(|e| panic!("{e}"));
    let tb = Transport::with_remote(&domain, run, "b", &cfg(&b, &a)).unwrap_or_else(|e| panic!("{e}"));
    (ta, tb, a)
}

fn run_prefix(test: &str) -> String {
    format!("asn-test/zenoh-{test}-{}", std::process::id())
}

#[test]
fn samples_arrive_whole_in_order_and_a_reader_waits_for_its_cycle() {
    let (ta, tb, _) = pair(&run_prefix("order"), Placement::all_remote());
    let w = ta.writer(&frames()).unwrap_or_else(|e| panic!("{e}"));
    let mut r = tb.cycle_reader(&frames()).unwrap_or_else(|e| panic!("{e}"));
    assert!(w.is_remote());
    ta.wait_matched(Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!r.wait_through(0, Duration::from_millis(50)), "nothing sent yet");
    for k in 0..5u64 {
        let cells: Vec<f32> = (0..(100 * (k as usize + 1))).map(|i| i as f32 + k as f32).collect();
        w.publish(
            FrameHeader {
                cycle: k,
                volume: 0.5 + k as f64,
            },
            &cells,
        )
        .unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(r.wait_through(4, Duration::from_secs(10)), "cycle 4 came");
    let mut seen = Vec::new();
    while let Some(s) = r.next_before(5).unwrap_or_else(|e| panic!("{e}")) {
        let h = *s.header();
        assert_eq!(s.payload().len(), 100 * (h.cycle as usize + 1));
        assert_eq!(s.payload()[3], 3.0 + h.cycle as f32);
        assert_eq!(h.volume, 0.5 + h.cycle as f64);
        seen.push(h.cycle);
    }
    assert_eq!(seen, vec![0, 1, 2, 3, 4]);
    assert_eq!(r.reader().losses(), (0, 0));
}

#[test]
fn events_wake_across_and_placement_keeps_the_rest_local() {
    let ev = Event::new("wake", Limits::one_to_one(4));
    let remote = ["wake".to_string(), "ids-remote".to_string()];
    let (ta, tb, _) = pair(&run_prefix("events"), Placement::remote(remote));
    let n = ta.notifier(&ev).unwrap_or_else(|e| panic!("{e}"));
    let l = tb.listener(&ev).unwrap_or_else(|e| panic!("{e}"));
    ta.wait_matched(Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!l.wait(Duration::from_millis(20)).unwrap_or(true));
    n.notify().unwrap_or_else(|e| panic!("{e}"));
    assert!(l.wait(Duration::from_secs(10)).unwrap_or(false), "woken over Zenoh");
    ids_arrive_each_once(&ta, &tb, "ids-remote");
    ids_arrive_each_once(&ta, &tb, "ids-local");
    // `frames` is not in the placement: iceoryx2 carries it, at once.
    let w = ta.writer(&frames()).unwrap_or_else(|e| panic!("{e}"));
    let r = tb.reader(&frames()).unwrap_or_else(|e| panic!("{e}"));
    assert!(!w.is_remote());
    w.publish(FrameHeader { cycle: 7, volume: 1.0 }, &[1.0, 2.0])
        .unwrap_or_else(|e| panic!("{e}"));
    let s = r.receive().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.map(|s| s.header().cycle), Some(7));
}

/// Ids notified before the listener looks come once each, however often they were sent, over
/// Zenoh ("ids-remote") as over iceoryx2.
fn ids_arrive_each_once(ta: &Transport, tb: &Transport, name: &str) {
    let ev = Event::new(name, Limits::one_to_one(4)).with_ids(16);
    let n = ta.notifier(&ev).unwrap_or_else(|e| panic!("{e}"));
    let l = tb.listener(&ev).unwrap_or_else(|e| panic!("{e}"));
    ta.wait_matched(Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("{e}"));
    for id in [5, 11, 5, 0, 15] {
        n.notify_id(id).unwrap_or_else(|e| panic!("{e}"));
    }
    // Over Zenoh the second 5 may come after the first was taken: ids are counted once each.
    let mut got = std::collections::BTreeSet::new();
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while got.len() < 4 && std::time::Instant::now() < until {
        l.wait_ids(Duration::from_millis(100), |id| {
            got.insert(id);
        })
        .unwrap_or_else(|e| panic!("{e}"));
    }
    l.try_wait_ids(|id| {
        got.insert(id);
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(got.into_iter().collect::<Vec<_>>(), vec![0, 5, 11, 15], "{name}");
    assert!(n.notify_id(16).is_err(), "an id out of range is refused");
}

#[test]
fn a_payload_that_does_not_fit_its_topic_is_counted_and_dropped() {
    let run = run_prefix("malformed");
    let (_ta, tb, _) = pair(&run, Placement::all_remote());
    let b_endpoint = free_endpoint();
    // b listens on a second endpoint for the stranger.
    let domain = Domain::current().unwrap_or_else(|e| panic!("{e}"));
    let tc = Transport::with_remote(
        &domain,
        &run,
        "c",
        &RemoteConfig {
            listen: vec![b_endpoint.clone()],
            connect: vec![],
            multicast_scouting: false,
            placement: Placement::all_remote(),
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    drop(tb);
    let r = tc.cycle_reader(&frames()).unwrap_or_else(|e| panic!("{e}"));
    let l = tc
        .listener(&Event::new("wake", Limits::one_to_one(4)).with_ids(4))
        .unwrap_or_else(|e| panic!("{e}"));
    // A stranger on the same key, connected to c: too short for the header, then a ragged element.
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap_or_else(|e| panic!("{e}"));
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap_or_else(|e| panic!("{e}"));
    c.insert_json5("connect/endpoints", &format!("[\"{b_endpoint}\"]"))
        .unwrap_or_else(|e| panic!("{e}"));
    let stranger = zenoh::open(c).wait().unwrap_or_else(|e| panic!("{e}"));
    let p = stranger
        .declare_publisher(format!("{run}/t/frames"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while !p.matching_status().wait().is_ok_and(|m| m.matching()) {
        assert!(std::time::Instant::now() < until, "the reader never matched");
        std::thread::sleep(Duration::from_millis(10));
    }
    p.put(vec![1u8, 2, 3]).wait().unwrap_or_else(|e| panic!("{e}"));
    p.put(vec![0u8; 16 + 4 * 3 + 1])
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut good = 7u64.to_le_bytes().to_vec();
    good.extend(1.0f64.to_le_bytes());
    good.extend(2.5f32.to_le_bytes());
    p.put(good).wait().unwrap_or_else(|e| panic!("{e}"));
    let mut r = r;
    assert!(r.wait_through(7, Duration::from_secs(10)), "the good one came");
    let s = r.next_before(8).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        s.as_ref().map(|s| (s.header().cycle, s.payload().to_vec())),
        Some((7, vec![2.5]))
    );
    assert_eq!(r.reader().losses().0, 2, "both bad payloads counted");
    assert!(
        r.next_before(8).unwrap_or_else(|e| panic!("{e}")).is_none(),
        "and dropped"
    );
    // An event of several ids takes 8 bytes below their count: no payload, a short one and one out
    // of range are counted and dropped.
    let e = stranger
        .declare_publisher(format!("{run}/e/wake"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    while !e.matching_status().wait().is_ok_and(|m| m.matching()) {
        assert!(std::time::Instant::now() < until, "the listener never matched");
        std::thread::sleep(Duration::from_millis(10));
    }
    for bad in [vec![], vec![1u8, 2, 3], 9u64.to_le_bytes().to_vec()] {
        e.put(bad).wait().unwrap_or_else(|e| panic!("{e}"));
    }
    e.put(2u64.to_le_bytes().to_vec())
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut ids = Vec::new();
    while ids.is_empty() && std::time::Instant::now() < until {
        l.wait_ids(Duration::from_millis(100), |id| ids.push(id))
            .unwrap_or_else(|e| panic!("{e}"));
    }
    assert_eq!(ids, vec![2], "only the good id wakes");
    assert_eq!(l.malformed(), 3, "every bad one counted");
}
