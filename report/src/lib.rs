//! The reports asn writes, typed: `summary.json` and `latency.json` of a run, `stress.json`, and
//! `asn bench transport`'s JSON. The command that writes one, `asn eval` and the tests all read it
//! through these types, so a field is never read back with a silent default.

pub mod stress;
pub mod summary;
pub mod transport;

use std::path::{Path, PathBuf};

pub use stress::{Percentiles, StressReport};
pub use summary::{LatencyReport, Summary};
pub use transport::TransportReport;

/// The layout of every report with a `schema_version` field. Raised with a line in CHANGELOG.md when
/// a field is added, removed or changes meaning.
pub const SCHEMA_VERSION: u32 = 1;

/// A report that is there but cannot be read as one.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{path}: {cause}")]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{path}: written by another asn (schema_version {found}; this one reads {SCHEMA_VERSION})")]
    OtherSchema { path: PathBuf, found: String },
    #[error("{path}: not a report this asn writes: {cause}")]
    NotAReport { path: PathBuf, cause: serde_json::Error },
}

/// A report: None when none was written (its process died, or was killed before its end); an
/// error when the file is there but is not such a report. A report whose `schema_version` is not
/// this build's is refused whole, before its fields are looked at.
pub fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>, ReadError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(cause) => {
            return Err(ReadError::Io {
                path: path.into(),
                cause,
            });
        }
    };
    let not_a_report = |cause| ReadError::NotAReport {
        path: path.into(),
        cause,
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(not_a_report)?;
    if let Some(found) = value.get("schema_version")
        && found.as_u64() != Some(u64::from(SCHEMA_VERSION))
    {
        return Err(ReadError::OtherSchema {
            path: path.into(),
            found: found.to_string(),
        });
    }
    serde_json::from_value(value).map(Some).map_err(not_a_report)
}
