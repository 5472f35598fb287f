//! A prior drawn as a greyscale picture over the map's extent (white = dense): read once, sampled by
//! the filter at its cell centres and by the simulator where it places the person, with one rounding.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot read the prior image: {cause}")]
pub struct PriorImageError {
    pub path: PathBuf,
    pub cause: String,
}

/// Pixels a prior image may have (4096 x 4096).
pub const MAX_PRIOR_PIXELS: u64 = 1 << 24;

pub struct PriorImage {
    pixels: image::ImageBuffer<image::Luma<f32>, Vec<f32>>,
}

impl PriorImage {
    /// The bytes of the image file at `path`, bounded as every input file is.
    pub fn read(path: &Path) -> Result<Vec<u8>, PriorImageError> {
        crate::files::read_bounded(path, crate::files::MAX_IMAGE_BYTES).map_err(|e| PriorImageError {
            path: path.to_path_buf(),
            cause: e.to_string(),
        })
    }

    /// The image from its file's bytes, already read; `path` names it in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, PriorImageError> {
        let fail = |cause: String| PriorImageError {
            path: path.to_path_buf(),
            cause,
        };
        let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| fail(e.to_string()))?;
        let (w, h) = reader.into_dimensions().map_err(|e| fail(e.to_string()))?;
        if w as u64 * h as u64 > MAX_PRIOR_PIXELS {
            return Err(fail(format!(
                "{w} x {h} pixels; a prior image may have at most {MAX_PRIOR_PIXELS} (it is sampled once per filter cell)"
            )));
        }
        let pixels = image::load_from_memory(bytes)
            .map_err(|e| fail(e.to_string()))?
            .to_luma32f();
        Ok(Self { pixels })
    }

    /// Whether fractions `u`, `v` (as for `at`) fall on a pixel.
    pub fn covers(&self, u: f64, v: f64) -> bool {
        let (w, h) = (self.pixels.width(), self.pixels.height());
        ((u * w as f64) as u32) < w && (((1.0 - v) * h as f64) as u32) < h
    }

    /// The density at fractions `u` across (from the left) and `v` up (from the bottom) of the map, in
    /// [0, 1]; the image's row 0 is the top of the map.
    pub fn at(&self, u: f64, v: f64) -> f32 {
        let (w, h) = (self.pixels.width(), self.pixels.height());
        let px = ((u * w as f64) as u32).min(w - 1);
        let py = (((1.0 - v) * h as f64) as u32).min(h - 1);
        self.pixels.get_pixel(px, py).0[0]
    }
}
