//! Occlusion latents u (paper §III-B-1 Case 2 and Eq. 13, DESIGN §5.2).
//!
//! For each pair of neighbouring objects (i, j) — those sharing an overlapping boundary O_s —
//! u_ij ∈ {0 occluding, 1 occluded} says whether i is in front of j there, with
//! u_ij + u_ji = 1, so one probability per unordered pair is kept: `p(u_ij = 1)`, i occluded
//! by j. It starts at 0.5 (Algorithm 1 step 2, t1 = 1) and is updated each outer iteration
//! from the current poses T' by Eq. 13, the E-step of the original ELBO:
//!
//! `p(u_ij = 0) = ½ [ p(u_ij = 0 | X; T') + p(u_ji = 1 | X; T') ]`,
//! `p(u_xy = t | X; T') = p_L(X | u_xy = t; T') p(u_xy = t) / Σ_k p_L(X | u_xy = k; T') p(u_xy = k)`,
//!
//! with `p_L(X | u_xy = k; T') = exp(−γ_L·L_L) = exp(γ_L·R_lm)` the Case-2 likelihood of x at
//! T'_x with O_s(x, y) masked out (k = 1) or not (k = 0), and `p(u_xy = t; T')` the previous
//! iteration's value. The expected occlusion mask of an object for Case 2 and the top-K
//! search (step 3) is the union of O_s(i, j) over the neighbours j with p(u_ij = 1) ≥ 0.5
//! ([`OcclusionLatents::occluders_of`]): at the initial 0.5 every overlapping boundary is
//! masked, the conservative choice while nothing is known.

use crate::results::OcclusionLatent;

/// Algorithm 1 step 2: "each element of p(u) will be initialized with 0.5".
pub const INITIAL_P_OCCLUDED: f64 = 0.5;

/// An object is taken as occluded at a boundary when p(u_ij = 1) is at least this.
pub const OCCLUDED_DECISION: f64 = 0.5;

/// R_lm of one object at its current pose with the pair's overlapping boundary unmasked
/// (`[0]`, u = 0) and masked (`[1]`, u = 1), 0–100; `None` when it has no pose or no visible
/// feature.
pub type MaskedScores = Option<[f64; 2]>;

/// One E-step of Eq. 13 for the pair (i, j): the new p(u_ij = 1) from the previous one and
/// the two objects' scores (module docs). An object without scores contributes its prior.
pub fn e_step(
    p_i_occluded: f64,
    scores_i: MaskedScores,
    scores_j: MaskedScores,
    gamma_l: f64,
) -> f64 {
    let p0 = 1.0 - p_i_occluded; // p(u_ij = 0) = p(u_ji = 1)
                                 // p(u_xy = t | X) with prior p(u_xy = t) = prior_t, scores [R(k=0), R(k=1)].
    let posterior = |scores: MaskedScores, t: usize, prior_t: f64| -> f64 {
        let Some(r) = scores else {
            return prior_t;
        };
        let prior = if t == 0 { [prior_t, 1.0 - prior_t] } else { [1.0 - prior_t, prior_t] };
        // Subtract the larger exponent for stability; γ·R is at most 1 with the paper's γ_L.
        let m = r[0].max(r[1]);
        let l = [(gamma_l * (r[0] - m)).exp() * prior[0], (gamma_l * (r[1] - m)).exp() * prior[1]];
        let z = l[0] + l[1];
        if z > 0.0 {
            l[t] / z
        } else {
            prior_t
        }
    };
    let q_i0 = posterior(scores_i, 0, p0);
    let q_j1 = posterior(scores_j, 1, p0);
    1.0 - 0.5 * (q_i0 + q_j1)
}

/// p(u) of every neighbouring pair of a tote.
#[derive(Debug, Clone, PartialEq)]
pub struct OcclusionLatents {
    /// (i, j) with i < j, and p(u_ij = 1).
    pairs: Vec<((usize, usize), f64)>,
}

impl OcclusionLatents {
    /// Every pair at [`INITIAL_P_OCCLUDED`]; `pairs` are unordered neighbour pairs.
    pub fn new(pairs: impl IntoIterator<Item = (usize, usize)>) -> Self {
        let mut v: Vec<((usize, usize), f64)> = pairs
            .into_iter()
            .filter(|(a, b)| a != b)
            .map(|(a, b)| ((a.min(b), a.max(b)), INITIAL_P_OCCLUDED))
            .collect();
        v.sort_by_key(|p| p.0);
        v.dedup_by_key(|p| p.0);
        Self { pairs: v }
    }

    /// The unordered pairs (i < j).
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.pairs.iter().map(|p| p.0)
    }

    /// p(u_ij = 1): object i occluded by j at their overlapping boundary; `None` for objects
    /// that are not neighbours.
    pub fn p_occluded(&self, i: usize, j: usize) -> Option<f64> {
        let key = (i.min(j), i.max(j));
        let k = self.pairs.binary_search_by_key(&key, |p| p.0).ok()?;
        let p = self.pairs[k].1;
        Some(if i < j { p } else { 1.0 - p })
    }

    /// Sets p(u_ij = 1) (and so p(u_ji = 1) = 1 − p).
    pub fn set_p_occluded(&mut self, i: usize, j: usize, p: f64) {
        let key = (i.min(j), i.max(j));
        if let Ok(k) = self.pairs.binary_search_by_key(&key, |q| q.0) {
            self.pairs[k].1 = if i < j { p } else { 1.0 - p };
        }
    }

    /// The neighbours j of i taken as occluding it (p(u_ij = 1) ≥ [`OCCLUDED_DECISION`]).
    pub fn occluders_of(&self, i: usize) -> Vec<usize> {
        self.pairs
            .iter()
            .filter_map(|&((a, b), p)| {
                if a == i && p >= OCCLUDED_DECISION {
                    Some(b)
                } else if b == i && 1.0 - p >= OCCLUDED_DECISION {
                    Some(a)
                } else {
                    None
                }
            })
            .collect()
    }

    /// The neighbours of i.
    pub fn neighbours_of(&self, i: usize) -> Vec<usize> {
        self.pairs
            .iter()
            .filter_map(|&((a, b), _)| {
                if a == i {
                    Some(b)
                } else if b == i {
                    Some(a)
                } else {
                    None
                }
            })
            .collect()
    }

    /// One Eq. 13 update of every pair: `scores(x, y)` gives R_lm of x at T'_x with O_s(x, y)
    /// unmasked and masked.
    pub fn update(&mut self, gamma_l: f64, mut scores: impl FnMut(usize, usize) -> MaskedScores) {
        for k in 0..self.pairs.len() {
            let ((i, j), p) = self.pairs[k];
            let si = scores(i, j);
            let sj = scores(j, i);
            self.pairs[k].1 = e_step(p, si, sj, gamma_l);
        }
    }

    /// As result records, with the given mask ids of the objects.
    pub fn to_records(&self, mask_id: impl Fn(usize) -> u32) -> Vec<OcclusionLatent> {
        self.pairs
            .iter()
            .map(|&((i, j), p)| OcclusionLatent { i: mask_id(i), j: mask_id(j), p_occluded: p })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn e_step_matches_a_hand_computed_case() {
        // γ = 0.01; i scores 80 unmasked, 70 masked (its features at O_s fit: it occludes);
        // j scores 60 / 65 (masking its O_s helps: it is occluded). Prior 0.5.
        let g: f64 = 0.01;
        let q_i0 = (g * 80.0).exp() / ((g * 80.0).exp() + (g * 70.0).exp());
        let q_j1 = (g * 65.0).exp() / ((g * 65.0).exp() + (g * 60.0).exp());
        let expected = 1.0 - 0.5 * (q_i0 + q_j1);
        let p = e_step(0.5, Some([80.0, 70.0]), Some([60.0, 65.0]), g);
        assert!((p - expected).abs() < 1e-12, "{p} vs {expected}");
        assert!(p < 0.5, "evidence that i occludes lowers p(u_ij = 1)");
        // No evidence: unchanged; the prior carries over iterations.
        assert!((e_step(0.3, None, None, g) - 0.3).abs() < 1e-12);
        assert!((e_step(0.5, Some([50.0, 50.0]), Some([50.0, 50.0]), g) - 0.5).abs() < 1e-12);
        // Repeated updates with the same evidence move p further in the same direction.
        let p2 = e_step(p, Some([80.0, 70.0]), Some([60.0, 65.0]), g);
        assert!(p2 < p);
    }

    #[test]
    fn latents_are_antisymmetric_and_give_the_occluders() {
        let mut u = OcclusionLatents::new([(2, 0), (0, 1), (1, 0)]);
        assert_eq!(u.pairs().collect::<Vec<_>>(), vec![(0, 1), (0, 2)]);
        assert_eq!(u.p_occluded(0, 1), Some(0.5));
        assert_eq!(u.p_occluded(1, 2), None);
        // At 0.5 every neighbour counts as an occluder (conservative mask).
        assert_eq!(u.occluders_of(0), vec![1, 2]);
        u.set_p_occluded(1, 0, 0.8); // 1 occluded by 0
        assert!((u.p_occluded(0, 1).unwrap() - 0.2).abs() < 1e-12);
        assert_eq!(u.occluders_of(0), vec![2]);
        assert_eq!(u.occluders_of(1), vec![0]);
        u.update(0.01, |x, _| if x == 0 { Some([90.0, 60.0]) } else { Some([40.0, 70.0]) });
        assert!(u.p_occluded(0, 1).unwrap() < 0.2);
        assert!(u.p_occluded(0, 2).unwrap() < 0.5);
    }
}
