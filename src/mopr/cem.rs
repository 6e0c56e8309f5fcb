//! Steps 4–8 of Algorithm 1 for one object: the multi-extremal cross-entropy method
//! (Rubinstein; `reference/algorithms.md` §6) with SaL-BGMM as its sampling model.
//!
//! ```text
//! for t2 in 1..=M:
//!     {T} ← K samples: {T*} if t2 = 1, else from the fitted SaL-BGMM; a sample outside the
//!           bounds of Eq. 15 is dropped before ICP (`BoundCheck::Sample`); local ICP each
//!     evaluate Ẽ of each (other objects at their current T'); drop those failing thresholds
//!     keep the top η
//!     fit SaL-BGMM to the kept ones if t2 < M
//! ```
//!
//! Elitism (ours, [`super::MoprParams::keep_incumbent`]): the best candidate so far is added to
//! every round's samples (and the previous outer iteration's T' to the first round's), so the
//! best Ẽ never decreases from one round to the next; the paper's loop is the same with the
//! flag off. When no candidate of a round passes, the previous round's kept set and model stay.

use std::time::Instant;

use nalgebra::Isometry3;
use rand_chacha::ChaCha8Rng;

use super::objective::{Context, Rejection, Scored, Workspace};
use super::pose_mixture::PoseMixture;
use super::{BoundCheck, MoprError};

/// What the CEM of one object found.
#[derive(Debug, Clone)]
pub struct CemOutcome {
    /// The final candidate set {T}: the kept candidates of the last round that had any,
    /// best first.
    pub candidates: Vec<Scored>,
    /// The last fitted mixture (for the uncertainty), if any fit succeeded.
    pub mixture: Option<PoseMixture>,
    /// Candidates evaluated.
    pub evaluated: usize,
    /// Candidates that passed every threshold and bound.
    pub passed: usize,
    /// Why the others were rejected.
    pub rejections: RejectionTally,
}

/// Counts of rejected candidates by reason, and the smallest L_D seen (diagnostics of
/// `NoPoseReason::AllCandidatesRejected`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RejectionTally {
    /// Outside the rotation bound.
    pub rotation_bound: usize,
    /// Outside the translation bound.
    pub translation_bound: usize,
    /// Colliding.
    pub collision: usize,
    /// L_D above the threshold.
    pub depth: usize,
    /// The smallest L_D of any evaluated candidate, m (∞ when none had one).
    pub min_depth_m: f64,
}

impl Default for RejectionTally {
    fn default() -> Self {
        Self {
            rotation_bound: 0,
            translation_bound: 0,
            collision: 0,
            depth: 0,
            min_depth_m: f64::INFINITY,
        }
    }
}

impl RejectionTally {
    /// Counts one evaluated candidate.
    pub fn count(&mut self, scored: &Scored) {
        if scored.terms.visible_px > 0 {
            self.min_depth_m = self.min_depth_m.min(scored.terms.depth_m);
        }
        if let Some(r) = scored.rejected {
            self.count_rejection(r);
        }
    }

    /// Counts one rejection (a sample rejected by a bound before it was refined and scored).
    pub fn count_rejection(&mut self, r: Rejection) {
        match r {
            Rejection::RotationBound => self.rotation_bound += 1,
            Rejection::TranslationBound => self.translation_bound += 1,
            Rejection::Collision => self.collision += 1,
            Rejection::Depth => self.depth += 1,
        }
    }

    /// Adds another tally.
    pub fn add(&mut self, o: &RejectionTally) {
        self.rotation_bound += o.rotation_bound;
        self.translation_bound += o.translation_bound;
        self.collision += o.collision;
        self.depth += o.depth;
        self.min_depth_m = self.min_depth_m.min(o.min_depth_m);
    }
}

impl std::fmt::Display for RejectionTally {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rejected: {} rotation bound, {} translation bound, {} collision, {} depth; best L_D {:.1} mm",
            self.rotation_bound,
            self.translation_bound,
            self.collision,
            self.depth,
            self.min_depth_m * 1e3
        )
    }
}

impl CemOutcome {
    /// T': the best candidate.
    pub fn best(&self) -> Option<&Scored> {
        self.candidates.first()
    }
}

/// Local ICP of the first round's samples {T*} for one object and part, in order: the
/// refined pose, or the bound that rejected the sample before ICP ([`BoundCheck::Sample`]).
/// ICP depends only on the sample and the instance's observed points, so while {T*} and its
/// bounds stay (the cache of step 3 between outer iterations) the outer iterations reuse it;
/// empty, [`run`] fills it.
pub type RefinedStart = Vec<Result<Isometry3<f64>, Rejection>>;

/// Bound test (where [`BoundCheck::Sample`] puts it) and local ICP of one sample.
fn refine_sample(
    ctx: &Context<'_>,
    sample: &Isometry3<f64>,
    ws: &mut Workspace,
) -> Result<Isometry3<f64>, Rejection> {
    if ctx.params.bound_check == BoundCheck::Sample {
        if let Some(r) = ctx.outside_bounds(sample) {
            return Err(r);
        }
    }
    Ok(ctx.refine(sample, ws))
}

/// Runs steps 4–8 from the hypotheses `start` ({T*}, refined into or from `refined_start`)
/// and an optional incumbent T'.
///
/// # Errors
/// Rendering or image errors of the evaluations.
pub fn run(
    ctx: &Context<'_>,
    start: &[Isometry3<f64>],
    refined_start: &mut RefinedStart,
    incumbent: Option<&Isometry3<f64>>,
    rng: &mut ChaCha8Rng,
    seed: u64,
    ws: &mut Workspace,
) -> Result<CemOutcome, MoprError> {
    let p = ctx.params;
    let keep = ((p.elite_fraction * p.samples as f64).ceil() as usize).max(1);
    let mut kept: Vec<Scored> = Vec::new();
    let mut mixture: Option<PoseMixture> = None;
    let mut best: Option<Scored> = None;
    let (mut evaluated, mut passed) = (0, 0);
    let mut rejections = RejectionTally::default();
    let mut samples: Vec<Isometry3<f64>> = Vec::with_capacity(p.samples + 1);
    for t2 in 1..=p.cem_iterations {
        samples.clear();
        if t2 == 1 {
            samples.extend(start.iter().take(p.samples).copied());
            if p.keep_incumbent {
                samples.extend(incumbent.copied());
            }
        } else {
            let Some(m) = &mixture else {
                break;
            };
            let t = Instant::now();
            samples.extend(m.sample(p.samples, rng));
            ws.seconds.salbgmm += t.elapsed().as_secs_f64();
        }
        let mut round: Vec<Scored> = Vec::with_capacity(samples.len() + 1);
        if t2 == 1 && refined_start.is_empty() {
            // {T*} (the first round's first samples) is refined once per cache entry.
            refined_start.extend(start.iter().take(p.samples).map(|s| refine_sample(ctx, s, ws)));
        }
        for (k, s) in samples.iter().enumerate() {
            let cached = refined_start.get(k).filter(|_| t2 == 1).copied();
            let refined = match cached.unwrap_or_else(|| refine_sample(ctx, s, ws)) {
                Ok(pose) => pose,
                Err(r) => {
                    evaluated += 1;
                    rejections.count_rejection(r);
                    continue;
                }
            };
            let scored = ctx.evaluate(&refined, ws)?;
            evaluated += 1;
            rejections.count(&scored);
            if scored.rejected.is_none() {
                passed += 1;
                round.push(scored);
            }
        }
        if p.keep_incumbent && t2 > 1 {
            // The best so far, already refined and scored in this outer iteration's context.
            round.extend(best);
        }
        if round.is_empty() {
            continue;
        }
        round.sort_by(|a, b| b.elbo.total_cmp(&a.elbo));
        round.truncate(keep);
        if best.as_ref().is_none_or(|b| round[0].elbo > b.elbo) {
            best = Some(round[0]);
        }
        kept = round;
        if t2 < p.cem_iterations {
            let t = Instant::now();
            let poses: Vec<Isometry3<f64>> = kept.iter().map(|s| s.cam_t_obj).collect();
            let seed_t2 = seed.wrapping_add(t2 as u64);
            if let Ok(m) = PoseMixture::fit(
                &poses,
                &ctx.part.model.symmetries,
                p.ablation.mixture,
                p.max_components,
                seed_t2,
            ) {
                mixture = Some(m);
            }
            ws.seconds.salbgmm += t.elapsed().as_secs_f64();
        }
    }
    Ok(CemOutcome { candidates: kept, mixture, evaluated, passed, rejections })
}
