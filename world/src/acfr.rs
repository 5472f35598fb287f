//! Our drawing of an office floor in the spirit of the paper's Fig. 4a: about 16 x 14 m, rooms on
//! both sides of a corridor, doors, and furniture. `asn map acfr` writes it as a ROS map.

use crate::drawing::Canvas;
use crate::map::OccupancyMap;

pub const RESOLUTION_M: f64 = 0.05;
pub const WIDTH_M: f64 = 16.0;
pub const HEIGHT_M: f64 = 14.0;
/// Rooms by name with their extents, used by scenarios to place prior mass.
pub const ROOMS: &[(&str, [f64; 4])] = &[
    ("lab", [0.0, 8.0, 4.0, 14.0]),
    ("office_a", [4.0, 8.0, 8.0, 14.0]),
    ("office_b", [8.0, 8.0, 12.0, 14.0]),
    ("meeting", [12.0, 8.0, 16.0, 14.0]),
    ("kitchen", [0.0, 0.0, 5.5, 6.0]),
    ("open_plan", [5.5, 0.0, 10.5, 6.0]),
    ("store", [10.5, 0.0, 16.0, 6.0]),
    ("corridor", [0.0, 6.0, 16.0, 8.0]),
];

pub fn draw() -> OccupancyMap {
    let mut cv = Canvas::new(WIDTH_M, HEIGHT_M, RESOLUTION_M);
    cv.outline(WIDTH_M, HEIGHT_M);
    // Corridor walls with doors into every room.
    cv.hwall(0.0, WIDTH_M, 8.0);
    cv.hwall(0.0, WIDTH_M, 6.0);
    for x in [2.0, 6.5, 9.5, 14.0] {
        cv.hdoor(x, 8.0, 1.0);
    }
    for x in [3.0, 8.0, 13.5] {
        cv.hdoor(x, 6.0, 1.0);
    }
    // Room partitions, two of them with a connecting door.
    for x in [4.0, 8.0, 12.0] {
        cv.vwall(x, 8.0, HEIGHT_M);
    }
    cv.vdoor(8.0, 12.5, 0.9);
    for x in [5.5, 10.5] {
        cv.vwall(x, 0.0, 6.0);
    }
    cv.vdoor(5.5, 2.0, 0.9);
    // Furniture: desks, benches, a meeting table, cabinets, a kitchen bench.
    cv.furniture(0.6, 11.5, 2.4, 0.8); // lab bench
    cv.furniture(0.6, 9.2, 0.8, 1.4); // lab cabinet
    cv.furniture(4.6, 12.3, 1.4, 0.7); // desks
    cv.furniture(6.4, 10.2, 1.2, 0.7);
    cv.furniture(8.6, 9.0, 0.7, 1.4);
    cv.furniture(10.4, 12.4, 1.2, 0.7);
    cv.furniture(13.2, 10.2, 1.8, 1.6); // meeting table
    cv.furniture(0.4, 0.4, 3.0, 0.7); // kitchen bench
    cv.furniture(2.6, 3.4, 1.2, 1.0); // kitchen table
    cv.furniture(6.4, 3.6, 1.4, 0.7); // open plan desks
    cv.furniture(8.4, 1.2, 1.4, 0.7);
    cv.furniture(11.2, 0.4, 4.2, 0.6); // store shelves
    cv.furniture(13.0, 2.8, 0.6, 2.2);
    cv.into_map()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Cell;

    #[test]
    fn office_has_rooms_and_open_doors() {
        let m = draw();
        assert_eq!((m.width, m.height), (320, 280));
        assert!(m.is_free_at(6.5, 8.0), "door into office_a");
        assert!(!m.is_free_at(5.0, 8.0), "corridor wall");
        assert!(m.is_free_at(8.0, 7.0), "corridor");
        let free = m.count(Cell::Free) as f64 * RESOLUTION_M * RESOLUTION_M;
        assert!(free > 150.0 && free < 224.0, "free area {free} m^2");
    }
}
