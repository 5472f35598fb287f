//! What a run of a scenario takes from the machine (processes, threads, files, memory, shared memory),
//! worked out before anything starts so that a run too large for the machine is refused with the
//! limit and the figure, instead of failing half-started.

use asn_runtime::launcher::{Needs, check_needs};
use asn_world::scenario::Scenario;

use crate::UserError;

/// Memory of a node beyond the pages it shares with the others: measured 3.1 MB private on the office
/// grid (89.6 KB) and 4.7 MB on the depot grid (186 KB), so about 1.5 MB plus 18 grids; taken with
/// margin.
fn node_bytes(grid_bytes: f64) -> f64 {
    4e6 + 30.0 * grid_bytes
}

/// The monitor: its reference filter's two sparse passes (a column per cell, 7σ + 1 taps each, an f64
/// value and a u32 row index per entry), one estimate per robot, and pictures.
fn monitor_bytes(cells: f64, taps: f64, robots: f64, grid_bytes: f64) -> f64 {
    20e6 + 2.0 * cells * taps * 12.0 + (robots + 10.0) * grid_bytes
}

/// Grid cells and prediction taps of a scenario on its map, as the nodes will build them.
fn grid_size(s: &Scenario) -> Result<(f64, f64), UserError> {
    let map = asn_world::OccupancyMap::load(&s.map).map_err(crate::input)?;
    let res = s.filter.resolution_m;
    let cells = (map.width_m() / res).ceil() * (map.height_m() / res).ceil();
    let taps = 2.0 * (3.5 * s.filter.sigma_m_s * s.period_s / res).ceil() + 1.0;
    Ok((cells, taps))
}

/// The needs of a run of `robots` robots of scenario `s` (its map and models).
pub fn of(s: &Scenario, robots: usize, monitor: bool) -> Result<Needs, UserError> {
    let (cells, taps) = grid_size(s)?;
    let n = robots as f64;
    let grid = cells * 4.0;
    let children = n + 1.0 + f64::from(u8::from(monitor));
    let directed_edges = 2.0 * (n - 1.0);
    // Four samples per directed grid channel and per team channel (see GRID_LIMITS); the monitor's
    // estimates; scans, poses and control, small beside them.
    let team = if s.shares_positions() { n * 16.0 } else { 0.0 };
    let estimates = if monitor { n * 4.0 * grid } else { 0.0 };
    let scans = n * 4.0 * (s.laser.beams as f64 * 4.0 + 4096.0);
    let shm = 1.25 * (directed_edges * 4.0 * (grid + team) + estimates + scans) + 1e6;
    let memory = n * node_bytes(grid)
        + if monitor {
            monitor_bytes(cells, taps, n, grid)
        } else {
            0.0
        }
        + 50e6;
    Ok(Needs {
        processes: children as u64 + 1,
        // The launcher: its own thread and two log readers per child (and two pipes and a log file
        // open per child); each child: its cycle thread and its watchdog.
        threads: (1.0 + 2.0 * children + 2.0 * children) as u64 + 16,
        launcher_fds: (3.0 * children) as u64 + 64,
        // Measured in the simulator: 1,927 at 100 robots, 19,028 at 1000 (its ports' shared memory,
        // their connections, port tags, the tick's event socket to each follower).
        child_fds: (19.5 * n) as u64 + 256,
        memory_bytes: memory as u64,
        shm_bytes: shm as u64,
    })
}

/// Refuses, before anything starts, a run the machine cannot hold.
pub fn check(s: &Scenario, robots: usize, monitor: bool) -> Result<(), UserError> {
    let needs = of(s, robots, monitor)?;
    check_needs(&needs).map_err(|e| {
        UserError(format!(
            "{robots} robots on a {:.0}-cell grid: the run {e}",
            grid_size(s).map(|g| g.0).unwrap_or(0.0)
        ))
    })
}
