//! `asn bench transport`'s JSON: one-way latency and CPU per grid of each transport.

use asn_runtime::LatencyHistogram;
use serde::{Deserialize, Serialize};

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
    pub fn of(h: &LatencyHistogram) -> Self {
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
/// `polled` and `woken` are transport only: from the written sample's hand-over to the reader holding
/// it. The `_end_to_end` pair runs from the sender's first byte written to the reader's last byte read.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransportRow {
    pub polled: Latency,
    pub woken: Latency,
    pub cpu_us_per_grid: f64,
    pub polled_end_to_end: Latency,
    pub woken_end_to_end: Latency,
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
    /// The layout of this file (`SCHEMA_VERSION`); a reader refuses another.
    pub schema_version: u32,
    pub payload_bytes: usize,
    /// Absent when `--only` left it out.
    pub asn: Option<TransportRow>,
    pub iceoryx2: Option<TransportRow>,
    /// asn's typed topics over Zenoh (TCP on loopback), as the links between robots' hosts.
    pub zenoh: Option<TransportRow>,
    /// The zenoh crate alone, the same payload, peers and settings: Zenoh's own share of `zenoh`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_raw: Option<TransportRow>,
    pub tcp: Option<TransportRow>,
    /// asn over Zenoh between two network namespaces (veths and a bridge): TCP, TLS, UDP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_netns_tcp: Option<TransportRow>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_netns_tls: Option<TransportRow>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_netns_udp: Option<TransportRow>,
    pub wakeup_lateness: WakeupLateness,
    /// One entry per `--payload` size; absent without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_sweep: Option<Vec<SweepEntry>>,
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

/// One payload size: every transport measured, and the memory bound.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepEntry {
    pub payload_bytes: usize,
    pub messages: usize,
    pub asn: Option<TransportRow>,
    pub iceoryx2: Option<TransportRow>,
    pub zenoh: Option<TransportRow>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_raw: Option<TransportRow>,
    pub tcp: Option<TransportRow>,
    pub memory: MemoryCost,
}

/// One write of the payload (a copy from another buffer, as the sender does) and one read of it (as
/// the receiver does), median of many, and the bandwidths they give.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemoryCost {
    pub write_us: f64,
    pub read_us: f64,
    pub write_gb_s: f64,
    pub read_gb_s: f64,
}
