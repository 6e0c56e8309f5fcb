//! Background planes of a tote scene by sequential RANSAC (Fischler & Bolles 1981) on the
//! back-projected depth: the tote floor, the ground around the tote, the walls and the rims
//! are each a plane holding a large share of the image, a part holds a small one.
//!
//! Each round draws three points, the first anywhere and the other two within
//! [`PlaneParams::sample_window_px`] of it (a wall is a thin strip in a top view, so three
//! points drawn from the whole image would almost never all lie on it), scores the plane
//! through them by its inliers among a grid subsample, refines the best one by least squares
//! on its inliers (smallest eigenvector of their covariance, a few rounds), and keeps it if
//! it holds at least [`PlaneParams::min_fraction`] of the subsample. Its inliers leave the
//! pool and the next plane is sought, up to [`PlaneParams::max_planes`].
//!
//! The inlier tolerance grows with depth like the stereo noise of the camera:
//! σ_z(z) = z² σ_d / (f b) (disparity noise σ_d px, focal length f px, baseline b m).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::geometry::Intrinsics;

/// Smallest |n| of the cross product of a sample's two edges (m²) for a usable plane.
const MIN_SAMPLE_AREA_M2: f64 = 1e-8;
/// Least-squares refinement rounds of the best plane.
const REFINE_ROUNDS: usize = 3;

/// A background plane in the camera frame: points p with n·p + d = 0, n a unit vector facing
/// the camera (d > 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BackgroundPlane {
    /// Unit normal, camera frame, facing the camera.
    pub normal_cam: [f64; 3],
    /// Offset d, metres (the camera's distance to the plane).
    pub offset_m: f64,
    /// Points of the grid subsample within tolerance of the plane when it was found (and
    /// not claimed by an earlier plane).
    pub inlier_px: usize,
}

impl BackgroundPlane {
    /// Signed distance of a camera-frame point, metres (positive on the camera's side).
    pub fn distance_m(&self, p: &[f64; 3]) -> f64 {
        let n = self.normal_cam;
        n[0] * p[0] + n[1] * p[1] + n[2] * p[2] + self.offset_m
    }
}

/// Parameters of the plane search.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneParams {
    /// Most planes to extract.
    pub max_planes: usize,
    /// Smallest share of the valid subsample a plane must hold.
    pub min_fraction: f64,
    /// RANSAC draws per plane.
    pub iterations: usize,
    /// Subsample grid step, px.
    pub sample_stride_px: usize,
    /// Half size of the window the 2nd and 3rd sample points come from, px.
    pub sample_window_px: usize,
    /// Constant part of the inlier tolerance, metres.
    pub tolerance_min_m: f64,
    /// Multiple of the depth noise σ_z(z) added to the tolerance.
    pub tolerance_sigmas: f64,
    /// Disparity noise σ_d, px.
    pub disparity_noise_px: f64,
    /// Stereo baseline b, metres.
    pub baseline_m: f64,
}

/// The camera-frame points of a depth map on a grid, with their pixel index.
pub(super) struct PointGrid {
    pub(super) pixel: Vec<usize>,
    pub(super) point: Vec<[f64; 3]>,
    /// Grid cell (gx, gy) → entry + 1 (0 = no valid depth).
    cell: Vec<usize>,
    /// Entry → its grid cell.
    cell_of: Vec<usize>,
    grid_w: usize,
    grid_h: usize,
}

impl PointGrid {
    pub(super) fn new(k: &Intrinsics, depth_m: &[f32], stride: usize) -> Self {
        let (w, h) = (k.width as usize, k.height as usize);
        let (grid_w, grid_h) = (w.div_ceil(stride), h.div_ceil(stride));
        let mut g = Self {
            pixel: Vec::new(),
            point: Vec::new(),
            cell: vec![0; grid_w * grid_h],
            cell_of: Vec::new(),
            grid_w,
            grid_h,
        };
        for gy in 0..grid_h {
            for gx in 0..grid_w {
                let (x, y) = (gx * stride, gy * stride);
                let p = y * w + x;
                let z = f64::from(depth_m[p]);
                if z > 0.0 && z.is_finite() {
                    g.pixel.push(p);
                    g.point.push(back_project(k, x, y, z));
                    g.cell[gy * grid_w + gx] = g.pixel.len();
                    g.cell_of.push(gy * grid_w + gx);
                }
            }
        }
        g
    }
}

/// Camera-frame point of pixel (x, y) at depth z.
pub(super) fn back_project(k: &Intrinsics, x: usize, y: usize, z: f64) -> [f64; 3] {
    [(x as f64 - k.cx) / k.fx * z, (y as f64 - k.cy) / k.fy * z, z]
}

impl PlaneParams {
    /// Inlier tolerance at depth z, metres.
    pub(super) fn tolerance_m(&self, k: &Intrinsics, z_m: f64) -> f64 {
        self.tolerance_min_m
            + self.tolerance_sigmas * z_m * z_m * self.disparity_noise_px / (k.fx * self.baseline_m)
    }
}

fn plane_through(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> Option<BackgroundPlane> {
    let (a, b, c) = (Vector3::from(*a), Vector3::from(*b), Vector3::from(*c));
    let n = (b - a).cross(&(c - a));
    if n.norm() < MIN_SAMPLE_AREA_M2 {
        return None;
    }
    oriented(n.normalize(), -n.normalize().dot(&a), 0)
}

/// The plane with normal facing the camera (d > 0); `None` for a plane through the camera.
fn oriented(n: Vector3<f64>, d: f64, inlier_px: usize) -> Option<BackgroundPlane> {
    if d.abs() < f64::EPSILON {
        return None;
    }
    let s = d.signum();
    Some(BackgroundPlane { normal_cam: (n * s).into(), offset_m: d * s, inlier_px })
}

/// Least-squares plane through points (smallest eigenvector of the covariance).
fn fit(points: &[[f64; 3]]) -> Option<BackgroundPlane> {
    if points.len() < 3 {
        return None;
    }
    let mean =
        points.iter().fold(Vector3::zeros(), |s, p| s + Vector3::from(*p)) / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = Vector3::from(*p) - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let k = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(k).into_owned();
    oriented(n, -n.dot(&mean), 0)
}

/// Finds the background planes of the points of `grid` (module docs), largest first.
pub(super) fn find_planes(
    k: &Intrinsics,
    grid: &PointGrid,
    params: &PlaneParams,
    seed: u64,
) -> Vec<BackgroundPlane> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = grid.point.len();
    let tol: Vec<f64> = grid.point.iter().map(|p| params.tolerance_m(k, p[2])).collect();
    let mut free = vec![true; n];
    let min_inliers = (params.min_fraction * n as f64).ceil().max(3.0) as usize;
    let win = (params.sample_window_px / params.sample_stride_px.max(1)).max(1) as i64;
    let mut planes = Vec::new();
    let count = |plane: &BackgroundPlane, free: &[bool]| {
        (0..n).filter(|&i| free[i] && plane.distance_m(&grid.point[i]).abs() <= tol[i]).count()
    };
    while planes.len() < params.max_planes {
        let pool: Vec<usize> = (0..n).filter(|&i| free[i]).collect();
        if pool.len() < min_inliers {
            break;
        }
        let mut best: Option<(usize, BackgroundPlane)> = None;
        for _ in 0..params.iterations {
            let a = pool[rng.random_range(0..pool.len())];
            let cell = grid.cell_of[a];
            let (ax, ay) = ((cell % grid.grid_w) as i64, (cell / grid.grid_w) as i64);
            let mut pick = || {
                let gx = ax + rng.random_range(-win..=win);
                let gy = ay + rng.random_range(-win..=win);
                if gx < 0 || gy < 0 || gx >= grid.grid_w as i64 || gy >= grid.grid_h as i64 {
                    return None;
                }
                let e = grid.cell[gy as usize * grid.grid_w + gx as usize];
                (e > 0 && free[e - 1]).then(|| e - 1)
            };
            let (Some(b), Some(c)) = (pick(), pick()) else { continue };
            let Some(plane) = plane_through(&grid.point[a], &grid.point[b], &grid.point[c]) else {
                continue;
            };
            let inliers = count(&plane, &free);
            if best.as_ref().is_none_or(|(m, _)| inliers > *m) {
                best = Some((inliers, plane));
            }
        }
        let Some((_, mut plane)) = best else { break };
        for _ in 0..REFINE_ROUNDS {
            let pts: Vec<[f64; 3]> = (0..n)
                .filter(|&i| free[i] && plane.distance_m(&grid.point[i]).abs() <= tol[i])
                .map(|i| grid.point[i])
                .collect();
            match fit(&pts) {
                Some(p) => plane = p,
                None => break,
            }
        }
        let inliers = count(&plane, &free);
        if inliers < min_inliers {
            break;
        }
        for i in 0..n {
            if free[i] && plane.distance_m(&grid.point[i]).abs() <= tol[i] {
                free[i] = false;
            }
        }
        plane.inlier_px = inliers;
        planes.push(plane);
    }
    planes
}

/// Index of the tote floor among `planes`: of the planes holding at least `min_fraction` of
/// the `total` subsample points and parallel to the largest one within `max_tilt_deg`, the
/// nearest to the camera (the parts lie on it; the ground around a tote is farther, its rims
/// hold too few points).
pub(super) fn floor_index(
    planes: &[BackgroundPlane],
    total: usize,
    min_fraction: f64,
    max_tilt_deg: f64,
) -> Option<usize> {
    let first = planes.first()?;
    let cos_max = max_tilt_deg.to_radians().cos();
    let n0 = Vector3::from(first.normal_cam);
    planes
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            p.inlier_px as f64 >= min_fraction * total as f64
                && Vector3::from(p.normal_cam).dot(&n0).abs() >= cos_max
        })
        .min_by(|a, b| a.1.offset_m.total_cmp(&b.1.offset_m))
        .map(|(i, _)| i)
}

/// Per image row, the column interval `[x0, x1)` inside the convex hull of the largest
/// 4-connected set of `grid` points on `plane` (the tote's inner floor as the image sees
/// it), widened by `margin_px` in every direction. Rows outside: `(0, 0)`.
pub(super) fn interior_rows(
    k: &Intrinsics,
    grid: &PointGrid,
    plane: &BackgroundPlane,
    params: &PlaneParams,
    stride: usize,
    margin_px: usize,
) -> Vec<(usize, usize)> {
    let (w, h) = (k.width as usize, k.height as usize);
    let cells = grid.grid_w * grid.grid_h;
    let mut on = vec![false; cells];
    for (i, p) in grid.point.iter().enumerate() {
        on[grid.cell_of[i]] = plane.distance_m(p).abs() <= params.tolerance_m(k, p[2]);
    }
    // Largest 4-connected component of the on-plane cells.
    let mut comp = vec![usize::MAX; cells];
    let (mut best, mut best_size, mut next) = (usize::MAX, 0usize, 0usize);
    let mut stack = Vec::new();
    for start in 0..cells {
        if !on[start] || comp[start] != usize::MAX {
            continue;
        }
        let mut size = 0;
        comp[start] = next;
        stack.push(start);
        while let Some(c) = stack.pop() {
            size += 1;
            let (x, y) = (c % grid.grid_w, c / grid.grid_w);
            let nb = [
                (x > 0).then(|| c - 1),
                (x + 1 < grid.grid_w).then(|| c + 1),
                (y > 0).then(|| c - grid.grid_w),
                (y + 1 < grid.grid_h).then(|| c + grid.grid_w),
            ];
            for q in nb.into_iter().flatten() {
                if on[q] && comp[q] == usize::MAX {
                    comp[q] = next;
                    stack.push(q);
                }
            }
        }
        if size > best_size {
            (best, best_size) = (next, size);
        }
        next += 1;
    }
    let pts: Vec<(f64, f64)> = (0..cells)
        .filter(|&c| comp[c] == best)
        .map(|c| (((c % grid.grid_w) * stride) as f64, ((c / grid.grid_w) * stride) as f64))
        .collect();
    let hull = crate::geometry::hull::convex_hull(pts);
    let mut rows = vec![(0usize, 0usize); h];
    if hull.len() < 3 {
        return rows;
    }
    let mut spans = vec![(f64::INFINITY, f64::NEG_INFINITY); h];
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let (y0, y1) = (a.1.min(b.1), a.1.max(b.1));
        let (first, last) = (y0.ceil() as usize, (y1.floor() as usize).min(h - 1));
        for (y, span) in spans.iter_mut().enumerate().take(last + 1).skip(first) {
            let x = if (b.1 - a.1).abs() < f64::EPSILON {
                a.0.min(b.0)
            } else {
                a.0 + (y as f64 - a.1) * (b.0 - a.0) / (b.1 - a.1)
            };
            let xs = if (b.1 - a.1).abs() < f64::EPSILON { a.0.max(b.0) } else { x };
            span.0 = span.0.min(x);
            span.1 = span.1.max(xs);
        }
    }
    for (y, row) in rows.iter_mut().enumerate() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &spans[y.saturating_sub(margin_px)..(y + margin_px + 1).min(h)] {
            lo = lo.min(s.0);
            hi = hi.max(s.1);
        }
        if lo <= hi {
            let x0 = (lo - margin_px as f64).max(0.0) as usize;
            let x1 = ((hi + margin_px as f64 + 1.0).max(0.0) as usize).min(w);
            *row = (x0, x1);
        }
    }
    rows
}
