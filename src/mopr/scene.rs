//! What MoPR prepares once per image: per instance its mask, observed cloud (ICP target and
//! Chamfer subsample), render window and LINE-2D image; per neighbouring pair the observed
//! overlapping / extended boundaries O_s, E_s with their Θ and M maps (paper §III-B-1).

use super::boundary::{EdgeField, BLUR_RADIUS_PX};
use super::{LinemodSource, MoprError, MoprParams, PartModel};
use crate::geometry::{InstanceId, Intrinsics, NO_INSTANCE};
use crate::linemod::templates::SceneDepth;
use crate::linemod::{Detector, PreparedImage};
use crate::registration::icp::IcpTarget;
use crate::registration::lattice::PointLattice;
use crate::render::CropWindow;
use crate::results::{NoPoseReason, UnposedInstance};
use crate::vision::{
    dilate, BoundaryWorkspace, Image, InstanceBoundaries, Pixel, Roi, StructuringElement,
};

/// One image as MoPR reads it.
#[derive(Debug, Clone, Copy)]
pub struct MoprFrame<'a> {
    /// Camera (the colour image's; depth is registered to it).
    pub intrinsics: Intrinsics,
    /// Interleaved RGB, `3 × width × height`.
    pub rgb: &'a [u8],
    /// z-depth, metres, 0 = missing, `width × height`.
    pub depth_m: &'a [f32],
    /// Instance-mask map, [`NO_INSTANCE`] = background, `width × height`.
    pub masks: &'a [InstanceId],
}

/// The LINE-2D view of one instance: a crop around its mask, prepared for matching.
#[derive(Debug)]
pub struct InstanceLinemod {
    /// The crop, full-image pixels.
    pub crop: Roi,
    /// The camera of the crop (principal point shifted).
    pub intrinsics: Intrinsics,
    /// The prepared crop (mask image or colour, [`LinemodSource`]).
    pub prepared: PreparedImage,
    /// The instance's mask in the crop (255 inside).
    pub mask: Image<u8>,
    /// The depth of the crop, metres.
    pub depth_m: Vec<f32>,
    /// The mask's bounding box in crop coordinates.
    pub roi: Roi,
}

impl InstanceLinemod {
    /// The observed depth of the instance for [`crate::linemod::templates::TemplateSet::hypotheses`].
    pub fn scene_depth(&self) -> SceneDepth<'_> {
        SceneDepth { depth_m: &self.depth_m, mask: &self.mask }
    }
}

/// One instance of the tote with what every candidate evaluation needs.
#[derive(Debug)]
pub struct Instance {
    /// Its id in the mask map.
    pub mask_id: InstanceId,
    /// Mask pixels.
    pub pixel_count: usize,
    /// Mask bounding box, full image.
    pub roi: Roi,
    /// Render window: the ROI plus [`MoprParams::window_margin_px`].
    pub window: CropWindow,
    /// The mask in window coordinates.
    pub mask_window: Vec<bool>,
    /// Pixels of `mask_window`.
    pub mask_window_px: usize,
    /// Any instance's mask in window coordinates (the observed foreground).
    pub foreground_window: Vec<bool>,
    /// Pixel stride of the Chamfer subsample (same lattice for observed and rendered points).
    pub stride: usize,
    /// The observed points of the Chamfer distance on the lattice (camera frame, m): every
    /// `stride`-th pixel of the window, on multiples of `stride` in the full image.
    pub observed: PointLattice,
    /// The ICP target (and r → O nearest neighbours of L_D).
    pub target: IcpTarget,
    /// Median observed depth inside the mask, m.
    pub median_depth_m: f64,
    /// LINE-2D view.
    pub lm: InstanceLinemod,
}

/// A pair of neighbouring instances (a nonempty O_s between them).
#[derive(Debug)]
pub struct Pair {
    /// Instance indices, `i < j`.
    pub i: usize,
    /// See `i`.
    pub j: usize,
    /// The window of the Case-1 maps, full image (E_s of both ± the blur radius).
    pub window: Roi,
    /// Θ/M of E_s(i, j), O_s(i, j).
    pub observed_i: EdgeField,
    /// Θ/M of E_s(j, i), O_s(j, i).
    pub observed_j: EdgeField,
    /// O_s(i, j), full image.
    pub o_ij: Vec<Pixel>,
    /// O_s(j, i), full image.
    pub o_ji: Vec<Pixel>,
}

/// The prepared image.
#[derive(Debug)]
pub struct Scene {
    /// The camera.
    pub intrinsics: Intrinsics,
    /// The instances MoPR reasons about (masks large enough, with depth), ascending mask id.
    pub instances: Vec<Instance>,
    /// Neighbouring pairs.
    pub pairs: Vec<Pair>,
    /// Instances left out, with the reason.
    pub unposed: Vec<UnposedInstance>,
}

fn check_frame(frame: &MoprFrame<'_>) -> Result<(usize, usize), MoprError> {
    let (w, h) = (frame.intrinsics.width as usize, frame.intrinsics.height as usize);
    for (what, len, want) in [
        ("rgb", frame.rgb.len(), 3 * w * h),
        ("depth_m", frame.depth_m.len(), w * h),
        ("masks", frame.masks.len(), w * h),
    ] {
        if len != want {
            return Err(MoprError::BadFrame(format!(
                "{what} has {len} entries, expected {want} for {w}x{h}"
            )));
        }
    }
    Ok((w, h))
}

/// Per-id pixel count and bounding box.
struct MaskStats {
    id: InstanceId,
    count: usize,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

fn mask_stats(masks: &[InstanceId], w: usize) -> Vec<MaskStats> {
    let mut v: Vec<MaskStats> = Vec::new();
    for (p, &id) in masks.iter().enumerate() {
        if id == NO_INSTANCE {
            continue;
        }
        let (x, y) = (p % w, p / w);
        let k = match v.binary_search_by_key(&id, |s| s.id) {
            Ok(k) => k,
            Err(k) => {
                v.insert(k, MaskStats { id, count: 0, x0: x, y0: y, x1: x, y1: y });
                k
            }
        };
        let s = &mut v[k];
        s.count += 1;
        s.x0 = s.x0.min(x);
        s.y0 = s.y0.min(y);
        s.x1 = s.x1.max(x);
        s.y1 = s.y1.max(y);
    }
    v
}

/// The median of `v` (the upper one of an even count), `None` when empty.
pub(super) fn median(mut v: Vec<f32>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    Some(f64::from(*m))
}

/// Subsample stride so that about `n / stride²` ≤ `cap` points remain on a regular grid.
fn grid_stride(n: usize, cap: usize) -> usize {
    let mut s = 1;
    while n.div_ceil(s * s) > cap {
        s += 1;
    }
    s
}

impl Scene {
    /// Prepares a frame (module docs). Instances too small or without depth are listed in
    /// [`Scene::unposed`] with their reason.
    ///
    /// # Errors
    /// Buffers that do not match the intrinsics, parts with different LINE-2D parameters,
    /// image-operation failures.
    pub fn prepare(
        frame: &MoprFrame<'_>,
        parts: &[&PartModel],
        params: &MoprParams,
    ) -> Result<Self, MoprError> {
        let (w, h) = check_frame(frame)?;
        let part0 = parts.first().ok_or(MoprError::NoParts)?;
        let line2d = &part0.templates.params().line2d;
        if let Some(p) = parts.iter().find(|p| &p.templates.params().line2d != line2d) {
            return Err(MoprError::InvalidParams {
                field: "parts",
                value: format!("obj {}", p.obj_id()),
                reason: "every part's templates must share the LINE-2D parameters",
            });
        }
        let detector = part0
            .templates
            .detector()
            .map_err(|source| MoprError::Templates { obj_id: part0.obj_id(), source })?;
        let max_template_side = parts
            .iter()
            .flat_map(|p| p.templates.templates())
            .filter_map(|t| t.levels.first())
            .map(|l| l.width.max(l.height).max(0) as usize)
            .max()
            .unwrap_or(0);
        let k = frame.intrinsics;
        let mut instances = Vec::new();
        let mut unposed = Vec::new();
        let rgb = Image::from_vec(w, h, 3, frame.rgb.to_vec())?;
        for s in mask_stats(frame.masks, w) {
            if s.count < params.min_mask_px {
                unposed.push(UnposedInstance {
                    mask_id: s.id,
                    reason: NoPoseReason::MaskTooSmall,
                    detail: format!("{} px, at least {} needed", s.count, params.min_mask_px),
                });
                continue;
            }
            let roi = Roi { x: s.x0, y: s.y0, width: s.x1 - s.x0 + 1, height: s.y1 - s.y0 + 1 };
            let mut depths = Vec::new();
            let mut valid = 0usize;
            for y in s.y0..=s.y1 {
                for x in s.x0..=s.x1 {
                    let p = y * w + x;
                    let z = frame.depth_m[p];
                    if frame.masks[p] == s.id && z.is_finite() && z > 0.0 {
                        valid += 1;
                        depths.push(z);
                    }
                }
            }
            if valid < params.min_depth_points {
                unposed.push(UnposedInstance {
                    mask_id: s.id,
                    reason: NoPoseReason::NoValidDepth,
                    detail: format!(
                        "{valid} valid depth px in {} mask px, at least {} needed",
                        s.count, params.min_depth_points
                    ),
                });
                continue;
            }
            let median_depth_m = median(depths).unwrap_or(0.0);
            let stride = grid_stride(valid, params.chamfer_points);
            let g = roi.expanded_clipped(params.window_margin_px, w, h);
            let window = CropWindow {
                x0: g.x as u32,
                y0: g.y as u32,
                width: g.width as u32,
                height: g.height as u32,
            };
            let observe = |stride: usize| -> PointLattice {
                let mut l = PointLattice::new();
                l.reset(
                    &k,
                    g.x.div_ceil(stride) * stride,
                    g.y.div_ceil(stride) * stride,
                    g.x + g.width,
                    g.y + g.height,
                    stride,
                );
                let (cols, rows) = l.dims();
                for b in 0..rows {
                    for a in 0..cols {
                        let (x, y) = l.pixel(a, b);
                        let p = y * w + x;
                        let z = frame.depth_m[p];
                        if frame.masks[p] == s.id && z.is_finite() && z > 0.0 {
                            l.set(a, b, k.deproject(x as f64, y as f64, f64::from(z)));
                        }
                    }
                }
                l
            };
            let observed = observe(stride);
            let target =
                IcpTarget::with_lattice(observe(grid_stride(valid, params.icp_target_points)))?;
            let mut mask_window = vec![false; g.width * g.height];
            let mut foreground_window = vec![false; g.width * g.height];
            for y in 0..g.height {
                for x in 0..g.width {
                    let id = frame.masks[(g.y + y) * w + g.x + x];
                    mask_window[y * g.width + x] = id == s.id;
                    foreground_window[y * g.width + x] = id != NO_INSTANCE;
                }
            }
            let mask_window_px = mask_window.iter().filter(|&&m| m).count();
            let lm =
                instance_linemod(frame, &rgb, &detector, s.id, roi, max_template_side, params)?;
            instances.push(Instance {
                mask_id: s.id,
                pixel_count: s.count,
                roi,
                window,
                mask_window,
                mask_window_px,
                foreground_window,
                stride,
                observed,
                target,
                median_depth_m,
                lm,
            });
        }
        let pairs = pairs(frame.masks, w, h, &instances, params)?;
        Ok(Self { intrinsics: k, instances, pairs, unposed })
    }

    /// The pair of instances `a`, `b` (either order).
    pub fn pair(&self, a: usize, b: usize) -> Option<&Pair> {
        let (i, j) = (a.min(b), a.max(b));
        self.pairs.iter().find(|p| p.i == i && p.j == j)
    }

    /// The union of O_s(i, j) over `occluders` j as a mask of instance i's LINE-2D crop
    /// (255 on the pixels), dilated by `dilate_px` when nonzero; `None` when empty.
    ///
    /// # Errors
    /// Only for a degenerate crop.
    pub fn occluded_boundary(
        &self,
        i: usize,
        occluders: &[usize],
        dilate_px: usize,
    ) -> Result<Option<Image<u8>>, MoprError> {
        let lm = &self.instances[i].lm;
        let mut m = Image::<u8>::zeros(lm.crop.width, lm.crop.height, 1)?;
        let mut any = false;
        for &j in occluders {
            let Some(pair) = self.pair(i, j) else {
                continue;
            };
            let pixels = if pair.i == i { &pair.o_ij } else { &pair.o_ji };
            for p in pixels {
                let (x, y) = (p.x as usize, p.y as usize);
                if x >= lm.crop.x
                    && y >= lm.crop.y
                    && x < lm.crop.x + lm.crop.width
                    && y < lm.crop.y + lm.crop.height
                {
                    m.set(x - lm.crop.x, y - lm.crop.y, 0, u8::MAX);
                    any = true;
                }
            }
        }
        if !any {
            return Ok(None);
        }
        if dilate_px > 0 {
            let se = StructuringElement::rect(2 * dilate_px + 1, 2 * dilate_px + 1)?;
            m = dilate(&m, &se, 1);
        }
        Ok(Some(m))
    }
}

/// Alignment of the LINE-2D crop origin, px (the cell grid of both pyramid levels,
/// lcm(5, 2·8) = 80, as the occlusion-aware matcher aligns its own crops).
const CROP_ALIGN_PX: usize = 80;

fn instance_linemod(
    frame: &MoprFrame<'_>,
    rgb: &Image<u8>,
    detector: &Detector,
    id: InstanceId,
    roi: Roi,
    max_template_side: usize,
    params: &MoprParams,
) -> Result<InstanceLinemod, MoprError> {
    let (w, h) = (frame.intrinsics.width as usize, frame.intrinsics.height as usize);
    let margin =
        params.hypothesis.occlusion.roi_margin_px.max(max_template_side / 2) + CROP_ALIGN_PX;
    let g = roi.expanded_clipped(margin, w, h);
    let x0 = g.x / CROP_ALIGN_PX * CROP_ALIGN_PX;
    let y0 = g.y / CROP_ALIGN_PX * CROP_ALIGN_PX;
    let crop = Roi { x: x0, y: y0, width: g.x + g.width - x0, height: g.y + g.height - y0 };
    let mut mask = Image::<u8>::zeros(crop.width, crop.height, 1)?;
    let mut depth_m = vec![0.0f32; crop.width * crop.height];
    for y in 0..crop.height {
        for x in 0..crop.width {
            let p = (crop.y + y) * w + crop.x + x;
            if frame.masks[p] == id {
                mask.set(x, y, 0, u8::MAX);
            }
            depth_m[y * crop.width + x] = frame.depth_m[p];
        }
    }
    let image = match params.linemod_source {
        LinemodSource::MaskBoundary => mask.clone(),
        LinemodSource::Rgb => rgb.crop(crop)?,
    };
    let mut prepared = PreparedImage::default();
    detector.prepare_into(&image, &mut prepared)?;
    let intrinsics = frame.intrinsics.cropped(
        crop.x as u32,
        crop.y as u32,
        crop.width as u32,
        crop.height as u32,
    );
    let roi = Roi { x: roi.x - crop.x, y: roi.y - crop.y, width: roi.width, height: roi.height };
    Ok(InstanceLinemod { crop, intrinsics, prepared, mask, depth_m, roi })
}

/// Neighbouring pairs among the prepared instances, with their observed Case-1 fields.
fn pairs(
    masks: &[InstanceId],
    w: usize,
    h: usize,
    instances: &[Instance],
    params: &MoprParams,
) -> Result<Vec<Pair>, MoprError> {
    let mut b = InstanceBoundaries::empty();
    b.compute_into(masks, w, h, &params.boundary, &mut BoundaryWorkspace::new())?;
    let index_of = |id: InstanceId| instances.iter().position(|inst| inst.mask_id == id);
    let mut keys: Vec<(usize, usize)> = b
        .overlaps
        .iter()
        .filter_map(|o| Some((index_of(o.id)?, index_of(o.other)?)))
        .map(|(a, c)| (a.min(c), a.max(c)))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    let mut out = Vec::with_capacity(keys.len());
    for (i, j) in keys {
        let (a, c) = (&instances[i], &instances[j]);
        let empty = Vec::new();
        let ov_ij = b.overlap(a.mask_id, c.mask_id);
        let ov_ji = b.overlap(c.mask_id, a.mask_id);
        let (o_ij, e_ij) = ov_ij.map_or((&empty, &empty), |o| (&o.overlapping, &o.extended));
        let (o_ji, e_ji) = ov_ji.map_or((&empty, &empty), |o| (&o.overlapping, &o.extended));
        let all = e_ij.iter().chain(e_ji);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
        for p in all {
            x0 = x0.min(p.x as usize);
            y0 = y0.min(p.y as usize);
            x1 = x1.max(p.x as usize);
            y1 = y1.max(p.y as usize);
        }
        if x0 == usize::MAX {
            continue;
        }
        let r = BLUR_RADIUS_PX + 1;
        let bb =
            Roi { x: x0, y: y0, width: x1 - x0 + 1, height: y1 - y0 + 1 }.expanded_clipped(r, w, h);
        // Inside both render windows, so both objects' candidates render all of it.
        let clip = |win: &CropWindow| {
            (
                win.x0 as usize,
                win.y0 as usize,
                (win.x0 + win.width) as usize,
                (win.y0 + win.height) as usize,
            )
        };
        let (ax0, ay0, ax1, ay1) = clip(&a.window);
        let (cx0, cy0, cx1, cy1) = clip(&c.window);
        let (wx0, wy0) = (bb.x.max(ax0).max(cx0), bb.y.max(ay0).max(cy0));
        let (wx1, wy1) =
            ((bb.x + bb.width).min(ax1).min(cx1), (bb.y + bb.height).min(ay1).min(cy1));
        if wx1 <= wx0 || wy1 <= wy0 {
            continue;
        }
        let window = Roi { x: wx0, y: wy0, width: wx1 - wx0, height: wy1 - wy0 };
        let raster = |pixels: &[Pixel]| -> Vec<u8> {
            let mut m = vec![0u8; window.width * window.height];
            for p in pixels {
                let (x, y) = (p.x as usize, p.y as usize);
                if x >= window.x
                    && y >= window.y
                    && x < window.x + window.width
                    && y < window.y + window.height
                {
                    m[(y - window.y) * window.width + x - window.x] = 1;
                }
            }
            m
        };
        let mut observed_i = EdgeField::new();
        observed_i.compute(&raster(e_ij), &raster(o_ij), window.width, window.height);
        let mut observed_j = EdgeField::new();
        observed_j.compute(&raster(e_ji), &raster(o_ji), window.width, window.height);
        out.push(Pair {
            i,
            j,
            window,
            observed_i,
            observed_j,
            o_ij: o_ij.clone(),
            o_ji: o_ji.clone(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_stride_caps_the_points() {
        assert_eq!(grid_stride(100, 400), 1);
        assert_eq!(grid_stride(1600, 400), 2);
        assert_eq!(grid_stride(1601, 400), 3);
        let s = grid_stride(50_000, 400);
        assert!(
            50_000usize.div_ceil(s * s) <= 400 && 50_000usize.div_ceil((s - 1) * (s - 1)) > 400
        );
    }

    #[test]
    fn mask_stats_count_and_box_each_id() {
        let w = 5;
        let m = [NO_INSTANCE, 3, 3, NO_INSTANCE, 1, NO_INSTANCE, 3, NO_INSTANCE, NO_INSTANCE, 1];
        let s = mask_stats(&m, w);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].id, s[0].count, s[0].x0, s[0].y0, s[0].x1, s[0].y1), (1, 2, 4, 0, 4, 1));
        assert_eq!((s[1].id, s[1].count, s[1].x0, s[1].x1, s[1].y1), (3, 3, 1, 2, 1));
    }
}
