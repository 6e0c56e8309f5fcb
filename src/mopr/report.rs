//! The typed result of one image from the outer loop's final states (paper §III-B, DESIGN
//! §5.4): poses with their scores, uncertainty and candidate sets, the unposed instances with
//! their reasons, and the per-object traces.
//!
//! The score of a pose in [0, 1] orders poses by reliability: the agreement of the final
//! candidate set (the Boltzmann weight `exp(Ẽ − Ẽ_best)` of the candidates within 0.1·d
//! ADD-S of T', over all of them: a second, equally good but different pose halves it) times
//! the depth fit `exp(−L_D / threshold)`, times the silhouette agreement of T' with its mask
//! ([`super::objective::Terms::silhouette`]: a pose whose outline leaves the mask onto the
//! background, which L_D restricted to the mask cannot see, scores low).
//!

use nalgebra::{Isometry3, Point3};

use super::objective::Scored;
use super::reason::{KeptReport, ObjectStart, ObjectTrace, State};
use super::scene::Scene;
use super::{cem::RejectionTally, MoprParams, PartModel};
use crate::render::{RenderInput, RenderInstance, RenderParams, Renderer};
use crate::results::{
    Candidate, NoPoseReason, ObjectPose, PoseSource, PoseUncertainty, StoredPose, UnposedInstance,
};

/// Model points used to compare candidates for the score (a regular subsample).
const SCORE_MODEL_POINTS: usize = 100;
/// Candidates within this fraction of the diameter (ADD-S) of T' agree with it (the
/// ADD-S(0.1d) correctness rule).
const AGREEMENT_DIAMETER_FRACTION: f64 = 0.1;

/// ADD-S of `b` against `a` on `points` (mean over a's points of the nearest of b's).
fn adds(points: &[Point3<f64>], a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let pa: Vec<Point3<f64>> = points.iter().map(|p| a * p).collect();
    let pb: Vec<Point3<f64>> = points.iter().map(|p| b * p).collect();
    pa.iter()
        .map(|x| pb.iter().map(|y| (x - y).norm_squared()).fold(f64::INFINITY, f64::min).sqrt())
        .sum::<f64>()
        / pa.len() as f64
}

/// The reliability score of T' (module docs).
fn score(candidates: &[Scored], part: &PartModel, params: &MoprParams) -> f64 {
    let Some(best) = candidates.first() else {
        return 0.0;
    };
    let pts = &part.model.samples.points;
    let stride = pts.len().div_ceil(SCORE_MODEL_POINTS).max(1);
    let sub: Vec<Point3<f64>> = pts.iter().step_by(stride).copied().collect();
    let tol = AGREEMENT_DIAMETER_FRACTION * part.diameter_m();
    let (mut near, mut all) = (0.0, 0.0);
    for c in candidates {
        let w = (c.elbo - best.elbo).exp();
        all += w;
        if adds(&sub, &best.cam_t_obj, &c.cam_t_obj) < tol {
            near += w;
        }
    }
    let agreement = if all > 0.0 { near / all } else { 0.0 };
    agreement * (-best.terms.depth_m / params.depth_threshold_m).exp() * best.terms.silhouette
}

/// Fraction of T' visible: its rendered visible pixels (others in front) over its pixels
/// rendered alone.
fn visible_fraction(
    scene: &Scene,
    i: usize,
    part: &PartModel,
    best: &Scored,
    renderer: &mut Renderer,
) -> Option<f64> {
    let instances = [RenderInstance { mesh: &part.mesh, cam_t_obj: best.cam_t_obj }];
    let input = RenderInput {
        intrinsics: scene.intrinsics,
        instances: &instances,
        window: Some(scene.instances[i].window),
    };
    let rp = RenderParams { normals: false, edges: false, ..RenderParams::default() };
    let alone = renderer.render(&input, &rp).ok()?.stats().first()?.pixel_count;
    (alone > 0).then(|| (best.terms.visible_px as f64 / f64::from(alone)).min(1.0))
}

/// Per object, what its CEM runs evaluated.
pub(super) struct Counts<'a> {
    pub(super) evaluated: &'a [usize],
    pub(super) passed: &'a [usize],
    pub(super) rejections: &'a [RejectionTally],
    pub(super) escalated: &'a [bool],
}

/// The reported poses, the unposed instances and the traces, in instance order.
pub(super) fn report(
    scene: &Scene,
    parts: &[&PartModel],
    params: &MoprParams,
    starts: &[ObjectStart],
    states: &[Option<State>],
    chosen: &[Option<usize>],
    counts: &Counts<'_>,
) -> (Vec<ObjectPose>, Vec<UnposedInstance>, Vec<ObjectTrace>) {
    let mut objects = Vec::new();
    let mut unposed = scene.unposed.clone();
    let mut traces = Vec::with_capacity(states.len());
    let mut renderer = Renderer::new();
    for (i, state) in states.iter().enumerate() {
        let inst = &scene.instances[i];
        let mut trace = ObjectTrace {
            mask_id: inst.mask_id,
            part: None,
            hypotheses: Vec::new(),
            candidates: Vec::new(),
            evaluated: counts.evaluated[i],
            passed: counts.passed[i],
            escalated: counts.escalated[i],
            rechecks: 0,
        };
        if let ObjectStart::Kept(k) = &starts[i] {
            trace.part = k.part;
            trace.hypotheses = k.hypotheses.clone();
            trace.candidates = k.candidates.clone();
            traces.push(trace);
            match &k.report {
                KeptReport::Pose(o) => {
                    let mut o = (**o).clone();
                    o.mask_id = Some(inst.mask_id);
                    objects.push(o);
                }
                KeptReport::Unposed(u) => {
                    unposed.push(UnposedInstance { mask_id: inst.mask_id, ..u.clone() })
                }
            }
            continue;
        }
        let Some(s) = state else {
            unposed.push(UnposedInstance {
                mask_id: inst.mask_id,
                reason: NoPoseReason::NoHypothesis,
                detail: "LINE-2D found no hypothesis above its threshold for any part".into(),
            });
            traces.push(trace);
            continue;
        };
        trace.part = Some(s.part);
        trace.hypotheses = s.hypotheses.clone();
        let part = &parts[s.part];
        let Some(k) = chosen[i] else {
            let reason = if s.outcome.candidates.is_empty() {
                "every candidate"
            } else {
                "every final candidate"
            };
            unposed.push(UnposedInstance {
                mask_id: inst.mask_id,
                reason: NoPoseReason::AllCandidatesRejected,
                detail: format!(
                    "{reason} failed the collision, depth or bound tests ({} of {} evaluated passed; {})",
                    counts.passed[i], counts.evaluated[i], counts.rejections[i]
                ),
            });
            trace.candidates = s.outcome.candidates.clone();
            traces.push(trace);
            continue;
        };
        // The chosen candidate first, the rest in Ẽ order.
        let mut cands = s.outcome.candidates.clone();
        let chosen_c = cands.remove(k);
        cands.insert(0, chosen_c);
        let best = cands[0];
        let sc = score(&cands, part, params);
        trace.candidates = cands.clone();
        traces.push(trace);
        if sc < params.min_score {
            unposed.push(UnposedInstance {
                mask_id: inst.mask_id,
                reason: NoPoseReason::LowScore,
                detail: format!("score {sc:.3} < {}", params.min_score),
            });
            continue;
        }
        let mut o = ObjectPose::new(part.obj_id(), &best.cam_t_obj, sc, PoseSource::Mopr);
        o.symmetric = !part.model.symmetries.is_trivial();
        o.mask_id = Some(inst.mask_id);
        o.visib_fract = visible_fraction(scene, i, part, &best, &mut renderer);
        o.uncertainty = s
            .outcome
            .mixture
            .as_ref()
            .and_then(|m| m.spread_at(&best.cam_t_obj))
            .map(|(r, t)| PoseUncertainty::from_covariances(&r, &t));
        o.candidates = cands
            .iter()
            .map(|c| Candidate {
                pose: StoredPose::from_isometry(&c.cam_t_obj),
                elbo: c.elbo,
                votes: None,
            })
            .collect();
        objects.push(o);
    }
    (objects, unposed, traces)
}
