//! Step 3 of Algorithm 1: `{T*} ← argmax_T L*`, the top-K poses of an object by its Case-2
//! likelihood with the expected occlusion mask (paper Eq. 14, p(u_i) constant), i.e. the
//! LINE-2D top-K of the occlusion-aware matcher over the object's mask region, with the
//! overlapping boundaries where it is taken as occluded masked out
//! ([`super::occlusion::OcclusionLatents::occluders_of`]), and the distance along each match's
//! ray from the observed depth ("depth for translation").
//!
//! With [`super::MoprParams::hypothesis_pool`] > K, a larger LINE-2D pool is drawn and the K
//! with the smallest L_D ([`super::depth`], each rendered at its raw pose) are kept — the
//! depth-aware hypotheses of issue #12 item 7 — so a silhouette twin ranked high by LINE-2D
//! but contradicted by depth leaves room for the right view. `hypothesis_pool = K` is the
//! paper's step 3.

use std::time::Instant;

use nalgebra::Isometry3;

use super::objective::{Context, Workspace};
use super::scene::Scene;
use super::{MoprError, MoprParams, PartModel};
use crate::linemod::templates::HypothesisParams;
use crate::vision::Image;

/// {T*} of object `i` for part `part` with `occluders` masked (module docs), best first.
///
/// # Errors
/// Matching errors; rendering errors of the depth re-ranking.
pub fn top_k(
    scene: &Scene,
    i: usize,
    part: &PartModel,
    occluders: &[usize],
    params: &MoprParams,
    ws: &mut Workspace,
) -> Result<Vec<Isometry3<f64>>, MoprError> {
    let t = Instant::now();
    let lm = &scene.instances[i].lm;
    let mask = match scene.occluded_boundary(i, occluders, 0)? {
        Some(m) => m,
        None => Image::<u8>::zeros(lm.crop.width, lm.crop.height, 1)?,
    };
    let mut hp: HypothesisParams = params.hypothesis.clone();
    hp.top_k = params.hypothesis_pool;
    let depth = lm.scene_depth();
    let hyps = part
        .templates
        .hypotheses(&lm.prepared, &lm.intrinsics, lm.roi, Some(&mask), Some(&depth), &hp)
        .map_err(|source| MoprError::Templates { obj_id: part.obj_id(), source })?;
    ws.seconds.hypotheses += t.elapsed().as_secs_f64();
    // The crop's camera differs from the full image's by the principal point only, so the
    // poses are already in the camera frame.
    let mut poses: Vec<Isometry3<f64>> = hyps.iter().map(|h| h.cam_t_obj).collect();
    if poses.len() > params.samples {
        // Depth re-ranking of the pool: no neighbours, no bounds — L_D of each raw pose.
        let mut plain = params.clone();
        plain.ablation.collision = false;
        plain.ablation.boundary = false;
        plain.ablation.objective = super::Objective::NoLinemod;
        plain.depth_threshold_m = f64::INFINITY;
        let ctx = Context::new(scene, i, part, Vec::new(), None, None, &plain, ws)?;
        let mut scored: Vec<(usize, f64)> = Vec::with_capacity(poses.len());
        for (k, p) in poses.iter().enumerate() {
            scored.push((k, ctx.evaluate(p, ws)?.terms.depth_m));
        }
        // Stable: ties keep the LINE-2D order.
        scored.sort_by(|a, b| a.1.total_cmp(&b.1));
        poses = scored.iter().take(params.samples).map(|&(k, _)| poses[k]).collect();
    }
    Ok(poses)
}
