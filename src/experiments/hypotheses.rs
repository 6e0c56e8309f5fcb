//! Recall of the LINE-2D pose hypotheses on simulated totes (issue #4; paper §III-B-1 Case 2,
//! DESIGN.md §5.1): how often the ground-truth rotation is among the top-K (K = 50)
//! hypotheses that seed MoPR, with and without the occlusion mask.
//!
//! Per simulated frame ([`SimFrame`]) and per GT instance with enough visible area:
//! 1. the instance's mask is taken from the *predicted* (degraded) segmentation (or the GT
//!    map, [`MaskSource`]): the predicted instance covering most of the GT instance's visible
//!    pixels; its bounding box is the ROI of Case 2 (the matcher adds
//!    [`HypothesisEvalParams::roi_margin_px`]);
//! 2. the occluded-boundary mask is O_s(i, j) ([`crate::vision::instance_boundaries`]) of the
//!    instance against every neighbour j, restricted to the pixels where i is *occluded*
//!    (u_ij = 1): a pixel of O_s(i, j) is occluded when a pixel of j next to it lies inside
//!    i's unoccluded silhouette ([`SimFrame::full_masks`]). This is the oracle occlusion state
//!    (MoPR estimates u_ij; the oracle bounds what the mask can give);
//! 3. occlusion-aware matching ([`crate::linemod::Detector::match_occlusion_aware`], through
//!    [`TemplateSet::hypotheses`]) over the ROI with that mask ("masked") and with an empty
//!    mask ("unmasked": the same search and scoring, no gradients removed);
//! 4. the top-K matches become poses (distance from the LC depth median), optionally ranked by
//!    [`rank_by_depth`]; a hypothesis is a *hit* when its rotation is within
//!    [`HypothesisEvalParams::hit_threshold_rad`] of GT modulo the part's symmetries
//!    ([`SymmetrySet::rotation_distance`]).
//!
//! [`summarize`] turns the per-instance outcomes into top-1 / top-10 / top-K hit rates, split
//! by visibility fraction.
//!
//! Measured with `glint eval-hypotheses --parts zigzag,hex_nut,dsub_connector --scenes 5
//! --seed 0` (123 instances, predicted masks): top-1 / top-10 / top-50 = 21 / 51 / 71 %
//! unmasked and 20 / 51 / 72 % masked (46 / 66 % at 1 / 10 after depth re-ranking), against
//! 7 / 28 / 56 % with the former template distances 0.45–0.65 m matched all at once
//! (`--distances 0.45,0.55,0.65 --scale-tolerance 0`). The default drops occlude little
//! (120 of the 123 instances are ≥ 90 % visible), so the mask's effect is within noise here.
//!
//! Denser piles: `glint eval-hypotheses --parts zigzag,hex_nut,dsub_connector --scenes 4
//! --seed 0 --instances 16-20 --spawn-fraction 0.1` (163 instances, 27 below 90 % visible,
//! 56 with a non-empty occluded-boundary mask; one dsub drop found no valid pile and was
//! skipped): top-1 / 10 / 50 = 17 / 40 / 57 % unmasked, 17 / 42 / 57 % masked; on the 56
//! occluded instances 5 / 9 / 18 % unmasked, 5 / 12 / 18 % masked (first hit earlier on 6,
//! later on 3, unchanged on 47). The oracle mask is small (median 21 px against templates
//! of 63 features), so it moves few matches; the low recall of occluded instances comes
//! from the missing silhouette part itself, not from the occluder's gradients.

use serde::Serialize;

use crate::geometry::SymmetrySet;
use crate::linemod::templates::{
    rank_by_depth, DepthCheckParams, HypothesisParams, PoseHypothesis, SceneDepth, TemplateSet,
    TemplatesError,
};
use crate::linemod::{LinemodError, PreparedImage};
use crate::render::{RenderMesh, Renderer};
use crate::sim::scene::SimFrame;
use crate::sim::NO_INSTANCE;
use crate::vision::{instance_boundaries, BoundaryParams, Image, Roi, VisionError};

/// Default hit threshold, degrees. The default template set (icosahedron level 2: views
/// ≤ 17.2° from their nearest neighbour; 15° in-plane steps) puts every rotation within about
/// 12° of a template (half the view spacing and half the in-plane step combined), plus a few
/// degrees of off-axis perspective approximation: a hypothesis within 20° is "the right
/// view", one sampling step away at most, which MoPR's local search around the top-K can
/// reach. Fixed (not scaled with the set's own step) so sets of other densities are compared
/// on the same footing.
pub const DEFAULT_HIT_THRESHOLD_DEG: f64 = 20.0;

/// Default smallest visible area of an evaluated GT instance, pixels: a 400 px blob
/// (≈ 20 × 20 px) has a border of ≈ 80 px, about what a 63-feature template needs (and 31 at
/// half resolution); smaller visible parts cannot be matched by LINE-2D at all.
pub const DEFAULT_MIN_VISIBLE_PX: u64 = 400;

/// Default smallest fraction of a GT instance's visible pixels that its predicted mask must
/// cover to count as found by the segmenter.
pub const DEFAULT_MIN_MASK_COVERAGE: f64 = 0.5;

/// Default ranks reported besides K (top-1, top-10).
pub const DEFAULT_REPORT_RANKS: [usize; 2] = [1, 10];

/// Largest K accepted (a bogus value would ask for millions of renders).
pub const MAX_TOP_K: usize = 10_000;

/// Errors of the hypothesis-recall evaluation.
#[derive(Debug, thiserror::Error)]
pub enum HypothesisEvalError {
    /// Template matching or pose hypotheses failed.
    #[error("instance {instance}: {source}")]
    Templates {
        /// GT instance index.
        instance: usize,
        /// The error.
        source: TemplatesError,
    },
    /// Preparing the scene image for LINE-2D failed.
    #[error("preparing the scene image: {0}")]
    Prepare(#[from] LinemodError),
    /// An image operation failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// A parameter is out of range.
    #[error("invalid hypothesis-evaluation parameter {field} = {value}")]
    InvalidParams {
        /// Field name.
        field: &'static str,
        /// Its value, printed.
        value: String,
    },
    /// The frame's buffers do not fit its intrinsics or each other.
    #[error("frame: {0}")]
    BadFrame(String),
}

/// Which instance masks give the ROI and the occluders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum MaskSource {
    /// The degraded segmentation ([`SimFrame::pred_ids`]): what the appliance would see.
    Predicted,
    /// The GT visible-instance map ([`SimFrame::gt_ids`]).
    GroundTruth,
}

/// Parameters of [`evaluate_frame`].
#[derive(Debug, Clone, PartialEq)]
pub struct HypothesisEvalParams {
    /// K hypotheses per instance (paper: 50).
    pub top_k: usize,
    /// Ranks reported besides K. Default [`DEFAULT_REPORT_RANKS`].
    pub report_ranks: Vec<usize>,
    /// Symmetry-aware rotation error of a hit, radians. Default
    /// [`DEFAULT_HIT_THRESHOLD_DEG`].
    pub hit_threshold_rad: f64,
    /// GT instances with fewer visible pixels are skipped. Default
    /// [`DEFAULT_MIN_VISIBLE_PX`].
    pub min_visible_px: u64,
    /// Predicted-mask coverage of the GT instance to count it as found. Default
    /// [`DEFAULT_MIN_MASK_COVERAGE`].
    pub min_mask_coverage: f64,
    /// Masks of the ROI / occluders. Default [`MaskSource::Predicted`].
    pub masks: MaskSource,
    /// Margin added around the mask's bounding box by the occlusion-aware matcher, px
    /// (overrides `hypothesis.occlusion.roi_margin_px`). Default 48 (OpenCV keeps 8 cells =
    /// 40 px between a placement and the crop edge).
    pub roi_margin_px: usize,
    /// Hypothesis generation (threshold, one match per template, occlusion parameters);
    /// its `top_k` is replaced by [`Self::top_k`].
    pub hypothesis: HypothesisParams,
    /// Depth re-ranking of the K hypotheses ([`rank_by_depth`]); `None` skips it (the
    /// depth-ranked counts then equal the LINE-2D ones).
    pub depth_check: Option<DepthCheckParams>,
    /// O_s extraction (overlap distance 2 px).
    pub boundary: BoundaryParams,
    /// Upper edges of the visibility-fraction bins (ascending; the last should be ≥ 1).
    /// Default 0.5, 0.75, 0.9, 1.0.
    pub visibility_bins: Vec<f64>,
}

impl Default for HypothesisEvalParams {
    fn default() -> Self {
        HypothesisEvalParams {
            top_k: 50,
            report_ranks: DEFAULT_REPORT_RANKS.to_vec(),
            hit_threshold_rad: DEFAULT_HIT_THRESHOLD_DEG.to_radians(),
            min_visible_px: DEFAULT_MIN_VISIBLE_PX,
            min_mask_coverage: DEFAULT_MIN_MASK_COVERAGE,
            masks: MaskSource::Predicted,
            roi_margin_px: 48,
            hypothesis: HypothesisParams::default(),
            depth_check: Some(DepthCheckParams::default()),
            boundary: BoundaryParams::default(),
            visibility_bins: vec![0.5, 0.75, 0.9, 1.0],
        }
    }
}

impl HypothesisEvalParams {
    /// Checks ranges.
    ///
    /// # Errors
    /// [`HypothesisEvalError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), HypothesisEvalError> {
        let bad = |field: &'static str, value: String| {
            Err(HypothesisEvalError::InvalidParams { field, value })
        };
        if self.top_k == 0 || self.top_k > MAX_TOP_K {
            return bad("top_k", self.top_k.to_string());
        }
        if self.report_ranks.iter().any(|&r| r == 0 || r > self.top_k) {
            return bad("report_ranks", format!("{:?}", self.report_ranks));
        }
        if !(self.hit_threshold_rad.is_finite() && self.hit_threshold_rad > 0.0) {
            return bad("hit_threshold_rad", self.hit_threshold_rad.to_string());
        }
        if !(self.min_mask_coverage.is_finite() && (0.0..=1.0).contains(&self.min_mask_coverage)) {
            return bad("min_mask_coverage", self.min_mask_coverage.to_string());
        }
        let b = &self.visibility_bins;
        if b.is_empty() || b.iter().any(|v| !v.is_finite()) || b.windows(2).any(|w| w[0] >= w[1]) {
            return bad("visibility_bins", format!("{b:?}"));
        }
        Ok(())
    }
}

/// One part's inputs: its mesh for depth ranking, symmetries and template set.
#[derive(Debug, Clone, Copy)]
pub struct PartUnderTest<'a> {
    /// Part name (reported).
    pub name: &'a str,
    /// Render mesh of the part (depth ranking).
    pub mesh: &'a RenderMesh,
    /// Symmetry group (hit test).
    pub symmetry: &'a SymmetrySet,
    /// Templates of the part.
    pub templates: &'a TemplateSet,
}

/// Outcome of the K hypotheses of one instance in one mode (masked or not).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeOutcome {
    /// Hypotheses returned (≤ K).
    pub hypotheses: usize,
    /// 1-based LINE-2D rank of the first hit.
    pub first_hit_rank: Option<usize>,
    /// 1-based rank of the first hit after depth re-ranking.
    pub first_hit_rank_depth: Option<usize>,
    /// Smallest symmetry-aware rotation error among the K, radians.
    pub min_rotation_error_rad: Option<f64>,
    /// Rotation error of LINE-2D rank 1, radians.
    pub top1_rotation_error_rad: Option<f64>,
    /// Translation error of the first hit (LINE-2D order), metres.
    pub first_hit_translation_error_m: Option<f64>,
}

/// Outcome of one GT instance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InstanceOutcome {
    /// Part name.
    pub part: String,
    /// Scene seed.
    pub scene_seed: u64,
    /// GT instance index in the frame.
    pub instance: usize,
    /// Visible / unoccluded pixels (GT).
    pub visible_fraction: f64,
    /// Visible pixels (GT).
    pub visible_px: u64,
    /// Pixels of the occluded-boundary mask (O_s where occluded).
    pub occluded_boundary_px: usize,
    /// Without the occlusion mask.
    pub unmasked: ModeOutcome,
    /// With the occlusion mask.
    pub masked: ModeOutcome,
}

/// What happened to the GT instances of a frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct FrameOutcome {
    /// Evaluated instances.
    pub instances: Vec<InstanceOutcome>,
    /// GT instances skipped for a visible area below the minimum.
    pub skipped_small: usize,
    /// GT instances large enough but without a predicted mask covering them.
    pub missed_mask: usize,
}

/// Reusable state of [`evaluate_frame`] (prepared image, renderer).
#[derive(Debug, Default)]
pub struct EvalScratch {
    prepared: PreparedImage,
    renderer: Renderer,
}

impl EvalScratch {
    /// Fresh scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Bounding box of the pixels of `id` in a row-major id map; `None` if absent.
fn bbox_of(ids: &[u32], width: usize, id: u32) -> Option<Roi> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (i, _) in ids.iter().enumerate().filter(|&(_, &v)| v == id) {
        let (x, y) = (i % width, i / width);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    (x0 != usize::MAX).then(|| Roi { x: x0, y: y0, width: x1 - x0 + 1, height: y1 - y0 + 1 })
}

/// The mask id covering most of GT instance `gt`'s visible pixels, if it covers at least
/// `min_coverage` of them.
fn covering_id(frame: &SimFrame, mask_ids: &[u32], gt: u32, min_coverage: f64) -> Option<u32> {
    let mut counts: std::collections::BTreeMap<u32, u64> = std::collections::BTreeMap::new();
    let mut total = 0u64;
    for (&g, &p) in frame.gt_ids.iter().zip(mask_ids) {
        if g == gt {
            total += 1;
            if p != NO_INSTANCE {
                *counts.entry(p).or_default() += 1;
            }
        }
    }
    let (id, n) = counts.into_iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))?;
    (total > 0 && n as f64 >= min_coverage * total as f64).then_some(id)
}

/// Pixels of O_s(id, j), over every neighbour j, where the instance is occluded: a pixel of
/// `id`'s mask-map neighbour j within the overlap distance lies inside the instance's
/// unoccluded silhouette `full`.
fn occluded_boundary(
    mask_ids: &[u32],
    width: usize,
    boundaries: &crate::vision::InstanceBoundaries,
    id: u32,
    full: &[bool],
    overlap_distance_px: f64,
    out: &mut Image<u8>,
) -> usize {
    out.data_mut().fill(0);
    let height = mask_ids.len() / width.max(1);
    let r = overlap_distance_px.max(0.0);
    let ri = r.floor() as isize;
    let mut count = 0;
    for o in boundaries.overlaps.iter().filter(|o| o.id == id) {
        for p in &o.overlapping {
            let mut occluded = false;
            'disk: for dy in -ri..=ri {
                for dx in -ri..=ri {
                    if ((dx * dx + dy * dy) as f64) > r * r {
                        continue;
                    }
                    let (x, y) = (p.x as isize + dx, p.y as isize + dy);
                    if x < 0 || y < 0 || x as usize >= width || y as usize >= height {
                        continue;
                    }
                    let q = y as usize * width + x as usize;
                    if mask_ids[q] == o.other && full[q] {
                        occluded = true;
                        break 'disk;
                    }
                }
            }
            if occluded && out.get(p.x as usize, p.y as usize, 0) == Some(0) {
                out.set(p.x as usize, p.y as usize, 0, u8::MAX);
                count += 1;
            }
        }
    }
    count
}

/// Hit statistics of one hypothesis list against the GT pose.
fn mode_outcome(
    line2d: &[PoseHypothesis],
    depth_ranked: &[PoseHypothesis],
    gt: &nalgebra::Isometry3<f64>,
    symmetry: &SymmetrySet,
    threshold_rad: f64,
) -> ModeOutcome {
    let gt_r = gt.rotation.to_rotation_matrix();
    let err = |h: &PoseHypothesis| {
        symmetry.rotation_distance(&h.cam_t_obj.rotation.to_rotation_matrix(), &gt_r)
    };
    let errs: Vec<f64> = line2d.iter().map(err).collect();
    let first = errs.iter().position(|&e| e <= threshold_rad);
    let first_depth = depth_ranked.iter().position(|h| err(h) <= threshold_rad);
    ModeOutcome {
        hypotheses: line2d.len(),
        first_hit_rank: first.map(|i| i + 1),
        first_hit_rank_depth: first_depth.map(|i| i + 1),
        min_rotation_error_rad: errs.iter().copied().reduce(f64::min),
        top1_rotation_error_rad: errs.first().copied(),
        first_hit_translation_error_m: first
            .map(|i| (line2d[i].cam_t_obj.translation.vector - gt.translation.vector).norm()),
    }
}

/// Evaluates the hypotheses of every large-enough GT instance of one frame (module docs).
///
/// # Errors
/// Invalid parameters, a frame whose buffers do not match its intrinsics, matching and
/// rendering errors.
pub fn evaluate_frame(
    frame: &SimFrame,
    scene_seed: u64,
    part: &PartUnderTest<'_>,
    params: &HypothesisEvalParams,
    scratch: &mut EvalScratch,
) -> Result<FrameOutcome, HypothesisEvalError> {
    params.validate()?;
    let k = &frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let n = frame.cam_t_obj.len();
    let bad_len = |what: &str, len: usize, expected: usize| {
        HypothesisEvalError::BadFrame(format!("{what}: {len} entries, expected {expected}"))
    };
    for (what, len) in [
        ("gt_ids", frame.gt_ids.len()),
        ("pred_ids", frame.pred_ids.len()),
        ("depth_lc_m", frame.depth_lc_m.len()),
    ] {
        if len != w * h {
            return Err(bad_len(what, len, w * h));
        }
    }
    if frame.rgb.len() != 3 * w * h {
        return Err(bad_len("rgb", frame.rgb.len(), 3 * w * h));
    }
    if frame.full_masks.len() != n || frame.visibility.len() != n {
        return Err(HypothesisEvalError::BadFrame(format!(
            "{n} poses, {} full masks, {} visibility records",
            frame.full_masks.len(),
            frame.visibility.len()
        )));
    }
    if let Some(m) = frame.full_masks.iter().find(|m| m.len() != w * h) {
        return Err(bad_len("full_masks", m.len(), w * h));
    }
    let mask_ids = match params.masks {
        MaskSource::Predicted => &frame.pred_ids,
        MaskSource::GroundTruth => &frame.gt_ids,
    };
    let set = part.templates;
    let detector =
        set.detector().map_err(|source| HypothesisEvalError::Templates { instance: 0, source })?;
    let rgb = Image::from_vec(w, h, 3, frame.rgb.clone())?;
    detector.prepare_into(&rgb, &mut scratch.prepared)?;
    let id_map = Image::from_vec(w, h, 1, mask_ids.clone())?;
    let boundaries = instance_boundaries(&id_map, &params.boundary)?;
    let mut hp = params.hypothesis.clone();
    hp.top_k = params.top_k;
    hp.occlusion.roi_margin_px = params.roi_margin_px;
    let mut occluded = Image::<u8>::zeros(w, h, 1)?;
    let empty = Image::<u8>::zeros(w, h, 1)?;
    let mut mask = Image::<u8>::zeros(w, h, 1)?;
    let mut out = FrameOutcome::default();
    for (g, vis) in frame.visibility.iter().enumerate() {
        if vis.px_count_visib < params.min_visible_px {
            out.skipped_small += 1;
            continue;
        }
        let Some(id) = covering_id(frame, mask_ids, g as u32, params.min_mask_coverage) else {
            out.missed_mask += 1;
            continue;
        };
        let Some(roi) = bbox_of(mask_ids, w, id) else {
            out.missed_mask += 1;
            continue;
        };
        for (m, &v) in mask.data_mut().iter_mut().zip(mask_ids) {
            *m = if v == id { u8::MAX } else { 0 };
        }
        let occluded_px = occluded_boundary(
            mask_ids,
            w,
            &boundaries,
            id,
            &frame.full_masks[g],
            params.boundary.overlap_distance_px,
            &mut occluded,
        );
        let depth = SceneDepth { depth_m: &frame.depth_lc_m, mask: &mask };
        let tmpl = |source| HypothesisEvalError::Templates { instance: g, source };
        let mut run = |occ: &Image<u8>| -> Result<ModeOutcome, HypothesisEvalError> {
            let hyps = set
                .hypotheses(&scratch.prepared, k, roi, Some(occ), Some(&depth), &hp)
                .map_err(tmpl)?;
            let mut ranked = hyps.clone();
            if let Some(dc) = &params.depth_check {
                rank_by_depth(&mut ranked, part.mesh, k, &depth, roi, dc, &mut scratch.renderer)
                    .map_err(tmpl)?;
            }
            Ok(mode_outcome(
                &hyps,
                &ranked,
                &frame.cam_t_obj[g],
                part.symmetry,
                params.hit_threshold_rad,
            ))
        };
        let unmasked = run(&empty)?;
        let masked = if occluded_px == 0 { unmasked.clone() } else { run(&occluded)? };
        let all = vis.px_count_all.max(1) as f64;
        out.instances.push(InstanceOutcome {
            part: part.name.to_string(),
            scene_seed,
            instance: g,
            visible_fraction: vis.px_count_visib as f64 / all,
            visible_px: vis.px_count_visib,
            occluded_boundary_px: occluded_px,
            unmasked,
            masked,
        });
    }
    Ok(out)
}

/// Hits at one rank.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RankRecall {
    /// The rank (1, 10, K).
    pub rank: usize,
    /// Instances with a hit within the first `rank` LINE-2D hypotheses.
    pub hits: usize,
    /// Same after depth re-ranking.
    pub hits_depth: usize,
}

/// Recall of one mode over a group of instances.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecallCounts {
    /// Instances in the group.
    pub instances: usize,
    /// Hits per reported rank (ascending, K last).
    pub ranks: Vec<RankRecall>,
    /// Median 1-based LINE-2D rank of the first hit, over instances with a hit.
    pub median_first_hit_rank: Option<f64>,
    /// Median translation error of the first hit, metres.
    pub median_translation_error_m: Option<f64>,
    /// Median smallest rotation error among the K, radians.
    pub median_min_rotation_error_rad: Option<f64>,
}

impl RecallCounts {
    fn of<'a>(
        outcomes: impl Iterator<Item = &'a ModeOutcome> + Clone,
        ranks: &[usize],
    ) -> RecallCounts {
        let hits = |r: usize, f: fn(&ModeOutcome) -> Option<usize>| {
            outcomes.clone().filter(|o| f(o).is_some_and(|x| x <= r)).count()
        };
        RecallCounts {
            instances: outcomes.clone().count(),
            ranks: ranks
                .iter()
                .map(|&rank| RankRecall {
                    rank,
                    hits: hits(rank, |o| o.first_hit_rank),
                    hits_depth: hits(rank, |o| o.first_hit_rank_depth),
                })
                .collect(),
            median_first_hit_rank: median(
                outcomes.clone().filter_map(|o| o.first_hit_rank.map(|r| r as f64)).collect(),
            ),
            median_translation_error_m: median(
                outcomes.clone().filter_map(|o| o.first_hit_translation_error_m).collect(),
            ),
            median_min_rotation_error_rad: median(
                outcomes.filter_map(|o| o.min_rotation_error_rad).collect(),
            ),
        }
    }

    /// Hit rate at `rank` (LINE-2D order, or depth order with `depth`), in [0, 1]; 0 for an
    /// empty group or a rank not reported.
    pub fn rate(&self, rank: usize, depth: bool) -> f64 {
        let Some(r) = self.ranks.iter().find(|r| r.rank == rank) else {
            return 0.0;
        };
        if self.instances == 0 {
            return 0.0;
        }
        (if depth { r.hits_depth } else { r.hits }) as f64 / self.instances as f64
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len().is_multiple_of(2) { 0.5 * (v[m - 1] + v[m]) } else { v[m] })
}

/// Both modes over one group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupRecall {
    /// Without the occlusion mask.
    pub unmasked: RecallCounts,
    /// With it.
    pub masked: RecallCounts,
}

impl GroupRecall {
    fn of(group: &[&InstanceOutcome], ranks: &[usize]) -> GroupRecall {
        GroupRecall {
            unmasked: RecallCounts::of(group.iter().map(|o| &o.unmasked), ranks),
            masked: RecallCounts::of(group.iter().map(|o| &o.masked), ranks),
        }
    }
}

/// One visibility bin.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VisibilityBin {
    /// Lower edge (exclusive, except 0 for the first bin).
    pub min_fraction: f64,
    /// Upper edge (inclusive).
    pub max_fraction: f64,
    /// Recall of the instances in the bin.
    pub recall: GroupRecall,
}

/// Summary of a set of outcomes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HypothesisEvalSummary {
    /// K.
    pub top_k: usize,
    /// Hit threshold, degrees.
    pub hit_threshold_deg: f64,
    /// Masks used for the ROI and occluders.
    pub masks: MaskSource,
    /// All instances.
    pub overall: GroupRecall,
    /// Instances whose occluded-boundary mask is nonempty (where the mask can matter).
    pub occluded: GroupRecall,
    /// By visibility fraction.
    pub by_visibility: Vec<VisibilityBin>,
    /// GT instances skipped as too small.
    pub skipped_small: usize,
    /// GT instances without a covering mask.
    pub missed_mask: usize,
}

/// Aggregates frame outcomes (module docs).
pub fn summarize(frames: &[&FrameOutcome], params: &HypothesisEvalParams) -> HypothesisEvalSummary {
    let mut ranks = params.report_ranks.clone();
    ranks.push(params.top_k);
    ranks.sort_unstable();
    ranks.dedup();
    let all: Vec<&InstanceOutcome> = frames.iter().flat_map(|f| &f.instances).collect();
    let occluded: Vec<&InstanceOutcome> =
        all.iter().copied().filter(|o| o.occluded_boundary_px > 0).collect();
    let mut lo = 0.0;
    let mut by_visibility = Vec::with_capacity(params.visibility_bins.len());
    for (i, &hi) in params.visibility_bins.iter().enumerate() {
        let group: Vec<&InstanceOutcome> = all
            .iter()
            .copied()
            .filter(|o| {
                (o.visible_fraction > lo || (i == 0 && o.visible_fraction >= lo))
                    && o.visible_fraction <= hi
            })
            .collect();
        by_visibility.push(VisibilityBin {
            min_fraction: lo,
            max_fraction: hi,
            recall: GroupRecall::of(&group, &ranks),
        });
        lo = hi;
    }
    HypothesisEvalSummary {
        top_k: params.top_k,
        hit_threshold_deg: params.hit_threshold_rad.to_degrees(),
        masks: params.masks,
        overall: GroupRecall::of(&all, &ranks),
        occluded: GroupRecall::of(&occluded, &ranks),
        by_visibility,
        skipped_small: frames.iter().map(|f| f.skipped_small).sum(),
        missed_mask: frames.iter().map(|f| f.missed_mask).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(rank: Option<usize>, depth: Option<usize>, vis: f64, occ: usize) -> InstanceOutcome {
        let m = ModeOutcome {
            hypotheses: 50,
            first_hit_rank: rank,
            first_hit_rank_depth: depth,
            min_rotation_error_rad: Some(0.1),
            top1_rotation_error_rad: Some(0.5),
            first_hit_translation_error_m: rank.map(|_| 0.002),
        };
        InstanceOutcome {
            part: "p".into(),
            scene_seed: 0,
            instance: 0,
            visible_fraction: vis,
            visible_px: 5000,
            occluded_boundary_px: occ,
            unmasked: m.clone(),
            masked: ModeOutcome { first_hit_rank: rank.map(|r| r.min(3)), ..m },
        }
    }

    #[test]
    fn summary_counts_ranks_and_bins() {
        let f = FrameOutcome {
            instances: vec![
                outcome(Some(1), Some(1), 1.0, 0),
                outcome(Some(7), Some(2), 0.8, 10),
                outcome(Some(40), Some(40), 0.3, 5),
                outcome(None, None, 0.6, 0),
            ],
            skipped_small: 2,
            missed_mask: 1,
        };
        let p = HypothesisEvalParams::default();
        let s = summarize(&[&f], &p);
        let u = &s.overall.unmasked;
        assert_eq!(u.instances, 4);
        assert_eq!(u.ranks.iter().map(|r| r.rank).collect::<Vec<_>>(), vec![1, 10, 50]);
        assert_eq!(u.ranks.iter().map(|r| r.hits).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(u.ranks.iter().map(|r| r.hits_depth).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert!((u.rate(50, false) - 0.75).abs() < 1e-12);
        assert_eq!(u.median_first_hit_rank, Some(7.0));
        // Masked: ranks clipped to 3 → top-10 has all three hits.
        assert_eq!(s.overall.masked.ranks[1].hits, 3);
        assert_eq!(s.occluded.unmasked.instances, 2);
        let counts: Vec<usize> =
            s.by_visibility.iter().map(|b| b.recall.unmasked.instances).collect();
        assert_eq!(counts, vec![1, 1, 1, 1]);
        assert_eq!((s.skipped_small, s.missed_mask), (2, 1));
        assert_eq!(median(vec![3.0, 1.0]), Some(2.0));
    }

    #[test]
    fn bad_params_are_rejected() {
        let ok = HypothesisEvalParams::default();
        assert!(ok.validate().is_ok());
        for p in [
            HypothesisEvalParams { top_k: 0, ..ok.clone() },
            HypothesisEvalParams { report_ranks: vec![60], ..ok.clone() },
            HypothesisEvalParams { hit_threshold_rad: f64::NAN, ..ok.clone() },
            HypothesisEvalParams { visibility_bins: vec![0.5, 0.5], ..ok.clone() },
            HypothesisEvalParams { min_mask_coverage: 1.5, ..ok.clone() },
        ] {
            assert!(matches!(p.validate(), Err(HypothesisEvalError::InvalidParams { .. })));
        }
    }

    #[test]
    fn occluded_boundary_keeps_only_pixels_next_to_an_occluder_over_the_silhouette() {
        // Two squares side by side: 0 at x 2..6, 1 at x 6..10, rows 2..8. Instance 0's full
        // silhouette extends under 1 up to x = 7 in rows 2..5 only.
        let (w, h) = (12usize, 10usize);
        let mut ids = vec![NO_INSTANCE; w * h];
        let mut full = vec![false; w * h];
        for y in 2..8 {
            for x in 2..10 {
                ids[y * w + x] = u32::from(x >= 6);
                full[y * w + x] = x < 6 || (x < 8 && y < 5);
            }
        }
        let map = Image::from_vec(w, h, 1, ids.clone()).unwrap();
        let b = instance_boundaries(&map, &BoundaryParams::default()).unwrap();
        let mut out = Image::<u8>::zeros(w, h, 1).unwrap();
        let n = occluded_boundary(&ids, w, &b, 0, &full, 2.0, &mut out);
        assert!(n > 0);
        for y in 0..h {
            for x in 0..w {
                if out.get(x, y, 0) == Some(255) {
                    assert_eq!(ids[y * w + x], 0, "({x}, {y})");
                    assert!(y < 7, "row {y} is next to instance 1 outside the silhouette");
                }
            }
        }
        // Instance 1 is not occluded (0's silhouette does not contain 1's pixels... 1 is in
        // front): its full mask is its own visible area here.
        let own: Vec<bool> = ids.iter().map(|&i| i == 1).collect();
        assert_eq!(occluded_boundary(&ids, w, &b, 1, &own, 2.0, &mut out), 0);
    }
}
