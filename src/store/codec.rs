//! Frame encoding for the store: 8-bit RGB PNG and 16-bit grey depth PNG
//! (`value = round(depth_mm / depth_scale_mm)`, the BOP convention of [`crate::bop::images`]),
//! plus the FNV-1a checksum recorded for every stored blob.

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ImageBuffer, ImageFormat, Luma, RgbImage};

use crate::bop::images::DepthImage;
use crate::geometry::models_info::MM_PER_M;

/// FNV-1a 64-bit offset basis.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64-bit prime.
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a 64-bit hash of `bytes`: a cheap integrity check of stored PNGs (sled checksums its
/// log too; this one also catches a blob swapped under the wrong key).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET, |h, &b| (h ^ u64::from(b)).wrapping_mul(FNV_PRIME))
}

/// Why encoding or decoding a frame failed (wrapped into `StoreError` with scene/frame context).
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The image crate failed.
    #[error("png: {0}")]
    Png(#[from] image::ImageError),
    /// Sizes or pixel type do not match.
    #[error("{0}")]
    Format(String),
    /// A depth value cannot be represented with the depth scale.
    #[error("depth {depth_m} m at pixel {pixel} exceeds the 16-bit range of depth_scale {depth_scale_mm} mm")]
    DepthOutOfRange {
        /// Row-major pixel index.
        pixel: usize,
        /// The value.
        depth_m: f32,
        /// Millimetres per PNG unit.
        depth_scale_mm: f64,
    },
}

fn png_encoder(buf: &mut Vec<u8>) -> PngEncoder<&mut Vec<u8>> {
    PngEncoder::new_with_quality(buf, CompressionType::Default, FilterType::Adaptive)
}

/// Encodes a `width × height × 3` RGB buffer as PNG.
pub fn encode_rgb_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, CodecError> {
    let expect = width as usize * height as usize * 3;
    if rgb.len() != expect {
        return Err(CodecError::Format(format!(
            "{} RGB bytes for {width}x{height} (expected {expect})",
            rgb.len()
        )));
    }
    let img: RgbImage = ImageBuffer::from_raw(width, height, rgb.to_vec())
        .ok_or_else(|| CodecError::Format("RGB buffer size".into()))?;
    let mut out = Vec::new();
    img.write_with_encoder(png_encoder(&mut out))?;
    Ok(out)
}

/// Decodes an RGB PNG written by [`encode_rgb_png`].
pub fn decode_rgb_png(png: &[u8]) -> Result<RgbImage, CodecError> {
    match image::load_from_memory_with_format(png, ImageFormat::Png)? {
        DynamicImage::ImageRgb8(i) => Ok(i),
        other => Err(CodecError::Format(format!(
            "RGB frame must be 8-bit RGB, found {:?}",
            other.color()
        ))),
    }
}

/// Encodes depth in metres as a 16-bit PNG with `depth_scale_mm` millimetres per unit.
/// Non-finite or non-positive values are "missing" (0); a value above the 16-bit range is an
/// error rather than a silent clamp.
pub fn encode_depth_png(
    width: u32,
    height: u32,
    depth_m: &[f32],
    depth_scale_mm: f64,
) -> Result<Vec<u8>, CodecError> {
    let expect = width as usize * height as usize;
    if depth_m.len() != expect {
        return Err(CodecError::Format(format!(
            "{} depth values for {width}x{height} (expected {expect})",
            depth_m.len()
        )));
    }
    let units_per_m = MM_PER_M / depth_scale_mm;
    let mut data = Vec::with_capacity(expect);
    for (pixel, &d) in depth_m.iter().enumerate() {
        let v = (f64::from(d) * units_per_m).round();
        if !v.is_finite() || v <= 0.0 {
            data.push(0u16);
        } else if v > f64::from(u16::MAX) {
            return Err(CodecError::DepthOutOfRange { pixel, depth_m: d, depth_scale_mm });
        } else {
            data.push(v as u16);
        }
    }
    let img: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(width, height, data)
        .ok_or_else(|| CodecError::Format("depth buffer size".into()))?;
    let mut out = Vec::new();
    img.write_with_encoder(png_encoder(&mut out))?;
    Ok(out)
}

/// Decodes a 16-bit depth PNG into metres.
pub fn decode_depth_png(png: &[u8], depth_scale_mm: f64) -> Result<DepthImage, CodecError> {
    let img = match image::load_from_memory_with_format(png, ImageFormat::Png)? {
        DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(CodecError::Format(format!(
                "depth frame must be 16-bit grey, found {:?}",
                other.color()
            )))
        }
    };
    let m_per_unit = (depth_scale_mm / MM_PER_M) as f32;
    Ok(DepthImage {
        width: img.width(),
        height: img.height(),
        depth_m: img.as_raw().iter().map(|&v| f32::from(v) * m_per_unit).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_roundtrip_exact() {
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        let png = encode_rgb_png(4, 3, &rgb).unwrap();
        let back = decode_rgb_png(&png).unwrap();
        assert_eq!((back.width(), back.height()), (4, 3));
        assert_eq!(back.as_raw(), &rgb);
    }

    #[test]
    fn depth_roundtrip_within_half_quantum_and_missing_is_zero() {
        let d = vec![0.0, 0.5, 0.65437, f32::NAN, -1.0, 6.0];
        let png = encode_depth_png(3, 2, &d, 0.1).unwrap();
        let back = decode_depth_png(&png, 0.1).unwrap();
        for (a, b) in [0.0, 0.5, 0.65437, 0.0, 0.0, 6.0].iter().zip(&back.depth_m) {
            assert!((a - b).abs() <= 0.5e-4 + 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn depth_beyond_range_is_an_error_naming_the_pixel() {
        let err = encode_depth_png(2, 1, &[1.0, 7.0], 0.1).unwrap_err();
        assert!(matches!(err, CodecError::DepthOutOfRange { pixel: 1, .. }), "{err}");
    }

    #[test]
    fn size_mismatch_and_wrong_pixel_type_are_errors() {
        assert!(encode_rgb_png(2, 2, &[0; 5]).is_err());
        assert!(encode_depth_png(2, 2, &[0.0; 3], 1.0).is_err());
        let rgb = encode_rgb_png(1, 1, &[1, 2, 3]).unwrap();
        assert!(decode_depth_png(&rgb, 1.0).is_err());
        assert!(decode_rgb_png(b"not a png").is_err());
    }

    #[test]
    fn fnv_known_value() {
        // FNV-1a 64 of "a" (reference value from the FNV spec test vectors).
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
