//! One-to-one matching of pose estimates to ground-truth instances and the pseudo-label
//! statistics of the paper (Tab. 1 / Fig. 7: precision and recall of ADD-S < 0.1·d; Tab. 2:
//! accuracy of ADD-S(0.1d) as in FFB6D).
//!
//! Matching follows the BOP toolkit: within each (scene, image, object), estimates are taken
//! in order of decreasing score, and each is matched to the still-unmatched GT instance with
//! the lowest error, provided that error is below the correctness threshold. Every GT
//! instance takes part in matching, however little of it is visible.
//!
//! **Visibility rule** (DESIGN.md §8, issue #12): what counts depends on each GT instance's
//! visible fraction (`visib_fract` of `scene_gt_info.json`):
//! * recall is over the instances with `visib_fract` ≥ [`MatchParams::min_visib`] (default
//!   0.5: the parts a robot could pick), and, reported beside it, over the instances ≥
//!   [`MatchParams::ignore_below_visib`] (0.1: the BOP targets);
//! * an estimate matched to an instance under `ignore_below_visib` counts neither way (it is
//!   right, but nobody asked for it); precision is over all other estimates, so a correct
//!   estimate of a 30 %-visible part still counts for precision at `min_visib` 0.5;
//! * an instance of unknown visibility (`None`) counts as fully visible.

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use serde::Serialize;

use super::pose_error::{is_correct, AddsEvaluator};
use super::results_csv::Estimate;

/// Errors of matching.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MatchingError {
    /// An estimate or GT instance names an object without an evaluation model.
    #[error("no model for obj_id {0} (not in models_info.json / models dir)")]
    UnknownObject(u32),
    /// A visibility threshold outside [0, 1].
    #[error("matching parameter `{field}` = {value} is invalid: expected a fraction in [0, 1]")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// A ground-truth instance, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct GtInstance {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Index of the instance in `scene_gt.json`'s list for the image.
    pub gt_index: usize,
    /// GT pose.
    pub cam_t_obj: Isometry3<f64>,
    /// Visible fraction (`scene_gt_info.json`'s `visib_fract`); `None` = unknown, counted as
    /// fully visible.
    pub visib_fract: Option<f64>,
}

impl GtInstance {
    fn visible_at_least(&self, fraction: f64) -> bool {
        self.visib_fract.is_none_or(|v| v >= fraction)
    }
}

/// What evaluation needs to know of one object.
#[derive(Debug)]
pub struct ObjectEval {
    /// ADD/ADD-S evaluator over the model points.
    pub evaluator: AddsEvaluator,
    /// Model diameter, metres.
    pub diameter_m: f64,
    /// Use ADD-S (true for symmetric parts) rather than ADD.
    pub symmetric: bool,
}

/// Parameters of matching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// Correct when error < this × diameter (BOP/FFB6D: 0.1).
    pub correct_fraction: f64,
    /// Use ADD-S for every object (the paper's ADD-S(0.1d)), not only symmetric ones.
    pub adds_for_all: bool,
    /// Recall counts GT instances at least this visible (module docs; default 0.5).
    pub min_visib: f64,
    /// Estimates matched to instances less visible than this count neither way; recall over
    /// the instances at least this visible is reported too (BOP: 0.1).
    pub ignore_below_visib: f64,
}

/// Default [`MatchParams::min_visib`]: parts at least half visible, those a robot could pick.
pub const DEFAULT_MIN_VISIB: f64 = 0.5;
/// BOP's visibility threshold of evaluation targets ([`MatchParams::ignore_below_visib`]).
pub const BOP_MIN_VISIB: f64 = 0.1;

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            correct_fraction: super::pose_error::DEFAULT_CORRECT_FRACTION_OF_DIAMETER,
            adds_for_all: true,
            min_visib: DEFAULT_MIN_VISIB,
            ignore_below_visib: BOP_MIN_VISIB,
        }
    }
}

impl MatchParams {
    /// Checks the visibility thresholds.
    ///
    /// # Errors
    /// [`MatchingError::Param`] for a threshold outside [0, 1].
    pub fn validate(&self) -> Result<(), MatchingError> {
        for (field, value) in
            [("min_visib", self.min_visib), ("ignore_below_visib", self.ignore_below_visib)]
        {
            if !(0.0..=1.0).contains(&value) {
                return Err(MatchingError::Param { field, value });
            }
        }
        if !(self.correct_fraction > 0.0 && self.correct_fraction <= 1.0) {
            return Err(MatchingError::Param {
                field: "correct_fraction",
                value: self.correct_fraction,
            });
        }
        Ok(())
    }
}

/// Counts and rates for a set of instances (module docs: the visibility rule).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Counts {
    /// GT instances at least `min_visib` visible: the recall denominator.
    pub n_gt: usize,
    /// Estimates counted for precision: all but the ignored ones.
    pub n_est: usize,
    /// Counted estimates matched to a GT instance with error under the threshold.
    pub n_correct: usize,
    /// GT instances at least `min_visib` visible that an estimate matched.
    pub n_found: usize,
    /// Estimates matched to an instance under `ignore_below_visib` (counted neither way).
    pub n_ignored: usize,
    /// GT instances at least `ignore_below_visib` visible (the BOP targets).
    pub n_gt_targets: usize,
    /// Of those, matched.
    pub n_found_targets: usize,
    /// `100 · n_correct / n_est` (0 when there are no estimates).
    pub precision: f64,
    /// `100 · n_found / n_gt` (0 when there is no GT).
    pub recall: f64,
    /// `100 · n_found_targets / n_gt_targets`: recall over the BOP targets.
    pub recall_targets: f64,
}

fn percent(part: usize, whole: usize) -> f64 {
    if whole > 0 {
        100.0 * part as f64 / whole as f64
    } else {
        0.0
    }
}

impl Counts {
    fn finish(mut self) -> Self {
        self.precision = percent(self.n_correct, self.n_est);
        self.recall = percent(self.n_found, self.n_gt);
        self.recall_targets = percent(self.n_found_targets, self.n_gt_targets);
        self
    }

    fn add(&mut self, o: &Counts) {
        self.n_gt += o.n_gt;
        self.n_est += o.n_est;
        self.n_correct += o.n_correct;
        self.n_found += o.n_found;
        self.n_ignored += o.n_ignored;
        self.n_gt_targets += o.n_gt_targets;
        self.n_found_targets += o.n_found_targets;
    }
}

/// A match between an estimate and a GT instance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MatchRecord {
    /// Index into the estimates slice.
    pub estimate: usize,
    /// Index into the GT slice.
    pub gt: usize,
    /// The pose error, metres.
    pub error_m: f64,
    /// The GT instance is under `ignore_below_visib` visible: counted neither way.
    pub ignored: bool,
}

/// The evaluation report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// All objects together.
    pub overall: Counts,
    /// Per object id.
    pub per_object: BTreeMap<u32, Counts>,
    /// The matches made.
    #[serde(skip)]
    pub matches: Vec<MatchRecord>,
}

/// Matches estimates to GT and counts (see the module docs).
///
/// # Errors
/// [`MatchingError::UnknownObject`] when an object has no entry in `objects`;
/// [`MatchingError::Param`] for invalid visibility thresholds.
pub fn evaluate(
    estimates: &[Estimate],
    gt: &[GtInstance],
    objects: &BTreeMap<u32, ObjectEval>,
    params: &MatchParams,
) -> Result<EvalReport, MatchingError> {
    params.validate()?;
    type Key = (u32, u32, u32);
    let mut gt_by: BTreeMap<Key, Vec<usize>> = BTreeMap::new();
    for (i, g) in gt.iter().enumerate() {
        if !objects.contains_key(&g.obj_id) {
            return Err(MatchingError::UnknownObject(g.obj_id));
        }
        gt_by.entry((g.scene_id, g.im_id, g.obj_id)).or_default().push(i);
    }
    let mut est_by: BTreeMap<Key, Vec<usize>> = BTreeMap::new();
    for (i, e) in estimates.iter().enumerate() {
        if !objects.contains_key(&e.obj_id) {
            return Err(MatchingError::UnknownObject(e.obj_id));
        }
        est_by.entry((e.scene_id, e.im_id, e.obj_id)).or_default().push(i);
    }
    let mut per_object: BTreeMap<u32, Counts> = BTreeMap::new();
    for g in gt {
        let c = per_object.entry(g.obj_id).or_default();
        c.n_gt += usize::from(g.visible_at_least(params.min_visib));
        c.n_gt_targets += usize::from(g.visible_at_least(params.ignore_below_visib));
    }
    for e in estimates {
        per_object.entry(e.obj_id).or_default().n_est += 1;
    }
    let mut matches = Vec::new();
    for (key, mut est_ids) in est_by {
        let Some(gt_ids) = gt_by.get(&key) else { continue };
        let Some(obj) = objects.get(&key.2) else {
            return Err(MatchingError::UnknownObject(key.2));
        };
        let use_adds = params.adds_for_all || obj.symmetric;
        est_ids.sort_by(|&a, &b| estimates[b].score.total_cmp(&estimates[a].score).then(a.cmp(&b)));
        let mut taken = vec![false; gt_ids.len()];
        for ei in est_ids {
            let e = &estimates[ei];
            let mut best: Option<(usize, f64)> = None;
            for (slot, &gi) in gt_ids.iter().enumerate() {
                if taken[slot] {
                    continue;
                }
                let err = obj.evaluator.ad(&e.cam_t_obj, &gt[gi].cam_t_obj, use_adds);
                if is_correct(err, obj.diameter_m, params.correct_fraction)
                    && best.is_none_or(|(_, b)| err < b)
                {
                    best = Some((slot, err));
                }
            }
            if let Some((slot, err)) = best {
                taken[slot] = true;
                let g = &gt[gt_ids[slot]];
                let ignored = !g.visible_at_least(params.ignore_below_visib);
                matches.push(MatchRecord { estimate: ei, gt: gt_ids[slot], error_m: err, ignored });
                let c = per_object.entry(key.2).or_default();
                if ignored {
                    c.n_est -= 1;
                    c.n_ignored += 1;
                } else {
                    c.n_correct += 1;
                }
                c.n_found += usize::from(g.visible_at_least(params.min_visib));
                c.n_found_targets += usize::from(!ignored);
            }
        }
    }
    let mut overall = Counts::default();
    for c in per_object.values_mut() {
        overall.add(c);
        *c = c.finish();
    }
    Ok(EvalReport { overall: overall.finish(), per_object, matches })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    fn objects() -> BTreeMap<u32, ObjectEval> {
        let pts: Vec<Point3<f64>> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.1;
                Point3::new(0.02 * a.cos(), 0.015 * a.sin(), 0.01 * (a * 0.37).sin())
            })
            .collect();
        let mut m = BTreeMap::new();
        m.insert(
            1,
            ObjectEval {
                evaluator: AddsEvaluator::new(&pts).unwrap(),
                diameter_m: 0.05,
                symmetric: false,
            },
        );
        m
    }

    fn gt(n: usize) -> Vec<GtInstance> {
        (0..n)
            .map(|i| GtInstance {
                scene_id: 0,
                im_id: 0,
                obj_id: 1,
                gt_index: i,
                cam_t_obj: Isometry3::from_parts(
                    Translation3::new(0.1 * i as f64, 0.0, 0.7),
                    UnitQuaternion::from_euler_angles(0.2 * i as f64, 0.1, 0.0),
                ),
                visib_fract: None,
            })
            .collect()
    }

    /// GT 0..4 with visible fractions 1.0, 0.05, 0.3, 0.6.
    fn gt_with_visibility() -> Vec<GtInstance> {
        let mut g = gt(4);
        for (x, v) in g.iter_mut().zip([1.0, 0.05, 0.3, 0.6]) {
            x.visib_fract = Some(v);
        }
        g
    }

    fn est_from(g: &GtInstance, score: f64, dz: f64) -> Estimate {
        Estimate {
            scene_id: g.scene_id,
            im_id: g.im_id,
            obj_id: g.obj_id,
            score,
            cam_t_obj: Isometry3::translation(0.0, 0.0, dz) * g.cam_t_obj,
            time_s: -1.0,
        }
    }

    #[test]
    fn gt_as_estimates_is_perfect() {
        let g = gt(5);
        let e: Vec<_> = g.iter().map(|x| est_from(x, 1.0, 0.0)).collect();
        let r = evaluate(&e, &g, &objects(), &MatchParams::default()).unwrap();
        assert_eq!((r.overall.precision, r.overall.recall), (100.0, 100.0));
        assert_eq!(r.per_object[&1].n_correct, 5);
    }

    #[test]
    fn known_perturbations_give_known_counts() {
        let g = gt(4);
        // 0.1·d = 5 mm: 4 mm shift is correct, 6 mm is not, a duplicate cannot match twice.
        let e = vec![
            est_from(&g[0], 0.9, 0.004),
            est_from(&g[1], 0.9, 0.006),
            est_from(&g[2], 0.8, 0.0),
            est_from(&g[2], 0.7, 0.001),
        ];
        let add_only = MatchParams { adds_for_all: false, ..MatchParams::default() };
        let r = evaluate(&e, &g, &objects(), &add_only).unwrap();
        assert_eq!(r.overall.n_correct, 2);
        assert_eq!(r.overall.n_est, 4);
        assert_eq!(r.overall.n_gt, 4);
        assert!(
            (r.overall.precision - 50.0).abs() < 1e-12 && (r.overall.recall - 50.0).abs() < 1e-12
        );
        // The higher-scored duplicate took GT 2.
        assert!(r.matches.iter().any(|m| m.estimate == 2 && m.gt == 2));
    }

    #[test]
    fn an_estimate_of_a_barely_visible_instance_counts_neither_way() {
        let g = gt_with_visibility();
        // Correct estimates of GT 0 and of the 5 %-visible GT 1.
        let e = vec![est_from(&g[0], 0.9, 0.0), est_from(&g[1], 0.8, 0.0)];
        let r = evaluate(&e, &g, &objects(), &MatchParams::default()).unwrap();
        let c = r.overall;
        assert_eq!((c.n_est, c.n_correct, c.n_ignored), (1, 1, 1));
        assert_eq!(c.precision, 100.0);
        // Recall at 0.5 is over GT 0 and 3; GT 1 (5 %) and GT 2 (30 %) are not asked for.
        assert_eq!((c.n_gt, c.n_found), (2, 1));
        assert_eq!(c.recall, 50.0);
        // BOP targets (≥ 0.1): GT 0, 2, 3.
        assert_eq!((c.n_gt_targets, c.n_found_targets), (3, 1));
        assert!(r.matches.iter().any(|m| m.estimate == 1 && m.ignored));
        // A wrong estimate near the 5 %-visible instance matches nothing: a false positive.
        let wrong = vec![est_from(&g[1], 0.8, 0.02)];
        let r = evaluate(&wrong, &g, &objects(), &MatchParams::default()).unwrap();
        assert_eq!((r.overall.n_est, r.overall.n_correct, r.overall.n_ignored), (1, 0, 0));
    }

    #[test]
    fn a_partly_visible_instance_is_in_recall_only_at_a_low_threshold() {
        let g = gt_with_visibility();
        let e = vec![est_from(&g[2], 0.9, 0.0)];
        // V = 0.5: the 30 %-visible GT 2 is not in the denominator, but its correct estimate
        // still counts for precision.
        let r = evaluate(&e, &g, &objects(), &MatchParams::default()).unwrap();
        let c = r.overall;
        assert_eq!((c.n_gt, c.n_found, c.n_est, c.n_correct), (2, 0, 1, 1));
        assert_eq!((c.precision, c.recall), (100.0, 0.0));
        assert!((c.recall_targets - 100.0 / 3.0).abs() < 1e-9);
        // V = 0.1: it is.
        let low = MatchParams { min_visib: 0.1, ..MatchParams::default() };
        let c = evaluate(&e, &g, &objects(), &low).unwrap().overall;
        assert_eq!((c.n_gt, c.n_found), (3, 1));
        // Per object too.
        let r = evaluate(&e, &g, &objects(), &low).unwrap();
        assert_eq!(r.per_object[&1], c);
    }

    #[test]
    fn unknown_visibility_counts_as_visible_and_thresholds_are_checked() {
        let g = gt(3);
        let e = vec![est_from(&g[0], 0.9, 0.0)];
        let c = evaluate(&e, &g, &objects(), &MatchParams::default()).unwrap().overall;
        assert_eq!((c.n_gt, c.n_gt_targets, c.n_found, c.n_ignored), (3, 3, 1, 0));
        let bad = MatchParams { min_visib: 1.5, ..MatchParams::default() };
        assert_eq!(
            evaluate(&e, &g, &objects(), &bad).unwrap_err(),
            MatchingError::Param { field: "min_visib", value: 1.5 }
        );
    }

    #[test]
    fn unknown_object_is_an_error() {
        let mut g = gt(1);
        g[0].obj_id = 9;
        assert_eq!(
            evaluate(&[], &g, &objects(), &MatchParams::default()).unwrap_err(),
            MatchingError::UnknownObject(9)
        );
    }
}
