//! From a pixel to a ROS OccupancyGrid value, as `loadMapFromFile` in Nav2 Jazzy's map_io.cpp does it.

use super::{Cell, MapMode};

/// ROS OccupancyGrid values.
pub const UNKNOWN: i8 = -1;
pub const FREE: i8 = 0;
pub const OCCUPIED: i8 = 100;

/// A graded value at or above this blocks the search: it is nearer `occupied_thresh` than
/// `free_thresh` (scale mode spreads 0..100 between them), and the search only knows passable or not.
pub const BLOCKED_FROM: i8 = 50;

/// A pixel as Nav2 sees it: GraphicsMagick's 8-bit grey, and 8-bit alpha (255 in an image without).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shade {
    pub grey: u8,
    pub alpha: u8,
}

impl Shade {
    pub fn opaque(grey: u8) -> Self {
        Self { grey, alpha: u8::MAX }
    }
}

/// Colour to grey as GraphicsMagick's `GrayscaleType` does (Nav2 links it, built with 16-bit samples):
/// Rec. 601 luma from float tables, rounded to 16 bits, then `q / 257` (truncating) to 8 bits.
pub fn grey_of_rgb16(r: u16, g: u16, b: u16) -> u8 {
    let y = 0.299f32 * f32::from(r) + 0.587f32 * f32::from(g) + 0.114f32 * f32::from(b);
    let y16 = (f64::from(y) + 0.5).floor().clamp(0.0, 65535.0) as u32;
    (y16 / 257) as u8
}

/// 8-bit samples widen to GraphicsMagick's 16 (x 257) and narrow back with `q / 257`.
pub fn wide(v: u8) -> u16 {
    u16::from(v) * 257
}

pub fn narrow(v: u16) -> u8 {
    (v / 257) as u8
}

/// The YAML's interpretation settings.
pub struct Rules {
    pub negate: bool,
    pub occupied: f64,
    pub free: f64,
    pub mode: MapMode,
}

impl Rules {
    pub fn value(&self, px: Shade) -> i8 {
        if self.mode == MapMode::Raw {
            // Nav2 casts the grey byte to int8 and keeps 0..=100; raw mode ignores alpha.
            return if px.grey <= 100 { px.grey as i8 } else { UNKNOWN };
        }
        // Nav2 works in float with the thresholds converted to float, so ties fall as they do there.
        let shade = f32::from(px.grey) / 255.0;
        let p = if self.negate { shade } else { 1.0 - shade };
        let (occupied, free) = (self.occupied as f32, self.free as f32);
        let mut v = if p <= free {
            FREE
        } else if p >= occupied {
            OCCUPIED
        } else {
            UNKNOWN
        };
        if self.mode == MapMode::Scale && p > free && p < occupied {
            let span = (self.occupied - self.free) as f32;
            // f32::round halves away from zero, as Eigen's round (std::round) does.
            v = ((p - free) / span * 100.0).round() as i8;
        }
        if px.alpha < u8::MAX { UNKNOWN } else { v }
    }
}

/// The search's view of a value: unknown stays unknown, a graded cost blocks from `BLOCKED_FROM` up.
pub fn cell_of(v: i8) -> Cell {
    if v < 0 {
        Cell::Unknown
    } else if v >= BLOCKED_FROM {
        Cell::Occupied
    } else {
        Cell::Free
    }
}

pub fn value_of(c: Cell) -> i8 {
    match c {
        Cell::Free => FREE,
        Cell::Occupied => OCCUPIED,
        Cell::Unknown => UNKNOWN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules(mode: MapMode) -> Rules {
        Rules {
            negate: false,
            occupied: 0.65,
            free: 0.25,
            mode,
        }
    }

    #[test]
    fn luminance_of_grey_is_the_grey_and_colours_weigh_as_rec_601() {
        // A colour image of grey pixels reads as the grey image would.
        for v in 0..=255u8 {
            assert_eq!(grey_of_rgb16(wide(v), wide(v), wide(v)), v);
        }
        // 0.299 x 255 = 76.2, 0.587 x 255 = 149.7 (truncated by q / 257), 0.114 x 255 = 29.1.
        assert_eq!(grey_of_rgb16(wide(255), 0, 0), 76);
        assert_eq!(grey_of_rgb16(0, wide(255), 0), 149);
        assert_eq!(grey_of_rgb16(0, 0, wide(255)), 29);
        // Rec. 709 would give 54 and 182 for red and green; a plain mean 85 for each.
        assert_eq!(grey_of_rgb16(wide(255), wide(255), 0), 225);
    }

    #[test]
    fn the_blocking_rule_for_graded_values() {
        assert_eq!(cell_of(-1), Cell::Unknown);
        assert_eq!(cell_of(0), Cell::Free);
        assert_eq!(cell_of(49), Cell::Free);
        assert_eq!(cell_of(50), Cell::Occupied);
        assert_eq!(cell_of(100), Cell::Occupied);
        for c in [Cell::Free, Cell::Occupied, Cell::Unknown] {
            assert_eq!(cell_of(value_of(c)), c);
        }
    }

    #[test]
    fn ties_fall_as_in_float() {
        // 51 / 255 is exactly 0.2 in f32, so p = 0.8f: occupied at occupied_thresh 0.8.
        let r = Rules {
            occupied: 0.8,
            free: 0.2,
            ..rules(MapMode::Trinary)
        };
        assert_eq!(r.value(Shade::opaque(51)), OCCUPIED);
        assert_eq!(r.value(Shade::opaque(204)), FREE);
        assert_eq!(r.value(Shade::opaque(52)), UNKNOWN);
        // (255 - 153) / 255 is 0.4 in f64, but 1 - 153 / 255 is just below 0.4f in f32: not occupied.
        let r = Rules { occupied: 0.4, ..r };
        assert_eq!(r.value(Shade::opaque(153)), UNKNOWN);
        assert_eq!(rules(MapMode::Raw).value(Shade { grey: 7, alpha: 0 }), 7);
    }
}
