//! The leg detector on simulated scans: a person near a robot is seen; robots, walls and furniture
//! are never taken for legs.

use asn_search::legs::{LegDetector, LegDetectorConfig};
use asn_sim::laser::{Circle, LaserSpec, scan};
use asn_sim::person::{Motion, Person, body_fits};
use asn_world::Pose2;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn laser() -> LaserSpec {
    LaserSpec {
        beams: 181,
        fov_rad: std::f64::consts::PI,
        range_max_m: 10.0,
        noise_sigma_m: 0.01,
    }
}

fn detect(ranges: &[f32]) -> bool {
    let l = laser();
    LegDetector::new(LegDetectorConfig::default(), 181)
        .detect(ranges, l.angle_min_rad(), l.angle_increment_rad(), l.range_max_m)
        .is_some()
}

#[test]
fn robots_walls_and_furniture_are_not_legs() {
    let map = asn_world::acfr::draw();
    let mut rng = StdRng::seed_from_u64(3);
    let mut ranges = vec![0.0f32; 181];
    let mut scans = 0;
    let mut false_hits = Vec::new();
    while scans < 3000 {
        let (x, y) = (rng.random_range(0.3..15.7), rng.random_range(0.3..13.7));
        if !body_fits(&map, x, y, 0.25) {
            continue;
        }
        let pose = Pose2::new(x, y, rng.random_range(-std::f64::consts::PI..std::f64::consts::PI));
        // Two other robots somewhere near.
        let mut others = Vec::new();
        for _ in 0..2 {
            let (ox, oy) = (x + rng.random_range(-2.5..2.5), y + rng.random_range(-2.5..2.5));
            if body_fits(&map, ox, oy, 0.25) && (ox - x).hypot(oy - y) > 0.6 {
                others.push(Circle {
                    center: [ox, oy],
                    radius_m: 0.25,
                });
            }
        }
        scan(&map, &laser(), &pose, &others, &mut rng, &mut ranges);
        if detect(&ranges) {
            false_hits.push((pose, others.len()));
        }
        scans += 1;
    }
    assert!(
        false_hits.is_empty(),
        "{} false detections in {scans} scans, first at {:?}",
        false_hits.len(),
        false_hits.first()
    );
}

#[test]
fn a_robot_seen_through_a_door_frame_is_not_a_person() {
    // Regression: a robot beside a door, sliced by the frame, once paired into two "legs".
    let map = asn_world::acfr::draw();
    let mut rng = StdRng::seed_from_u64(1);
    let mut ranges = vec![0.0f32; 181];
    let other = [Circle {
        center: [9.9528, 7.5430],
        radius_m: 0.25,
    }];
    for _ in 0..200 {
        scan(
            &map,
            &laser(),
            &Pose2::new(9.3197, 7.8656, 1.2768),
            &other,
            &mut rng,
            &mut ranges,
        );
        let l = laser();
        let mut d = LegDetector::new(LegDetectorConfig::default(), 181);
        let hit = d.detect(&ranges, l.angle_min_rad(), l.angle_increment_rad(), l.range_max_m);
        assert!(hit.is_none(), "{hit:?} from {:?}", d.legs());
    }
}

#[test]
fn a_person_near_a_robot_is_detected_within_a_few_cycles() {
    let map = asn_world::acfr::draw();
    let mut rng = StdRng::seed_from_u64(4);
    let mut ranges = vec![0.0f32; 181];
    let (trials, cycles) = (100, 4);
    let mut found = 0;
    let mut single_scan_hits = 0;
    for k in 0..trials {
        let pose = Pose2::new(3.0 + 0.04 * k as f64, 7.0, 0.0);
        let mut person = Person::new(
            pose.x_m + 1.2,
            7.0 + rng.random_range(-0.4..0.4),
            Motion::RandomWalk { sigma_m_s: 0.35 },
            0.8,
        );
        let mut seen = false;
        for c in 0..cycles {
            scan(&map, &laser(), &pose, &person.legs(), &mut rng, &mut ranges);
            let hit = detect(&ranges);
            single_scan_hits += usize::from(hit && c == 0);
            seen |= hit;
            person.step(&map, &[], 0.2, &mut rng);
        }
        found += usize::from(seen);
    }
    // One scan misses legs that hide each other now and then (what p(D) < 1 models); a few do not.
    assert!(
        found as f64 >= 0.95 * trials as f64,
        "found {found} of {trials} within {cycles} cycles"
    );
    assert!(
        single_scan_hits as f64 >= 0.5 * trials as f64,
        "single scans: {single_scan_hits} of {trials}"
    );
}
