//! D4xx stream formats (reference/realsense.md §2): fourcc codes, frame-size validation,
//! Z16 → metres and YUYV / UYVY → RGB.
//!
//! Colour conversion is ITU-R BT.601 **limited range** (Y in 16..235, Cb/Cr in 16..240), in
//! the 8-bit fixed-point form librealsense's `unpack_yuy2` uses (and V4L2 documents for
//! `V4L2_COLORSPACE_SMPTE170M`):
//! `R = (298·(Y−16) + 409·(Cr−128) + 128) >> 8`,
//! `G = (298·(Y−16) − 100·(Cb−128) − 208·(Cr−128) + 128) >> 8`,
//! `B = (298·(Y−16) + 516·(Cb−128) + 128) >> 8`, each clamped to 0..255.

/// A V4L2 fourcc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// 16-bit depth, little-endian, in depth units.
    pub const Z16: Self = Self(*b"Z16 ");
    /// YUV 4:2:2, Y0 U Y1 V.
    pub const YUYV: Self = Self(*b"YUYV");
    /// Same layout as YUYV (Windows name).
    pub const YUY2: Self = Self(*b"YUY2");
    /// YUV 4:2:2, U Y0 V Y1.
    pub const UYVY: Self = Self(*b"UYVY");
    /// 8-bit grey (left IR).
    pub const GREY: Self = Self(*b"GREY");
    /// Interleaved 8-bit left/right IR.
    pub const Y8I: Self = Self(*b"Y8I ");
    /// 16-bit grey (calibration).
    pub const Y16: Self = Self(*b"Y16 ");

    /// Bytes per pixel of the uncompressed formats glint knows.
    pub fn bytes_per_pixel(&self) -> Option<usize> {
        match *self {
            Self::GREY => Some(1),
            Self::Z16 | Self::YUYV | Self::YUY2 | Self::UYVY | Self::Y8I | Self::Y16 => Some(2),
            _ => None,
        }
    }

    /// The fourcc as V4L2's little-endian u32.
    pub fn to_u32(self) -> u32 {
        u32::from_le_bytes(self.0)
    }
}

impl std::fmt::Display for FourCc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for &b in &self.0 {
            let c = if b.is_ascii_graphic() || b == b' ' { b as char } else { '?' };
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

/// Errors decoding a frame.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FormatError {
    /// The buffer is not exactly `width × height × bytes_per_pixel` bytes.
    #[error("{format} {width}x{height} frame: expected {expected} bytes, got {got}")]
    SizeMismatch {
        /// Fourcc.
        format: String,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// `width × height × bpp`.
        expected: usize,
        /// Buffer length.
        got: usize,
    },
    /// The format has no known fixed pixel size or conversion.
    #[error("unsupported pixel format {0}")]
    Unsupported(String),
    /// 4:2:2 formats need an even width.
    #[error("{format} needs an even width, got {width}")]
    OddWidth {
        /// Fourcc.
        format: String,
        /// Width.
        width: u32,
    },
    /// `width × height × bpp` overflows `usize`.
    #[error("{format} {width}x{height}: size overflows")]
    Overflow {
        /// Fourcc.
        format: String,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// Expected byte length of a `width × height` frame in `format`.
///
/// # Errors
/// Unsupported format or overflow.
pub fn expected_len(format: FourCc, width: u32, height: u32) -> Result<usize, FormatError> {
    let bpp =
        format.bytes_per_pixel().ok_or_else(|| FormatError::Unsupported(format.to_string()))?;
    (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(bpp))
        .ok_or(FormatError::Overflow { format: format.to_string(), width, height })
}

/// Checks a buffer's length for a `width × height` frame.
///
/// # Errors
/// [`FormatError::SizeMismatch`] naming expected and received bytes.
pub fn validate_len(
    format: FourCc,
    width: u32,
    height: u32,
    data: &[u8],
) -> Result<(), FormatError> {
    let expected = expected_len(format, width, height)?;
    if data.len() != expected {
        return Err(FormatError::SizeMismatch {
            format: format.to_string(),
            width,
            height,
            expected,
            got: data.len(),
        });
    }
    Ok(())
}

/// Decodes Z16 into metres: `depth_m = raw · depth_scale_m`; raw 0 stays 0 (missing).
/// `out` is cleared and refilled (reusable buffer).
///
/// # Errors
/// Wrong buffer length.
pub fn depth_m_from_z16(
    data: &[u8],
    width: u32,
    height: u32,
    depth_scale_m: f32,
    out: &mut Vec<f32>,
) -> Result<(), FormatError> {
    validate_len(FourCc::Z16, width, height, data)?;
    out.clear();
    out.extend(
        data.chunks_exact(2).map(|c| f32::from(u16::from_le_bytes([c[0], c[1]])) * depth_scale_m),
    );
    Ok(())
}

/// BT.601 limited-range fixed-point luma scale (`1.164 · 256`).
const Y_GAIN: i32 = 298;
/// Cr → R (`1.596 · 256`).
const CR_TO_R: i32 = 409;
/// Cb → G (`0.391 · 256`).
const CB_TO_G: i32 = 100;
/// Cr → G (`0.813 · 256`).
const CR_TO_G: i32 = 208;
/// Cb → B (`2.018 · 256`).
const CB_TO_B: i32 = 516;
/// Limited-range black level of Y.
const Y_OFFSET: i32 = 16;
/// Chroma zero.
const C_OFFSET: i32 = 128;
/// Rounding term of the `>> 8`.
const ROUND: i32 = 128;

#[inline]
fn clamp_u8(x: i32) -> u8 {
    x.clamp(0, 255) as u8
}

/// One BT.601 limited-range YCbCr → RGB conversion.
#[inline]
pub fn rgb_from_ycbcr(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let c = Y_GAIN * (i32::from(y) - Y_OFFSET);
    let d = i32::from(cb) - C_OFFSET;
    let e = i32::from(cr) - C_OFFSET;
    [
        clamp_u8((c + CR_TO_R * e + ROUND) >> 8),
        clamp_u8((c - CB_TO_G * d - CR_TO_G * e + ROUND) >> 8),
        clamp_u8((c + CB_TO_B * d + ROUND) >> 8),
    ]
}

fn rgb_from_422(
    format: FourCc,
    data: &[u8],
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
    order: [usize; 4],
) -> Result<(), FormatError> {
    if !width.is_multiple_of(2) {
        return Err(FormatError::OddWidth { format: format.to_string(), width });
    }
    validate_len(format, width, height, data)?;
    let [iy0, iu, iy1, iv] = order;
    out.clear();
    out.reserve(data.len() / 2 * 3);
    for m in data.chunks_exact(4) {
        out.extend_from_slice(&rgb_from_ycbcr(m[iy0], m[iu], m[iv]));
        out.extend_from_slice(&rgb_from_ycbcr(m[iy1], m[iu], m[iv]));
    }
    Ok(())
}

/// YUYV / YUY2 (`Y0 U Y1 V` macropixels) → packed RGB. `out` is refilled.
///
/// # Errors
/// Odd width or wrong buffer length.
pub fn rgb_from_yuyv(
    data: &[u8],
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
) -> Result<(), FormatError> {
    rgb_from_422(FourCc::YUYV, data, width, height, out, [0, 1, 2, 3])
}

/// UYVY (`U Y0 V Y1` macropixels) → packed RGB. `out` is refilled.
///
/// # Errors
/// Odd width or wrong buffer length.
pub fn rgb_from_uyvy(
    data: &[u8],
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
) -> Result<(), FormatError> {
    rgb_from_422(FourCc::UYVY, data, width, height, out, [1, 0, 3, 2])
}

/// Decodes any supported colour format to packed RGB.
///
/// # Errors
/// Unsupported format, odd width, wrong buffer length.
pub fn rgb_from_color(
    format: FourCc,
    data: &[u8],
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
) -> Result<(), FormatError> {
    match format {
        FourCc::YUYV | FourCc::YUY2 => rgb_from_yuyv(data, width, height, out),
        FourCc::UYVY => rgb_from_uyvy(data, width, height, out),
        other => Err(FormatError::Unsupported(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z16_scales_and_keeps_missing() {
        let data = [0u8, 0, 0xE8, 0x03, 0xFF, 0xFF, 1, 0];
        let mut out = Vec::new();
        depth_m_from_z16(&data, 2, 2, 0.001, &mut out).unwrap();
        assert_eq!(out[0], 0.0);
        assert!((out[1] - 1.0).abs() < 1e-6);
        assert!((out[2] - 65.535).abs() < 1e-4);
        assert!((out[3] - 0.001).abs() < 1e-9);
    }

    #[test]
    fn truncated_frame_names_sizes() {
        let mut out = Vec::new();
        let err = depth_m_from_z16(&[0u8; 7], 2, 2, 0.001, &mut out).unwrap_err();
        assert_eq!(
            err,
            FormatError::SizeMismatch {
                format: "Z16 ".into(),
                width: 2,
                height: 2,
                expected: 8,
                got: 7
            }
        );
        assert!(err.to_string().contains("expected 8 bytes, got 7"));
        let mut rgb = Vec::new();
        assert!(matches!(
            rgb_from_yuyv(&[0u8; 6], 3, 1, &mut rgb),
            Err(FormatError::OddWidth { .. })
        ));
        assert!(matches!(
            expected_len(FourCc::Z16, u32::MAX, u32::MAX),
            Err(FormatError::Overflow { .. })
        ));
        assert!(matches!(expected_len(FourCc(*b"MJPG"), 1, 1), Err(FormatError::Unsupported(_))));
    }

    #[test]
    fn bt601_limited_range_reference_colours() {
        // Black, white, and the BT.601 75 % colour bars' pure red (Y 81, Cb 90, Cr 240).
        assert_eq!(rgb_from_ycbcr(16, 128, 128), [0, 0, 0]);
        assert_eq!(rgb_from_ycbcr(235, 128, 128), [255, 255, 255]);
        assert_eq!(rgb_from_ycbcr(81, 90, 240), [255, 0, 0]);
        // Fixed-point rounding leaves B = 1 for pure green, as in librealsense.
        assert_eq!(rgb_from_ycbcr(145, 54, 34), [0, 255, 1]);
        assert_eq!(rgb_from_ycbcr(41, 240, 110), [0, 0, 255]);
    }

    #[test]
    fn yuyv_and_uyvy_agree() {
        let yuyv = [81u8, 90, 235, 240, 16, 128, 145, 128];
        let uyvy = [90u8, 81, 240, 235, 128, 16, 128, 145];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        rgb_from_yuyv(&yuyv, 4, 1, &mut a).unwrap();
        rgb_from_uyvy(&uyvy, 4, 1, &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 12);
        assert_eq!(&a[..3], &[255, 0, 0]);
        assert!(matches!(
            rgb_from_color(FourCc::GREY, &[0; 4], 4, 1, &mut a),
            Err(FormatError::Unsupported(_))
        ));
    }
}
