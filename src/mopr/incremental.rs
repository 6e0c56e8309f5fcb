//! Incremental MoPR (DESIGN §5.5, issue #14): the next frame of the same tote, reasoned from
//! the previous frame's result so that only what a pick changed is reasoned again.
//!
//! ```text
//! 1. camera check      intrinsics equal; the background (no mask in either frame) at the
//!                      same depth; the mask edges line up unshifted (no
//!                      shift > 2 px that clearly improves them,
//!                      [`super::image_shift`])                            — else full run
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
//!                      score is Doubtful — each only while it has been re-checked so, with
//!                      nothing changed near it, fewer than unposed_retries / doubtful_
//!                      rescores (1) updates in a row (ObjectTrace::rechecks); after that
//!                      it stays Unchanged (kept) until it or a neighbour changes
//! 5. fall back         when more than the given fraction of instances changed (the change
//!                      detection is unsure) — full run
//! 6. solve             the outer loop (steps 1–9, [`super::reason::solve`]) over the whole
//!                      tote: Unchanged objects are kept (not run, their T' constrains the
//!                      others, their result is returned untouched); NextToChange,
//!                      Reshaped, NoPoseBefore and Doubtful are refined from their previous
//!                      candidates ({T*} not re-drawn, fewer CEM rounds; a refinement of a
//!                      NextToChange or Reshaped one that keeps no candidate escalates to
//!                      step 3 and the full CEM, one of a NoPoseBefore or Doubtful one keeps
//!                      its previous result, escalate_unchanged); Moved re-run step 3 with
//!                      the previous T' as incumbent; New run from scratch; p(u) starts
//!                      from the previous frame's where both objects were matched
//! ```
//!
//! Every fall-back is a full [`super::reason`] run whose diagnostics say
//! [`ReasoningMode::IncrementalFallback`] and why (in the note); an incremental run says
//! [`ReasoningMode::Incremental`] and counts its instances by change ([`ChangeCounts`]).
//!
//! Why these checks: a pick removes one part, and its neighbours may re-settle by a
//! fraction of a millimetre; the masks of the parts that did not move stay where they were
//! up to the segmenter's boundary noise. A camera that moved shifts every mask and the
//! background's depth at once, so the alignment of all the mask edges and the background
//! sees it, where a per-instance test would call everything "moved" and still trust the
//! matches.

use std::time::Instant;

pub use super::changes::{detect_changes, Change, ChangeReport, Fallback, InstanceChange};
pub use super::image_shift::{ImageShift, DEFAULT_MIN_SHIFT_Z, DEFAULT_SHIFT_SEARCH_PX};
use super::occlusion::OcclusionLatents;
use super::reason::{solve, KeptObject, KeptReport, MoprOutput, ObjectStart, Plan, WarmObject};
use super::scene::{MoprFrame, Scene};
use super::{reason, MoprError, MoprParams, PartModel};
use crate::geometry::{InstanceId, Intrinsics};
use crate::results::{NoPoseReason, ReasoningMode};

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
/// Largest image shift of a camera that did not move, px: the length of the shift that best
/// lines up the two frames' mask edges ([`super::image_shift`]; a fixed camera gave 0–2 px
/// on the tune sequences, a 2 px shift is about 1.4 mm at the tote).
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
/// Default of [`IncrementalParams::unposed_retries`]. Without a retry, an instance that one
/// frame's noise left without a pose would stay unposed while it lies still (2.8 recall
/// points on the 30-sequence benchmark). A retry of an instance whose mask, depth and
/// neighbours did not change differs from the try before only by the new frame's sensor
/// noise (same mask, same seeds, same neighbours), so after one that failed the next
/// frames are more of the same; it is tried again as soon as something near it changes
/// (then it is [`Change::NextToChange`], [`Change::Reshaped`] or [`Change::Moved`]).
pub const DEFAULT_UNPOSED_RETRIES: u32 = 1;
/// Default of [`IncrementalParams::doubtful_rescores`]: as for [`DEFAULT_UNPOSED_RETRIES`], a
/// re-score of a low-scored pose whose mask, depth and neighbours did not change differs from
/// the one before only by the frame's noise; one re-score gives a wrong low-scored pose its
/// second draw, and it is re-scored again as soon as something near it changes.
pub const DEFAULT_DOUBTFUL_RESCORES: u32 = 1;
/// Default of [`IncrementalParams::escalate_unchanged`]: a refinement of an instance whose
/// mask, depth and neighbours did not change ([`Change::NoPoseBefore`], [`Change::Doubtful`])
/// that keeps no candidate keeps its previous result instead of running LINE-2D and the full
/// CEM again: nothing a fresh localisation could see has changed. On the tune sequences
/// (seed 500) these escalations took 30 % of an update's CPU time.
pub const DEFAULT_ESCALATE_UNCHANGED: bool = false;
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
    /// Search radius of the image shift, px; [`super::image_shift::DEFAULT_SHIFT_SEARCH_PX`].
    pub shift_search_px: usize,
    /// Smallest [`ImageShift::gain_z`] of a shift longer than [`Self::camera_shift_px`] that
    /// is taken for a camera move; [`super::image_shift::DEFAULT_MIN_SHIFT_Z`].
    pub camera_shift_min_z: f64,
    /// [`DEFAULT_MIN_BACKGROUND_PX`].
    pub min_background_px: usize,
    /// [`DEFAULT_MAX_CHANGED_FRACTION`].
    pub max_changed_fraction: f64,
    /// [`DEFAULT_NEIGHBOUR_MARGIN_PX`].
    pub neighbour_margin_px: usize,
    /// [`DEFAULT_BOUNDARY_TOLERANCE_PX`].
    pub boundary_tolerance_px: usize,
    /// How many updates in a row an unchanged instance the previous frame could not pose is
    /// reasoned again ([`Change::NoPoseBefore`]; 0: never); default
    /// [`DEFAULT_UNPOSED_RETRIES`]. The count ([`super::reason::ObjectTrace::rechecks`])
    /// restarts when the instance or something near it changes.
    pub unposed_retries: u32,
    /// How many updates in a row an unchanged instance whose pose scored below
    /// [`Self::keep_min_score`] is re-scored ([`Change::Doubtful`]; 0: never, `u32::MAX`:
    /// every update); default [`DEFAULT_DOUBTFUL_RESCORES`]. The same count as
    /// [`Self::unposed_retries`].
    pub doubtful_rescores: u32,
    /// Whether a refinement of an unchanged instance ([`Change::NoPoseBefore`],
    /// [`Change::Doubtful`]) that keeps no candidate escalates to LINE-2D and the full CEM;
    /// default [`DEFAULT_ESCALATE_UNCHANGED`]. Refinements of changed ones always do.
    pub escalate_unchanged: bool,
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
            shift_search_px: DEFAULT_SHIFT_SEARCH_PX,
            camera_shift_min_z: DEFAULT_MIN_SHIFT_Z,
            min_background_px: DEFAULT_MIN_BACKGROUND_PX,
            max_changed_fraction: DEFAULT_MAX_CHANGED_FRACTION,
            neighbour_margin_px: DEFAULT_NEIGHBOUR_MARGIN_PX,
            boundary_tolerance_px: DEFAULT_BOUNDARY_TOLERANCE_PX,
            unposed_retries: DEFAULT_UNPOSED_RETRIES,
            doubtful_rescores: DEFAULT_DOUBTFUL_RESCORES,
            escalate_unchanged: DEFAULT_ESCALATE_UNCHANGED,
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
            ("camera_shift_min_z", self.camera_shift_min_z),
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

/// An incremental run's result and what it found changed.
#[derive(Debug, Clone)]
pub struct IncrementalOutput {
    /// The result (its diagnostics say incremental or fallback).
    pub output: MoprOutput,
    /// The change detection.
    pub changes: ChangeReport,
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
fn start_of(
    change: Option<&InstanceChange>,
    previous: &PreviousFrame<'_>,
    inc: &IncrementalParams,
) -> ObjectStart {
    let Some((change, mask)) = change.and_then(|c| Some((c.change, c.previous_mask_id?))) else {
        return ObjectStart::Fresh;
    };
    let Some(trace) = previous.output.objects.iter().find(|t| t.mask_id == mask) else {
        return ObjectStart::Fresh;
    };
    let results = &previous.output.results;
    let still_around = matches!(change, Change::NoPoseBefore | Change::Doubtful);
    let warm = |relocalize: bool| match trace.part {
        Some(part) if !trace.candidates.is_empty() => ObjectStart::Warm(WarmObject {
            part,
            candidates: trace.candidates.clone(),
            hypotheses: trace.hypotheses.clone(),
            relocalize,
            escalate: inc.escalate_unchanged || !still_around,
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

/// Step 4's verdicts on the instances still [`Change::Unchanged`] that need the previous
/// result: in a neighbouring pair with a changed instance (`next_to`) → NextToChange; the
/// previous frame could not pose it (low score, every candidate rejected) and it has been
/// re-checked fewer than [`IncrementalParams::unposed_retries`] times in a row →
/// NoPoseBefore; its previous pose scored below the keep score and it has been re-checked
/// fewer than [`IncrementalParams::doubtful_rescores`] times in a row → Doubtful.
fn classify_unchanged(
    changes: &mut ChangeReport,
    next_to: &[InstanceId],
    previous: &MoprOutput,
    inc: &IncrementalParams,
) {
    for c in &mut changes.instances {
        if c.change != Change::Unchanged {
            continue;
        }
        let Some(was) = c.previous_mask_id else { continue };
        if next_to.contains(&c.mask_id) {
            c.change = Change::NextToChange;
            continue;
        }
        let unposed = previous.results.unposed.iter().any(|u| {
            u.mask_id == was
                && matches!(u.reason, NoPoseReason::LowScore | NoPoseReason::AllCandidatesRejected)
        });
        let rechecks = previous.objects.iter().find(|t| t.mask_id == was).map_or(0, |t| t.rechecks);
        if unposed && rechecks < inc.unposed_retries {
            c.change = Change::NoPoseBefore;
        }
        let doubtful = previous
            .results
            .objects
            .iter()
            .any(|o| o.mask_id == Some(was) && o.score < inc.keep_min_score);
        if doubtful && rechecks < inc.doubtful_rescores {
            c.change = Change::Doubtful;
        }
    }
}

/// [`super::reason::ObjectTrace::rechecks`] of each instance of `output`: one more than
/// before for a re-checked ([`Change::NoPoseBefore`], [`Change::Doubtful`]) instance that is
/// still unposed or below the keep score, as before for an unchanged one kept so, else 0 (it
/// changed, or has a pose that scored at least the keep score).
fn count_rechecks(
    changes: &ChangeReport,
    previous: &MoprOutput,
    inc: &IncrementalParams,
    output: &mut MoprOutput,
) {
    for t in &mut output.objects {
        let Some(c) = changes.change_of(t.mask_id) else { continue };
        let before = c
            .previous_mask_id
            .and_then(|m| previous.objects.iter().find(|p| p.mask_id == m))
            .map_or(0, |p| p.rechecks);
        let unsettled = output.results.unposed.iter().any(|u| u.mask_id == t.mask_id)
            || output
                .results
                .objects
                .iter()
                .any(|o| o.mask_id == Some(t.mask_id) && o.score < inc.keep_min_score);
        t.rechecks = match c.change {
            Change::NoPoseBefore | Change::Doubtful if unsettled => before.saturating_add(1),
            Change::Unchanged if unsettled => before,
            _ => 0,
        };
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
    classify_unchanged(&mut changes, &next_to, previous.output, inc);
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
    let starts: Vec<ObjectStart> = (0..n)
        .map(|i| start_of(changes.change_of(scene.instances[i].mask_id), previous, inc))
        .collect();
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
    count_rechecks(&changes, previous.output, inc, &mut output);
    let mut counts = changes.counts();
    counts.escalated = output.objects.iter().filter(|t| t.escalated).count() as u32;
    if let Some(d) = output.results.diagnostics.as_mut() {
        d.mode = ReasoningMode::Incremental;
        d.note = format!(
            "incremental: {} kept, {} refined ({} unposed retried, {} re-scored, {} escalated), {} re-localised, {} new; {} previous instance(s) removed",
            counts.kept,
            counts.refined,
            counts.retried,
            counts.rescored,
            counts.escalated,
            counts.relocalized,
            counts.new,
            counts.removed
        );
        d.changes = Some(counts);
    }
    Ok(IncrementalOutput { output, changes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_validate() {
        assert!(IncrementalParams::default().validate().is_ok());
        let bad = IncrementalParams { warm_mask_iou: 0.95, ..IncrementalParams::default() };
        assert!(bad.validate().is_err());
        let bad = IncrementalParams { outer_iterations: 0, ..IncrementalParams::default() };
        assert!(bad.validate().is_err());
    }

    use super::super::reason::ObjectTrace;
    use crate::results::{ObjectPose, PoseResults, PoseSource, UnposedInstance};
    use nalgebra::Isometry3;

    /// Instance 1 of the new frame, previous mask 7, mask and depth unchanged.
    fn one_unchanged() -> ChangeReport {
        ChangeReport {
            instances: vec![InstanceChange {
                mask_id: 1,
                previous_mask_id: Some(7),
                iou: 1.0,
                depth_shift_m: Some(0.0),
                change: Change::Unchanged,
            }],
            removed: Vec::new(),
            background_shift_m: Some(0.0),
            image_shift: None,
            fallback: None,
        }
    }

    fn trace(mask_id: InstanceId, rechecks: u32) -> ObjectTrace {
        ObjectTrace {
            mask_id,
            part: None,
            hypotheses: Vec::new(),
            candidates: Vec::new(),
            evaluated: 0,
            passed: 0,
            escalated: false,
            rechecks,
        }
    }

    fn output(
        objects: Vec<ObjectPose>,
        unposed: Vec<UnposedInstance>,
        traces: Vec<ObjectTrace>,
    ) -> MoprOutput {
        let mut results = PoseResults::new(objects);
        results.unposed = unposed;
        MoprOutput {
            results,
            timings: super::super::Timings::default(),
            occlusion_history: Vec::new(),
            objects: traces,
        }
    }

    /// Mask `mask_id` without a pose: every candidate was rejected.
    fn unposed(mask_id: InstanceId) -> UnposedInstance {
        UnposedInstance {
            mask_id,
            reason: NoPoseReason::AllCandidatesRejected,
            detail: String::new(),
        }
    }

    fn pose(mask_id: InstanceId, score: f64) -> ObjectPose {
        let mut o = ObjectPose::new(1, &Isometry3::identity(), score, PoseSource::Mopr);
        o.mask_id = Some(mask_id);
        o
    }

    fn verdict(previous: &MoprOutput, next_to: &[InstanceId]) -> Change {
        let mut changes = one_unchanged();
        classify_unchanged(&mut changes, next_to, previous, &IncrementalParams::default());
        changes.instances[0].change
    }

    #[test]
    fn an_unchanged_unposed_instance_is_retried_once_and_again_after_a_change_near_it() {
        // Unposed before, never retried: retried.
        let first = output(Vec::new(), vec![unposed(7)], vec![trace(7, 0)]);
        assert_eq!(verdict(&first, &[]), Change::NoPoseBefore);
        // It stays unposed: its count goes up, and the next unchanged update keeps it.
        let mut changes = one_unchanged();
        changes.instances[0].change = Change::NoPoseBefore;
        let mut out = output(Vec::new(), vec![unposed(1)], vec![trace(1, 0)]);
        count_rechecks(&changes, &first, &IncrementalParams::default(), &mut out);
        assert_eq!(out.objects[0].rechecks, 1);
        let retried = output(Vec::new(), vec![unposed(7)], vec![trace(7, 1)]);
        assert_eq!(verdict(&retried, &[]), Change::Unchanged);
        // Kept unposed, the count carries over.
        let mut out = output(Vec::new(), vec![unposed(1)], vec![trace(1, 0)]);
        count_rechecks(&one_unchanged(), &retried, &IncrementalParams::default(), &mut out);
        assert_eq!(out.objects[0].rechecks, 1);
        // A neighbour changed: reasoned again, and the count restarts.
        assert_eq!(verdict(&retried, &[1]), Change::NextToChange);
        let mut changes = one_unchanged();
        changes.instances[0].change = Change::NextToChange;
        let mut out = output(Vec::new(), vec![unposed(1)], vec![trace(1, 0)]);
        count_rechecks(&changes, &retried, &IncrementalParams::default(), &mut out);
        assert_eq!(out.objects[0].rechecks, 0);
        // Without retries it is never tried again while unchanged.
        let mut changes = one_unchanged();
        let none = IncrementalParams { unposed_retries: 0, ..IncrementalParams::default() };
        classify_unchanged(&mut changes, &[], &first, &none);
        assert_eq!(changes.instances[0].change, Change::Unchanged);
    }

    #[test]
    fn a_low_scored_unchanged_pose_is_rescored_once() {
        let first = output(vec![pose(7, 0.3)], Vec::new(), vec![trace(7, 0)]);
        assert_eq!(verdict(&first, &[]), Change::Doubtful);
        let rescored = output(vec![pose(7, 0.3)], Vec::new(), vec![trace(7, 1)]);
        assert_eq!(verdict(&rescored, &[]), Change::Unchanged);
        assert_eq!(verdict(&rescored, &[1]), Change::NextToChange);
        // A pose at the keep score is kept, whatever its count.
        let good = output(vec![pose(7, 0.9)], Vec::new(), vec![trace(7, 0)]);
        assert_eq!(verdict(&good, &[]), Change::Unchanged);
        // Re-scored to at least the keep score: the count restarts.
        let mut changes = one_unchanged();
        changes.instances[0].change = Change::Doubtful;
        let mut out = output(vec![pose(1, 0.8)], Vec::new(), vec![trace(1, 0)]);
        count_rechecks(&changes, &first, &IncrementalParams::default(), &mut out);
        assert_eq!(out.objects[0].rechecks, 0);
    }
}
