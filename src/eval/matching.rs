//! One-to-one matching of pose estimates to ground-truth instances and the pseudo-label
//! statistics of the paper (Tab. 1 / Fig. 7: precision and recall of ADD-S < 0.1·d; Tab. 2:
//! accuracy of ADD-S(0.1d) as in FFB6D).
//!
//! Matching follows the BOP toolkit: within each (scene, image, object), estimates are taken
//! in order of decreasing score, and each is matched to the still-unmatched GT instance with
//! the lowest error, provided that error is below the correctness threshold.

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
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            correct_fraction: super::pose_error::DEFAULT_CORRECT_FRACTION_OF_DIAMETER,
            adds_for_all: true,
        }
    }
}

/// Counts and rates for a set of instances.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Counts {
    /// Ground-truth instances.
    pub n_gt: usize,
    /// Estimates.
    pub n_est: usize,
    /// Estimates matched to a GT instance with error under the threshold.
    pub n_correct: usize,
    /// `100 · n_correct / n_est` (0 when there are no estimates).
    pub precision: f64,
    /// `100 · n_correct / n_gt` (0 when there is no GT).
    pub recall: f64,
}

impl Counts {
    fn finish(mut self) -> Self {
        self.precision =
            if self.n_est > 0 { 100.0 * self.n_correct as f64 / self.n_est as f64 } else { 0.0 };
        self.recall =
            if self.n_gt > 0 { 100.0 * self.n_correct as f64 / self.n_gt as f64 } else { 0.0 };
        self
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
/// [`MatchingError::UnknownObject`] when an object has no entry in `objects`.
pub fn evaluate(
    estimates: &[Estimate],
    gt: &[GtInstance],
    objects: &BTreeMap<u32, ObjectEval>,
    params: &MatchParams,
) -> Result<EvalReport, MatchingError> {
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
        per_object.entry(g.obj_id).or_default().n_gt += 1;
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
                matches.push(MatchRecord { estimate: ei, gt: gt_ids[slot], error_m: err });
                per_object.entry(key.2).or_default().n_correct += 1;
            }
        }
    }
    let mut overall = Counts::default();
    for c in per_object.values_mut() {
        overall.n_gt += c.n_gt;
        overall.n_est += c.n_est;
        overall.n_correct += c.n_correct;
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
            })
            .collect()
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
    fn unknown_object_is_an_error() {
        let mut g = gt(1);
        g[0].obj_id = 9;
        assert_eq!(
            evaluate(&[], &g, &objects(), &MatchParams::default()).unwrap_err(),
            MatchingError::UnknownObject(9)
        );
    }
}
