//! The search core on real maps: prediction, update, Hellinger, channel fusion, one planning decision.
//! `cargo bench --bench core`; the README's figures come from here.

use std::hint::black_box;
use std::path::Path;

use asn_search::channel::Channel;
use asn_search::detection::{DetectionModel, Footprint};
use asn_search::filter_map::FilterMap;
use asn_search::grid::{DensityGrid, hellinger};
use asn_search::lookahead::LookaheadConfig;
use asn_search::motion::{MotionModel, RandomWalk, TabulatedMotion};
use asn_search::planner::{HeadingPlanner, PlatformModel};
use asn_world::{OccupancyMap, Pose2};
use criterion::{Criterion, criterion_group, criterion_main};

fn uniform(map: &FilterMap) -> DensityGrid {
    DensityGrid::from_weights(
        map.geom,
        map.blocked().iter().map(|&b| if b { 0.0 } else { 1.0 }).collect(),
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

fn bench_map(c: &mut Criterion, label: &str, map: &OccupancyMap, res: f64, pose: Pose2) {
    let fm = FilterMap::from_map(map, res);
    let model = MotionModel::new(
        &fm,
        RandomWalk {
            sigma_m_s: 0.35,
            dt_s: 1.0,
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let det = DetectionModel::default();
    let mut fp = Footprint::new(&det, &fm);
    let mut g = uniform(&fm);
    let mut scratch = model.scratch();
    let cells = format!("{label} {}x{}", fm.geom.width, fm.geom.height);
    c.bench_function(&format!("predict/{cells}"), |b| {
        b.iter(|| model.predict(black_box(&mut g), &mut scratch))
    });
    let tabulated = TabulatedMotion::new(
        &fm,
        RandomWalk {
            sigma_m_s: 0.35,
            dt_s: 1.0,
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut flat = vec![0.0; fm.geom.len()];
    c.bench_function(&format!("predict_tabulated/{cells}"), |b| {
        b.iter(|| tabulated.predict(black_box(&mut g), &mut flat))
    });
    c.bench_function(&format!("update/{cells}"), |b| {
        b.iter(|| {
            fp.compute(&det, &fm, &pose);
            let mut h = g.clone();
            fp.apply_no_detection(black_box(&mut h))
        })
    });
    let other = {
        let mut o = g.clone();
        fp.compute(&det, &fm, &Pose2::new(pose.x_m + 1.0, pose.y_m, 0.0));
        let _ = fp.apply_no_detection(&mut o);
        o
    };
    c.bench_function(&format!("hellinger/{cells}"), |b| {
        b.iter(|| hellinger(black_box(g.cells()), other.cells()))
    });
    let mut ch = Channel::new(0, 1, &g);
    let (mut node, mut scratch) = (g.clone(), g.clone());
    c.bench_function(&format!("channel_fusion/{cells}"), |b| {
        b.iter(|| {
            node.copy_from(&g);
            let _ = ch.receive(black_box(&mut node), &other, &mut scratch);
        })
    });
    for (name, la) in [("one_step", false), ("lookahead", true)] {
        let mut planner = HeadingPlanner::new(PlatformModel::default(), &det, &fm);
        if la {
            planner = planner.with_lookahead(LookaheadConfig::default());
        }
        c.bench_function(&format!("plan_{name}/{cells}"), |b| {
            b.iter(|| planner.plan(&det, &fm, black_box(&g), &pose))
        });
    }
}

fn core(c: &mut Criterion) {
    let acfr = asn_world::acfr::draw();
    bench_map(c, "acfr 0.1 m", &acfr, 0.1, Pose2::new(8.0, 7.0, 0.3));
    bench_map(c, "acfr 0.05 m", &acfr, 0.05, Pose2::new(8.0, 7.0, 0.3));
    let depot = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maps/depot.yaml");
    match OccupancyMap::load(&depot) {
        Ok(m) => bench_map(c, "depot 0.1 m", &m, 0.1, Pose2::new(15.0, 7.0, 0.0)),
        Err(e) => eprintln!("depot map not benchmarked: {e}"),
    }
}

/// One cycle's team-table work at a node with three neighbours in a 1000-robot team: merge three
/// tables, then find the nearest teammates.
fn team(c: &mut Criterion) {
    use asn_search::team::{NEAREST, Team};
    let n = 1000;
    let tables: Vec<Vec<asn_world::msg::TeamEntry>> = (1..=3)
        .map(|k| {
            let mut t = Team::new(k, n);
            let mut all = Team::new(0, n);
            for i in 0..n {
                let mut one = Team::new(i, n);
                one.report_own(10 + k as u64, (i % 60) as f64 * 0.5, (i / 60) as f64 * 0.5);
                let _ = all.merge(one.entries(), 13);
            }
            let _ = t.merge(all.entries(), 13);
            t.entries().to_vec()
        })
        .collect();
    let mut me = Team::new(0, n);
    let mut out = Vec::with_capacity(NEAREST);
    c.bench_function("team_exchange/1000", |b| {
        b.iter(|| {
            for t in &tables {
                let _ = me.merge(black_box(t), 19);
            }
            me.report_own(20, 7.0, 3.0);
            me.nearest_others(20, 7.0, 3.0, &mut out);
            black_box(&out);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = core, team
}
criterion_main!(benches);
