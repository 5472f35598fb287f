//! Laser scan generation in the simulator: robots x beams per second on the office map.

use std::hint::black_box;

use asn_sim::laser::{Circle, LaserSpec, scan};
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
    let mut group = c.benchmark_group("scan");
    group.throughput(Throughput::Elements(181));
    group.bench_function("acfr 181 beams 10 m", |b| {
        let mut k = 0;
        b.iter(|| {
            k = (k + 1) % poses.len();
            scan(&map, &spec, &poses[k], &others, &mut rng, black_box(&mut out));
        })
    });
    group.finish();
}

criterion_group!(benches, scans);
criterion_main!(benches);
