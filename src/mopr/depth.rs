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
//! direction contributes δ). The paper's threshold is 5 mm ([`DEFAULT_DEPTH_THRESHOLD_M`]).
//!
//! Both point sets are depth pixels of one camera on one pixel lattice (every `stride`-th
//! pixel of the instance's window, [`DepthLattice`]), so nearest neighbours are searched in
//! the image: ring by ring of lattice cells around the query's own cell. A point `Δ` pixels
//! away from the query's pixel lies on a ray at angle ≥ `atan(Δ / f)` from the query's ray, so
//! its distance to the query is at least `z_q · sin(atan(Δ / f))`; the search stops as soon as
//! that bound for the next ring exceeds the best distance found, which makes the result the
//! exact nearest neighbour — without a tree, and without allocation. Each nearest-neighbour
//! distance is clipped at [`DEFAULT_CHAMFER_CLIP_M`]: a few points far off (depth bleeding from
//! a neighbour through a mask error, a mirror image of the LC camera) cannot dominate the mean,
//! and a candidate that is off by more than the clip is rejected by the 5 mm threshold all the
//! same.
//!
//! This is the one depth check of the code base: LINE-2D hypotheses are re-ranked by it too
//! ([`crate::mopr::hypotheses`]).

use nalgebra::Point3;

/// Paper §III-B-2: "conservative thresholds for collision and depth losses with 0 and 5 mm".
pub const DEFAULT_DEPTH_THRESHOLD_M: f64 = 0.005;

/// Default clip of one nearest-neighbour distance, m: three times the threshold.
pub const DEFAULT_CHAMFER_CLIP_M: f64 = 0.015;

/// Points on a regular pixel lattice: cell `(a, b)` is pixel `(x0 + a·stride, y0 + b·stride)`
/// and holds at most one camera-frame point (`None` where there is none).
#[derive(Debug, Clone, Default)]
pub struct DepthLattice {
    cols: usize,
    rows: usize,
    cells: Vec<Option<Point3<f64>>>,
    count: usize,
}

impl DepthLattice {
    /// An empty lattice.
    pub fn new() -> Self {
        Self::default()
    }

    /// Clears to `cols × rows` empty cells, reusing the buffer.
    pub fn reset(&mut self, cols: usize, rows: usize) {
        self.cols = cols;
        self.rows = rows;
        self.cells.clear();
        self.cells.resize(cols * rows, None);
        self.count = 0;
    }

    /// Puts a point into cell `(a, b)` (ignored outside the lattice).
    pub fn set(&mut self, a: usize, b: usize, p: Point3<f64>) {
        if a < self.cols && b < self.rows {
            let c = &mut self.cells[b * self.cols + a];
            if c.is_none() {
                self.count += 1;
            }
            *c = Some(p);
        }
    }

    /// Points held.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether it holds no point.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The points with their cells.
    pub fn points(&self) -> impl Iterator<Item = (usize, usize, &Point3<f64>)> + '_ {
        self.cells
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.as_ref().map(|p| (i % self.cols.max(1), i / self.cols.max(1), p)))
    }

    /// Distance from `q` (in cell `(a, b)`) to the nearest point of this lattice, clipped at
    /// `clip_m` (module docs: the search is exact). `stride_over_f` is the smallest angle
    /// (tangent) between the rays of two pixels one lattice step apart: `stride / f`, scaled
    /// by `cos²` of the largest field angle of the window (rays fan out less off-axis).
    pub fn nearest_clipped(&self, q: &Point3<f64>, a: usize, b: usize, stride_over_f: f64, clip_m: f64) -> f64 {
        let mut best = clip_m * clip_m;
        let (a, b) = (a as isize, b as isize);
        let (cols, rows) = (self.cols as isize, self.rows as isize);
        let mut k: isize = 0;
        loop {
            for db in -k..=k {
                let y = b + db;
                if y < 0 || y >= rows {
                    continue;
                }
                let edge_row = db.abs() == k;
                let mut visit = |da: isize| {
                    let x = a + da;
                    if x >= 0 && x < cols {
                        if let Some(p) = &self.cells[(y * cols + x) as usize] {
                            let d2 = (p - q).norm_squared();
                            if d2 < best {
                                best = d2;
                            }
                        }
                    }
                };
                if edge_row {
                    for da in -k..=k {
                        visit(da);
                    }
                } else {
                    visit(-k);
                    if k > 0 {
                        visit(k);
                    }
                }
            }
            // Unvisited cells are ≥ k + 1 cells away: at least that angle off the query's ray.
            let t = (k + 1) as f64 * stride_over_f;
            let bound = q.z * t / (1.0 + t * t).sqrt();
            if bound * bound >= best || k > cols.max(rows) {
                break;
            }
            k += 1;
        }
        best.sqrt()
    }
}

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

/// The smallest angle (as a tangent) between the rays of two pixels `stride` apart inside the
/// window `[x0, x1) × [y0, y1)` of a camera: `stride / max(fx, fy)` times the `cos²` of the
/// window's largest field angle (a pixel step subtends `cos²θ / f` at field angle θ).
pub fn lattice_step_tangent(k: &crate::geometry::Intrinsics, stride: usize, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
    let f = k.fx.max(k.fy);
    let mut cos2 = 1.0f64;
    for (x, y) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
        let (u, v) = ((x - k.cx) / k.fx, (y - k.cy) / k.fy);
        cos2 = cos2.min(1.0 / (1.0 + u * u + v * v));
    }
    stride as f64 / f * cos2
}

fn directed_mean(from: &DepthLattice, to: &DepthLattice, stride_over_f: f64, clip_m: f64) -> f64 {
    let sum: f64 = from.points().map(|(a, b, p)| to.nearest_clipped(p, a, b, stride_over_f, clip_m)).sum();
    sum / from.len() as f64
}

/// The Chamfer distance between two lattices of the same geometry (module docs), nearest
/// distances clipped at `clip_m`; `stride_over_f` as in [`DepthLattice::nearest_clipped`]
/// ([`lattice_step_tangent`]). With no rendered point the candidate explains nothing: both
/// means are `clip_m`.
pub fn chamfer(rendered: &DepthLattice, observed: &DepthLattice, stride_over_f: f64, clip_m: f64) -> Chamfer {
    if rendered.is_empty() || observed.is_empty() {
        return Chamfer { rendered_to_observed_m: clip_m, observed_to_rendered_m: clip_m };
    }
    Chamfer {
        rendered_to_observed_m: directed_mean(rendered, observed, stride_over_f, clip_m),
        observed_to_rendered_m: directed_mean(observed, rendered, stride_over_f, clip_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const F: f64 = 900.0;

    /// A lattice of `n × n` cells at stride `s` px of a surface z(x, y), camera at the origin.
    fn lattice(n: usize, s: usize, mut z: impl FnMut(usize, usize) -> Option<f64>) -> DepthLattice {
        let mut l = DepthLattice::new();
        l.reset(n, n);
        for b in 0..n {
            for a in 0..n {
                if let Some(zz) = z(a, b) {
                    let (u, v) = ((a * s) as f64 - 20.0, (b * s) as f64 - 20.0);
                    l.set(a, b, Point3::new(u / F * zz, v / F * zz, zz));
                }
            }
        }
        l
    }

    #[test]
    fn a_plane_seen_at_a_known_offset_scores_about_twice_the_offset() {
        let s = 2;
        let obs = lattice(20, s, |_, _| Some(0.6));
        let same = chamfer(&obs, &obs, s as f64 / F, DEFAULT_CHAMFER_CLIP_M);
        assert!(same.loss_m() < 1e-12);
        for offset in [0.001, 0.003] {
            let ren = lattice(20, s, |_, _| Some(0.6 + offset));
            let c = chamfer(&ren, &obs, s as f64 / F, DEFAULT_CHAMFER_CLIP_M);
            // Along the view rays (pixel-aligned points), each direction is ≈ the offset.
            assert!((c.loss_m() - 2.0 * offset).abs() < 0.05 * offset, "{c:?}");
        }
        // Beyond the clip every distance is the clip.
        let far = lattice(20, s, |_, _| Some(0.7));
        let c = chamfer(&far, &obs, s as f64 / F, DEFAULT_CHAMFER_CLIP_M);
        assert!((c.loss_m() - 2.0 * DEFAULT_CHAMFER_CLIP_M).abs() < 1e-12);
        // A candidate covering half of the observation: the observed side pays for the rest.
        let half = lattice(20, s, |a, _| (a < 10).then_some(0.6));
        let c = chamfer(&half, &obs, s as f64 / F, DEFAULT_CHAMFER_CLIP_M);
        assert!(c.rendered_to_observed_m < 1e-12);
        assert!(c.observed_to_rendered_m > 0.002 && c.observed_to_rendered_m < 0.01, "{c:?}");
        let empty = lattice(20, s, |_, _| None);
        assert_eq!(chamfer(&empty, &obs, 0.002, 0.015).loss_m(), 0.03, "nothing rendered explains nothing");
    }

    #[test]
    fn lattice_search_equals_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for case in 0..20 {
            let s = 1 + case % 3;
            let holes = 0.2 + 0.03 * case as f64;
            let mut z = |_: usize, _: usize| -> Option<f64> {
                (rng.random::<f64>() > holes).then(|| 0.55 + 0.04 * rng.random::<f64>())
            };
            let a = lattice(24, s, &mut z);
            let b = lattice(24, s, &mut z);
            for clip in [0.002, 0.015] {
                for (qa, qb, q) in a.points() {
                    let brute = b.points().map(|(_, _, p)| (p - q).norm()).fold(clip, f64::min);
                    let fast = b.nearest_clipped(q, qa, qb, s as f64 / F, clip);
                    assert!((fast - brute).abs() < 1e-12, "case {case}: {fast} vs {brute}");
                }
            }
        }
    }
}
