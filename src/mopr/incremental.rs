//! Incremental MoPR (DESIGN §5.5, issue #14): the next frame of the same tote, reasoned from
//! the previous frame's result so that only what a pick changed is reasoned again.
//!
//! ```text
//! 1. camera check      intrinsics equal; the background (no mask in either frame) at the
//!                      same depth; unchanged masks where they were        — else full run
//! 2. match masks       each new mask ↔ the previous mask of highest IoU; the depth shift
//!                      inside = median Δz (signed) over the pixels of both with depth
//!                      in both
//! 3. classify          Unchanged: IoU ≥ 0.9 and shift ≤ tolerance
//!                      Reshaped:  IoU ≥ warm IoU and shift ≤ tolerance (e.g. the part
//!                                 under the picked one, now less occluded)
//!                      Moved:     a larger shift, or a lower IoU
//!                      New:       no overlapping previous mask
//!                      previous masks nobody matches are Removed
//! 4. neighbours        an Unchanged instance within the margin of a Removed mask, or in a
//!                      neighbouring pair (O_s ≠ ∅) with a changed one, is NextToChange;
//!                      one the previous frame could not pose (low score, every candidate
//!                      rejected) is NoPoseBefore, one whose pose scored below the keep
//!                      score is Doubtful
//! 5. fall back         when more than the given fraction of instances changed (the change
//!                      detection is unsure) — full run
//! 6. solve             the outer loop (steps 1–9, [`super::reason::solve`]) over the whole
//!                      tote: Unchanged objects are kept (not run, their T' constrains the
//!                      others, their result is returned untouched); NextToChange,
//!                      Reshaped, NoPoseBefore and Doubtful are refined from their previous
//!                      candidates ({T*} not re-drawn, fewer CEM rounds; a refinement that
//!                      keeps no candidate escalates to step 3 and the full CEM); Moved
//!                      re-run step 3 with the previous
//!                      T' as incumbent; New run from scratch; p(u) starts from the previous
//!                      frame's where both objects were matched
//! ```
//!
//! Every fall-back is a full [`super::reason`] run whose diagnostics say
//! [`ReasoningMode::IncrementalFallback`] and why (in the note); an incremental run says
//! [`ReasoningMode::Incremental`] and counts its instances by change ([`ChangeCounts`]).
//!
//! Why these checks: a pick removes one part, and its neighbours may re-settle by a
//! fraction of a millimetre; the masks of the parts that did not move stay where they were
//! up to the segmenter's boundary noise. A camera that moved shifts every mask and the
//! background's depth at once, so the median over the matched masks and the background
//! sees it, where a per-instance test would call everything "moved" and still trust the
//! matches.

use std::collections::BTreeMap;
use std::time::Instant;

use super::occlusion::OcclusionLatents;
use super::reason::{solve, KeptObject, KeptReport, MoprOutput, ObjectStart, Plan, WarmObject};
use super::scene::{median, MoprFrame, Scene};
use super::{reason, MoprError, MoprParams, PartModel};
use crate::geometry::{InstanceId, Intrinsics, NO_INSTANCE};
use crate::results::{ChangeCounts, NoPoseReason, ReasoningMode};
use crate::vision::{dilate, Image, StructuringElement};

/// DESIGN §5.5 / issue #14: a mask whose IoU with its previous one is at least this (and
/// whose depth did not move) keeps T'.
pub const DEFAULT_KEEP_MASK_IOU: f64 = 0.9;
/// Below [`DEFAULT_KEEP_MASK_IOU`] but at least this IoU, an instance whose depth did not
/// move is refined from its previous candidates rather than re-localised: the part under a
/// picked one gains visible area, its pose does not change.
pub const DEFAULT_WARM_MASK_IOU: f64 = 0.5;
/// Largest |median Δz| over a mask's pixels (with depth in both frames) of a part that did
/// not move, m. The median of the signed difference, not of |Δz|: two frames of a still
/// metal part differ by the sensor noise twice over, and on the simulated D415 depth (1 mm
/// steps) the median |Δz| of a still part was 2–3 mm, while the signed median stays at 0 or
/// ±1 mm; a part that settled deeper or rose shifts it by its motion.
pub const DEFAULT_DEPTH_TOLERANCE_M: f64 = 0.002;
/// Largest |median Δz| of the background (pixels outside every mask in both frames) of a
/// camera that did not move, m.
pub const DEFAULT_CAMERA_DEPTH_TOLERANCE_M: f64 = 0.002;
/// Largest image shift of a camera that did not move, px: the length of the component-wise
/// median of the centroid offsets of the masks matched with at least the warm IoU.
pub const DEFAULT_CAMERA_SHIFT_PX: f64 = 2.0;
/// Fewest background pixels with depth in both frames for the camera check.
pub const DEFAULT_MIN_BACKGROUND_PX: usize = 2000;
/// More moved or new instances than this fraction, and the run falls back.
pub const DEFAULT_MAX_CHANGED_FRACTION: f64 = 0.5;
/// Instances within this distance of a removed mask are its neighbours, px (the 10 px of
/// the extended boundary E_s, paper §III-B-1).
pub const DEFAULT_NEIGHBOUR_MARGIN_PX: usize = 10;
/// Boundary tolerance of the mask IoU, px ([`tolerant_iou`]): a segmenter's boundary
/// wanders by a pixel or two between two frames of a still part (the simulator's degraded
/// masks by up to 2 px each, so two frames by up to 4), and on a part 60–100 px across that
/// alone takes the plain IoU of a still part to about 0.8.
pub const DEFAULT_BOUNDARY_TOLERANCE_PX: usize = 3;
/// Default of [`IncrementalParams::retry_unposed`]: without it, an instance that one frame's
/// noise left without a pose would stay unposed while it lies still.
pub const DEFAULT_RETRY_UNPOSED: bool = true;
/// Default of [`IncrementalParams::keep_min_score`]. A full run re-draws every pose from a
/// new frame's noise, and the poses that flip from one frame to the next are the low-scored
/// ones; kept, a wrong low-scored pose would stay wrong for the rest of the sequence.
pub const DEFAULT_KEEP_MIN_SCORE: f64 = 0.5;
/// Outer iterations of an incremental run: the kept objects are already at their fixed
/// point, and on 4 pick sequences (seed 500, 24 updates, not the benchmark's) 1 and 2 gave
/// the same poses.
pub const DEFAULT_OUTER_ITERATIONS: usize = 1;
/// CEM rounds of a refined (not moved) object: 1 re-refines and re-scores its previous
/// candidates in the new frame; on the same 4 sequences 2 rounds gave the same poses.
pub const DEFAULT_WARM_CEM_ITERATIONS: usize = 1;
/// Fewest pixels with depth in both frames for a mask's depth shift; fewer and the shift is
/// unknown, so the instance counts as moved.
pub const MIN_SHARED_DEPTH_PX: usize = 30;
/// Background pixels are sampled on this grid for the camera check.
const BACKGROUND_STRIDE_PX: usize = 2;

/// The thresholds of the change detection and the budget of the re-reasoning.
#[derive(Debug, Clone, PartialEq)]
pub struct IncrementalParams {
    /// [`DEFAULT_KEEP_MASK_IOU`].
    pub keep_mask_iou: f64,
    /// [`DEFAULT_WARM_MASK_IOU`].
    pub warm_mask_iou: f64,
    /// [`DEFAULT_DEPTH_TOLERANCE_M`].
    pub depth_tolerance_m: f64,
    /// [`DEFAULT_CAMERA_DEPTH_TOLERANCE_M`].
    pub camera_depth_tolerance_m: f64,
    /// [`DEFAULT_CAMERA_SHIFT_PX`].
    pub camera_shift_px: f64,
    /// [`DEFAULT_MIN_BACKGROUND_PX`].
    pub min_background_px: usize,
    /// [`DEFAULT_MAX_CHANGED_FRACTION`].
    pub max_changed_fraction: f64,
    /// [`DEFAULT_NEIGHBOUR_MARGIN_PX`].
    pub neighbour_margin_px: usize,
    /// [`DEFAULT_BOUNDARY_TOLERANCE_PX`].
    pub boundary_tolerance_px: usize,
    /// Reason again about unchanged instances the previous frame could not pose
    /// ([`Change::NoPoseBefore`]); default [`DEFAULT_RETRY_UNPOSED`].
    pub retry_unposed: bool,
    /// An unchanged instance whose previous pose scored below this is re-scored in the new
    /// frame ([`Change::Doubtful`]) instead of kept; default [`DEFAULT_KEEP_MIN_SCORE`].
    pub keep_min_score: f64,
    /// [`DEFAULT_OUTER_ITERATIONS`].
    pub outer_iterations: usize,
    /// [`DEFAULT_WARM_CEM_ITERATIONS`].
    pub warm_cem_iterations: usize,
}

impl Default for IncrementalParams {
    fn default() -> Self {
        Self {
            keep_mask_iou: DEFAULT_KEEP_MASK_IOU,
            warm_mask_iou: DEFAULT_WARM_MASK_IOU,
            depth_tolerance_m: DEFAULT_DEPTH_TOLERANCE_M,
            camera_depth_tolerance_m: DEFAULT_CAMERA_DEPTH_TOLERANCE_M,
            camera_shift_px: DEFAULT_CAMERA_SHIFT_PX,
            min_background_px: DEFAULT_MIN_BACKGROUND_PX,
            max_changed_fraction: DEFAULT_MAX_CHANGED_FRACTION,
            neighbour_margin_px: DEFAULT_NEIGHBOUR_MARGIN_PX,
            boundary_tolerance_px: DEFAULT_BOUNDARY_TOLERANCE_PX,
            retry_unposed: DEFAULT_RETRY_UNPOSED,
            keep_min_score: DEFAULT_KEEP_MIN_SCORE,
            outer_iterations: DEFAULT_OUTER_ITERATIONS,
            warm_cem_iterations: DEFAULT_WARM_CEM_ITERATIONS,
        }
    }
}

impl IncrementalParams {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`MoprError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), MoprError> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(MoprError::InvalidParams { field, value, reason })
        };
        for (field, v) in [
            ("keep_min_score", self.keep_min_score),
            ("keep_mask_iou", self.keep_mask_iou),
            ("warm_mask_iou", self.warm_mask_iou),
            ("max_changed_fraction", self.max_changed_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, v.to_string(), "must be in [0, 1]");
            }
        }
        if self.warm_mask_iou > self.keep_mask_iou {
            return bad("warm_mask_iou", self.warm_mask_iou.to_string(), "must be ≤ keep_mask_iou");
        }
        for (field, v) in [
            ("depth_tolerance_m", self.depth_tolerance_m),
            ("camera_depth_tolerance_m", self.camera_depth_tolerance_m),
            ("camera_shift_px", self.camera_shift_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v.to_string(), "must be finite and ≥ 0");
            }
        }
        if self.outer_iterations == 0 || self.warm_cem_iterations == 0 {
            return bad(
                "outer_iterations / warm_cem_iterations",
                format!("{} / {}", self.outer_iterations, self.warm_cem_iterations),
                "must be at least 1",
            );
        }
        Ok(())
    }
}

/// The previous frame of the tote and what MoPR made of it.
#[derive(Debug, Clone, Copy)]
pub struct PreviousFrame<'a> {
    /// Its camera.
    pub intrinsics: Intrinsics,
    /// Its depth, m.
    pub depth_m: &'a [f32],
    /// Its instance-mask map.
    pub masks: &'a [InstanceId],
    /// Its result, from [`super::reason`] or [`reason_incremental`] with the same `parts`.
    pub output: &'a MoprOutput,
}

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
    /// The matched masks moved together.
    CameraMovedImage {
        /// Median centroid shift of the matched masks, px.
        shift_px: f64,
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
            Self::CameraMovedImage { shift_px } => write!(
                f,
                "the camera moved: the matched masks shifted by {shift_px:.1} px (median)"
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
    /// Median centroid shift of the matched masks, px.
    pub centroid_shift_px: Option<f64>,
    /// Set when the run fell back to a full one.
    pub fallback: Option<Fallback>,
}

impl ChangeReport {
    /// The counts for the diagnostics (a full fallback counts nothing as kept).
    pub fn counts(&self) -> ChangeCounts {
        let mut c = ChangeCounts { removed: self.removed.len() as u32, ..ChangeCounts::default() };
        for i in &self.instances {
            match i.change {
                Change::Unchanged => c.kept += 1,
                Change::NextToChange
                | Change::Reshaped
                | Change::NoPoseBefore
                | Change::Doubtful => c.refined += 1,
                Change::Moved => c.relocalized += 1,
                Change::New => c.new += 1,
            }
        }
        c
    }

    fn change_of(&self, mask_id: InstanceId) -> Option<&InstanceChange> {
        self.instances.iter().find(|c| c.mask_id == mask_id)
    }
}

/// An incremental run's result and what it found changed.
#[derive(Debug, Clone)]
pub struct IncrementalOutput {
    /// The result (its diagnostics say incremental or fallback).
    pub output: MoprOutput,
    /// The change detection.
    pub changes: ChangeReport,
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

/// Pixel count, centroid sums and bounding box of one mask.
#[derive(Debug, Clone, Copy)]
struct Area {
    count: usize,
    sum_x: f64,
    sum_y: f64,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Default for Area {
    fn default() -> Self {
        Self { count: 0, sum_x: 0.0, sum_y: 0.0, x0: usize::MAX, y0: usize::MAX, x1: 0, y1: 0 }
    }
}

impl Area {
    fn add(&mut self, x: usize, y: usize) {
        self.count += 1;
        self.sum_x += x as f64;
        self.sum_y += y as f64;
        self.x0 = self.x0.min(x);
        self.y0 = self.y0.min(y);
        self.x1 = self.x1.max(x);
        self.y1 = self.y1.max(y);
    }

    fn centroid(&self) -> (f64, f64) {
        let n = self.count.max(1) as f64;
        (self.sum_x / n, self.sum_y / n)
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
        centroid_shift_px: None,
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
    // Per matched mask the centroid offset; a camera move offsets them all the same way, a
    // segmenter's boundary noise in random directions, so the component-wise median is the
    // camera's image shift.
    let (mut centroid_dx, mut centroid_dy) = (Vec::new(), Vec::new());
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
        if let Some(b) = previous_mask_id.filter(|_| iou >= inc.warm_mask_iou) {
            let ((xa, ya), (xb, yb)) = (area.centroid(), old_area[&b].centroid());
            centroid_dx.push((xa - xb) as f32);
            centroid_dy.push((ya - yb) as f32);
        }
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
    report.centroid_shift_px =
        median(centroid_dx).zip(median(centroid_dy)).map(|(dx, dy)| dx.hypot(dy));
    if background.len() < inc.min_background_px.div_ceil(BACKGROUND_STRIDE_PX.pow(2)) {
        report.fallback = Some(Fallback::TooLittleBackground { pixels: background.len() });
    } else if let Some(s) =
        report.background_shift_m.filter(|&s| s.abs() > inc.camera_depth_tolerance_m)
    {
        report.fallback = Some(Fallback::CameraMovedDepth { shift_m: s });
    } else if let Some(s) = report.centroid_shift_px.filter(|&s| s > inc.camera_shift_px) {
        report.fallback = Some(Fallback::CameraMovedImage { shift_px: s });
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

fn fall_back(
    frame: &MoprFrame<'_>,
    parts: &[&PartModel],
    params: &MoprParams,
    mut changes: ChangeReport,
    fallback: Fallback,
    start: Instant,
) -> Result<IncrementalOutput, MoprError> {
    let mut output = reason(frame, parts, params)?;
    let note = format!("incremental run fell back to a full run: {fallback}");
    changes.fallback = Some(fallback);
    let total_seconds = start.elapsed().as_secs_f64();
    output.timings.total_seconds = total_seconds;
    if let Some(d) = output.results.diagnostics.as_mut() {
        d.mode = ReasoningMode::IncrementalFallback;
        d.note = note;
        d.total_seconds = total_seconds;
    }
    Ok(IncrementalOutput { output, changes })
}

/// How a classified instance enters the outer loop, from its previous instance's trace and
/// result.
fn start_of(change: Option<&InstanceChange>, previous: &PreviousFrame<'_>) -> ObjectStart {
    let Some((change, mask)) = change.and_then(|c| Some((c.change, c.previous_mask_id?))) else {
        return ObjectStart::Fresh;
    };
    let Some(trace) = previous.output.objects.iter().find(|t| t.mask_id == mask) else {
        return ObjectStart::Fresh;
    };
    let results = &previous.output.results;
    let warm = |relocalize: bool| match trace.part {
        Some(part) if !trace.candidates.is_empty() => ObjectStart::Warm(WarmObject {
            part,
            candidates: trace.candidates.clone(),
            hypotheses: trace.hypotheses.clone(),
            relocalize,
        }),
        _ => ObjectStart::Fresh,
    };
    match change {
        Change::Unchanged => {
            let pose = results.objects.iter().find(|o| o.mask_id == Some(mask));
            let unposed = results.unposed.iter().find(|u| u.mask_id == mask);
            let report = match (pose, unposed) {
                (Some(o), _) => KeptReport::Pose(Box::new(o.clone())),
                (None, Some(u)) => KeptReport::Unposed(u.clone()),
                (None, None) => return ObjectStart::Fresh,
            };
            ObjectStart::Kept(KeptObject {
                part: trace.part,
                candidates: trace.candidates.clone(),
                hypotheses: trace.hypotheses.clone(),
                report,
            })
        }
        Change::NextToChange | Change::Reshaped | Change::NoPoseBefore | Change::Doubtful => {
            warm(false)
        }
        Change::Moved => warm(true),
        Change::New => ObjectStart::Fresh,
    }
}

/// Incremental MoPR on `frame` from `previous` (module docs). `parts` must be the slice the
/// previous result was made with (part indices refer to it).
///
/// # Errors
/// Invalid parameters, buffers that do not match the intrinsics, and the errors of
/// [`super::reason`].
pub fn reason_incremental(
    previous: &PreviousFrame<'_>,
    frame: &MoprFrame<'_>,
    parts: &[&PartModel],
    params: &MoprParams,
    inc: &IncrementalParams,
) -> Result<IncrementalOutput, MoprError> {
    params.validate()?;
    inc.validate()?;
    let start = Instant::now();
    let mut changes = detect_changes(previous, frame, inc)?;
    if let Some(f) = changes.fallback.take() {
        return fall_back(frame, parts, params, changes, f, start);
    }
    if previous.output.objects.iter().any(|t| t.part.is_some_and(|p| p >= parts.len())) {
        return fall_back(frame, parts, params, changes, Fallback::OtherParts, start);
    }
    let scene = Scene::prepare(frame, parts, params)?;
    let prepare_seconds = start.elapsed().as_secs_f64();
    // Step 4: one ring of pair neighbours around the changed instances.
    let n = scene.instances.len();
    let change_at = |changes: &ChangeReport, i: usize| {
        changes.change_of(scene.instances[i].mask_id).map_or(Change::New, |c| c.change)
    };
    let first: Vec<Change> = (0..n).map(|i| change_at(&changes, i)).collect();
    let mut next_to: Vec<InstanceId> = Vec::new();
    for p in &scene.pairs {
        for (a, b) in [(p.i, p.j), (p.j, p.i)] {
            let changed = !matches!(first[b], Change::Unchanged | Change::NextToChange);
            if changed && first[a] == Change::Unchanged {
                next_to.push(scene.instances[a].mask_id);
            }
        }
    }
    for c in &mut changes.instances {
        if c.change == Change::Unchanged && next_to.contains(&c.mask_id) {
            c.change = Change::NextToChange;
        }
    }
    // Unchanged instances the previous frame could not pose are tried again.
    for c in &mut changes.instances {
        let unposed = previous.output.results.unposed.iter().find(|u| {
            Some(u.mask_id) == c.previous_mask_id
                && matches!(u.reason, NoPoseReason::LowScore | NoPoseReason::AllCandidatesRejected)
        });
        if inc.retry_unposed && c.change == Change::Unchanged && unposed.is_some() {
            c.change = Change::NoPoseBefore;
        }
        let doubtful = previous.output.results.objects.iter().any(|o| {
            o.mask_id.is_some() && o.mask_id == c.previous_mask_id && o.score < inc.keep_min_score
        });
        if c.change == Change::Unchanged && doubtful {
            c.change = Change::Doubtful;
        }
    }
    // Refined instances are what a pick is expected to change; moved and new ones are not.
    let total = changes.instances.len();
    let moved = changes
        .instances
        .iter()
        .filter(|c| matches!(c.change, Change::Moved | Change::New))
        .count();
    if total > 0 && moved as f64 > inc.max_changed_fraction * total as f64 {
        let f = Fallback::TooMuchChanged { changed: moved, total };
        return fall_back(frame, parts, params, changes, f, start);
    }
    let starts: Vec<ObjectStart> =
        (0..n).map(|i| start_of(changes.change_of(scene.instances[i].mask_id), previous)).collect();
    let mut latents = OcclusionLatents::new(scene.pairs.iter().map(|p| (p.i, p.j)));
    let old_of = |i: usize| changes.change_of(scene.instances[i].mask_id)?.previous_mask_id;
    let previous_latents = previous.output.occlusion_history.last();
    for p in &scene.pairs {
        let (Some(a), Some(b), Some(records)) = (old_of(p.i), old_of(p.j), previous_latents) else {
            continue;
        };
        if let Some(r) = records.iter().find(|r| (r.i, r.j) == (a, b) || (r.i, r.j) == (b, a)) {
            let p_ij = if (r.i, r.j) == (a, b) { r.p_occluded } else { 1.0 - r.p_occluded };
            latents.set_p_occluded(p.i, p.j, p_ij);
        }
    }
    let plan = Plan {
        starts,
        latents,
        outer_iterations: inc.outer_iterations,
        warm_cem_iterations: inc.warm_cem_iterations,
    };
    let mut output = solve(&scene, parts, params, plan, start, prepare_seconds)?;
    let counts = changes.counts();
    if let Some(d) = output.results.diagnostics.as_mut() {
        d.mode = ReasoningMode::Incremental;
        d.note = format!(
            "incremental: {} kept, {} refined, {} re-localised, {} new; {} previous instance(s) removed",
            counts.kept, counts.refined, counts.relocalized, counts.new, counts.removed
        );
        d.changes = Some(counts);
    }
    Ok(IncrementalOutput { output, changes })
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

    #[test]
    fn params_validate() {
        assert!(IncrementalParams::default().validate().is_ok());
        let bad = IncrementalParams { warm_mask_iou: 0.95, ..IncrementalParams::default() };
        assert!(bad.validate().is_err());
        let bad = IncrementalParams { outer_iterations: 0, ..IncrementalParams::default() };
        assert!(bad.validate().is_err());
    }
}
