//! Pictures of renders for people: depth (turbo colormap, background black), normals (RGB),
//! instance ids (distinct colours) and contour edges, as [`image::RgbImage`] or PNG files.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::{EdgeFlags, InstanceId, RenderOutput, NO_INSTANCE};

/// Errors writing pictures.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// The PNG could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// Destination.
        path: PathBuf,
        /// Cause.
        #[source]
        source: image::ImageError,
    },
}

/// Colour of contour pixels that touch background.
pub const EDGE_BACKGROUND_RGB: [u8; 3] = [255, 255, 255];
/// Colour of contour pixels where the instance occludes its neighbour.
pub const EDGE_OCCLUDING_RGB: [u8; 3] = [40, 220, 40];
/// Colour of contour pixels where the instance is occluded by its neighbour.
pub const EDGE_OCCLUDED_RGB: [u8; 3] = [230, 40, 40];
/// Colour of contour pixels touching an instance at equal depth.
pub const EDGE_TOUCH_RGB: [u8; 3] = [240, 220, 40];
/// Factor darkening the instance colour under the edge overlay.
const EDGE_UNDERLAY_DIM: f32 = 0.35;
/// Golden-ratio hue step: consecutive ids get well separated hues.
const GOLDEN_HUE_STEP: f32 = 0.618_034;

/// Google's polynomial fit of the turbo colormap, `t` in [0, 1].
pub fn turbo(t: f32) -> [u8; 3] {
    let x = t.clamp(0.0, 1.0);
    let r = 0.135_721_38
        + x * (4.615_392_6
            + x * (-42.660_324 + x * (132.131_08 + x * (-152.942_4 + x * 59.286_38))));
    let g = 0.091_402_61
        + x * (2.194_188_4
            + x * (4.842_966_6 + x * (-14.185_033 + x * (4.277_298_5 + x * 2.829_566))));
    let b = 0.106_673_3
        + x * (12.641_946
            + x * (-60.582_047 + x * (110.362_77 + x * (-89.903_11 + x * 27.348_25))));
    [to_u8(r), to_u8(g), to_u8(b)]
}

fn to_u8(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Depth range mapped to the colormap, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    /// Depth shown as the first colour.
    pub near_m: f32,
    /// Depth shown as the last colour.
    pub far_m: f32,
}

impl DepthRange {
    /// The range of the non-zero depths of `out` (`None` when nothing was rendered).
    pub fn of(out: &RenderOutput) -> Option<Self> {
        let mut lo = f32::INFINITY;
        let mut hi = 0.0f32;
        for &d in out.depth_m() {
            if d > 0.0 {
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
        (hi > 0.0).then_some(Self { near_m: lo, far_m: hi })
    }
}

fn blank(out: &RenderOutput) -> RgbImage {
    RgbImage::new(out.width() as u32, out.height() as u32)
}

/// Depth in turbo colours over `range` (default: the rendered range); nothing = black.
pub fn depth_image(out: &RenderOutput, range: Option<DepthRange>) -> RgbImage {
    let mut img = blank(out);
    let Some(r) = range.or_else(|| DepthRange::of(out)) else {
        return img;
    };
    let span = (r.far_m - r.near_m).max(f32::MIN_POSITIVE);
    for (px, &d) in img.pixels_mut().zip(out.depth_m()) {
        if d > 0.0 {
            *px = Rgb(turbo((d - r.near_m) / span));
        }
    }
    img
}

/// Normals as RGB `(n + 1)/2`; background black (an empty image when normals were off).
pub fn normal_image(out: &RenderOutput) -> RgbImage {
    let mut img = blank(out);
    for ((px, n), &id) in img.pixels_mut().zip(out.normals()).zip(out.instance_ids()) {
        if id != NO_INSTANCE {
            *px = Rgb([
                to_u8(0.5 * (n[0] + 1.0)),
                to_u8(0.5 * (n[1] + 1.0)),
                to_u8(0.5 * (n[2] + 1.0)),
            ]);
        }
    }
    img
}

/// A distinct, saturated colour for instance `id`.
pub fn instance_colour(id: InstanceId) -> [u8; 3] {
    let h = (id as f32 * GOLDEN_HUE_STEP).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [to_u8(0.2 + 0.8 * r), to_u8(0.2 + 0.8 * g), to_u8(0.2 + 0.8 * b)]
}

/// Instance ids in distinct colours; background black.
pub fn instance_image(out: &RenderOutput) -> RgbImage {
    let mut img = blank(out);
    for (px, &id) in img.pixels_mut().zip(out.instance_ids()) {
        if id != NO_INSTANCE {
            *px = Rgb(instance_colour(id));
        }
    }
    img
}

/// Contours over dimmed instance colours: white where background touches, green where the
/// instance occludes its neighbour, red where it is occluded, yellow at equal depth.
pub fn edge_image(out: &RenderOutput) -> RgbImage {
    let mut img = blank(out);
    let flags = out.edge_flags();
    for (k, (px, &id)) in img.pixels_mut().zip(out.instance_ids()).enumerate() {
        if id == NO_INSTANCE {
            continue;
        }
        let f = flags.get(k).copied().unwrap_or_default();
        *px = Rgb(if f.occluding() {
            EDGE_OCCLUDING_RGB
        } else if f.occluded() {
            EDGE_OCCLUDED_RGB
        } else if f.touches_instance() {
            EDGE_TOUCH_RGB
        } else if f.0 & EdgeFlags::BACKGROUND != 0 {
            EDGE_BACKGROUND_RGB
        } else {
            instance_colour(id).map(|c| (f32::from(c) * EDGE_UNDERLAY_DIM) as u8)
        });
    }
    img
}

/// Colour of a pose contour for a score in [0, 1]: red (0) through yellow to green (1).
pub fn score_colour(score: f64) -> [u8; 3] {
    let s = score.clamp(0.0, 1.0) as f32;
    let r = (2.0 * (1.0 - s)).min(1.0);
    let g = (2.0 * s).min(1.0);
    [(255.0 * r).round() as u8, (255.0 * g).round() as u8, 40]
}

/// Draws the contour pixels of a render onto `img` (the render's window placed at its
/// position in the full image), instance `k` in `colours[k]` (instances without a colour
/// are skipped), thickened to `thickness_px` by drawing a square around each contour pixel.
pub fn draw_contours(
    img: &mut RgbImage,
    out: &RenderOutput,
    colours: &[Option<[u8; 3]>],
    thickness_px: u32,
) {
    let win = out.window();
    let half = thickness_px.saturating_sub(1) / 2;
    let (iw, ih) = (img.width(), img.height());
    for (id, colour) in colours.iter().enumerate() {
        let Some(c) = colour else { continue };
        for e in out.edges(id) {
            let (x, y) = (win.x0 + u32::from(e.x), win.y0 + u32::from(e.y));
            for yy in y.saturating_sub(half)..=(y + half).min(ih.saturating_sub(1)) {
                for xx in x.saturating_sub(half)..=(x + half).min(iw.saturating_sub(1)) {
                    img.put_pixel(xx, yy, Rgb(*c));
                }
            }
        }
    }
}

/// Writes `img` as PNG.
///
/// # Errors
/// [`VizError::Write`] naming the path.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), VizError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| VizError::Write { path: path.to_path_buf(), source })
}

/// Writes `<stem>_depth.png`, `_normals.png`, `_ids.png` and `_edges.png` into `dir`.
///
/// # Errors
/// As [`save_png`].
pub fn save_all(out: &RenderOutput, dir: &Path, stem: &str) -> Result<(), VizError> {
    save_png(&depth_image(out, None), &dir.join(format!("{stem}_depth.png")))?;
    save_png(&normal_image(out), &dir.join(format!("{stem}_normals.png")))?;
    save_png(&instance_image(out), &dir.join(format!("{stem}_ids.png")))?;
    save_png(&edge_image(out), &dir.join(format!("{stem}_edges.png")))
}
