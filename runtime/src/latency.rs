//! Latency histograms over hdrhistogram: allocated once, recording never allocates.

use std::io::Write;
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

const MAX_NS: u64 = 60_000_000_000;

/// Durations up to 60 s at 3 significant digits, from 1 ns (`new`) or with steps of 512 ns below
/// 1 ms (`for_cycles`); values outside are clamped to 1 ns – 60 s.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    /// u32 counts: half the memory of u64, and 4 billion samples per bucket is over a century at 1 Hz.
    hist: Histogram<u32>,
}

/// The figures users read, in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Samples recorded; the other figures are 0 when there are none.
    pub count: u64,
    /// Smallest sample, µs.
    pub min_us: f64,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest sample, µs.
    pub max_us: f64,
    /// Arithmetic mean, µs.
    pub mean_us: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram, all its buckets allocated here so that recording never allocates.
    pub fn new() -> Self {
        Self::with_floor_ns(1)
    }

    /// For stage, cycle and wake-up times: steps of 512 ns below 1 ms (a value under 512 ns reads
    /// as 0.511 µs), 3 significant digits above. Its buckets take 70 KB against `new`'s 110 KB; a
    /// node keeps six of them.
    pub fn for_cycles() -> Self {
        Self::with_floor_ns(1000)
    }

    fn with_floor_ns(floor: u64) -> Self {
        // Bounds and precision fixed up front: every bucket exists, so `record` does not allocate.
        let hist = match Histogram::new_with_bounds(floor, MAX_NS, 3) {
            Ok(h) => h,
            Err(_) => unreachable!("constant histogram bounds are valid"),
        };
        Self { hist }
    }

    /// Adds one duration (clamped to 1 ns – 60 s).
    pub fn record(&mut self, d: Duration) {
        self.record_ns(d.as_nanos() as u64);
    }

    /// Adds one duration given in ns (clamped to 1 ns – 60 s).
    pub fn record_ns(&mut self, ns: u64) {
        self.hist.saturating_record(ns.clamp(1, MAX_NS));
    }

    /// Number of samples recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Adds every sample of `other` to this one.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        let _ = self.hist.add(&other.hist);
    }

    /// Count, percentiles, extremes and mean in µs; all 0 when empty.
    pub fn summary(&self) -> LatencySummary {
        let h = &self.hist;
        if h.is_empty() {
            return LatencySummary::default();
        }
        let us = |ns: u64| ns as f64 / 1000.0;
        LatencySummary {
            count: h.len(),
            min_us: us(h.min()),
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
            mean_us: h.mean() / 1000.0,
        }
    }

    /// Recorded values and their counts, for writing to disk and merging in another process.
    pub fn counts(&self) -> Vec<(u64, u64)> {
        self.hist
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), u64::from(v.count_at_value())))
            .collect()
    }

    /// Rebuilds a histogram from (value in ns, count) pairs as `counts` gives them; a count above
    /// `u32::MAX` is capped.
    pub fn from_counts(counts: &[(u64, u64)]) -> Self {
        let mut h = Self::new();
        for &(v, c) in counts {
            let _ = h
                .hist
                .record_n(v.clamp(1, MAX_NS), u32::try_from(c).unwrap_or(u32::MAX));
        }
        h
    }

    /// HdrHistogram's percentile-distribution text (what its plotter reads), values in microseconds.
    pub fn write_hgrm(&self, out: &mut impl Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        )?;
        let h = &self.hist;
        for q in h.iter_quantiles(5) {
            let p = q.quantile_iterated_to();
            let inv = if p < 1.0 { 1.0 / (1.0 - p) } else { f64::INFINITY };
            if inv.is_finite() {
                writeln!(
                    out,
                    "{:>12.3} {:>2.12} {:>10} {:>14.2}",
                    q.value_iterated_to() as f64 / 1000.0,
                    p,
                    (q.quantile() * h.len() as f64).round() as u64,
                    inv
                )?;
            } else {
                writeln!(
                    out,
                    "{:>12.3} {:>2.12} {:>10}",
                    q.value_iterated_to() as f64 / 1000.0,
                    p,
                    h.len()
                )?;
            }
        }
        writeln!(
            out,
            "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
            h.mean() / 1000.0,
            h.stdev() / 1000.0
        )?;
        writeln!(
            out,
            "#[Max     = {:>12.3}, Total count    = {:>12}]",
            h.max() as f64 / 1000.0,
            h.len()
        )?;
        writeln!(
            out,
            "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
            h.buckets(),
            h.distinct_values()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_and_merge() {
        let mut a = LatencyHistogram::new();
        for us in 1..=1000u64 {
            a.record(Duration::from_micros(us));
        }
        let s = a.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50_us - 500.0).abs() < 1.0, "{s:?}");
        assert!((s.p99_us - 990.0).abs() < 2.0);
        let b = LatencyHistogram::from_counts(&a.counts());
        assert_eq!(b.summary(), s);
        a.merge(&b);
        assert_eq!(a.len(), 2000);
        let mut text = Vec::new();
        assert!(a.write_hgrm(&mut text).is_ok());
        let text = String::from_utf8(text).unwrap_or_default();
        assert!(text.contains("Percentile") && text.contains("#[Max"));
    }

    #[test]
    fn cycle_histograms_keep_three_digits_above_a_millisecond_and_merge_into_fine_ones() {
        let mut all = LatencyHistogram::new();
        for ns in [3_000u64, 250_000, 1_000_000, 2_790_000, 40_000_000, 900_000_000] {
            let mut c = LatencyHistogram::for_cycles();
            c.record_ns(ns);
            let got = c.summary().max_us * 1000.0;
            let step = (ns as f64 * 1e-3).max(512.0);
            assert!((got - ns as f64).abs() <= step, "{ns} ns read back as {got}");
            all.merge(&c);
        }
        assert_eq!(all.len(), 6);
        assert!(LatencyHistogram::for_cycles().hist.distinct_values() < all.hist.distinct_values());
    }
}
