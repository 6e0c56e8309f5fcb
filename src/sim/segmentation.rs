//! Segmentation input (DESIGN.md §4): a ground-truth instance map degraded like the output of
//! a trained instance segmenter, seeded.
//!
//! Stages, in order (probabilities are fields of [`SegmentationParams`]):
//! 1. **Merge**: each pair of touching instances (sharing ≥ `min_shared_boundary_px` 4-adjacent
//!    pixel pairs) is merged with probability `merge_prob` (the larger id is relabelled to the
//!    smaller; an instance takes part in at most one merge or split). With
//!    `merge_depth_scale_m` = Some(σ) and the ideal depth given, the probability is
//!    `merge_prob` · exp(−½ (Δz/σ)²), Δz the mean depth step across the pair's shared boundary:
//!    two identical parts lying side by side at one height show no edge a segmenter can rely
//!    on, one resting on the other shows a shading and occlusion edge.
//!
//! Two settings, chosen with the LC model ([`SegmentationParams::for_lc_model`]):
//! * `holes` (the simulator before issue #12, byte-identical): `merge_prob` 0.05, no depth
//!   preference.
//! * `realistic` (the default): `merge_prob` 0.25 at equal depth, σ = 8 mm. A Mask R-CNN-class
//!   segmenter trained without labels (the paper's SAM + copy-paste + synthetic pipeline, §III-A)
//!   on piles of identical, texture-less, mirror-like parts under-segments touching neighbours
//!   far more often than 1 in 20 (the paper post-processes SAM precisely by merging masks of
//!   one connected component); 0.25 is our stress setting, not a measured rate.
//!   With σ = 8 mm the mean merge probability over the touching pairs (≥ 15 shared boundary
//!   pixels) of 9 simulated totes of five parts, sparse and dense, is 16 %.
//! 2. **Split**: each instance of ≥ `min_split_px` pixels is cut in two along a random line
//!    through its centroid with probability `split_prob`; one side gets a fresh id.
//! 3. **Boundary jitter**: `boundary_jitter_px` synchronous passes; in pass k a background
//!    pixel beside an instance joins it where a coherent N(0, 1) field (blobs of
//!    `jitter_cell_px`, so whole stretches of boundary move together) exceeds
//!    `jitter_threshold` + k · `jitter_threshold_step`, and an instance pixel on its boundary is
//!    eroded (takes its neighbour's label, background or instance) where the field is below the
//!    negative of that. Boundaries move by at most `boundary_jitter_px`.
//! 4. **Fragments lost**: per instance, 4-connected pieces other than the largest are dropped if
//!    smaller than `min_fragment_px` or than `secondary_fragment_fraction` of the largest; an
//!    instance whose largest piece is below `min_instance_px` is missed entirely.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::depth_model::LcModel;
use super::noise::CoherentField;
use super::{check_len, BufferError, NO_INSTANCE};

/// Errors of the segmentation degradation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentationError {
    /// The map does not match its size.
    #[error(transparent)]
    Buffer(#[from] BufferError),
    /// A parameter is out of range.
    #[error("segmentation parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// Degradation settings. Defaults (the `realistic` setting, module docs) mimic a Mask
/// R-CNN-class segmenter on cluttered totes of identical shiny parts.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentationParams {
    /// Probability that a touching pair of instances is merged (at equal depth when
    /// `merge_depth_scale_m` is set).
    pub merge_prob: f64,
    /// σ of the depth preference of merges, metres (`None`: every touching pair alike).
    pub merge_depth_scale_m: Option<f64>,
    /// Shared boundary (4-adjacent pixel pairs) for two instances to count as touching.
    pub min_shared_boundary_px: usize,
    /// Probability that an instance is split in two.
    pub split_prob: f64,
    /// Smallest instance (pixels) that can be split.
    pub min_split_px: usize,
    /// Largest boundary displacement, pixels (number of jitter passes).
    pub boundary_jitter_px: usize,
    /// Correlation length of the jitter along the boundary, pixels.
    pub jitter_cell_px: f64,
    /// Field threshold of the first jitter pass (P(N(0,1) > 0.5) ≈ 31 %).
    pub jitter_threshold: f64,
    /// Threshold increase per further pass (deeper displacement is rarer).
    pub jitter_threshold_step: f64,
    /// Secondary pieces below this many pixels are lost.
    pub min_fragment_px: usize,
    /// Secondary pieces below this fraction of the largest piece are lost.
    pub secondary_fragment_fraction: f64,
    /// Instances whose largest piece is below this many pixels are missed.
    pub min_instance_px: usize,
}

/// Merge probability of the `holes` setting (the simulator before issue #12).
pub const HOLES_MERGE_PROB: f64 = 0.05;
/// Merge probability at equal depth of the `realistic` setting (module docs).
pub const REALISTIC_MERGE_PROB: f64 = 0.25;
/// σ of the depth preference of merges in the `realistic` setting, metres.
pub const REALISTIC_MERGE_DEPTH_SCALE_M: f64 = 0.008;

impl SegmentationParams {
    /// The degradation that goes with an LC model (module docs): only the merge fields differ.
    pub fn for_lc_model(model: LcModel) -> Self {
        let mut p = Self::default();
        p.set_lc_model(model);
        p
    }

    /// Sets the merge fields to those of `model`'s setting, keeping the others.
    pub fn set_lc_model(&mut self, model: LcModel) {
        (self.merge_prob, self.merge_depth_scale_m) = match model {
            LcModel::Holes => (HOLES_MERGE_PROB, None),
            LcModel::Realistic => (REALISTIC_MERGE_PROB, Some(REALISTIC_MERGE_DEPTH_SCALE_M)),
        };
    }
}

impl Default for SegmentationParams {
    fn default() -> Self {
        Self {
            merge_prob: REALISTIC_MERGE_PROB,
            merge_depth_scale_m: Some(REALISTIC_MERGE_DEPTH_SCALE_M),
            min_shared_boundary_px: 15,
            split_prob: 0.03,
            min_split_px: 600,
            boundary_jitter_px: 2,
            jitter_cell_px: 10.0,
            jitter_threshold: 0.5,
            jitter_threshold_step: 0.5,
            min_fragment_px: 60,
            secondary_fragment_fraction: 0.3,
            min_instance_px: 40,
        }
    }
}

impl SegmentationParams {
    fn validate(&self) -> Result<(), SegmentationError> {
        for (field, value) in [
            ("merge_prob", self.merge_prob),
            ("split_prob", self.split_prob),
            ("secondary_fragment_fraction", self.secondary_fragment_fraction),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(SegmentationError::Param { field, value, reason: "expected 0..=1" });
            }
        }
        if let Some(scale) = self.merge_depth_scale_m {
            if !(scale.is_finite() && scale > 0.0) {
                return Err(SegmentationError::Param {
                    field: "merge_depth_scale_m",
                    value: scale,
                    reason: "expected > 0",
                });
            }
        }
        if !(self.jitter_cell_px.is_finite() && self.jitter_cell_px > 0.0) {
            return Err(SegmentationError::Param {
                field: "jitter_cell_px",
                value: self.jitter_cell_px,
                reason: "expected > 0",
            });
        }
        if self.boundary_jitter_px > MAX_JITTER_PX {
            return Err(SegmentationError::Param {
                field: "boundary_jitter_px",
                value: self.boundary_jitter_px as f64,
                reason: "expected at most 32",
            });
        }
        if !(self.jitter_threshold.is_finite() && self.jitter_threshold_step.is_finite()) {
            return Err(SegmentationError::Param {
                field: "jitter_threshold",
                value: self.jitter_threshold,
                reason: "expected finite",
            });
        }
        Ok(())
    }
}

/// Largest accepted boundary jitter, pixels.
const MAX_JITTER_PX: usize = 32;

/// Two instances merged into one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MergeEvent {
    /// The id that remains.
    pub kept: u32,
    /// The id relabelled to `kept`.
    pub absorbed: u32,
}

/// One instance cut in two.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitEvent {
    /// The original id (keeps one side).
    pub original: u32,
    /// The fresh id of the other side.
    pub new_id: u32,
}

/// A degraded instance map and what was done to it.
#[derive(Debug, Clone, PartialEq)]
pub struct DegradedSegmentation {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Instance id per pixel ([`NO_INSTANCE`] = background).
    pub ids: Vec<u32>,
    /// Merges performed.
    pub merges: Vec<MergeEvent>,
    /// Splits performed.
    pub splits: Vec<SplitEvent>,
    /// Pixels removed as lost fragments (including missed instances).
    pub lost_fragment_px: usize,
    /// Instances missed entirely.
    pub missed_instances: Vec<u32>,
}

/// Degrades a ground-truth instance map (row-major, [`NO_INSTANCE`] = background). `depth_m`
/// is the ideal depth of the frame, needed when `merge_depth_scale_m` is set.
///
/// # Errors
/// A map of the wrong length, invalid parameters, or a depth preference without depth.
pub fn degrade_segmentation(
    gt_ids: &[u32],
    depth_m: Option<&[f32]>,
    width: u32,
    height: u32,
    params: &SegmentationParams,
    seed: u64,
) -> Result<DegradedSegmentation, SegmentationError> {
    check_len("gt_ids", gt_ids, width, height)?;
    params.validate()?;
    if let Some(d) = depth_m {
        check_len("depth_m", d, width, height)?;
    }
    let depth_preference = match (params.merge_depth_scale_m, depth_m) {
        (Some(scale), Some(d)) => Some((scale, d)),
        (None, _) => None,
        (Some(scale), None) => {
            return Err(SegmentationError::Param {
                field: "merge_depth_scale_m",
                value: scale,
                reason: "a depth preference needs the frame's depth",
            })
        }
    };
    let (w, h) = (width as usize, height as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ids = gt_ids.to_vec();
    let mut touched: Vec<u32> = Vec::new();

    // 1. Merges over touching pairs, in id order.
    // Per touching pair: shared boundary pixel pairs and the sum of their depth steps.
    let mut shared: BTreeMap<(u32, u32), (usize, f64)> = BTreeMap::new();
    for v in 0..h {
        for u in 0..w {
            let a = ids[v * w + u];
            for (du, dv) in [(1, 0), (0, 1)] {
                if u + du >= w || v + dv >= h {
                    continue;
                }
                let j = (v + dv) * w + u + du;
                let b = ids[j];
                if a != b && a != NO_INSTANCE && b != NO_INSTANCE {
                    let e = shared.entry((a.min(b), a.max(b))).or_insert((0, 0.0));
                    e.0 += 1;
                    if let Some((_, d)) = depth_preference {
                        e.1 += f64::from((d[v * w + u] - d[j]).abs());
                    }
                }
            }
        }
    }
    let mut merges = Vec::new();
    for (&(a, b), &(count, step_sum)) in &shared {
        let draw = rng.random::<f64>();
        if count < params.min_shared_boundary_px || touched.contains(&a) || touched.contains(&b) {
            continue;
        }
        let p = match depth_preference {
            Some((scale, _)) => {
                let dz = step_sum / count as f64 / scale;
                params.merge_prob * (-0.5 * dz * dz).exp()
            }
            None => params.merge_prob,
        };
        if draw < p {
            ids.iter_mut().filter(|x| **x == b).for_each(|x| *x = a);
            merges.push(MergeEvent { kept: a, absorbed: b });
            touched.extend([a, b]);
        }
    }

    // 2. Splits, in id order.
    let mut stats: BTreeMap<u32, (usize, f64, f64)> = BTreeMap::new();
    for (i, &id) in ids.iter().enumerate() {
        if id != NO_INSTANCE {
            let e = stats.entry(id).or_insert((0, 0.0, 0.0));
            e.0 += 1;
            e.1 += (i % w) as f64;
            e.2 += (i / w) as f64;
        }
    }
    let mut next_id = gt_ids.iter().filter(|&&x| x != NO_INSTANCE).max().map_or(0, |m| m + 1);
    let mut splits = Vec::new();
    for (&id, &(n, su, sv)) in &stats {
        let draw = rng.random::<f64>();
        let angle = rng.random_range(0.0..std::f64::consts::PI);
        if n < params.min_split_px || touched.contains(&id) || draw >= params.split_prob {
            continue;
        }
        if next_id == NO_INSTANCE {
            break;
        }
        let (cu, cv) = (su / n as f64, sv / n as f64);
        let (nu, nv) = (angle.cos(), angle.sin());
        for (i, x) in ids.iter_mut().enumerate() {
            if *x == id && ((i % w) as f64 - cu) * nu + ((i / w) as f64 - cv) * nv > 0.0 {
                *x = next_id;
            }
        }
        splits.push(SplitEvent { original: id, new_id: next_id });
        next_id += 1;
    }

    // 3. Boundary jitter.
    let field = CoherentField::new(width, height, params.jitter_cell_px, &mut rng);
    for pass in 0..params.boundary_jitter_px {
        let t = params.jitter_threshold + pass as f64 * params.jitter_threshold_step;
        let src = ids.clone();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let me = src[i];
                let neighbour = [
                    (u > 0).then(|| src[i - 1]),
                    (u + 1 < w).then(|| src[i + 1]),
                    (v > 0).then(|| src[i - w]),
                    (v + 1 < h).then(|| src[i + w]),
                ]
                .into_iter()
                .flatten()
                .find(|&x| x != me);
                let Some(other) = neighbour else { continue };
                let g = field.normal_at(u, v);
                if me == NO_INSTANCE {
                    if g > t {
                        ids[i] = other;
                    }
                } else if g < -t {
                    ids[i] = other;
                }
            }
        }
    }

    // 4. Lost fragments.
    let (lost_fragment_px, missed_instances) = drop_fragments(&mut ids, w, h, params);
    Ok(DegradedSegmentation {
        width,
        height,
        ids,
        merges,
        splits,
        lost_fragment_px,
        missed_instances,
    })
}

/// Stage 4: labels 4-connected components, removes small secondary pieces and tiny instances.
fn drop_fragments(
    ids: &mut [u32],
    w: usize,
    h: usize,
    params: &SegmentationParams,
) -> (usize, Vec<u32>) {
    let mut component = vec![usize::MAX; ids.len()];
    let mut sizes: Vec<usize> = Vec::new();
    let mut owner: Vec<u32> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..ids.len() {
        if ids[start] == NO_INSTANCE || component[start] != usize::MAX {
            continue;
        }
        let c = sizes.len();
        let label = ids[start];
        let mut size = 0;
        component[start] = c;
        stack.push(start);
        while let Some(i) = stack.pop() {
            size += 1;
            let (u, v) = (i % w, i / w);
            let nbrs = [
                (u > 0).then(|| i - 1),
                (u + 1 < w).then(|| i + 1),
                (v > 0).then(|| i - w),
                (v + 1 < h).then(|| i + w),
            ];
            for j in nbrs.into_iter().flatten() {
                if ids[j] == label && component[j] == usize::MAX {
                    component[j] = c;
                    stack.push(j);
                }
            }
        }
        sizes.push(size);
        owner.push(label);
    }
    let mut largest: BTreeMap<u32, usize> = BTreeMap::new();
    for (c, &label) in owner.iter().enumerate() {
        let e = largest.entry(label).or_insert(c);
        if sizes[c] > sizes[*e] {
            *e = c;
        }
    }
    let keep: Vec<bool> = (0..sizes.len())
        .map(|c| {
            let best = largest.get(&owner[c]).copied().unwrap_or(c);
            if sizes[best] < params.min_instance_px {
                return false;
            }
            c == best
                || (sizes[c] >= params.min_fragment_px
                    && sizes[c] as f64 >= params.secondary_fragment_fraction * sizes[best] as f64)
        })
        .collect();
    let missed: Vec<u32> = largest
        .iter()
        .filter(|(_, &c)| sizes[c] < params.min_instance_px)
        .map(|(&label, _)| label)
        .collect();
    let mut lost = 0;
    for (x, &c) in ids.iter_mut().zip(&component) {
        if c != usize::MAX && !keep[c] {
            *x = NO_INSTANCE;
            lost += 1;
        }
    }
    (lost, missed)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 120;
    const H: u32 = 80;

    fn rect(ids: &mut [u32], id: u32, u0: usize, v0: usize, u1: usize, v1: usize) {
        for v in v0..v1 {
            for u in u0..u1 {
                ids[v * W as usize + u] = id;
            }
        }
    }

    fn none() -> SegmentationParams {
        SegmentationParams {
            merge_prob: 0.0,
            merge_depth_scale_m: None,
            split_prob: 0.0,
            boundary_jitter_px: 0,
            min_fragment_px: 0,
            secondary_fragment_fraction: 0.0,
            min_instance_px: 0,
            ..Default::default()
        }
    }

    fn gt() -> Vec<u32> {
        let mut ids = vec![NO_INSTANCE; (W * H) as usize];
        rect(&mut ids, 0, 10, 10, 50, 50);
        rect(&mut ids, 1, 50, 10, 80, 40); // touches 0 along u = 50
        rect(&mut ids, 2, 90, 50, 115, 75); // isolated
        ids
    }

    fn count(ids: &[u32], id: u32) -> usize {
        ids.iter().filter(|&&x| x == id).count()
    }

    #[test]
    fn no_degradation_is_identity() {
        let g = gt();
        let out = degrade_segmentation(&g, None, W, H, &none(), 1).unwrap();
        assert_eq!(out.ids, g);
    }

    #[test]
    fn boundary_jitter_moves_boundaries_only_nearby() {
        let g = gt();
        let p = SegmentationParams { boundary_jitter_px: 2, jitter_threshold: 0.3, ..none() };
        let out = degrade_segmentation(&g, None, W, H, &p, 4).unwrap();
        let changed: Vec<usize> = (0..g.len()).filter(|&i| g[i] != out.ids[i]).collect();
        assert!(changed.len() > 40, "changed {}", changed.len());
        // Every changed pixel is within 2 px (Chebyshev suffices for 4-steps ≤ 2) of a GT
        // boundary: some pixel within that window has another GT label.
        let w = W as i64;
        for &i in &changed {
            let (u, v) = (i as i64 % w, i as i64 / w);
            let near = (-2..=2).any(|dv: i64| {
                (-2..=2).any(|du: i64| {
                    let (a, b) = (u + du, v + dv);
                    a >= 0 && b >= 0 && a < w && b < H as i64 && g[(b * w + a) as usize] != g[i]
                })
            });
            assert!(near, "pixel {i} changed far from any boundary");
        }
        // Both dilation and erosion happen.
        assert!(changed.iter().any(|&i| g[i] == NO_INSTANCE));
        assert!(changed.iter().any(|&i| out.ids[i] == NO_INSTANCE));
    }

    #[test]
    fn small_fragments_and_tiny_instances_are_lost() {
        let mut g = gt();
        rect(&mut g, 2, 2, 70, 6, 74); // 16 px detached piece of instance 2
        rect(&mut g, 3, 100, 2, 104, 6); // 16 px instance on its own
        let p = SegmentationParams { min_fragment_px: 60, min_instance_px: 40, ..none() };
        let out = degrade_segmentation(&g, None, W, H, &p, 0).unwrap();
        assert_eq!(count(&out.ids, 2), 25 * 25);
        assert_eq!(count(&out.ids, 3), 0);
        assert_eq!(out.missed_instances, vec![3]);
        assert_eq!(out.lost_fragment_px, 32);
        assert_eq!(count(&out.ids, 0), 40 * 40);
    }

    #[test]
    fn touching_instances_merge() {
        let g = gt();
        let p = SegmentationParams { merge_prob: 1.0, ..none() };
        let out = degrade_segmentation(&g, None, W, H, &p, 0).unwrap();
        assert_eq!(out.merges, vec![MergeEvent { kept: 0, absorbed: 1 }]);
        assert_eq!(count(&out.ids, 0), 40 * 40 + 30 * 30);
        assert_eq!(count(&out.ids, 1), 0);
        assert_eq!(count(&out.ids, 2), 25 * 25);
    }

    #[test]
    fn large_instances_split_in_two() {
        let g = gt();
        let p = SegmentationParams { split_prob: 1.0, min_split_px: 1000, ..none() };
        let out = degrade_segmentation(&g, None, W, H, &p, 6).unwrap();
        assert_eq!(out.splits, vec![SplitEvent { original: 0, new_id: 3 }]);
        let (a, b) = (count(&out.ids, 0), count(&out.ids, 3));
        assert_eq!(a + b, 1600);
        assert!(a > 300 && b > 300, "sides {a} / {b}");
        assert_eq!(count(&out.ids, 1), 900);
    }

    #[test]
    fn defaults_are_seeded_and_mostly_faithful() {
        let g = gt();
        let p = SegmentationParams::default();
        let flat = vec![0.7f32; g.len()];
        let a = degrade_segmentation(&g, Some(&flat), W, H, &p, 3).unwrap();
        let b = degrade_segmentation(&g, Some(&flat), W, H, &p, 3).unwrap();
        assert_eq!(a, b);
        let agree = g.iter().zip(&a.ids).filter(|(x, y)| x == y).count();
        assert!(agree as f64 > 0.9 * g.len() as f64);
        assert!(matches!(
            degrade_segmentation(&g[1..], None, W, H, &p, 3),
            Err(SegmentationError::Buffer(_))
        ));
        // The default's depth preference needs the depth.
        assert!(matches!(
            degrade_segmentation(&g, None, W, H, &p, 3),
            Err(SegmentationError::Param { field: "merge_depth_scale_m", .. })
        ));
    }

    #[test]
    fn merges_prefer_touching_instances_of_similar_depth() {
        // Pair (0, 1) side by side at one height; pair (2, 3) with a 3 cm step between them.
        let mut g = gt();
        rect(&mut g, 3, 90, 30, 115, 50); // touches 2 along v = 50
        let mut depth = vec![0.75f32; g.len()];
        for (d, &id) in depth.iter_mut().zip(&g) {
            match id {
                0 | 1 | 3 => *d = 0.70,
                2 => *d = 0.73,
                _ => {}
            }
        }
        let p = SegmentationParams {
            merge_prob: 1.0,
            merge_depth_scale_m: Some(REALISTIC_MERGE_DEPTH_SCALE_M),
            ..none()
        };
        let (mut level, mut stepped) = (0, 0);
        for seed in 0..40 {
            let out = degrade_segmentation(&g, Some(&depth), W, H, &p, seed).unwrap();
            level += out.merges.iter().filter(|m| (m.kept, m.absorbed) == (0, 1)).count();
            stepped += out.merges.iter().filter(|m| (m.kept, m.absorbed) == (2, 3)).count();
        }
        // exp(−½ (30/8)²) ≈ 0.001: the stepped pair essentially never merges.
        assert_eq!(level, 40);
        assert!(stepped <= 1, "stepped pair merged {stepped} times of 40");
        // Without the preference both always merge.
        let q = SegmentationParams { merge_depth_scale_m: None, ..p };
        let out = degrade_segmentation(&g, Some(&depth), W, H, &q, 0).unwrap();
        assert_eq!(out.merges.len(), 2);
    }

    #[test]
    fn lc_model_settings_differ_only_in_the_merge_fields() {
        let holes = SegmentationParams::for_lc_model(LcModel::Holes);
        let real = SegmentationParams::for_lc_model(LcModel::Realistic);
        assert_eq!(real, SegmentationParams::default());
        assert_eq!((holes.merge_prob, holes.merge_depth_scale_m), (HOLES_MERGE_PROB, None));
        assert!(real.merge_prob > 4.0 * holes.merge_prob);
        let aligned = SegmentationParams {
            merge_prob: real.merge_prob,
            merge_depth_scale_m: real.merge_depth_scale_m,
            ..holes
        };
        assert_eq!(aligned, real);
    }
}
