//! The simulated world: robots stop short of walls, the person stays in free space, seeds repeat.

use asn_sim::laser::{Circle, LaserSpec, scan};
use asn_sim::person::{Motion, Person, body_fits};
use asn_sim::robot::SimRobot;
use asn_world::{Cell, OccupancyMap, Pose2};
use rand::SeedableRng;
use rand::rngs::StdRng;

fn laser() -> LaserSpec {
    LaserSpec {
        beams: 181,
        fov_rad: std::f64::consts::PI,
        range_max_m: 10.0,
        noise_sigma_m: 0.0,
    }
}

#[test]
fn a_robot_driven_straight_at_a_wall_stops_short_of_it() {
    let map = asn_world::acfr::draw();
    // In the corridor heading east toward the outside wall at x = 15.85.
    let mut r = SimRobot::new("r", Pose2::new(12.0, 7.0, 0.0), 0.15, 0.25, 20f64.to_radians());
    for _ in 0..60 {
        r.command(Some((0.0, f64::INFINITY)));
        r.step(&map, &[], 0, 1.0);
        assert!(
            body_fits(&map, r.pose.x_m, r.pose.y_m, 0.25),
            "entered the wall at {:?}",
            r.pose
        );
    }
    assert!(r.pose.x_m < 15.85 - 0.25, "{:?}", r.pose);
    assert_eq!(r.contacts.total(), 0);
}

#[test]
fn a_clear_commanded_arc_is_followed_even_with_a_wall_just_ahead() {
    // 4 x 4 m, blocked from y = 2 m up. Heading north 0.35 m short of the wall, turning left at
    // 40 °/s (a 0.21 m radius): straight on would touch within the slow-down distance, the arc does not.
    let (w, h, res) = (80, 80, 0.05);
    let cells = (0..w * h)
        .map(|i| if i / w >= 40 { Cell::Occupied } else { Cell::Free })
        .collect();
    let map = OccupancyMap::new(w, h, res, [0.0, 0.0], cells);
    let rate = 40f64.to_radians();
    let start = Pose2::new(2.0, 1.35, std::f64::consts::FRAC_PI_2);
    let mut r = SimRobot::new("r", start, 0.15, 0.25, rate);
    r.command(Some((rate, f64::INFINITY)));
    r.step(&map, &[], 0, 1.0);
    let planned = start.advance_arc(0.15, rate, 1.0);
    let off = (r.pose.x_m - planned.x_m).hypot(r.pose.y_m - planned.y_m);
    assert!(off < 1e-6, "left the commanded arc by {off} m: {:?}", r.pose);
    assert!((r.pose.heading_rad - planned.heading_rad).abs() < 1e-6);
    // The same robot driven straight on slows down and turns away instead.
    let mut s = SimRobot::new("s", start, 0.15, 0.25, rate);
    s.command(Some((0.0, f64::INFINITY)));
    s.step(&map, &[], 0, 1.0);
    assert!(s.pose.heading_rad != start.heading_rad && s.pose.y_m < 1.35 + 0.15);
    assert_eq!(r.contacts.total() + s.contacts.total(), 0);
}

#[test]
fn robots_never_drive_into_each_other() {
    let map = asn_world::acfr::draw();
    let mut a = SimRobot::new("a", Pose2::new(6.0, 7.0, 0.0), 0.15, 0.25, 20f64.to_radians());
    let mut b = SimRobot::new(
        "b",
        Pose2::new(9.0, 7.0, std::f64::consts::PI),
        0.15,
        0.25,
        20f64.to_radians(),
    );
    for _ in 0..40 {
        a.command(Some((0.0, f64::INFINITY)));
        b.command(Some((0.0, f64::INFINITY)));
        a.step(&map, &[b.body()], 1, 1.0);
        b.step(&map, &[a.body()], 1, 1.0);
        let gap = (a.pose.x_m - b.pose.x_m).hypot(a.pose.y_m - b.pose.y_m);
        assert!(gap > 0.5, "robots overlap: {gap}");
    }
}

#[test]
fn the_random_walk_person_never_enters_blocked_cells_and_repeats_with_its_seed() {
    let map = asn_world::acfr::draw();
    let walk = |seed| {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut p = Person::new(2.0, 10.0, Motion::RandomWalk { sigma_m_s: 0.35 }, 0.8);
        let mut path = Vec::new();
        for _ in 0..2000 {
            p.step(&map, &[], 1.0, &mut rng);
            for leg in p.legs() {
                let (c, r) = map.world_to_cell(leg.center[0], leg.center[1]).unwrap_or((0, 0));
                assert_eq!(
                    map.cell(c, r),
                    Cell::Free,
                    "a leg in a blocked cell at {:?}",
                    leg.center
                );
            }
            path.push((p.x_m, p.y_m));
        }
        path
    };
    let a = walk(7);
    assert_eq!(a, walk(7));
    assert_ne!(a, walk(8));
    let (x0, x1) = a
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    assert!(
        x1 - x0 > 2.0,
        "the person should wander through doors, spread {}",
        x1 - x0
    );
}

#[test]
fn the_wanderer_walks_between_rooms() {
    let map = asn_world::acfr::draw();
    let mut rng = StdRng::seed_from_u64(2);
    let mut p = Person::new(2.0, 10.0, Motion::Wanderer, 0.8);
    let mut rooms = std::collections::BTreeSet::new();
    for _ in 0..600 {
        p.step(&map, &[], 1.0, &mut rng);
        assert!(Person::fits(&map, p.x_m, p.y_m));
        for (name, [x0, y0, x1, y1]) in asn_world::acfr::ROOMS {
            if p.x_m > *x0 && p.x_m < *x1 && p.y_m > *y0 && p.y_m < *y1 {
                rooms.insert(*name);
            }
        }
    }
    assert!(rooms.len() >= 3, "visited {rooms:?}");
}

#[test]
fn legs_and_robots_appear_in_the_scan_where_they_are() {
    let map = OccupancyMap::new(100, 100, 0.1, [0.0, 0.0], vec![Cell::Free; 100 * 100]);
    let mut rng = StdRng::seed_from_u64(1);
    let mut out = vec![0.0f32; 181];
    let pose = Pose2::new(5.0, 5.0, 0.0);
    // A robot 2 m straight ahead: the middle beam hits its near side at 1.75 m.
    scan(
        &map,
        &laser(),
        &pose,
        &[Circle {
            center: [7.0, 5.0],
            radius_m: 0.25,
        }],
        &mut rng,
        &mut out,
    );
    assert!((out[90] - 1.75).abs() < 1e-4, "{}", out[90]);
    // A leg 1 m to the left (bearing +90°, the last beam).
    scan(
        &map,
        &laser(),
        &pose,
        &[Circle {
            center: [5.0, 6.0],
            radius_m: 0.06,
        }],
        &mut rng,
        &mut out,
    );
    assert!((out[180] - 0.94).abs() < 1e-4, "{}", out[180]);
    // With nothing, the open map's edge: 5 m along every axis beam.
    scan(&map, &laser(), &pose, &[], &mut rng, &mut out);
    assert!((out[90] - 5.0).abs() < 1e-4 && (out[0] - 5.0).abs() < 1e-4);
}

#[test]
fn a_person_keeps_clear_of_a_robot_standing_in_the_way() {
    let map = asn_world::acfr::draw();
    let robot = SimRobot::new("r", Pose2::new(8.0, 7.0, 0.0), 0.15, 0.25, 20f64.to_radians()).body();
    let mut rng = StdRng::seed_from_u64(3);
    // A walk in the corridor right beside the robot: its body never reaches the robot's.
    let mut p = Person::new(8.7, 7.0, Motion::RandomWalk { sigma_m_s: 0.5 }, 0.8);
    let mut closest = f64::INFINITY;
    for _ in 0..3000 {
        p.step(&map, std::slice::from_ref(&robot), 0.2, &mut rng);
        closest = closest.min((p.x_m - robot.center[0]).hypot(p.y_m - robot.center[1]));
    }
    assert!(
        closest > 0.25 + 0.2,
        "the person came within {closest} m of the robot's centre"
    );
    assert!(
        closest < 1.0,
        "the walk never came near the robot ({closest} m): no test"
    );
}

#[test]
fn scans_cast_side_by_side_are_the_scans_cast_one_by_one() {
    use asn_sim::world::SimWorld;
    use asn_world::scenario::{PersonModel, RobotConfig, Scenario};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/acfr.toml");
    let mut s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let map = asn_world::acfr::draw();
    // 200 robots on a 0.6 m lattice: a team large enough for the parallel path, bodies in many beams.
    let mut robots = Vec::new();
    for k in 0..10_000 {
        let (x, y) = (0.4 + 0.6 * (k % 26) as f64, 0.4 + 0.6 * (k / 26) as f64);
        if robots.len() < 200 && body_fits(&map, x, y, 0.3) {
            robots.push(RobotConfig {
                name: format!("robot{k}"),
                start: [x, y, (k * 37 % 360) as f64 - 180.0],
                speed_m_s: None,
                max_rate_deg_s: None,
                detection: None,
                driver: None,
            });
        }
    }
    assert_eq!(robots.len(), 200);
    s.robots = robots;
    s.person.model = PersonModel::RandomWalk;
    s.person.start = Some([9.2, 7.0]);
    s.laser.noise_sigma_m = 0.02;
    s.laser.pose_noise_m = 0.05;
    s.seed = 11;
    let world = || SimWorld::new(&s, map.clone(), |_, _| None).unwrap_or_else(|e| panic!("{e}"));
    let (mut serial, mut parallel) = (world(), world());
    let beams = s.laser.beams;
    let (mut a, mut b) = (vec![0.0f32; beams], vec![0.0f32; beams]);
    for cycle in 0..5 {
        parallel.cast_all();
        for i in 0..200 {
            serial.scan(i, &mut a);
            parallel.measured_scan(i, &mut b);
            let same = a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "cycle {cycle}, robot {i}: the scans differ");
            assert_eq!(serial.localised_pose(i), parallel.localised_pose(i));
        }
        for w in [&mut serial, &mut parallel] {
            for (i, r) in w.robots.iter_mut().enumerate() {
                r.command(Some(((i % 7) as f64 * 0.05 - 0.15, f64::INFINITY)));
            }
            w.step(1.0);
        }
    }
}
