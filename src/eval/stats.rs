//! The statistics of `asn eval`: means with their t interval, Kaplan–Meier estimates of a time to
//! detection that some runs never reach (censored at the run's end), and the paired bootstrap.

/// Two-sided 97.5% quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// Mean and the half-width of its 95% interval (Student's t); the half-width is NaN for one value.
pub fn mean_ci(v: &[f64]) -> (f64, f64) {
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = T975.get(n - 2).copied().unwrap_or(1.96);
    (m, t * (var / n as f64).sqrt())
}

/// The q-quantile (0..=1) of `v`, linearly interpolated; NaN when empty.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
}

/// A time to an event per run: `Some(t)` when it happened at t, `None` when the run ended at
/// `horizon` without it (censored).
pub struct KaplanMeier {
    /// The survival curve's steps: (time, probability the event has not happened by then).
    pub steps: Vec<(f64, f64)>,
    pub horizon: f64,
    pub events: usize,
    pub runs: usize,
}

impl KaplanMeier {
    pub fn new(times: &[Option<f64>], horizon: f64) -> Self {
        let mut events: Vec<f64> = times.iter().flatten().copied().filter(|t| *t <= horizon).collect();
        events.sort_by(f64::total_cmp);
        // With every censored run lasting to the horizon, those at risk before t are all runs
        // minus the events before t.
        let n = times.len();
        let mut steps = vec![(0.0, 1.0)];
        let (mut s, mut i) = (1.0, 0);
        while i < events.len() {
            let t = events[i];
            let d = events[i..].iter().take_while(|&&x| x == t).count();
            let at_risk = n - i;
            s *= 1.0 - d as f64 / at_risk as f64;
            steps.push((t, s));
            i += d;
        }
        Self {
            steps,
            horizon,
            events: events.len(),
            runs: n,
        }
    }

    /// The first time at which half the runs have had the event; None when fewer than half did.
    pub fn median(&self) -> Option<f64> {
        self.steps.iter().find(|(_, s)| *s <= 0.5).map(|(t, _)| *t)
    }

    /// The mean time to the event restricted to the horizon (the area under the survival curve):
    /// a run without the event counts as the whole horizon.
    pub fn restricted_mean(&self) -> f64 {
        let mut area = 0.0;
        for w in self.steps.windows(2) {
            area += w[0].1 * (w[1].0 - w[0].0);
        }
        let (t_last, s_last) = self.steps.last().copied().unwrap_or((0.0, 1.0));
        area + s_last * (self.horizon - t_last).max(0.0)
    }

    /// The share of runs with the event.
    pub fn rate(&self) -> f64 {
        if self.runs == 0 {
            f64::NAN
        } else {
            self.events as f64 / self.runs as f64
        }
    }
}

/// Resamples drawn by the paired bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// Mean of the paired differences `b − a` and its 95% percentile-bootstrap interval (resamples of
/// the pairs, from a fixed seed so that a table repeats).
pub fn paired_bootstrap(a: &[f64], b: &[f64]) -> (f64, f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let mut rng = asn_world::splitmix::SplitMix64(0x9E37_79B9_7F4A_7C15);
    let mut next = move || rng.next_u64();
    let n = d.len();
    let means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| d[(next() % n as u64) as usize]).sum::<f64>() / n as f64)
        .collect();
    (mean, quantile(&means, 0.025), quantile(&means, 0.975))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_t_interval_widens_for_few_values() {
        let (m, h) = mean_ci(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12);
        // sd 1, n 3, t 4.303.
        assert!((h - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        assert!(mean_ci(&[5.0]).1.is_nan());
    }

    #[test]
    fn kaplan_meier_counts_runs_that_never_detect_as_censored() {
        // Detections at 10, 20, 20; two runs never detect within 100 s.
        let km = KaplanMeier::new(&[Some(10.0), Some(20.0), None, Some(20.0), None], 100.0);
        assert_eq!(km.steps, vec![(0.0, 1.0), (10.0, 0.8), (20.0, 0.4)]);
        assert_eq!(km.median(), Some(20.0));
        assert!((km.rate() - 0.6).abs() < 1e-12);
        // 10 · 1 + 10 · 0.8 + 80 · 0.4.
        assert!((km.restricted_mean() - 50.0).abs() < 1e-9);
        // Fewer than half detect: no median.
        assert_eq!(KaplanMeier::new(&[Some(5.0), None, None], 60.0).median(), None);
    }

    #[test]
    fn the_paired_bootstrap_holds_the_mean_difference_and_repeats() {
        let a = [0.90, 0.92, 0.95, 0.91, 0.93];
        let b = [0.91, 0.94, 0.95, 0.93, 0.94];
        let (m, lo, hi) = paired_bootstrap(&a, &b);
        assert!((m - 0.012).abs() < 1e-9);
        assert!(lo <= m && m <= hi && lo >= 0.0 && hi <= 0.02, "{lo} {m} {hi}");
        assert_eq!(paired_bootstrap(&a, &b), (m, lo, hi));
        // The same values: no difference at all.
        assert_eq!(paired_bootstrap(&a, &a), (0.0, 0.0, 0.0));
    }

    #[test]
    fn quantiles_interpolate() {
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
