//! Object models: a part's mesh in metres with what the pipeline precomputes from it once —
//! the exact diameter (BOP: the largest distance between two vertices; it scales the ADD(-S)
//! threshold and MoPR's tolerances), the symmetry set (paper Eq. 10), seeded surface samples
//! (ICP, Chamfer depth term of DESIGN.md §5.1) and a solid voxel occupancy grid (collision
//! term L_C of DESIGN.md §5.1, voxel ≈ 1–2 mm).

mod exact_diameter;
mod voxelize;

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use exact_diameter::{diameter, diameter_exhaustive};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::{cuboid_between as cuboid, icosphere};

    use super::diameter_exhaustive as brute_force_diameter;

    /// A uniformly random direction scaled to the 4 cm sphere the diameter tests use.
    fn random_sphere_point(rng: &mut ChaCha8Rng) -> Point3<f64> {
        let v = Vector3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        );
        Point3::from(v.normalize() * 0.04)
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
            let sphere: Vec<Point3<f64>> = (0..n).map(|_| random_sphere_point(&mut rng)).collect();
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
    fn diameter_of_large_clouds_finds_the_planted_pair() {
        // 60 k points: the grid is coarsened to stay under DIAMETER_MAX_CELLS cells.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let dir = Vector3::new(0.3, -0.5, 0.8).normalize();
        let mut sphere: Vec<Point3<f64>> =
            (0..60_000).map(|_| random_sphere_point(&mut rng)).collect();
        let (a, b) = (Point3::from(dir * 0.041), Point3::from(-dir * 0.041));
        sphere.insert(12_345, a);
        sphere.push(b);
        assert_eq!(diameter(&sphere), (a - b).norm());
        let mut solid: Vec<Point3<f64>> = (0..60_000)
            .map(|_| {
                Point3::new(rng.random(), rng.random::<f64>() * 0.5, rng.random::<f64>() * 0.2)
            })
            .collect();
        solid.push(Point3::new(-0.01, -0.01, -0.01));
        solid.insert(7, Point3::new(1.01, 0.51, 0.21));
        assert_eq!(diameter(&solid), Vector3::new(1.02, 0.52, 0.22).norm());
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
