//! What the benchmarks share: their flags' parsers, the table's number format, and running this
//! program as a child with a line of progress.

use std::process::Command;
use std::time::Instant;

pub const KIB: usize = 1024;
pub const MIB: usize = 1024 * 1024;
/// The largest payload a sweep takes: its services hold several samples of it in shared memory.
pub const MAX_PAYLOAD: usize = 64 * MIB;

/// A number of seconds in [0, 3600].
pub fn seconds(v: &str) -> Result<f64, String> {
    let s: f64 = v.parse().map_err(|_| format!("`{v}` is not a number"))?;
    if (0.0..=3600.0).contains(&s) {
        Ok(s)
    } else {
        Err(format!("must be in [0, 3600] seconds, got {v}"))
    }
}

/// Parses `1k`, `64k`, `1m`, `4m` or plain bytes: a multiple of 4 (f32 cells) from 4 B to 64 MiB.
pub fn payload_size(v: &str) -> Result<usize, String> {
    let t = v.trim().to_ascii_lowercase();
    let (digits, unit) = match t.strip_suffix('k') {
        Some(d) => (d, KIB),
        None => match t.strip_suffix('m') {
            Some(d) => (d, MIB),
            None => (t.as_str(), 1),
        },
    };
    let bytes = digits
        .parse::<usize>()
        .ok()
        .and_then(|n| n.checked_mul(unit))
        .ok_or_else(|| format!("`{v}` is not a size (bytes, or a whole number with k or m)"))?;
    if bytes == 0 || bytes % 4 != 0 || bytes > MAX_PAYLOAD {
        return Err(format!(
            "`{v}` is {bytes} B: a payload must be a multiple of 4 bytes (f32 cells) from 4 B to 64 MiB"
        ));
    }
    Ok(bytes)
}

/// A figure with as many digits as its size deserves.
pub fn f(x: f64) -> String {
    if !x.is_finite() {
        "–".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

/// Where a benchmark of many runs is: steps done of all, and since when.
pub struct Progress {
    pub done: usize,
    pub total: usize,
    pub began: Instant,
}

impl Progress {
    pub fn new(total: usize) -> Self {
        Self {
            done: 0,
            total,
            began: Instant::now(),
        }
    }

    /// Says which step starts and, from the steps so far, about how long the rest takes.
    pub fn step(&mut self, bench: &str, what: &str) {
        self.done += 1;
        let left = match self.done {
            1 => String::new(),
            k => {
                let per_step = self.began.elapsed().as_secs_f64() / (k - 1) as f64;
                format!(", about {:.0} min left", per_step * (self.total + 1 - k) as f64 / 60.0)
            }
        };
        tracing::info!("{bench}: step {} of {}{left}: {what}", self.done, self.total);
    }
}

/// Runs this program with `args`; Ok(wall seconds) when it exited 0, else its last error line.
pub fn run_child(args: &[String]) -> Result<f64, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let out = Command::new(exe).args(args).output().map_err(|e| e.to_string())?;
    let wall = t0.elapsed().as_secs_f64();
    if out.status.success() {
        return Ok(wall);
    }
    let err = String::from_utf8_lossy(&out.stderr);
    Err(err
        .lines()
        .rev()
        .find(|l| l.starts_with("error"))
        .unwrap_or("failed without an error line")
        .to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_their_units_and_out_of_range_ones_are_refused() {
        assert_eq!(payload_size("1k"), Ok(1024));
        assert_eq!(payload_size("64K"), Ok(64 * 1024));
        assert_eq!(payload_size("4m"), Ok(4 * 1024 * 1024));
        assert_eq!(payload_size("1000"), Ok(1000));
        for bad in ["0", "3", "1001", "65m", "x", "-4", "1.5k", ""] {
            let e = payload_size(bad).expect_err(bad);
            assert!(e.contains(&format!("`{bad}`")), "{e}");
        }
    }
}
