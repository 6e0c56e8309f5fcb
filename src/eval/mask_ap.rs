//! Class-agnostic instance-mask quality (issue #17 item 5): COCO-style average precision at
//! IoU 0.5 and 0.75 and the mean IoU of each GT instance with its best prediction.
//!
//! Definitions (COCO's `cocoeval.py`, reimplemented, not a port):
//! * masks are per-pixel instance maps ([`InstanceId`], [`NO_INSTANCE`] = none), so each
//!   pixel belongs to at most one GT and one predicted instance; IoU = |G ∩ P| / |G ∪ P|;
//! * **ignored GT**: instances the caller marks (glint: `visib_fract` below
//!   [`MaskApParams::min_visib`] of `scene_gt_info.json`). They are not counted in recall,
//!   and a prediction matched to one counts neither as true nor as false positive (COCO's
//!   `iscrowd`/area-range ignore);
//! * **matching** per image and IoU threshold t: predictions in decreasing score, each takes
//!   the still-unmatched non-ignored GT with the highest IoU ≥ t, else an ignored GT with
//!   IoU ≥ t (then it is ignored), else it is a false positive;
//! * **AP** over all images together: predictions of all images ranked by score (ties: image
//!   order, then id), precision made monotone (the running maximum from the right), then
//!   sampled at COCO's 101 recall points 0, 0.01, …, 1 (precision 0 beyond the largest
//!   recall reached), and averaged;
//! * **mean IoU**: over non-ignored GT instances, the IoU with the prediction overlapping it
//!   best (0 when none overlaps), averaged.
//!
//! A prediction without a score (the simulator's degraded masks) is ranked by its size.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::geometry::{InstanceId, NO_INSTANCE};

/// COCO's recall sampling points of AP: 0, 0.01, …, 1.
pub const COCO_RECALL_POINTS: usize = 101;
/// Default visibility below which a GT instance is ignored: the BOP targets' 0.1.
pub const DEFAULT_MIN_VISIB: f64 = 0.1;

/// Errors of the mask evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MaskApError {
    /// The GT and predicted maps differ in size.
    #[error("mask maps differ in size: GT {gt} pixels, prediction {pred} pixels")]
    Size {
        /// GT pixels.
        gt: usize,
        /// Predicted pixels.
        pred: usize,
    },
    /// A parameter is out of range.
    #[error("mask AP parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// Parameters of the evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskApParams {
    /// IoU thresholds of the reported APs (default 0.5, 0.75).
    pub iou_thresholds: Vec<f64>,
    /// GT instances less visible than this are ignored (applied by the caller, which knows
    /// the visibility; recorded here so the report states it).
    pub min_visib: f64,
}

impl Default for MaskApParams {
    fn default() -> Self {
        Self { iou_thresholds: vec![0.5, 0.75], min_visib: DEFAULT_MIN_VISIB }
    }
}

impl MaskApParams {
    /// Checks the thresholds.
    ///
    /// # Errors
    /// [`MaskApError::Param`] for a threshold outside (0, 1] or a visibility outside [0, 1].
    pub fn validate(&self) -> Result<(), MaskApError> {
        for &t in &self.iou_thresholds {
            if !(t > 0.0 && t <= 1.0) {
                return Err(MaskApError::Param {
                    field: "iou_thresholds",
                    value: t,
                    reason: "expected an IoU in (0, 1]",
                });
            }
        }
        if !(0.0..=1.0).contains(&self.min_visib) {
            return Err(MaskApError::Param {
                field: "min_visib",
                value: self.min_visib,
                reason: "expected a fraction in [0, 1]",
            });
        }
        Ok(())
    }
}

/// One image's masks.
#[derive(Debug, Clone, Copy)]
pub struct ImageMasks<'a> {
    /// GT instance map.
    pub gt: &'a [InstanceId],
    /// GT ids to ignore (sorted or not).
    pub gt_ignored: &'a [InstanceId],
    /// Predicted instance map.
    pub pred: &'a [InstanceId],
    /// Score per predicted id; `None`: every prediction scored by its pixel count.
    pub pred_scores: Option<&'a BTreeMap<InstanceId, f64>>,
}

/// Per-image result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageMaskEval {
    /// Non-ignored GT instances.
    pub n_gt: usize,
    /// Predicted instances.
    pub n_pred: usize,
    /// Best IoU of each non-ignored GT instance, by ascending GT id.
    pub best_iou: Vec<f64>,
}

/// One prediction's outcome at each threshold: `Some(true)` TP, `Some(false)` FP, `None`
/// ignored.
#[derive(Debug, Clone)]
struct Ranked {
    score: f64,
    image: usize,
    id: InstanceId,
    outcome: Vec<Option<bool>>,
}

/// Accumulates images and reports AP / mean IoU over all of them.
#[derive(Debug, Clone)]
pub struct MaskApAccumulator {
    params: MaskApParams,
    ranked: Vec<Ranked>,
    n_gt: usize,
    n_pred: usize,
    images: usize,
    iou_sum: f64,
}

/// The report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MaskApReport {
    /// `(IoU threshold, AP)` per threshold of the parameters.
    pub ap: Vec<(f64, f64)>,
    /// Mean best IoU over non-ignored GT instances.
    pub mean_iou: f64,
    /// Non-ignored GT instances.
    pub n_gt: usize,
    /// Predictions.
    pub n_pred: usize,
    /// Images.
    pub images: usize,
    /// [`MaskApParams::min_visib`].
    pub min_visib: f64,
}

impl MaskApReport {
    /// AP at threshold `t` (if it was evaluated).
    pub fn ap_at(&self, t: f64) -> Option<f64> {
        self.ap.iter().find(|(u, _)| (u - t).abs() < 1e-9).map(|&(_, a)| a)
    }
}

/// Pixel areas of the ids of a map, and the intersections of GT and predicted ids.
struct Overlaps {
    gt_area: BTreeMap<InstanceId, usize>,
    pred_area: BTreeMap<InstanceId, usize>,
    inter: BTreeMap<(InstanceId, InstanceId), usize>,
}

impl Overlaps {
    fn new(gt: &[InstanceId], pred: &[InstanceId]) -> Self {
        let mut o =
            Self { gt_area: BTreeMap::new(), pred_area: BTreeMap::new(), inter: BTreeMap::new() };
        for (&g, &p) in gt.iter().zip(pred) {
            if g != NO_INSTANCE {
                *o.gt_area.entry(g).or_default() += 1;
            }
            if p != NO_INSTANCE {
                *o.pred_area.entry(p).or_default() += 1;
            }
            if g != NO_INSTANCE && p != NO_INSTANCE {
                *o.inter.entry((g, p)).or_default() += 1;
            }
        }
        o
    }

    fn iou(&self, g: InstanceId, p: InstanceId) -> f64 {
        let i = self.inter.get(&(g, p)).copied().unwrap_or(0);
        if i == 0 {
            return 0.0;
        }
        let u = self.gt_area[&g] + self.pred_area[&p] - i;
        i as f64 / u as f64
    }
}

impl MaskApAccumulator {
    /// An empty accumulator.
    ///
    /// # Errors
    /// Invalid parameters.
    pub fn new(params: MaskApParams) -> Result<Self, MaskApError> {
        params.validate()?;
        Ok(Self { params, ranked: Vec::new(), n_gt: 0, n_pred: 0, images: 0, iou_sum: 0.0 })
    }

    /// Adds one image (module docs).
    ///
    /// # Errors
    /// [`MaskApError::Size`] if the two maps differ in size.
    pub fn add_image(&mut self, m: &ImageMasks<'_>) -> Result<ImageMaskEval, MaskApError> {
        if m.gt.len() != m.pred.len() {
            return Err(MaskApError::Size { gt: m.gt.len(), pred: m.pred.len() });
        }
        let o = Overlaps::new(m.gt, m.pred);
        let ignored = |g: InstanceId| m.gt_ignored.contains(&g);
        let score = |p: InstanceId| match m.pred_scores {
            Some(s) => s.get(&p).copied().unwrap_or(0.0),
            None => o.pred_area[&p] as f64,
        };
        let mut preds: Vec<InstanceId> = o.pred_area.keys().copied().collect();
        preds.sort_by(|&a, &b| score(b).total_cmp(&score(a)).then(a.cmp(&b)));
        // Candidate GT of each prediction: every overlapping GT.
        let mut overlapping: BTreeMap<InstanceId, Vec<InstanceId>> = BTreeMap::new();
        for &(g, p) in o.inter.keys() {
            overlapping.entry(p).or_default().push(g);
        }
        let mut outcomes: Vec<Vec<Option<bool>>> = vec![Vec::new(); preds.len()];
        for &t in &self.params.iou_thresholds {
            let mut taken: Vec<InstanceId> = Vec::new();
            for (k, &p) in preds.iter().enumerate() {
                let mut best: Option<(bool, f64, InstanceId)> = None;
                for &g in overlapping.get(&p).map(Vec::as_slice).unwrap_or(&[]) {
                    let iou = o.iou(g, p);
                    if iou < t || taken.contains(&g) {
                        continue;
                    }
                    // Non-ignored GT first, then the higher IoU.
                    let key = (!ignored(g), iou, g);
                    if best.is_none_or(|b| (key.0, key.1) > (b.0, b.1)) {
                        best = Some(key);
                    }
                }
                outcomes[k].push(match best {
                    Some((true, _, g)) => {
                        taken.push(g);
                        Some(true)
                    }
                    Some((false, _, g)) => {
                        taken.push(g);
                        None
                    }
                    None => Some(false),
                });
            }
        }
        for (k, &p) in preds.iter().enumerate() {
            self.ranked.push(Ranked {
                score: score(p),
                image: self.images,
                id: p,
                outcome: std::mem::take(&mut outcomes[k]),
            });
        }
        let mut best_iou = Vec::new();
        for &g in o.gt_area.keys().filter(|&&g| !ignored(g)) {
            let b = o
                .inter
                .range((g, 0)..=(g, InstanceId::MAX))
                .map(|(&(_, p), _)| o.iou(g, p))
                .fold(0.0f64, f64::max);
            best_iou.push(b);
        }
        self.n_gt += best_iou.len();
        self.n_pred += preds.len();
        self.iou_sum += best_iou.iter().sum::<f64>();
        self.images += 1;
        Ok(ImageMaskEval { n_gt: best_iou.len(), n_pred: preds.len(), best_iou })
    }

    /// AP per threshold and mean IoU over everything added (module docs).
    pub fn report(&self) -> MaskApReport {
        let mut order: Vec<&Ranked> = self.ranked.iter().collect();
        order.sort_by(|a, b| {
            b.score.total_cmp(&a.score).then(a.image.cmp(&b.image)).then(a.id.cmp(&b.id))
        });
        let ap = self
            .params
            .iou_thresholds
            .iter()
            .enumerate()
            .map(|(ti, &t)| {
                let outcomes: Vec<bool> =
                    order.iter().filter_map(|r| r.outcome.get(ti).copied().flatten()).collect();
                (t, average_precision(&outcomes, self.n_gt))
            })
            .collect();
        let mean_iou = if self.n_gt == 0 { 0.0 } else { self.iou_sum / self.n_gt as f64 };
        MaskApReport {
            ap,
            mean_iou,
            n_gt: self.n_gt,
            n_pred: self.n_pred,
            images: self.images,
            min_visib: self.params.min_visib,
        }
    }
}

/// COCO's 101-point interpolated AP of ranked outcomes (true = TP) against `n_gt` positives.
pub fn average_precision(ranked_tp: &[bool], n_gt: usize) -> f64 {
    if n_gt == 0 {
        return 0.0;
    }
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut recall = Vec::with_capacity(ranked_tp.len());
    let mut precision = Vec::with_capacity(ranked_tp.len());
    for &is_tp in ranked_tp {
        if is_tp {
            tp += 1;
        } else {
            fp += 1;
        }
        recall.push(tp as f64 / n_gt as f64);
        precision.push(tp as f64 / (tp + fp) as f64);
    }
    for i in (1..precision.len()).rev() {
        precision[i - 1] = precision[i - 1].max(precision[i]);
    }
    let mut sum = 0.0;
    for r in 0..COCO_RECALL_POINTS {
        let level = r as f64 / (COCO_RECALL_POINTS - 1) as f64;
        // First rank whose recall reaches the level (COCO's searchsorted, side = left).
        let k = recall.partition_point(|&x| x < level);
        sum += precision.get(k).copied().unwrap_or(0.0);
    }
    sum / COCO_RECALL_POINTS as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: InstanceId = NO_INSTANCE;

    fn eval(gt: &[InstanceId], pred: &[InstanceId], ignored: &[InstanceId]) -> MaskApReport {
        let mut acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
        acc.add_image(&ImageMasks { gt, gt_ignored: ignored, pred, pred_scores: None }).unwrap();
        acc.report()
    }

    #[test]
    fn perfect_prediction_has_ap_one() {
        let gt = [0, 0, 0, N, 1, 1, N];
        let pred = [5, 5, 5, N, 2, 2, N];
        let r = eval(&gt, &pred, &[]);
        assert_eq!(r.ap_at(0.5), Some(1.0));
        assert_eq!(r.ap_at(0.75), Some(1.0));
        assert_eq!(r.mean_iou, 1.0);
    }

    #[test]
    fn one_of_two_missed() {
        // Recall reaches 0.5 with precision 1: levels 0..=0.5 (51 of 101) score 1.
        let gt = [0, 0, N, 1, 1];
        let pred = [3, 3, N, N, N];
        let r = eval(&gt, &pred, &[]);
        assert!((r.ap_at(0.5).unwrap() - 51.0 / 101.0).abs() < 1e-12);
        assert!((r.mean_iou - 0.5).abs() < 1e-12);
    }

    #[test]
    fn split_instance() {
        // GT 0 of 4 px split 3 + 1: the big piece (IoU 0.75, ranked first) is a TP at 0.5 and
        // at 0.75, the small piece (IoU 0.25) a FP. GT 1 is found exactly (2 px, ranked
        // between them by size).
        let gt = [0, 0, 0, 0, N, 1, 1];
        let pred = [7, 7, 7, 8, N, 9, 9];
        let r = eval(&gt, &pred, &[]);
        // Ranked: 7 (TP), 9 (TP), 8 (FP): precision 1 up to recall 1.
        assert_eq!(r.ap_at(0.5), Some(1.0));
        assert_eq!(r.ap_at(0.75), Some(1.0));
        // Now the fragment ranks first by score: FP, TP, TP → precision 2/3 at recall ≥ 0.5
        // (monotone: 2/3 everywhere).
        let scores: BTreeMap<InstanceId, f64> = [(7, 0.5), (8, 0.9), (9, 0.4)].into();
        let mut acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
        acc.add_image(&ImageMasks {
            gt: &gt,
            gt_ignored: &[],
            pred: &pred,
            pred_scores: Some(&scores),
        })
        .unwrap();
        let r = acc.report();
        assert!((r.ap_at(0.5).unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!(((r.mean_iou) - (0.75 + 1.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn threshold_between_iou_levels() {
        // IoU 2/3: a TP at 0.5, a FP at 0.75.
        let gt = [0, 0, 0, N];
        let pred = [1, 1, N, N];
        let r = eval(&gt, &pred, &[]);
        assert_eq!(r.ap_at(0.5), Some(1.0));
        assert_eq!(r.ap_at(0.75), Some(0.0));
    }

    #[test]
    fn ignored_gt_counts_neither_way() {
        // GT 1 ignored: its exact prediction is neither TP nor FP; GT 0 found.
        let gt = [0, 0, N, 1, 1];
        let pred = [4, 4, N, 6, 6];
        let r = eval(&gt, &pred, &[1]);
        assert_eq!(r.n_gt, 1);
        assert_eq!(r.ap_at(0.5), Some(1.0));
        assert_eq!(r.mean_iou, 1.0);
    }

    #[test]
    fn merged_pair_finds_one() {
        // One prediction covering two equal GT: IoU 0.5 with each → one TP at 0.5, second
        // missed: AP 51/101; at 0.75 nothing.
        let gt = [0, 0, 1, 1];
        let pred = [3, 3, 3, 3];
        let r = eval(&gt, &pred, &[]);
        assert!((r.ap_at(0.5).unwrap() - 51.0 / 101.0).abs() < 1e-12);
        assert_eq!(r.ap_at(0.75), Some(0.0));
    }

    #[test]
    fn size_mismatch_is_an_error() {
        let mut acc = MaskApAccumulator::new(MaskApParams::default()).unwrap();
        let e = acc.add_image(&ImageMasks {
            gt: &[0],
            gt_ignored: &[],
            pred: &[0, 0],
            pred_scores: None,
        });
        assert_eq!(e, Err(MaskApError::Size { gt: 1, pred: 2 }));
    }
}
