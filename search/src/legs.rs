//! Leg detection in a laser scan (paper Sec. 4.1): split the scan at range jumps, keep segments that
//! stand out from their background and fit a semicircle of leg size, and call a person a pair of such
//! legs close together.

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegDetectorConfig {
    /// A range jump larger than this separates two segments.
    pub jump_m: f64,
    pub min_points: usize,
    pub leg_radius_min_m: f64,
    pub leg_radius_max_m: f64,
    /// Largest chord of a leg segment.
    pub leg_width_max_m: f64,
    /// Largest RMS distance of the points from the fitted circle.
    pub fit_rms_max_m: f64,
    /// Two legs closer than this are one person.
    pub pair_distance_max_m: f64,
    /// Detections farther than this are ignored (the paper's 2 m).
    pub detection_range_m: f64,
}

impl Default for LegDetectorConfig {
    fn default() -> Self {
        Self {
            jump_m: 0.1,
            min_points: 3,
            leg_radius_min_m: 0.025,
            leg_radius_max_m: 0.09,
            leg_width_max_m: 0.25,
            fit_rms_max_m: 0.015,
            pair_distance_max_m: 0.55,
            detection_range_m: 2.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Centre in the sensor frame.
    pub x_m: f64,
    pub y_m: f64,
    pub radius_m: f64,
}

/// A person: the midpoint of two legs, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonDetection {
    pub x_m: f64,
    pub y_m: f64,
}

pub struct LegDetector {
    pub config: LegDetectorConfig,
    legs: Vec<Leg>,
    xs: Vec<f64>,
    ys: Vec<f64>,
}

impl LegDetector {
    pub fn new(config: LegDetectorConfig, max_beams: usize) -> Self {
        Self {
            config,
            legs: Vec::with_capacity(max_beams),
            xs: Vec::with_capacity(max_beams),
            ys: Vec::with_capacity(max_beams),
        }
    }

    pub fn legs(&self) -> &[Leg] {
        &self.legs
    }

    /// Finds the nearest person in a scan, if any. Never allocates beyond the capacity set at creation.
    pub fn detect(
        &mut self,
        ranges: &[f32],
        angle_min_rad: f64,
        angle_increment_rad: f64,
        range_max_m: f64,
    ) -> Option<PersonDetection> {
        self.detect_moving(ranges, angle_min_rad, angle_increment_rad, range_max_m, |_, _| false)
    }

    /// As `detect`, but a leg for which `is_static(x, y)` (sensor frame) holds is taken for mapped
    /// furniture and ignored: background rejection against the occupancy map.
    pub fn detect_moving(
        &mut self,
        ranges: &[f32],
        angle_min_rad: f64,
        angle_increment_rad: f64,
        range_max_m: f64,
        is_static: impl Fn(f64, f64) -> bool,
    ) -> Option<PersonDetection> {
        self.legs.clear();
        let cfg = self.config;
        let valid = |r: f32| r.is_finite() && (r as f64) < range_max_m - 1e-3 && r > 0.0;
        let n = ranges.len();
        let mut start = 0;
        while start < n {
            if !valid(ranges[start]) {
                start += 1;
                continue;
            }
            let mut end = start + 1;
            while end < n && valid(ranges[end]) && (ranges[end] - ranges[end - 1]).abs() as f64 <= cfg.jump_m {
                end += 1;
            }
            // Segment [start, end): cut off from both neighbours by a jump, and in front of the background
            // on at least one side (the other side may be the person's other, nearer leg).
            let jump = cfg.jump_m as f32;
            let cut = |k: usize, inner: usize| !valid(ranges[k]) || (ranges[k] - ranges[inner]).abs() > jump;
            let farther = |k: usize, inner: usize| !valid(ranges[k]) || ranges[k] > ranges[inner] + jump;
            // A segment cut by the edge of the field of view may be a slice of anything.
            let inside = start > 0 && end < n;
            let stands_out = inside
                && cut(start - 1, start)
                && cut(end, end - 1)
                && (farther(start - 1, start) || farther(end, end - 1));
            if end - start >= cfg.min_points
                && stands_out
                && let Some(leg) = self.fit_leg(ranges, start, end, angle_min_rad, angle_increment_rad)
                && !is_static(leg.x_m, leg.y_m)
            {
                self.legs.push(leg);
            }
            start = end;
        }
        let mut best: Option<(f64, PersonDetection)> = None;
        for (i, a) in self.legs.iter().enumerate() {
            for b in &self.legs[i + 1..] {
                if (a.x_m - b.x_m).hypot(a.y_m - b.y_m) > cfg.pair_distance_max_m {
                    continue;
                }
                let p = PersonDetection {
                    x_m: 0.5 * (a.x_m + b.x_m),
                    y_m: 0.5 * (a.y_m + b.y_m),
                };
                let r = p.x_m.hypot(p.y_m);
                if r <= cfg.detection_range_m && best.is_none_or(|(br, _)| r < br) {
                    best = Some((r, p));
                }
            }
        }
        best.map(|(_, p)| p)
    }

    fn fit_leg(&mut self, ranges: &[f32], start: usize, end: usize, a0: f64, da: f64) -> Option<Leg> {
        let cfg = self.config;
        self.xs.clear();
        self.ys.clear();
        for (k, &r) in ranges[start..end].iter().enumerate() {
            let a = a0 + (start + k) as f64 * da;
            self.xs.push(r as f64 * a.cos());
            self.ys.push(r as f64 * a.sin());
        }
        let m = self.xs.len();
        let width = (self.xs[0] - self.xs[m - 1]).hypot(self.ys[0] - self.ys[m - 1]);
        if width > cfg.leg_width_max_m {
            return None;
        }
        let (cx, cy, radius) = fit_circle(&self.xs, &self.ys)?;
        if !(cfg.leg_radius_min_m..=cfg.leg_radius_max_m).contains(&radius) {
            return None;
        }
        // A leg bulges toward the sensor: its centre lies behind the points.
        let mean_range = self.xs.iter().zip(&self.ys).map(|(x, y)| x.hypot(*y)).sum::<f64>() / m as f64;
        if cx.hypot(cy) <= mean_range {
            return None;
        }
        // Semicircle: the chord spans about the diameter and the arc bulges about one radius toward
        // the sensor. Slices of a larger body (a robot behind a door frame) and flat faces fail this.
        let (ex, ey) = (self.xs[m - 1] - self.xs[0], self.ys[m - 1] - self.ys[0]);
        let bulge = self
            .xs
            .iter()
            .zip(&self.ys)
            .map(|(x, y)| ((x - self.xs[0]) * ey - (y - self.ys[0]) * ex).abs() / width.max(1e-9))
            .fold(0.0, f64::max);
        if width < 1.0 * radius || bulge < 0.2 * radius {
            return None;
        }
        // A leg faces the sensor: its nearest point lies inside the segment, not at an end.
        let nearest = ranges[start..end]
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        if nearest == 0 || nearest + 1 == m {
            return None;
        }
        // A whole leg at this range covers about 2r/(range·Δθ) beams; a sliver of a larger body fewer.
        let expected = 2.0 * radius / (cx.hypot(cy) * da.abs()).max(1e-9);
        if (m as f64) < 0.6 * expected {
            return None;
        }
        let rms = (self
            .xs
            .iter()
            .zip(&self.ys)
            .map(|(x, y)| ((x - cx).hypot(y - cy) - radius).powi(2))
            .sum::<f64>()
            / m as f64)
            .sqrt();
        (rms <= cfg.fit_rms_max_m).then_some(Leg {
            x_m: cx,
            y_m: cy,
            radius_m: radius,
        })
    }
}

/// Algebraic (Kåsa) least-squares circle: solves x² + y² + D x + E y + F = 0 through the centroid.
fn fit_circle(xs: &[f64], ys: &[f64]) -> Option<(f64, f64, f64)> {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let (mut suu, mut svv, mut suv, mut suuu, mut svvv, mut suvv, mut svuu) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in xs.iter().zip(ys) {
        let (u, v) = (x - mx, y - my);
        suu += u * u;
        svv += v * v;
        suv += u * v;
        suuu += u * u * u;
        svvv += v * v * v;
        suvv += u * v * v;
        svuu += v * u * u;
    }
    let a = nalgebra::Matrix2::new(suu, suv, suv, svv);
    let b = nalgebra::Vector2::new(0.5 * (suuu + suvv), 0.5 * (svvv + svuu));
    let c = a.lu().solve(&b)?;
    let r = (c.x * c.x + c.y * c.y + (suu + svv) / n).sqrt();
    r.is_finite().then_some((c.x + mx, c.y + my, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic scan of circles in front of a wall 4 m away.
    fn scan(circles: &[([f64; 2], f64)]) -> Vec<f32> {
        (0..181)
            .map(|i| {
                let a = (-90.0 + i as f64).to_radians();
                let d = [a.cos(), a.sin()];
                let mut r = 4.0 / a.cos().abs().max(1e-3);
                r = r.min(10.0);
                for &(c, rad) in circles {
                    if let Some(t) = asn_world::raycast::ray_circle([0.0, 0.0], d, c, rad) {
                        r = r.min(t);
                    }
                }
                r as f32
            })
            .collect()
    }

    fn detect(ranges: &[f32]) -> Option<PersonDetection> {
        LegDetector::new(LegDetectorConfig::default(), 181).detect(ranges, -90f64.to_radians(), 1f64.to_radians(), 10.0)
    }

    #[test]
    fn a_pair_of_legs_is_a_person() {
        let s = scan(&[([1.2, 0.15], 0.06), ([1.2, -0.15], 0.06)]);
        let p = detect(&s).unwrap_or_else(|| panic!("no detection"));
        assert!((p.x_m - 1.2).abs() < 0.08 && p.y_m.abs() < 0.05, "{p:?}");
    }

    #[test]
    fn one_leg_a_robot_or_a_far_person_is_not() {
        assert!(detect(&scan(&[([1.2, 0.15], 0.06)])).is_none());
        assert!(detect(&scan(&[([1.5, 0.0], 0.25)])).is_none(), "robot");
        assert!(
            detect(&scan(&[([2.8, 0.15], 0.06), ([2.8, -0.15], 0.06)])).is_none(),
            "beyond 2 m"
        );
        assert!(detect(&scan(&[])).is_none(), "wall only");
    }
}
