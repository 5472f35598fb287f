//! What the monitor shows in Foxglove or Lichtblick, through the Foxglove SDK: one context whose
//! channels feed the recording (`run.mcap`: protobuf, chunked and indexed, a chunk closed every
//! cycle so a run that dies leaves every finished cycle readable) and the live view (the SDK's
//! WebSocket server, `foxglove.websocket.v1`). Stamped with simulated time.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::{Arc, Mutex};

use asn_search::filter_map::FilterMap;
use asn_search::grid::DensityGrid;
use asn_world::msg::ObservationMsg;
use asn_world::{GridGeometry, Pose2};
use foxglove::bytes::Bytes;
use foxglove::messages::{
    Color, CylinderPrimitive, FrameTransform, FrameTransforms, Grid, LaserScan, LinePrimitive, Log, PackedElementField,
    Point3, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, TextPrimitive, Timestamp, Vector2, Vector3,
    line_primitive, log, packed_element_field::NumericType,
};
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Channel, Context, McapWriteOptions, McapWriterHandle, SinkId, WebSocketServerHandle};

use crate::MonitorError;

/// What a robot's panel plots: its estimate's P_k and how far it is from its channels.
#[derive(Debug, Clone, foxglove::Encode)]
pub struct NodeStatus {
    pub pk: f64,
    pub affinity_to_channel_min: f64,
    pub detected: bool,
    pub messages_sent: u64,
    pub bytes_sent: u64,
}

/// Where a run's view goes.
#[derive(Debug, Clone, Default)]
pub struct ViewSinks<'a> {
    pub record: Option<&'a Path>,
    /// `host:port` to serve the live view on (port 0: any free one).
    pub live: Option<&'a str>,
}

/// A robot as the scene draws it this cycle.
#[derive(Debug, Clone, Copy)]
pub struct RobotState {
    pub pose: Pose2,
    /// Heard from this cycle and not given up for dead.
    pub alive: bool,
    /// Offered a grid to a neighbour this cycle.
    pub sent_grid: bool,
}

/// A tree link as the scene draws it this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    Idle,
    /// A grid crossed it this cycle (one of its ends sent one).
    Carrying,
    /// The scenario's outage holds it down.
    Outage,
    /// One of its ends is dead or silent.
    Lost,
}

/// A robot's channels and the messages they carry, kept from cycle to cycle: after the first
/// cycle, filling them in allocates nothing.
struct RobotChannels {
    name: String,
    pose: Channel<PoseInFrame>,
    scan: Channel<LaserScan>,
    status: Channel<NodeStatus>,
    pose_msg: PoseInFrame,
    scan_msg: LaserScan,
    /// Where it was over the last cycles, drawn as its trail.
    trail_points: std::collections::VecDeque<(f64, f64)>,
}

/// Clients that subscribed to the map since the last cycle: the map is sent once, so a client that
/// joins later gets its own copy.
#[derive(Default)]
struct MapWanted(Mutex<Vec<SinkId>>);

impl ServerListener for MapWanted {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.topic() == "/map"
            && let (Some(id), Ok(mut wanted)) = (client.sink_id(), self.0.lock())
        {
            wanted.push(id);
        }
    }
}

pub struct View {
    _ctx: Arc<Context>,
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    server: Option<WebSocketServerHandle>,
    map_wanted: Arc<MapWanted>,
    map_msg: Option<Grid>,
    map: Channel<Grid>,
    estimate: Channel<Grid>,
    estimate_scaled: Channel<Grid>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    log: Channel<Log>,
    robots: Vec<RobotChannels>,
    tf_msg: FrameTransforms,
    scene_msg: SceneUpdate,
    /// The estimate's bytes, reused once the last message's copy is gone.
    bytes: foxglove::bytes::BytesMut,
    estimate_msg: Option<Grid>,
    scaled_msg: Option<Grid>,
}

/// Trails are the last this many poses: bounded per message, and right after a seek.
const TRAIL_CYCLES: usize = 60;
/// The map lies just under the estimate so the two never z-fight.
const MAP_Z_M: f64 = -0.02;
const RAW_ESTIMATE_Z_M: f64 = -0.01;

/// A failure that is only a message (a bad address).
fn fail(what: &dyn std::fmt::Display) -> MonitorError {
    MonitorError::Recording(what.to_string().into())
}

/// The live view could not start on its address.
#[derive(Debug, thiserror::Error)]
#[error("live view on {addr}: {source}")]
struct LiveView {
    addr: String,
    #[source]
    source: foxglove::FoxgloveError,
}

/// The wall-clock time (Unix ns) of the run's t = 0, where the recording's and the live view's
/// times start; unset, they start at the Unix epoch.
static EPOCH_NS: std::sync::OnceLock<u64> = std::sync::OnceLock::new();

/// Sets the run's t = 0 to now on the wall clock (the first call wins).
pub fn start_clock_now() {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    // Whole milliseconds: a reader's time t_s is then exact to the millisecond.
    let _ = EPOCH_NS.set(now / 1_000_000 * 1_000_000);
}

/// The run's time `t_s` on the wall clock, in Unix ns.
pub fn nanos(t_s: f64) -> u64 {
    nanos_at(EPOCH_NS.get().copied().unwrap_or(0), t_s)
}

/// `t_s` after `epoch_ns`.
pub fn nanos_at(epoch_ns: u64, t_s: f64) -> u64 {
    epoch_ns + (t_s.max(0.0) * 1e9).round() as u64
}

pub fn stamp(t_s: f64) -> Timestamp {
    stamp_of(nanos(t_s))
}

/// A protobuf timestamp of Unix ns.
pub fn stamp_of(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new_checked(sec, (ns % 1_000_000_000) as u32).unwrap_or(Timestamp::MAX)
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn yaw(heading_rad: f64) -> Quaternion {
    let h = 0.5 * heading_rad;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

pub fn pose(x: f64, y: f64, z: f64, heading_rad: f64) -> Pose {
    Pose {
        position: Some(v3(x, y, z)),
        orientation: Some(yaw(heading_rad)),
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A robot's body colour: distinct hues, grey once it is lost.
fn body_colour(i: usize, alive: bool) -> Color {
    if !alive {
        return rgba(0.5, 0.5, 0.5, 0.8);
    }
    let palette = [
        (0.12, 0.47, 0.71),
        (1.0, 0.5, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.4, 0.74),
        (0.55, 0.34, 0.29),
        (0.89, 0.47, 0.76),
        (0.09, 0.75, 0.81),
    ];
    let (r, g, b) = palette[i % palette.len()];
    rgba(r, g, b, 1.0)
}

fn link_colour(state: LinkState) -> Color {
    match state {
        LinkState::Idle => rgba(0.3, 0.7, 0.3, 0.5),
        LinkState::Carrying => rgba(0.1, 1.0, 0.1, 1.0),
        LinkState::Outage => rgba(0.9, 0.1, 0.1, 0.9),
        LinkState::Lost => rgba(0.5, 0.5, 0.5, 0.6),
    }
}

fn grid_msg(geom: &GridGeometry, t_s: f64, z_m: f64, field: &str, kind: NumericType, data: Bytes) -> Grid {
    let cell_bytes = if kind == NumericType::Float32 { 4 } else { 1 };
    Grid {
        timestamp: Some(stamp(t_s)),
        frame_id: "map".into(),
        pose: Some(pose(geom.origin_m[0], geom.origin_m[1], z_m, 0.0)),
        column_count: geom.width as u32,
        cell_size: Some(Vector2 {
            x: geom.resolution_m,
            y: geom.resolution_m,
        }),
        row_stride: (geom.width * cell_bytes) as u32,
        cell_stride: cell_bytes as u32,
        fields: vec![PackedElementField {
            name: field.into(),
            offset: 0,
            r#type: kind as i32,
        }],
        data,
    }
}

/// A robot's frames as REP-105 names them, and as `--ros2` publishes them over DDS.
fn base_link(robot: &str) -> String {
    format!("{robot}/base_link")
}

fn odom(robot: &str) -> String {
    format!("{robot}/odom")
}

fn base_scan(robot: &str) -> String {
    format!("{robot}/base_scan")
}

/// Transforms per robot in `/tf`: map → odom (the same frame: a simulated pose is exact), odom →
/// base_link (the pose, filled every cycle), base_link → base_scan (the laser at the centre).
const TF_PER_ROBOT: usize = 3;

/// A robot's trail in the map frame, its points filled in every cycle.
fn trail_entity(name: &str) -> SceneEntity {
    SceneEntity {
        frame_id: "map".into(),
        id: format!("trail/{name}"),
        lines: vec![LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            pose: Some(pose(0.0, 0.0, 0.02, 0.0)),
            thickness: 0.05,
            points: Vec::with_capacity(TRAIL_CYCLES),
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// A robot's body in its own frame: a cylinder, a heading line and its name above it.
fn body_entity(name: &str, i: usize, d: f64) -> SceneEntity {
    let colour = body_colour(i, true);
    SceneEntity {
        frame_id: base_link(name),
        id: format!("body/{name}"),
        cylinders: vec![CylinderPrimitive {
            pose: Some(pose(0.0, 0.0, 0.15, 0.0)),
            size: Some(v3(d, d, 0.3)),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(colour),
        }],
        lines: vec![LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            pose: Some(pose(0.0, 0.0, 0.31, 0.0)),
            thickness: 0.05,
            points: vec![Point3 { x: 0.0, y: 0.0, z: 0.0 }, Point3 { x: d, y: 0.0, z: 0.0 }],
            color: Some(rgba(1.0, 1.0, 1.0, 1.0)),
            ..Default::default()
        }],
        texts: vec![TextPrimitive {
            pose: Some(pose(0.0, 0.0, 0.6, 0.0)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(colour),
            text: String::with_capacity(name.len() + 4),
        }],
        ..Default::default()
    }
}

impl View {
    /// Opens the sinks and declares every channel; prints where the live view is served.
    pub fn open(sinks: &ViewSinks<'_>, names: &[String], hub: &str, radius_m: f64) -> Result<Self, MonitorError> {
        let ctx = Context::new();
        let mcap = match sinks.record {
            Some(path) => {
                let file = File::create(path).map_err(|e| MonitorError::recording(path, e))?;
                // No compression: lz4 and zstd bring C code. Chunks carry the index Foxglove seeks by.
                let options = McapWriteOptions::new().compression(None).library("asn");
                let handle = ctx
                    .mcap_writer_with_options(options)
                    .create(BufWriter::new(file))
                    .map_err(|e| MonitorError::recording(path, e))?;
                Some(handle)
            }
            None => None,
        };
        let map_wanted = Arc::new(MapWanted::default());
        let server = match sinks.live {
            Some(addr) => {
                let (host, port) = split_addr(addr)?;
                let handle = ctx
                    .websocket_server()
                    .name("asn")
                    .bind(host, port)
                    .capabilities([Capability::Time])
                    .listener(map_wanted.clone())
                    .start_blocking()
                    .map_err(|source| {
                        MonitorError::Recording(Box::new(LiveView {
                            addr: addr.to_string(),
                            source,
                        }))
                    })?;
                let shown = if host.contains(':') {
                    format!("[{host}]")
                } else {
                    host.to_string()
                };
                // Who can connect first: the line ends with the URL, which scripts take from it.
                let who = if host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback()) {
                    "only this machine can connect to the"
                } else {
                    "any host that reaches this address can connect (no authentication) to the"
                };
                tracing::info!("{who} live view on ws://{shown}:{}", handle.port());
                Some(handle)
            }
            None => None,
        };
        let channel = |topic: &str| ctx.channel_builder(topic);
        let d = 2.0 * radius_m;
        let robots: Vec<RobotChannels> = names
            .iter()
            .map(|n| RobotChannels {
                name: n.clone(),
                pose: channel(&format!("/{n}/pose")).build(),
                scan: channel(&format!("/{n}/scan")).build(),
                status: channel(&format!("/{n}/status")).build(),
                pose_msg: PoseInFrame {
                    frame_id: "map".into(),
                    ..Default::default()
                },
                scan_msg: LaserScan {
                    frame_id: base_scan(n),
                    pose: Some(pose(0.0, 0.0, 0.0, 0.0)),
                    ..Default::default()
                },
                trail_points: std::collections::VecDeque::with_capacity(TRAIL_CYCLES),
            })
            .collect();
        let still = |parent: String, child: String| FrameTransform {
            parent_frame_id: parent,
            child_frame_id: child,
            translation: Some(v3(0.0, 0.0, 0.0)),
            rotation: Some(yaw(0.0)),
            ..Default::default()
        };
        let tf_msg = FrameTransforms {
            transforms: names
                .iter()
                .flat_map(|n| {
                    [
                        still("map".into(), odom(n)),
                        still(odom(n), base_link(n)),
                        still(base_link(n), base_scan(n)),
                    ]
                })
                .collect(),
        };
        let radio = SceneEntity {
            frame_id: "map".into(),
            id: "radio".into(),
            ..Default::default()
        };
        // Per robot its body then its trail, the radio links last: `scene` fills them in place.
        let mut entities: Vec<SceneEntity> = names
            .iter()
            .enumerate()
            .flat_map(|(i, n)| [body_entity(n, i, d), trail_entity(n)])
            .collect();
        entities.push(radio);
        Ok(Self {
            map: channel("/map").build(),
            estimate: channel(&format!("/{hub}/estimate")).build(),
            estimate_scaled: channel(&format!("/{hub}/estimate/scaled")).build(),
            tf: channel("/tf").build(),
            scene: channel("/scene").build(),
            log: channel("/log").build(),
            robots,
            tf_msg,
            scene_msg: SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
            bytes: foxglove::bytes::BytesMut::new(),
            estimate_msg: None,
            scaled_msg: None,
            _ctx: ctx,
            mcap,
            server,
            map_wanted,
            map_msg: None,
        })
    }

    /// The filter's map: 100 where blocked, 0 where free.
    pub fn map(&mut self, map: &FilterMap) {
        let cells: Vec<u8> = map.blocked().iter().map(|&b| if b { 100 } else { 0 }).collect();
        let msg = grid_msg(&map.geom, 0.0, MAP_Z_M, "occupied", NumericType::Uint8, cells.into());
        self.map.log_with_time(&msg, nanos(0.0));
        self.map_msg = Some(msg);
    }

    /// The hub's density as f32, and beside it scaled to 0–255 of its peak, which Foxglove's default
    /// colour range shows (the f32 cells are about 5e-4).
    pub fn estimate(&mut self, t_s: f64, grid: &DensityGrid) {
        let cells = grid.cells();
        let t = nanos(t_s);
        if self.estimate.has_sinks() {
            let msg = self.estimate_msg.get_or_insert_with(|| {
                grid_msg(
                    &grid.geom,
                    t_s,
                    RAW_ESTIMATE_Z_M,
                    "density",
                    NumericType::Float32,
                    Bytes::new(),
                )
            });
            // The last cycle's bytes are let go first, so the buffer takes its memory back.
            msg.data = Bytes::new();
            self.bytes.reserve(4 * cells.len());
            cells
                .iter()
                .for_each(|v| self.bytes.extend_from_slice(&v.to_le_bytes()));
            msg.data = self.bytes.split().freeze();
            msg.timestamp = Some(stamp(t_s));
            self.estimate.log_with_time(msg, t);
        }
        if self.estimate_scaled.has_sinks() {
            let peak = cells.iter().fold(0.0f32, |m, &v| m.max(v));
            let scale = if peak > 0.0 { 255.0 / peak } else { 0.0 };
            let msg = self.scaled_msg.get_or_insert_with(|| {
                grid_msg(&grid.geom, t_s, 0.0, "density_scaled", NumericType::Uint8, Bytes::new())
            });
            msg.data = Bytes::new();
            self.bytes.reserve(cells.len());
            self.bytes
                .extend(cells.iter().map(|&v| (v * scale).round().clamp(0.0, 255.0) as u8));
            msg.data = self.bytes.split().freeze();
            msg.timestamp = Some(stamp(t_s));
            self.estimate_scaled.log_with_time(msg, t);
        }
    }

    /// A robot's pose and what it reported this cycle.
    pub fn robot(&mut self, i: usize, t_s: f64, p: &Pose2, o: &ObservationMsg) {
        let t = nanos(t_s);
        let ch = &mut self.robots[i];
        ch.pose_msg.timestamp = Some(stamp(t_s));
        ch.pose_msg.pose = Some(pose(p.x_m, p.y_m, 0.0, p.heading_rad));
        ch.pose.log_with_time(&ch.pose_msg, t);
        ch.status.log_with_time(
            &NodeStatus {
                pk: o.pk,
                affinity_to_channel_min: o.affinity_to_channel_min,
                detected: o.detected != 0,
                messages_sent: o.messages_sent,
                bytes_sent: o.bytes_sent,
            },
            t,
        );
        if ch.trail_points.len() == TRAIL_CYCLES {
            ch.trail_points.pop_front();
        }
        ch.trail_points.push_back((p.x_m, p.y_m));
    }

    /// A scan in the robot's own frame, as ROS gives it; beams without a return are +inf.
    pub fn scan(
        &mut self,
        i: usize,
        t_s: f64,
        angle_min_rad: f64,
        angle_increment_rad: f64,
        range_max_m: f32,
        ranges: &[f32],
    ) {
        let ch = &mut self.robots[i];
        if !ch.scan.has_sinks() {
            return;
        }
        let msg = &mut ch.scan_msg;
        msg.timestamp = Some(stamp(t_s));
        msg.start_angle = angle_min_rad;
        msg.end_angle = angle_min_rad + angle_increment_rad * ranges.len().saturating_sub(1) as f64;
        msg.ranges.clear();
        msg.ranges.extend(
            ranges
                .iter()
                .map(|&r| if r >= range_max_m { f64::INFINITY } else { r as f64 }),
        );
        ch.scan.log_with_time(msg, nanos(t_s));
    }

    /// The frames, bodies, trails and radio links of this cycle.
    pub fn scene(&mut self, t_s: f64, robots: &[RobotState], links: &[((usize, usize), LinkState)]) {
        let t = nanos(t_s);
        let ts = Some(stamp(t_s));
        for (tfs, r) in self.tf_msg.transforms.chunks_exact_mut(TF_PER_ROBOT).zip(robots) {
            for tf in tfs.iter_mut() {
                tf.timestamp = ts;
            }
            tfs[1].translation = Some(v3(r.pose.x_m, r.pose.y_m, 0.0));
            tfs[1].rotation = Some(yaw(r.pose.heading_rad));
        }
        self.tf.log_with_time(&self.tf_msg, t);
        if !self.scene.has_sinks() {
            return;
        }
        let entities = &mut self.scene_msg.entities;
        for (i, (r, ch)) in robots.iter().zip(&self.robots).enumerate() {
            let colour = body_colour(i, r.alive);
            let body = &mut entities[2 * i];
            body.timestamp = ts;
            if let Some(c) = body.cylinders.first_mut() {
                c.color = Some(colour);
            }
            if let Some(text) = body.texts.first_mut() {
                text.color = Some(colour);
                text.text.clear();
                text.text.push_str(&ch.name);
                if r.sent_grid {
                    text.text.push_str(" ⇄");
                }
            }
            let trail = &mut entities[2 * i + 1];
            trail.timestamp = ts;
            if let Some(line) = trail.lines.first_mut() {
                line.color = Some(Color { a: 0.6, ..colour });
                line.points.clear();
                line.points
                    .extend(ch.trail_points.iter().map(|&(x, y)| Point3 { x, y, z: 0.0 }));
            }
        }
        let at = |i: usize| {
            let p = robots[i].pose;
            Point3 {
                x: p.x_m,
                y: p.y_m,
                z: 0.4,
            }
        };
        if let Some(radio) = entities.last_mut() {
            radio.timestamp = ts;
            let shown = links
                .iter()
                .filter(|((a, b), _)| *a < robots.len() && *b < robots.len());
            radio.lines.resize_with(shown.clone().count(), || LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                points: Vec::with_capacity(2),
                ..Default::default()
            });
            for (line, &((a, b), state)) in radio.lines.iter_mut().zip(shown) {
                line.thickness = if state == LinkState::Carrying { 0.08 } else { 0.04 };
                line.points.clear();
                line.points.extend([at(a), at(b)]);
                line.color = Some(link_colour(state));
            }
        }
        self.scene.log_with_time(&self.scene_msg, t);
    }

    /// A line in Foxglove's log panel.
    pub fn log(&mut self, t_s: f64, text: &str) {
        self.log.log_with_time(
            &Log {
                timestamp: Some(stamp(t_s)),
                level: log::Level::Info as i32,
                message: text.into(),
                name: "monitor".into(),
                file: String::new(),
                line: 0,
            },
            nanos(t_s),
        );
    }

    /// Closes this cycle's chunk, so it is on disk before the next cycle starts; moves the live
    /// clients' clock and hands the map to clients that joined.
    pub fn end_cycle(&mut self, t_s: f64) -> Result<(), MonitorError> {
        if let Some(server) = &self.server {
            server.broadcast_time(nanos(t_s));
            let joined: Vec<SinkId> = self
                .map_wanted
                .0
                .lock()
                .map(|mut w| w.drain(..).collect())
                .unwrap_or_default();
            if let Some(msg) = &self.map_msg {
                // Stamped with this cycle's simulated time, as everything else.
                for sink in joined {
                    let meta = foxglove::PartialMetadata::with_log_time(nanos(t_s));
                    self.map.log_with_meta_to_sink(msg, meta, Some(sink));
                }
            }
        }
        if let Some(mcap) = &self.mcap {
            mcap.flush()
                .map_err(|e| MonitorError::recording(Path::new("run.mcap"), e))?;
        }
        Ok(())
    }

    /// Writes the recording's summary and index, and stops the live view.
    pub fn finish(mut self) -> Result<(), MonitorError> {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
        if let Some(mcap) = self.mcap.take() {
            mcap.close()
                .map_err(|e| MonitorError::recording(Path::new("run.mcap"), e))?;
        }
        Ok(())
    }
}

/// `host:port`, port 0 meaning any free one.
fn split_addr(addr: &str) -> Result<(&str, u16), MonitorError> {
    let bad = || {
        fail(&format!(
            "live view address `{addr}`: expected host:port, e.g. 127.0.0.1:8765"
        ))
    };
    let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
    let port = port.parse::<u16>().map_err(|_| bad())?;
    if host.is_empty() {
        return Err(bad());
    }
    Ok((host.trim_start_matches('[').trim_end_matches(']'), port))
}
