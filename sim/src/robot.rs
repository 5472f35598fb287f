//! Unicycle robots (eq. 12–14) with reactive obstacle avoidance on the robot side, in the spirit of
//! the paper's modified VFH: follow the commanded arc while it is clear; otherwise slow down near
//! obstacles and steer toward the more open side.

use asn_world::Pose2;
use asn_world::raycast::ray_circle;

use crate::laser::Circle;
use crate::person::body_fits;

/// Contacts a robot made, counted once each (from the sub-step it began until it moved freely again).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contacts {
    pub robot_robot: u64,
    pub robot_wall: u64,
    pub robot_person: u64,
}

impl Contacts {
    pub fn add(&mut self, o: &Contacts) {
        self.robot_robot += o.robot_robot;
        self.robot_wall += o.robot_wall;
        self.robot_person += o.robot_person;
    }

    pub fn total(&self) -> u64 {
        self.robot_robot + self.robot_wall + self.robot_person
    }
}

/// What a robot touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Touch {
    Wall,
    Robot,
    Person,
}

#[derive(Debug, Clone)]
pub struct SimRobot {
    pub name: String,
    pub pose: Pose2,
    pub speed_m_s: f64,
    pub radius_m: f64,
    pub max_rate_rad_s: f64,
    /// The heading rate in force and how many cycles it has been held without a fresh command.
    pub command_rad_s: f64,
    /// The speed commanded, up to the platform's (0: stand still).
    pub command_speed_m_s: f64,
    pub command_age: u32,
    pub missed_commands: u64,
    pub contacts: Contacts,
    /// The contact in progress, if any.
    touching: Option<Touch>,
    /// Turn direction of the avoidance manoeuvre in progress (+1 left, −1 right).
    avoid_side: Option<f64>,
}

/// Rays the avoidance looks along: a half-circle ahead of the robot.
const FAN_RAYS: usize = 37;
/// Extra clearance kept around the body while driving.
const MARGIN_M: f64 = 0.05;
/// How far the avoidance looks along each ray.
const CLEARANCE_MAX_M: f64 = 2.5;

impl SimRobot {
    pub fn new(name: &str, pose: Pose2, speed_m_s: f64, radius_m: f64, max_rate_rad_s: f64) -> Self {
        Self {
            name: name.into(),
            pose,
            speed_m_s,
            radius_m,
            max_rate_rad_s,
            command_rad_s: 0.0,
            command_speed_m_s: speed_m_s,
            command_age: 0,
            missed_commands: 0,
            contacts: Contacts::default(),
            touching: None,
            avoid_side: None,
        }
    }

    pub fn body(&self) -> Circle {
        Circle {
            center: [self.pose.x_m, self.pose.y_m],
            radius_m: self.radius_m,
        }
    }

    /// How far from its start centre this cycle's avoidance rays and moves can reach.
    pub fn reach_m(&self, dt_s: f64) -> f64 {
        CLEARANCE_MAX_M + self.speed_m_s.abs() * dt_s + self.radius_m + MARGIN_M
    }

    /// A fresh command for this cycle, or none: the last one is held one cycle, then the robot stops turning and waits.
    /// Takes this cycle's command (heading rate, speed), if one came.
    pub fn command(&mut self, fresh: Option<(f64, f64)>) {
        match fresh {
            Some((u, v)) => {
                self.command_rad_s = u.clamp(-self.max_rate_rad_s, self.max_rate_rad_s);
                self.command_speed_m_s = v.clamp(0.0, self.speed_m_s);
                self.command_age = 0;
            }
            None => {
                self.command_age += 1;
                self.missed_commands += 1;
            }
        }
    }

    /// Clearance along a direction (robot frame angle) to the map and the other bodies.
    fn clearance(&self, map: &asn_world::OccupancyMap, others: &[Circle], angle: f64, max: f64) -> f64 {
        let a = self.pose.heading_rad + angle;
        let (origin, dir) = ([self.pose.x_m, self.pose.y_m], [a.cos(), a.sin()]);
        // Bodies first: the nearest one caps how far the ray has to be traced through the map.
        let nearest_body = others
            .iter()
            .filter_map(|o| ray_circle(origin, dir, o.center, o.radius_m + self.radius_m))
            .map(|t| t + self.radius_m)
            .fold(max, f64::min);
        map.cast_free_dir(self.pose.x_m, self.pose.y_m, dir, nearest_body)
    }

    /// How far the body can drive straight ahead before touching, and how open each side is.
    fn free_travel(&self, map: &asn_world::OccupancyMap, others: &[Circle]) -> (f64, f64, f64) {
        let r = self.radius_m + MARGIN_M;
        let (mut ahead, mut left, mut right) = (f64::INFINITY, 0.0, 0.0);
        for i in 0..FAN_RAYS {
            let ang = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / (FAN_RAYS - 1) as f64;
            let d = self.clearance(map, others, ang, CLEARANCE_MAX_M);
            let lateral = d * ang.sin();
            if lateral.abs() < r && ang.cos() > 0.0 {
                ahead = ahead.min((d * ang.cos() - (r * r - lateral * lateral).sqrt()).max(0.0));
            }
            if ang > 0.0 {
                left += d;
            } else if ang < 0.0 {
                right += d;
            }
        }
        (ahead, left, right)
    }

    /// Advances one cycle of `dt_s` in sub-steps. `others` are the other bodies near it: the first
    /// `robots` of them other robots, the rest the person's legs.
    pub fn step(&mut self, map: &asn_world::OccupancyMap, others: &[Circle], robots: usize, dt_s: f64) {
        if self.command_age > 1 || self.command_speed_m_s <= 0.0 {
            // No command for more than one cycle, or told to stop: stand still until the node speaks.
            return;
        }
        let speed = self.speed_m_s.min(self.command_speed_m_s);
        let sub = 10;
        let h = dt_s / sub as f64;
        // Distances are free travel of the body's edge along the arc's chord.
        let (slow_m, stop_m) = (0.45, 0.04);
        for _ in 0..sub {
            // The node commands arcs it found clear: follow one while it stays clear, and step in only
            // when it does not (a teammate in the way, a corner cut closer than planned).
            if self.arc_free(map, others, slow_m) >= slow_m {
                self.avoid_side = None;
                let next = self.pose.advance_arc(speed, self.command_rad_s, h);
                if self.fits(map, others, &next) {
                    self.pose = next;
                    self.touching = None;
                    continue;
                }
            }
            let (ahead, left, right) = self.free_travel(map, others);
            let v = speed * ((ahead - stop_m) / (slow_m - stop_m)).clamp(0.0, 1.0);
            let mut u = self.command_rad_s;
            if ahead < slow_m {
                // Keep the side chosen when the manoeuvre began: re-deciding each step dithers in corners.
                let side = *self.avoid_side.get_or_insert(if left >= right { 1.0 } else { -1.0 });
                let away = side * self.max_rate_rad_s;
                let urgency = ((slow_m - ahead) / (slow_m - stop_m)).clamp(0.0, 1.0);
                u = (1.0 - urgency) * u + urgency * away;
            } else {
                self.avoid_side = None;
            }
            let next = self.pose.advance_arc(v, u, h);
            if self.fits(map, others, &next) {
                self.pose = next;
                self.touching = None;
            } else {
                // Would touch: turn in place instead, and count the contact once.
                let touch = self.touched(map, others, robots, &next);
                if self.touching != Some(touch) {
                    match touch {
                        Touch::Wall => self.contacts.robot_wall += 1,
                        Touch::Robot => self.contacts.robot_robot += 1,
                        Touch::Person => self.contacts.robot_person += 1,
                    }
                    self.touching = Some(touch);
                }
                self.pose = self.pose.advance_arc(0.0, u, h);
            }
        }
    }

    /// How far the body, grown by the margin, can follow the commanded arc, up to `max_m`.
    fn arc_free(&self, map: &asn_world::OccupancyMap, others: &[Circle], max_m: f64) -> f64 {
        let r = self.radius_m + MARGIN_M;
        let step = 0.05;
        let v = self.speed_m_s.min(self.command_speed_m_s).max(1e-6);
        let mut s = step;
        while s <= max_m + 1e-9 {
            let p = self.pose.advance_arc(v, self.command_rad_s, s / v);
            if !Self::fits_as(map, others, &p, r) {
                return s - step;
            }
            s += step;
        }
        max_m
    }

    /// What a body at `p` would touch (the map first).
    fn touched(&self, map: &asn_world::OccupancyMap, others: &[Circle], robots: usize, p: &Pose2) -> Touch {
        if !body_fits(map, p.x_m, p.y_m, self.radius_m) {
            return Touch::Wall;
        }
        let hit = others
            .iter()
            .position(|o| within(o.center[0] - p.x_m, o.center[1] - p.y_m, o.radius_m + self.radius_m));
        match hit {
            Some(i) if i >= robots => Touch::Person,
            _ => Touch::Robot,
        }
    }

    fn fits(&self, map: &asn_world::OccupancyMap, others: &[Circle], p: &Pose2) -> bool {
        Self::fits_as(map, others, p, self.radius_m)
    }

    /// Whether a body of `radius_m` at `p` clears the map and every other body.
    fn fits_as(map: &asn_world::OccupancyMap, others: &[Circle], p: &Pose2, radius_m: f64) -> bool {
        body_fits(map, p.x_m, p.y_m, radius_m)
            && others
                .iter()
                .all(|o| !within(o.center[0] - p.x_m, o.center[1] - p.y_m, o.radius_m + radius_m))
    }
}

/// Relative width of the band around `r` inside which `within` asks `hypot`: far wider than the
/// rounding of `dx² + dy²` (a few 1e-16) and of `hypot` (below one ulp).
const HYPOT_BAND: f64 = 1e-9;

/// `dx.hypot(dy) <= r`, the same answer for every input, with `hypot` (a sixth of a thousand-robot
/// simulator's time) called only within a hair of the edge.
pub(crate) fn within(dx: f64, dy: f64, r: f64) -> bool {
    let (d2, r2) = (dx * dx + dy * dy, r * r);
    // Squares near underflow lose their relative precision, a negative r squares to a positive,
    // and one that overflows compares with nothing: those go to hypot.
    if r > 0.0 && r2 > 1e-200 && r2.is_finite() {
        if d2 > r2 * (1.0 + HYPOT_BAND) {
            return false;
        }
        if d2 < r2 * (1.0 - HYPOT_BAND) {
            return true;
        }
    }
    dx.hypot(dy) <= r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_answers_as_hypot_does() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let r = 0.4;
        for _ in 0..200_000 {
            // Mostly on the circle's edge, to within a few ulps, where the answers could part.
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let d = r * (1.0 + rng.random_range(-4.0..4.0) * f64::EPSILON);
            let (dx, dy) = (d * a.cos(), d * a.sin());
            assert_eq!(within(dx, dy, r), dx.hypot(dy) <= r, "{dx:e} {dy:e}");
            let (fx, fy) = (rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            assert_eq!(within(fx, fy, r), fx.hypot(fy) <= r, "{fx:e} {fy:e}");
        }
        for (dx, dy, r) in [
            (f64::NAN, 0.0, 1.0),
            (f64::INFINITY, 0.0, 1.0),
            (1e-170, 0.0, 1e-170),
            (1e-200, 1e-200, 0.5),
            (0.0, 0.0, 0.0),
            (3.0, 4.0, 5.0),
            (0.1, 0.1, -0.5),
            (1e200, 1e200, 1e300),
        ] {
            assert_eq!(within(dx, dy, r), dx.hypot(dy) <= r, "{dx:e} {dy:e} {r:e}");
        }
    }

    #[test]
    fn a_contact_is_told_apart_by_what_was_touched() {
        let map = asn_world::acfr::draw();
        let r = SimRobot::new("r", Pose2::new(8.0, 7.0, 0.0), 0.15, 0.25, 1.0);
        let others = [
            Circle {
                center: [8.6, 7.0],
                radius_m: 0.25,
            },
            Circle {
                center: [7.6, 7.0],
                radius_m: 0.06,
            },
        ];
        assert_eq!(r.touched(&map, &others, 1, &Pose2::new(8.2, 7.0, 0.0)), Touch::Robot);
        assert_eq!(r.touched(&map, &others, 1, &Pose2::new(7.8, 7.0, 0.0)), Touch::Person);
        // The corridor's wall at y = 8 m.
        assert_eq!(r.touched(&map, &others, 1, &Pose2::new(8.0, 7.85, 0.0)), Touch::Wall);
    }
}
