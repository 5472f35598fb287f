//! The map image, decoded once and read a pixel at a time (a large map is held only once, a greyscale
//! one, the usual kind, in its own 8 bits).

use std::path::Path;

use image::{ImageBuffer, Luma, LumaA, Rgb, Rgba};

use super::values::{Shade, grey_of_rgb16, narrow, wide};
use super::{MAX_PIXELS, MapError, map_err};

pub struct Pixels {
    pub width: usize,
    pub height: usize,
    data: Data,
}

type Buf<P> = ImageBuffer<P, Vec<<P as image::Pixel>::Subpixel>>;

/// The layouts PNG and PGM decode to; any other is widened to 16-bit RGBA.
enum Data {
    Grey8(Buf<Luma<u8>>),
    GreyA8(Buf<LumaA<u8>>),
    Rgb8(Buf<Rgb<u8>>),
    Rgba8(Buf<Rgba<u8>>),
    Grey16(Buf<Luma<u16>>),
    GreyA16(Buf<LumaA<u16>>),
    Rgb16(Buf<Rgb<u16>>),
    Rgba16(Buf<Rgba<u16>>),
}

impl Pixels {
    /// The pixel at (col, row), row 0 the top of the image.
    pub fn at(&self, col: usize, row: usize) -> Shade {
        let (c, r) = (col as u32, row as u32);
        match &self.data {
            Data::Grey8(i) => Shade::opaque(i.get_pixel(c, r).0[0]),
            Data::GreyA8(i) => {
                let [grey, alpha] = i.get_pixel(c, r).0;
                Shade { grey, alpha }
            }
            Data::Rgb8(i) => {
                let [r, g, b] = i.get_pixel(c, r).0.map(wide);
                Shade::opaque(grey_of_rgb16(r, g, b))
            }
            Data::Rgba8(i) => {
                let [r, g, b, a] = i.get_pixel(c, r).0;
                Shade {
                    grey: grey_of_rgb16(wide(r), wide(g), wide(b)),
                    alpha: a,
                }
            }
            Data::Grey16(i) => Shade::opaque(narrow(i.get_pixel(c, r).0[0])),
            Data::GreyA16(i) => {
                let [grey, alpha] = i.get_pixel(c, r).0.map(narrow);
                Shade { grey, alpha }
            }
            Data::Rgb16(i) => {
                let [r, g, b] = i.get_pixel(c, r).0;
                Shade::opaque(grey_of_rgb16(r, g, b))
            }
            Data::Rgba16(i) => {
                let [r, g, b, a] = i.get_pixel(c, r).0;
                Shade {
                    grey: grey_of_rgb16(r, g, b),
                    alpha: narrow(a),
                }
            }
        }
    }
}

pub fn read_bytes(path: &Path) -> Result<Vec<u8>, MapError> {
    crate::files::read_bounded(path, crate::files::MAX_IMAGE_BYTES)
        .map_err(|e| map_err(path, format!("cannot read map image: {e}")))
}

/// The pixels of an image file's bytes; `path` names it in errors.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Pixels, MapError> {
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        check_pgm_size(path, bytes)?;
    } else if !bytes.starts_with(b"\x89PNG") {
        return Err(map_err(path, "not a PGM (P5/P2) or PNG image: wrong magic number"));
    }
    let img = image::load_from_memory(bytes).map_err(|e| map_err(path, format!("cannot decode map image: {e}")))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    if width == 0 || height == 0 {
        return Err(map_err(path, "map image is empty"));
    }
    if width * height > MAX_PIXELS {
        return Err(map_err(
            path,
            format!("map image has {width} x {height} pixels; at most {MAX_PIXELS} are allowed"),
        ));
    }
    use image::DynamicImage as D;
    let data = match img {
        D::ImageLuma8(i) => Data::Grey8(i),
        D::ImageLumaA8(i) => Data::GreyA8(i),
        D::ImageRgb8(i) => Data::Rgb8(i),
        D::ImageRgba8(i) => Data::Rgba8(i),
        D::ImageLuma16(i) => Data::Grey16(i),
        D::ImageLumaA16(i) => Data::GreyA16(i),
        D::ImageRgb16(i) => Data::Rgb16(i),
        other => Data::Rgba16(other.to_rgba16()),
    };
    Ok(Pixels { width, height, data })
}

/// The decoder tolerates trailing bytes; ROS maps should not have them, so a size that disagrees with
/// the header is reported rather than silently cropped.
fn check_pgm_size(path: &Path, bytes: &[u8]) -> Result<(), MapError> {
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 && i < bytes.len() {
        match bytes[i] {
            b'#' => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            c if c.is_ascii_whitespace() => i += 1,
            _ => {
                let start = i;
                while i < bytes.len() && !bytes[i].is_ascii_whitespace() && bytes[i] != b'#' {
                    i += 1;
                }
                fields.push(&bytes[start..i]);
            }
        }
    }
    if fields.len() < 4 {
        return Err(map_err(path, "PGM header is truncated"));
    }
    let num = |f: &[u8], what: &str| -> Result<usize, MapError> {
        std::str::from_utf8(f)
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| map_err(path, format!("PGM header: bad {what}")))
    };
    let (w, h, maxval) = (
        num(fields[1], "width")?,
        num(fields[2], "height")?,
        num(fields[3], "maxval")?,
    );
    if fields[0] == b"P5" {
        let data_len = bytes.len().saturating_sub(i + 1);
        let expected = w * h * if maxval > 255 { 2 } else { 1 };
        if data_len < expected {
            return Err(map_err(
                path,
                format!("truncated pixel data: header says {w}x{h} ({expected} bytes), file has {data_len}"),
            ));
        }
        if data_len > expected {
            return Err(map_err(
                path,
                format!("image size disagrees with its header: {w}x{h} needs {expected} bytes, file has {data_len}"),
            ));
        }
    } else {
        let values = bytes[i..]
            .split(|c| c.is_ascii_whitespace())
            .filter(|t| !t.is_empty())
            .count();
        if values != w * h {
            return Err(map_err(
                path,
                format!(
                    "image size disagrees with its header: {w}x{h} needs {} values, file has {values}",
                    w * h
                ),
            ));
        }
    }
    Ok(())
}
