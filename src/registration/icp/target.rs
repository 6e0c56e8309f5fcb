//! The ICP target: observed scene points with their normals and a kd-tree, built once per
//! instance and shared by every ICP against it; and normal estimation by local PCA.

use super::IcpError;
use crate::registration::lattice::PointLattice;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use std::num::NonZero;

/// Default neighbourhood size of [`estimate_normals`] when [`IcpTarget::new`] estimates them.
pub const DEFAULT_NORMAL_NEIGHBOURS: usize = 20;

/// Smallest neighbourhood that defines a plane.
const MIN_NORMAL_NEIGHBOURS: usize = 3;

/// Given normals shorter than this are rejected as zero.
const MIN_NORMAL_NORM: f64 = 1e-9;

/// Points per kd-tree leaf. 32 was fastest for 500–10 000-point ICP queries in
/// `benches/icp.rs` among {16, 32, 64}.
const TREE_BUCKET: usize = 32;

/// Coordinates are stored in the tree as `f32` (half the memory traffic of `f64`; ~0.1 µm
/// resolution at 1 m, far below depth noise); the distances ICP uses are recomputed in `f64`
/// from the stored points, so accuracy is unaffected beyond ties at that resolution.
type Tree = ImmutableKdTree<f32, u32, 3, TREE_BUCKET>;

/// Cell size (m) of the proximity grid: the default correspondence limit (DESIGN.md §5.4),
/// enlarged by a relative margin so floating-point rounding at cell borders never rejects a
/// point within the limit.
const NEAR_GRID_CELL_M: f64 = super::DEFAULT_MAX_CORRESPONDENCE_DISTANCE_M * (1.0 + 1e-6);

/// Largest proximity grid built (cells, one bit each: 2 MiB); a target spanning more (a
/// whole scene at fine resolution) simply skips the filter.
const NEAR_GRID_MAX_CELLS: usize = 1 << 24;

/// A dilated occupancy bitmap of the target: a cell is marked when any target point lies in
/// it or in one of its 26 neighbours. A query whose cell is unmarked (or outside the grid) is
/// farther than one cell from every target point, so it is rejected without the kd-tree
/// search, which is slowest exactly for such far queries (the hidden side of the model, parts
/// of the source beyond the observation). The test is exact: it never rejects a point within
/// the cell size.
#[derive(Debug, Clone)]
struct NearGrid {
    origin: Vector3<f64>,
    inv_cell: f64,
    dims: [usize; 3],
    bits: Vec<u64>,
}

impl NearGrid {
    fn new(points: &[Point3<f64>], cell_m: f64) -> Option<Self> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let origin = lo - Vector3::repeat(cell_m);
        let mut dims = [0usize; 3];
        let mut total: usize = 1;
        for a in 0..3 {
            let n = ((hi[a] - lo[a]) / cell_m).floor();
            if !(n.is_finite() && n < NEAR_GRID_MAX_CELLS as f64) {
                return None;
            }
            dims[a] = n as usize + 3;
            total = total.checked_mul(dims[a])?;
        }
        if total > NEAR_GRID_MAX_CELLS {
            return None;
        }
        let mut grid =
            Self { origin, inv_cell: 1.0 / cell_m, dims, bits: vec![0; total.div_ceil(64)] };
        for p in points {
            let Some([i, j, k]) = grid.cell(&p.coords) else {
                continue;
            };
            for ii in i.saturating_sub(1)..=(i + 1).min(dims[0] - 1) {
                for jj in j.saturating_sub(1)..=(j + 1).min(dims[1] - 1) {
                    for kk in k.saturating_sub(1)..=(k + 1).min(dims[2] - 1) {
                        let idx = (ii * dims[1] + jj) * dims[2] + kk;
                        if let Some(w) = grid.bits.get_mut(idx / 64) {
                            *w |= 1 << (idx % 64);
                        }
                    }
                }
            }
        }
        Some(grid)
    }

    #[inline(always)]
    fn cell(&self, p: &Vector3<f64>) -> Option<[usize; 3]> {
        let f = (p - self.origin) * self.inv_cell;
        let mut c = [0usize; 3];
        for a in 0..3 {
            // NaN fails both range tests.
            if !(0.0..self.dims[a] as f64).contains(&f[a]) {
                return None;
            }
            c[a] = f[a] as usize;
        }
        Some(c)
    }

    #[inline(always)]
    fn may_be_near(&self, p: &Vector3<f64>) -> bool {
        match self.cell(p) {
            Some([i, j, k]) => {
                let idx = (i * self.dims[1] + j) * self.dims[2] + k;
                self.bits.get(idx / 64).is_some_and(|w| w & (1 << (idx % 64)) != 0)
            }
            None => false,
        }
    }
}

/// The nearest target point to a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestPoint {
    /// Index into [`IcpTarget::points`].
    pub index: usize,
    /// Squared distance to the query (m²), computed in `f64`.
    pub distance_sq_m2: f64,
}

/// The observed (target) cloud of one instance in the camera frame, with unit normals and a
/// kd-tree over the points. Immutable and `Sync`: build once, share across threads.
#[derive(Debug, Clone)]
pub struct IcpTarget {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    tree: Tree,
    /// Exact image-space nearest neighbours for targets built from a depth image
    /// ([`IcpTarget::with_lattice`]); the kd-tree otherwise.
    lattice: Option<PointLattice>,
    near_grid: Option<NearGrid>,
}

impl IcpTarget {
    /// Builds the target from camera-frame points (m). `normals` (one per point, any length,
    /// normalized here) are used as given; with `None` they are estimated by
    /// [`estimate_normals`] with [`DEFAULT_NORMAL_NEIGHBOURS`] neighbours, oriented towards the
    /// camera at the origin.
    pub fn new(
        points: Vec<Point3<f64>>,
        normals: Option<Vec<Vector3<f64>>>,
    ) -> Result<Self, IcpError> {
        validate_points(&points)?;
        let normals = match normals {
            Some(mut normals) => {
                if normals.len() != points.len() {
                    return Err(IcpError::NormalCountMismatch {
                        points: points.len(),
                        normals: normals.len(),
                    });
                }
                for (index, n) in normals.iter_mut().enumerate() {
                    let norm = n.norm();
                    if !(norm.is_finite() && norm > MIN_NORMAL_NORM) {
                        return Err(IcpError::InvalidNormal { index });
                    }
                    *n /= norm;
                }
                normals
            }
            None => estimate_normals(&points, DEFAULT_NORMAL_NEIGHBOURS, &Point3::origin())?,
        };
        let tree = build_tree(&points);
        let near_grid = NearGrid::new(&points, NEAR_GRID_CELL_M);
        Ok(Self { points, normals, tree, lattice: None, near_grid })
    }

    /// The points (camera frame, m).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// The unit normals, one per point.
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false (an empty target is rejected by [`IcpTarget::new`]).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Whether the exact proximity pre-test applies to a correspondence limit of
    /// `max_distance_m` (it does up to the default 4 mm limit, for targets of bounded extent).
    #[inline]
    pub(super) fn has_near_grid_for(&self, max_distance_m: f64) -> bool {
        self.near_grid.is_some() && max_distance_m <= NEAR_GRID_CELL_M
    }

    /// The nearest target point to `p` if one may lie within the grid cell size (`None`
    /// means none does); requires [`Self::has_near_grid_for`].
    #[inline]
    pub(super) fn nearest_if_near(&self, p: &Point3<f64>) -> Option<NearestPoint> {
        match &self.near_grid {
            Some(g) if !g.may_be_near(&p.coords) => None,
            _ => match &self.lattice {
                // Exact within the cell size, `None` beyond it: the same contract.
                Some(l) => l
                    .nearest_within(p, NEAR_GRID_CELL_M)
                    .map(|(index, distance_sq_m2)| NearestPoint { index, distance_sq_m2 }),
                None => Some(self.nearest(p)),
            },
        }
    }

    /// Builds the target from the points of a depth-image lattice (their order is the
    /// lattice's), with estimated normals, and searches correspondences within the ICP
    /// distance limit in the image ([`crate::registration::lattice`]) instead of the kd-tree.
    ///
    /// # Errors
    /// As [`IcpTarget::new`].
    pub fn with_lattice(lattice: PointLattice) -> Result<Self, IcpError> {
        let mut t = Self::new(lattice.points().to_vec(), None)?;
        t.lattice = Some(lattice);
        Ok(t)
    }

    /// The nearest target point to `p`.
    #[inline]
    pub fn nearest(&self, p: &Point3<f64>) -> NearestPoint {
        let query = [p.x as f32, p.y as f32, p.z as f32];
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&query);
        let j = nn.item as usize;
        // The tree was built from `points`, so every item indexes it.
        let d2 = self.points.get(j).map_or(f64::INFINITY, |q| (p - q).norm_squared());
        NearestPoint { index: j, distance_sq_m2: d2 }
    }
}

fn validate_points(points: &[Point3<f64>]) -> Result<(), IcpError> {
    if points.is_empty() {
        return Err(IcpError::EmptyCloud { cloud: "target" });
    }
    let max = u32::MAX as usize;
    if points.len() > max {
        return Err(IcpError::TooManyPoints { points: points.len(), max });
    }
    if let Some(index) = points.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
        return Err(IcpError::NonFinitePoint { cloud: "target", index });
    }
    Ok(())
}

fn build_tree(points: &[Point3<f64>]) -> Tree {
    let coords: Vec<[f32; 3]> =
        points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    Tree::new_from_slice(&coords)
}

/// Unit normals of `points` by local PCA: the eigenvector of the smallest eigenvalue of the
/// covariance of each point's `k` nearest neighbours (itself included; `k` is clamped to the
/// cloud size), flipped to face `viewpoint` (the camera centre, in the points' frame).
/// Where the neighbourhood has no defined plane (fewer than 3 points, all coincident) the
/// normal is the unit direction towards the viewpoint. Runs in parallel over points.
pub fn estimate_normals(
    points: &[Point3<f64>],
    k: usize,
    viewpoint: &Point3<f64>,
) -> Result<Vec<Vector3<f64>>, IcpError> {
    if k < MIN_NORMAL_NEIGHBOURS {
        return Err(IcpError::InvalidParam {
            name: "k",
            value: k as f64,
            reason: "normal estimation needs at least 3 neighbours",
        });
    }
    if !viewpoint.coords.iter().all(|v| v.is_finite()) {
        return Err(IcpError::InvalidParam {
            name: "viewpoint",
            value: f64::NAN,
            reason: "must be finite",
        });
    }
    validate_points(points)?;
    let tree = build_tree(points);
    let k = k.min(points.len());
    let normals = points
        .par_iter()
        .map(|p| {
            let to_view = viewpoint - p;
            let fallback = to_view.try_normalize(0.0).unwrap_or_else(Vector3::z);
            let Some(kk) = NonZero::new(k).filter(|kk| kk.get() >= MIN_NORMAL_NEIGHBOURS) else {
                return fallback;
            };
            let query = [p.x as f32, p.y as f32, p.z as f32];
            let neighbours = tree.nearest_n::<SquaredEuclidean>(&query, kk);
            let mut mean = Vector3::zeros();
            for nb in &neighbours {
                mean += points[nb.item as usize].coords;
            }
            mean /= neighbours.len() as f64;
            let mut cov = Matrix3::zeros();
            for nb in &neighbours {
                let d = points[nb.item as usize].coords - mean;
                cov += d * d.transpose();
            }
            if cov.trace() <= 0.0 {
                return fallback;
            }
            let eig = SymmetricEigen::new(cov);
            let n: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
            let n = n.try_normalize(0.0).unwrap_or(fallback);
            if n.dot(&to_view) < 0.0 {
                -n
            } else {
                n
            }
        })
        .collect();
    Ok(normals)
}
