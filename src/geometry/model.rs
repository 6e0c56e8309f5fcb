//! Object models: a part's mesh in metres with what the pipeline precomputes from it once —
//! the exact diameter (BOP: the largest distance between two vertices; it scales the ADD(-S)
//! threshold and MoPR's tolerances), the symmetry set (paper Eq. 10), seeded surface samples
//! (ICP, Chamfer depth term of DESIGN.md §5.1) and a solid voxel occupancy grid (collision
//! term L_C of DESIGN.md §5.1, voxel ≈ 1–2 mm).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Point3, Vector2, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::mesh::{MeshError, TriMesh};
use super::mesh_io::{load_bop_model, MeshIoError};
use super::models_info::{read_models_info, ModelsInfoError};
use super::symmetry::{SymmetryError, SymmetrySet, DEFAULT_CONTINUOUS_STEP_RAD};

/// Default number of surface samples per model.
pub const DEFAULT_SURFACE_SAMPLES: usize = 2000;

/// Default voxel pitch, m: 1.5 mm, inside DESIGN.md §5.1's 1–2 mm.
pub const DEFAULT_VOXEL_PITCH_M: f64 = 0.0015;

/// Largest voxel grid built (64 M voxels, 64 MB of occupancy): a finer pitch for the model's
/// size is a configuration error.
pub const MAX_VOXELS: usize = 1 << 26;

/// Errors building an [`ObjectModel`].
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The mesh has no triangles.
    #[error("object {obj_id}: mesh has no triangles")]
    EmptyMesh {
        /// Object id.
        obj_id: u32,
    },
    /// The mesh fails validation.
    #[error("object {obj_id}: invalid mesh: {source}")]
    InvalidMesh {
        /// Object id.
        obj_id: u32,
        /// The validation error.
        source: MeshError,
    },
    /// All vertices coincide.
    #[error("object {obj_id}: mesh has zero diameter")]
    ZeroDiameter {
        /// Object id.
        obj_id: u32,
    },
    /// The voxel pitch must be finite and positive.
    #[error("voxel pitch {pitch_m} m must be finite and positive")]
    BadPitch {
        /// The pitch given.
        pitch_m: f64,
    },
    /// The voxel grid would exceed [`MAX_VOXELS`].
    #[error("voxel grid {dims:?} at pitch {pitch_m} m exceeds {limit} voxels")]
    TooManyVoxels {
        /// Grid dimensions.
        dims: [usize; 3],
        /// The pitch given.
        pitch_m: f64,
        /// [`MAX_VOXELS`].
        limit: usize,
    },
    /// A required file does not exist.
    #[error("missing file {path}")]
    MissingFile {
        /// The file.
        path: PathBuf,
    },
    /// `models_info.json` has no entry for the object.
    #[error("{path}: no entry for object {obj_id}")]
    MissingObject {
        /// The `models_info.json` read.
        path: PathBuf,
        /// Object id.
        obj_id: u32,
    },
    /// The symmetries of `models_info.json` are invalid.
    #[error("object {obj_id}: {source}")]
    Symmetry {
        /// Object id.
        obj_id: u32,
        /// The symmetry error.
        source: SymmetryError,
    },
    /// Reading the mesh failed.
    #[error(transparent)]
    MeshIo(#[from] MeshIoError),
    /// Reading `models_info.json` failed.
    #[error(transparent)]
    ModelsInfo(#[from] ModelsInfoError),
}

/// Parameters of [`ObjectModel::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParams {
    /// Surface samples drawn ([`DEFAULT_SURFACE_SAMPLES`]).
    pub n_surface_samples: usize,
    /// Voxel pitch of the solid occupancy grid, m ([`DEFAULT_VOXEL_PITCH_M`]).
    pub voxel_pitch_m: f64,
    /// Discretization step of continuous symmetries, rad ([`DEFAULT_CONTINUOUS_STEP_RAD`]).
    pub continuous_symmetry_step_rad: f64,
    /// Seed of the surface sampler (default 0).
    pub seed: u64,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            n_surface_samples: DEFAULT_SURFACE_SAMPLES,
            voxel_pitch_m: DEFAULT_VOXEL_PITCH_M,
            continuous_symmetry_step_rad: DEFAULT_CONTINUOUS_STEP_RAD,
            seed: 0,
        }
    }
}

/// Points sampled uniformly on a surface with their (face) unit normals.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfaceSamples {
    /// Sample positions, m, model frame.
    pub points: Vec<Point3<f64>>,
    /// Unit normal of the triangle each point lies on.
    pub normals: Vec<Vector3<f64>>,
}

/// A solid occupancy grid: voxel `[i, j, k]` has its centre at `origin_m + pitch_m·(i, j, k)`
/// and is occupied when that centre lies inside the closed mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelGrid {
    /// Centre of voxel `[0, 0, 0]`, m.
    pub origin_m: Point3<f64>,
    /// Edge length of a voxel, m.
    pub pitch_m: f64,
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
    /// Occupancy, z fastest: index `(i·dims[1] + j)·dims[2] + k` ([`VoxelGrid::index`]).
    pub occupied: Vec<bool>,
}

/// An object model: mesh in metres plus precomputed diameter, symmetries, surface samples
/// and solid voxels.
#[derive(Debug, Clone)]
pub struct ObjectModel {
    /// BOP object id.
    pub obj_id: u32,
    /// The mesh, m, model frame.
    pub mesh: TriMesh,
    /// Exact diameter, m: the largest distance between two vertices ([`diameter`]).
    pub diameter_m: f64,
    /// Symmetry transforms (identity first).
    pub symmetries: SymmetrySet,
    /// Seeded surface samples ([`sample_surface`]).
    pub samples: SurfaceSamples,
    /// Solid occupancy at `voxel_pitch_m` ([`VoxelGrid::from_mesh`]).
    pub voxels: VoxelGrid,
}

impl ObjectModel {
    /// Builds a model from a mesh in metres.
    ///
    /// # Errors
    /// An empty or invalid mesh, zero diameter, a bad voxel pitch, or a grid over
    /// [`MAX_VOXELS`].
    pub fn new(
        obj_id: u32,
        mesh: TriMesh,
        symmetries: SymmetrySet,
        params: &ModelParams,
    ) -> Result<Self, ModelError> {
        match mesh.validate() {
            Ok(()) => {}
            Err(MeshError::Empty) => return Err(ModelError::EmptyMesh { obj_id }),
            Err(source) => return Err(ModelError::InvalidMesh { obj_id, source }),
        }
        let diameter_m = diameter(&mesh.vertices);
        if diameter_m <= 0.0 {
            return Err(ModelError::ZeroDiameter { obj_id });
        }
        let voxels = VoxelGrid::from_mesh(&mesh, params.voxel_pitch_m)?;
        let samples = sample_surface(&mesh, params.n_surface_samples, params.seed);
        Ok(Self { obj_id, mesh, diameter_m, symmetries, samples, voxels })
    }

    /// Builds a model from a BOP models folder: `models_info.json` (symmetries) and
    /// `obj_XXXXXX.ply` (millimetres, converted to metres).
    ///
    /// # Errors
    /// A missing file or entry (naming it), any read error, or the errors of [`Self::new`].
    pub fn from_bop(
        models_dir: &Path,
        obj_id: u32,
        params: &ModelParams,
    ) -> Result<Self, ModelError> {
        let info_path = models_dir.join("models_info.json");
        if !info_path.is_file() {
            return Err(ModelError::MissingFile { path: info_path });
        }
        let infos = read_models_info(&info_path)?;
        let info = infos
            .get(&obj_id)
            .ok_or_else(|| ModelError::MissingObject { path: info_path.clone(), obj_id })?;
        let mesh_path = models_dir.join(format!("obj_{obj_id:06}.ply"));
        if !mesh_path.is_file() {
            return Err(ModelError::MissingFile { path: mesh_path });
        }
        let mesh = load_bop_model(&mesh_path)?;
        let symmetries = SymmetrySet::from_bop(info, params.continuous_symmetry_step_rad)
            .map_err(|source| ModelError::Symmetry { obj_id, source })?;
        Self::new(obj_id, mesh, symmetries, params)
    }
}

/// Exact diameter of a point set: the largest pairwise distance (0 for fewer than two).
///
/// Branch and bound without a hull: with `c` the bounding-box centre and `d_i = |p_i − c|`,
/// any pair satisfies `|p_i − p_j| ≤ d_i + d_j`. Points are sorted by `d` descending, a lower
/// bound comes from farthest-point iterations, and each point is compared only with the
/// points after it while `d_i + d_j` can still beat the best distance (shared atomically
/// between rayon workers). Only provably smaller pairs are skipped, so the result equals
/// brute force.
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
    let c = nalgebra::center(&lo, &hi);
    let mut sorted: Vec<(Point3<f64>, f64)> = points.iter().map(|p| (*p, (p - c).norm())).collect();
    sorted.sort_unstable_by(|a, b| b.1.total_cmp(&a.1));
    // Lower bound: farthest-point iterations from the point farthest from the centre.
    let mut best = 0.0_f64;
    let mut from = sorted[0].0;
    for _ in 0..FARTHEST_POINT_ITERATIONS {
        let (far, d) = sorted
            .par_iter()
            .map(|(p, _)| (*p, (p - from).norm()))
            .reduce(|| (from, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        best = best.max(d);
        from = far;
    }
    // Non-negative f64s order like their bit patterns, so fetch_max on bits is a float max.
    let shared = AtomicU64::new(best.to_bits());
    let prefix = sorted.partition_point(|&(_, d)| 2.0 * d > best);
    (0..prefix).into_par_iter().for_each(|k| {
        let (pk, dk) = sorted[k];
        let mut bound = f64::from_bits(shared.load(Ordering::Relaxed));
        if 2.0 * dk <= bound {
            return;
        }
        let mut local = 0.0_f64;
        for (m, &(pm, dm)) in sorted[k + 1..].iter().enumerate() {
            if dk + dm <= bound {
                break;
            }
            let d = (pk - pm).norm();
            if d > local {
                local = d;
                if d > bound {
                    bound = d;
                }
            }
            if m % BOUND_REFRESH_INTERVAL == 0 {
                bound = bound.max(f64::from_bits(shared.load(Ordering::Relaxed)));
            }
        }
        shared.fetch_max(local.to_bits(), Ordering::Relaxed);
    });
    f64::from_bits(shared.load(Ordering::Relaxed))
}

/// Farthest-point iterations for the initial diameter lower bound.
const FARTHEST_POINT_ITERATIONS: usize = 3;

/// Inner-loop steps between reloads of the shared best distance in [`diameter`].
const BOUND_REFRESH_INTERVAL: usize = 256;

/// Samples `n` points uniformly on the surface: triangles chosen with probability
/// proportional to their area, uniform barycentric coordinates (`√r₁` warp); normals are the
/// face normals. Deterministic for a seed (ChaCha8); empty for a zero-area mesh.
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> SurfaceSamples {
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in 0..mesh.triangles.len() {
        total += 0.5 * mesh.face_normal_scaled(t).norm();
        cumulative.push(total);
    }
    let mut out = SurfaceSamples::default();
    if !(total > 0.0 && total.is_finite()) || n == 0 {
        return out;
    }
    out.points.reserve(n);
    out.normals.reserve(n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..n {
        let u = rng.random::<f64>() * total;
        let t = cumulative.partition_point(|&c| c <= u).min(cumulative.len() - 1);
        let [a, b, c] = mesh.corners(t);
        let s = rng.random::<f64>().sqrt();
        let r2 = rng.random::<f64>();
        let p = a.coords * (1.0 - s) + b.coords * (s * (1.0 - r2)) + c.coords * (s * r2);
        out.points.push(Point3::from(p));
        out.normals.push(mesh.face_normal_scaled(t).try_normalize(0.0).unwrap_or_else(Vector3::z));
    }
    out
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn brute_force_diameter(p: &[Point3<f64>]) -> f64 {
        let mut best = 0.0_f64;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                best = best.max((p[i] - p[j]).norm());
            }
        }
        best
    }

    /// Axis-aligned box mesh [lo, hi] with outward triangles.
    fn cuboid(lo: Point3<f64>, hi: Point3<f64>) -> TriMesh {
        let v: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                Point3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                )
            })
            .collect();
        let t = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh::new(v, t).unwrap()
    }

    /// Icosphere of `radius` after `levels` subdivisions, outward triangles.
    fn icosphere(radius: f64, levels: usize) -> TriMesh {
        let g = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<Vector3<f64>> = [
            (-1., g, 0.),
            (1., g, 0.),
            (-1., -g, 0.),
            (1., -g, 0.),
            (0., -1., g),
            (0., 1., g),
            (0., -1., -g),
            (0., 1., -g),
            (g, 0., -1.),
            (g, 0., 1.),
            (-g, 0., -1.),
            (-g, 0., 1.),
        ]
        .iter()
        .map(|&(x, y, z)| Vector3::new(x, y, z).normalize())
        .collect();
        let mut t: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut next = Vec::with_capacity(t.len() * 4);
            let mut m = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push((v[a as usize] + v[b as usize]).normalize());
                    (v.len() - 1) as u32
                })
            };
            for &[a, b, c] in &t {
                let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            t = next;
        }
        TriMesh::new(v.iter().map(|p| Point3::from(p * radius)).collect(), t).unwrap()
    }

    #[test]
    fn diameter_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &n in &[2usize, 3, 17, 300, 1500] {
            // Uniform cube, thin rod, and sphere surface (where pruning is weakest).
            let cube: Vec<Point3<f64>> =
                (0..n).map(|_| Point3::new(rng.random(), rng.random(), rng.random())).collect();
            let rod: Vec<Point3<f64>> = (0..n)
                .map(|_| Point3::new(rng.random::<f64>() * 10.0, rng.random(), 0.1))
                .collect();
            let sphere: Vec<Point3<f64>> = (0..n)
                .map(|_| {
                    let v = Vector3::new(
                        rng.random::<f64>() - 0.5,
                        rng.random::<f64>() - 0.5,
                        rng.random::<f64>() - 0.5,
                    );
                    Point3::from(v.normalize() * 0.04)
                })
                .collect();
            for cloud in [&cube, &rod, &sphere] {
                let (fast, slow) = (diameter(cloud), brute_force_diameter(cloud));
                assert_eq!(fast, slow, "n = {n}");
            }
        }
        assert_eq!(diameter(&[]), 0.0);
        assert_eq!(diameter(&[Point3::new(1.0, 2.0, 3.0)]), 0.0);
        let sphere = icosphere(0.05, 3);
        assert_eq!(diameter(&sphere.vertices), brute_force_diameter(&sphere.vertices));
    }

    #[test]
    fn samples_are_seeded_on_the_surface_and_area_weighted() {
        let cube = cuboid(Point3::origin(), Point3::new(0.01, 0.03, 0.02));
        let a = sample_surface(&cube, 4000, 3);
        assert_eq!(a, sample_surface(&cube, 4000, 3));
        assert_ne!(a.points, sample_surface(&cube, 4000, 4).points);
        assert_eq!(a.points.len(), 4000);
        let mut on_x_faces = 0;
        for (p, n) in a.points.iter().zip(&a.normals) {
            let on = |v: f64, hi: f64| v.abs() < 1e-12 || (v - hi).abs() < 1e-12;
            assert!(on(p.x, 0.01) || on(p.y, 0.03) || on(p.z, 0.02), "{p}");
            assert!((n.norm() - 1.0).abs() < 1e-12);
            // The normal points away from the box centre.
            assert!(n.dot(&(p - Point3::new(0.005, 0.015, 0.01))) > 0.0);
            if on(p.x, 0.01) && n.x.abs() > 0.5 {
                on_x_faces += 1;
            }
        }
        // x faces: 2·0.03·0.02 of total 2·(0.0003 + 0.0002 + 0.0006) = 0.0022 → 0.545.
        let frac = on_x_faces as f64 / 4000.0;
        assert!((frac - 0.0012 / 0.0022).abs() < 0.03, "{frac}");
        assert!(sample_surface(&TriMesh::default(), 10, 0).points.is_empty());
    }

    #[test]
    fn aligned_cube_voxels_are_exact() {
        let cube = cuboid(Point3::origin(), Point3::new(0.03, 0.03, 0.03));
        let g = VoxelGrid::from_mesh(&cube, 0.001).unwrap();
        assert_eq!(g.dims, [30, 30, 30]);
        assert_eq!(g.occupied_count(), 27_000);
        assert!(g.is_occupied_at(&Point3::new(0.015, 0.015, 0.015)));
        assert!(!g.is_occupied_at(&Point3::new(0.05, 0.015, 0.015)));
        assert_eq!(g.centres().len(), 27_000);
        assert!(g.centres().iter().all(|c| c.coords.iter().all(|&v| v > 0.0 && v < 0.03)));
    }

    #[test]
    fn sphere_and_rotated_box_volumes_match() {
        let sphere = icosphere(0.02, 4);
        let g = VoxelGrid::from_mesh(&sphere, 0.0008).unwrap();
        let (got, want) = (g.volume_m3(), sphere.signed_volume());
        assert!((got / want - 1.0).abs() < 0.02, "{got} vs {want}");
        assert!(g.is_occupied_at(&Point3::origin()));
        assert!(!g.is_occupied_at(&Point3::new(0.0195, 0.0195, 0.0)));
        // A rotated box: vertices and edges hit scanlines at arbitrary positions.
        let rot = nalgebra::Isometry3::rotation(Vector3::new(0.3, -0.7, 0.4));
        let b = cuboid(Point3::new(-0.02, -0.01, -0.015), Point3::new(0.02, 0.01, 0.015))
            .transformed(&rot);
        let g = VoxelGrid::from_mesh(&b, 0.0007).unwrap();
        let want = 0.04 * 0.02 * 0.03;
        assert!((g.volume_m3() / want - 1.0).abs() < 0.03, "{}", g.volume_m3());
        // Reversed orientation, even of some faces only, gives the same occupancy (parity).
        let mut inv = b.clone();
        inv.triangles.iter_mut().step_by(3).for_each(|t| t.swap(1, 2));
        assert_eq!(VoxelGrid::from_mesh(&inv, 0.0007).unwrap().occupied, g.occupied);
    }

    #[test]
    fn columns_through_shared_edges_count_once() {
        // The cube's diagonal edges on z faces project onto centres when the grid is odd.
        let cube = cuboid(Point3::new(-0.5, -0.5, -0.5), Point3::new(0.5, 0.5, 0.5));
        let g = VoxelGrid::from_mesh(&cube, 0.2).unwrap();
        assert_eq!(g.dims, [5, 5, 5]);
        assert_eq!(g.occupied_count(), 125);
    }

    #[test]
    fn errors_name_the_problem() {
        let p = ModelParams::default();
        let empty = ObjectModel::new(3, TriMesh::default(), SymmetrySet::identity(), &p);
        assert!(matches!(empty, Err(ModelError::EmptyMesh { obj_id: 3 })));
        let point = TriMesh::new(vec![Point3::origin(); 3], vec![[0, 1, 2]]).unwrap();
        let zero = ObjectModel::new(4, point, SymmetrySet::identity(), &p);
        assert!(matches!(zero, Err(ModelError::ZeroDiameter { obj_id: 4 })));
        let cube = cuboid(Point3::origin(), Point3::new(0.01, 0.01, 0.01));
        for pitch_m in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let bad = ModelParams { voxel_pitch_m: pitch_m, ..ModelParams::default() };
            let e = ObjectModel::new(1, cube.clone(), SymmetrySet::identity(), &bad);
            assert!(matches!(e, Err(ModelError::BadPitch { .. })), "{pitch_m}");
        }
        let fine = ModelParams { voxel_pitch_m: 1e-7, ..ModelParams::default() };
        let e = ObjectModel::new(1, cube.clone(), SymmetrySet::identity(), &fine);
        assert!(matches!(e, Err(ModelError::TooManyVoxels { .. })));
        let dir = tempfile::tempdir().unwrap();
        let e = ObjectModel::from_bop(dir.path(), 1, &p).unwrap_err();
        assert!(e.to_string().contains("models_info.json"), "{e}");
    }

    #[test]
    fn cube_model_has_all_parts() {
        let cube = cuboid(Point3::origin(), Point3::new(0.02, 0.02, 0.02));
        let m =
            ObjectModel::new(9, cube, SymmetrySet::identity(), &ModelParams::default()).unwrap();
        assert!((m.diameter_m - 0.02 * 3f64.sqrt()).abs() < 1e-15);
        assert_eq!(m.samples.points.len(), DEFAULT_SURFACE_SAMPLES);
        let want = 0.02f64.powi(3);
        assert!((m.voxels.volume_m3() / want - 1.0).abs() < 0.25, "{}", m.voxels.volume_m3());
    }
}
