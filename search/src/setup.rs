//! Builds the search pieces of a scenario: the filter map, the prior, the models. No file is read
//! here: the process that runs the search loads the map and the prior's image and hands them in.

use asn_world::OccupancyMap;
use asn_world::prior_image::{PriorImage, PriorImageError};
use asn_world::scenario::{PriorKind, Scenario};

use crate::detection::{DetectionModel, ModelError};
use crate::filter_map::FilterMap;
use crate::grid::DensityGrid;
use crate::motion::RandomWalk;
use crate::planner::PlatformModel;

/// A scenario's search pieces cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("section [detection]: {0}")]
    Detection(#[from] ModelError),
    #[error("section [prior]: kind = \"gaussians\" needs at least one entry in `components`")]
    NoComponents,
    #[error("section [prior]: kind = \"image\" needs `image`")]
    NoImage,
    #[error(transparent)]
    Image(#[from] PriorImageError),
    #[error("section [prior]: the prior puts no mass on any free cell of the map")]
    NoMass,
    #[error("section [prior]: {0}")]
    Prior(crate::grid::GridError),
    #[error(transparent)]
    Map(#[from] asn_world::MapError),
    #[error("{0}: the map has no free cell at the filter resolution")]
    NoFreeCell(std::path::PathBuf),
}

/// Robot `robot`'s detection model (`[detection]`, with the robot's own fields in place).
pub fn detection_model(s: &Scenario, robot: usize) -> Result<DetectionModel, SetupError> {
    let d = &s.detection_of(robot);
    let m = DetectionModel {
        peak: d.peak,
        range_full_m: d.range_full_m,
        range_max_m: d.range_max_m,
        bearing_full_rad: d.bearing_full_deg.to_radians(),
        bearing_max_rad: d.bearing_max_deg.to_radians(),
    };
    m.validate()?;
    Ok(m)
}

pub fn random_walk(s: &Scenario) -> RandomWalk {
    RandomWalk {
        sigma_m_s: s.filter.sigma_m_s,
        dt_s: s.period_s,
    }
}

pub fn platform(s: &Scenario, robot: usize) -> PlatformModel {
    PlatformModel {
        speed_m_s: s.speed_of(robot),
        max_rate_rad_s: s.max_rate_deg_s_of(robot).to_radians(),
        dt_s: s.period_s,
        radius_m: s.platform.radius_m,
    }
}

pub fn planner(s: &Scenario, robot: usize, model: &DetectionModel, map: &FilterMap) -> crate::planner::HeadingPlanner {
    let p = crate::planner::HeadingPlanner::new(platform(s, robot), model, map).with_horizon(s.planner.horizon_steps);
    let lookahead = crate::lookahead::LookaheadConfig {
        weight: s.planner.lookahead_weight,
        half_distance_m: s.planner.half_distance_m,
        window_m: s.detection_of(robot).range_max_m,
    };
    match s.planner.mode {
        asn_world::scenario::PlannerMode::OneStep => p,
        asn_world::scenario::PlannerMode::Lookahead => p.with_lookahead(lookahead),
        asn_world::scenario::PlannerMode::Regions => {
            let tour = crate::regions::TourModel {
                speed_m_s: p.platform.speed_m_s,
                half_distance_m: s.planner.half_distance_m,
                // Both sides of the robot, at best.
                sweep_width_m: 2.0 * s.detection_of(robot).range_max_m,
                period_s: s.period_s,
                tour_regions: s.planner.tour_regions,
            };
            p.with_regions(lookahead, map, s.planner.region_size_m, tour)
        }
    }
}

/// The prior of the scenario on the filter grid: uniform over free cells, Gaussians, or `image`
/// (the scenario's `[prior] image`, loaded by the caller).
pub fn prior(s: &Scenario, map: &FilterMap, image: Option<&PriorImage>) -> Result<DensityGrid, SetupError> {
    let g = map.geom;
    let free = |i: usize| !map.blocked()[i];
    let weights: Vec<f32> = match s.prior.kind {
        PriorKind::Uniform => (0..g.len()).map(|i| if free(i) { 1.0 } else { 0.0 }).collect(),
        PriorKind::Gaussians => {
            // The components' numbers are checked with the scenario's ranges.
            if s.prior.components.is_empty() {
                return Err(SetupError::NoComponents);
            }
            (0..g.len())
                .map(|i| {
                    if !free(i) {
                        return 0.0;
                    }
                    let [x, y] = g.cell_center(i % g.width, i / g.width);
                    s.prior
                        .components
                        .iter()
                        .map(|c| {
                            c.weight
                                * (-((x - c.x_m).powi(2) + (y - c.y_m).powi(2)) / (2.0 * c.sigma_m * c.sigma_m)).exp()
                        })
                        .sum::<f64>() as f32
                })
                .collect()
        }
        PriorKind::Image => {
            let img = image.ok_or(SetupError::NoImage)?;
            (0..g.len())
                .map(|i| {
                    if !free(i) {
                        return 0.0;
                    }
                    let (c, r) = (i % g.width, i / g.width);
                    img.at((c as f64 + 0.5) / g.width as f64, (r as f64 + 0.5) / g.height as f64)
                })
                .collect()
        }
    };
    DensityGrid::from_weights(g, weights).map_err(|e| match e {
        crate::grid::GridError::NoMass => SetupError::NoMass,
        e => SetupError::Prior(e),
    })
}

/// The filter grid of the scenario's map.
pub fn filter_map(s: &Scenario, map: &OccupancyMap) -> Result<FilterMap, SetupError> {
    let fm = FilterMap::from_map(map, s.filter.resolution_m);
    if fm.free_count() == 0 {
        return Err(SetupError::NoFreeCell(s.map.clone()));
    }
    Ok(fm)
}
