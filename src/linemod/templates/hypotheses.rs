//! Pose hypotheses from template matches (paper §III-B-1 Case 2: the top-K LINE-2D matches
//! of an instance, K = 50, seed MoPR).
//!
//! A template rendered at distance d with the model origin on the optical axis, matched with
//! its corner at (x, y), puts the projected origin at `(x, y) + origin_offset_px`. The same
//! appearance off-axis is (to first order) the on-axis view seen by a camera rotated about its
//! centre, so the pose is `cam_R_obj = R_ray · R_template`, `cam_t_obj = d · ray`, where
//! `R_ray` is the smallest rotation taking +z onto the unit ray through the origin pixel.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::{median, DistanceRun, TemplateSet, TemplatesError};
use crate::geometry::Intrinsics;
use crate::linemod::{dedupe_matches, Match, OcclusionParams, PreparedImage, Template};
use crate::vision::{Image, Roi};

/// Observed depth of one instance: a full-image z-depth map (metres, 0 = invalid) and the
/// instance's mask (one channel, nonzero = instance) of the same size.
#[derive(Debug, Clone, Copy)]
pub struct SceneDepth<'a> {
    /// Row-major depth, `width × height` of the intrinsics.
    pub depth_m: &'a [f32],
    /// Instance mask.
    pub mask: &'a Image<u8>,
}

/// Depth evidence for refining a template's distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthCue {
    /// Median observed z-depth over the instance mask, metres ([`observed_depth_median`]).
    pub median_depth_m: f64,
    /// The template's rendered median surface depth minus its distance, metres
    /// ([`super::TemplateView::surface_offset_m`]).
    pub surface_offset_m: f64,
}

/// Median of the valid (finite, > 0) depths under the mask; `None` when there are none.
///
/// # Errors
/// [`TemplatesError::BadInput`] when the depth map and mask sizes differ.
pub fn observed_depth_median(depth: &SceneDepth<'_>) -> Result<Option<f64>, TemplatesError> {
    let n = depth.mask.width() * depth.mask.height();
    if depth.mask.channels() != 1 || depth.depth_m.len() != n {
        return Err(TemplatesError::BadInput {
            what: "scene depth",
            detail: format!(
                "{} depths for a {}x{}x{} mask",
                depth.depth_m.len(),
                depth.mask.width(),
                depth.mask.height(),
                depth.mask.channels()
            ),
        });
    }
    let mut v: Vec<f32> = depth
        .depth_m
        .iter()
        .zip(depth.mask.data())
        .filter(|&(&z, &m)| m != 0 && z.is_finite() && z > 0.0)
        .map(|(&z, _)| z)
        .collect();
    Ok(median(&mut v))
}

/// The 6-D pose of a match of a model-rendered template (module docs). With `depth`, the
/// distance along the ray is set so that the template's median surface depth equals the
/// observed median: `d = z_obs / ray_z − surface_offset`.
///
/// # Errors
/// [`TemplatesError::MissingMetadata`] for a template without viewpoint metadata (the id in
/// the error is `m.template_id`).
pub fn pose_from_match(
    m: &Match,
    template: &Template,
    intrinsics: &Intrinsics,
    depth: Option<&DepthCue>,
) -> Result<Isometry3<f64>, TemplatesError> {
    let md = template
        .metadata
        .as_ref()
        .ok_or(TemplatesError::MissingMetadata { template_id: m.template_id })?;
    let u = f64::from(m.x) + md.origin_offset_px.x;
    let v = f64::from(m.y) + md.origin_offset_px.y;
    let ray =
        Vector3::new((u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, 1.0)
            .normalize();
    let r_ray = UnitQuaternion::rotation_between(&Vector3::z(), &ray).unwrap_or_default();
    let distance = match depth {
        Some(c) if c.median_depth_m.is_finite() && c.median_depth_m > 0.0 => {
            (c.median_depth_m / ray.z - c.surface_offset_m).max(f64::EPSILON)
        }
        _ => md.distance_m,
    };
    let rotation = r_ray * UnitQuaternion::from_rotation_matrix(&md.cam_r_obj);
    Ok(Isometry3::from_parts(Translation3::from(ray * distance), rotation))
}

/// One pose hypothesis of an instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseHypothesis {
    /// Pose of the model in the camera frame.
    pub cam_t_obj: Isometry3<f64>,
    /// LINE-2D similarity (0–100; visible-feature score R_lm in the occlusion-aware case).
    pub score: f32,
    /// Index into [`TemplateSet::templates`].
    pub template_id: usize,
    /// Mean clipped depth residual of the rendered hypothesis, metres, once checked with
    /// [`super::rank_by_depth`]; `None` before.
    pub depth_residual_m: Option<f64>,
}

/// Parameters of [`TemplateSet::hypotheses`].
#[derive(Debug, Clone, PartialEq)]
pub struct HypothesisParams {
    /// Hypotheses returned (paper: top 50).
    pub top_k: usize,
    /// Minimum similarity (0–100) of a match.
    pub threshold: f32,
    /// Without an occlusion mask: matches whose template centre lies within the instance
    /// ROI grown by this margin are kept, px.
    pub roi_margin_px: usize,
    /// Keep only the best placement of each template (different rotations, not K shifts of
    /// one view).
    pub one_per_template: bool,
    /// Parameters of the occlusion-aware matcher (its `top_k` is ignored: [`Self::top_k`]
    /// applies after per-template selection).
    pub occlusion: OcclusionParams,
    /// With observed depth: only templates whose rendering distance d is within this
    /// relative difference of the instance's median depth z (|d / z − 1| ≤ tolerance) are
    /// matched (the nearest distance when none is); LINE-2D itself tolerates only about
    /// ±10 % of scale, so other distances can only add wrong-scale matches. `None` matches
    /// every template. Default 0.12: with distances 1.2× apart
    /// ([`super::TemplateSetParams::distances_m`]) one or two distances, and room for the
    /// visible surface lying a few per cent in front of the model origin.
    pub scale_tolerance: Option<f64>,
    /// Rotation non-maximum suppression: a match is dropped when its template's rotation
    /// lies within this geodesic angle of a better kept match's (radians), so the K
    /// hypotheses cover K distinct rotations instead of the neighbours of one view (the
    /// silhouette twin of a view and its neighbours otherwise fill the top K). `None` keeps
    /// every template. Default 15°, about one view step of the default sampling
    /// (`glint eval-hypotheses … --rotation-nms-deg 0|15`, issue #4 note: top-50 hit rate
    /// 71 → 72 % on sparse totes, 57 → 60 % in dense piles, 18 → 21 % (masked 18 → 25 %)
    /// on occluded instances; depth-re-ranked top-1 of the dsub connector 44 → 31 %).
    pub rotation_nms_rad: Option<f64>,
}

impl Default for HypothesisParams {
    fn default() -> Self {
        HypothesisParams {
            top_k: 50,
            threshold: 50.0,
            roi_margin_px: 16,
            one_per_template: true,
            occlusion: OcclusionParams::default(),
            scale_tolerance: Some(0.12),
            rotation_nms_rad: Some(DEFAULT_ROTATION_NMS_DEG.to_radians()),
        }
    }
}

/// Keeps, in score order, the matches whose template rotation (`rotation(template_id)`) is
/// farther than `angle_rad` from every kept one, until `k` are kept; matches without a
/// rotation are always kept.
fn suppress_rotations(
    matches: &mut Vec<Match>,
    rotation: impl Fn(usize) -> Option<Rotation3<f64>>,
    angle_rad: f64,
    k: usize,
) {
    let mut kept: Vec<Rotation3<f64>> = Vec::with_capacity(k);
    let mut n = 0;
    matches.retain(|m| {
        if n >= k {
            return false;
        }
        let keep = match rotation(m.template_id) {
            Some(r) => {
                let far = kept.iter().all(|q| q.angle_to(&r) > angle_rad);
                if far {
                    kept.push(r);
                }
                far
            }
            None => true,
        };
        n += usize::from(keep);
        keep
    });
}

impl TemplateSet {
    /// [`pose_from_match`] with this set's template `m.template_id` and its surface offset.
    ///
    /// # Errors
    /// [`TemplatesError::BadInput`] for an unknown template id; as [`pose_from_match`].
    pub fn pose_from_match(
        &self,
        m: &Match,
        intrinsics: &Intrinsics,
        median_depth_m: Option<f64>,
    ) -> Result<Isometry3<f64>, TemplatesError> {
        let (Some(t), Some(v)) = (self.templates.get(m.template_id), self.views.get(m.template_id))
        else {
            return Err(TemplatesError::BadInput {
                what: "match",
                detail: format!("template id {} of {}", m.template_id, self.templates.len()),
            });
        };
        let cue = median_depth_m
            .map(|z| DepthCue { median_depth_m: z, surface_offset_m: v.surface_offset_m });
        pose_from_match(m, t, intrinsics, cue.as_ref())
    }

    /// Top-K pose hypotheses for one instance occupying `roi` (its bounding box) in a scene
    /// image prepared with [`TemplateSet::detector`]: with `occluded_boundary` (one channel,
    /// image size) the occlusion-aware matcher (Case 2) over the ROI, otherwise the plain
    /// matcher restricted to templates centred in the ROI; then one match per template
    /// (optional), the K best, and their poses, refined by `depth` when given.
    /// `intrinsics` must be the camera the set was built with (same focal lengths).
    ///
    /// # Errors
    /// [`TemplatesError::BadInput`] for other focal lengths or mismatched sizes; LINE-2D
    /// errors.
    pub fn hypotheses(
        &self,
        prepared: &PreparedImage,
        intrinsics: &Intrinsics,
        roi: Roi,
        occluded_boundary: Option<&Image<u8>>,
        depth: Option<&SceneDepth<'_>>,
        params: &HypothesisParams,
    ) -> Result<Vec<PoseHypothesis>, TemplatesError> {
        let k = &self.params.intrinsics;
        let rel = |a: f64, b: f64| (a - b).abs() / b;
        if rel(intrinsics.fx, k.fx) > FOCAL_TOLERANCE || rel(intrinsics.fy, k.fy) > FOCAL_TOLERANCE
        {
            return Err(TemplatesError::BadInput {
                what: "intrinsics",
                detail: format!(
                    "fx, fy = {}, {}; templates were rendered with {}, {}",
                    intrinsics.fx, intrinsics.fy, k.fx, k.fy
                ),
            });
        }
        if prepared.width() != intrinsics.width as usize
            || prepared.height() != intrinsics.height as usize
        {
            return Err(TemplatesError::BadInput {
                what: "prepared image",
                detail: format!(
                    "{}x{} for {}x{} intrinsics",
                    prepared.width(),
                    prepared.height(),
                    intrinsics.width,
                    intrinsics.height
                ),
            });
        }
        let detector = self.detector()?;
        let median_depth = match depth {
            Some(d) => observed_depth_median(d)?,
            None => None,
        };
        let mut matches = Vec::new();
        for run in self.selected_runs(median_depth, params.scale_tolerance) {
            let mut m = self.match_run(&detector, prepared, run, roi, occluded_boundary, params)?;
            for x in &mut m {
                x.template_id += run.start;
            }
            matches.append(&mut m);
        }
        dedupe_matches(&mut matches);
        if params.one_per_template {
            // Matches are sorted by score (desc), so the first of each template is its best.
            let mut seen = vec![false; self.templates.len()];
            matches.retain(|m| !std::mem::replace(&mut seen[m.template_id], true));
        }
        if let Some(angle) = params.rotation_nms_rad {
            let rotation = |id: usize| {
                self.templates.get(id).and_then(|t| t.metadata.as_ref()).map(|m| m.cam_r_obj)
            };
            suppress_rotations(&mut matches, rotation, angle, params.top_k);
        }
        matches.truncate(params.top_k);
        matches
            .iter()
            .map(|m| {
                Ok(PoseHypothesis {
                    cam_t_obj: self.pose_from_match(m, intrinsics, median_depth)?,
                    score: m.similarity,
                    template_id: m.template_id,
                    depth_residual_m: None,
                })
            })
            .collect()
    }

    /// The distance runs to match: all, or those within `tolerance` of the median depth
    /// (the nearest one when none is).
    fn selected_runs(
        &self,
        median_depth_m: Option<f64>,
        tolerance: Option<f64>,
    ) -> Vec<DistanceRun> {
        let runs = self.distance_runs();
        let (Some(z), Some(tol)) = (median_depth_m, tolerance) else {
            return runs;
        };
        let rel = |r: &DistanceRun| (r.distance_m / z - 1.0).abs();
        let near: Vec<DistanceRun> = runs.iter().copied().filter(|r| rel(r) <= tol).collect();
        if near.is_empty() {
            runs.into_iter().min_by(|a, b| rel(a).total_cmp(&rel(b))).into_iter().collect()
        } else {
            near
        }
    }

    /// Matches of the templates of one run (ids relative to the run).
    fn match_run(
        &self,
        detector: &crate::linemod::Detector,
        prepared: &PreparedImage,
        run: DistanceRun,
        roi: Roi,
        occluded_boundary: Option<&Image<u8>>,
        params: &HypothesisParams,
    ) -> Result<Vec<Match>, TemplatesError> {
        let templates = &self.templates[run.start..run.end];
        let (w, h) = (prepared.width(), prepared.height());
        Ok(match occluded_boundary {
            Some(mask) => {
                let op = OcclusionParams { top_k: usize::MAX, ..params.occlusion.clone() };
                detector
                    .match_occlusion_aware(prepared, templates, mask, roi, params.threshold, &op)?
                    .into_iter()
                    .map(|o| o.detection)
                    .collect()
            }
            None => {
                let (max_w, max_h) = templates.iter().fold((0, 0), |(a, b), t| {
                    let l = t.levels.first();
                    (a.max(l.map_or(0, |l| l.width)), b.max(l.map_or(0, |l| l.height)))
                });
                let grown = roi.expanded_clipped(params.roi_margin_px, w, h);
                let search = Roi {
                    x: grown.x.saturating_sub(max_w as usize),
                    y: grown.y.saturating_sub(max_h as usize),
                    width: grown.width + max_w as usize,
                    height: grown.height + max_h as usize,
                };
                let all = detector.match_templates(
                    prepared,
                    templates,
                    params.threshold,
                    Some(search),
                )?;
                all.into_iter()
                    .filter(|m| {
                        let l = &templates[m.template_id].levels[0];
                        let cx = m.x as usize + l.width as usize / 2;
                        let cy = m.y as usize + l.height as usize / 2;
                        cx >= grown.x
                            && cy >= grown.y
                            && cx < grown.x + grown.width
                            && cy < grown.y + grown.height
                    })
                    .collect()
            }
        })
    }
}

/// Default [`HypothesisParams::rotation_nms_rad`], degrees.
const DEFAULT_ROTATION_NMS_DEG: f64 = 15.0;

/// Largest relative focal-length difference between the scene camera and the templates'.
/// A focal difference scales the template like a distance change of the same ratio, and
/// LINE-2D tolerates about ±10 % of scale (the distances are 1.2× apart for that reason):
/// 5 % keeps every match within that tolerance while letting one set serve cameras whose
/// calibration differs by a few per cent (the simulator jitters fx, fy by about 1 %; two
/// units of the same camera model differ by about as much).
const FOCAL_TOLERANCE: f64 = 0.05;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_nms_keeps_the_best_of_each_rotation_until_k() {
        let about_z = |deg: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
        // Template id → rotation about z: 0°, 5°, 40°, 44°, none, 90°.
        let rot = |id: usize| [Some(0.0), Some(5.0), Some(40.0), Some(44.0), None, Some(90.0)][id];
        let rotation = |id: usize| rot(id).map(about_z);
        let mk =
            |template_id: usize, similarity: f32| Match { template_id, x: 0, y: 0, similarity };
        let all: Vec<Match> =
            vec![mk(0, 99.0), mk(1, 98.0), mk(2, 97.0), mk(4, 96.0), mk(3, 95.0), mk(5, 94.0)];
        let mut m = all.clone();
        suppress_rotations(&mut m, rotation, 10f64.to_radians(), 10);
        let ids: Vec<usize> = m.iter().map(|m| m.template_id).collect();
        assert_eq!(ids, vec![0, 2, 4, 5]);
        // At most k kept.
        let mut m = all.clone();
        suppress_rotations(&mut m, rotation, 10f64.to_radians(), 2);
        assert_eq!(m.iter().map(|m| m.template_id).collect::<Vec<_>>(), vec![0, 2]);
        // A small angle suppresses nothing.
        let mut m = all;
        suppress_rotations(&mut m, rotation, 1f64.to_radians(), 10);
        assert_eq!(m.len(), 6);
    }
}
