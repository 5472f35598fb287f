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
    let noise = Normal::new(0.0, spec.noise_sigma_m.max(1e-12)).ok();
    let origin = [pose.x_m, pose.y_m];
    for (i, r) in out.iter_mut().enumerate().take(spec.beams) {
        let a = pose.heading_rad + spec.angle_min_rad() + i as f64 * spec.angle_increment_rad();
        let dir = [a.cos(), a.sin()];
        // Bodies first: the nearest one caps how far the ray has to be traced through the map.
        let nearest_body = circles
            .iter()
            .filter_map(|c| ray_circle(origin, dir, c.center, c.radius_m))
            .fold(spec.range_max_m, f64::min);
        let mut range = map.cast_free_dir(pose.x_m, pose.y_m, dir, nearest_body);
        if range < spec.range_max_m
            && let Some(n) = &noise
            && spec.noise_sigma_m > 0.0
        {
            range = (range + n.sample(rng)).clamp(0.0, spec.range_max_m - 1e-3);
        }
        *r = range as f32;
    }
}
