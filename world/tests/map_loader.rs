//! The map loader against ROS semantics: the real depot map, and each kind of bad map.

use std::path::{Path, PathBuf};

use asn_world::{Cell, OccupancyMap};

/// A folder of the test's own, removed when the test ends.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scratch(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("asn-map-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{e}"));
    Scratch(d)
}

const YAML: &str =
    "image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

fn write(dir: &Path, yaml: &str, pgm: &[u8]) -> PathBuf {
    std::fs::write(dir.join("m.pgm"), pgm).unwrap_or_else(|e| panic!("{e}"));
    let y = dir.join("m.yaml");
    std::fs::write(&y, yaml).unwrap_or_else(|e| panic!("{e}"));
    y
}

fn pgm(w: usize, h: usize, px: &[u8]) -> Vec<u8> {
    let mut v = format!("P5\n# made by a test\n{w} {h}\n255\n").into_bytes();
    v.extend_from_slice(px);
    v
}

#[test]
fn small_map_rows_thresholds_and_ascii_pgm() {
    let d = scratch("small");
    // Image row 0 is the top: the occupied pixel (0) in the top-left lands in grid row 1.
    let y = write(&d, YAML, &pgm(2, 2, &[0, 254, 205, 254]));
    let m = OccupancyMap::load(&y).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.cell(0, 1), Cell::Occupied);
    assert_eq!(m.cell(1, 1), Cell::Free);
    assert_eq!(m.cell(0, 0), Cell::Unknown, "205 stays unknown with free_thresh 0.196");
    std::fs::write(d.join("m.pgm"), "P2\n# ascii\n2 2\n255\n0 254\n205 254\n").unwrap_or_else(|e| panic!("{e}"));
    let m2 = OccupancyMap::load(&y).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m2.cells(), m.cells());
    let neg = write(
        &d,
        &YAML.replace("negate: 0", "negate: 1"),
        &pgm(2, 2, &[0, 254, 205, 254]),
    );
    let m3 = OccupancyMap::load(&neg).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m3.cell(0, 1), Cell::Free);
    assert_eq!(m3.cell(1, 1), Cell::Occupied);
}

#[test]
fn depot_map_loads_with_ros_meaning() {
    let yaml = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/depot.yaml");
    let m = OccupancyMap::load(&yaml).unwrap_or_else(|e| panic!("{e}"));
    // Count from the raw bytes with Nav2's rule (inclusive, in float), independently of the loader.
    let bytes = std::fs::read(yaml.with_file_name("depot.pgm")).unwrap_or_else(|e| panic!("{e}"));
    let (w, h) = (604usize, 307usize);
    let data = &bytes[bytes.len() - w * h..];
    let occ = |v: u8| 1.0 - f32::from(v) / 255.0;
    let free = data.iter().filter(|&&v| occ(v) <= 0.25).count();
    let occupied = data.iter().filter(|&&v| occ(v) >= 0.65).count();
    assert_eq!((m.width, m.height), (w, h));
    assert_eq!(m.count(Cell::Free), free);
    assert_eq!(m.count(Cell::Occupied), occupied);
    assert_eq!(m.count(Cell::Unknown), w * h - free - occupied);
    assert!(
        data.contains(&205) && free > w * h / 2,
        "grey 205 pixels load as free (free_thresh 0.25)"
    );
    assert!((m.resolution_m - 0.05).abs() < 1e-12);
}

fn error_of(name: &str, yaml: &str, image: &[u8]) -> String {
    let d = scratch(name);
    let y = write(&d, yaml, image);
    match OccupancyMap::load(&y) {
        Ok(_) => panic!("{name}: a bad map loaded"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_maps_give_one_clear_error_each() {
    let good = pgm(2, 2, &[0, 254, 205, 254]);
    let cases: Vec<(&str, String, Vec<u8>, &str)> = vec![
        (
            "missing",
            YAML.replace("m.pgm", "nothere.pgm"),
            good.clone(),
            "cannot read map image",
        ),
        ("magic", YAML.to_string(), b"GIF89a....".to_vec(), "wrong magic"),
        ("truncated", YAML.to_string(), pgm(2, 2, &[0, 254, 205]), "truncated"),
        (
            "oversize",
            YAML.to_string(),
            pgm(2, 2, &[0, 254, 205, 254, 1, 2]),
            "disagrees with its header",
        ),
        ("res0", YAML.replace("0.05", "0"), good.clone(), "resolution"),
        ("resnan", YAML.replace("0.05", ".nan"), good.clone(), "resolution"),
        ("thresh", YAML.replace("0.65", "1.5"), good.clone(), "[0, 1]"),
        (
            "order",
            YAML.replace("0.196", "0.7"),
            good.clone(),
            "below occupied_thresh",
        ),
        ("mode", format!("{YAML}mode: fancy\n"), good.clone(), "fancy"),
    ];
    for (name, yaml, image, expect) in cases {
        let e = error_of(name, &yaml, &image);
        assert!(e.contains(expect), "{name}: `{e}` should mention `{expect}`");
        assert!(
            e.contains(".yaml") || e.contains(".pgm"),
            "{name}: `{e}` should name the file"
        );
        assert!(!e.contains('\n'), "{name}: one line");
    }
}

#[test]
fn the_checked_in_office_map_is_the_generators_output() {
    let yaml = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/acfr.yaml");
    let m = OccupancyMap::load(&yaml).unwrap_or_else(|e| panic!("{e}"));
    let drawn = asn_world::acfr::draw();
    assert_eq!((m.width, m.height), (drawn.width, drawn.height));
    assert!(
        m.cells() == drawn.cells(),
        "configs/maps/acfr.pgm is stale: run `asn map acfr`"
    );
}

#[test]
fn generated_office_floors_load_back_as_drawn() {
    let dir = scratch("generated");
    for (w, h, rooms, seed, res) in [(20.0, 15.0, 6, 1, 0.05), (100.0, 60.0, 40, 7, 0.1)] {
        let spec = asn_world::office::OfficeSpec {
            width_m: w,
            height_m: h,
            rooms,
            seed,
            resolution_m: res,
        };
        let drawn = asn_world::office::generate(&spec).unwrap_or_else(|e| panic!("{e}"));
        let yaml = dir.join(format!("office-{w}x{h}.yaml"));
        asn_world::map::save_pgm_map(&drawn, &yaml).unwrap_or_else(|e| panic!("{e}"));
        let m = OccupancyMap::load(&yaml).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((m.width, m.height, m.resolution_m), (drawn.width, drawn.height, res));
        assert!(m.cells() == drawn.cells(), "{w} x {h}");
    }
    // The 60 x 40 m floor of `configs/office-60x40.toml` is the generator's, as its comment says.
    let yaml = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/office-60x40.yaml");
    let m = OccupancyMap::load(&yaml).unwrap_or_else(|e| panic!("{e}"));
    let spec = asn_world::office::OfficeSpec {
        width_m: 60.0,
        height_m: 40.0,
        rooms: 24,
        seed: 1,
        resolution_m: 0.1,
    };
    let drawn = asn_world::office::generate(&spec).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        m.cells() == drawn.cells(),
        "configs/maps/office-60x40.pgm is stale: run `asn map office`"
    );
}
