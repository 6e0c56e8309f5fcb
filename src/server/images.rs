//! PNG encodings the API serves: colour, colour-mapped depth (turbo, for eyes), uint16
//! BOP depth (for files), each optionally downscaled for thumbnails. Encoding is the one codec
//! of [`crate::bop::png`] (fast compression), with its depth overflow policy.

use crate::bop::png::{self, PngError, FAST_PNG_COMPRESSION};
use crate::camera::Frame;
use crate::render::viz::turbo;

/// Errors of image encoding.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The frame's buffers do not match its intrinsics.
    #[error("{what}: {len} values for {width}x{height}")]
    Size {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// Expected width.
        width: u32,
        /// Expected height.
        height: u32,
    },
    /// The PNG codec failed (encoder error, depth beyond the 16-bit range).
    #[error("PNG encoding failed: {0}")]
    Encode(#[from] PngError),
}

/// Quantile range used to stretch depth over the colour map (robust to speckle).
pub const DEPTH_VIEW_LOW_QUANTILE: f64 = 0.02;
/// Upper quantile of the depth colour map's range.
pub const DEPTH_VIEW_HIGH_QUANTILE: f64 = 0.98;

/// Colour of pixels without depth in the colour-mapped view.
pub const NO_DEPTH_RGB: [u8; 3] = [0, 0, 0];

/// Integer downscale factor so that the width is at most `max_width` (≥ 1).
fn factor(width: u32, max_width: Option<u32>) -> u32 {
    match max_width {
        Some(m) if m > 0 && width > m => width.div_ceil(m),
        _ => 1,
    }
}

fn check(what: &'static str, len: usize, ch: usize, w: u32, h: u32) -> Result<(), ImageError> {
    if len != w as usize * h as usize * ch {
        return Err(ImageError::Size { what, len, width: w, height: h });
    }
    Ok(())
}

/// Nearest-neighbour subsampling by `f` of a `ch`-channel image.
fn subsample<T: Copy>(data: &[T], w: u32, h: u32, ch: usize, f: u32) -> (Vec<T>, u32, u32) {
    if f == 1 {
        return (data.to_vec(), w, h);
    }
    let (ow, oh) = (w.div_ceil(f), h.div_ceil(f));
    let mut out = Vec::with_capacity(ow as usize * oh as usize * ch);
    for y in (0..h).step_by(f as usize) {
        for x in (0..w).step_by(f as usize) {
            let i = (y as usize * w as usize + x as usize) * ch;
            out.extend_from_slice(&data[i..i + ch]);
        }
    }
    (out, ow, oh)
}

/// The colour image as PNG, at most `max_width` wide.
///
/// # Errors
/// Buffer size mismatch or encoder failure.
pub fn rgb_png(frame: &Frame, max_width: Option<u32>) -> Result<Vec<u8>, ImageError> {
    let k = &frame.color_intrinsics.pinhole;
    check("rgb", frame.rgb.len(), 3, k.width, k.height)?;
    let (data, w, h) = subsample(&frame.rgb, k.width, k.height, 3, factor(k.width, max_width));
    Ok(png::encode_rgb_png(w, h, &data, FAST_PNG_COMPRESSION)?)
}

/// The depth image (registered to colour when the frame has it) and its size.
fn view_depth(frame: &Frame) -> (&[f32], u32, u32) {
    match &frame.depth_aligned_to_color {
        Some(d) => {
            let k = &frame.color_intrinsics.pinhole;
            (d, k.width, k.height)
        }
        None => {
            let k = &frame.depth_intrinsics.pinhole;
            (&frame.depth_m, k.width, k.height)
        }
    }
}

/// Depth colour-mapped with turbo between the 2 % and 98 % quantiles of valid depth
/// (near = blue), missing depth black, as PNG at most `max_width` wide.
///
/// # Errors
/// Buffer size mismatch or encoder failure.
pub fn depth_colormap_png(frame: &Frame, max_width: Option<u32>) -> Result<Vec<u8>, ImageError> {
    let (depth, w0, h0) = view_depth(frame);
    check("depth", depth.len(), 1, w0, h0)?;
    let (depth, w, h) = subsample(depth, w0, h0, 1, factor(w0, max_width));
    let mut valid: Vec<f32> = depth.iter().copied().filter(|d| d.is_finite() && *d > 0.0).collect();
    valid.sort_by(f32::total_cmp);
    let at = |q: f64| -> f32 {
        let i = ((valid.len().saturating_sub(1)) as f64 * q).round() as usize;
        valid.get(i).copied().unwrap_or(0.0)
    };
    let (lo, hi) = (at(DEPTH_VIEW_LOW_QUANTILE), at(DEPTH_VIEW_HIGH_QUANTILE));
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut rgb = Vec::with_capacity(depth.len() * 3);
    for &d in &depth {
        let c = if d.is_finite() && d > 0.0 { turbo((d - lo) / span) } else { NO_DEPTH_RGB };
        rgb.extend_from_slice(&c);
    }
    Ok(png::encode_rgb_png(w, h, &rgb, FAST_PNG_COMPRESSION)?)
}

/// Depth as a BOP uint16 PNG: `value = round(depth_mm / depth_scale_mm)`, `0` = missing
/// ([`crate::bop::png::encode_depth_png`]: a depth beyond the 16-bit range is an error).
///
/// # Errors
/// Buffer size mismatch, depth out of range or encoder failure.
pub fn depth_u16_png(
    depth_m: &[f32],
    width: u32,
    height: u32,
    depth_scale_mm: f64,
) -> Result<Vec<u8>, ImageError> {
    check("depth", depth_m.len(), 1, width, height)?;
    Ok(png::encode_depth_png(width, height, depth_m, depth_scale_mm, FAST_PNG_COMPRESSION)?)
}

/// The depth the BOP export writes (colour-registered when available) and its size.
pub fn export_depth(frame: &Frame) -> (&[f32], u32, u32) {
    view_depth(frame)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A `w × h` frame with a colour ramp and depth 0.5…1.0 m, the top-left pixel missing.
    pub(crate) fn frame(w: u32, h: u32) -> Frame {
        Frame::test_pattern(w, h)
    }

    fn decode(png: &[u8]) -> image::DynamicImage {
        image::load_from_memory(png).unwrap()
    }

    #[test]
    fn rgb_roundtrips_and_downscales() {
        let f = frame(64, 48);
        let full = decode(&rgb_png(&f, None).unwrap()).to_rgb8();
        assert_eq!(full.as_raw(), &f.rgb);
        let thumb = decode(&rgb_png(&f, Some(16)).unwrap());
        assert_eq!((thumb.width(), thumb.height()), (16, 12));
    }

    #[test]
    fn depth_colormap_marks_missing_black_and_spans_turbo() {
        let f = frame(32, 8);
        let img = decode(&depth_colormap_png(&f, None).unwrap()).to_rgb8();
        assert_eq!(img.get_pixel(0, 0).0, NO_DEPTH_RGB);
        assert_eq!(img.get_pixel(31, 7).0, turbo(1.0));
    }

    #[test]
    fn bop_depth_png_is_u16_mm() {
        let f = frame(8, 4);
        let png = depth_u16_png(&f.depth_m, 8, 4, 1.0).unwrap();
        let img = decode(&png).into_luma16();
        assert_eq!(img.get_pixel(0, 0).0[0], 0);
        assert_eq!(img.get_pixel(1, 0).0[0], (f.depth_m[1] * 1000.0).round() as u16);
    }

    #[test]
    fn size_mismatch_is_an_error() {
        let mut f = frame(8, 4);
        f.rgb.pop();
        assert!(matches!(rgb_png(&f, None), Err(ImageError::Size { what: "rgb", .. })));
    }
}
