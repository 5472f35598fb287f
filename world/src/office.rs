//! Office floors of any size, generated from a seed: horizontal corridors (joined by a spine along
//! the west wall when there are several), rooms on both sides of each with a door to it, some
//! rooms joined to their neighbour, and furniture in every room. `asn map office` writes one as a
//! ROS map; scenarios at scale are made on them.

use crate::drawing::{Canvas, WALL_M};
use crate::map::OccupancyMap;
use crate::splitmix::SplitMix64;

/// Corridor width.
const CORRIDOR_M: f64 = 2.0;
/// Narrowest room the generator makes.
const MIN_ROOM_M: f64 = 2.5;
const DOOR_M: f64 = 1.0;

/// What to generate.
#[derive(Debug, Clone, Copy)]
pub struct OfficeSpec {
    pub width_m: f64,
    pub height_m: f64,
    pub rooms: usize,
    pub seed: u64,
    pub resolution_m: f64,
}

/// The floor's random stream: a seed gives the same floor everywhere.
struct Rng(SplitMix64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0.next_f64()
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Corridor strips for a floor `height_m` tall: one per 12 m, rooms 2.5 m deep at least.
fn strips(height_m: f64) -> usize {
    ((height_m / 12.0).round() as usize).max(1)
}

/// Checks the numbers; the message names the option and what is allowed.
pub fn check(s: &OfficeSpec) -> Result<(), String> {
    let within = |name: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(format!("--{name}: {v} is outside [{lo}, {hi}]"))
        }
    };
    within("width", s.width_m, 8.0, 400.0)?;
    within("height", s.height_m, 8.0, 400.0)?;
    within("resolution", s.resolution_m, 0.02, 0.5)?;
    let k = strips(s.height_m);
    let x0 = if k > 1 { CORRIDOR_M } else { 0.0 };
    let per_side = ((s.width_m - x0) / MIN_ROOM_M).floor() as usize;
    let most = per_side * 2 * k;
    if s.rooms == 0 || s.rooms > most {
        return Err(format!(
            "--rooms: {} rooms do not fit a {} x {} m floor (1 to {most})",
            s.rooms, s.width_m, s.height_m
        ));
    }
    Ok(())
}

/// The floor of `s`: the same for the same numbers.
pub fn generate(s: &OfficeSpec) -> Result<OccupancyMap, String> {
    check(s)?;
    let (w, h) = (s.width_m, s.height_m);
    let mut rng = Rng(SplitMix64(s.seed ^ 0x0FF1_CE00_0000_0000));
    let mut cv = Canvas::new(w, h, s.resolution_m);
    cv.outline(w, h);
    let k = strips(h);
    let strip = h / k as f64;
    // With several corridors, a spine along the west wall joins them.
    let x0 = if k > 1 { CORRIDOR_M } else { 0.0 };
    if k > 1 {
        cv.vwall(x0, 0.0, h);
    }
    let sides = 2 * k;
    for side in 0..sides {
        let i = side / 2;
        let (lo, hi) = (i as f64 * strip, (i + 1) as f64 * strip);
        let (c_lo, c_hi) = ((lo + hi - CORRIDOR_M) / 2.0, (lo + hi + CORRIDOR_M) / 2.0);
        // Rooms below the corridor (even sides) or above it (odd).
        let (y0, y1, wall_y) = if side % 2 == 0 {
            (lo, c_lo, c_lo)
        } else {
            (c_hi, hi, c_hi)
        };
        if side % 2 == 0 && i > 0 {
            // The wall between two strips, open to the spine.
            cv.hwall(x0, w, lo);
        }
        cv.hwall(x0, w, wall_y);
        if k > 1 {
            // The corridor opens onto the spine.
            cv.vdoor(x0, (c_lo + c_hi) / 2.0, CORRIDOR_M - 2.0 * WALL_M);
        }
        let n = s.rooms / sides + usize::from(side < s.rooms % sides);
        if n == 0 {
            continue;
        }
        let room_w = (w - x0) / n as f64;
        // Partitions moved by up to a quarter of a room, never narrower than the least room.
        let mut xs: Vec<f64> = (0..=n).map(|j| x0 + j as f64 * room_w).collect();
        for j in 1..n {
            let jitter = rng.range(-0.25, 0.25) * room_w;
            xs[j] = (xs[j] + jitter).clamp(
                xs[j - 1] + MIN_ROOM_M,
                x0 + (j as f64 + 1.0) * room_w - MIN_ROOM_M * 0.5,
            );
        }
        for j in 0..n {
            let (a, b) = (xs[j], xs[j + 1]);
            if j > 0 {
                cv.vwall(a, y0, y1);
                if rng.next() < 0.3 {
                    cv.vdoor(a, (y0 + y1) / 2.0, 0.9);
                }
            }
            cv.hdoor(
                rng.range(a + 0.6 + DOOR_M / 2.0, b - 0.6 - DOOR_M / 2.0),
                wall_y,
                DOOR_M,
            );
            furnish(&mut cv, &mut rng, [a, y0, b, y1], wall_y);
        }
    }
    Ok(cv.into_map())
}

/// One to three pieces in the room `[x0, y0, x1, y1]`, clear of the walls and of each other, and
/// a metre clear of the corridor wall at `door_y`, so that every door stays open.
fn furnish(cv: &mut Canvas, rng: &mut Rng, room: [f64; 4], door_y: f64) {
    let [x0, y0, x1, y1] = room;
    let (wall, gap, door_clear) = (0.5, 0.8, 1.0);
    let (fy0, fy1) = if (door_y - y0).abs() < (door_y - y1).abs() {
        (y0 + door_clear, y1 - wall)
    } else {
        (y0 + wall, y1 - door_clear)
    };
    let mut placed: Vec<[f64; 4]> = Vec::new();
    let pieces = 1 + (rng.next() * 3.0) as usize;
    for _ in 0..pieces {
        for _ in 0..20 {
            let (pw, ph) = (rng.range(0.6, 1.8), rng.range(0.6, 1.2));
            if x1 - x0 - 2.0 * wall < pw || fy1 - fy0 < ph {
                break;
            }
            let (px, py) = (rng.range(x0 + wall, x1 - wall - pw), rng.range(fy0, fy1 - ph));
            let clear = placed
                .iter()
                .all(|q| px + pw + gap < q[0] || q[2] + gap < px || py + ph + gap < q[1] || q[3] + gap < py);
            if clear {
                cv.furniture(px, py, pw, ph);
                placed.push([px, py, px + pw, py + ph]);
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Cell;

    fn spec(w: f64, h: f64, rooms: usize, seed: u64) -> OfficeSpec {
        OfficeSpec {
            width_m: w,
            height_m: h,
            rooms,
            seed,
            resolution_m: 0.1,
        }
    }

    /// Free cells reachable from `start` through free 4-neighbours.
    fn reachable(m: &OccupancyMap, start: (usize, usize)) -> usize {
        let mut seen = vec![false; m.width * m.height];
        let mut stack = vec![start];
        let mut n = 0;
        while let Some((c, r)) = stack.pop() {
            let i = r * m.width + c;
            if seen[i] || m.cell(c, r) != Cell::Free {
                continue;
            }
            seen[i] = true;
            n += 1;
            if c > 0 {
                stack.push((c - 1, r));
            }
            if r > 0 {
                stack.push((c, r - 1));
            }
            if c + 1 < m.width {
                stack.push((c + 1, r));
            }
            if r + 1 < m.height {
                stack.push((c, r + 1));
            }
        }
        n
    }

    #[test]
    fn every_free_cell_of_a_generated_floor_is_reachable_and_a_seed_repeats() {
        for (w, h, rooms, seed) in [(20.0, 15.0, 6, 1), (60.0, 40.0, 24, 2), (100.0, 60.0, 40, 3)] {
            let m = generate(&spec(w, h, rooms, seed)).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((m.width, m.height), ((w * 10.0) as usize, (h * 10.0) as usize));
            let free = m.count(Cell::Free);
            // A corridor centre is free; everything free is reachable from it.
            let strip = h / strips(h) as f64;
            let start = m.world_to_cell(w / 2.0, strip / 2.0).unwrap_or((0, 0));
            assert_eq!(reachable(&m, start), free, "{w} x {h}");
            let share = free as f64 / (m.width * m.height) as f64;
            assert!((0.6..0.97).contains(&share), "{w} x {h}: {share}");
            assert_eq!(
                generate(&spec(w, h, rooms, seed)).map(|g| g.cells().to_vec()),
                Ok(m.cells().to_vec())
            );
        }
        let a = generate(&spec(30.0, 20.0, 8, 1)).map(|m| m.cells().to_vec());
        let b = generate(&spec(30.0, 20.0, 8, 2)).map(|m| m.cells().to_vec());
        assert_ne!(a, b, "another seed, another floor");
    }

    #[test]
    fn impossible_floors_are_refused_with_the_option_named() {
        assert!(generate(&spec(20.0, 15.0, 0, 1)).is_err_and(|e| e.contains("--rooms")));
        assert!(generate(&spec(20.0, 15.0, 100, 1)).is_err_and(|e| e.contains("--rooms")));
        assert!(generate(&spec(5.0, 15.0, 2, 1)).is_err_and(|e| e.contains("--width")));
        assert!(generate(&spec(20.0, f64::NAN, 2, 1)).is_err_and(|e| e.contains("--height")));
    }
}
