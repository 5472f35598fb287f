//! The files of a run, read once by whoever starts it and handed on: the launcher seals them in one
//! blob that every process of the run reads at start, so that no child opens the scenario, the map or
//! the prior image again (and a file changed on disk during a run changes nothing in it).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::map::{MapError, MapFiles, OccupancyMap};
use crate::prior_image::{PriorImage, PriorImageError};
use crate::scenario::{PriorKind, Resolved, Scenario, ScenarioError};

/// Marks a blob of run files, and its layout's version, ahead of its postcard bytes.
const MAGIC: &[u8; 8] = b"asnrun\x00\x01";

/// The prior image's file as read.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImageFile {
    pub path: PathBuf,
    pub bytes: Vec<u8>,
}

/// Every file a run's processes need, as read.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunFiles {
    /// The scenario as run (TOML, its paths absolute): what `<out>/config.toml` holds.
    pub scenario: String,
    pub map: MapFiles,
    pub prior_image: Option<ImageFile>,
}

/// Why a run's files cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum InputsError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    PriorImage(#[from] PriorImageError),
    #[error("{path}: cannot read: {cause}")]
    Read { path: PathBuf, cause: std::io::Error },
    #[error("{path}: a damaged blob of run files: {cause}")]
    Blob { path: PathBuf, cause: postcard::Error },
    #[error("the run's files cannot be sealed: {0}")]
    Seal(postcard::Error),
    #[error("the scenario cannot be written as TOML: {0}")]
    Text(#[from] toml::ser::Error),
}

impl RunFiles {
    /// Reads the map and the prior image `s` names (its paths as they stand).
    pub fn read(s: &Scenario) -> Result<Self, InputsError> {
        let map = MapFiles::read(&s.map)?;
        let prior_image = match (&s.prior.kind, &s.prior.image) {
            (PriorKind::Image, Some(p)) => Some(ImageFile {
                path: p.clone(),
                bytes: PriorImage::read(p)?,
            }),
            _ => None,
        };
        Ok(Self {
            scenario: toml::to_string(s)?,
            map,
            prior_image,
        })
    }

    /// The bytes to seal for the children.
    pub fn to_bytes(&self) -> Result<Vec<u8>, InputsError> {
        let mut out = MAGIC.to_vec();
        postcard::to_io(self, &mut out).map_err(InputsError::Seal)?;
        Ok(out)
    }

    /// The files of a run from `path`: a launcher's blob, or a scenario file of one's own (then its
    /// map and prior image are read here).
    pub fn open(path: &Path) -> Result<Self, InputsError> {
        let max = crate::files::MAX_SCENARIO_BYTES + crate::files::MAX_YAML_BYTES + 2 * crate::files::MAX_IMAGE_BYTES;
        let bytes = crate::files::read_bounded(path, max).map_err(|cause| InputsError::Read {
            path: path.to_path_buf(),
            cause,
        })?;
        let Some(body) = bytes.strip_prefix(MAGIC) else {
            // A scenario of one's own, read once: its text is what was just read.
            let text = crate::files::as_text(&bytes, crate::files::MAX_SCENARIO_BYTES).map_err(|e| ScenarioError {
                path: path.to_path_buf(),
                problem: e.into(),
            })?;
            return Self::read(&Scenario::from_text(path, text)?);
        };
        postcard::from_bytes(body).map_err(|cause| InputsError::Blob {
            path: path.to_path_buf(),
            cause,
        })
    }

    /// The scenario, resolved; `named` names it in errors.
    pub fn resolved(&self, named: &Path) -> Result<Resolved, ScenarioError> {
        Resolved::with_path(named, Scenario::from_text(named, &self.scenario)?)
    }

    pub fn map(&self) -> Result<OccupancyMap, MapError> {
        OccupancyMap::from_files(&self.map).map(|(m, _)| m)
    }

    pub fn prior_image(&self) -> Result<Option<PriorImage>, PriorImageError> {
        self.prior_image
            .as_ref()
            .map(|f| PriorImage::from_bytes(&f.path, &f.bytes))
            .transpose()
    }

    pub fn maps(&self) -> Result<MapInputs, InputsError> {
        Ok(MapInputs {
            map: self.map()?,
            prior_image: self.prior_image()?,
        })
    }
}

/// The map and the prior image of a run, decoded from its files: what each process is given.
pub struct MapInputs {
    pub map: OccupancyMap,
    pub prior_image: Option<PriorImage>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blob_gives_back_the_files_it_was_made_of_and_a_damaged_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("asn-inputs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(dir.join("m.pgm"), b"P5\n2 1\n255\n\x00\xfe").unwrap_or_else(|e| panic!("{e}"));
        let yaml = "image: m.pgm\nresolution: 0.5\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.25\n";
        std::fs::write(dir.join("m.yaml"), yaml).unwrap_or_else(|e| panic!("{e}"));
        let map = MapFiles::read(&dir.join("m.yaml")).unwrap_or_else(|e| panic!("{e}"));
        let files = RunFiles {
            scenario: "not read here".into(),
            map,
            prior_image: Some(ImageFile {
                path: dir.join("p.png"),
                bytes: vec![1, 2, 3],
            }),
        };
        let bytes = files.to_bytes().unwrap_or_else(|e| panic!("{e}"));
        let blob = dir.join("blob");
        std::fs::write(&blob, &bytes).unwrap_or_else(|e| panic!("{e}"));
        // Gone from disk: the blob alone gives the map.
        let _ = std::fs::remove_file(dir.join("m.pgm"));
        let back = RunFiles::open(&blob).unwrap_or_else(|e| panic!("{e}"));
        let m = back.map().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.cells(), [crate::Cell::Occupied, crate::Cell::Free]);
        assert_eq!(back.scenario, "not read here");
        assert_eq!(back.prior_image.map(|i| i.bytes), Some(vec![1, 2, 3]));
        std::fs::write(&blob, &bytes[..bytes.len() - 2]).unwrap_or_else(|e| panic!("{e}"));
        let err = RunFiles::open(&blob).err().map(|e| e.to_string()).unwrap_or_default();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(err.contains("a damaged blob of run files"), "{err}");
    }
}
