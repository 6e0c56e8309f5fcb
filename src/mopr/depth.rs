//! Depth constraint L_D (paper §III-B-1, DESIGN §5.1): `L_D(i) = D_i`, the Chamfer distance
//! (Chen et al., ECCV'22, Eq. 5; `reference/algorithms.md` §1) between the observed depth
//! points inside instance i's mask and the model points of the candidate that are visible
//! from the camera — the rendered depth of the candidate, with the other instances at their
//! current poses rendered too so that what they hide is not "visible" — restricted to the
//! same mask ("CD within the boundary"):
//!
//! `D = (1/|R|) Σ_{r∈R} min_{o∈O} ‖r − o‖ + (1/|O|) Σ_{o∈O} min_{r∈R} ‖o − r‖`,
//!
//! plain L2 distances (not squared), both directions, metres. A perfect pose seen with
//! noise-free depth scores 0; a plane seen at an offset δ along its normal scores 2δ (each
//! direction contributes δ). The paper's threshold is 5 mm, ours 7 mm ([`DEFAULT_DEPTH_THRESHOLD_M`]).
//!
//! Both point sets are depth pixels of one camera on one pixel lattice (every `stride`-th
//! pixel of the instance's window), so nearest neighbours are searched exactly in the image
//! ([`crate::registration::lattice`]) — without a tree, and without allocation. Each nearest-neighbour
//! distance is clipped at [`DEFAULT_CHAMFER_CLIP_M`]: a few points far off (depth bleeding from
//! a neighbour through a mask error, a mirror image of the LC camera) cannot dominate the mean,
//! and a candidate that is off by more than the clip everywhere scores twice the clip, which the
//! threshold (below that) rejects all the same.
//!
//! This is the one depth check of the code base: LINE-2D hypotheses are re-ranked by it too
//! ([`crate::mopr::hypotheses`]).

use crate::registration::lattice::PointLattice;

/// Paper §III-B-2: "conservative thresholds for collision and depth losses with 0 and 5 mm".
pub const PAPER_DEPTH_THRESHOLD_M: f64 = 0.005;

/// Default L_D threshold: 7 mm, looser than the paper's 5 mm ([`PAPER_DEPTH_THRESHOLD_M`]).
/// On LC depth of shiny parts (mirror images, bleeding, holes) the right pose's L_D is often
/// 5–6 mm, so at 5 mm every candidate of such an instance was rejected. Measured with `glint
/// reason --min-score 0 --depth-threshold-mm 5|7` and `bench/score_cut.sh … 0.2` on the
/// README's 40 totes (seed 0, chosen on) and on 40 held-out totes (seed 11), poses at the
/// default minimum score 0.2: precision /
/// recall 92.0 / 71.6 → 91.3 / 78.3 (seed 0) and 90.9 / 72.5 → 90.7 / 81.2 (seed 11). The
/// reliability score's depth factor `exp(−L_D / threshold)` scales with it.
pub const DEFAULT_DEPTH_THRESHOLD_M: f64 = 0.007;

/// Default clip of one nearest-neighbour distance, m: the paper's threshold. A point farther
/// than that from the other set is an outlier whatever its distance (the LC camera's
/// mirror images, bleeding across a mask error), so it counts as the threshold and no more: a
/// right pose with a fifth of its observed points wrong scores about 1 mm from them, not 3 mm,
/// while a pose off by more than the threshold everywhere still scores twice the threshold.
/// On 10 simulated totes with the realistic LC model (issue #12), clipping at three times the
/// threshold rejected every candidate of 184 of 330 instances; at the threshold, recall went
/// from 46 % to 72 % at equal precision (`glint reason --chamfer-clip-mm 15` vs the default).
pub const DEFAULT_CHAMFER_CLIP_M: f64 = PAPER_DEPTH_THRESHOLD_M;

/// The two directed means of a Chamfer distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chamfer {
    /// Mean distance from rendered to observed points, m.
    pub rendered_to_observed_m: f64,
    /// Mean distance from observed to rendered points, m.
    pub observed_to_rendered_m: f64,
}

impl Chamfer {
    /// L_D = the sum of both means, m.
    pub fn loss_m(&self) -> f64 {
        self.rendered_to_observed_m + self.observed_to_rendered_m
    }
}

fn directed_mean(from: &PointLattice, to: &PointLattice, clip_m: f64) -> f64 {
    let sum: f64 = from
        .points()
        .iter()
        .map(|p| to.nearest_within(p, clip_m).map_or(clip_m, |(_, d2)| d2.sqrt()))
        .sum();
    sum / from.len() as f64
}

/// The Chamfer distance between the rendered and observed points (module docs), nearest
/// distances clipped at `clip_m`. With no rendered point the candidate explains nothing: both
/// means are `clip_m`.
pub fn chamfer(rendered: &PointLattice, observed: &PointLattice, clip_m: f64) -> Chamfer {
    if rendered.is_empty() || observed.is_empty() {
        return Chamfer { rendered_to_observed_m: clip_m, observed_to_rendered_m: clip_m };
    }
    Chamfer {
        rendered_to_observed_m: directed_mean(rendered, observed, clip_m),
        observed_to_rendered_m: directed_mean(observed, rendered, clip_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;
    use rand::{Rng, SeedableRng};

    /// A lattice of `n × n` cells at stride `s` px around the principal point of a surface z.
    fn lattice(n: usize, s: usize, mut z: impl FnMut(usize, usize) -> Option<f64>) -> PointLattice {
        let k = Intrinsics::d415_color_1280x720();
        let (x0, y0) = (k.cx as usize - 20, k.cy as usize - 20);
        let mut l = PointLattice::new();
        l.reset(&k, x0, y0, x0 + n * s, y0 + n * s, s);
        for b in 0..n {
            for a in 0..n {
                if let Some(zz) = z(a, b) {
                    let (x, y) = l.pixel(a, b);
                    l.set(a, b, k.deproject(x as f64, y as f64, zz));
                }
            }
        }
        l
    }

    #[test]
    fn a_plane_seen_at_a_known_offset_scores_about_twice_the_offset() {
        let s = 2;
        let obs = lattice(20, s, |_, _| Some(0.6));
        let same = chamfer(&obs, &obs, DEFAULT_CHAMFER_CLIP_M);
        assert!(same.loss_m() < 1e-12);
        for offset in [0.001, 0.003] {
            let ren = lattice(20, s, |_, _| Some(0.6 + offset));
            let c = chamfer(&ren, &obs, DEFAULT_CHAMFER_CLIP_M);
            // Near the principal point the plane's normal is the view ray: each direction ≈ δ.
            assert!((c.loss_m() - 2.0 * offset).abs() < 0.05 * offset, "{c:?}");
        }
        // Beyond the clip every distance is the clip.
        let far = lattice(20, s, |_, _| Some(0.7));
        let c = chamfer(&far, &obs, DEFAULT_CHAMFER_CLIP_M);
        assert!((c.loss_m() - 2.0 * DEFAULT_CHAMFER_CLIP_M).abs() < 1e-12);
        // A candidate covering half of the observation: the observed side pays for the rest.
        let half = lattice(20, s, |a, _| (a < 10).then_some(0.6));
        let c = chamfer(&half, &obs, DEFAULT_CHAMFER_CLIP_M);
        assert!(c.rendered_to_observed_m < 1e-12);
        assert!(c.observed_to_rendered_m > 0.002 && c.observed_to_rendered_m < 0.01, "{c:?}");
        let empty = lattice(20, s, |_, _| None);
        assert_eq!(
            chamfer(&empty, &obs, 0.015).loss_m(),
            0.03,
            "nothing rendered explains nothing"
        );
        // Noise: random depth jitter gives a small positive distance, symmetric in the two sets.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let noisy = lattice(20, s, |_, _| Some(0.6 + 0.001 * (rng.random::<f64>() - 0.5)));
        let c = chamfer(&noisy, &obs, DEFAULT_CHAMFER_CLIP_M);
        assert!(c.loss_m() > 1e-4 && c.loss_m() < 1e-3, "{c:?}");
    }
}
