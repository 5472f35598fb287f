//! One-step heading planner (eq. 11): choose the heading rate u in [−u_max, u_max] that maximises
//! J(u) = Σ f_pred(x) p(D|x; pose(u)), over arcs that keep the inflated robot clear of obstacles.

use asn_world::{GridGeometry, Pose2};

use crate::detection::{DetectionModel, Footprint};
use crate::filter_map::FilterMap;
use crate::grid::DensityGrid;
use crate::lookahead::{Lookahead, LookaheadConfig};
use crate::regions::{Regions, TourModel};
use crate::sweep::HeadingSweep;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformModel {
    pub speed_m_s: f64,
    pub max_rate_rad_s: f64,
    pub dt_s: f64,
    pub radius_m: f64,
}

impl Default for PlatformModel {
    fn default() -> Self {
        Self {
            speed_m_s: 0.15,
            max_rate_rad_s: 20f64.to_radians(),
            dt_s: 1.0,
            radius_m: 0.25,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    pub heading_rate_rad_s: f64,
    pub utility: f64,
    /// False when no arc was clear and the planner fell back to turning toward the most open side.
    pub feasible: bool,
}

/// Clearance beyond the robot's radius that planned arcs keep from obstacles, so the robot's own
/// reactive avoidance rarely has to step in.
pub const CLEARANCE_M: f64 = 0.1;

pub struct HeadingPlanner {
    pub platform: PlatformModel,
    geom: GridGeometry,
    /// Cells a robot centre must not enter (obstacles grown by the robot radius).
    inflated: Vec<bool>,
    footprint: Footprint,
    /// Candidates on the first, coarse pass; then golden-section refinement around the best.
    coarse: usize,
    refine_steps: usize,
    /// How far past the one-step arc the path must stay clear (room to stop or turn away).
    lookahead_s: f64,
    /// Progress toward the most valuable reachable region; None is the paper's pure one-step planner.
    pub lookahead: Option<Lookahead>,
    /// Steps the heading rate is held for when scoring it: J = Σ f (1 − Π_k (1 − p_D,k)). One step is
    /// the paper's eq. 11.
    pub horizon_steps: usize,
    /// Per-cell probability of missing the target over the horizon; one outside the last evaluation.
    miss: Vec<f32>,
    /// One-step scoring of every heading from one position, set up by `prepare`.
    sweep: HeadingSweep,
}

impl HeadingPlanner {
    pub fn new(platform: PlatformModel, model: &DetectionModel, map: &FilterMap) -> Self {
        Self {
            platform,
            geom: map.geom,
            inflated: map.inflate(platform.radius_m + CLEARANCE_M),
            footprint: Footprint::new(model, map),
            coarse: 11,
            refine_steps: 8,
            lookahead_s: 3.0,
            lookahead: None,
            horizon_steps: 1,
            miss: vec![1.0; map.geom.len()],
            sweep: HeadingSweep::new(model, map),
        }
    }

    pub fn with_horizon(mut self, steps: usize) -> Self {
        self.horizon_steps = steps.max(1);
        self
    }

    /// Probability of detecting the target at some step of the horizon, holding rate u (volume units).
    fn horizon_detection(
        &mut self,
        model: &DetectionModel,
        map: &FilterMap,
        predicted: &DensityGrid,
        pose: &Pose2,
        u: f64,
    ) -> f64 {
        if self.horizon_steps == 1 {
            return self.sweep.utility(pose.heading_rad + u * self.platform.dt_s);
        }
        let p = self.platform;
        let w = self.geom.width;
        let (mut c0, mut r0, mut c1, mut r1) = (usize::MAX, usize::MAX, 0, 0);
        for k in 1..=self.horizon_steps {
            self.footprint
                .compute(model, map, &pose.advance_arc(p.speed_m_s, u, k as f64 * p.dt_s));
            let fp = &self.footprint;
            if fp.cols == 0 {
                continue;
            }
            (c0, r0) = (c0.min(fp.col0), r0.min(fp.row0));
            (c1, r1) = (c1.max(fp.col0 + fp.cols), r1.max(fp.row0 + fp.rows));
            for wr in 0..fp.rows {
                let base = (fp.row0 + wr) * w + fp.col0;
                let pd = &fp.values()[wr * fp.cols..(wr + 1) * fp.cols];
                self.miss[base..base + fp.cols]
                    .iter_mut()
                    .zip(pd)
                    .for_each(|(m, &d)| *m *= 1.0 - d);
            }
        }
        if c0 == usize::MAX {
            return 0.0;
        }
        let cells = predicted.cells();
        let mut acc = 0.0f64;
        for r in r0..r1 {
            let row = r * w + c0..r * w + c1;
            acc += cells[row.clone()]
                .iter()
                .zip(&self.miss[row.clone()])
                .map(|(&f, &m)| f as f64 * (1.0 - m as f64))
                .sum::<f64>();
            self.miss[row].iter_mut().for_each(|m| *m = 1.0);
        }
        acc * predicted.volume()
    }

    /// Adds the lookahead term to the utility (see `lookahead.rs`).
    pub fn with_lookahead(mut self, config: LookaheadConfig) -> Self {
        let passable = self.inflated.iter().map(|b| !b).collect();
        self.lookahead = Some(Lookahead::new(config, self.geom, passable));
        self
    }

    /// The lookahead, with its targets from a tour over the map's regions (see `regions.rs`).
    pub fn with_regions(self, config: LookaheadConfig, map: &FilterMap, size_m: f64, tour: TourModel) -> Self {
        let mut p = self.with_lookahead(config);
        let passable: Vec<bool> = p.inflated.iter().map(|b| !b).collect();
        let regions = Regions::new(map, &passable, size_m);
        p.lookahead = p.lookahead.map(|la| la.with_regions(regions, tour));
        p
    }

    fn clear_at(&self, x: f64, y: f64) -> bool {
        self.geom
            .cell_of(x, y)
            .is_some_and(|(c, r)| !self.inflated[r * self.geom.width + c])
    }

    /// Whether the arc at rate u (held for the step, then for the lookahead) stays clear.
    pub fn arc_is_clear(&self, pose: &Pose2, u: f64) -> bool {
        let p = self.platform;
        let horizon = p.dt_s * (1.0 + self.lookahead_s);
        let samples = (horizon * p.speed_m_s / (0.5 * self.geom.resolution_m)).ceil().max(2.0) as usize;
        (1..=samples).all(|i| {
            let q = pose.advance_arc(p.speed_m_s, u, horizon * i as f64 / samples as f64);
            self.clear_at(q.x_m, q.y_m)
        })
    }

    /// Sets up scoring for a robot at `pose` with `predicted` as the estimate; `plan` does it itself.
    pub fn prepare(&mut self, model: &DetectionModel, map: &FilterMap, predicted: &DensityGrid, pose: &Pose2) {
        if let Some(la) = &mut self.lookahead {
            la.update(predicted, pose);
        }
        if self.horizon_steps == 1 {
            let p = self.platform;
            let straight = pose.advance_arc(p.speed_m_s, 0.0, p.dt_s);
            self.sweep
                .prepare(model, map, predicted, &straight, p.max_rate_rad_s * p.dt_s);
        }
    }

    /// J(u) for one candidate, or None when its arc is not clear; after `prepare` for this pose and
    /// estimate.
    pub fn utility(
        &mut self,
        model: &DetectionModel,
        map: &FilterMap,
        predicted: &DensityGrid,
        pose: &Pose2,
        u: f64,
    ) -> Option<f64> {
        if !self.arc_is_clear(pose, u) {
            return None;
        }
        let p = self.platform;
        let j = self.horizon_detection(model, map, predicted, pose, u);
        let Some(la) = &self.lookahead else { return Some(j) };
        // Progress along the geodesic field, measured where the arc leads after the lookahead.
        let far = pose.advance_arc(p.speed_m_s, u, p.dt_s * (1.0 + self.lookahead_s));
        let progress = match (la.distance_at(pose.x_m, pose.y_m), la.distance_at(far.x_m, far.y_m)) {
            (Some(d0), Some(d1)) => (d0 - d1) / (p.speed_m_s * p.dt_s * (1.0 + self.lookahead_s)),
            _ => 0.0,
        };
        Some(
            j + la.config.weight * model.peak * la.target_mass * progress.clamp(-1.0, 1.0) * p.speed_m_s * p.dt_s
                / la.config.window_m,
        )
    }

    /// The one-step detection probability alone (eq. 11), without any lookahead term, evaluated exactly
    /// at the arc's end.
    pub fn detection_utility(
        &mut self,
        model: &DetectionModel,
        map: &FilterMap,
        predicted: &DensityGrid,
        pose: &Pose2,
        u: f64,
    ) -> f64 {
        let p = self.platform;
        self.footprint
            .compute(model, map, &pose.advance_arc(p.speed_m_s, u, p.dt_s));
        self.footprint.expected_detection(predicted)
    }

    pub fn plan(&mut self, model: &DetectionModel, map: &FilterMap, predicted: &DensityGrid, pose: &Pose2) -> Plan {
        self.prepare(model, map, predicted, pose);
        let u_max = self.platform.max_rate_rad_s;
        let n = self.coarse;
        let step = 2.0 * u_max / (n - 1) as f64;
        let coarse_u = |i: usize| -u_max + i as f64 * step;
        // The two best coarse candidates: the utility can have more than one peak.
        let mut top: [Option<(usize, f64)>; 2] = [None, None];
        for i in 0..n {
            let Some(j) = self.utility(model, map, predicted, pose, coarse_u(i)) else {
                continue;
            };
            if top[0].is_none_or(|(_, bj)| j > bj) {
                top[1] = top[0];
                top[0] = Some((i, j));
            } else if top[1].is_none_or(|(_, bj)| j > bj) {
                top[1] = Some((i, j));
            }
        }
        let Some((bi, bj)) = top[0] else {
            return self.escape(pose);
        };
        let (mut best_u, mut best_j) = (coarse_u(bi), bj);
        for (i, _) in top.into_iter().flatten() {
            let lo = (coarse_u(i) - step).max(-u_max);
            let hi = (coarse_u(i) + step).min(u_max);
            let (u, j) = self.golden_section(model, map, predicted, pose, lo, hi);
            if j > best_j {
                (best_u, best_j) = (u, j);
            }
        }
        Plan {
            heading_rate_rad_s: best_u,
            utility: best_j,
            feasible: true,
        }
    }

    /// Golden-section search for the best u on [lo, hi]; infeasible points count as −∞.
    fn golden_section(
        &mut self,
        model: &DetectionModel,
        map: &FilterMap,
        predicted: &DensityGrid,
        pose: &Pose2,
        mut lo: f64,
        mut hi: f64,
    ) -> (f64, f64) {
        let phi = 0.5 * (5f64.sqrt() - 1.0);
        let eval = |s: &mut Self, u: f64| s.utility(model, map, predicted, pose, u).unwrap_or(f64::NEG_INFINITY);
        let mut a = hi - phi * (hi - lo);
        let mut b = lo + phi * (hi - lo);
        let (mut ja, mut jb) = (eval(self, a), eval(self, b));
        for _ in 0..self.refine_steps {
            if ja >= jb {
                hi = b;
                (b, jb) = (a, ja);
                a = hi - phi * (hi - lo);
                ja = eval(self, a);
            } else {
                lo = a;
                (a, ja) = (b, jb);
                b = lo + phi * (hi - lo);
                jb = eval(self, b);
            }
        }
        if ja >= jb { (a, ja) } else { (b, jb) }
    }

    /// No clear arc: turn hard toward the side whose arc stays clear the longest.
    fn escape(&self, pose: &Pose2) -> Plan {
        let p = self.platform;
        let clear_len = |u: f64| {
            (1..=40)
                .take_while(|&i| {
                    let q = pose.advance_arc(p.speed_m_s, u, 0.1 * i as f64);
                    self.clear_at(q.x_m, q.y_m)
                })
                .count()
        };
        let u = if clear_len(p.max_rate_rad_s) >= clear_len(-p.max_rate_rad_s) {
            p.max_rate_rad_s
        } else {
            -p.max_rate_rad_s
        };
        Plan {
            heading_rate_rad_s: u,
            utility: 0.0,
            feasible: false,
        }
    }
}
