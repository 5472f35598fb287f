//! Checks of what arrives from other processes, before anything of it is used.

use asn_search::grid::{GridError, check_cells};
use asn_world::msg::{PoseMsg, ScanHeader};

use crate::security::Refusal;

pub(crate) fn check_grid_cells(cells: &[f32], expected: usize) -> Result<(), &'static str> {
    if cells.len() != expected {
        return Err("its number of cells is not this node's grid's");
    }
    check_cells(cells).map_err(|e| match e {
        GridError::NoMass => "it holds no mass",
        GridError::Negative => "a cell is negative",
        _ => "a cell is not finite",
    })
}

/// A scan for robot `me` with the beams the node expects, every range a finite distance.
pub(crate) fn check_scan(h: &ScanHeader, ranges: &[f32], me: u32, beams: usize) -> Result<(), (Refusal, &'static str)> {
    if h.robot != me {
        return Err((Refusal::WrongSender, "it is another robot's"));
    }
    if h.count as usize != ranges.len() || ranges.len() != beams {
        return Err((
            Refusal::Malformed,
            "its number of ranges is not the header's or the scenario's",
        ));
    }
    if !(h.angle_min_rad.is_finite()
        && h.angle_increment_rad.is_finite()
        && h.range_max_m.is_finite()
        && h.range_max_m > 0.0)
    {
        return Err((Refusal::Malformed, "its angles or maximum range are not finite"));
    }
    if !ranges.iter().all(|r| (0.0..=f32::MAX).contains(r)) {
        return Err((Refusal::Malformed, "a range is negative or not finite"));
    }
    Ok(())
}

pub(crate) fn check_pose(p: &PoseMsg, me: u32) -> Result<(), (Refusal, &'static str)> {
    let coord = |v: f64| v.abs() <= asn_world::scenario::limits::MAX_COORD_M;
    if p.robot != me {
        return Err((Refusal::WrongSender, "it is another robot's"));
    }
    if !(coord(p.x_m) && coord(p.y_m) && p.heading_rad.is_finite()) {
        return Err((Refusal::Malformed, "a coordinate is not finite or out of range"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_cells_must_be_finite_non_negative_and_carry_mass() {
        let mut cells = vec![1.0 / 224.0; 224];
        assert_eq!(check_grid_cells(&cells, 224), Ok(()));
        assert!(check_grid_cells(&cells[..200], 224).is_err());
        cells[50] = f32::NAN;
        assert!(check_grid_cells(&cells, 224).is_err());
        cells[50] = -0.1;
        assert!(check_grid_cells(&cells, 224).is_err());
        assert!(check_grid_cells(&[0.0; 224], 224).is_err());
    }

    #[test]
    fn scans_and_poses_must_be_this_robots_and_finite() {
        let h = ScanHeader {
            robot: 1,
            count: 3,
            cycle: 0,
            stamp_ns: 0,
            angle_min_rad: -1.0,
            angle_increment_rad: 1.0,
            range_max_m: 10.0,
            _pad: 0,
        };
        assert_eq!(check_scan(&h, &[1.0, 2.0, 10.0], 1, 3), Ok(()));
        assert!(check_scan(&h, &[1.0, 2.0, 10.0], 0, 3).is_err());
        assert!(check_scan(&h, &[1.0, 2.0], 1, 3).is_err());
        assert!(check_scan(&h, &[1.0, f32::NAN, 10.0], 1, 3).is_err());
        assert!(check_scan(&h, &[1.0, -2.0, 10.0], 1, 3).is_err());
        assert!(
            check_scan(
                &ScanHeader {
                    range_max_m: f32::INFINITY,
                    ..h
                },
                &[1.0, 2.0, 3.0],
                1,
                3
            )
            .is_err()
        );
        let p = PoseMsg {
            robot: 1,
            x_m: 1.0,
            y_m: 2.0,
            heading_rad: 0.3,
            ..Default::default()
        };
        assert_eq!(check_pose(&p, 1), Ok(()));
        assert!(check_pose(&p, 2).is_err());
        assert!(
            check_pose(
                &PoseMsg {
                    x_m: f64::INFINITY,
                    ..p
                },
                1
            )
            .is_err()
        );
        assert!(
            check_pose(
                &PoseMsg {
                    heading_rad: f64::NAN,
                    ..p
                },
                1
            )
            .is_err()
        );
    }
}
