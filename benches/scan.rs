//! Laser scan generation in the simulator: robots x beams per second on the office map.

use std::hint::black_box;

use asn_sim::laser::{Circle, LaserSpec, Scanner};
use asn_world::Pose2;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;

fn scans(c: &mut Criterion) {
    let map = asn_world::acfr::draw();
    let spec = LaserSpec {
        beams: 181,
        fov_rad: std::f64::consts::PI,
        range_max_m: 10.0,
        noise_sigma_m: 0.01,
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let poses: Vec<Pose2> = (0..16)
        .map(|i| Pose2::new(1.0 + 0.9 * i as f64, 7.0, 0.4 * i as f64))
        .collect();
    let others = [
        Circle {
            center: [6.0, 7.2],
            radius_m: 0.25,
        },
        Circle {
            center: [9.0, 6.8],
            radius_m: 0.25,
        },
    ];
    let mut out = vec![0.0f32; 181];
    let mut scanner = Scanner::default();
    let mut group = c.benchmark_group("scan");
    group.throughput(Throughput::Elements(181));
    group.bench_function("acfr 181 beams 10 m", |b| {
        let mut k = 0;
        b.iter(|| {
            k = (k + 1) % poses.len();
            scanner.scan(&map, &spec, &poses[k], &others, &mut rng, black_box(&mut out));
        })
    });
    // A crowd: 100 robot bodies on a 0.5 m lattice around the sensor, as in a 1000-robot stress.
    let crowd: Vec<Circle> = (0..100)
        .map(|i| Circle {
            center: [3.0 + 0.5 * (i % 20) as f64, 6.0 + 0.5 * (i / 20) as f64],
            radius_m: 0.25,
        })
        .filter(|c| (c.center[0] - 8.0).hypot(c.center[1] - 7.0) > 0.4)
        .collect();
    group.bench_function("acfr 181 beams 10 m, 100 bodies", |b| {
        b.iter(|| {
            scanner.scan(
                &map,
                &spec,
                &Pose2::new(8.0, 7.0, 0.3),
                &crowd,
                &mut rng,
                black_box(&mut out),
            );
        })
    });
    group.finish();
}

criterion_group!(benches, scans);
criterion_main!(benches);
