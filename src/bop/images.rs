//! BOP images: uint16 depth PNGs (`depth_mm = value · depth_scale`) and 8-bit mask PNGs.
//! Depth in code is `f32` metres with `0.0` = no measurement.

use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma};

use crate::geometry::models_info::MM_PER_M;

/// Errors of BOP image files.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    /// Decoding or encoding failed.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The image crate's error.
        source: image::ImageError,
    },
    /// The file decoded to an unexpected type or size.
    #[error("{path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// A depth image in metres, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Depth, metres, `0.0` = missing.
    pub depth_m: Vec<f32>,
}

/// BOP's depth quantization: `round(depth_mm / depth_scale)`, saturating at 65535; missing
/// (≤ 0 or non-finite) depth is 0.
pub fn depth_units_from_m(depth_m: f32, depth_scale_mm: f64) -> u16 {
    let v = (f64::from(depth_m) * MM_PER_M / depth_scale_mm).round();
    if v.is_finite() && v > 0.0 {
        v.min(f64::from(u16::MAX)) as u16
    } else {
        0
    }
}

/// Writes a uint16 depth PNG: `value = round(depth_mm / depth_scale)`, saturating at 65535.
///
/// # Errors
/// A size mismatch or an encoding/I/O failure.
pub fn write_depth_png(
    path: &Path,
    depth: &DepthImage,
    depth_scale: f64,
) -> Result<(), ImageFileError> {
    let expect = depth.width as usize * depth.height as usize;
    if depth.depth_m.len() != expect || depth_scale.is_nan() || depth_scale <= 0.0 {
        return Err(ImageFileError::Format {
            path: path.to_path_buf(),
            problem: format!(
                "{} depth values for {}x{} (depth_scale {depth_scale})",
                depth.depth_m.len(),
                depth.width,
                depth.height
            ),
        });
    }
    let data: Vec<u16> =
        depth.depth_m.iter().map(|&d| depth_units_from_m(d, depth_scale)).collect();
    let img: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(depth.width, depth.height, data).ok_or_else(|| {
            ImageFileError::Format { path: path.to_path_buf(), problem: "buffer size".into() }
        })?;
    img.save(path).map_err(|source| ImageFileError::Image { path: path.to_path_buf(), source })
}

/// Reads a uint16 depth PNG into metres.
///
/// # Errors
/// Decoding failure, or an image that is not single-channel 16-bit.
pub fn read_depth_png(path: &Path, depth_scale: f64) -> Result<DepthImage, ImageFileError> {
    let img = image::open(path)
        .map_err(|source| ImageFileError::Image { path: path.to_path_buf(), source })?;
    let img = match img {
        image::DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(ImageFileError::Format {
                path: path.to_path_buf(),
                problem: format!(
                    "depth must be a 16-bit single-channel PNG, found {:?}",
                    other.color()
                ),
            })
        }
    };
    let scale = (depth_scale / MM_PER_M) as f32;
    Ok(DepthImage {
        width: img.width(),
        height: img.height(),
        depth_m: img.as_raw().iter().map(|&v| f32::from(v) * scale).collect(),
    })
}

/// Writes a binary mask PNG (255 = inside).
///
/// # Errors
/// Size mismatch, encoding or I/O.
pub fn write_mask_png(
    path: &Path,
    width: u32,
    height: u32,
    mask: &[bool],
) -> Result<(), ImageFileError> {
    let data: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    let img: ImageBuffer<Luma<u8>, Vec<u8>> = ImageBuffer::from_raw(width, height, data)
        .ok_or_else(|| ImageFileError::Format {
            path: path.to_path_buf(),
            problem: format!("{} mask values for {width}x{height}", mask.len()),
        })?;
    img.save(path).map_err(|source| ImageFileError::Image { path: path.to_path_buf(), source })
}

/// Reads a mask PNG (any 8-bit gray; nonzero = inside). Returns `(width, height, mask)`.
///
/// # Errors
/// Decoding failure.
pub fn read_mask_png(path: &Path) -> Result<(u32, u32, Vec<bool>), ImageFileError> {
    let img = image::open(path)
        .map_err(|source| ImageFileError::Image { path: path.to_path_buf(), source })?;
    let g = img.to_luma8();
    Ok((g.width(), g.height(), g.as_raw().iter().map(|&v| v > 0).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_png_roundtrip_within_quantization() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let depth =
            DepthImage { width: 3, height: 2, depth_m: vec![0.0, 0.5, 0.6543, 1.0, 0.7, 2.0] };
        write_depth_png(&p, &depth, 0.1).unwrap();
        let back = read_depth_png(&p, 0.1).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        for (a, b) in depth.depth_m.iter().zip(&back.depth_m) {
            assert!((a - b).abs() <= 0.5e-4 + 1e-7, "{a} vs {b}");
        }
        assert_eq!(back.depth_m[0], 0.0);
    }

    #[test]
    fn wrong_kind_of_png_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        write_mask_png(&p, 2, 2, &[true, false, false, true]).unwrap();
        let e = read_depth_png(&p, 1.0).unwrap_err().to_string();
        assert!(e.contains("16-bit"), "{e}");
        assert_eq!(read_mask_png(&p).unwrap().2, vec![true, false, false, true]);
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").unwrap();
        assert!(read_mask_png(&bad).is_err());
    }
}
