//! The lost person: a random walk constrained by walls (the filter's own model), or a wanderer that
//! walks room to room along free space with pauses (a model mismatch, as with a real person).

use std::collections::VecDeque;

use asn_world::OccupancyMap;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::laser::Circle;

pub const LEG_RADIUS_M: f64 = 0.06;
const LEG_SPREAD_M: f64 = 0.3;
/// Clearance the person keeps from walls (their body is wider than their legs).
const BODY_RADIUS_M: f64 = 0.2;
/// How far a person keeps from a robot's body when it can.
const PERSONAL_SPACE_M: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    RandomWalk { sigma_m_s: f64 },
    Wanderer,
}

#[derive(Debug, Clone)]
pub struct Person {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub motion: Motion,
    pub speed_max_m_s: f64,
    gait_phase: f64,
    path: VecDeque<[f64; 2]>,
    pause_s: f64,
}

/// Whether a body of `radius` at (x, y) stays in free cells.
pub fn body_fits(map: &OccupancyMap, x: f64, y: f64, radius: f64) -> bool {
    map.disc_is_free(x, y, radius)
}

impl Person {
    pub fn new(x_m: f64, y_m: f64, motion: Motion, speed_max_m_s: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad: 0.0,
            motion,
            speed_max_m_s,
            gait_phase: 0.0,
            path: VecDeque::new(),
            pause_s: 0.0,
        }
    }

    pub fn fits(map: &OccupancyMap, x: f64, y: f64) -> bool {
        body_fits(map, x, y, BODY_RADIUS_M)
    }

    /// The two legs as circles, apart across the walking direction and swinging with the gait.
    pub fn legs(&self) -> [Circle; 2] {
        let (c, s) = (self.heading_rad.cos(), self.heading_rad.sin());
        let swing = 0.12 * self.gait_phase.sin();
        let side = 0.5 * LEG_SPREAD_M;
        [1.0, -1.0].map(|k| Circle {
            center: [
                self.x_m - s * side * k + c * swing * k,
                self.y_m + c * side * k + s * swing * k,
            ],
            radius_m: LEG_RADIUS_M,
        })
    }

    /// Moves for `dt_s` in sub-steps; never enters blocked space, nor comes closer to a robot body
    /// of `robots` it already touches (a robot may drive into a person standing still).
    pub fn step(&mut self, map: &OccupancyMap, robots: &[Circle], dt_s: f64, rng: &mut impl Rng) {
        let (vx, vy) = match self.motion {
            Motion::RandomWalk { sigma_m_s } => {
                let n = Normal::new(0.0, sigma_m_s).unwrap_or_else(|_| unreachable!("sigma validated > 0"));
                (n.sample(rng), n.sample(rng))
            }
            Motion::Wanderer => self.wander_velocity(map, dt_s, rng),
        };
        let speed = vx.hypot(vy);
        let scale = if speed > self.speed_max_m_s {
            self.speed_max_m_s / speed
        } else {
            1.0
        };
        let (vx, vy) = (vx * scale, vy * scale);
        if speed > 1e-3 {
            self.heading_rad = vy.atan2(vx);
        }
        let sub = 10;
        let h = dt_s / sub as f64;
        for _ in 0..sub {
            let (x, y) = (self.x_m, self.y_m);
            let clear = |nx: f64, ny: f64| {
                Self::fits(map, nx, ny)
                    && robots.iter().all(|r| {
                        let d = |px: f64, py: f64| (r.center[0] - px).hypot(r.center[1] - py);
                        d(nx, ny) > r.radius_m + BODY_RADIUS_M + PERSONAL_SPACE_M || d(nx, ny) >= d(x, y)
                    })
            };
            let (nx, ny) = (x + vx * h, y + vy * h);
            if clear(nx, ny) {
                (self.x_m, self.y_m) = (nx, ny);
            } else if clear(nx, y) {
                self.x_m = nx;
            } else if clear(x, ny) {
                self.y_m = ny;
            }
        }
        self.gait_phase += std::f64::consts::PI * (speed * scale * dt_s / 0.35).min(4.0);
    }

    fn wander_velocity(&mut self, map: &OccupancyMap, dt_s: f64, rng: &mut impl Rng) -> (f64, f64) {
        if self.pause_s > 0.0 {
            self.pause_s -= dt_s;
            return (0.0, 0.0);
        }
        while let Some(&[wx, wy]) = self.path.front() {
            let (dx, dy) = (wx - self.x_m, wy - self.y_m);
            let d = dx.hypot(dy);
            if d < 0.15 {
                self.path.pop_front();
                if self.path.is_empty() {
                    self.pause_s = rng.random_range(2.0..8.0);
                }
                continue;
            }
            let v = 0.6f64.min(self.speed_max_m_s).min(d / dt_s);
            return (v * dx / d, v * dy / d);
        }
        // New goal: a random free point, reached along a breadth-first path on a coarse grid.
        for _ in 0..50 {
            let gx = map.origin_m[0] + rng.random_range(0.0..map.width_m());
            let gy = map.origin_m[1] + rng.random_range(0.0..map.height_m());
            if Self::fits(map, gx, gy)
                && let Some(path) = free_path(map, [self.x_m, self.y_m], [gx, gy])
            {
                self.path = path;
                break;
            }
        }
        (0.0, 0.0)
    }
}

/// Shortest 8-connected path of body-sized free cells on a 0.2 m lattice, as waypoints.
fn free_path(map: &OccupancyMap, from: [f64; 2], to: [f64; 2]) -> Option<VecDeque<[f64; 2]>> {
    let step = 0.2;
    let w = (map.width_m() / step) as usize;
    let h = (map.height_m() / step) as usize;
    let center = |c: usize, r: usize| {
        [
            map.origin_m[0] + (c as f64 + 0.5) * step,
            map.origin_m[1] + (r as f64 + 0.5) * step,
        ]
    };
    let cell = |p: [f64; 2]| {
        (
            ((p[0] - map.origin_m[0]) / step) as usize,
            ((p[1] - map.origin_m[1]) / step) as usize,
        )
    };
    let (s, g) = (cell(from), cell(to));
    if s.0 >= w || s.1 >= h || g.0 >= w || g.1 >= h {
        return None;
    }
    let mut prev = vec![usize::MAX; w * h];
    let mut queue = VecDeque::from([s.1 * w + s.0]);
    prev[s.1 * w + s.0] = s.1 * w + s.0;
    while let Some(i) = queue.pop_front() {
        if i == g.1 * w + g.0 {
            let mut out = VecDeque::from([to]);
            let mut j = i;
            while prev[j] != j {
                out.push_front(center(j % w, j / w));
                j = prev[j];
            }
            return Some(out);
        }
        let (c, r) = ((i % w) as i64, (i / w) as i64);
        for (dc, dr) in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
            let (nc, nr) = (c + dc, r + dr);
            if nc < 0 || nr < 0 || nc >= w as i64 || nr >= h as i64 {
                continue;
            }
            let j = nr as usize * w + nc as usize;
            let [x, y] = center(nc as usize, nr as usize);
            if prev[j] == usize::MAX && Person::fits(map, x, y) {
                prev[j] = i;
                queue.push_back(j);
            }
        }
    }
    None
}
