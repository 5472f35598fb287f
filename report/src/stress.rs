//! `stress.json`: what `asn stress` measured of N nodes on the wall clock.

use asn_runtime::LatencyHistogram;
use serde::{Deserialize, Serialize};

/// `stress.json`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StressReport {
    /// The layout of this file (`SCHEMA_VERSION`); a reader refuses another.
    pub schema_version: u32,
    pub nodes: usize,
    pub topology: String,
    pub stagger: bool,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub cycles: u64,
    /// Cycles the nodes missed (overran, or skipped), summed.
    pub deadline_misses: u64,
    pub stage_overruns: u64,
    pub cycle_ms: Percentiles,
    pub wakeup_lateness_ms: Percentiles,
    pub startup_s: f64,
    pub wall_s: f64,
    /// Percent of one core over the run proper (start-up excluded); the simulator's apart.
    pub cpu_percent: f64,
    pub sim_cpu_percent: f64,
    pub rss_mb_total: f64,
    pub rss_mb_per_node: f64,
    pub rss_peak_mb_max: f64,
    pub pss_mb_per_node: f64,
    pub private_mb_per_node: f64,
    pub shm_mb: f64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub bad_messages: u64,
    pub pk_spread: f64,
    pub crashed: Vec<String>,
    pub interrupted: bool,
    /// Processes that wrote no report.
    pub missing_reports: Vec<String>,
    /// Nodes that died, and what their deaths did to the others.
    pub faults: crate::summary::FaultTotals,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    pub fn of(h: &LatencyHistogram) -> Self {
        let s = h.summary();
        Self {
            p50: s.p50_us / 1000.0,
            p99: s.p99_us / 1000.0,
            p999: s.p999_us / 1000.0,
            max: s.max_us / 1000.0,
        }
    }
}
