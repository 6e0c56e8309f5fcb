//! The change detection of incremental MoPR (steps 1–4 of [`super::incremental`]'s docs, on
//! the pixels): the new frame's masks matched to the previous frame's, the depth shift inside
//! each match, the camera check, and each instance's first verdict ([`Change`]).

use std::collections::BTreeMap;

use super::image_shift::{image_shift, ImageShift};
use super::incremental::{IncrementalParams, PreviousFrame, MIN_SHARED_DEPTH_PX};
use super::scene::{median, MoprFrame};
use super::MoprError;
use crate::geometry::{InstanceId, NO_INSTANCE};
use crate::results::ChangeCounts;
use crate::vision::{dilate, Image, StructuringElement};

/// Background pixels are sampled on this grid for the camera check.
const BACKGROUND_STRIDE_PX: usize = 2;

/// What happened to one instance of the new frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Change {
    /// Same mask, same depth, away from any change: kept.
    Unchanged,
    /// Same mask and depth, but next to a removed or changed instance: refined.
    NextToChange,
    /// Another mask (IoU between the warm and keep thresholds), same depth: refined.
    Reshaped,
    /// Same mask and depth, but its previous candidates scored too low or were all rejected
    /// (a frame's sensor noise decides such borderline cases): reasoned again, refined from
    /// its candidates when it had any.
    NoPoseBefore,
    /// Same mask and depth, but its previous pose scored below
    /// [`IncrementalParams::keep_min_score`]: refined (re-scored in the new frame).
    Doubtful,
    /// Its depth moved, or its mask overlaps the previous one little: re-localised.
    Moved,
    /// No previous mask overlaps it: from scratch.
    New,
}

/// One instance of the new frame against the previous one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InstanceChange {
    /// Its mask id in the new frame.
    pub mask_id: InstanceId,
    /// The previous mask of highest IoU, if any overlaps.
    pub previous_mask_id: Option<InstanceId>,
    /// Their IoU with the boundary tolerance ([`IncrementalParams::boundary_tolerance_px`]).
    pub iou: f64,
    /// Median Δz (new − previous) inside both masks, m (`None`: too few pixels with depth in
    /// both).
    pub depth_shift_m: Option<f64>,
    /// The verdict.
    pub change: Change,
}

/// Why an incremental run fell back to a full one.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Fallback {
    /// The camera's intrinsics differ.
    IntrinsicsChanged,
    /// Too little background with depth in both frames to tell whether the camera moved.
    TooLittleBackground {
        /// Background pixels with depth in both frames (sampled).
        pixels: usize,
    },
    /// The background's depth moved.
    CameraMovedDepth {
        /// Median Δz of the background, m.
        shift_m: f64,
    },
    /// The masks' edges line up best shifted ([`super::image_shift`]).
    CameraMovedImage {
        /// New − previous, px.
        dx_px: i32,
        /// New − previous, px.
        dy_px: i32,
    },
    /// Too many instances changed for the kept ones to be trusted.
    TooMuchChanged {
        /// Changed instances.
        changed: usize,
        /// All instances.
        total: usize,
    },
    /// The previous result was made with other parts (a trace names a part index beyond
    /// `parts`).
    OtherParts,
}

impl std::fmt::Display for Fallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::IntrinsicsChanged => write!(f, "the camera's intrinsics changed"),
            Self::TooLittleBackground { pixels } => write!(
                f,
                "only {pixels} background pixels with depth in both frames: cannot tell whether the camera moved"
            ),
            Self::CameraMovedDepth { shift_m } => write!(
                f,
                "the camera moved: the background's depth changed by {:.1} mm (median)",
                shift_m * 1e3
            ),
            Self::CameraMovedImage { dx_px, dy_px } => write!(
                f,
                "the camera moved: the masks' edges line up best shifted by ({dx_px}, {dy_px}) px"
            ),
            Self::TooMuchChanged { changed, total } => write!(
                f,
                "{changed} of {total} instances changed: the change detection is unsure"
            ),
            Self::OtherParts => write!(f, "the previous result was made with other parts"),
        }
    }
}

/// What the change detection found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChangeReport {
    /// Per instance of the new frame (every mask id, ascending).
    pub instances: Vec<InstanceChange>,
    /// Previous mask ids no new mask matched.
    pub removed: Vec<InstanceId>,
    /// Median Δz of the background, m (`None` before the camera check could run).
    pub background_shift_m: Option<f64>,
    /// The shift that best lines up the previous frame's mask edges with the new frame's
    /// (`None`: the previous frame has no mask).
    pub image_shift: Option<ImageShift>,
    /// Set when the run fell back to a full one.
    pub fallback: Option<Fallback>,
}

impl ChangeReport {
    /// The counts for the diagnostics (a full fallback counts nothing as kept; `escalated` is
    /// the solve's, [`super::incremental::reason_incremental`] adds it).
    pub fn counts(&self) -> ChangeCounts {
        let mut c = ChangeCounts { removed: self.removed.len() as u32, ..ChangeCounts::default() };
        for i in &self.instances {
            match i.change {
                Change::Unchanged => c.kept += 1,
                Change::NextToChange | Change::Reshaped => c.refined += 1,
                Change::NoPoseBefore => {
                    c.refined += 1;
                    c.retried += 1;
                }
                Change::Doubtful => {
                    c.refined += 1;
                    c.rescored += 1;
                }
                Change::Moved => c.relocalized += 1,
                Change::New => c.new += 1,
            }
        }
        c
    }

    pub(super) fn change_of(&self, mask_id: InstanceId) -> Option<&InstanceChange> {
        self.instances.iter().find(|c| c.mask_id == mask_id)
    }
}

fn has_depth(z: f32) -> bool {
    z.is_finite() && z > 0.0
}

/// `mask` dilated by a (2r+1)² square ([`crate::vision::dilate`]).
fn dilate_box(mask: &[bool], w: usize, h: usize, r: usize) -> Result<Vec<bool>, MoprError> {
    let image = Image::from_vec(w, h, 1, mask.iter().map(|&m| u8::from(m)).collect())?;
    let se = StructuringElement::rect(2 * r + 1, 2 * r + 1)?;
    Ok(dilate(&image, &se, 1).data().iter().map(|&v| v > 0).collect())
}

/// Pixel count and bounding box of one mask.
#[derive(Debug, Clone, Copy)]
struct Area {
    count: usize,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Default for Area {
    fn default() -> Self {
        Self { count: 0, x0: usize::MAX, y0: usize::MAX, x1: 0, y1: 0 }
    }
}

impl Area {
    fn add(&mut self, x: usize, y: usize) {
        self.count += 1;
        self.x0 = self.x0.min(x);
        self.y0 = self.y0.min(y);
        self.x1 = self.x1.max(x);
        self.y1 = self.y1.max(y);
    }
}

/// IoU of masks `a` (in `new`) and `b` (in `old`) with a boundary tolerance of `r` px: a
/// pixel of one mask agrees when the other mask has a pixel within `r` (Chebyshev). With
/// D = (|A ∩ D_r(B)| + |B ∩ D_r(A)|) / (|A| + |B|), the value is D / (2 − D), which is the
/// plain IoU for `r` = 0.
#[allow(clippy::too_many_arguments)]
fn tolerant_iou(
    new: &[InstanceId],
    a: InstanceId,
    area_a: &Area,
    old: &[InstanceId],
    b: InstanceId,
    area_b: &Area,
    (w, h): (usize, usize),
    r: usize,
) -> Result<f64, MoprError> {
    let x0 = area_a.x0.min(area_b.x0).saturating_sub(r);
    let y0 = area_a.y0.min(area_b.y0).saturating_sub(r);
    let x1 = (area_a.x1.max(area_b.x1) + r).min(w - 1);
    let y1 = (area_a.y1.max(area_b.y1) + r).min(h - 1);
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let local = |map: &[InstanceId], id: InstanceId| -> Vec<bool> {
        let mut m = vec![false; bw * bh];
        for y in 0..bh {
            for x in 0..bw {
                m[y * bw + x] = map[(y0 + y) * w + x0 + x] == id;
            }
        }
        m
    };
    let (ma, mb) = (local(new, a), local(old, b));
    let (da, db) = (dilate_box(&ma, bw, bh, r)?, dilate_box(&mb, bw, bh, r)?);
    let agree = ma.iter().zip(&db).filter(|(p, q)| **p && **q).count()
        + mb.iter().zip(&da).filter(|(p, q)| **p && **q).count();
    let total = area_a.count + area_b.count;
    if total == 0 {
        return Ok(0.0);
    }
    let dice = agree as f64 / total as f64;
    Ok(dice / (2.0 - dice))
}

/// Steps 1–4 of the module docs on the pixels (the pair neighbourhood of step 4 needs the
/// prepared scene, [`reason_incremental`] adds it); `fallback` is set by the camera check.
///
/// # Errors
/// [`MoprError::BadFrame`] for buffers that do not match the intrinsics.
pub fn detect_changes(
    previous: &PreviousFrame<'_>,
    frame: &MoprFrame<'_>,
    inc: &IncrementalParams,
) -> Result<ChangeReport, MoprError> {
    let k = frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut report = ChangeReport {
        instances: Vec::new(),
        removed: Vec::new(),
        background_shift_m: None,
        image_shift: None,
        fallback: None,
    };
    if previous.intrinsics != k {
        report.fallback = Some(Fallback::IntrinsicsChanged);
        return Ok(report);
    }
    for (what, len) in [
        ("masks", frame.masks.len()),
        ("depth_m", frame.depth_m.len()),
        ("previous masks", previous.masks.len()),
        ("previous depth_m", previous.depth_m.len()),
    ] {
        if len != w * h {
            return Err(MoprError::BadFrame(format!(
                "{what} has {len} entries, expected {} for {w}x{h}",
                w * h
            )));
        }
    }
    // Areas, overlaps and the background.
    let mut new_area: BTreeMap<InstanceId, Area> = BTreeMap::new();
    let mut old_area: BTreeMap<InstanceId, Area> = BTreeMap::new();
    let mut overlap: BTreeMap<(InstanceId, InstanceId), usize> = BTreeMap::new();
    let mut background = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let (a, b) = (frame.masks[p], previous.masks[p]);
            if a != NO_INSTANCE {
                new_area.entry(a).or_default().add(x, y);
            }
            if b != NO_INSTANCE {
                old_area.entry(b).or_default().add(x, y);
            }
            if a != NO_INSTANCE && b != NO_INSTANCE {
                *overlap.entry((a, b)).or_default() += 1;
            } else if a == NO_INSTANCE
                && b == NO_INSTANCE
                && x % BACKGROUND_STRIDE_PX == 0
                && y % BACKGROUND_STRIDE_PX == 0
            {
                let (za, zb) = (frame.depth_m[p], previous.depth_m[p]);
                if has_depth(za) && has_depth(zb) {
                    background.push(za - zb);
                }
            }
        }
    }
    // Best previous mask per new mask.
    let mut best: BTreeMap<InstanceId, (InstanceId, f64)> = BTreeMap::new();
    for (&(a, b), &inter) in &overlap {
        let union = new_area[&a].count + old_area[&b].count - inter;
        let iou = inter as f64 / union.max(1) as f64;
        let e = best.entry(a).or_insert((b, iou));
        if iou > e.1 {
            *e = (b, iou);
        }
    }
    // Depth shift inside each matched pair.
    let mut shifts: BTreeMap<InstanceId, Vec<f32>> = BTreeMap::new();
    for p in 0..w * h {
        let a = frame.masks[p];
        if a == NO_INSTANCE {
            continue;
        }
        if let Some(&(b, _)) = best.get(&a) {
            let (za, zb) = (frame.depth_m[p], previous.depth_m[p]);
            if previous.masks[p] == b && has_depth(za) && has_depth(zb) {
                shifts.entry(a).or_default().push(za - zb);
            }
        }
    }
    for (&id, area) in &new_area {
        let (previous_mask_id, iou) = match best.get(&id) {
            Some(&(b, _)) => {
                let u = tolerant_iou(
                    frame.masks,
                    id,
                    area,
                    previous.masks,
                    b,
                    &old_area[&b],
                    (w, h),
                    inc.boundary_tolerance_px,
                )?;
                (Some(b), u)
            }
            None => (None, 0.0),
        };
        let depth_shift_m =
            shifts.remove(&id).filter(|v| v.len() >= MIN_SHARED_DEPTH_PX).and_then(median);
        let still = depth_shift_m.is_some_and(|s| s.abs() <= inc.depth_tolerance_m);
        let change = match previous_mask_id {
            None => Change::New,
            Some(_) if still && iou >= inc.keep_mask_iou => Change::Unchanged,
            Some(_) if still && iou >= inc.warm_mask_iou => Change::Reshaped,
            Some(_) => Change::Moved,
        };
        report.instances.push(InstanceChange {
            mask_id: id,
            previous_mask_id,
            iou,
            depth_shift_m,
            change,
        });
    }
    let matched: Vec<InstanceId> = best.values().map(|&(b, _)| b).collect();
    report.removed = old_area.keys().copied().filter(|b| !matched.contains(b)).collect();
    // The camera check.
    report.background_shift_m = median(background.clone());
    report.image_shift =
        image_shift(previous.masks, frame.masks, &report.removed, (w, h), inc.shift_search_px)?;
    if background.len() < inc.min_background_px.div_ceil(BACKGROUND_STRIDE_PX.pow(2)) {
        report.fallback = Some(Fallback::TooLittleBackground { pixels: background.len() });
    } else if let Some(s) =
        report.background_shift_m.filter(|&s| s.abs() > inc.camera_depth_tolerance_m)
    {
        report.fallback = Some(Fallback::CameraMovedDepth { shift_m: s });
    } else if let Some(s) = report
        .image_shift
        .filter(|s| s.length_px() > inc.camera_shift_px && s.gain_z() >= inc.camera_shift_min_z)
    {
        report.fallback = Some(Fallback::CameraMovedImage { dx_px: s.dx_px, dy_px: s.dy_px });
    }
    // Neighbours of the removed masks.
    if !report.removed.is_empty() {
        let removed: Vec<bool> =
            previous.masks.iter().map(|b| report.removed.contains(b)).collect();
        let near = dilate_box(&removed, w, h, inc.neighbour_margin_px)?;
        let mut touching: Vec<InstanceId> = frame
            .masks
            .iter()
            .zip(&near)
            .filter(|(a, n)| **n && **a != NO_INSTANCE)
            .map(|(a, _)| *a)
            .collect();
        touching.sort_unstable();
        touching.dedup();
        for c in &mut report.instances {
            if c.change == Change::Unchanged && touching.binary_search(&c.mask_id).is_ok() {
                c.change = Change::NextToChange;
            }
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilate_box_grows_by_the_radius() {
        let (w, h) = (9, 7);
        let mut m = vec![false; w * h];
        m[3 * w + 4] = true;
        let d = dilate_box(&m, w, h, 2).unwrap();
        for y in 0..h {
            for x in 0..w {
                let inside = (2..=6).contains(&x) && (1..=5).contains(&y);
                assert_eq!(d[y * w + x], inside, "({x}, {y})");
            }
        }
    }
}
