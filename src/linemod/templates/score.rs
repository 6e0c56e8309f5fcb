//! LINE-2D similarity of the model at an arbitrary pose (paper §III-B-1 Case 2: R_lm as a
//! function of T_i and of the occlusion state u_i; the E-step of Eq. 13 and the original ELBO
//! of Eq. 14 need it at MoPR's current poses T', which are not template placements).
//!
//! The pose is turned back into a template placement (the inverse of
//! [`super::pose_from_match`]): the projected origin (u, v), the ray rotation R_ray that takes
//! +z onto the ray through it, and the view rotation `R_ray⁻¹ · cam_R_obj`; the template of
//! the nearest rendering distance whose view rotation is nearest (geodesic angle) is placed
//! with its origin at (u, v), its features scaled about the origin by `d / ‖t‖` (the
//! template's distance over the pose's), so a pose between two distances scores as the
//! model would look there. The residual rotation is at most about half the sampling step
//! ([`TemplateSet::sampling_step_rad`]), inside LINE-2D's orientation bins (22.5°).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::{TemplateSet, TemplatesError};
use crate::geometry::Intrinsics;
use crate::linemod::{PreparedImage, MAX_RESPONSE};
use crate::vision::Image;

/// R_lm of one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseScore {
    /// Similarity over the visible features, 0–100.
    pub similarity: f32,
    /// Level-0 features not under the mask (and inside the image).
    pub visible_features: usize,
    /// Level-0 features of the template used.
    pub total_features: usize,
    /// Index of the template used.
    pub template_id: usize,
}

impl TemplateSet {
    /// The template nearest to `cam_t_obj` (nearest distance run, then nearest view
    /// rotation), with the ray-corrected view rotation's angle to it (radians).
    pub fn nearest_template(&self, cam_t_obj: &Isometry3<f64>) -> Option<(usize, f64)> {
        let t = cam_t_obj.translation.vector;
        let dist = t.norm();
        if !(dist.is_finite() && dist > 0.0) {
            return None;
        }
        let r_ray = UnitQuaternion::rotation_between(&Vector3::z(), &(t / dist))?;
        let view = r_ray.inverse() * cam_t_obj.rotation;
        let run = self.distance_runs().into_iter().min_by(|a, b| {
            (a.distance_m / dist - 1.0).abs().total_cmp(&(b.distance_m / dist - 1.0).abs())
        })?;
        let mut best: Option<(usize, f64)> = None;
        for (i, q) in self.view_quaternions()[run.start..run.end].iter().enumerate() {
            // |⟨q1, q2⟩| = cos(θ/2): the largest dot is the nearest rotation.
            let dot = q.coords.dot(&view.coords).abs();
            if best.is_none_or(|(_, d)| dot > d) {
                best = Some((run.start + i, dot));
            }
        }
        best.map(|(i, dot)| (i, 2.0 * dot.min(1.0).acos()))
    }

    /// R_lm of the model at `cam_t_obj` against a scene prepared with this set's detector
    /// (module docs): `100 · Σ response / (4 · n_visible)` over the level-0 features that fall
    /// inside the image and not on a nonzero pixel of `masked_out` (one channel, prepared
    /// image size; the occluded boundary dilated by the caller). `intrinsics` is the camera of
    /// the prepared image (a crop's intrinsics for a cropped image). `None` when the pose is
    /// behind the camera or no feature is visible.
    ///
    /// # Errors
    /// [`TemplatesError::BadInput`] for a mask of another size or a set without viewpoint
    /// metadata.
    pub fn score_pose(
        &self,
        prepared: &PreparedImage,
        intrinsics: &Intrinsics,
        cam_t_obj: &Isometry3<f64>,
        masked_out: Option<&Image<u8>>,
    ) -> Result<Option<PoseScore>, TemplatesError> {
        let (w, h) = (prepared.width(), prepared.height());
        if let Some(m) = masked_out {
            if m.width() != w || m.height() != h || m.channels() != 1 {
                return Err(TemplatesError::BadInput {
                    what: "masked_out",
                    detail: format!(
                        "{}x{}x{} for a {w}x{h} image",
                        m.width(),
                        m.height(),
                        m.channels()
                    ),
                });
            }
        }
        let t = cam_t_obj.translation.vector;
        if t.z.is_nan() || t.z <= 0.0 {
            return Ok(None);
        }
        let Some((id, _)) = self.nearest_template(cam_t_obj) else {
            return Ok(None);
        };
        let template = &self.templates[id];
        let md = template
            .metadata
            .as_ref()
            .ok_or(TemplatesError::MissingMetadata { template_id: id })?;
        let Some(mem) = prepared.levels.first() else {
            return Ok(None);
        };
        let u = intrinsics.fx * t.x / t.z + intrinsics.cx;
        let v = intrinsics.fy * t.y / t.z + intrinsics.cy;
        let scale = md.distance_m / t.norm();
        let (mut raw, mut visible) = (0u32, 0usize);
        let Some(level) = template.levels.first() else {
            return Ok(None);
        };
        for f in &level.features {
            let x = (u + scale * (f64::from(f.x) - md.origin_offset_px.x)).round();
            let y = (v + scale * (f64::from(f.y) - md.origin_offset_px.y)).round();
            if !(x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h) {
                continue;
            }
            let (xi, yi) = (x as usize, y as usize);
            if masked_out.is_some_and(|m| m.data()[yi * w + xi] != 0) {
                continue;
            }
            let Some(i) = mem.index_fast(f.label, xi, yi) else {
                continue;
            };
            visible += 1;
            raw += u32::from(mem.data[i]);
        }
        if visible == 0 {
            return Ok(None);
        }
        Ok(Some(PoseScore {
            similarity: 100.0 * raw as f32 / (MAX_RESPONSE as f32 * visible as f32),
            visible_features: visible,
            total_features: level.features.len(),
            template_id: id,
        }))
    }
}
