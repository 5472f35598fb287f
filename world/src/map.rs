//! ROS map_server occupancy maps, read as Nav2 Jazzy's `nav2_map_server/src/map_io.cpp` reads them
//! (Jazzy 1.3.7 and later, the same in Kilted and Rolling): inclusive thresholds on an occupancy
//! probability computed in float, colour turned to grey by Rec. 601 luma, transparent pixels unknown,
//! graded costs in scale mode, 0..=100 as read in raw mode, and a yawed origin. Two additions: a `~/`
//! in `image:` is expanded too, and unknown YAML keys come back as warnings.

mod pixels;
mod rotate;
mod values;

use crate::raycast::GridGeometry;
use std::path::{Path, PathBuf};

use serde::Deserialize;

pub use values::BLOCKED_FROM;

/// Pixel sizes a map may have, in metres.
pub const MIN_RESOLUTION_M: f64 = 0.001;
pub const MAX_RESOLUTION_M: f64 = 100.0;
/// Largest origin coordinate, in metres.
pub const MAX_ORIGIN_M: f64 = 1e7;
/// Pixels a map image may have (8192 x 8192).
pub const MAX_PIXELS: usize = 1 << 26;
/// Cells a yawed map may have once resampled: a square turned by 45 degrees doubles its box.
pub const MAX_ROTATED_CELLS: usize = 2 * MAX_PIXELS;

/// What one map cell is for the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    Free,
    Occupied,
    Unknown,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct MapError {
    pub path: PathBuf,
    pub problem: String,
}

fn map_err(path: &Path, problem: impl Into<String>) -> MapError {
    MapError {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

/// Real map files carry keys of their own (saver settings, notes), so other keys are warned about,
/// not refused.
#[derive(Debug, Deserialize)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    #[serde(default)]
    negate: Negate,
    occupied_thresh: f64,
    free_thresh: f64,
    /// Read as Nav2 reads it, in any case.
    #[serde(default)]
    mode: Option<String>,
}

/// The keys `MapYaml` reads.
const KEYS: [&str; 7] = [
    "image",
    "resolution",
    "origin",
    "negate",
    "occupied_thresh",
    "free_thresh",
    "mode",
];

/// ROS writes `negate` as 0/1 or as a bool.
#[derive(Debug, Default, Deserialize)]
#[serde(untagged)]
enum Negate {
    #[default]
    Unset,
    Int(i64),
    Bool(bool),
}

/// An occupancy grid in the ROS `map` frame: row 0 is the bottom of the map, x grows with the column.
#[derive(Debug, Clone)]
pub struct OccupancyMap {
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin_m: [f64; 2],
    cells: Vec<Cell>,
    /// The OccupancyGrid values where `cells` does not imply them (scale and raw modes).
    values: Option<Vec<i8>>,
    pub source: PathBuf,
    /// Chebyshev clearance of free space, built on the first `cast_free` (the simulator's rays).
    free_clearance: std::sync::OnceLock<Vec<u16>>,
}

impl OccupancyMap {
    pub fn new(width: usize, height: usize, resolution_m: f64, origin_m: [f64; 2], cells: Vec<Cell>) -> Self {
        assert_eq!(cells.len(), width * height, "cell count must match the size");
        Self {
            width,
            height,
            resolution_m,
            origin_m,
            cells,
            values: None,
            source: PathBuf::new(),
            free_clearance: std::sync::OnceLock::new(),
        }
    }

    /// Loads a map_server YAML and the image it names; warnings are dropped (see `load_with_warnings`).
    pub fn load(yaml_path: &Path) -> Result<Self, MapError> {
        Self::load_with_warnings(yaml_path).map(|(map, _)| map)
    }

    /// Loads a map_server YAML and the image it names, with a line per unknown key
    /// (`<file>: unknown key `foo` ignored`) for the caller to show: the loader prints nothing.
    pub fn load_with_warnings(yaml_path: &Path) -> Result<(Self, Vec<String>), MapError> {
        let home = std::env::var_os("HOME").map(PathBuf::from);
        Self::load_from(yaml_path, home.as_deref())
    }

    /// `load_with_warnings` with the home folder given, so that `~/` can be tested without touching HOME.
    fn load_from(yaml_path: &Path, home: Option<&Path>) -> Result<(Self, Vec<String>), MapError> {
        Self::from_files(&MapFiles::read_from(yaml_path, home)?)
    }

    /// The map from its files as read (`MapFiles::read`): no file is opened.
    pub fn from_files(files: &MapFiles) -> Result<(Self, Vec<String>), MapError> {
        let yaml_path = &files.yaml_path;
        let (params, warnings) = Params::parse(yaml_path, &files.yaml)?;
        let pixels = pixels::decode(&files.image_path, &files.image)?;
        let Params {
            resolution,
            origin,
            negate,
            occ_t,
            free_t,
            mode,
            ..
        } = params;
        let rules = values::Rules {
            negate,
            occupied: occ_t,
            free: free_t,
            mode,
        };
        let (mut w, mut h) = (pixels.width, pixels.height);
        let mut grid = vec![values::UNKNOWN; w * h];
        for img_row in 0..h {
            let row = h - 1 - img_row;
            for col in 0..w {
                grid[row * w + col] = rules.value(pixels.at(col, img_row));
            }
        }
        drop(pixels);
        let mut origin_m = [origin[0], origin[1]];
        let yaw = origin[2];
        if yaw != 0.0 {
            let src = rotate::Source {
                cells: &grid,
                width: w,
                height: h,
                resolution_m: resolution,
            };
            let turned =
                rotate::resample(&src, origin_m, yaw, values::UNKNOWN, MAX_ROTATED_CELLS).ok_or_else(|| {
                    map_err(
                        yaml_path,
                        format!("field `origin`: turned by its yaw the map needs more than {MAX_ROTATED_CELLS} cells"),
                    )
                })?;
            (w, h, origin_m, grid) = (turned.width, turned.height, turned.origin_m, turned.cells);
        }
        let cells = grid.iter().map(|&v| values::cell_of(v)).collect();
        // Trinary values are implied by the cells.
        let values = (mode != MapMode::Trinary).then_some(grid);
        let map = Self {
            width: w,
            height: h,
            resolution_m: resolution,
            origin_m,
            cells,
            values,
            source: yaml_path.clone(),
            free_clearance: std::sync::OnceLock::new(),
        };
        Ok((map, warnings))
    }

    pub fn cell(&self, col: usize, row: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    /// The ROS OccupancyGrid value of a cell: -1 unknown, 0 free .. 100 occupied. In scale mode the
    /// graded costs between; `cell` calls one `BLOCKED_FROM` or more Occupied, less Free.
    pub fn occupancy(&self, col: usize, row: usize) -> i8 {
        let i = row * self.width + col;
        match &self.values {
            Some(v) => v[i],
            None => values::value_of(self.cells[i]),
        }
    }

    pub fn geometry(&self) -> GridGeometry {
        GridGeometry {
            width: self.width,
            height: self.height,
            resolution_m: self.resolution_m,
            origin_m: self.origin_m,
        }
    }

    /// Distance from (x, y) along `angle_rad` to the first cell that is not free (or the map's edge),
    /// capped at `max_range_m`: `GridGeometry::cast` over this map, jumping through open space.
    pub fn cast_free(&self, x_m: f64, y_m: f64, angle_rad: f64, max_range_m: f64) -> f64 {
        self.cast_free_dir(x_m, y_m, [angle_rad.cos(), angle_rad.sin()], max_range_m)
    }

    pub fn cast_free_dir(&self, x_m: f64, y_m: f64, dir: [f64; 2], max_range_m: f64) -> f64 {
        let not_free = |c: usize, r: usize| self.cells[r * self.width + c] != Cell::Free;
        self.geometry()
            .cast_dir_clear(not_free, self.clearance(), x_m, y_m, dir, max_range_m)
    }

    fn clearance(&self) -> &[u16] {
        self.free_clearance.get_or_init(|| {
            crate::raycast::chebyshev_clearance(&self.geometry(), |c, r| self.cells[r * self.width + c] != Cell::Free)
        })
    }

    /// Whether a disc of `radius_m` at (x, y) touches only free cells. In open space one lookup of the
    /// clearance map answers; near obstacles the cells the disc reaches are checked.
    pub fn disc_is_free(&self, x_m: f64, y_m: f64, radius_m: f64) -> bool {
        let Some((c, r)) = self.world_to_cell(x_m, y_m) else {
            return false;
        };
        let n = (radius_m / self.resolution_m).ceil();
        if f64::from(self.clearance()[r * self.width + c]) > n {
            return true;
        }
        self.disc_is_free_exact(c, r, x_m, y_m, radius_m)
    }

    fn disc_is_free_exact(&self, c0: usize, r0: usize, x: f64, y: f64, radius: f64) -> bool {
        let n = (radius / self.resolution_m).ceil() as i64;
        let res = self.resolution_m;
        for dr in -n..=n {
            for dc in -n..=n {
                let (c, r) = (c0 as i64 + dc, r0 as i64 + dr);
                // Cells whose nearest point lies within the radius.
                let dx = ((self.origin_m[0] + (c as f64 + 0.5) * res - x).abs() - 0.5 * res).max(0.0);
                let dy = ((self.origin_m[1] + (r as f64 + 0.5) * res - y).abs() - 0.5 * res).max(0.0);
                if dx * dx + dy * dy > radius * radius {
                    continue;
                }
                let inside = c >= 0 && r >= 0 && c < self.width as i64 && r < self.height as i64;
                if !inside || self.cell(c as usize, r as usize) != Cell::Free {
                    return false;
                }
            }
        }
        true
    }

    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// Free for robots and for the target; unknown and outside count as blocked.
    pub fn is_free_at(&self, x_m: f64, y_m: f64) -> bool {
        match self.world_to_cell(x_m, y_m) {
            Some((c, r)) => self.cell(c, r) == Cell::Free,
            None => false,
        }
    }

    pub fn world_to_cell(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let fx = (x_m - self.origin_m[0]) / self.resolution_m;
        let fy = (y_m - self.origin_m[1]) / self.resolution_m;
        if fx < 0.0 || fy < 0.0 || !fx.is_finite() || !fy.is_finite() {
            return None;
        }
        let (c, r) = (fx as usize, fy as usize);
        (c < self.width && r < self.height).then_some((c, r))
    }

    pub fn width_m(&self) -> f64 {
        self.width as f64 * self.resolution_m
    }

    pub fn height_m(&self) -> f64 {
        self.height as f64 * self.resolution_m
    }

    pub fn count(&self, kind: Cell) -> usize {
        self.cells.iter().filter(|c| **c == kind).count()
    }
}

/// What a map YAML says, checked.
struct Params {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    negate: bool,
    occ_t: f64,
    free_t: f64,
    mode: MapMode,
}

impl Params {
    fn parse(yaml_path: &Path, text: &str) -> Result<(Self, Vec<String>), MapError> {
        let yaml: MapYaml =
            serde_norway::from_str(text).map_err(|e| map_err(yaml_path, format!("bad map YAML: {e}")))?;
        let keys: serde_norway::Mapping =
            serde_norway::from_str(text).map_err(|e| map_err(yaml_path, format!("bad map YAML: {e}")))?;
        let warnings = keys
            .keys()
            .filter(|k| !k.as_str().is_some_and(|k| KEYS.contains(&k)))
            .map(|k| {
                let name = match k.as_str() {
                    Some(s) => s.to_string(),
                    None => serde_norway::to_string(k).unwrap_or_default().trim().to_string(),
                };
                format!("{}: unknown key `{name}` ignored", yaml_path.display())
            })
            .collect();
        let resolution = yaml.resolution;
        if !(MIN_RESOLUTION_M..=MAX_RESOLUTION_M).contains(&resolution) {
            return Err(map_err(
                yaml_path,
                format!(
                    "field `resolution` must be in [{MIN_RESOLUTION_M}, {MAX_RESOLUTION_M}] m per pixel, got {resolution}"
                ),
            ));
        }
        if yaml.origin.len() != 3 || yaml.origin.iter().any(|v| v.is_nan() || v.abs() > MAX_ORIGIN_M) {
            return Err(map_err(
                yaml_path,
                format!("field `origin` must be [x, y, yaw] with three numbers of at most {MAX_ORIGIN_M} in size"),
            ));
        }
        let (occ_t, free_t) = (yaml.occupied_thresh, yaml.free_thresh);
        let in_unit = |v: f64| (0.0..=1.0).contains(&v);
        if !in_unit(occ_t) || !in_unit(free_t) {
            return Err(map_err(
                yaml_path,
                format!("thresholds must lie in [0, 1], got occupied_thresh {occ_t}, free_thresh {free_t}"),
            ));
        }
        if free_t >= occ_t {
            return Err(map_err(
                yaml_path,
                format!("free_thresh ({free_t}) must be below occupied_thresh ({occ_t})"),
            ));
        }
        let negate = match yaml.negate {
            Negate::Unset => false,
            Negate::Bool(b) => b,
            Negate::Int(0) => false,
            Negate::Int(1) => true,
            Negate::Int(v) => {
                return Err(map_err(yaml_path, format!("field `negate` must be 0 or 1, got {v}")));
            }
        };
        let mode = match yaml.mode.as_deref().map(str::to_lowercase).as_deref() {
            None | Some("trinary") => MapMode::Trinary,
            Some("scale") => MapMode::Scale,
            Some("raw") => MapMode::Raw,
            Some(_) => {
                let got = yaml.mode.unwrap_or_default();
                return Err(map_err(
                    yaml_path,
                    format!("field `mode` must be trinary, scale or raw, got `{got}`"),
                ));
            }
        };
        if yaml.image.is_empty() {
            return Err(map_err(yaml_path, "field `image` is empty"));
        }
        let params = Self {
            image: yaml.image,
            resolution,
            origin: yaml.origin,
            negate,
            occ_t,
            free_t,
            mode,
        };
        Ok((params, warnings))
    }
}

/// A map's two files as read: the launcher of a run reads them once and hands them to its processes.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct MapFiles {
    pub yaml_path: PathBuf,
    pub yaml: String,
    pub image_path: PathBuf,
    pub image: Vec<u8>,
}

impl MapFiles {
    /// Reads a map_server YAML (checked) and the image it names, as `OccupancyMap::load` does.
    pub fn read(yaml_path: &Path) -> Result<Self, MapError> {
        let home = std::env::var_os("HOME").map(PathBuf::from);
        Self::read_from(yaml_path, home.as_deref())
    }

    fn read_from(yaml_path: &Path, home: Option<&Path>) -> Result<Self, MapError> {
        let yaml_path = crate::files::expand_home_with(yaml_path, home);
        let yaml = crate::files::read_text(&yaml_path, crate::files::MAX_YAML_BYTES)
            .map_err(|e| map_err(&yaml_path, format!("cannot read: {e}")))?;
        // The YAML is checked before its image is read: its errors come first.
        let (params, _) = Params::parse(&yaml_path, &yaml)?;
        let image_path = {
            let p = crate::files::expand_home_with(Path::new(&params.image), home);
            if p.is_absolute() {
                p
            } else {
                yaml_path.parent().unwrap_or(Path::new(".")).join(p)
            }
        };
        let image = pixels::read_bytes(&image_path)?;
        Ok(Self {
            yaml_path,
            yaml,
            image_path,
            image,
        })
    }
}

/// Writes a trinary map as a P5 PGM plus its YAML (free 254, occupied 0, unknown 205, as ROS savers do).
pub fn save_pgm_map(map: &OccupancyMap, yaml_path: &Path) -> std::io::Result<()> {
    let pgm_path = yaml_path.with_extension("pgm");
    let mut out = format!("P5\n{} {}\n255\n", map.width, map.height).into_bytes();
    for img_row in 0..map.height {
        let row = map.height - 1 - img_row;
        for col in 0..map.width {
            out.push(match map.cell(col, row) {
                Cell::Free => 254,
                Cell::Occupied => 0,
                Cell::Unknown => 205,
            });
        }
    }
    std::fs::write(&pgm_path, out)?;
    let image_name = pgm_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let yaml = format!(
        "image: {image_name}\nmode: trinary\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        map.resolution_m, map.origin_m[0], map.origin_m[1]
    );
    std::fs::write(yaml_path, yaml)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilde_in_the_yaml_path_and_in_image_is_the_home_folder() {
        let home = std::env::temp_dir().join(format!("asn-map-home-{}", std::process::id()));
        let maps = home.join("maps");
        std::fs::create_dir_all(&maps).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(maps.join("m.pgm"), b"P5\n2 1\n255\n\x00\xfe").unwrap_or_else(|e| panic!("{e}"));
        let yaml = |image: &str| {
            let text = format!(
                "image: {image}\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
            );
            std::fs::write(maps.join("m.yaml"), text).unwrap_or_else(|e| panic!("{e}"));
        };
        let given = Path::new("~/maps/m.yaml");
        // Relative to the expanded YAML's folder, and `~/` in `image:` itself.
        let mut loaded = Vec::new();
        for image in ["m.pgm", "~/maps/m.pgm"] {
            yaml(image);
            loaded.push(OccupancyMap::load_from(given, Some(&home)).map(|(m, _)| (m.cells().to_vec(), m.source)));
        }
        // Without a home the path stays as written, and the error names it.
        let unexpanded = OccupancyMap::load_from(given, None)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        let _ = std::fs::remove_dir_all(&home);
        for got in loaded {
            let (cells, source) = got.unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(cells, [Cell::Occupied, Cell::Free]);
            assert_eq!(source, maps.join("m.yaml"));
        }
        assert!(unexpanded.starts_with("~/maps/m.yaml: cannot read"), "{unexpanded}");
    }

    #[test]
    fn disc_check_answers_as_the_cell_by_cell_check_does() {
        let map = crate::acfr::draw();
        let mut next = crate::test_uniform(99);
        let (mut open, mut near) = (0, 0);
        for _ in 0..20_000 {
            let (x, y, radius) = (next() * 16.0, next() * 14.0, 0.05 + next() * 0.6);
            let Some((c, r)) = map.world_to_cell(x, y) else {
                panic!("({x}, {y}) is on the 16 x 14 m map");
            };
            let exact = map.disc_is_free_exact(c, r, x, y, radius);
            assert_eq!(
                map.disc_is_free(x, y, radius),
                exact,
                "disc of {radius} m at ({x}, {y})"
            );
            if exact {
                open += 1;
            } else {
                near += 1;
            }
        }
        // Both answers must be exercised for the comparison to mean anything.
        assert!(open > 1000 && near > 1000, "{open} free, {near} not");
    }
}
