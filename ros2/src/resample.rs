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

/// Two returns of neighbouring rays closer than this are one surface and joined.
const JOIN_M: f64 = 0.15;

/// Why a scan cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScanError {
    #[error("it has no rays, or more than {MAX_RAYS}")]
    Rays,
    #[error("its angles or range limits are not finite, or the increment is zero")]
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
        if !finite.iter().all(|v| v.is_finite()) || self.increment_rad == 0.0 {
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
    // A return in the robot's frame, or None for no return (out of the laser's limits, inf, NaN).
    let point = |i: usize| -> Option<[f64; 2]> {
        let r = raw.ranges[i] as f64;
        if !(r.is_finite() && r >= raw.range_min_m && r <= raw.range_max_m) {
            return None;
        }
        let a = raw.angle_min_rad + i as f64 * raw.increment_rad;
        let (px, py) = (r * a.cos(), r * a.sin());
        Some([mount.x_m + c * px - s * py, mount.y_m + s * px + c * py])
    };
    let mut put = |p: [f64; 2]| {
        let d = p[0].hypot(p[1]);
        if d >= rmax {
            return;
        }
        let j = ((p[1].atan2(p[0]) - layout.angle_min_rad) / layout.increment_rad).round();
        if j >= 0.0 && (j as usize) < out.len() {
            let v = &mut out[j as usize];
            *v = v.min(d as f32);
        }
    };
    let mut last: Option<[f64; 2]> = None;
    for i in 0..raw.ranges.len() {
        let p = point(i);
        if let (Some(a), Some(b)) = (last, p) {
            let gap = (b[0] - a[0]).hypot(b[1] - a[1]);
            if gap < JOIN_M {
                // Enough points along the joint that no bin between the two bearings is skipped.
                let near = a[0].hypot(a[1]).min(b[0].hypot(b[1])).max(1e-3);
                let steps = ((gap / near) / layout.increment_rad).ceil().min(64.0) as usize;
                for k in 1..steps {
                    let t = k as f64 / steps as f64;
                    put([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
                }
            }
        }
        if let Some(p) = p {
            put(p);
        }
        last = p;
    }
}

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
                let want = 3.0 / a.cos();
                assert!((*r as f64 - want).abs() < 0.05, "beam {j}: {r} against {want}");
            }
        }
    }

    #[test]
    fn returns_out_of_range_are_no_return_and_bad_scans_are_refused() {
        let ranges = [f32::NAN, 0.01, 50.0, f32::INFINITY, 2.0];
        let mut out = [0.0f32; 5];
        assert_eq!(raw(&ranges, 5).check(), Ok(()));
        resample(&raw(&ranges, 5), Mounting::default(), &layout(5), &mut out);
        assert_eq!(out, [10.0, 10.0, 10.0, 10.0, 2.0]);
        assert_eq!(raw(&[], 5).check(), Err(ScanError::Rays));
        let zero = RawScan {
            increment_rad: 0.0,
            ..raw(&ranges, 5)
        };
        assert_eq!(zero.check(), Err(ScanError::Geometry));
    }
}
