//! The ranges of a scenario's numbers, and of what they imply (cycles, cells): one place, documented in
//! `configs/README.md`. They keep every run within what a machine can hold and a cycle can compute;
//! what depends on the map (grid cells, memory) is checked once the map is known.

pub const MAX_DURATION_S: f64 = 1e6;
pub const MIN_PERIOD_S: f64 = 1e-3;
pub const MAX_PERIOD_S: f64 = 60.0;
/// Simulated seconds per wall second a paced lockstep run may be asked for.
pub const MIN_PACE: f64 = 1e-3;
pub const MAX_PACE: f64 = 1e6;
pub const MAX_CYCLES: u64 = 10_000_000;
pub const MIN_FILTER_RES_M: f64 = 0.01;
pub const MAX_FILTER_RES_M: f64 = 5.0;
/// The target's step σ in filter cells: the prediction's kernel is 7σ + 1 taps.
pub const MAX_SIGMA_CELLS: f64 = 30.0;
/// The detection model's reach in filter cells: its window is (2 reach + 3)² cells.
pub const MAX_REACH_CELLS: f64 = 500.0;
pub const MAX_PRIOR_COMPONENTS: usize = 1000;
pub const MAX_COORD_M: f64 = 1e6;
pub const MIN_SPEED_M_S: f64 = 0.001;
pub const MAX_SPEED_M_S: f64 = 5.0;
pub const MAX_HORIZON_STEPS: usize = 20;
pub const MAX_ROBOTS: usize = 10_000;
pub const MAX_BEAMS: usize = 4096;
pub const MAX_LASER_RANGE_M: f64 = 100.0;
pub const MAX_BUDGET_MS: f64 = 3_600_000.0;
pub const MAX_SNAPSHOTS: usize = 1000;
pub const MAX_OUTAGES: usize = 10_000;
/// Cells of one filter grid (16 MB of f32).
pub const MAX_GRID_CELLS: usize = 1 << 22;
/// Gaussian terms the prior evaluates: components times grid cells.
pub const MAX_PRIOR_TERMS: f64 = 2e8;

/// A number as a person reads it: exponents for the very small and the very large.
pub fn number(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// One end of a range.
#[derive(Debug, Clone, Copy)]
pub enum End {
    Open(f64),
    Closed(f64),
}
pub use End::{Closed, Open};

fn show(lo: End, hi: End) -> String {
    let (l, lb) = match lo {
        Open(v) => (v, '('),
        Closed(v) => (v, '['),
    };
    let (h, hb) = match hi {
        Open(v) => (v, ')'),
        Closed(v) => (v, ']'),
    };
    format!("{lb}{}, {}{hb}", number(l), number(h))
}

/// Range checks with errors that name the field, the range and the value.
pub struct Ranges;

impl Ranges {
    pub fn range(&self, field: &str, v: f64, lo: End, hi: End) -> Result<(), Invalid> {
        let above = match lo {
            Open(l) => v > l,
            Closed(l) => v >= l,
        };
        let below = match hi {
            Open(h) => v < h,
            Closed(h) => v <= h,
        };
        // NaN fails both comparisons; infinities fail the finite bounds.
        if above && below {
            Ok(())
        } else {
            Err(Invalid::OutOfRange {
                field: field.into(),
                range: show(lo, hi),
                got: number(v),
            })
        }
    }

    pub fn count(&self, field: &str, v: usize, lo: usize, hi: usize) -> Result<(), Invalid> {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(Invalid::OutOfRange {
                field: field.into(),
                range: format!("[{lo}, {hi}]"),
                got: v.to_string(),
            })
        }
    }
}

/// A scenario that breaks a rule: the field, and what was expected of it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Invalid {
    #[error("field `{field}` must be in {range}, got {got}")]
    OutOfRange { field: String, range: String, got: String },
    #[error("field `{field}`: {why}")]
    Field { field: String, why: String },
}

/// The `Invalid::Field` error of `field`.
pub fn invalid(field: impl Into<String>, why: impl Into<String>) -> Invalid {
    Invalid::Field {
        field: field.into(),
        why: why.into(),
    }
}
