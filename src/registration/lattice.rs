//! Exact nearest neighbours among the points of a depth image, searched in the image.
//!
//! The points of one depth camera sit on its pixel grid; a regular subsample (every
//! `stride`-th pixel from an origin) is a lattice with at most one point per cell. A point
//! `Δ` pixels from the projection of a query lies on a ray at an angle of at least
//! `atan(Δ · t)` from the query's ray, with `t = cos²θ_max / f` the smallest angle one pixel
//! step subtends inside the lattice's window (`θ_max` its largest field angle, `f` the larger
//! focal length), so it is at least `z_q · sin(atan(Δ t))` from the query. Searching ring by
//! ring of cells around the query's cell and stopping once that bound for the next ring
//! exceeds the best distance found gives the exact nearest neighbour, usually after one or
//! two rings, with no tree and no allocation. ICP targets built from depth images use it
//! ([`super::icp::IcpTarget::with_lattice`]), and so does MoPR's Chamfer distance.

use nalgebra::Point3;

use crate::geometry::Intrinsics;

/// Marks an empty cell.
const EMPTY: u32 = u32::MAX;

/// A lattice of `stride`-spaced pixels with at most one point each.
#[derive(Debug, Clone, Default)]
pub struct PointLattice {
    x0: usize,
    y0: usize,
    stride: usize,
    cols: usize,
    rows: usize,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// Smallest tangent of the angle between rays one pixel apart inside the lattice.
    tangent_per_px: f64,
    cells: Vec<u32>,
    points: Vec<Point3<f64>>,
}

impl PointLattice {
    /// An empty lattice (set it up with [`PointLattice::reset`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// Clears to the lattice of `stride` whose first cell is pixel `(x0, y0)`, covering the
    /// pixels up to (exclusive) `(x1, y1)` of camera `k`; reuses the buffers.
    pub fn reset(
        &mut self,
        k: &Intrinsics,
        x0: usize,
        y0: usize,
        x1: usize,
        y1: usize,
        stride: usize,
    ) {
        let stride = stride.max(1);
        self.x0 = x0;
        self.y0 = y0;
        self.stride = stride;
        self.cols = x1.saturating_sub(x0).div_ceil(stride);
        self.rows = y1.saturating_sub(y0).div_ceil(stride);
        self.fx = k.fx;
        self.fy = k.fy;
        self.cx = k.cx;
        self.cy = k.cy;
        let mut cos2 = 1.0f64;
        for (x, y) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
            let (u, v) = ((x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy);
            cos2 = cos2.min(1.0 / (1.0 + u * u + v * v));
        }
        self.tangent_per_px = cos2 / k.fx.max(k.fy);
        self.cells.clear();
        self.cells.resize(self.cols * self.rows, EMPTY);
        self.points.clear();
    }

    /// Columns, rows.
    pub fn dims(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// Pixel of cell `(a, b)`.
    pub fn pixel(&self, a: usize, b: usize) -> (usize, usize) {
        (self.x0 + a * self.stride, self.y0 + b * self.stride)
    }

    /// Puts point `p` into cell `(a, b)` (ignored outside the lattice or in a taken cell);
    /// returns its index in [`PointLattice::points`].
    pub fn set(&mut self, a: usize, b: usize, p: Point3<f64>) -> Option<usize> {
        if a >= self.cols || b >= self.rows {
            return None;
        }
        let c = &mut self.cells[b * self.cols + a];
        if *c != EMPTY {
            return None;
        }
        *c = self.points.len() as u32;
        self.points.push(p);
        Some(self.points.len() - 1)
    }

    /// The points, in insertion order.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Points held.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether it holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point to `q` (index, squared distance) among those within `radius_m`, or
    /// `None` when there is none (exact: module docs).
    pub fn nearest_within(&self, q: &Point3<f64>, radius_m: f64) -> Option<(usize, f64)> {
        if self.points.is_empty() || q.z.is_nan() || q.z <= 0.0 {
            return None;
        }
        let u = self.fx * q.x / q.z + self.cx;
        let v = self.fy * q.y / q.z + self.cy;
        let s = self.stride as f64;
        let fa = (u - self.x0 as f64) / s;
        let fb = (v - self.y0 as f64) / s;
        if !(fa.is_finite() && fb.is_finite()) {
            return None;
        }
        let (a, b) = (fa.round() as isize, fb.round() as isize);
        let (cols, rows) = (self.cols as isize, self.rows as isize);
        let mut best = radius_m * radius_m;
        let mut found = None;
        let far = cols.max(rows) + 1;
        let mut k: isize = 0;
        loop {
            // Skip rings that lie wholly outside the lattice.
            let outside = a + k < 0 || a - k >= cols || b + k < 0 || b - k >= rows;
            if !outside {
                for db in -k..=k {
                    let y = b + db;
                    if y < 0 || y >= rows {
                        continue;
                    }
                    let row = (y * cols) as usize;
                    let mut visit = |da: isize| {
                        let x = a + da;
                        if x >= 0 && x < cols {
                            let c = self.cells[row + x as usize];
                            if c != EMPTY {
                                let d2 = (self.points[c as usize] - q).norm_squared();
                                if d2 <= best {
                                    best = d2;
                                    found = Some(c as usize);
                                }
                            }
                        }
                    };
                    if db.abs() == k {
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
            }
            // Unvisited cells are ≥ k + 1 cells from the rounded cell: ≥ (k + ½)·stride px
            // from the query's projection.
            let t = (k as f64 + 0.5) * s * self.tangent_per_px;
            let bound = q.z * t / (1.0 + t * t).sqrt();
            if bound * bound > best || k > far {
                break;
            }
            // Past the lattice on every side: nothing more to see.
            if a - k <= 0 && a + k >= cols - 1 && b - k <= 0 && b + k >= rows - 1 {
                break;
            }
            k += 1;
        }
        found.map(|i| (i, best))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn lattice_nearest_equals_brute_force_on_and_off_the_lattice() {
        let k = Intrinsics::d415_color_1280x720();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for case in 0..30 {
            let stride = 1 + case % 3;
            let (x0, y0) =
                (if case % 2 == 0 { 40 } else { 900 }, if case % 3 == 0 { 20 } else { 500 });
            let mut l = PointLattice::new();
            l.reset(&k, x0, y0, x0 + 60, y0 + 50, stride);
            let (cols, rows) = l.dims();
            for b in 0..rows {
                for a in 0..cols {
                    if rng.random::<f64>() < 0.3 {
                        continue;
                    }
                    let (x, y) = l.pixel(a, b);
                    let z = 0.55 + 0.05 * rng.random::<f64>();
                    l.set(a, b, k.deproject(x as f64, y as f64, z));
                }
            }
            for _ in 0..200 {
                let (x, y) = (
                    x0 as f64 - 10.0 + 80.0 * rng.random::<f64>(),
                    y0 as f64 - 10.0 + 70.0 * rng.random::<f64>(),
                );
                let q = k.deproject(x, y, 0.54 + 0.08 * rng.random::<f64>());
                for radius in [0.001, 0.004, 0.015] {
                    let brute = l
                        .points()
                        .iter()
                        .enumerate()
                        .map(|(i, p)| (i, (p - q).norm_squared()))
                        .filter(|&(_, d)| d <= radius * radius)
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    let fast = l.nearest_within(&q, radius);
                    match (brute, fast) {
                        (None, None) => {}
                        (Some((_, a)), Some((_, b))) => {
                            assert!((a - b).abs() < 1e-15, "case {case}")
                        }
                        other => panic!("case {case}: {other:?}"),
                    }
                }
            }
        }
    }
}
