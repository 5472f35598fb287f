//! Scenario files (TOML): the map, the robots and their network, the filter, the sensor, the person.
//! Every field is documented in `configs/README.md`; unknown fields are refused.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::failures::{FailuresConfig, Fault, FaultKind, RestartConfig};
pub use crate::network::{
    ChannelRule, Encoding, Hosts, LinkOutages, LinkTransport, Network, NetworkConfig, Outage, RadioConfig,
    RadioLinkConfig, Topology,
};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub seed: u64,
    pub duration_s: f64,
    #[serde(default = "one")]
    pub period_s: f64,
    #[serde(default)]
    pub clock: ClockMode,
    /// Lockstep slowed to this many simulated seconds per wall second, to be watched live.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<f64>,
    /// Map YAML, relative to the scenario file.
    pub map: PathBuf,
    #[serde(default)]
    pub on_crash: OnCrash,
    #[serde(default)]
    pub filter: FilterConfig,
    #[serde(default)]
    pub detection: DetectionConfig,
    #[serde(default)]
    pub prior: PriorConfig,
    #[serde(default)]
    pub platform: PlatformConfig,
    #[serde(default)]
    pub planner: PlannerConfig,
    pub robots: Vec<RobotConfig>,
    #[serde(default)]
    pub network: NetworkConfig,
    /// Each participant's computer, for a team on computers of its own (`asn robot`).
    #[serde(default, skip_serializing_if = "crate::computers::Computers::is_empty")]
    pub computers: crate::computers::Computers,
    #[serde(default)]
    pub laser: LaserConfig,
    #[serde(default)]
    pub person: PersonConfig,
    #[serde(default)]
    pub budgets_ms: Budgets,
    #[serde(default)]
    pub output: OutputConfig,
    /// How the team treats a robot that died.
    #[serde(default)]
    pub failures: FailuresConfig,
    /// Faults injected into the run (`[[faults]]`).
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// How a node that crashed is restarted (`on_crash = "restart"`).
    #[serde(default)]
    pub restart: RestartConfig,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    #[default]
    Lockstep,
    Realtime,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnCrash {
    #[default]
    StopAll,
    KeepRunning,
    /// A node that crashed is started again from its checkpoint (`[restart]`); the others run on.
    Restart,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    pub resolution_m: f64,
    pub sigma_m_s: f64,
    pub d_thresh: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.1,
            sigma_m_s: 0.35,
            d_thresh: -0.01,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionConfig {
    pub peak: f64,
    pub range_full_m: f64,
    pub range_max_m: f64,
    pub bearing_full_deg: f64,
    pub bearing_max_deg: f64,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        Self {
            peak: 0.9,
            range_full_m: 1.0,
            range_max_m: 2.0,
            bearing_full_deg: 60.0,
            bearing_max_deg: 90.0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorKind {
    #[default]
    Uniform,
    Gaussians,
    Image,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorConfig {
    #[serde(default)]
    pub kind: PriorKind,
    #[serde(default)]
    pub components: Vec<GaussianComponent>,
    /// Greyscale image over the map's extent (white = high density), relative to the scenario file.
    #[serde(default)]
    pub image: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaussianComponent {
    pub x_m: f64,
    pub y_m: f64,
    pub sigma_m: f64,
    #[serde(default = "one")]
    pub weight: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatformConfig {
    pub speed_m_s: f64,
    pub max_rate_deg_s: f64,
    pub radius_m: f64,
}

impl Default for PlatformConfig {
    fn default() -> Self {
        Self {
            speed_m_s: 0.15,
            max_rate_deg_s: 20.0,
            radius_m: 0.25,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerMode {
    /// The paper's myopic one-step utility (eq. 11) alone.
    OneStep,
    /// Eq. 11 plus progress toward the most valuable reachable region.
    #[default]
    Lookahead,
    /// Eq. 11 plus progress toward the first region of the best short tour over the map's regions
    /// (squares of `region_size_m` cut by walls) that this robot is nearest to.
    Regions,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coordination {
    /// Robots learn of each other only through the shared estimate, as in the paper.
    None,
    /// Robots also pass each other's positions along the tree every cycle, and each leaves to a
    /// teammate the regions nearer to it (lookahead mode only).
    #[default]
    Voronoi,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub mode: PlannerMode,
    pub lookahead_weight: f64,
    pub half_distance_m: f64,
    /// Steps a heading rate is held for when it is scored (1 = the paper's eq. 11).
    #[serde(default = "one_step")]
    pub horizon_steps: usize,
    #[serde(default)]
    pub coordination: Coordination,
    /// Side of the squares the map is cut into for `mode = "regions"`, in metres.
    #[serde(default = "region_size")]
    pub region_size_m: f64,
    /// Regions in the tour `mode = "regions"` plans over (1 heads for the best one alone).
    #[serde(default = "one_region")]
    pub tour_regions: usize,
}

fn one_step() -> usize {
    1
}

/// The longest tour `mode = "regions"` plans (`asn_search::regions::MAX_TOUR`).
pub const MAX_TOUR_REGIONS: usize = 3;

fn one_region() -> usize {
    1
}

fn region_size() -> f64 {
    4.0
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            mode: PlannerMode::Lookahead,
            lookahead_weight: 0.25,
            half_distance_m: 10.0,
            horizon_steps: 1,
            coordination: Coordination::Voronoi,
            region_size_m: region_size(),
            tour_regions: one_region(),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub name: String,
    /// [x_m, y_m, heading_deg]
    pub start: [f64; 3],
    /// Overrides `platform.speed_m_s` for this robot.
    #[serde(default)]
    pub speed_m_s: Option<f64>,
    /// Overrides `platform.max_rate_deg_s` for this robot.
    #[serde(default)]
    pub max_rate_deg_s: Option<f64>,
    /// Overrides fields of `[detection]` for this robot's sensor (a heterogeneous team).
    #[serde(default)]
    pub detection: Option<DetectionOverride>,
    /// A real robot: its driver serves this robot's services, and the simulator leaves it out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<crate::driver::DriverConfig>,
}

/// The fields of `[detection]` one robot's sensor has otherwise; the others are the team's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionOverride {
    pub peak: Option<f64>,
    pub range_full_m: Option<f64>,
    pub range_max_m: Option<f64>,
    pub bearing_full_deg: Option<f64>,
    pub bearing_max_deg: Option<f64>,
}

impl Scenario {
    /// The tree of links this scenario's robots form, checked (`Network::resolve`).
    pub fn network_tree(&self) -> Result<Network, Invalid> {
        let names: Vec<String> = self.robots.iter().map(|r| r.name.clone()).collect();
        Network::resolve(&names, &self.network, self.period_s)
    }

    /// Robot `robot`'s detection model: `[detection]` with the robot's own fields in place.
    pub fn detection_of(&self, robot: usize) -> DetectionConfig {
        let d = &self.detection;
        let o = self.robots.get(robot).and_then(|r| r.detection).unwrap_or_default();
        DetectionConfig {
            peak: o.peak.unwrap_or(d.peak),
            range_full_m: o.range_full_m.unwrap_or(d.range_full_m),
            range_max_m: o.range_max_m.unwrap_or(d.range_max_m),
            bearing_full_deg: o.bearing_full_deg.unwrap_or(d.bearing_full_deg),
            bearing_max_deg: o.bearing_max_deg.unwrap_or(d.bearing_max_deg),
        }
    }

    /// Robot `robot`'s speed.
    pub fn speed_of(&self, robot: usize) -> f64 {
        self.robots
            .get(robot)
            .and_then(|r| r.speed_m_s)
            .unwrap_or(self.platform.speed_m_s)
    }

    /// Robot `robot`'s largest heading rate, in degrees a second.
    pub fn max_rate_deg_s_of(&self, robot: usize) -> f64 {
        self.robots
            .get(robot)
            .and_then(|r| r.max_rate_deg_s)
            .unwrap_or(self.platform.max_rate_deg_s)
    }
}

/// Checks a detection model's numbers; `at` names it (`detection`, `robots[2].detection`).
fn check_detection(at: &str, d: &DetectionConfig, resolution_m: f64) -> Result<(), Invalid> {
    use limits::*;
    let r = Ranges;
    let field = |name: &str| format!("{at}.{name}");
    r.range(&field("peak"), d.peak, Open(0.0), Open(1.0))?;
    r.range(&field("range_max_m"), d.range_max_m, Closed(0.05), Closed(50.0))?;
    r.range(&field("range_full_m"), d.range_full_m, Closed(0.0), Open(d.range_max_m))?;
    r.range(&field("bearing_max_deg"), d.bearing_max_deg, Closed(1.0), Closed(180.0))?;
    r.range(
        &field("bearing_full_deg"),
        d.bearing_full_deg,
        Closed(0.0),
        Open(d.bearing_max_deg),
    )?;
    let reach_cells = d.range_max_m / resolution_m;
    if reach_cells > MAX_REACH_CELLS {
        return Err(invalid(
            field("range_max_m"),
            format!("the sensor reaches {reach_cells:.0} filter cells; at most {MAX_REACH_CELLS} are allowed"),
        ));
    }
    Ok(())
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserConfig {
    pub beams: usize,
    pub fov_deg: f64,
    pub range_max_m: f64,
    pub noise_sigma_m: f64,
    pub pose_noise_m: f64,
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self {
            beams: 181,
            fov_deg: 180.0,
            range_max_m: 10.0,
            noise_sigma_m: 0.01,
            pose_noise_m: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PersonModel {
    #[default]
    None,
    RandomWalk,
    Wanderer,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonConfig {
    pub model: PersonModel,
    /// [x_m, y_m]; drawn from the prior when absent.
    #[serde(default)]
    pub start: Option<[f64; 2]>,
    pub sigma_m_s: f64,
    pub speed_max_m_s: f64,
}

impl Default for PersonConfig {
    fn default() -> Self {
        Self {
            model: PersonModel::None,
            start: None,
            sigma_m_s: 0.35,
            speed_max_m_s: 0.8,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budgets {
    pub sensing: f64,
    pub fusion: f64,
    pub communication: f64,
    pub planning: f64,
    /// Publishing the observation and estimate for the monitor.
    #[serde(default = "telemetry_budget")]
    pub telemetry: f64,
}

fn telemetry_budget() -> f64 {
    50.0
}

impl Default for Budgets {
    fn default() -> Self {
        Self {
            sensing: 50.0,
            fusion: 150.0,
            communication: 150.0,
            planning: 400.0,
            telemetry: telemetry_budget(),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    pub snapshots_s: Vec<f64>,
    /// Write the PNG pictures (off for stress runs).
    pub pictures: bool,
    /// Write `run.mcap`, a recording Foxglove opens.
    #[serde(default)]
    pub record: bool,
    /// Serve the live view (Foxglove's WebSocket protocol) on this `host:port`.
    #[serde(default)]
    pub live: Option<String>,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            snapshots_s: vec![12.0, 40.0, 148.0, 208.0],
            pictures: true,
            record: false,
            live: None,
        }
    }
}

/// A scenario checked and with its network worked out: what every process of a run uses.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub s: Scenario,
    pub net: Network,
}

impl Resolved {
    pub fn new(s: Scenario) -> Result<Self, Invalid> {
        s.validate()?;
        let net = s.network_tree()?;
        Ok(Self { s, net })
    }

    /// Reads a scenario file (as `Scenario::load`) and resolves it.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        Self::with_path(path, Scenario::load(path)?)
    }

    /// Resolves a scenario read from `path` (which names it in errors).
    pub fn with_path(path: &Path, s: Scenario) -> Result<Self, ScenarioError> {
        let net = s.network_tree().map_err(|i| ScenarioError {
            path: path.to_path_buf(),
            problem: i.into(),
        })?;
        Ok(Self { s, net })
    }
}

pub use crate::limits::{self, Invalid, invalid};

/// Why a scenario file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum Problem {
    #[error("cannot read: {0}")]
    Read(#[from] std::io::Error),
    /// The TOML parser's message: the line and column, and the key.
    #[error("{0}")]
    Parse(String),
    #[error(transparent)]
    Invalid(#[from] Invalid),
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct ScenarioError {
    pub path: PathBuf,
    pub problem: Problem,
}

impl Scenario {
    /// Reads a scenario; `map` and `prior.image` become paths relative to the current directory (a map
    /// path's leading `~/` the home folder, as for map YAMLs).
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let e = |problem: Problem| ScenarioError {
            path: path.to_path_buf(),
            problem,
        };
        let text = crate::files::read_text(path, crate::files::MAX_SCENARIO_BYTES).map_err(|err| e(err.into()))?;
        Self::from_text(path, &text)
    }

    /// `load` of a scenario's text, already read; `path` names it in errors and anchors its paths.
    pub fn from_text(path: &Path, text: &str) -> Result<Self, ScenarioError> {
        let e = |problem: Problem| ScenarioError {
            path: path.to_path_buf(),
            problem,
        };
        let mut s: Scenario =
            toml::from_str(text).map_err(|err| e(Problem::Parse(err.to_string().trim().replace('\n', " "))))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        s.map = crate::files::expand_home(&s.map);
        if s.map.is_relative() {
            s.map = dir.join(&s.map);
        }
        if let Some(img) = s.prior.image.as_mut().filter(|i| i.is_relative()) {
            *img = dir.join(&*img);
        }
        if let Some(keys) = s.network.tls.as_mut() {
            *keys = crate::files::expand_home(keys);
            if keys.is_relative() {
                *keys = dir.join(&*keys);
            }
        }
        s.validate().map_err(|i| e(i.into()))?;
        Ok(s)
    }

    /// Checks what does not need the map: every number against its range (`configs/README.md` gives
    /// them), names, topology words.
    pub fn validate(&self) -> Result<(), Invalid> {
        use limits::*;
        let r = Ranges;
        r.range("period_s", self.period_s, Closed(MIN_PERIOD_S), Closed(MAX_PERIOD_S))?;
        // At least one cycle.
        r.range(
            "duration_s",
            self.duration_s,
            Closed(self.period_s),
            Closed(MAX_DURATION_S),
        )?;
        if let Some(pace) = self.pace {
            r.range("pace", pace, Closed(MIN_PACE), Closed(MAX_PACE))?;
            if self.clock == ClockMode::Realtime {
                return Err(invalid(
                    "pace",
                    "applies to lockstep runs only; the wall clock always runs at 1x",
                ));
            }
        }
        let cycles = self.duration_s / self.period_s;
        if cycles > MAX_CYCLES as f64 {
            return Err(invalid(
                "duration_s",
                format!("with `period_s` it makes {cycles:.3e} cycles; at most {MAX_CYCLES} are allowed"),
            ));
        }
        let f = &self.filter;
        r.range(
            "filter.resolution_m",
            f.resolution_m,
            Closed(MIN_FILTER_RES_M),
            Closed(MAX_FILTER_RES_M),
        )?;
        r.range("filter.sigma_m_s", f.sigma_m_s, Closed(0.001), Closed(10.0))?;
        r.range("filter.d_thresh", f.d_thresh, Closed(-10.0), Open(0.0))?;
        let sigma_cells = f.sigma_m_s * self.period_s / f.resolution_m;
        if sigma_cells > MAX_SIGMA_CELLS {
            return Err(invalid(
                "filter.sigma_m_s",
                format!(
                    "with `period_s` and `filter.resolution_m` the target moves {sigma_cells:.1} filter cells a step (σ); at most {MAX_SIGMA_CELLS} are allowed"
                ),
            ));
        }
        check_detection("detection", &self.detection, f.resolution_m)?;
        if self.prior.kind != PriorKind::Gaussians && !self.prior.components.is_empty() {
            return Err(invalid("prior.components", "are for kind = \"gaussians\" only"));
        }
        if self.prior.kind != PriorKind::Image && self.prior.image.is_some() {
            return Err(invalid("prior.image", "is for kind = \"image\" only"));
        }
        if self.prior.components.len() > MAX_PRIOR_COMPONENTS {
            return Err(invalid(
                "prior.components",
                format!("at most {MAX_PRIOR_COMPONENTS} entries"),
            ));
        }
        for (k, c) in self.prior.components.iter().enumerate() {
            let field = |name: &str| format!("prior.components[{k}].{name}");
            r.range(&field("x_m"), c.x_m, Closed(-MAX_COORD_M), Closed(MAX_COORD_M))?;
            r.range(&field("y_m"), c.y_m, Closed(-MAX_COORD_M), Closed(MAX_COORD_M))?;
            r.range(&field("sigma_m"), c.sigma_m, Open(0.0), Closed(1e4))?;
            r.range(&field("weight"), c.weight, Open(0.0), Closed(1e9))?;
        }
        let p = &self.platform;
        r.range(
            "platform.speed_m_s",
            p.speed_m_s,
            Closed(MIN_SPEED_M_S),
            Closed(MAX_SPEED_M_S),
        )?;
        r.range("platform.max_rate_deg_s", p.max_rate_deg_s, Closed(0.1), Closed(360.0))?;
        r.range("platform.radius_m", p.radius_m, Closed(0.05), Closed(5.0))?;
        let pl = &self.planner;
        r.range(
            "planner.lookahead_weight",
            pl.lookahead_weight,
            Closed(0.0),
            Closed(100.0),
        )?;
        r.range("planner.half_distance_m", pl.half_distance_m, Open(0.0), Closed(1e4))?;
        r.count("planner.horizon_steps", pl.horizon_steps, 1, MAX_HORIZON_STEPS)?;
        r.range("planner.region_size_m", pl.region_size_m, Closed(0.5), Closed(100.0))?;
        r.count("planner.tour_regions", pl.tour_regions, 1, MAX_TOUR_REGIONS)?;
        r.count("robots", self.robots.len(), 1, MAX_ROBOTS)?;
        let mut names = std::collections::HashMap::with_capacity(self.robots.len());
        for (i, rb) in self.robots.iter().enumerate() {
            let field = format!("robots[{i}].name");
            let word = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
            if rb.name.is_empty() || rb.name.len() > 64 || !rb.name.chars().all(word) {
                return Err(invalid(
                    field,
                    format!("`{}` must be 1 to 64 letters, digits, '_' or '-'", rb.name),
                ));
            }
            if rb.name == "monitor" || rb.name == "sim" {
                return Err(invalid(
                    field,
                    format!("`{}` is the name of another process of a run", rb.name),
                ));
            }
            if let Some(first) = names.insert(rb.name.as_str(), i) {
                return Err(invalid(
                    field,
                    format!("`{}` is used twice (first by robots[{first}])", rb.name),
                ));
            }
            if let Some(v) = rb.speed_m_s {
                r.range(
                    &format!("robots[{i}].speed_m_s"),
                    v,
                    Closed(MIN_SPEED_M_S),
                    Closed(MAX_SPEED_M_S),
                )?;
            }
            if let Some(v) = rb.max_rate_deg_s {
                r.range(&format!("robots[{i}].max_rate_deg_s"), v, Closed(0.1), Closed(360.0))?;
            }
            if rb.detection.is_some() {
                check_detection(&format!("robots[{i}].detection"), &self.detection_of(i), f.resolution_m)?;
            }
            if let Some(crate::driver::DriverConfig::Ros2(d)) = &rb.driver {
                let field = format!("robots[{i}].driver");
                d.check(&field).map_err(|(f, why)| invalid(f, why))?;
                if d.rate_hz * self.period_s < 2.0 {
                    return Err(invalid(
                        format!("{field}.rate_hz"),
                        format!(
                            "{} Hz is under two commands a period ({} s): a late command would not be stopped in time",
                            d.rate_hz, self.period_s
                        ),
                    ));
                }
                if self.network.hosts.separate() {
                    return Err(invalid(
                        field,
                        "a real robot's services stay on its own machine; emulated hosts (network.hosts = \"per_robot\") are not for teams with one",
                    ));
                }
                // Two drivers on one topic would each command the other's base.
                let domain = d.domain().map_err(|why| invalid(format!("{field}.domain_id"), why))?;
                for (j, other) in self.robots[..i].iter().enumerate() {
                    if let Some(crate::driver::DriverConfig::Ros2(o)) = &other.driver
                        && o.domain() == Ok(domain)
                    {
                        for (name, a, b) in [
                            ("scan", &d.scan, &o.scan),
                            ("pose", &d.pose, &o.pose),
                            ("cmd_vel", &d.cmd_vel, &o.cmd_vel),
                        ] {
                            if a == b {
                                return Err(invalid(
                                    format!("{field}.{name}"),
                                    format!(
                                        "`{a}` on DDS domain {} is robots[{j}]'s too; give each real robot its own topics (e.g. /{}/{name})",
                                        domain,
                                        rb.name.replace('-', "_")
                                    ),
                                ));
                            }
                        }
                    }
                }
                if self.clock != ClockMode::Realtime {
                    return Err(invalid(
                        format!("robots[{i}].driver"),
                        "a real robot runs on the wall clock; set clock = \"realtime\" (a lockstep run cannot hold a real robot back)",
                    ));
                }
            }
            let [x, y, heading] = rb.start;
            if !(x.abs() <= MAX_COORD_M && y.abs() <= MAX_COORD_M && heading.abs() <= 3600.0) {
                return Err(invalid(
                    format!("robots[{i}].start"),
                    format!(
                        "must be [x_m, y_m, heading_deg] with |x|, |y| <= {MAX_COORD_M} and |heading| <= 3600, got {:?}",
                        rb.start
                    ),
                ));
            }
        }
        let l = &self.laser;
        r.count("laser.beams", l.beams, 2, MAX_BEAMS)?;
        r.range("laser.fov_deg", l.fov_deg, Closed(1.0), Closed(360.0))?;
        r.range(
            "laser.range_max_m",
            l.range_max_m,
            Closed(0.1),
            Closed(MAX_LASER_RANGE_M),
        )?;
        r.range("laser.noise_sigma_m", l.noise_sigma_m, Closed(0.0), Closed(1.0))?;
        r.range("laser.pose_noise_m", l.pose_noise_m, Closed(0.0), Closed(1.0))?;
        let ps = &self.person;
        r.range("person.sigma_m_s", ps.sigma_m_s, Closed(0.001), Closed(10.0))?;
        r.range("person.speed_max_m_s", ps.speed_max_m_s, Closed(0.001), Closed(10.0))?;
        if let Some([x, y]) = ps.start {
            r.range("person.start[0]", x, Closed(-MAX_COORD_M), Closed(MAX_COORD_M))?;
            r.range("person.start[1]", y, Closed(-MAX_COORD_M), Closed(MAX_COORD_M))?;
        }
        let b = &self.budgets_ms;
        for (name, v) in [
            ("sensing", b.sensing),
            ("fusion", b.fusion),
            ("communication", b.communication),
            ("planning", b.planning),
            ("telemetry", b.telemetry),
        ] {
            r.range(&format!("budgets_ms.{name}"), v, Open(0.0), Closed(MAX_BUDGET_MS))?;
        }
        if let Some(addr) = &self.output.live {
            // Resolved now, so a bad host is bad input before anything starts, not a failed monitor.
            let host_port = addr.rsplit_once(':').filter(|(h, _)| !h.is_empty());
            let resolves = host_port.is_some_and(|(h, p)| {
                let h = h.trim_start_matches('[').trim_end_matches(']');
                p.parse::<u16>().is_ok_and(|p| {
                    std::net::ToSocketAddrs::to_socket_addrs(&(h, p)).is_ok_and(|mut a| a.next().is_some())
                })
            });
            if !resolves {
                return Err(invalid(
                    "output.live",
                    format!("expected host:port with a host of this machine, e.g. 127.0.0.1:8765, got `{addr}`"),
                ));
            }
        }
        if self.output.snapshots_s.len() > MAX_SNAPSHOTS {
            return Err(invalid("output.snapshots_s", format!("at most {MAX_SNAPSHOTS} times")));
        }
        for (k, &t) in self.output.snapshots_s.iter().enumerate() {
            r.range(
                &format!("output.snapshots_s[{k}]"),
                t,
                Closed(0.0),
                Closed(MAX_DURATION_S),
            )?;
        }
        if self.network.outages.len() > MAX_OUTAGES {
            return Err(invalid("network.outages", format!("at most {MAX_OUTAGES} entries")));
        }
        for (k, o) in self.network.outages.iter().enumerate() {
            let field = format!("network.outages[{k}]");
            r.range(
                &format!("{field}.from_s"),
                o.from_s,
                Closed(0.0),
                Closed(MAX_DURATION_S),
            )?;
            r.range(
                &format!("{field}.until_s"),
                o.until_s,
                Closed(0.0),
                Closed(MAX_DURATION_S),
            )?;
            if o.from_s >= o.until_s {
                return Err(invalid(
                    field,
                    format!(
                        "needs 0 <= from_s < until_s, got from_s = {} and until_s = {}",
                        o.from_s, o.until_s
                    ),
                ));
            }
        }
        let radio = |field: &str, r: &RadioConfig| -> Result<(), Invalid> { r.range_check(field) };
        radio("network.radio", &self.network.radio)?;
        for (k, rl) in self.network.radio_links.iter().enumerate() {
            radio(&format!("network.radio_links[{k}]"), &rl.radio())?;
        }
        if self.network.hosts == Hosts::Netns {
            self.network.check_kernel_radio()?;
        }
        self.network.check_protocol()?;
        let robots: Vec<String> = self.robots.iter().map(|r| r.name.clone()).collect();
        self.computers.check(&robots)?;
        let names: Vec<&str> = self.robots.iter().map(|r| r.name.as_str()).collect();
        crate::failures::check(&self.faults, &self.failures, &names)?;
        crate::failures::check_restart(&self.restart)?;
        self.network_tree()?;
        Ok(())
    }

    /// Whether nodes pass the team table (robot positions) along the tree.
    pub fn shares_positions(&self) -> bool {
        self.planner.mode != PlannerMode::OneStep && self.planner.coordination == Coordination::Voronoi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/acfr.toml");
        Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn every_number_is_checked_against_its_range() {
        assert_eq!(paper().validate(), Ok(()));
        let mut live = paper();
        (live.pace, live.output.live) = (Some(5.0), Some("127.0.0.1:0".into()));
        assert_eq!(live.validate(), Ok(()));
        type Break = fn(&mut Scenario);
        let cases: [(&str, Break); 18] = [
            ("duration_s", |s| s.duration_s = f64::INFINITY),
            ("pace", |s| s.pace = Some(1e-9)),
            ("pace", |s| (s.pace, s.clock) = (Some(10.0), ClockMode::Realtime)),
            ("output.live", |s| s.output.live = Some(":8765".into())),
            ("output.live", |s| {
                s.output.live = Some("no-such-host.invalid:8765".into())
            }),
            ("period_s", |s| s.period_s = 0.0),
            ("cycles", |s| (s.duration_s, s.period_s) = (1e6, 1e-3)),
            ("filter.resolution_m", |s| s.filter.resolution_m = f64::NAN),
            ("filter.sigma_m_s", |s| s.filter.sigma_m_s = 1e9),
            ("filter.d_thresh", |s| s.filter.d_thresh = 0.5),
            ("detection.range_full_m", |s| s.detection.range_full_m = 3.0),
            ("platform.speed_m_s", |s| s.platform.speed_m_s = -1.0),
            ("planner.horizon_steps", |s| s.planner.horizon_steps = 0),
            ("planner.region_size_m", |s| s.planner.region_size_m = 0.1),
            ("planner.tour_regions", |s| s.planner.tour_regions = 4),
            ("laser.pose_noise_m", |s| s.laser.pose_noise_m = f64::INFINITY),
            ("budgets_ms.sensing", |s| s.budgets_ms.sensing = f64::NEG_INFINITY),
            ("robots[1].start", |s| s.robots[1].start[0] = f64::NAN),
        ];
        for (field, break_it) in cases {
            let mut s = paper();
            break_it(&mut s);
            let err = s.validate().err().map(|e| e.to_string()).unwrap_or_default();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn a_map_path_under_home_is_expanded() {
        let dir = std::env::temp_dir().join(format!("asn-scenario-home-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/acfr.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let text = text.replace("map = \"maps/acfr.yaml\"", "map = \"~/maps/acfr.yaml\"");
        std::fs::write(dir.join("s.toml"), text).unwrap_or_else(|e| panic!("{e}"));
        let s = Scenario::load(&dir.join("s.toml"));
        let _ = std::fs::remove_dir_all(&dir);
        let s = s.unwrap_or_else(|e| panic!("{e}"));
        // The map is not read here, so nothing needs to exist under the real home.
        match std::env::var_os("HOME").filter(|h| !h.is_empty()) {
            Some(home) => assert_eq!(s.map, Path::new(&home).join("maps/acfr.yaml")),
            None => assert_eq!(s.map, dir.join("~/maps/acfr.yaml")),
        }
    }

    #[test]
    fn a_name_used_twice_is_found_in_one_pass_and_both_places_are_named() {
        let mut s = paper();
        let r = s.robots[0].clone();
        for i in 0..5000 {
            s.robots.push(RobotConfig {
                name: format!("r{i}"),
                ..r.clone()
            });
        }
        s.robots.push(RobotConfig {
            name: "r42".into(),
            ..r
        });
        s.network.topology = Topology::Tree(3);
        let err = s.validate().err().map(|e| e.to_string()).unwrap_or_default();
        assert!(
            err.contains("field `robots[5003].name`: `r42` is used twice (first by robots[45])"),
            "{err}"
        );
    }

    #[test]
    fn network_words_are_the_command_line_s_and_the_snake_case_ones_too() {
        use crate::network::{ChannelRule, Hosts, NetworkConfig};
        for (text, hosts, rule) in [
            (
                "hosts = \"per-robot\"\nchannel_rule = \"commit-on-send\"",
                Hosts::PerRobot,
                ChannelRule::CommitOnSend,
            ),
            (
                "hosts = \"per_robot\"\nchannel_rule = \"commit_on_send\"",
                Hosts::PerRobot,
                ChannelRule::CommitOnSend,
            ),
            ("hosts = \"single\"", Hosts::Single, ChannelRule::Acknowledged),
        ] {
            let n: NetworkConfig = toml::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!((n.hosts, n.channel_rule), (hosts, rule), "{text}");
        }
        assert!(toml::from_str::<NetworkConfig>("hosts = \"per robot\"").is_err());
    }
}
