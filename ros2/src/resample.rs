//! A robot's laser scan in the node's beam layout: every return moved from the laser's mounting to
//! the robot's centre, then binned by bearing, the nearest return of a bin kept. Neighbouring returns
//! of one surface are joined, so a scan coarser than the layout leaves no holes in a wall.

/// The beams a node expects: `beams` bearings from `angle_min_rad`, `increment_rad` apart, with
/// `range_max_m` meaning no return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamLayout {
    pub beams: usize,
    pub angle_min_rad: f64,
    pub increment_rad: f64,
    pub range_max_m: f64,
}

/// Where the laser sits on the robot: offset in metres and yaw in radians.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Mounting {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// A scan as the robot's laser gave it.
#[derive(Debug, Clone, Copy)]
pub struct RawScan<'a> {
    pub angle_min_rad: f64,
    pub increment_rad: f64,
    pub range_min_m: f64,
    pub range_max_m: f64,
    pub ranges: &'a [f32],
}

/// Most rays a scan may have (a 0.1 degree scanner over 360 degrees has 3600).
pub const MAX_RAYS: usize = 16_384;

/// Two returns of neighbouring rays are one surface, and joined, when they are closer than this plus
/// twice the rays' spacing at the nearer range (a wall seen at a slant spreads its returns apart; a
/// leg before a wall is metres from it).
const JOIN_M: f64 = 0.15;

/// Why a scan cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScanError {
    #[error("it has no rays, or more than {MAX_RAYS}")]
    Rays,
    #[error("its angles or range limits are not finite, the increment is zero, or range_min > range_max")]
    Geometry,
}

impl RawScan<'_> {
    /// A scan `resample` can take: some rays, not too many, finite angles and limits.
    pub fn check(&self) -> Result<(), ScanError> {
        if self.ranges.is_empty() || self.ranges.len() > MAX_RAYS {
            return Err(ScanError::Rays);
        }
        let finite = [
            self.angle_min_rad,
            self.increment_rad,
            self.range_min_m,
            self.range_max_m,
        ];
        if !finite.iter().all(|v| v.is_finite()) || self.increment_rad == 0.0 || self.range_min_m > self.range_max_m {
            return Err(ScanError::Geometry);
        }
        Ok(())
    }
}

/// Writes a scan that passed `RawScan::check` into `out` (`layout.beams` ranges), allocating nothing.
pub fn resample(raw: &RawScan, mount: Mounting, layout: &BeamLayout, out: &mut [f32]) {
    let rmax = layout.range_max_m;
    out.fill(rmax as f32);
    let (c, s) = (mount.yaw_rad.cos(), mount.yaw_rad.sin());
    // A return in the robot's frame, or None for no return (+inf, NaN, out of the laser's limits).
    // REP 117: -inf is something nearer than range_min, an obstacle.
    let point = |i: usize| -> Option<[f64; 2]> {
        let r = match raw.ranges[i] as f64 {
            r if r == f64::NEG_INFINITY => raw.range_min_m,
            r if r.is_finite() && r >= raw.range_min_m && r <= raw.range_max_m => r,
            _ => return None,
        };
        let a = raw.angle_min_rad + i as f64 * raw.increment_rad;
        let (px, py) = (r * a.cos(), r * a.sin());
        Some([mount.x_m + c * px - s * py, mount.y_m + s * px + c * py])
    };
    let bin = |p: [f64; 2]| ((p[1].atan2(p[0]) - layout.angle_min_rad) / layout.increment_rad).round();
    let mut put = |j: f64, d: f64| {
        if d < rmax && j >= 0.0 && (j as usize) < out.len() {
            let v = &mut out[j as usize];
            *v = v.min(d as f32);
        }
    };
    let mut last: Option<[f64; 2]> = None;
    for i in 0..raw.ranges.len() {
        let p = point(i);
        if let (Some(a), Some(b)) = (last, p) {
            let d = [b[0] - a[0], b[1] - a[1]];
            let near = a[0].hypot(a[1]).min(b[0].hypot(b[1])).max(1e-3);
            let (ja, jb) = (bin(a), bin(b));
            if d[0].hypot(d[1]) < JOIN_M + 2.0 * near * raw.increment_rad.abs() && (ja - jb).abs() <= MAX_JOINED_BINS {
                // Each bin strictly between the two gets where its beam crosses the joint.
                let (lo, hi) = (ja.min(jb) as i64, ja.max(jb) as i64);
                for j in lo + 1..hi {
                    let th = layout.angle_min_rad + j as f64 * layout.increment_rad;
                    let u = [th.cos(), th.sin()];
                    let ud = u[0] * d[1] - u[1] * d[0];
                    if ud.abs() > 1e-12 {
                        let s = (a[0] * d[1] - a[1] * d[0]) / ud;
                        let t = (a[0] * u[1] - a[1] * u[0]) / ud;
                        if s > 0.0 && (0.0..=1.0).contains(&t) {
                            put(j as f64, s);
                        }
                    }
                }
            }
        }
        if let Some(p) = p {
            put(bin(p), p[0].hypot(p[1]));
        }
        last = p;
    }
}

/// A joint spans at most this many bins (a scanner's wrap from +180 to -180 degrees is no joint).
const MAX_JOINED_BINS: f64 = 64.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(beams: usize) -> BeamLayout {
        BeamLayout {
            beams,
            angle_min_rad: -std::f64::consts::FRAC_PI_2,
            increment_rad: std::f64::consts::PI / (beams - 1) as f64,
            range_max_m: 10.0,
        }
    }

    /// Ranges from `origin` to the wall x = 3 (robot frame), for a laser of `n` rays over 180 degrees.
    fn wall_scan(n: usize, m: Mounting) -> Vec<f32> {
        (0..n)
            .map(|i| {
                let a = -std::f64::consts::FRAC_PI_2 + i as f64 * std::f64::consts::PI / (n - 1) as f64 + m.yaw_rad;
                let dx = a.cos();
                if dx <= 1e-9 {
                    return f32::INFINITY;
                }
                ((3.0 - m.x_m) / dx) as f32
            })
            .collect()
    }

    fn raw(ranges: &[f32], n: usize) -> RawScan<'_> {
        RawScan {
            angle_min_rad: -std::f64::consts::FRAC_PI_2,
            increment_rad: std::f64::consts::PI / (n - 1) as f64,
            range_min_m: 0.05,
            range_max_m: 30.0,
            ranges,
        }
    }

    #[test]
    fn the_same_layout_at_the_centre_is_the_scan_itself() {
        let ranges = [1.0f32, 2.0, 3.0, 4.0, 5.0];
        let mut out = [0.0f32; 5];
        resample(&raw(&ranges, 5), Mounting::default(), &layout(5), &mut out);
        assert_eq!(out, ranges);
    }

    #[test]
    fn a_wall_seen_by_a_coarse_offset_laser_is_where_it_is_from_the_centre() {
        let m = Mounting {
            x_m: 0.2,
            y_m: 0.0,
            yaw_rad: 0.1,
        };
        let n = 61;
        let ranges = wall_scan(n, m);
        let l = layout(181);
        let mut out = vec![0.0f32; 181];
        resample(&raw(&ranges, n), m, &l, &mut out);
        // Within 60 degrees of ahead every beam sees the wall x = 3 from the centre: no holes.
        for (j, r) in out.iter().enumerate() {
            let a = l.angle_min_rad + j as f64 * l.increment_rad;
            if a.abs() < 60f64.to_radians() {
                // A bin holds the nearest return within half an increment of its bearing.
                let h = 0.5 * l.increment_rad;
                let (near, far) = (3.0 / (a.abs() - h).max(0.0).cos(), 3.0 / (a.abs() + h).cos());
                let r = *r as f64;
                assert!(
                    r > near - 0.01 && r < far + 0.01,
                    "beam {j}: {r} outside [{near}, {far}]"
                );
            }
        }
    }

    #[test]
    fn returns_out_of_range_are_no_return_and_bad_scans_are_refused() {
        let ranges = [f32::NAN, 0.01, 50.0, f32::INFINITY, f32::NEG_INFINITY];
        let mut out = [0.0f32; 5];
        assert_eq!(raw(&ranges, 5).check(), Ok(()));
        resample(&raw(&ranges, 5), Mounting::default(), &layout(5), &mut out);
        // Too close (-inf) is an obstacle at the laser's minimum range.
        assert_eq!(out, [10.0, 10.0, 10.0, 10.0, 0.05]);
        let crossed = RawScan {
            range_min_m: 40.0,
            ..raw(&ranges, 5)
        };
        assert_eq!(crossed.check(), Err(ScanError::Geometry));
        assert_eq!(raw(&[], 5).check(), Err(ScanError::Rays));
        let zero = RawScan {
            increment_rad: 0.0,
            ..raw(&ranges, 5)
        };
        assert_eq!(zero.check(), Err(ScanError::Geometry));
    }
}
