//! `asn monitor --ros2`: every node's estimate as a `nav_msgs/OccupancyGrid` on `/<robot>/estimate`
//! (frame `map`, the filter's grid), scaled so that its densest cell is 100: RViz and Foxglove show
//! it as a map layer over /map. Latched, so that a viewer that comes later sees the newest at once.

use asn_world::raycast::GridGeometry;

use crate::dds::{DdsError, RosNode, types};
use crate::msgs::{OccupancyGrid, Time};
use crate::sim_bridge::{check_names, ros_name};

pub struct EstimateBridge {
    estimates: Vec<ros2_client::Publisher<OccupancyGrid>>,
    /// Dropped after its publishers (fields drop in order).
    _node: RosNode,
}

impl EstimateBridge {
    /// A publisher for each of `robots` (the scenario's order) on DDS domain `domain_id`.
    pub fn new(domain_id: u16, robots: &[String]) -> Result<Self, DdsError> {
        check_names(robots).map_err(|why| DdsError::Name("--ros2".into(), why))?;
        let mut node = RosNode::new(domain_id, "monitor")?;
        let estimates = robots
            .iter()
            .map(|r| node.publish_latched(&format!("/{}/estimate", ros_name(r)), types::OCCUPANCY_GRID))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { estimates, _node: node })
    }

    /// Robot `robot`'s estimate, `cells` on the grid `geom` (row 0 at its origin, as ROS has it).
    pub fn publish(&mut self, robot: usize, geom: &GridGeometry, cells: &[f32]) {
        let Some(p) = self.estimates.get(robot) else { return };
        if let Err(e) = p.publish(estimate_grid(geom, cells, Time::now())) {
            tracing::debug!("ROS 2 estimate not sent: {e:?}");
        }
    }
}

/// `cells` as an OccupancyGrid: 0 where the density is 0, 100 at its densest cell.
pub fn estimate_grid(geom: &GridGeometry, cells: &[f32], stamp: Time) -> OccupancyGrid {
    let peak = cells.iter().copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max);
    let scale = if peak > 0.0 { 100.0 / peak } else { 0.0 };
    let data = cells
        .iter()
        .map(|&v| {
            if v.is_finite() {
                (v * scale).round().clamp(0.0, 100.0) as i8
            } else {
                0
            }
        })
        .collect();
    OccupancyGrid::in_map(geom, stamp, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_densest_cell_is_100_and_an_empty_one_0() {
        let geom = GridGeometry {
            width: 3,
            height: 1,
            resolution_m: 0.1,
            origin_m: [1.0, 2.0],
        };
        let g = estimate_grid(&geom, &[0.0, 0.002, 0.004], Time::default());
        assert_eq!(g.data, vec![0, 50, 100]);
        assert_eq!((g.info.width, g.info.height), (3, 1));
        assert_eq!(g.info.origin.position.x, 1.0);
        let flat = estimate_grid(&geom, &[0.0; 3], Time::default());
        assert_eq!(flat.data, vec![0, 0, 0]);
    }
}
