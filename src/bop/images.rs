//! BOP image files: uint16 depth PNGs (`depth_mm = value · depth_scale`), 8-bit RGB and mask
//! PNGs, read and written through the one codec of [`super::png`] (and its overflow policy:
//! a depth beyond the 16-bit range is an error). Depth in code is `f32` metres with `0.0` = no
//! measurement.

use std::path::{Path, PathBuf};

pub use super::png::DepthImage;
use super::png::{self, PngError, FAST_PNG_COMPRESSION};

/// Errors of BOP image files; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Encoding or decoding failed (bad size or pixel type, depth out of range, not a PNG).
    #[error("{path}: {source}")]
    Codec {
        /// The file.
        path: PathBuf,
        /// The codec's error.
        #[source]
        source: PngError,
    },
}

fn codec_err(path: &Path) -> impl FnOnce(PngError) -> ImageFileError + '_ {
    move |source| ImageFileError::Codec { path: path.to_path_buf(), source }
}

fn write(path: &Path, bytes: Result<Vec<u8>, PngError>) -> Result<(), ImageFileError> {
    let bytes = bytes.map_err(codec_err(path))?;
    std::fs::write(path, bytes)
        .map_err(|source| ImageFileError::Io { path: path.to_path_buf(), source })
}

fn read(path: &Path) -> Result<Vec<u8>, ImageFileError> {
    std::fs::read(path).map_err(|source| ImageFileError::Io { path: path.to_path_buf(), source })
}

/// Writes a uint16 depth PNG: `value = round(depth_mm / depth_scale)`, `0` = missing.
///
/// # Errors
/// A size mismatch, a bad scale, a depth beyond the 16-bit range (naming the pixel, the
/// largest representable depth and the scale), or an encoding/I/O failure.
pub fn write_depth_png(
    path: &Path,
    depth: &DepthImage,
    depth_scale: f64,
) -> Result<(), ImageFileError> {
    let png = png::encode_depth_png(
        depth.width,
        depth.height,
        &depth.depth_m,
        depth_scale,
        FAST_PNG_COMPRESSION,
    );
    write(path, png)
}

/// Reads a uint16 depth PNG into metres.
///
/// # Errors
/// I/O, decoding failure, or an image that is not single-channel 16-bit.
pub fn read_depth_png(path: &Path, depth_scale: f64) -> Result<DepthImage, ImageFileError> {
    png::decode_depth_png(&read(path)?, depth_scale).map_err(codec_err(path))
}

/// Writes an 8-bit RGB PNG from a `width × height × 3` buffer.
///
/// # Errors
/// Size mismatch, encoding or I/O.
pub fn write_rgb_png(
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<(), ImageFileError> {
    write(path, png::encode_rgb_png(width, height, rgb, FAST_PNG_COMPRESSION))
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
    write(path, png::encode_mask_png(width, height, mask, FAST_PNG_COMPRESSION))
}

/// Reads a mask PNG (any 8-bit gray; nonzero = inside). Returns `(width, height, mask)`.
///
/// # Errors
/// I/O or decoding failure.
pub fn read_mask_png(path: &Path) -> Result<(u32, u32, Vec<bool>), ImageFileError> {
    png::decode_mask_png(&read(path)?).map_err(codec_err(path))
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
    fn depth_beyond_range_is_refused_naming_the_file_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("far.png");
        let depth = DepthImage { width: 2, height: 1, depth_m: vec![0.5, 7.0] };
        let e = write_depth_png(&p, &depth, 0.1).unwrap_err();
        assert!(
            matches!(
                &e,
                ImageFileError::Codec { source: PngError::DepthOutOfRange { pixel: 1, .. }, .. }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("far.png") && e.to_string().contains("6.5535 m"), "{e}");
        assert!(!p.exists());
    }

    #[test]
    fn wrong_kind_of_png_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        write_mask_png(&p, 2, 2, &[true, false, false, true]).unwrap();
        let e = read_depth_png(&p, 1.0).unwrap_err().to_string();
        assert!(e.contains("16-bit") && e.contains("m.png"), "{e}");
        assert_eq!(read_mask_png(&p).unwrap().2, vec![true, false, false, true]);
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").unwrap();
        assert!(read_mask_png(&bad).is_err());
        let missing = dir.path().join("missing.png");
        assert!(matches!(read_depth_png(&missing, 1.0), Err(ImageFileError::Io { .. })));
    }

    #[test]
    fn rgb_png_file_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rgb.png");
        let rgb: Vec<u8> = (0..2 * 2 * 3).map(|i| (i * 20) as u8).collect();
        write_rgb_png(&p, 2, 2, &rgb).unwrap();
        let back = png::decode_rgb_png(&std::fs::read(&p).unwrap()).unwrap();
        assert_eq!(back.as_raw(), &rgb);
        assert!(write_rgb_png(&p, 3, 2, &rgb).is_err());
    }
}
