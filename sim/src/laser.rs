//! The laser: exact ray casting on the occupancy map, plus circles (legs, other robots) the beams hit.

use asn_world::raycast::ray_circle;
use asn_world::{OccupancyMap, Pose2};
use rand::Rng;
use rand_distr::{Distribution, Normal};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserSpec {
    pub beams: usize,
    pub fov_rad: f64,
    pub range_max_m: f64,
    pub noise_sigma_m: f64,
}

impl LaserSpec {
    pub fn angle_min_rad(&self) -> f64 {
        -0.5 * self.fov_rad
    }

    pub fn angle_increment_rad(&self) -> f64 {
        self.fov_rad / (self.beams - 1) as f64
    }
}

/// A circle the beams can hit, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub center: [f64; 2],
    pub radius_m: f64,
}

/// Fills `out` (one range per beam) for a sensor at `pose`; `circles` are other bodies in the world.
pub fn scan(
    map: &OccupancyMap,
    spec: &LaserSpec,
    pose: &Pose2,
    circles: &[Circle],
    rng: &mut impl Rng,
    out: &mut [f32],
) {
    Scanner::default().scan(map, spec, pose, circles, rng, out);
}

/// `scan` with its per-beam buffers kept, for a simulator that scans every robot every cycle.
#[derive(Debug, Default)]
pub struct Scanner {
    /// Per beam: unit direction and the distance to the nearest body along it.
    beams: Vec<([f64; 2], f64)>,
    /// The ranges before noise.
    exact: Vec<f64>,
}

impl Scanner {
    /// The ranges without noise (`cast`), then the noise drawn beam by beam (`add_noise`).
    pub fn scan(
        &mut self,
        map: &OccupancyMap,
        spec: &LaserSpec,
        pose: &Pose2,
        circles: &[Circle],
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        let mut exact = std::mem::take(&mut self.exact);
        self.cast(map, spec, pose, circles, out.len(), &mut exact);
        add_noise(spec, &exact, rng, out);
        self.exact = exact;
    }

    /// The exact range of each of the first `beams` beams (at most `spec.beams`) into `exact`: no
    /// randomness, so robots can be cast in any order or side by side.
    pub fn cast(
        &mut self,
        map: &OccupancyMap,
        spec: &LaserSpec,
        pose: &Pose2,
        circles: &[Circle],
        beams: usize,
        exact: &mut Vec<f64>,
    ) {
        let n = spec.beams.min(beams);
        let (a0, inc) = (pose.heading_rad + spec.angle_min_rad(), spec.angle_increment_rad());
        self.beams.clear();
        self.beams.extend((0..n).map(|i| {
            let a = a0 + i as f64 * inc;
            ([a.cos(), a.sin()], spec.range_max_m)
        }));
        let origin = [pose.x_m, pose.y_m];
        // Each body is tried only on the beams whose bearing falls within its angular extent (plus a
        // beam either side for rounding): a crowd costs beams per body, not beams times bodies.
        for c in circles {
            let (vx, vy) = (c.center[0] - origin[0], c.center[1] - origin[1]);
            let d = vx.hypot(vy);
            let mut hit = |lo: i64, hi: i64| {
                let (lo, hi) = (lo.clamp(0, n as i64) as usize, (hi + 1).clamp(0, n as i64) as usize);
                for (dir, nearest) in self.beams[lo..hi.max(lo)].iter_mut() {
                    if let Some(t) = ray_circle(origin, *dir, c.center, c.radius_m) {
                        *nearest = nearest.min(t);
                    }
                }
            };
            if d <= c.radius_m || n < 2 {
                hit(0, n as i64);
                continue;
            }
            let half = (c.radius_m / d).asin();
            let rel = (vy.atan2(vx) - a0).rem_euclid(std::f64::consts::TAU);
            let (lo, hi) = (
                ((rel - half) / inc).floor() as i64 - 1,
                ((rel + half) / inc).ceil() as i64 + 1,
            );
            // The extent may wrap past the first beam's bearing.
            let wrap = (std::f64::consts::TAU / inc).round() as i64;
            if lo < 0 {
                hit(lo + wrap, hi + wrap);
            }
            if hi >= wrap {
                hit(lo - wrap, hi - wrap);
            }
            hit(lo, hi);
        }
        // The nearest body caps how far the ray has to be traced through the map.
        exact.clear();
        exact.extend(
            self.beams
                .iter()
                .map(|&(dir, nearest_body)| map.cast_free_dir(pose.x_m, pose.y_m, dir, nearest_body)),
        );
    }
}

/// The measured ranges: `exact` with noise on every beam that hit something, drawn in beam order.
pub fn add_noise(spec: &LaserSpec, exact: &[f64], rng: &mut impl Rng, out: &mut [f32]) {
    let noise = Normal::new(0.0, spec.noise_sigma_m.max(1e-12)).ok();
    for (r, &exact) in out.iter_mut().zip(exact) {
        let mut range = exact;
        if range < spec.range_max_m
            && let Some(n) = &noise
            && spec.noise_sigma_m > 0.0
        {
            range = (range + n.sample(rng)).clamp(0.0, spec.range_max_m - 1e-3);
        }
        *r = range as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Every body on every beam, no culling: what `Scanner` must reproduce.
    fn brute(map: &OccupancyMap, spec: &LaserSpec, pose: &Pose2, circles: &[Circle]) -> Vec<f32> {
        (0..spec.beams)
            .map(|i| {
                let a = pose.heading_rad + spec.angle_min_rad() + i as f64 * spec.angle_increment_rad();
                let dir = [a.cos(), a.sin()];
                let wall = map.cast_free_dir(pose.x_m, pose.y_m, dir, spec.range_max_m);
                circles
                    .iter()
                    .filter_map(|c| ray_circle([pose.x_m, pose.y_m], dir, c.center, c.radius_m))
                    .fold(wall, f64::min) as f32
            })
            .collect()
    }

    #[test]
    fn culling_bodies_by_bearing_changes_no_range() {
        let map = asn_world::acfr::draw();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut scanner = Scanner::default();
        for (k, fov_deg) in [180.0f64, 270.0, 360.0].into_iter().cycle().take(300).enumerate() {
            let spec = LaserSpec {
                beams: 181,
                fov_rad: fov_deg.to_radians(),
                range_max_m: 10.0,
                noise_sigma_m: 0.0,
            };
            let pose = Pose2::new(
                rng.random_range(0.5..15.5),
                rng.random_range(0.5..13.5),
                rng.random_range(-4.0..4.0),
            );
            // A crowd around the sensor, some bodies touching it and one enclosing it now and then.
            let circles: Vec<Circle> = (0..40)
                .map(|_| Circle {
                    center: [
                        pose.x_m + rng.random_range(-4.0..4.0),
                        pose.y_m + rng.random_range(-4.0..4.0),
                    ],
                    radius_m: rng.random_range(0.05..0.4),
                })
                .chain((k % 17 == 0).then_some(Circle {
                    center: [pose.x_m + 0.1, pose.y_m],
                    radius_m: 0.3,
                }))
                .collect();
            let mut out = vec![0.0f32; 181];
            scanner.scan(&map, &spec, &pose, &circles, &mut rng, &mut out);
            assert_eq!(out, brute(&map, &spec, &pose, &circles), "pose {pose:?}, fov {fov_deg}");
        }
    }
}
