//! The simulated world of a scenario: map, robots, person, laser, seeded randomness, ground truth.

use asn_world::scenario::{PersonModel, Scenario};
use asn_world::{OccupancyMap, Pose2};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::laser::{Circle, LaserSpec};
use crate::person::{Motion, Person, body_fits};
use crate::robot::SimRobot;

/// A scenario the world cannot be built from.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("robots[{index}] `{name}`: start ({x}, {y}) is inside or touching a wall or unknown space of the map")]
    RobotInWall { index: usize, name: String, x: f64, y: f64 },
    #[error("robots[{index}] `{name}`: start overlaps robot `{other}`")]
    RobotsOverlap { index: usize, name: String, other: String },
    #[error("person: the prior has no free cell to start from")]
    NoPersonStart,
    #[error("person.start ({0}, {1}) is inside or touching a wall or unknown space")]
    PersonInWall(f64, f64),
}

pub struct SimWorld {
    pub map: OccupancyMap,
    pub robots: Vec<SimRobot>,
    pub person: Option<Person>,
    pub laser: LaserSpec,
    pub pose_noise_m: f64,
    /// Each robot's sensor range, for the ground truth's "detectable".
    pub detection_range_m: Vec<f64>,
    rng: StdRng,
    circles: Vec<Circle>,
    scanner: crate::laser::Scanner,
    /// Per robot, what `cast_all` leaves for `measured_scan`.
    scans: Vec<ScanWork>,
    /// Threads that cast a large team's scans side by side (None: one thread does).
    pool: Option<rayon::ThreadPool>,
}

/// One robot's scan between `cast_all` and `measured_scan`, with its buffers kept.
#[derive(Debug, Default)]
struct ScanWork {
    circles: Vec<Circle>,
    scanner: crate::laser::Scanner,
    exact: Vec<f64>,
}

/// Teams from this size on cast their scans on every core; smaller ones are not worth the hand-off.
const PARALLEL_FROM_ROBOTS: usize = 32;

/// Bodies other than robot `skip` (its own body does not block its beams) that come within `reach_m`
/// of its centre, into `circles`, the robots first; returns how many robots. Farther bodies cannot
/// touch its rays, and skipping them keeps a thousand-robot world linear per robot.
fn bodies_near(
    robots: &[SimRobot],
    person: Option<&Person>,
    skip: usize,
    reach_m: f64,
    circles: &mut Vec<Circle>,
) -> usize {
    circles.clear();
    let c = robots[skip].pose;
    let near = |b: &Circle| crate::robot::within(b.center[0] - c.x_m, b.center[1] - c.y_m, reach_m + b.radius_m);
    for (i, r) in robots.iter().enumerate() {
        if i != skip && near(&r.body()) {
            circles.push(r.body());
        }
    }
    let n = circles.len();
    if let Some(p) = person {
        circles.extend(p.legs().into_iter().filter(|b| near(b)));
    }
    n
}

/// One row of ground truth per body per tick, borrowed from the world.
#[derive(Debug, Clone, Copy)]
pub struct TruthRow<'a> {
    pub body: &'a str,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// For the person: some robot could see it within the detection range this tick.
    pub detectable: bool,
}

impl SimWorld {
    /// `prior_sample` draws a person start from the scenario's prior when none is given.
    pub fn new(
        scenario: &Scenario,
        map: OccupancyMap,
        prior_sample: impl FnOnce(&mut StdRng, &OccupancyMap) -> Option<[f64; 2]>,
    ) -> Result<Self, WorldError> {
        let mut rng = StdRng::seed_from_u64(scenario.seed);
        let p = &scenario.platform;
        let mut robots: Vec<SimRobot> = Vec::new();
        // A real robot (one with a driver) is not in the simulated world.
        for (i, r) in scenario.robots.iter().enumerate().filter(|(_, r)| r.driver.is_none()) {
            let pose = Pose2::new(r.start[0], r.start[1], r.start[2].to_radians());
            let speed = scenario.speed_of(i);
            if !body_fits(&map, pose.x_m, pose.y_m, p.radius_m) {
                return Err(WorldError::RobotInWall {
                    index: i,
                    name: r.name.clone(),
                    x: r.start[0],
                    y: r.start[1],
                });
            }
            if let Some(o) = robots
                .iter()
                .find(|o| (o.pose.x_m - pose.x_m).hypot(o.pose.y_m - pose.y_m) < 2.0 * p.radius_m)
            {
                return Err(WorldError::RobotsOverlap {
                    index: i,
                    name: r.name.clone(),
                    other: o.name.clone(),
                });
            }
            robots.push(SimRobot::new(
                &r.name,
                pose,
                speed,
                p.radius_m,
                scenario.max_rate_deg_s_of(i).to_radians(),
            ));
        }
        let person = match scenario.person.model {
            PersonModel::None => None,
            model => {
                let start = match scenario.person.start {
                    Some(s) => s,
                    None => prior_sample(&mut rng, &map).ok_or(WorldError::NoPersonStart)?,
                };
                if !Person::fits(&map, start[0], start[1]) {
                    return Err(WorldError::PersonInWall(start[0], start[1]));
                }
                let motion = match model {
                    PersonModel::RandomWalk => Motion::RandomWalk {
                        sigma_m_s: scenario.person.sigma_m_s,
                    },
                    _ => Motion::Wanderer,
                };
                Some(Person::new(start[0], start[1], motion, scenario.person.speed_max_m_s))
            }
        };
        let l = &scenario.laser;
        Ok(Self {
            map,
            robots,
            person,
            laser: LaserSpec {
                beams: l.beams,
                fov_rad: l.fov_deg.to_radians(),
                range_max_m: l.range_max_m,
                noise_sigma_m: l.noise_sigma_m,
            },
            pose_noise_m: l.pose_noise_m,
            detection_range_m: simulated(scenario)
                .map(|i| scenario.detection_of(i).range_max_m)
                .collect(),
            rng,
            circles: Vec::new(),
            scanner: Default::default(),
            scans: simulated(scenario).map(|_| ScanWork::default()).collect(),
            pool: (simulated(scenario).count() >= PARALLEL_FROM_ROBOTS)
                .then(|| {
                    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(cores)
                        .thread_name(|k| format!("scan-{k}"))
                        .build()
                        .ok()
                })
                .flatten(),
        })
    }

    /// The bodies within reach of robot `skip` into `self.circles`; how many are robots.
    fn bodies_near(&mut self, skip: usize, reach_m: f64) -> usize {
        bodies_near(&self.robots, self.person.as_ref(), skip, reach_m, &mut self.circles)
    }

    /// Robot `i`'s scan into `out`.
    pub fn scan(&mut self, i: usize, out: &mut [f32]) {
        self.bodies_near(i, self.laser.range_max_m);
        let pose = self.robots[i].pose;
        self.scanner
            .scan(&self.map, &self.laser, &pose, &self.circles, &mut self.rng, out);
    }

    /// Every robot's rays cast without noise, side by side on every core for a large team. Then
    /// `measured_scan(i, …)` for each robot in order draws the noise as `scan` does: the same
    /// scans for the same seed.
    pub fn cast_all(&mut self) {
        let (robots, person, map, laser) = (&self.robots, self.person.as_ref(), &self.map, &self.laser);
        let cast = |(i, w): (usize, &mut ScanWork)| {
            bodies_near(robots, person, i, laser.range_max_m, &mut w.circles);
            w.scanner
                .cast(map, laser, &robots[i].pose, &w.circles, laser.beams, &mut w.exact);
        };
        match &self.pool {
            Some(pool) => {
                use rayon::prelude::*;
                pool.install(|| self.scans.par_iter_mut().enumerate().for_each(cast));
            }
            None => self.scans.iter_mut().enumerate().for_each(cast),
        }
    }

    /// Robot `i`'s scan from its rays of the last `cast_all`, with the noise drawn now.
    pub fn measured_scan(&mut self, i: usize, out: &mut [f32]) {
        if let Some(w) = self.scans.get(i) {
            crate::laser::add_noise(&self.laser, &w.exact, &mut self.rng, out);
        }
    }

    /// Robot `i`'s pose as its localisation reports it.
    pub fn localised_pose(&mut self, i: usize) -> Pose2 {
        let mut p = self.robots[i].pose;
        if self.pose_noise_m > 0.0
            && let Ok(n) = Normal::new(0.0, self.pose_noise_m)
        {
            p.x_m += n.sample(&mut self.rng);
            p.y_m += n.sample(&mut self.rng);
        }
        p
    }

    /// Moves everything by one cycle: robots with their commands in force, then the person.
    pub fn step(&mut self, dt_s: f64) {
        for i in 0..self.robots.len() {
            // Robots move in order; each sees the others where they are now.
            let reach = self.robots[i].reach_m(dt_s);
            let robots = self.bodies_near(i, reach);
            let circles = std::mem::take(&mut self.circles);
            self.robots[i].step(&self.map, &circles, robots, dt_s);
            self.circles = circles;
        }
        if let Some(mut p) = self.person.take() {
            // A person keeps clear of the robots, as a person would.
            self.circles.clear();
            self.circles.extend(self.robots.iter().map(|r| r.body()));
            p.step(&self.map, &self.circles, dt_s, &mut self.rng);
            self.person = Some(p);
        }
    }

    /// Whether any robot has the person within the detection range, in its field of view and in sight.
    pub fn person_detectable(&mut self) -> bool {
        let Some((px, py)) = self.person.as_ref().map(|p| (p.x_m, p.y_m)) else {
            return false;
        };
        let half_fov = 0.5 * self.laser.fov_rad;
        (0..self.robots.len()).any(|i| {
            let range = self.detection_range_m.get(i).copied().unwrap_or(0.0);
            let r = &self.robots[i].pose;
            let (dx, dy) = (px - r.x_m, py - r.y_m);
            let d = dx.hypot(dy);
            let bearing = asn_world::pose::wrap_angle(dy.atan2(dx) - r.heading_rad);
            if d > range || bearing.abs() > half_fov {
                return false;
            }
            let free = self.map.cast_free(r.x_m, r.y_m, dy.atan2(dx), d);
            free >= d - 1e-6
        })
    }

    /// Each body's ground truth this tick, robots first, then the person; nothing allocated.
    pub fn each_truth(&mut self, mut f: impl FnMut(TruthRow<'_>)) {
        let detectable = self.person_detectable();
        for r in &self.robots {
            f(TruthRow {
                body: &r.name,
                x_m: r.pose.x_m,
                y_m: r.pose.y_m,
                heading_rad: r.pose.heading_rad,
                detectable: false,
            });
        }
        if let Some(p) = &self.person {
            f(TruthRow {
                body: "person",
                x_m: p.x_m,
                y_m: p.y_m,
                heading_rad: p.heading_rad,
                detectable,
            });
        }
    }

    /// Every robot's contacts, by kind.
    pub fn contacts(&self) -> crate::robot::Contacts {
        let mut c = crate::robot::Contacts::default();
        for r in &self.robots {
            c.add(&r.contacts);
        }
        c
    }
}

/// The scenario indices of the robots the simulator plays: all but the real ones.
pub fn simulated(s: &Scenario) -> impl Iterator<Item = usize> + '_ {
    s.robots
        .iter()
        .enumerate()
        .filter(|(_, r)| r.driver.is_none())
        .map(|(i, _)| i)
}
