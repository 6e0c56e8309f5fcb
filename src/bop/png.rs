//! The PNG codec of glint's images, in memory: 8-bit RGB, 8-bit masks and BOP uint16 depth
//! (`depth_mm = value · depth_scale`, reference/algorithms.md §7). The BOP files
//! ([`super::images`]), the store's frame blobs and the HTTP API's images all encode here, so
//! there is one depth quantization and one overflow policy.
//!
//! Depth in code is `f32` metres with `0.0` = no measurement. Encoding writes
//! `value = round(depth_mm / depth_scale_mm)`; a missing depth (≤ 0 or non-finite) is `0`.
//!
//! **Overflow policy: a depth beyond the 16-bit range is an error**
//! ([`PngError::DepthOutOfRange`], naming the pixel, the depth, the largest representable
//! depth and the scale), on every path. Saturating would store a real-looking but wrong depth
//! (65535 units reads back as a valid, too-near surface); writing "missing" would silently drop
//! data and hide a depth scale that is too fine for the scene. On the appliance the range is
//! `65535 × depth_scale_mm`: 6.55 m at the store's and the simulator's 0.1 mm, 65.5 m at the
//! export's 1 mm, beyond any working distance of a bin-picking D415 (and beyond its 16-bit
//! native 1 mm depth for the latter). A store that sees the error refuses the scene
//! (`StoreError::Codec`, naming scene and frame) rather than keep a wrong depth; a deployment
//! that looks farther raises its `depth_scale_mm`.

use image::codecs::png::{FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageFormat, RgbImage};

pub use image::codecs::png::CompressionType as PngCompression;

use crate::geometry::models_info::MM_PER_M;

/// Compression of files and of images served live: fast (also the `image` crate's default, so
/// BOP files keep the bytes `ImageBuffer::save` wrote).
pub const FAST_PNG_COMPRESSION: PngCompression = PngCompression::Fast;

/// Errors of the PNG codec.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The PNG encoder or decoder failed.
    #[error("png: {0}")]
    Png(#[from] image::ImageError),
    /// A buffer does not match the image size.
    #[error("{what}: {len} values for {width}x{height} (expected {expected})")]
    Size {
        /// Which buffer (`rgb`, `depth`, `mask`).
        what: &'static str,
        /// Its length.
        len: usize,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
        /// The length the size asks for.
        expected: usize,
    },
    /// A decoded PNG has the wrong pixel type.
    #[error("{what} PNG must be {expected}, found {found:?}")]
    PixelType {
        /// Which image.
        what: &'static str,
        /// The pixel type needed.
        expected: &'static str,
        /// The pixel type found.
        found: image::ColorType,
    },
    /// The depth scale is not a positive finite number.
    #[error("depth_scale {depth_scale_mm} mm must be positive and finite")]
    DepthScale {
        /// Millimetres per PNG unit.
        depth_scale_mm: f64,
    },
    /// A depth value beyond the 16-bit range at the depth scale (see the module docs).
    #[error(
        "depth {depth_m} m at pixel {pixel} exceeds the 16-bit range of depth_scale \
         {depth_scale_mm} mm (at most {max_depth_m} m)"
    )]
    DepthOutOfRange {
        /// Row-major pixel index.
        pixel: usize,
        /// The value, metres.
        depth_m: f32,
        /// The largest depth the scale represents, metres.
        max_depth_m: f64,
        /// Millimetres per PNG unit.
        depth_scale_mm: f64,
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

fn check_size(
    what: &'static str,
    len: usize,
    width: u32,
    height: u32,
    channels: usize,
) -> Result<(), PngError> {
    let expected = width as usize * height as usize * channels;
    if len != expected {
        return Err(PngError::Size { what, len, width, height, expected });
    }
    Ok(())
}

fn check_scale(depth_scale_mm: f64) -> Result<(), PngError> {
    if depth_scale_mm.is_finite() && depth_scale_mm > 0.0 {
        Ok(())
    } else {
        Err(PngError::DepthScale { depth_scale_mm })
    }
}

fn encode(
    data: &[u8],
    width: u32,
    height: u32,
    color: ExtendedColorType,
    compression: PngCompression,
) -> Result<Vec<u8>, PngError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, compression, FilterType::Adaptive)
        .write_image(data, width, height, color)?;
    Ok(out)
}

fn decode(png: &[u8]) -> Result<DynamicImage, PngError> {
    Ok(image::load_from_memory_with_format(png, ImageFormat::Png)?)
}

/// The 16-bit PNG value of a depth (see the module docs for the policy).
///
/// # Errors
/// [`PngError::DepthOutOfRange`] (with `pixel` as given) beyond the 16-bit range.
fn depth_units(pixel: usize, depth_m: f32, depth_scale_mm: f64) -> Result<u16, PngError> {
    let v = (f64::from(depth_m) * MM_PER_M / depth_scale_mm).round();
    if !v.is_finite() || v <= 0.0 {
        Ok(0)
    } else if v > f64::from(u16::MAX) {
        Err(PngError::DepthOutOfRange {
            pixel,
            depth_m,
            max_depth_m: max_depth_m(depth_scale_mm),
            depth_scale_mm,
        })
    } else {
        Ok(v as u16)
    }
}

/// The largest depth a uint16 PNG holds at `depth_scale_mm` millimetres per unit, metres.
pub fn max_depth_m(depth_scale_mm: f64) -> f64 {
    f64::from(u16::MAX) * depth_scale_mm / MM_PER_M
}

/// Encodes a `width × height × 3` RGB buffer as PNG.
///
/// # Errors
/// A size mismatch or an encoder failure.
pub fn encode_rgb_png(
    width: u32,
    height: u32,
    rgb: &[u8],
    compression: PngCompression,
) -> Result<Vec<u8>, PngError> {
    check_size("rgb", rgb.len(), width, height, 3)?;
    encode(rgb, width, height, ExtendedColorType::Rgb8, compression)
}

/// Decodes an 8-bit RGB PNG.
///
/// # Errors
/// Not a PNG, or not 8-bit RGB.
pub fn decode_rgb_png(png: &[u8]) -> Result<RgbImage, PngError> {
    match decode(png)? {
        DynamicImage::ImageRgb8(i) => Ok(i),
        other => {
            Err(PngError::PixelType { what: "rgb", expected: "8-bit RGB", found: other.color() })
        }
    }
}

/// Encodes depth in metres as a BOP uint16 PNG with `depth_scale_mm` millimetres per unit.
///
/// # Errors
/// A size mismatch, a bad scale, a depth beyond the 16-bit range (the overflow policy of the
/// module docs), or an encoder failure.
pub fn encode_depth_png(
    width: u32,
    height: u32,
    depth_m: &[f32],
    depth_scale_mm: f64,
    compression: PngCompression,
) -> Result<Vec<u8>, PngError> {
    check_size("depth", depth_m.len(), width, height, 1)?;
    check_scale(depth_scale_mm)?;
    let mut bytes = Vec::with_capacity(depth_m.len() * 2);
    for (pixel, &d) in depth_m.iter().enumerate() {
        // The image crate takes 16-bit samples in native byte order (it writes PNG's
        // big-endian itself).
        bytes.extend_from_slice(&depth_units(pixel, d, depth_scale_mm)?.to_ne_bytes());
    }
    encode(&bytes, width, height, ExtendedColorType::L16, compression)
}

/// Decodes a BOP uint16 depth PNG into metres.
///
/// # Errors
/// Not a PNG, not 16-bit single-channel, or a bad scale.
pub fn decode_depth_png(png: &[u8], depth_scale_mm: f64) -> Result<DepthImage, PngError> {
    check_scale(depth_scale_mm)?;
    let img = match decode(png)? {
        DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(PngError::PixelType {
                what: "depth",
                expected: "16-bit single-channel",
                found: other.color(),
            })
        }
    };
    let m_per_unit = (depth_scale_mm / MM_PER_M) as f32;
    Ok(DepthImage {
        width: img.width(),
        height: img.height(),
        depth_m: img.as_raw().iter().map(|&v| f32::from(v) * m_per_unit).collect(),
    })
}

/// Encodes a binary mask as an 8-bit grey PNG (255 = inside).
///
/// # Errors
/// A size mismatch or an encoder failure.
pub fn encode_mask_png(
    width: u32,
    height: u32,
    mask: &[bool],
    compression: PngCompression,
) -> Result<Vec<u8>, PngError> {
    check_size("mask", mask.len(), width, height, 1)?;
    let data: Vec<u8> = mask.iter().map(|&m| if m { u8::MAX } else { 0 }).collect();
    encode(&data, width, height, ExtendedColorType::L8, compression)
}

/// Decodes a mask PNG (any pixel type, converted to 8-bit grey; nonzero = inside). Returns
/// `(width, height, mask)`.
///
/// # Errors
/// Not a PNG.
pub fn decode_mask_png(png: &[u8]) -> Result<(u32, u32, Vec<bool>), PngError> {
    let g = decode(png)?.to_luma8();
    Ok((g.width(), g.height(), g.as_raw().iter().map(|&v| v > 0).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const FAST: PngCompression = FAST_PNG_COMPRESSION;

    #[test]
    fn rgb_roundtrip_exact_at_every_compression() {
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        for c in [PngCompression::Fast, PngCompression::Default] {
            let back = decode_rgb_png(&encode_rgb_png(4, 3, &rgb, c).unwrap()).unwrap();
            assert_eq!((back.width(), back.height()), (4, 3));
            assert_eq!(back.as_raw(), &rgb);
        }
    }

    #[test]
    fn depth_roundtrip_within_half_quantum_and_missing_is_zero() {
        let d = vec![0.0, 0.5, 0.65437, f32::NAN, -1.0, 6.0, f32::INFINITY, 1e-6];
        let png = encode_depth_png(4, 2, &d, 0.1, FAST).unwrap();
        let back = decode_depth_png(&png, 0.1).unwrap();
        assert_eq!((back.width, back.height), (4, 2));
        let expect = [0.0, 0.5, 0.65437, 0.0, 0.0, 6.0, 0.0, 0.0];
        for (a, b) in expect.iter().zip(&back.depth_m) {
            assert!((a - b).abs() <= 0.5e-4 + 1e-6, "{a} vs {b}");
        }
        // Raw values: round(mm / scale).
        let img = image::load_from_memory(&png).unwrap().into_luma16();
        assert_eq!(img.get_pixel(1, 0).0[0], 5000);
        assert_eq!(img.get_pixel(2, 0).0[0], 6544);
    }

    #[test]
    fn depth_beyond_range_is_an_error_naming_pixel_max_depth_and_scale() {
        // 6.5535 m is the last representable depth at 0.1 mm; 6.5536 m is not.
        assert!(encode_depth_png(1, 1, &[6.5535], 0.1, FAST).is_ok());
        let err = encode_depth_png(2, 1, &[1.0, 6.5536], 0.1, FAST).unwrap_err();
        match &err {
            PngError::DepthOutOfRange { pixel, max_depth_m, depth_scale_mm, .. } => {
                assert_eq!(*pixel, 1);
                assert!((max_depth_m - 6.5535).abs() < 1e-12);
                assert_eq!(*depth_scale_mm, 0.1);
            }
            other => panic!("{other}"),
        }
        let text = err.to_string();
        assert!(text.contains("6.5535 m") && text.contains("0.1 mm"), "{text}");
        assert!((max_depth_m(1.0) - 65.535).abs() < 1e-12);
    }

    #[test]
    fn size_scale_and_pixel_type_errors() {
        assert!(matches!(
            encode_rgb_png(2, 2, &[0; 5], FAST),
            Err(PngError::Size { what: "rgb", expected: 12, .. })
        ));
        assert!(matches!(
            encode_depth_png(2, 2, &[0.0; 3], 1.0, FAST),
            Err(PngError::Size { what: "depth", .. })
        ));
        assert!(matches!(encode_mask_png(2, 2, &[true; 3], FAST), Err(PngError::Size { .. })));
        for scale in [0.0, -1.0, f64::NAN] {
            assert!(matches!(
                encode_depth_png(1, 1, &[0.5], scale, FAST),
                Err(PngError::DepthScale { .. })
            ));
        }
        let rgb = encode_rgb_png(1, 1, &[1, 2, 3], FAST).unwrap();
        let e = decode_depth_png(&rgb, 1.0).unwrap_err().to_string();
        assert!(e.contains("16-bit"), "{e}");
        let depth = encode_depth_png(1, 1, &[0.5], 1.0, FAST).unwrap();
        assert!(matches!(decode_rgb_png(&depth), Err(PngError::PixelType { what: "rgb", .. })));
        assert!(matches!(decode_rgb_png(b"not a png"), Err(PngError::Png(_))));
    }

    #[test]
    fn mask_roundtrip() {
        let m = [true, false, false, true, true, false];
        let png = encode_mask_png(3, 2, &m, FAST).unwrap();
        assert_eq!(decode_mask_png(&png).unwrap(), (3, 2, m.to_vec()));
        let gray = image::load_from_memory(&png).unwrap().into_luma8();
        assert_eq!(gray.get_pixel(0, 0).0[0], 255);
    }
}
