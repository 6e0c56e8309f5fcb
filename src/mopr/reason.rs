//! The outer loop of Algorithm 1 (steps 1–9) over every object of a tote, and the typed
//! result (paper §III-B, DESIGN §5.4):
//!
//! ```text
//! for t1 in 1..=N:
//!     update p(u) (Eq. 13)                       — from T' of the previous iteration
//!     {T*} ← top-K poses by L*                   — [`super::hypotheses`]
//!     steps 4–8 (CEM with local ICP)             — [`super::cem`]
//!     T' ← best candidate per object
//! ```
//!
//! Objects are updated together (Jacobi): within an outer iteration every object's CEM sees
//! the others at their T' of the previous iteration, so the objects run in parallel and the
//! result does not depend on their order or the thread count (each object draws from its own
//! seeded RNG). In the first iteration no object has a T' yet, so the pair terms (collision,
//! boundary) start in the second. A last consistency pass removes collisions the parallel
//! update may leave between final poses: objects are fixed in order of Ẽ, and each takes its
//! best candidate that does not collide with the objects already fixed.
//!
//! The score of each pose is [`super::report`]'s.
//!
//! An object whose context has not changed since it was last reasoned (the same expected
//! occluders, its neighbours where they were) is not re-run ([`MoprParams::skip_settled`]).

use std::time::Instant;

use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::cem::{self, CemOutcome, RejectionTally};
use super::collision::collision_loss;
use super::objective::{linemod_score, Context, Neighbour, Scored, StageSeconds, Workspace};
use super::occlusion::OcclusionLatents;
use super::pose_mixture::PoseMixture;
use super::scene::{MoprFrame, Scene};
use super::{hypotheses, MoprError, MoprParams, Objective, PartModel};
use crate::linemod::templates::TemplateSet;
use crate::results::{
    ObjectPose, OcclusionLatent, PoseResults, ReasoningDiagnostics, StageTiming, UnposedInstance,
};

/// Wall and per-stage time of one image.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    /// Wall time, s.
    pub total_seconds: f64,
    /// Preparation of the image (masks, clouds, LINE-2D crops, boundaries), s.
    pub prepare_seconds: f64,
    /// Per-stage CPU seconds, summed over worker threads.
    pub stages: StageSeconds,
}

/// What one object ended with.
#[derive(Debug, Clone)]
pub struct ObjectTrace {
    /// Its mask id.
    pub mask_id: u32,
    /// Index of the part in the `parts` slice (mixed totes), when posed.
    pub part: Option<usize>,
    /// {T*} of the last outer iteration, for the posed part.
    pub hypotheses: Vec<Isometry3<f64>>,
    /// Final candidate set, best first.
    pub candidates: Vec<Scored>,
    /// Candidates evaluated over all iterations.
    pub evaluated: usize,
    /// Candidates that passed.
    pub passed: usize,
    /// A refinement from its previous candidates kept none and escalated to step 3 and the
    /// full CEM ([`WarmObject::escalate`]).
    pub escalated: bool,
    /// Consecutive incremental updates in which this instance, unchanged, was reasoned again
    /// (no pose before, or a pose below the keep score) and is still unposed or below the
    /// keep score ([`super::incremental`]); 0 from a full run.
    pub rechecks: u32,
}

/// MoPR's output for one image.
#[derive(Debug, Clone)]
pub struct MoprOutput {
    /// The typed result (poses, scores, uncertainty, candidates, unposed, diagnostics).
    pub results: PoseResults,
    /// Times.
    pub timings: Timings,
    /// p(u) used in each outer iteration (index 0 = the initial 0.5), and a last E-step
    /// from the final poses.
    pub occlusion_history: Vec<Vec<OcclusionLatent>>,
    /// Per object, in the order of the prepared instances.
    pub objects: Vec<ObjectTrace>,
}

/// The state of one object after an outer iteration.
#[derive(Debug, Clone)]
pub(super) struct State {
    pub(super) part: usize,
    pub(super) outcome: CemOutcome,
    pub(super) hypotheses: Vec<Isometry3<f64>>,
}

impl State {
    pub(super) fn best(&self) -> Option<&Scored> {
        self.outcome.best()
    }

    /// The state of an object carried over from a previous frame.
    fn carried(part: usize, candidates: &[Scored], hypotheses: &[Isometry3<f64>]) -> Self {
        Self {
            part,
            outcome: CemOutcome {
                candidates: candidates.to_vec(),
                mixture: None,
                evaluated: 0,
                passed: 0,
                rejections: RejectionTally::default(),
            },
            hypotheses: hypotheses.to_vec(),
        }
    }
}

/// What a kept object reports: its previous pose or its previous reason for having none.
#[derive(Debug, Clone)]
pub enum KeptReport {
    /// The previous pose, untouched (its mask id is updated to the new frame's).
    Pose(Box<ObjectPose>),
    /// The previous reason, for an instance that had no pose.
    Unposed(UnposedInstance),
}

/// An object whose result is carried over unchanged from the previous frame
/// ([`super::incremental`]): it is not reasoned again, but constrains the others at its T'.
#[derive(Debug, Clone)]
pub struct KeptObject {
    /// Index of its part in the `parts` slice, when it had a candidate set.
    pub part: Option<usize>,
    /// Its previous final candidate set, T' first.
    pub candidates: Vec<Scored>,
    /// Its previous {T*}.
    pub hypotheses: Vec<Isometry3<f64>>,
    /// What it reports.
    pub report: KeptReport,
}

/// An object re-reasoned from its previous result ([`super::incremental`]): only its previous
/// part is tried, its previous T' is the incumbent from the first iteration (and the pose the
/// others see meanwhile).
#[derive(Debug, Clone)]
pub struct WarmObject {
    /// Index of its part in the `parts` slice.
    pub part: usize,
    /// Its previous final candidate set, T' first.
    pub candidates: Vec<Scored>,
    /// Its previous {T*}.
    pub hypotheses: Vec<Isometry3<f64>>,
    /// `false`: the object did not move, so step 3 is not re-run — the first CEM round
    /// starts from the previous final candidates (bounds refitted to the previous {T*}) and
    /// the CEM runs [`Plan::warm_cem_iterations`] rounds; if none of them passes, step 3 and
    /// the full CEM run after all. `true`: it moved; step 3 runs afresh on the new
    /// frame and the CEM runs its full M rounds, with the previous T' as incumbent.
    pub relocalize: bool,
    /// When a refinement (`relocalize == false`) keeps no candidate: `true` escalates to
    /// step 3 afresh and the full CEM; `false` keeps the previous candidates (the object's
    /// surroundings did not change, [`super::incremental::IncrementalParams::escalate_unchanged`]).
    pub escalate: bool,
}

/// How one object enters the outer loop.
#[derive(Debug, Clone)]
pub enum ObjectStart {
    /// From scratch (every object of a full run).
    Fresh,
    /// Carried over unchanged.
    Kept(KeptObject),
    /// Re-reasoned from its previous result.
    Warm(WarmObject),
}

/// What the outer loop runs: per prepared instance how it starts, the initial p(u), the
/// number of outer iterations and the CEM rounds of warm objects that did not move.
#[derive(Debug, Clone)]
pub struct Plan {
    /// One per instance of the scene.
    pub starts: Vec<ObjectStart>,
    /// p(u) before the first iteration.
    pub latents: OcclusionLatents,
    /// Outer iterations.
    pub outer_iterations: usize,
    /// CEM rounds of a [`WarmObject`] with `relocalize == false`.
    pub warm_cem_iterations: usize,
}

impl Plan {
    /// Algorithm 1 as written: every object fresh, every p(u) at 0.5, N iterations.
    pub fn full(scene: &Scene, params: &MoprParams) -> Self {
        Self {
            starts: vec![ObjectStart::Fresh; scene.instances.len()],
            latents: OcclusionLatents::new(scene.pairs.iter().map(|p| (p.i, p.j))),
            outer_iterations: params.outer_iterations,
            warm_cem_iterations: params.cem_iterations,
        }
    }
}

fn object_seed(seed: u64, i: usize, t1: usize, part: usize) -> u64 {
    // SplitMix64 of the combined indices: independent streams per object and iteration.
    let mut z = seed ^ ((i as u64) << 32) ^ ((t1 as u64) << 16) ^ part as u64;
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Objects whose current pose may interact with object i: neighbours by mask, and any posed
/// object whose bounding sphere reaches i's render window.
fn neighbours_of<'a>(
    scene: &Scene,
    i: usize,
    parts: &[&'a PartModel],
    states: &[Option<State>],
) -> Vec<Neighbour<'a>> {
    let win = scene.instances[i].window;
    let k = &scene.intrinsics;
    let mut v = Vec::new();
    for (j, s) in states.iter().enumerate() {
        if j == i {
            continue;
        }
        let (Some(s), Some(best)) = (s, s.as_ref().and_then(State::best)) else {
            continue;
        };
        let part = &parts[s.part];
        let t = best.cam_t_obj.translation.vector;
        if t.z <= 0.0 {
            continue;
        }
        let r_px = k.fx.max(k.fy) * part.collision.radius_m() / t.z;
        let (u, vv) = (k.fx * t.x / t.z + k.cx, k.fy * t.y / t.z + k.cy);
        let hits = u + r_px >= f64::from(win.x0)
            && u - r_px <= f64::from(win.x0 + win.width)
            && vv + r_px >= f64::from(win.y0)
            && vv - r_px <= f64::from(win.y0 + win.height);
        if hits || scene.pair(i, j).is_some() {
            v.push(Neighbour { index: j, part, cam_t_obj: best.cam_t_obj });
        }
    }
    v
}

/// What object i's steps 3–8 depended on: its expected occluders and its neighbours' T'.
#[derive(Debug, Clone, PartialEq)]
struct ContextKey {
    occluders: Vec<usize>,
    neighbours: Vec<(usize, Isometry3<f64>)>,
}

impl ContextKey {
    fn of(
        scene: &Scene,
        i: usize,
        parts: &[&PartModel],
        states: &[Option<State>],
        latents: &OcclusionLatents,
    ) -> Self {
        let neighbours =
            neighbours_of(scene, i, parts, states).iter().map(|n| (n.index, n.cam_t_obj)).collect();
        Self { occluders: latents.occluders_of(i), neighbours }
    }

    /// The same occluders and neighbours, each posed within the settle tolerances.
    fn settled(&self, before: &ContextKey, params: &MoprParams) -> bool {
        self.occluders == before.occluders
            && self.neighbours.len() == before.neighbours.len()
            && self.neighbours.iter().zip(&before.neighbours).all(|((a, pa), (b, pb))| {
                let d = pa.inverse() * pb;
                a == b
                    && d.translation.vector.norm() < params.settle_translation_m
                    && d.rotation.angle() < params.settle_rotation_rad
            })
    }
}

/// Step 3's output for one object and part, reused while the expected occlusion mask (the
/// set of occluders) does not change: {T*} and the bounds fitted to it.
#[derive(Debug, Clone)]
struct Hypotheses {
    occluders: Vec<usize>,
    start: Vec<Isometry3<f64>>,
    bounds: Option<super::pose_mixture::Bounds>,
    /// Local ICP of `start` (filled by the first CEM from it).
    refined: cem::RefinedStart,
    /// Carried over from the previous frame: kept whatever the occluders become.
    pinned: bool,
}

/// One object's steps 3–8 for every part; the best part's outcome, and whether a refinement
/// escalated. `cache[p]` keeps step 3 of part p between outer iterations; a pinned entry (a
/// warm object's previous candidates) runs the CEM with `warm`'s rounds and, when it keeps no
/// candidate, escalates to step 3 afresh if `escalate` (else the object finds nothing and
/// keeps its previous state); `only_part` restricts the parts tried.
#[allow(clippy::too_many_arguments)]
fn reason_object(
    scene: &Scene,
    i: usize,
    parts: &[&PartModel],
    states: &[Option<State>],
    latents: &OcclusionLatents,
    t1: usize,
    (params, warm, only_part, escalate): (&MoprParams, Option<&MoprParams>, Option<usize>, bool),
    cache: &mut [Option<Hypotheses>],
    ws: &mut Workspace,
) -> Result<(Option<State>, bool), MoprError> {
    let occluders = latents.occluders_of(i);
    let expected_mask = if params.ablation.objective == Objective::OriginalElbo {
        scene.occluded_boundary(i, &occluders, lm_dilation(parts))?
    } else {
        None
    };
    let incumbent = states[i].as_ref().and_then(|s| s.best().map(|b| (s.part, b.cam_t_obj)));
    let mut best: Option<State> = None;
    let mut escalated = false;
    for (pi, part) in parts.iter().enumerate() {
        let seed = object_seed(params.seed, i, t1, pi);
        if only_part.is_some_and(|p| p != pi) {
            continue;
        }
        // A refinement from the previous candidates (incremental runs) that keeps none of
        // them escalates to step 3 afresh and the full CEM (when `escalate`).
        for _attempt in 0..2 {
            let fresh = cache[pi].as_ref().is_none_or(|h| !h.pinned && h.occluders != occluders);
            if fresh {
                let start = hypotheses::top_k(scene, i, part, &occluders, params, ws)?;
                let bounds = fit_bounds(&start, part, params, seed, ws);
                cache[pi] = Some(Hypotheses {
                    occluders: occluders.clone(),
                    start,
                    bounds,
                    refined: Vec::new(),
                    pinned: false,
                });
            }
            let Some(h) = cache[pi].as_mut() else { break };
            let (start, bounds, pinned) = (&h.start, &h.bounds, h.pinned);
            if start.is_empty() {
                break;
            }
            let cem_params = if pinned { warm.unwrap_or(params) } else { params };
            let neighbours = neighbours_of(scene, i, parts, states);
            let ctx = Context::new(
                scene,
                i,
                part,
                neighbours,
                bounds.as_ref(),
                expected_mask.as_ref(),
                cem_params,
                ws,
            )?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let inc = incumbent.filter(|(p, _)| *p == pi).map(|(_, pose)| pose);
            let outcome = cem::run(&ctx, start, &mut h.refined, inc.as_ref(), &mut rng, seed, ws)?;
            if pinned && outcome.best().is_none() {
                if !escalate {
                    break;
                }
                escalated = true;
                cache[pi] = None;
                continue;
            }
            let better = match (&best, outcome.best()) {
                (_, None) => false,
                (None, Some(_)) => true,
                (Some(b), Some(o)) => b.best().is_none_or(|bb| o.elbo > bb.elbo),
            };
            if better || best.is_none() {
                best = Some(State { part: pi, outcome, hypotheses: start.clone() });
            }
            break;
        }
    }
    Ok((best, escalated))
}

/// What one object's run in an outer iteration returns: its new state (`None`: not run or
/// nothing found), whether a refinement escalated, its stage times.
type ObjectRun = (Option<State>, bool, StageSeconds);

/// The bounding regions of Eq. 15 from {T*}: SaL-BGMM fitted to it, nσ with the floors
/// ([`MoprParams::bound_rotation_sigma_steps`], [`MoprParams::bound_translation_sigma_m`]);
/// `None` without hypotheses or when the fit fails.
fn fit_bounds(
    start: &[Isometry3<f64>],
    part: &PartModel,
    params: &MoprParams,
    seed: u64,
    ws: &mut Workspace,
) -> Option<super::pose_mixture::Bounds> {
    if start.is_empty() {
        return None;
    }
    let t = Instant::now();
    let bounds = PoseMixture::fit(
        start,
        &part.model.symmetries,
        params.ablation.mixture,
        params.max_components,
        seed,
    )
    .ok()
    .map(|m| {
        m.bounds(
            params.bound_sigma,
            params.bound_rotation_sigma_steps * part.templates.sampling_step_rad(),
            params.bound_translation_sigma_m,
        )
    });
    ws.seconds.salbgmm += t.elapsed().as_secs_f64();
    bounds
}

/// T0 of the parts' LINE-2D pyramid: the dilation of occluded boundaries for pose scoring.
fn lm_dilation(parts: &[&PartModel]) -> usize {
    parts.first().and_then(|p| p.templates.params().line2d.t_pyramid.first().copied()).unwrap_or(0)
}

/// Eq. 13 scores of object x at its T' with O_s(x, y) unmasked / masked.
fn masked_scores(
    scene: &Scene,
    x: usize,
    y: usize,
    parts: &[&PartModel],
    states: &[Option<State>],
    latents: &OcclusionLatents,
) -> Option<[f64; 2]> {
    let s = states[x].as_ref()?;
    let pose = s.best()?.cam_t_obj;
    let templates: &TemplateSet = &parts[s.part].templates;
    let lm = &scene.instances[x].lm;
    let dil = lm_dilation(parts);
    let others: Vec<usize> = latents.occluders_of(x).into_iter().filter(|&o| o != y).collect();
    let mut with = others.clone();
    with.push(y);
    let m0 = scene.occluded_boundary(x, &others, dil).ok()?;
    let m1 = scene.occluded_boundary(x, &with, dil).ok()?;
    let r0 = linemod_score(templates, lm, &pose, m0.as_ref())?;
    let r1 = linemod_score(templates, lm, &pose, m1.as_ref())?;
    Some([r0, r1])
}

/// Removes collisions between final poses (module docs): returns the chosen candidate index
/// per object (`None`: every candidate collides).
fn resolve_collisions(
    parts: &[&PartModel],
    states: &[Option<State>],
    kept: &[bool],
    enabled: bool,
) -> Vec<Option<usize>> {
    let mut order: Vec<usize> =
        (0..states.len()).filter(|&i| states[i].as_ref().and_then(State::best).is_some()).collect();
    order.sort_by(|&a, &b| {
        let e = |i: usize| {
            states[i].as_ref().and_then(State::best).map_or(f64::NEG_INFINITY, |s| s.elbo)
        };
        kept[b].cmp(&kept[a]).then(e(b).total_cmp(&e(a))).then(a.cmp(&b))
    });
    let mut chosen: Vec<Option<usize>> = vec![None; states.len()];
    let mut fixed: Vec<(usize, Isometry3<f64>)> = Vec::new();
    for i in order {
        let Some(s) = &states[i] else { continue };
        let part = &parts[s.part];
        // A kept object keeps its T' (the previous frame's resolution already holds it).
        let pick = s.outcome.candidates.iter().position(|c| {
            kept[i]
                || !enabled
                || fixed.iter().all(|(j, pose)| {
                    let pj = &parts[states[*j].as_ref().map_or(0, |s| s.part)];
                    collision_loss(&part.collision, &c.cam_t_obj, &pj.collision, pose) == 0.0
                })
        });
        if let Some(k) = pick {
            fixed.push((i, s.outcome.candidates[k].cam_t_obj));
        }
        chosen[i] = pick;
    }
    chosen
}

/// MoPR on one image (module docs): every instance of `frame.masks` against `parts` (one
/// part type per tote in the paper; several for mixed totes, each instance then takes the
/// part whose best candidate has the highest Ẽ).
///
/// # Errors
/// Invalid parameters, a frame that does not match its intrinsics, templates of another
/// camera, rendering or image errors. Instances that cannot be posed are not errors.
pub fn reason(
    frame: &MoprFrame<'_>,
    parts: &[&PartModel],
    params: &MoprParams,
) -> Result<MoprOutput, MoprError> {
    params.validate()?;
    let start = Instant::now();
    let scene = Scene::prepare(frame, parts, params)?;
    let prepare_seconds = start.elapsed().as_secs_f64();
    let plan = Plan::full(&scene, params);
    solve(&scene, parts, params, plan, start, prepare_seconds)
}

/// {T*} of a warm object that did not move, as step 3's cache holds it: its previous
/// final candidates (the CEM's first round re-refines and re-scores them in the new frame),
/// with the bounds refitted to its previous {T*}.
fn warm_hypotheses(
    w: &WarmObject,
    part: &PartModel,
    params: &MoprParams,
    seed: u64,
    ws: &mut Workspace,
) -> Hypotheses {
    let bounds = fit_bounds(&w.hypotheses, part, params, seed, ws);
    let start = w.candidates.iter().map(|c| c.cam_t_obj).collect();
    Hypotheses { occluders: Vec::new(), start, bounds, refined: Vec::new(), pinned: true }
}

/// Steps 1–9 on a prepared image as `plan` says (a full run: [`Plan::full`]); `start` is
/// when the image's run began, `prepare_seconds` what preparing it took.
///
/// # Errors
/// As [`reason`].
pub fn solve(
    scene: &Scene,
    parts: &[&PartModel],
    params: &MoprParams,
    plan: Plan,
    start: Instant,
    prepare_seconds: f64,
) -> Result<MoprOutput, MoprError> {
    params.validate()?;
    let n = scene.instances.len();
    if plan.starts.len() != n {
        return Err(MoprError::InvalidParams {
            field: "plan.starts",
            value: plan.starts.len().to_string(),
            reason: "must have one entry per prepared instance",
        });
    }
    let warm_params = MoprParams { cem_iterations: plan.warm_cem_iterations, ..params.clone() };
    warm_params.validate()?;
    let Plan { starts, mut latents, outer_iterations, .. } = plan;
    let mask_id = |i: usize| scene.instances[i].mask_id;
    let mut history = Vec::new();
    let mut states: Vec<Option<State>> = starts
        .iter()
        .map(|st| match st {
            ObjectStart::Fresh => None,
            ObjectStart::Kept(k) => k.part.map(|p| State::carried(p, &k.candidates, &k.hypotheses)),
            ObjectStart::Warm(w) => Some(State::carried(w.part, &w.candidates, &w.hypotheses)),
        })
        .collect();
    let kept: Vec<bool> = starts.iter().map(|s| matches!(s, ObjectStart::Kept(_))).collect();
    let mut stages = StageSeconds::default();
    let mut evaluated = vec![0usize; n];
    let mut passed = vec![0usize; n];
    let mut rejections = vec![RejectionTally::default(); n];
    let mut escalated = vec![false; n];
    let mut caches: Vec<Vec<Option<Hypotheses>>> = vec![vec![None; parts.len()]; n];
    {
        let mut ws = Workspace::new();
        for (i, st) in starts.iter().enumerate() {
            if let ObjectStart::Warm(w) = st {
                if let (false, Some(part)) = (w.relocalize, parts.get(w.part)) {
                    let seed = object_seed(params.seed, i, 0, w.part);
                    caches[i][w.part] = Some(warm_hypotheses(w, part, params, seed, &mut ws));
                }
            }
        }
        stages.add(&ws.seconds);
    }
    let mut last_keys: Vec<Option<ContextKey>> = vec![None; n];
    for t1 in 1..=outer_iterations {
        if t1 > 1 && params.ablation.occlusion_em {
            let t = Instant::now();
            let snapshot = latents.clone();
            latents.update(params.gamma_l, |x, y| {
                masked_scores(scene, x, y, parts, &states, &snapshot)
            });
            stages.linemod_scores += t.elapsed().as_secs_f64();
        }
        history.push(latents.to_records(mask_id));
        let keys: Vec<ContextKey> =
            (0..n).map(|i| ContextKey::of(scene, i, parts, &states, &latents)).collect();
        let run: Vec<bool> = (0..n)
            .map(|i| {
                let settled = params.skip_settled
                    && states[i].is_some()
                    && last_keys[i].as_ref().is_some_and(|before| keys[i].settled(before, params));
                !kept[i] && !settled
            })
            .collect();
        let results: Vec<Result<ObjectRun, MoprError>> = caches
            .par_iter_mut()
            .enumerate()
            .map_init(Workspace::new, |ws, (i, cache)| {
                if !run[i] {
                    return Ok((None, false, StageSeconds::default()));
                }
                ws.seconds = StageSeconds::default();
                let setup = match &starts[i] {
                    ObjectStart::Warm(w) => (params, Some(&warm_params), Some(w.part), w.escalate),
                    _ => (params, None, None, true),
                };
                let (r, esc) =
                    reason_object(scene, i, parts, &states, &latents, t1, setup, cache, ws)?;
                Ok((r, esc, ws.seconds))
            })
            .collect();
        for (i, key) in keys.into_iter().enumerate() {
            if run[i] {
                last_keys[i] = Some(key);
            }
        }
        let mut next = Vec::with_capacity(n);
        for (i, r) in results.into_iter().enumerate() {
            let (s, esc, secs) = r?;
            stages.add(&secs);
            escalated[i] |= esc;
            if let Some(s) = &s {
                evaluated[i] += s.outcome.evaluated;
                passed[i] += s.outcome.passed;
                rejections[i].add(&s.outcome.rejections);
            }
            // An object that found nothing this iteration keeps its previous state.
            next.push(s.or_else(|| states[i].clone()));
        }
        states = next;
    }
    if params.ablation.occlusion_em && outer_iterations > 0 {
        let t = Instant::now();
        let snapshot = latents.clone();
        latents
            .update(params.gamma_l, |x, y| masked_scores(scene, x, y, parts, &states, &snapshot));
        stages.linemod_scores += t.elapsed().as_secs_f64();
    }
    history.push(latents.to_records(mask_id));
    let chosen = resolve_collisions(parts, &states, &kept, params.ablation.collision);
    let counts = super::report::Counts {
        evaluated: &evaluated,
        passed: &passed,
        rejections: &rejections,
        escalated: &escalated,
    };
    let (objects, unposed, traces) =
        super::report::report(scene, parts, params, &starts, &states, &chosen, &counts);
    let total_seconds = start.elapsed().as_secs_f64();
    let mut stage_rows: Vec<StageTiming> =
        vec![StageTiming { stage: "prepare".into(), seconds: prepare_seconds }];
    stage_rows.extend(
        stages.rows().iter().map(|&(stage, seconds)| StageTiming { stage: stage.into(), seconds }),
    );
    let mut results = PoseResults::new(objects);
    results.unposed = unposed;
    results.diagnostics = Some(ReasoningDiagnostics {
        total_seconds,
        stages: stage_rows,
        outer_iterations: outer_iterations as u32,
        occlusion: history.last().cloned().unwrap_or_default(),
        ..ReasoningDiagnostics::default()
    });
    Ok(MoprOutput {
        results,
        timings: Timings { total_seconds, prepare_seconds, stages },
        occlusion_history: history,
        objects: traces,
    })
}
