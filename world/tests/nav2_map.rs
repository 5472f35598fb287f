//! The map loader against Nav2 Jazzy's map_io, one test per rule, on small images written per test.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use asn_world::{Cell, OccupancyMap};

/// A folder of its own for one test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("asn-nav2-map-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{e}"));
        Self(d)
    }

    /// Writes `m.yaml` naming `image`, with `extra` YAML lines.
    fn yaml(&self, image: &str, extra: &str) -> PathBuf {
        let y = self.0.join("m.yaml");
        let text = format!("image: {image}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n{extra}");
        std::fs::write(&y, text).unwrap_or_else(|e| panic!("{e}"));
        y
    }

    fn pgm(&self, w: usize, h: usize, px: &[u8]) {
        let mut v = format!("P5\n{w} {h}\n255\n").into_bytes();
        v.extend_from_slice(px);
        std::fs::write(self.0.join("m.pgm"), v).unwrap_or_else(|e| panic!("{e}"));
    }

    fn png(&self, w: u32, h: u32, px: &[u8], colour: image::ExtendedColorType) {
        image::save_buffer(self.0.join("m.png"), px, w, h, colour).unwrap_or_else(|e| panic!("{e}"));
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const THRESH: &str = "occupied_thresh: 0.65\nfree_thresh: 0.25\n";

fn load(y: &Path) -> OccupancyMap {
    OccupancyMap::load(y).unwrap_or_else(|e| panic!("{e}"))
}

/// The cells of a one-row map, left to right.
fn row_cells(m: &OccupancyMap) -> Vec<Cell> {
    (0..m.width).map(|c| m.cell(c, 0)).collect()
}

fn row_values(m: &OccupancyMap) -> Vec<i8> {
    (0..m.width).map(|c| m.occupancy(c, 0)).collect()
}

#[test]
fn thresholds_are_inclusive() {
    let d = Scratch::new("inclusive");
    // p = 1 - grey / 255 in float: 102 gives exactly 0.6f, 51 exactly 0.8f; 77 lies between.
    d.pgm(3, 1, &[102, 51, 77]);
    let y = d.yaml("m.pgm", "occupied_thresh: 0.8\nfree_thresh: 0.6\n");
    let m = load(&y);
    assert_eq!(row_cells(&m), [Cell::Free, Cell::Occupied, Cell::Unknown]);
    assert_eq!(row_values(&m), [0, 100, -1]);
    // With negate p = grey / 255: 51 is exactly 0.2f, free at free_thresh 0.2.
    std::fs::write(
        &y,
        "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 1\nfree_thresh: 0.2\noccupied_thresh: 0.4\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    d.pgm(3, 1, &[51, 102, 77]);
    assert_eq!(row_cells(&load(&y)), [Cell::Free, Cell::Occupied, Cell::Unknown]);
}

#[test]
fn colour_is_grey_by_rec_601_luma() {
    let d = Scratch::new("colour");
    // Red, green, blue, yellow, a grey; 601 luma: 76, 149, 29, 225, 100 (GraphicsMagick truncates).
    let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 0, 100, 100, 100];
    d.png(5, 1, &rgb, image::ExtendedColorType::Rgb8);
    // free 0, occupied 1: scale mode shows round(100 * p), p = 1 - grey / 255, so the grey is visible.
    let y = d.yaml("m.png", "mode: scale\noccupied_thresh: 1.0\nfree_thresh: 0.0\n");
    let expect = |grey: u8| ((1.0f32 - f32::from(grey) / 255.0) * 100.0).round() as i8;
    assert_eq!(row_values(&load(&y)), [76, 149, 29, 225, 100].map(expect));
    // Green is unknown by luma (p 0.42); a channel mean (85, p 0.67) would call it occupied.
    d.yaml("m.png", THRESH);
    assert_eq!(load(&y).cell(1, 0), Cell::Unknown);
    // An opaque RGBA image reads the same.
    let rgba: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
    d.png(5, 1, &rgba, image::ExtendedColorType::Rgba8);
    d.yaml("m.png", "mode: scale\noccupied_thresh: 1.0\nfree_thresh: 0.0\n");
    assert_eq!(row_values(&load(&y)), [76, 149, 29, 225, 100].map(expect));
}

#[test]
fn alpha_below_255_is_unknown_in_trinary_and_scale() {
    let d = Scratch::new("alpha");
    // Black opaque, black at alpha 254, white transparent, white opaque, mid grey opaque.
    let px = [
        0, 0, 0, 255, 0, 0, 0, 254, 255, 255, 255, 0, 255, 255, 255, 255, 128, 128, 128, 255,
    ];
    d.png(5, 1, &px, image::ExtendedColorType::Rgba8);
    let y = d.yaml("m.png", THRESH);
    assert_eq!(
        row_cells(&load(&y)),
        [Cell::Occupied, Cell::Unknown, Cell::Unknown, Cell::Free, Cell::Unknown]
    );
    d.yaml("m.png", &format!("mode: scale\n{THRESH}"));
    assert_eq!(row_values(&load(&y)), [100, -1, -1, 0, 62]);
    // Grey with alpha too.
    d.png(3, 1, &[0, 255, 0, 200, 254, 255], image::ExtendedColorType::La8);
    d.yaml("m.png", THRESH);
    assert_eq!(row_cells(&load(&y)), [Cell::Occupied, Cell::Unknown, Cell::Free]);
    // Raw mode reads the grey alone, as Nav2 does.
    d.png(2, 1, &[7, 0, 60, 255], image::ExtendedColorType::La8);
    d.yaml("m.png", &format!("mode: raw\n{THRESH}"));
    assert_eq!(row_values(&load(&y)), [7, 60]);
}

#[test]
fn scale_mode_grades_between_the_thresholds() {
    let d = Scratch::new("scale");
    // p: 1.0, 0.0039, 0.196, 0.498, 0.373, 0.451, 0.447.
    d.pgm(7, 1, &[0, 254, 205, 128, 160, 140, 141]);
    let y = d.yaml("m.pgm", &format!("mode: scale\n{THRESH}"));
    let m = load(&y);
    // round(100 (p - 0.25) / 0.4): 62.0, 30.6, 50.2, 49.3.
    assert_eq!(row_values(&m), [100, 0, 0, 62, 31, 50, 49]);
    use Cell::{Free, Occupied};
    assert_eq!(row_cells(&m), [Occupied, Free, Free, Occupied, Free, Occupied, Free]);
    assert_eq!(asn_world::map::BLOCKED_FROM, 50);
    // The same image in trinary mode: the graded ones are unknown, and `occupancy` follows the cells.
    d.yaml("m.pgm", THRESH);
    let m = load(&y);
    assert_eq!(row_values(&m), [100, 0, 0, -1, -1, -1, -1]);
}

#[test]
fn raw_mode_keeps_0_to_100_and_the_rest_is_unknown() {
    let d = Scratch::new("raw");
    d.pgm(8, 1, &[0, 37, 49, 50, 100, 101, 127, 255]);
    // Nav2 lower-cases the mode.
    let y = d.yaml("m.pgm", &format!("mode: Raw\n{THRESH}"));
    let m = load(&y);
    assert_eq!(row_values(&m), [0, 37, 49, 50, 100, -1, -1, -1]);
    use Cell::{Free, Occupied, Unknown};
    assert_eq!(
        row_cells(&m),
        [Free, Free, Free, Occupied, Occupied, Unknown, Unknown, Unknown]
    );
}

/// Where Nav2 puts the centre of grid cell (col, row) (rows bottom-up) of a yawed map.
fn world_of(origin: [f64; 3], res: f64, col: usize, row: usize) -> (f64, f64) {
    let (s, c) = origin[2].sin_cos();
    let (u, v) = ((col as f64 + 0.5) * res, (row as f64 + 0.5) * res);
    (origin[0] + c * u - s * v, origin[1] + s * u + c * v)
}

fn yawed(d: &Scratch, w: usize, h: usize, occupied: &[(usize, usize)], origin: [f64; 3]) -> OccupancyMap {
    // Free everywhere but the given grid cells (col, row from the bottom).
    let mut px = vec![254u8; w * h];
    for &(c, r) in occupied {
        px[(h - 1 - r) * w + c] = 0;
    }
    d.pgm(w, h, &px);
    let y = d.0.join("m.yaml");
    let text = format!(
        "image: m.pgm\nresolution: 0.1\norigin: [{}, {}, {}]\nnegate: 0\n{THRESH}",
        origin[0], origin[1], origin[2]
    );
    std::fs::write(&y, text).unwrap_or_else(|e| panic!("{e}"));
    load(&y)
}

#[test]
fn a_quarter_turned_origin_puts_each_pixel_where_nav2_does() {
    let d = Scratch::new("yaw90");
    let origin = [1.0, 2.0, PI / 2.0];
    let (w, h) = (6, 4);
    let m = yawed(&d, w, h, &[(4, 1)], origin);
    assert_eq!((m.width, m.height), (h, w), "a quarter turn swaps the sides");
    assert_eq!(m.count(Cell::Occupied), 1);
    assert_eq!(m.count(Cell::Free), w * h - 1);
    assert_eq!(m.count(Cell::Unknown), 0, "nothing of the box lies outside the image");
    let (x, y) = world_of(origin, 0.1, 4, 1);
    assert!((x - 0.85).abs() < 1e-9 && (y - 2.45).abs() < 1e-9, "({x}, {y})");
    let (c, r) = m
        .world_to_cell(x, y)
        .unwrap_or_else(|| panic!("({x}, {y}) is on the map"));
    assert_eq!(m.cell(c, r), Cell::Occupied);
    // The bounding box runs from x = 1 - 0.4 to 1, y = 2 to 2.6.
    assert!((m.origin_m[0] - 0.6).abs() < 1e-9 && (m.origin_m[1] - 2.0).abs() < 1e-9);
}

#[test]
fn a_30_degree_origin_turns_the_image_about_it() {
    let d = Scratch::new("yaw30");
    let origin = [-3.0, 0.5, PI / 6.0];
    let (w, h) = (40, 20);
    // A 3 x 3 block about (10, 5): the nearest-cell resample keeps its middle cell's centre inside.
    let block: Vec<(usize, usize)> = (9..=11).flat_map(|c| (4..=6).map(move |r| (c, r))).collect();
    let m = yawed(&d, w, h, &block, origin);
    // Box: 40 cos 30 + 20 sin 30 = 44.6 by 40 sin 30 + 20 cos 30 = 37.3 cells.
    assert_eq!((m.width, m.height), (45, 38));
    let (x, y) = world_of(origin, 0.1, 10, 5);
    let (c, r) = m
        .world_to_cell(x, y)
        .unwrap_or_else(|| panic!("({x}, {y}) is on the map"));
    assert_eq!(m.cell(c, r), Cell::Occupied, "the block's middle at ({x}, {y})");
    // Every occupied cell's centre lies in the turned block.
    let (s, co) = origin[2].sin_cos();
    for r in 0..m.height {
        for c in 0..m.width {
            let cx = m.origin_m[0] + (c as f64 + 0.5) * 0.1 - origin[0];
            let cy = m.origin_m[1] + (r as f64 + 0.5) * 0.1 - origin[1];
            let (u, v) = ((co * cx + s * cy) / 0.1, (-s * cx + co * cy) / 0.1);
            let in_block = (9.0..12.0).contains(&u) && (4.0..7.0).contains(&v);
            assert_eq!(
                m.cell(c, r) == Cell::Occupied,
                in_block,
                "cell ({c}, {r}) at ({u}, {v})"
            );
            let in_image = u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64;
            assert_eq!(m.cell(c, r) == Cell::Unknown, !in_image, "cell ({c}, {r})");
        }
    }
    // A free pixel far from the block stays free.
    let (x, y) = world_of(origin, 0.1, 30, 15);
    assert!(m.is_free_at(x, y));
}

#[test]
fn unknown_keys_are_warnings_naming_the_file_and_the_key() {
    let d = Scratch::new("keys");
    d.pgm(2, 1, &[0, 254]);
    let y = d.yaml(
        "m.pgm",
        &format!("{THRESH}saved_by: slam_toolbox\n\"comment\": a depot\n"),
    );
    let (m, warnings) = OccupancyMap::load_with_warnings(&y).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(row_cells(&m), [Cell::Occupied, Cell::Free]);
    let file = y.display();
    assert_eq!(
        warnings,
        [
            format!("{file}: unknown key `saved_by` ignored"),
            format!("{file}: unknown key `comment` ignored"),
        ]
    );
    assert!(load(&y).width == 2, "`load` takes such a map too");
    d.yaml("m.pgm", THRESH);
    let (_, none) = OccupancyMap::load_with_warnings(&y).unwrap_or_else(|e| panic!("{e}"));
    assert!(none.is_empty(), "{none:?}");
    // A known key with a bad value is still an error naming the file and the field.
    d.yaml("m.pgm", "occupied_thresh: high\nfree_thresh: 0.25\n");
    let e = OccupancyMap::load(&y).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(
        e.contains("m.yaml") && e.contains("occupied_thresh") && !e.contains('\n'),
        "{e}"
    );
}

#[test]
fn the_depot_and_the_checked_in_maps_keep_their_cells() {
    // (width, height, free, occupied, unknown) as the Humble-style loader counted them.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cases = [
        ("../configs/maps/acfr.yaml", (320, 280, 75578, 14022, 0)),
        ("../configs/maps/office-60x40.yaml", (600, 400, 224894, 15106, 0)),
        ("../configs/maps/depot.yaml", (604, 307, 179481, 5947, 0)),
    ];
    for (path, counts) in cases {
        let yaml = root.join(path);
        let (m, warnings) = OccupancyMap::load_with_warnings(&yaml).unwrap_or_else(|e| panic!("{e}"));
        let got = (
            m.width,
            m.height,
            m.count(Cell::Free),
            m.count(Cell::Occupied),
            m.count(Cell::Unknown),
        );
        assert_eq!(got, counts, "{path}");
        assert!(warnings.is_empty(), "{path}: {warnings:?}");
    }
}
