//! Exact diameter of a point cloud (BOP: the largest distance between two model vertices)
//! by cell-pair branch and bound, parallel with rayon; no convex hull needed.

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Point3;
use rayon::prelude::*;

/// Exact diameter of a point set: the largest pairwise distance (0 for fewer than two).
///
/// Branch and bound without a hull. A lower bound comes from farthest-point iterations.
/// Points are bucketed into a coarse grid of cells with tight boxes; a pair of cells can only
/// hold a better pair if the largest distance between their boxes beats the best distance,
/// so only those cell pairs are searched (largest bound first, in parallel with rayon, the
/// best distance shared atomically), and inside them a point is skipped when its largest
/// distance to the other box cannot win. Only provably smaller pairs are skipped, so the
/// result equals brute force; near-spherical clouds, where a bounding-sphere bound prunes
/// nothing, stay fast because antipodal cells are few.
pub fn diameter(points: &[Point3<f64>]) -> f64 {
    let n = points.len();
    if n < 2 {
        return 0.0;
    }
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    // Lower bound: farthest-point iterations from the point farthest from the box centre.
    let c = nalgebra::center(&lo, &hi);
    let mut from = points
        .iter()
        .copied()
        .max_by(|a, b| (a - c).norm_squared().total_cmp(&(b - c).norm_squared()))
        .unwrap_or(c);
    let mut best = 0.0_f64;
    for _ in 0..FARTHEST_POINT_ITERATIONS {
        let (far, d) = points
            .par_iter()
            .map(|p| (*p, (p - from).norm()))
            .reduce(|| (from, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        best = best.max(d);
        from = far;
    }
    let cells = DiameterCells::new(points, &lo, &hi);
    let m = cells.boxes.len();
    // Cell pairs (a ≤ b) whose box-to-box bound beats the lower bound, largest bound first.
    let mut pairs: Vec<(f64, u32, u32)> = (0..m)
        .into_par_iter()
        .flat_map_iter(|a| {
            let cells = &cells;
            (a..m).filter_map(move |b| {
                let ub = box_max_distance(&cells.boxes[a], &cells.boxes[b]);
                (ub > best).then_some((ub, a as u32, b as u32))
            })
        })
        .collect();
    pairs.par_sort_unstable_by(|x, y| y.0.total_cmp(&x.0));
    // Non-negative f64s order like their bit patterns, so fetch_max on bits is a float max.
    let shared = AtomicU64::new(best.to_bits());
    pairs.par_iter().for_each(|&(ub, a, b)| {
        let mut bound = f64::from_bits(shared.load(Ordering::Relaxed));
        if ub <= bound {
            return;
        }
        let (pa, pb) = (cells.points(a as usize), cells.points(b as usize));
        let box_b = &cells.boxes[b as usize];
        let mut local = 0.0_f64;
        for (i, p) in pa.iter().enumerate() {
            if point_box_max_distance(p, box_b) <= bound {
                continue;
            }
            let others = if a == b { &pb[i + 1..] } else { pb };
            for q in others {
                let d = (p - q).norm();
                if d > local {
                    local = d;
                    bound = bound.max(d);
                }
            }
        }
        shared.fetch_max(local.to_bits(), Ordering::Relaxed);
    });
    f64::from_bits(shared.load(Ordering::Relaxed))
}

/// Farthest-point iterations for the initial diameter lower bound.
const FARTHEST_POINT_ITERATIONS: usize = 3;

/// Target points per grid cell in [`diameter`].
const DIAMETER_POINTS_PER_CELL: f64 = 16.0;

/// Most grid cells per axis in [`diameter`].
const DIAMETER_MAX_CELLS_PER_AXIS: usize = 24;

/// Most non-empty cells in [`diameter`]: the cell-pair scan is quadratic in them (2048 cells,
/// 2 M pairs); a coarser grid is used when a finer one would have more.
const DIAMETER_MAX_CELLS: usize = 2048;

/// Points of a cloud bucketed into grid cells, each with the tight box of its points.
struct DiameterCells {
    /// Points sorted by cell.
    sorted: Vec<Point3<f64>>,
    /// `starts[c]..starts[c + 1]` are the points of non-empty cell `c`.
    starts: Vec<usize>,
    /// Tight box `(lo, hi)` of each non-empty cell.
    boxes: Vec<(Point3<f64>, Point3<f64>)>,
}

impl DiameterCells {
    fn new(points: &[Point3<f64>], lo: &Point3<f64>, hi: &Point3<f64>) -> Self {
        let mut k = ((points.len() as f64 / DIAMETER_POINTS_PER_CELL).cbrt().ceil() as usize)
            .clamp(1, DIAMETER_MAX_CELLS_PER_AXIS);
        let size = hi - lo;
        let cell_of = |p: &Point3<f64>, k: usize| {
            let mut id = 0;
            for a in 0..3 {
                let f = if size[a] > 0.0 { (p[a] - lo[a]) / size[a] * k as f64 } else { 0.0 };
                id = id * k + (f.max(0.0) as usize).min(k - 1);
            }
            id
        };
        while k > 1 {
            let mut used = vec![false; k * k * k];
            points.iter().for_each(|p| used[cell_of(p, k)] = true);
            if used.iter().filter(|&&u| u).count() <= DIAMETER_MAX_CELLS {
                break;
            }
            k -= 1;
        }
        let mut keyed: Vec<(usize, Point3<f64>)> =
            points.iter().map(|p| (cell_of(p, k), *p)).collect();
        keyed.sort_unstable_by_key(|e| e.0);
        let mut starts = Vec::new();
        let mut boxes: Vec<(Point3<f64>, Point3<f64>)> = Vec::new();
        for (i, (id, p)) in keyed.iter().enumerate() {
            if i == 0 || keyed[i - 1].0 != *id {
                starts.push(i);
                boxes.push((*p, *p));
            } else if let Some(b) = boxes.last_mut() {
                b.0 = b.0.inf(p);
                b.1 = b.1.sup(p);
            }
        }
        starts.push(keyed.len());
        Self { sorted: keyed.into_iter().map(|e| e.1).collect(), starts, boxes }
    }

    fn points(&self, cell: usize) -> &[Point3<f64>] {
        &self.sorted[self.starts[cell]..self.starts[cell + 1]]
    }
}

/// Relative slack on the box bounds of [`diameter`], so that rounding can never make a
/// bound fall below a distance it bounds (an f64 norm is within a few ulps, ~10⁻¹⁵).
const BOUND_SLACK: f64 = 1e-12;

/// Largest distance between a point of box `a` and a point of box `b`.
fn box_max_distance(a: &(Point3<f64>, Point3<f64>), b: &(Point3<f64>, Point3<f64>)) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        let d = (a.1[k] - b.0[k]).abs().max((b.1[k] - a.0[k]).abs());
        s += d * d;
    }
    s.sqrt() * (1.0 + BOUND_SLACK)
}

/// Largest distance from `p` to a point of box `b`.
fn point_box_max_distance(p: &Point3<f64>, b: &(Point3<f64>, Point3<f64>)) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        let d = (p[k] - b.0[k]).abs().max((b.1[k] - p[k]).abs());
        s += d * d;
    }
    s.sqrt() * (1.0 + BOUND_SLACK)
}
/// Diameter by comparing every pair, O(n²): the reference [`diameter`] is checked against.
pub fn diameter_exhaustive(points: &[Point3<f64>]) -> f64 {
    let mut best = 0.0_f64;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            best = best.max((a - b).norm());
        }
    }
    best
}
