//! `asn bench transport --payload 1k,64k,1m,4m`: the transports of `transport.rs` across payload sizes,
//! next to what one write and one read of the payload cost in this process (the memory bound).

use std::path::Path;
use std::time::Instant;

use crate::Failure;
use asn_report::transport::{MemoryCost, SweepEntry, TransportRow};

use super::common::{KIB, MIB, f};
use super::transport::{cell, read_all};

/// Bytes sent per size at most, so that the large payloads do not take minutes.
const BYTES_PER_SIZE: usize = 256 * MIB;
/// Grids per size at least, so that a p99 is one of many.
const MIN_MESSAGES: usize = 200;

/// Grids sent at one size: `messages`, fewer for large payloads, never under `MIN_MESSAGES`.
fn messages_for(bytes: usize, messages: usize) -> usize {
    messages.min((BYTES_PER_SIZE / bytes).max(MIN_MESSAGES))
}

pub fn sweep(exe: &Path, kinds: &[&str], sizes: &[usize], messages: usize) -> Result<Vec<SweepEntry>, Failure> {
    let mut out = Vec::with_capacity(sizes.len());
    for &bytes in sizes {
        let n = messages_for(bytes, messages);
        let [asn, iceoryx2, zenoh, zenoh_raw, tcp] = super::transport::rows(exe, kinds, bytes / 4, n)?;
        let memory = memory_cost(bytes / 4);
        asn_runtime::errln!(
            "  memory, {bytes:>8} B: write {:.1} µs ({:.1} GB/s), read {:.1} µs ({:.1} GB/s)",
            memory.write_us,
            memory.write_gb_s,
            memory.read_us,
            memory.read_gb_s
        );
        out.push(SweepEntry {
            payload_bytes: bytes,
            messages: n,
            asn,
            iceoryx2,
            zenoh,
            zenoh_raw,
            tcp,
            memory,
        });
    }
    Ok(out)
}

/// The write and the read as the transports' two ends do them: one thread copies the payload into
/// a buffer, another (spinning, so on the other core) then reads it all, over as many buffers as a
/// sample pool holds in turn. The read so pays for bringing the bytes across, as a receiver does.
fn memory_cost(cells: usize) -> MemoryCost {
    use std::sync::atomic::{AtomicUsize, Ordering};
    const BUFFERS: usize = 8;
    let src: Vec<f32> = (0..cells).map(cell).collect();
    let bufs: Vec<std::sync::Mutex<Vec<f32>>> =
        (0..BUFFERS).map(|_| std::sync::Mutex::new(vec![0f32; cells])).collect();
    let reps = (BYTES_PER_SIZE / 4 / (cells * 4)).clamp(MIN_MESSAGES, 2000);
    let (written, read) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let wait_for = |a: &AtomicUsize, k: usize| {
        while a.load(Ordering::Acquire) < k {
            std::hint::spin_loop();
        }
    };
    let (mut writes, mut reads) = std::thread::scope(|s| {
        let reader = s.spawn(|| {
            let mut reads = Vec::with_capacity(reps);
            let mut sink = 0f32;
            for k in 0..reps {
                wait_for(&written, k + 1);
                // The lock only hands the buffer over (the counters order the two threads): untimed.
                if let Ok(b) = bufs[k % BUFFERS].lock() {
                    let t0 = Instant::now();
                    sink += read_all(std::hint::black_box(&b));
                    reads.push(t0.elapsed().as_secs_f64());
                }
                read.store(k + 1, Ordering::Release);
            }
            std::hint::black_box(sink);
            reads
        });
        let mut writes = Vec::with_capacity(reps);
        for k in 0..reps {
            wait_for(&read, k);
            if let Ok(mut b) = bufs[k % BUFFERS].lock() {
                let t0 = Instant::now();
                b.copy_from_slice(&src);
                writes.push(t0.elapsed().as_secs_f64());
            }
            written.store(k + 1, Ordering::Release);
        }
        (writes, reader.join().unwrap_or_default())
    });
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (w, r) = (median(&mut writes), median(&mut reads));
    let gb = (cells * 4) as f64 / 1e9;
    MemoryCost {
        write_us: w * 1e6,
        read_us: r * 1e6,
        write_gb_s: gb / w,
        read_gb_s: gb / r,
    }
}

/// p50 latencies against payload size, log–log: each transport's transport-only latency, asn's and
/// TCP's end to end, and the memory bound (one write plus one read).
pub fn picture(path: &Path, sweep: &[SweepEntry]) -> Result<(), Failure> {
    type Pick = fn(&TransportRow) -> f64;
    let transport: Pick = |r| r.polled.p50_us;
    let end_to_end: Pick = |r| r.polled_end_to_end.p50_us;
    let curve = |row: fn(&SweepEntry) -> Option<TransportRow>, pick: Pick| -> Vec<(f64, f64)> {
        sweep
            .iter()
            .filter_map(|e| row(e).map(|r| (e.payload_bytes as f64, pick(&r))))
            .collect()
    };
    let mut series = Vec::new();
    for (name, row) in [
        ("asn", (|e| e.asn) as fn(&SweepEntry) -> Option<TransportRow>),
        ("raw iceoryx2", |e| e.iceoryx2),
        ("Zenoh", |e| e.zenoh),
        ("raw Zenoh", |e| e.zenoh_raw),
        ("TCP loopback", |e| e.tcp),
    ] {
        let t = curve(row, transport);
        if t.is_empty() {
            continue;
        }
        series.push((format!("{name}, transport only"), t, false));
        if name == "asn" || name == "TCP loopback" {
            series.push((format!("{name}, end to end"), curve(row, end_to_end), false));
        }
    }
    let bound = sweep
        .iter()
        .map(|e| (e.payload_bytes as f64, e.memory.write_us + e.memory.read_us))
        .collect();
    series.push(("one write + one read (memory bound)".into(), bound, true));
    asn_monitor::pictures::log_log(
        path,
        "One-way latency p50 against payload (receiver polling)",
        ("payload [bytes]", "latency [µs]"),
        &series,
    )
    .map_err(|e| crate::fail(e.to_string()))
}

/// A size in words: 1 KiB, 64 KiB, 4 MiB, or bytes.
fn size(bytes: usize) -> String {
    match bytes {
        b if b >= MIB && b % MIB == 0 => format!("{} MiB", b / MIB),
        b if b >= KIB && b % KIB == 0 => format!("{} KiB", b / KIB),
        b => format!("{b} B"),
    }
}

/// The sweep as a Markdown table (polled receivers, p50 / p99 in µs) and the two claims' figures.
pub fn table(sweep: &[SweepEntry]) -> Vec<String> {
    let pair = |l: &asn_report::transport::Latency| format!("{} / {}", f(l.p50_us), f(l.p99_us));
    let both = |r: &Option<TransportRow>| {
        r.as_ref().map_or("–".into(), |r| {
            format!("{} / {}", pair(&r.polled), pair(&r.polled_end_to_end))
        })
    };
    let cpu = |r: &Option<TransportRow>| r.as_ref().map_or("–".into(), |r| f(r.cpu_us_per_grid));
    let mut md = vec![
        "Payload sweep (receiver polling; p50 / p99 in µs, transport only / end to end; CPU per message with the receiver woken):\n".into(),
        "| payload | messages | asn | raw iceoryx2 | Zenoh | raw Zenoh | TCP loopback | one write + one read (GB/s) | CPU µs: asn / iceoryx2 / Zenoh / raw Zenoh / TCP |".into(),
        "|---|---|---|---|---|---|---|---|---|".into(),
    ];
    for e in sweep {
        md.push(format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} + {} ({:.1} / {:.1}) | {} / {} / {} / {} / {} |",
            size(e.payload_bytes),
            e.messages,
            both(&e.asn),
            both(&e.iceoryx2),
            both(&e.zenoh),
            both(&e.zenoh_raw),
            both(&e.tcp),
            f(e.memory.write_us),
            f(e.memory.read_us),
            e.memory.write_gb_s,
            e.memory.read_gb_s,
            cpu(&e.asn),
            cpu(&e.iceoryx2),
            cpu(&e.zenoh),
            cpu(&e.zenoh_raw),
            cpu(&e.tcp),
        ));
    }
    let asn: Vec<(&SweepEntry, TransportRow)> = sweep.iter().filter_map(|e| e.asn.map(|r| (e, r))).collect();
    if let (Some((lo, lo_r)), Some((hi, hi_r))) = (asn.first(), asn.last()) {
        md.push(String::new());
        md.push(format!(
            "asn transport only, {} to {}: p50 {} → {} µs ({:.2}x; the claim is within 1.5x).",
            size(lo.payload_bytes),
            size(hi.payload_bytes),
            f(lo_r.polled.p50_us),
            f(hi_r.polled.p50_us),
            hi_r.polled.p50_us / lo_r.polled.p50_us
        ));
        let bound = hi.memory.write_us + hi.memory.read_us;
        md.push(format!(
            "asn end to end at {}: p50 {} µs against one write plus one read of {} µs ({:.2}x; the claim is within 1.5x).",
            size(hi.payload_bytes),
            f(hi_r.polled_end_to_end.p50_us),
            f(bound),
            hi_r.polled_end_to_end.p50_us / bound
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_named_in_their_unit() {
        assert_eq!(size(1024), "1 KiB");
        assert_eq!(size(4 * MIB), "4 MiB");
        assert_eq!(size(1000), "1000 B");
    }

    #[test]
    fn large_payloads_send_fewer_grids_but_never_fewer_than_the_floor() {
        assert_eq!(messages_for(1024, 2000), 2000);
        assert_eq!(messages_for(4 * MIB, 2000), MIN_MESSAGES);
        assert_eq!(messages_for(MIB, 2000), 256);
        assert_eq!(messages_for(1024, 10), 10);
    }
}
