//! Solid voxelization of a closed mesh by ray-parity scanlines ([`VoxelGrid::from_mesh`]),
//! for the collision term L_C of DESIGN.md §5.1.

use nalgebra::{Point3, Vector2, Vector3};
use rayon::prelude::*;

use super::{ModelError, VoxelGrid, MAX_VOXELS};
use crate::geometry::mesh::TriMesh;

impl VoxelGrid {
    /// Solid voxelization: a voxel is occupied when its centre is inside the closed mesh.
    ///
    /// Scanlines along +z through every (x, y) column of centres collect the crossings with
    /// the triangles (2-D point-in-triangle with the top-left fill rule and antisymmetric edge
    /// functions, so a column through a shared edge or vertex is counted exactly once, and a
    /// column grazing a silhouette edge twice or never); a centre is inside when an odd number
    /// of crossings lies above it (ray parity). Parity ignores triangle orientation, so
    /// meshes with misoriented patches (shared model 4 has some) voxelize correctly. The grid
    /// is centred on the bounding box and covers it.
    ///
    /// # Errors
    /// [`ModelError::BadPitch`], [`ModelError::TooManyVoxels`].
    pub fn from_mesh(mesh: &TriMesh, pitch_m: f64) -> Result<Self, ModelError> {
        if !(pitch_m.is_finite() && pitch_m > 0.0) {
            return Err(ModelError::BadPitch { pitch_m });
        }
        let (lo, hi) = mesh.bounding_box().unwrap_or((Point3::origin(), Point3::origin()));
        let size = hi - lo;
        let centre = nalgebra::center(&lo, &hi);
        let mut dims = [0usize; 3];
        let mut origin_m = Point3::origin();
        let mut total: usize = 1;
        for a in 0..3 {
            let cells = (size[a] / pitch_m).ceil().max(1.0);
            if cells > MAX_VOXELS as f64 {
                return Err(ModelError::TooManyVoxels {
                    dims: [usize::MAX; 3],
                    pitch_m,
                    limit: MAX_VOXELS,
                });
            }
            dims[a] = cells as usize;
            origin_m[a] = centre[a] - 0.5 * (dims[a] - 1) as f64 * pitch_m;
            total = total.saturating_mul(dims[a]);
        }
        if total > MAX_VOXELS {
            return Err(ModelError::TooManyVoxels { dims, pitch_m, limit: MAX_VOXELS });
        }
        let [nx, ny, nz] = dims;
        let mut hits: Vec<Vec<f64>> = vec![Vec::new(); nx * ny];
        for t in 0..mesh.triangles.len() {
            let [a3, mut b3, mut c3] = mesh.corners(t);
            let (mut b, mut c) = (Vector2::new(b3.x, b3.y), Vector2::new(c3.x, c3.y));
            let a = Vector2::new(a3.x, a3.y);
            let area2 = orient(&a, &b, &c);
            if area2 == 0.0 || !area2.is_finite() {
                continue; // vertical in projection: its neighbours carry the crossing
            }
            if area2 < 0.0 {
                std::mem::swap(&mut b, &mut c);
                std::mem::swap(&mut b3, &mut c3);
            }
            let area2 = area2.abs();
            let range = |lo: f64, hi: f64, o: f64, n: usize| {
                let first = ((lo - o) / pitch_m).ceil().max(0.0) as usize;
                let last = ((hi - o) / pitch_m).floor();
                let last = if last < 0.0 { None } else { Some((last as usize).min(n - 1)) };
                last.filter(|&l| first <= l).map(|l| first..=l)
            };
            let Some(is) = range(a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x), origin_m.x, nx)
            else {
                continue;
            };
            let Some(js) = range(a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y), origin_m.y, ny)
            else {
                continue;
            };
            for i in is {
                for j in js.clone() {
                    let p = Vector2::new(
                        origin_m.x + i as f64 * pitch_m,
                        origin_m.y + j as f64 * pitch_m,
                    );
                    let (w0, w1, w2) = (edge(&b, &c, &p), edge(&c, &a, &p), edge(&a, &b, &p));
                    if covers(w0, &b, &c) && covers(w1, &c, &a) && covers(w2, &a, &b) {
                        let z = (w0 * a3.z + w1 * b3.z + w2 * c3.z) / area2;
                        hits[i * ny + j].push(z);
                    }
                }
            }
        }
        let mut occupied = vec![false; total];
        occupied.par_chunks_mut(nz).zip(hits.par_iter_mut()).for_each(|(column, col_hits)| {
            col_hits.sort_unstable_by(f64::total_cmp);
            let mut next = 0;
            for (k, cell) in column.iter_mut().enumerate() {
                let z = origin_m.z + k as f64 * pitch_m;
                while next < col_hits.len() && col_hits[next] < z {
                    next += 1;
                }
                *cell = (col_hits.len() - next) % 2 == 1;
            }
        });
        Ok(Self { origin_m, pitch_m, dims, occupied })
    }

    /// Linear index of voxel `[i, j, k]` (z fastest).
    #[inline]
    pub fn index(&self, ijk: [usize; 3]) -> usize {
        (ijk[0] * self.dims[1] + ijk[1]) * self.dims[2] + ijk[2]
    }

    /// Centre of voxel `[i, j, k]`, m.
    #[inline]
    pub fn centre(&self, ijk: [usize; 3]) -> Point3<f64> {
        self.origin_m + Vector3::new(ijk[0] as f64, ijk[1] as f64, ijk[2] as f64) * self.pitch_m
    }

    /// The voxel containing `p`, if inside the grid.
    pub fn voxel_of(&self, p: &Point3<f64>) -> Option<[usize; 3]> {
        let mut ijk = [0usize; 3];
        for a in 0..3 {
            let f = ((p[a] - self.origin_m[a]) / self.pitch_m + 0.5).floor();
            if !(f >= 0.0 && f < self.dims[a] as f64) {
                return None;
            }
            ijk[a] = f as usize;
        }
        Some(ijk)
    }

    /// Whether the voxel containing `p` is occupied (false outside the grid).
    pub fn is_occupied_at(&self, p: &Point3<f64>) -> bool {
        self.voxel_of(p).is_some_and(|ijk| self.occupied[self.index(ijk)])
    }

    /// Number of occupied voxels.
    pub fn occupied_count(&self) -> usize {
        self.occupied.iter().filter(|&&o| o).count()
    }

    /// Occupied volume, m³.
    pub fn volume_m3(&self) -> f64 {
        self.occupied_count() as f64 * self.pitch_m.powi(3)
    }

    /// Centres of the occupied voxels, m, in index order.
    pub fn centres(&self) -> Vec<Point3<f64>> {
        let [_, ny, nz] = self.dims;
        self.occupied
            .iter()
            .enumerate()
            .filter(|(_, &o)| o)
            .map(|(idx, _)| self.centre([idx / (ny * nz), (idx / nz) % ny, idx % nz]))
            .collect()
    }
}

/// Twice the signed area of (a, b, p).
#[inline]
fn orient(a: &Vector2<f64>, b: &Vector2<f64>, p: &Vector2<f64>) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Edge function of the directed edge a→b at p, computed from the lexicographically smaller
/// endpoint so that `edge(a, b, p) == -edge(b, a, p)` exactly.
#[inline]
fn edge(a: &Vector2<f64>, b: &Vector2<f64>, p: &Vector2<f64>) -> f64 {
    if (a.x, a.y) <= (b.x, b.y) {
        orient(a, b, p)
    } else {
        -orient(b, a, p)
    }
}

/// Top-left fill rule for a counter-clockwise triangle (y up): a point on an edge belongs to
/// the triangle only on a "left" edge (going down) or a "top" edge (horizontal, going left).
#[inline]
fn covers(w: f64, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    w > 0.0 || (w == 0.0 && (dy < 0.0 || (dy == 0.0 && dx < 0.0)))
}
