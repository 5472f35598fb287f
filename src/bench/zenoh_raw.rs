//! `asn bench transport`'s `zenoh_raw` row: the `zenoh` crate alone, no asn, to tell asn's share of
//! the Zenoh row from Zenoh's own. The same peers and settings as asn's links (peer mode, one TCP
//! connection, scouting and gossip off, a blocking express publisher), the same payload: the stamps,
//! then the cells, put as one buffer; the receiver copies them into an aligned buffer as asn does.

use std::time::Duration;

use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::transport::{Stamps, Tally};
use crate::Failure;
use asn_runtime::clock::monotonic_ns;

const KEY: &str = "asn-bench/raw/grid";

fn session(listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Session, Failure> {
    let mut c = zenoh::Config::default();
    let list = |e: Option<&str>| e.map_or("[]".to_string(), |e| format!("[\"{e}\"]"));
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        ("connect/timeout_ms", "-1".into()),
        ("connect/exit_on_failure", "false".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v)
            .map_err(|e| crate::fail(format!("zenoh {k}: {e}")))?;
    }
    zenoh::open(c).wait().map_err(|e| crate::fail(format!("zenoh: {e}")))
}

/// The sender: listens on `endpoint`, waits for the receiver's subscriber, puts `messages` grids.
pub fn send(endpoint: &str, grid: &[f32], messages: usize) -> Result<(), Failure> {
    let s = session(Some(endpoint), None)?;
    let p = s
        .declare_publisher(KEY)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| crate::fail(format!("zenoh: {e}")))?;
    let t0 = std::time::Instant::now();
    while !p.matching_status().wait().is_ok_and(|m| m.matching()) {
        if t0.elapsed() > Duration::from_secs(30) {
            return Err(crate::fail("zenoh_raw: the receiver never subscribed"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // A subscriber matched is not yet one that receives: give it a moment, as the others' handshakes do.
    std::thread::sleep(Duration::from_millis(200));
    let cells: &[u8] = bytemuck::cast_slice(grid);
    let mut buf = vec![0u8; std::mem::size_of::<Stamps>() + cells.len()];
    for _ in 0..messages {
        std::thread::sleep(Duration::from_micros(500));
        let written_ns = monotonic_ns();
        buf[std::mem::size_of::<Stamps>()..].copy_from_slice(cells);
        let stamps = Stamps::new(written_ns, monotonic_ns());
        buf[..std::mem::size_of::<Stamps>()].copy_from_slice(bytemuck::bytes_of(&stamps));
        p.put(buf.clone())
            .wait()
            .map_err(|e| crate::fail(format!("zenoh: {e}")))?;
    }
    // Let the last puts leave before the session closes.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}

/// The receiver: connects to `endpoint` and takes `messages` grids of `cells`, polling or asleep.
pub fn receive(endpoint: &str, polled: bool, messages: usize, cells: usize, tally: &mut Tally) -> Result<(), Failure> {
    let s = session(None, Some(endpoint))?;
    let sub = s
        .declare_subscriber(KEY)
        .wait()
        .map_err(|e| crate::fail(format!("zenoh: {e}")))?;
    let mut grid = vec![0f32; cells];
    let mut n = 0;
    let t0 = std::time::Instant::now();
    while n < messages && t0.elapsed() < Duration::from_secs(60) {
        let sample = if polled {
            match sub.try_recv() {
                Ok(Some(s)) => s,
                _ => {
                    std::hint::spin_loop();
                    continue;
                }
            }
        } else {
            match sub.recv_timeout(Duration::from_secs(5)) {
                Ok(Some(s)) => s,
                _ => continue,
            }
        };
        let bytes = sample.payload().to_bytes();
        let head = std::mem::size_of::<Stamps>();
        if bytes.len() != head + cells * 4 {
            return Err(crate::fail(format!("zenoh_raw: a payload of {} bytes", bytes.len())));
        }
        let stamps: Stamps = bytemuck::pod_read_unaligned(&bytes[..head]);
        bytemuck::cast_slice_mut::<f32, u8>(&mut grid).copy_from_slice(&bytes[head..]);
        tally.record(&stamps, &grid);
        n += 1;
    }
    Ok(())
}
