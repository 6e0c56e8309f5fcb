//! The classical baselines in MoPR's harness (issue #12 item 8, DESIGN §8): LINE-2D + ICP with
//! no reasoning — no occlusion latents, no pair constraints, no CEM:
//! - [`BaselineKind::Top1Icp`]: the best LINE-2D match of each mask, refined by the same local
//!   ICP; score = LINE-2D similarity / 100;
//! - [`BaselineKind::DepthRankedIcp`]: the top-K matches each refined by ICP, the one with the
//!   smallest L_D kept if it passes the depth threshold (a careful multi-hypothesis pipeline);
//!   score = `exp(−L_D / threshold)`.
//!
//! Both read the same prepared image as MoPR and write the same typed result, so the
//! ablation table compares like with like.

use std::time::Instant;

use rayon::prelude::*;

use super::objective::{Context, Workspace};
use super::reason::{MoprOutput, ObjectTrace, Timings};
use super::scene::{MoprFrame, Scene};
use super::{hypotheses, MoprError, MoprParams, Objective, PartModel};
use crate::results::{
    NoPoseReason, ObjectPose, PoseResults, PoseSource, ReasoningDiagnostics, UnposedInstance,
};

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaselineKind {
    /// LINE-2D top-1 + ICP.
    Top1Icp,
    /// LINE-2D top-K + ICP, best by depth.
    DepthRankedIcp,
}

/// Runs a baseline on one image (module docs).
///
/// # Errors
/// As [`super::reason`].
pub fn baseline(
    frame: &MoprFrame<'_>,
    parts: &[&PartModel],
    params: &MoprParams,
    kind: BaselineKind,
) -> Result<MoprOutput, MoprError> {
    params.validate()?;
    let start = Instant::now();
    let scene = Scene::prepare(frame, parts, params)?;
    let prepare_seconds = start.elapsed().as_secs_f64();
    let mut plain = params.clone();
    plain.ablation.collision = false;
    plain.ablation.boundary = false;
    plain.ablation.objective = Objective::NoLinemod;
    if kind == BaselineKind::Top1Icp {
        plain.depth_threshold_m = f64::INFINITY;
    }
    let n = scene.instances.len();
    type One = Result<
        (Option<(usize, ObjectPose, ObjectTrace)>, super::objective::StageSeconds),
        MoprError,
    >;
    let per: Vec<One> = (0..n)
        .into_par_iter()
        .map_init(Workspace::new, |ws, i| {
            ws.seconds = Default::default();
            let mut best: Option<(f64, usize, ObjectPose, ObjectTrace)> = None;
            for (pi, part) in parts.iter().enumerate() {
                let hyps = hypotheses::top_k(&scene, i, part, &[], &plain, ws)?;
                let take = if kind == BaselineKind::Top1Icp { 1 } else { params.samples };
                let ctx = Context::new(&scene, i, part, Vec::new(), None, None, &plain, ws)?;
                let mut trace = ObjectTrace {
                    mask_id: scene.instances[i].mask_id,
                    part: Some(pi),
                    hypotheses: hyps.clone(),
                    candidates: Vec::new(),
                    evaluated: 0,
                    passed: 0,
                    escalated: false,
                    rechecks: 0,
                };
                for (rank, h) in hyps.iter().take(take).enumerate() {
                    let refined = ctx.refine(h, ws);
                    let s = ctx.evaluate(&refined, ws)?;
                    trace.evaluated += 1;
                    if s.rejected.is_some() {
                        continue;
                    }
                    trace.passed += 1;
                    trace.candidates.push(s);
                    let score = match kind {
                        BaselineKind::Top1Icp => {
                            let lm = &scene.instances[i].lm;
                            super::objective::linemod_score(&part.templates, lm, h, None)
                                .unwrap_or(0.0)
                                / 100.0
                        }
                        BaselineKind::DepthRankedIcp => {
                            (-s.terms.depth_m / params.depth_threshold_m).exp()
                        }
                    };
                    let key = if kind == BaselineKind::Top1Icp {
                        -(rank as f64)
                    } else {
                        -s.terms.depth_m
                    };
                    if best.as_ref().is_none_or(|b| key > b.0) {
                        let mut o = ObjectPose::new(
                            part.obj_id(),
                            &s.cam_t_obj,
                            score,
                            PoseSource::Line2dIcp,
                        );
                        o.symmetric = !part.model.symmetries.is_trivial();
                        o.mask_id = Some(scene.instances[i].mask_id);
                        best = Some((key, pi, o, trace.clone()));
                    }
                }
            }
            Ok((best.map(|(_, pi, o, t)| (pi, o, t)), ws.seconds))
        })
        .collect();
    let mut objects = Vec::new();
    let mut traces = Vec::new();
    let mut unposed = scene.unposed.clone();
    let mut stages = super::objective::StageSeconds::default();
    for (i, r) in per.into_iter().enumerate() {
        let (o, secs) = r?;
        stages.add(&secs);
        match o {
            Some((_, pose, trace)) => {
                objects.push(pose);
                traces.push(trace);
            }
            None => unposed.push(UnposedInstance {
                mask_id: scene.instances[i].mask_id,
                reason: NoPoseReason::AllCandidatesRejected,
                detail: "no hypothesis passed the depth threshold after ICP".into(),
            }),
        }
    }
    let total_seconds = start.elapsed().as_secs_f64();
    let mut results = PoseResults::new(objects);
    results.unposed = unposed;
    results.diagnostics = Some(ReasoningDiagnostics { total_seconds, ..Default::default() });
    Ok(MoprOutput {
        results,
        timings: Timings { total_seconds, prepare_seconds, stages },
        occlusion_history: Vec::new(),
        objects: traces,
    })
}
