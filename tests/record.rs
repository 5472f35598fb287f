//! `asn run --record` writes run.mcap through the Foxglove SDK: protobuf messages of Foxglove's
//! schemas, chunked and indexed, one message a cycle on each robot's channels, grids and scans whose
//! sizes match the run; a recording cut off by a crash stays readable message by message.

use std::collections::BTreeMap;

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, Grid, LaserScan, Log, PoseInFrame, SceneUpdate};

mod common;
use common::{asn, assert_no_children_left, kill_node_of_run, out_dir, processes_of_run, run, summary};

/// `asn.NodeStatus` as the monitor derives it: fields numbered in order.
#[derive(Clone, PartialEq, prost::Message)]
struct NodeStatus {
    #[prost(double, tag = "1")]
    pk: f64,
    #[prost(double, tag = "2")]
    affinity_to_channel_min: f64,
    #[prost(bool, tag = "3")]
    detected: bool,
}

fn decode<T: Decode>(data: &[u8]) -> T {
    T::decode(data).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_recorded_run_is_an_indexed_protobuf_mcap_with_every_cycle_of_every_robot() {
    // The paper's scenario with a person 1.2 m ahead of hornet, so the detection is recorded too.
    let base = out_dir("record");
    let scenario = common::config_in(&base, "acfr.toml", "person", |t| {
        t.replace("model = \"none\"", "model = \"random_walk\"\nstart = [9.2, 7.0]")
    });
    let dir = base.join("run");
    run(
        &[scenario.to_str().unwrap_or_default(), "--duration", "12", "--record"],
        &dir,
    );
    let s = summary(&dir);
    assert_eq!(s.cycles, 12);
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap_or_else(|e| panic!("run.mcap: {e}"));
    // Indexed: a summary with a chunk index per cycle at least (a chunk is closed every cycle) and
    // the channels' message counts. An unchunked file has no chunk index.
    let summary = mcap::Summary::read(&bytes)
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|| panic!("run.mcap has no summary"));
    assert!(
        summary.chunk_indexes.len() >= 12,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    let stats = summary.stats.unwrap_or_else(|| panic!("no statistics"));
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    let mut encoding_of: BTreeMap<String, (String, String)> = BTreeMap::new();
    let mut last: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let (mut times, mut all_times) = (Vec::new(), Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap_or_else(|e| panic!("{e}")) {
        let m = m.unwrap_or_else(|e| panic!("{e}"));
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        encoding_of.insert(topic.clone(), (schema, m.channel.message_encoding.clone()));
        *count.entry(topic.clone()).or_default() += 1;
        all_times.push(m.log_time);
        if topic == "/hornet/pose" {
            times.push(m.log_time);
        }
        last.insert(topic, m.data.to_vec());
    }
    assert_eq!(stats.message_count as usize, all_times.len());
    for (topic, (schema, encoding)) in &encoding_of {
        assert_eq!(encoding, "protobuf", "{topic}");
        assert!(!schema.is_empty(), "{topic} has no schema");
    }
    for robot in ["hornet", "mozzy", "dragonfly"] {
        for (kind, schema) in [
            ("pose", "foxglove.PoseInFrame"),
            ("scan", "foxglove.LaserScan"),
            ("status", "NodeStatus"),
        ] {
            let topic = format!("/{robot}/{kind}");
            assert_eq!(count.get(&topic), Some(&12), "{topic}: {count:?}");
            assert!(
                encoding_of[&topic].0.ends_with(schema),
                "{topic}: {:?}",
                encoding_of[&topic]
            );
        }
    }
    assert_eq!(count.get("/map"), Some(&1));
    for topic in ["/tf", "/scene", "/hornet/estimate", "/hornet/estimate/scaled"] {
        assert_eq!(count.get(topic), Some(&12), "{topic}: {count:?}");
    }
    // Ground truth joins after the run, in time order with the rest.
    for body in ["hornet", "mozzy", "dragonfly", "person"] {
        assert_eq!(count.get(&format!("/truth/{body}")), Some(&12), "{body}: {count:?}");
    }
    let truth: PoseInFrame = decode(&last["/truth/person"]);
    assert_eq!(truth.frame_id, "map");
    assert!(all_times.windows(2).all(|w| w[0] <= w[1]), "messages out of time order");
    assert_eq!(count.get("/log"), Some(&1));
    let log: Log = decode(&last["/log"]);
    assert!(log.message.contains("detected the person"), "{}", log.message);
    assert!(!dir.join("run.mcap.part").exists());
    // Stamped with the run's time from its wall-clock start, one period apart.
    let start = times.first().copied().unwrap_or(0);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    assert!(
        start <= now && now - start < 600_000_000_000,
        "the run began {start} ns after 1970"
    );
    assert_eq!(times, (0..12).map(|k| start + k * 1_000_000_000).collect::<Vec<u64>>());
    assert_eq!(all_times.iter().min(), Some(&start), "nothing before the run's start");
    // The estimate is the 160 x 140 filter grid in f32, and sums to one; the scaled one peaks at 255.
    let grid: Grid = decode(&last["/hornet/estimate"]);
    assert_eq!(
        (grid.column_count, grid.cell_stride, grid.data.len()),
        (160, 4, 160 * 140 * 4)
    );
    let sum: f64 = grid
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .sum();
    assert!((sum - 1.0).abs() < 1e-3, "density sums to {sum}");
    let scaled: Grid = decode(&last["/hornet/estimate/scaled"]);
    assert_eq!((scaled.cell_stride, scaled.data.len()), (1, 160 * 140));
    assert_eq!(scaled.data.iter().max(), Some(&255));
    // The map lies under the estimate.
    let map: Grid = decode(&last["/map"]);
    let z = |g: &Grid| g.pose.and_then(|p| p.position).map_or(f64::NAN, |p| p.z);
    assert!(
        z(&map) < z(&scaled),
        "map at z {} and estimate at z {}",
        z(&map),
        z(&scaled)
    );
    // Scans in the robot's frame, which /tf places; beams without a return are +inf, not 10 m.
    let scan: LaserScan = decode(&last["/mozzy/scan"]);
    assert_eq!((scan.ranges.len(), scan.frame_id.as_str()), (181, "mozzy/base_scan"));
    assert!(scan.ranges.iter().all(|r| *r < 10.0 || r.is_infinite()));
    let tf: FrameTransforms = decode(&last["/tf"]);
    // REP-105, as over DDS: map -> <robot>/odom -> <robot>/base_link -> <robot>/base_scan.
    let pairs: Vec<(&str, &str)> = tf
        .transforms
        .iter()
        .map(|t| (t.parent_frame_id.as_str(), t.child_frame_id.as_str()))
        .collect();
    let expected: Vec<(String, String)> = ["hornet", "mozzy", "dragonfly"]
        .iter()
        .flat_map(|r| {
            [
                ("map".to_string(), format!("{r}/odom")),
                (format!("{r}/odom"), format!("{r}/base_link")),
                (format!("{r}/base_link"), format!("{r}/base_scan")),
            ]
        })
        .collect();
    let expected: Vec<(&str, &str)> = expected.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    assert_eq!(pairs, expected);
    // Bodies and trails per robot, and the radio links of the tree (a chain of three: two links).
    let scene: SceneUpdate = decode(&last["/scene"]);
    let ids: Vec<&str> = scene.entities.iter().map(|e| e.id.as_str()).collect();
    assert!(
        ids.contains(&"body/hornet") && ids.contains(&"trail/dragonfly"),
        "{ids:?}"
    );
    let radio = scene.entities.iter().find(|e| e.id == "radio");
    assert_eq!(radio.map(|r| r.lines.len()), Some(2));
    let status: NodeStatus =
        prost::Message::decode(last["/dragonfly/status"].as_slice()).unwrap_or_else(|e| panic!("{e}"));
    let pk = s.pk_final_per_node.get("dragonfly").copied().unwrap_or(f64::NAN);
    assert!((status.pk - pk).abs() < 1e-9, "{} against {pk}", status.pk);
    assert!(status.affinity_to_channel_min <= 0.0);
    assert!(!status.detected);
    // The layout in docs/ shows only channels the recording has. Untyped: Foxglove's layout file, no
    // report of asn's.
    let layout = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&layout).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    let panels = &layout["configById"];
    let mut named: Vec<String> = panels["3D!asn"]["topics"]
        .as_object()
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default();
    for path in panels["Plot!pk"]["paths"].as_array().into_iter().flatten() {
        named.push(
            path["value"]
                .as_str()
                .unwrap_or_default()
                .split('.')
                .next()
                .unwrap_or_default()
                .into(),
        );
    }
    named.push(panels["Table!status"]["topicPath"].as_str().unwrap_or_default().into());
    assert!(named.len() > 8, "{named:?}");
    for topic in &named {
        assert!(
            count.contains_key(topic),
            "the layout names {topic}, which the recording lacks"
        );
    }
    assert_no_children_left(&dir);
}

#[test]
fn a_node_crash_still_leaves_a_finished_recording() {
    let dir = out_dir("record-crash");
    let mut child = asn()
        .args([
            "run",
            "configs/acfr.toml",
            "--realtime",
            "--record",
            "--duration",
            "100",
            "--out",
        ])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    std::thread::sleep(std::time::Duration::from_millis(5000));
    kill_node_of_run(&dir, "mozzy");
    let code = child.wait().unwrap_or_else(|e| panic!("{e}")).code();
    assert_eq!(code, Some(3));
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap_or_else(|e| panic!("run.mcap: {e}"));
    assert!(matches!(mcap::Summary::read(&bytes), Ok(Some(_))), "not indexed");
    let poses = mcap::MessageStream::new(&bytes)
        .unwrap_or_else(|e| panic!("{e}"))
        .map(|m| m.unwrap_or_else(|e| panic!("{e}")))
        .filter(|m| m.channel.topic == "/hornet/pose")
        .count();
    assert!(poses >= 2, "{poses} poses recorded before the crash");
    assert_no_children_left(&dir);
}

#[test]
fn a_recording_cut_off_by_a_killed_monitor_stays_readable_message_by_message() {
    let dir = out_dir("record-killed");
    let mut child = asn()
        .args(["run", "configs/acfr.toml", "--record", "--pace", "10", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    // Paced at 10x: about 30 cycles are written in 3 s, and the run would last 23 s.
    std::thread::sleep(std::time::Duration::from_millis(3000));
    let monitor = processes_of_run(&dir).into_iter().find(|(_, role)| role == "monitor");
    let (pid, _) = monitor.unwrap_or_else(|| panic!("no monitor running"));
    common::signal(pid, "KILL");
    let status = common::wait_or_kill(&mut child, std::time::Duration::from_secs(60));
    assert!(
        !status.success(),
        "a run whose monitor was killed must not report success"
    );
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap_or_else(|e| panic!("run.mcap: {e}"));
    // Never finished: no summary, no footer.
    assert!(mcap::Summary::read(&bytes).is_err() || matches!(mcap::Summary::read(&bytes), Ok(None)));
    // Read from the start as far as it goes, as a recovering reader does: every chunk closed before
    // the kill is whole.
    let mut poses = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap_or_else(|e| panic!("{e}")) {
        let Ok(m) = m else { break };
        if m.channel.topic == "/hornet/pose" {
            let p: PoseInFrame = decode(&m.data);
            assert_eq!(p.frame_id, "map");
            poses.push(m.log_time);
        }
    }
    assert!(poses.len() >= 5, "only {} cycles readable", poses.len());
    let start = poses.first().copied().unwrap_or(0);
    assert_eq!(
        poses,
        (0..poses.len() as u64)
            .map(|k| start + k * 1_000_000_000)
            .collect::<Vec<_>>()
    );
    assert_no_children_left(&dir);
}
