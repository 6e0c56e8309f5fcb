//! Crop windows of side S (paper §III-C) and what is cut from them: where the windows lie
//! (a stride-S grid with a seeded origin, or centred on one object), the camera's u8 gray crop
//! I_g, and the quantized render planes of I_r (u16 depth codes, u8 n·v shading), all as the
//! pinned contract (`training/metric_io.json`, [`MetricIo`]) defines them.

use super::MetricDataError;
use crate::geometry::Intrinsics;
use crate::linemod::templates::shade_render;
use crate::metric::MetricIo;
use crate::render::{CropWindow, RenderOutput};

/// Start positions of stride-`s` windows along an axis of `len` px whose grid origin is at
/// `offset` (taken modulo `s`): every grid cell that overlaps the image gives one window,
/// cells reaching past the border are shifted inside it, duplicates are dropped. Empty when
/// `s` is 0 or over `len`.
fn axis_starts(len: u32, s: u32, offset: u32) -> Vec<u32> {
    if s == 0 || s > len {
        return Vec::new();
    }
    let offset = i64::from(offset % s);
    let first = if offset == 0 { 0 } else { offset - i64::from(s) };
    let last_start = i64::from(len - s);
    let mut out: Vec<u32> = Vec::new();
    let mut p = first;
    while p < i64::from(len) {
        let clamped = p.clamp(0, last_start) as u32;
        if out.last() != Some(&clamped) {
            out.push(clamped);
        }
        p += i64::from(s);
    }
    out
}

/// The stride-S grid of S×S windows over the image with its origin at `offset` (px, each
/// taken modulo S): the paper's sliding windows (offset 0) or its random crops (a seeded
/// offset). Windows at the right and bottom borders are shifted inside the image, so they
/// overlap their neighbours. Row-major order.
pub fn grid_windows(k: &Intrinsics, s: u32, offset: (u32, u32)) -> Vec<CropWindow> {
    let xs = axis_starts(k.width, s, offset.0);
    let ys = axis_starts(k.height, s, offset.1);
    ys.iter()
        .flat_map(|&y0| xs.iter().map(move |&x0| CropWindow { x0, y0, width: s, height: s }))
        .collect()
}

/// The S×S window whose centre pixel is nearest to `(cx, cy)` (full-image px), shifted
/// inside the image ('Ours-s': the crop centred on one object). `None` when S exceeds the
/// image or the centre is not finite.
pub fn centred_window(k: &Intrinsics, s: u32, cx: f64, cy: f64) -> Option<CropWindow> {
    if s == 0 || s > k.width || s > k.height || !(cx.is_finite() && cy.is_finite()) {
        return None;
    }
    let half = (f64::from(s) - 1.0) / 2.0;
    let place = |c: f64, len: u32| (c - half).round().clamp(0.0, f64::from(len - s)) as u32;
    Some(CropWindow { x0: place(cx, k.width), y0: place(cy, k.height), width: s, height: s })
}

/// The u8 gray crop of `window` from a row-major RGB8 image of `width` px per row.
///
/// # Errors
/// [`MetricDataError::BadInput`] when the image is too small for the window.
pub fn gray_crop(
    io: &MetricIo,
    rgb: &[u8],
    width: u32,
    window: &CropWindow,
) -> Result<Vec<u8>, MetricDataError> {
    let (w, x0, y0) = (width as usize, window.x0 as usize, window.y0 as usize);
    let (cw, ch) = (window.width as usize, window.height as usize);
    let needed = 3 * ((y0 + ch) * w);
    if x0 + cw > w || rgb.len() < needed {
        return Err(MetricDataError::BadInput {
            what: "rgb",
            detail: format!("{} bytes at {w} px per row cannot hold window {window:?}", rgb.len()),
        });
    }
    let mut out = Vec::with_capacity(cw * ch);
    for y in y0..y0 + ch {
        let row = &rgb[3 * (y * w + x0)..3 * (y * w + x0 + cw)];
        out.extend(row.chunks_exact(3).map(|p| io.gray(p[0], p[1], p[2])));
    }
    Ok(out)
}

/// The quantized planes of one rendered window: u16 depth codes and u8 n·v shading.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RenderPlanes {
    /// Depth codes ([`MetricIo::depth_code`]), 0 = background.
    pub depth: Vec<u16>,
    /// Shading `90 + 165·|n_z|` on objects ([`shade_render`]), 0 = background.
    pub shade: Vec<u8>,
}

/// Quantizes a render (made with normals) into [`RenderPlanes`].
///
/// # Errors
/// [`MetricDataError::DepthRange`] when a depth does not fit the u16 code;
/// [`MetricDataError::Shade`] when the render has no normals.
pub fn render_planes(io: &MetricIo, out: &RenderOutput) -> Result<RenderPlanes, MetricDataError> {
    let depth = out
        .depth_m()
        .iter()
        .map(|&z| io.depth_code(z).ok_or(MetricDataError::DepthRange { depth_m: z }))
        .collect::<Result<Vec<u16>, _>>()?;
    let shaded = shade_render(out, None).map_err(|source| MetricDataError::Shade { source })?;
    // The shaded image is gray with three equal channels; keep one.
    let shade = shaded.data().chunks_exact(3).map(|px| px[0]).collect();
    Ok(RenderPlanes { depth, shade })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(w: u32, h: u32) -> Intrinsics {
        Intrinsics::new(500.0, 500.0, f64::from(w) / 2.0, f64::from(h) / 2.0, w, h).unwrap()
    }

    #[test]
    fn grid_covers_the_image_with_windows_inside_it() {
        let k = k(1280, 720);
        let wins = grid_windows(&k, 92, (0, 0));
        // ceil(1280 / 92) = 14 columns, ceil(720 / 92) = 8 rows.
        assert_eq!(wins.len(), 14 * 8);
        for w in &wins {
            assert!(w.x0 + w.width <= 1280 && w.y0 + w.height <= 720, "{w:?}");
        }
        assert_eq!(wins[13].x0, 1280 - 92);
        // A shifted grid adds the partial cells at the left and top borders.
        let shifted = grid_windows(&k, 92, (40, 10));
        assert_eq!(shifted[0].x0, 0);
        assert_eq!(shifted[1].x0, 40);
        assert_eq!(shifted.len(), 15 * 9);
        assert!(grid_windows(&k, 800, (0, 0)).is_empty());
    }

    #[test]
    fn centred_window_is_centred_and_clamped() {
        let k = k(320, 240);
        let w = centred_window(&k, 41, 100.0, 120.0).unwrap();
        assert_eq!((w.x0, w.y0), (80, 100));
        let w = centred_window(&k, 41, 2.0, 239.0).unwrap();
        assert_eq!((w.x0, w.y0), (0, 240 - 41));
        assert!(centred_window(&k, 300, 10.0, 10.0).is_none());
    }

    #[test]
    fn gray_crop_reads_the_window() {
        let io = MetricIo::pinned().unwrap();
        let (w, h) = (6u32, 4u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [i as u8 * 10, i as u8 * 10, 0]).collect();
        let win = CropWindow { x0: 2, y0: 1, width: 3, height: 2 };
        let g = gray_crop(&io, &rgb, w, &win).unwrap();
        let expect: Vec<u8> = [8u32, 9, 10, 14, 15, 16]
            .iter()
            .map(|&i| io.gray(i as u8 * 10, i as u8 * 10, 0))
            .collect();
        assert_eq!(g, expect);
        let too_big = CropWindow { x0: 4, y0: 0, width: 3, height: 2 };
        assert!(gray_crop(&io, &rgb, w, &too_big).is_err());
    }
}
