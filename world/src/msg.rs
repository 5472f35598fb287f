//! Message layouts that travel through iceoryx2 shared memory: `#[repr(C)]`, fixed size, no pointers.
//! Grids and scans are `[f32]` slices whose header is one of these.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Header of a density grid (`[f32]` cells, row-major, row 0 at the bottom).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::GridHeader")]
pub struct GridHeader {
    pub sender: u32,
    pub width: u32,
    pub cycle: u64,
    pub stamp_ns: u64,
    pub height: u32,
    pub resolution_m: f32,
    pub origin_m: [f32; 2],
    /// Total mass of the pseudo-PDF the normalised cells stand for (Q_k).
    pub volume: f64,
}

/// What a link frame carries (`LinkHeader::kind`).
pub mod frame {
    /// Nothing: the frame only marks the cycle (Zenoh lockstep sends one a cycle on every link).
    pub const EMPTY: u32 = 0;
    /// The turn, and no grid.
    pub const PASS: u32 = 1;
    /// The sender's estimate.
    pub const GRID: u32 = 2;
    /// Grid cells as f32, as they are.
    pub const RAW: u32 = 0;
    /// Log-quantised, LZ4-compressed bytes (packed into the f32 words of the payload).
    pub const QUANTISED: u32 = 1;
}

/// Header of one frame on a directed robot-to-robot link: at most one message of the channel
/// protocol, and for a grid message its geometry and volume (the cells, raw or encoded, follow).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::LinkHeader")]
pub struct LinkHeader {
    pub sender: u32,
    /// `frame::EMPTY`, `frame::PASS` or `frame::GRID`.
    pub kind: u32,
    /// The cycle the frame was sent in (the lockstep rule reads it).
    pub cycle: u64,
    /// The cycle the grid's information is of (a delayed or repeated grid is older than its frame).
    pub grid_cycle: u64,
    /// The message's number on the link (0 under the commit-on-send rule).
    pub number: u32,
    /// `frame::RAW` or `frame::QUANTISED`.
    pub encoding: u32,
    pub width: u32,
    pub height: u32,
    pub resolution_m: f32,
    /// Bytes of the encoded grid (quantised only).
    pub bytes: u32,
    pub origin_m: [f32; 2],
    /// Total mass of the pseudo-PDF the normalised cells stand for (Q_k).
    pub volume: f64,
    /// The tree the link belongs to (0: the scenario's; else named by who is dead): a frame of
    /// another tree is dropped, so a link is never fused across two views of the team.
    pub epoch: u32,
    /// Explicit padding, so that every byte of the message is defined; always 0.
    pub _pad: u32,
}

/// Header of a laser scan (`[f32]` ranges in metres, counter-clockwise from `angle_min_rad`).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::ScanHeader")]
pub struct ScanHeader {
    pub robot: u32,
    pub count: u32,
    pub cycle: u64,
    pub stamp_ns: u64,
    pub angle_min_rad: f32,
    pub angle_increment_rad: f32,
    pub range_max_m: f32,
    pub _pad: u32,
}

/// A robot's pose as its localisation gives it.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::PoseMsg")]
pub struct PoseMsg {
    pub robot: u32,
    pub _pad: u32,
    pub cycle: u64,
    pub stamp_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

/// Command for one robot: its speed (the platform's while it searches; 0 stops it) and heading rate.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::CmdMsg")]
pub struct CmdMsg {
    pub robot: u32,
    pub _pad: u32,
    pub cycle: u64,
    pub heading_rate_rad_s: f64,
    pub speed_m_s: f64,
}

/// What a node saw and believes after a cycle: read by the monitor's centralized filter.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::ObservationMsg")]
pub struct ObservationMsg {
    pub node: u32,
    pub detected: u32,
    pub cycle: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub pk: f64,
    /// Smallest Hellinger affinity between the nodal estimate and any channel estimate (0: all agree).
    pub affinity_to_channel_min: f64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
}

/// Where one robot of the team was last heard of: a record of the team table that travels the tree
/// each cycle, so planners can share out the map without knowing anyone's plan. The table is indexed
/// by robot; 16 bytes a robot keep a thousand-robot table at 16 KB.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::TeamEntry")]
pub struct TeamEntry {
    /// The cycle of the robot's own report plus one; zero until the robot has been heard of.
    pub heard: u64,
    pub x_m: f32,
    pub y_m: f32,
}

impl TeamEntry {
    pub fn report(cycle: u64, x_m: f64, y_m: f64) -> Self {
        Self {
            heard: cycle.saturating_add(1),
            x_m: x_m as f32,
            y_m: y_m as f32,
        }
    }

    /// The cycle of the report, None if never heard of.
    pub fn cycle(&self) -> Option<u64> {
        self.heard.checked_sub(1)
    }
}

/// Header of a team table (`[TeamEntry]`, one per robot, indexed by robot).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("asn::TeamHeader")]
pub struct TeamHeader {
    pub sender: u32,
    pub _pad: u32,
    pub cycle: u64,
}
