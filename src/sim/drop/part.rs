//! One part type ready for the physics drop: its collision compound of convex hulls, the
//! oriented trimesh of the resting check and the check's surface samples.
//!
//! The compound starts from VHACD (parry's voxel decomposition with the exact hulls of each
//! voxel cluster's surface) and is then repaired in two deterministic passes, because the raw
//! decomposition breaks two assumptions the drop relies on (issue #14, long thin CAD parts;
//! the main cause of those failures was elsewhere, see [`super::physics`]):
//!
//! 1. **Merge** ([`DecompositionParams::merge_added_volume_fraction`]): VHACD splits convex
//!    regions it cannot tell from concave ones into slabs — a threaded or plain shank is cut
//!    *lengthwise* into slices down to 0.2–0.8 mm thick, a plain Ø3 pin into nine. A crossing
//!    part that sinks into such a slab by more than half its thickness is pushed out of the far
//!    side (the contact normal of a thin convex piece flips), so shafts tunnel into each other
//!    and lodge (the Ø3 pin: 2 of 10 drops rejected at 1.3–1.4 mm). Two touching hulls are
//!    merged whenever the convex hull of both adds at most this fraction of their volume:
//!    slices of one convex shank become one hull again, while hulls around a real concavity
//!    (a ring's hole, a bracket's inner corner, gaps between gear teeth) cost far more and
//!    stay apart.
//! 2. **Enclose** ([`DecompositionParams::enclosure_spacing_m`]): the exact hulls of the voxel
//!    clusters do not always enclose the mesh — parts of the tube fitting's surface lie 1.6 mm
//!    outside every hull, of the spoon's 1.2 mm, the eye bolt's 0.5 mm, the pin's 0.2 mm — so
//!    meshes can interpenetrate where the physics sees no contact. Every surface sample
//!    (vertices plus a grid on each triangle at this spacing) outside all hulls by more than
//!    [`DecompositionParams::enclosure_tolerance_m`] is added to the hull nearest to it, which
//!    is then recomputed: the compound encloses the sampled surface and hull contacts are
//!    conservative again.

use nalgebra::{Point3, Vector3};
use rapier3d::geometry::SharedShape;
use rapier3d::math::{Pose, Vector};
use rapier3d::parry::shape::{ConvexPolyhedron, TriMesh as ParryTriMesh, TriMeshFlags};
use rapier3d::parry::transformation::try_convex_hull;
use rapier3d::parry::transformation::vhacd::{VHACDParameters, VHACD};

use super::physics::PHYSICS_UNITS_PER_M;
use super::{check, DropError};
use crate::geometry::mesh::TriMesh;

/// VHACD settings and repair passes for the part's collision shape (coarse: the drop needs
/// plausibility, not tight fits; the resting check uses the real mesh).
#[derive(Debug, Clone, PartialEq)]
pub struct DecompositionParams {
    /// Voxel resolution of VHACD along the longest side (parry default 64). 96 resolves the
    /// eye bolt's ring and the gear's teeth: at 32 the ring's hulls leave gaps another bolt's
    /// shank slips into (3–4 mm mesh overlap) and the gear becomes one many-sided hull that
    /// wobbles like Euler's disk instead of coming to rest.
    pub resolution: u32,
    /// Maximum concavity, relative to the mesh size (parry default 0.01; 0.005 splits the
    /// gear's toothed rim and the eye bolt's ring into several hulls).
    pub concavity: f32,
    /// Upper bound on the number of convex hulls VHACD produces.
    pub max_convex_hulls: u32,
    /// Number of surface samples per part for the mesh interpenetration check.
    pub penetration_samples: usize,
    /// Merge pass: two touching hulls are merged when the convex hull of both exceeds the sum
    /// of their volumes by at most this fraction of that sum (0 disables the pass). 0.01
    /// rejoins the slices of pins and shanks (the Ø3 pin's 9 hulls become 1, the M10 bolt's
    /// 10 become 2: shank and head, the cap screw's 15 become 9) and leaves the gear, nut,
    /// washer and spoon as VHACD made them.
    pub merge_added_volume_fraction: f64,
    /// Enclosure pass: largest spacing of the surface samples that must lie inside the
    /// compound, metres (every vertex, plus a grid this fine on every triangle).
    pub enclosure_spacing_m: f64,
    /// Enclosure pass: samples outside every hull by at most this much are accepted, metres
    /// (well below the 1 mm contact skin and penetration limit of [`super::DropParams`]).
    pub enclosure_tolerance_m: f64,
}

impl Default for DecompositionParams {
    fn default() -> Self {
        Self {
            resolution: 96,
            concavity: 0.005,
            max_convex_hulls: 64,
            penetration_samples: 1500,
            merge_added_volume_fraction: 0.01,
            enclosure_spacing_m: 0.001,
            enclosure_tolerance_m: 0.000_05,
        }
    }
}

/// Most enclosure samples per triangle edge (a CAD sliver 1 m long still stays bounded).
const MAX_SAMPLES_PER_EDGE: usize = 64;

/// How the collision compound was built (diagnostics for tests and `glint synth` logs).
#[derive(Debug, Clone, PartialEq)]
pub struct CompoundReport {
    /// Hulls VHACD produced.
    pub vhacd_hulls: usize,
    /// Hulls after the merge pass (= the compound's).
    pub merged_hulls: usize,
    /// Enclosure samples tested.
    pub enclosure_samples: usize,
    /// Samples that were outside every hull (beyond the tolerance) before the enclosure pass.
    pub uncovered_samples: usize,
    /// Largest distance of a sample outside every hull before the enclosure pass, metres.
    pub max_uncovered_m: f64,
    /// Largest distance of a sample outside every hull after it, metres (≤ the tolerance).
    pub max_uncovered_after_m: f64,
}

/// One part type, ready to drop: its mesh, collision compound and inside-test mesh. Build once
/// per part and reuse for every instance and every scene.
#[derive(Clone)]
pub struct PartModel {
    pub(super) mesh: TriMesh,
    pub(super) shape: SharedShape,
    pub(super) inside_mesh: ParryTriMesh,
    pub(super) surface_samples: Vec<Vector>,
    pub(super) bounding_radius_m: f64,
    /// Corners of the mesh's bounding box (model frame): the points whose motion tells rest.
    pub(super) box_corners: [Point3<f64>; 8],
    compound: CompoundReport,
}

impl std::fmt::Debug for PartModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PartModel")
            .field("triangles", &self.mesh.triangles.len())
            .field("compound", &self.compound)
            .field("bounding_radius_m", &self.bounding_radius_m)
            .finish()
    }
}

impl PartModel {
    /// Decomposes a watertight part mesh (metres, model frame) into an enclosing compound of
    /// convex hulls and prepares the interpenetration check. Deterministic.
    ///
    /// # Errors
    /// An invalid or open mesh, bad parameters, or a decomposition with no hull.
    pub fn new(mesh: &TriMesh, params: &DecompositionParams) -> Result<Self, DropError> {
        mesh.validate()?;
        let topo = mesh.topology();
        if !topo.is_watertight() {
            return Err(DropError::NotWatertight {
                boundary_edges: topo.boundary_edges,
                non_manifold_edges: topo.non_manifold_edges,
                misoriented_edges: topo.misoriented_edges,
            });
        }
        validate(params)?;
        let vertices: Vec<Vector> = mesh.vertices.iter().map(to_vector).collect();
        let (shape, compound) = collision_compound(mesh, &vertices, params)?;
        let inside_mesh = ParryTriMesh::with_flags(
            vertices,
            mesh.triangles.clone(),
            TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES,
        )
        .map_err(|e| DropError::CollisionMesh(format!("{e:?}")))?;
        let surface_samples = check::surface_samples(mesh, params.penetration_samples);
        let bounding_radius_m =
            mesh.vertices.iter().map(|p| p.coords.norm()).fold(0.0_f64, f64::max);
        let (lo, hi) = mesh.bounding_box().unwrap_or_default();
        let box_corners = std::array::from_fn(|k| {
            let pick = |bit: usize, l: f64, h: f64| if k & bit == 0 { l } else { h };
            Point3::new(pick(1, lo.x, hi.x), pick(2, lo.y, hi.y), pick(4, lo.z, hi.z))
        });
        Ok(Self {
            mesh: mesh.clone(),
            shape,
            inside_mesh,
            surface_samples,
            bounding_radius_m,
            box_corners,
            compound,
        })
    }

    /// Number of convex hulls in the collision compound.
    pub fn hull_count(&self) -> usize {
        self.compound.merged_hulls
    }

    /// How the collision compound was built.
    pub fn compound_report(&self) -> &CompoundReport {
        &self.compound
    }

    /// The collision compound (model frame, physics units of
    /// `PHYSICS_UNITS_PER_M` = 100 per metre), for diagnostics.
    pub fn collision_shape(&self) -> &SharedShape {
        &self.shape
    }

    /// Largest distance of a vertex from the model origin, metres.
    pub fn bounding_radius_m(&self) -> f64 {
        self.bounding_radius_m
    }

    /// The part mesh (model frame, metres).
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }
}

fn validate(params: &DecompositionParams) -> Result<(), DropError> {
    if params.resolution < 8 || params.resolution > 256 {
        return Err(DropError::Param {
            field: "resolution",
            value: f64::from(params.resolution),
            reason: "expected 8..=256",
        });
    }
    let fraction = params.merge_added_volume_fraction;
    if !(fraction.is_finite() && (0.0..=1.0).contains(&fraction)) {
        return Err(DropError::Param {
            field: "merge_added_volume_fraction",
            value: fraction,
            reason: "expected 0..=1",
        });
    }
    for (field, value) in [
        ("enclosure_spacing_m", params.enclosure_spacing_m),
        ("enclosure_tolerance_m", params.enclosure_tolerance_m),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(DropError::Param { field, value, reason: "expected a positive value" });
        }
    }
    Ok(())
}

fn to_vector(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

fn to_point(v: Vector) -> Point3<f64> {
    Point3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

/// One convex hull of the compound under construction: its vertices, triangles (outward),
/// face planes (unit normal, offset), volume and bounding box.
#[derive(Debug, Clone)]
struct Hull {
    points: Vec<Vector>,
    triangles: Vec<[u32; 3]>,
    planes: Vec<(Vector3<f64>, f64)>,
    volume_m3: f64,
    lo: Vector,
    hi: Vector,
}

impl Hull {
    /// The convex hull of `points` (`None` when degenerate: fewer than 4 affinely independent
    /// points, which cannot collide as a solid).
    fn of(points: Vec<Vector>) -> Option<Self> {
        let (vertices, triangles) = try_convex_hull(&points).ok()?;
        if triangles.len() < 4 {
            return None;
        }
        let origin = to_point(vertices[0]);
        let volume_m3 = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| to_point(vertices[i as usize]) - origin);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum::<f64>();
        let planes = triangles
            .iter()
            .filter_map(|t| {
                let [a, b, c] = t.map(|i| to_point(vertices[i as usize]));
                let n = (b - a).cross(&(c - a)).try_normalize(f64::EPSILON)?;
                Some((n, n.dot(&a.coords)))
            })
            .collect();
        let lo = vertices.iter().fold(Vector::splat(f32::MAX), |m, v| m.min(*v));
        let hi = vertices.iter().fold(Vector::splat(f32::MIN), |m, v| m.max(*v));
        Some(Self { points: vertices, triangles, planes, volume_m3, lo, hi })
    }

    /// Whether the bounding boxes of two hulls are within `gap` of each other.
    fn near(&self, other: &Self, gap: f32) -> bool {
        (0..3).all(|k| self.lo[k] - gap <= other.hi[k] && other.lo[k] - gap <= self.hi[k])
    }

    /// The merge of two hulls (the hull of both point sets).
    fn merged(&self, other: &Self) -> Option<Self> {
        Self::of(self.points.iter().chain(&other.points).copied().collect())
    }

    /// How far `p` lies outside the hull's worst face plane, metres (≤ 0 inside): a lower
    /// bound of its distance, exact where the nearest feature is a face. (parry's GJK point
    /// projection is unreliable at millimetre scale in f32: it put a hull's own vertex 5.6 mm
    /// outside it.)
    fn plane_excess_m(&self, p: &Point3<f64>) -> f64 {
        self.planes.iter().map(|(n, d)| n.dot(&p.coords) - d).fold(f64::MIN, f64::max)
    }

    /// Whether `p` lies inside the hull or beyond no face plane by more than `tolerance_m`.
    fn contains(&self, p: &Point3<f64>, tolerance_m: f64) -> bool {
        let t = tolerance_m as f32;
        let q = to_vector(p);
        (0..3).all(|k| self.lo[k] - t <= q[k] && q[k] <= self.hi[k] + t)
            && self.planes.iter().all(|(n, d)| n.dot(&p.coords) - d <= tolerance_m)
    }

    /// The hull as a collider shape, in physics units ([`super::physics`]).
    fn shape(&self) -> Option<SharedShape> {
        let scale = PHYSICS_UNITS_PER_M as f32;
        let points = self.points.iter().map(|p| *p * scale).collect();
        ConvexPolyhedron::from_convex_mesh(points, &self.triangles).map(SharedShape::new)
    }
}

/// VHACD, then the merge and enclosure passes (module docs), as one compound.
fn collision_compound(
    mesh: &TriMesh,
    vertices: &[Vector],
    params: &DecompositionParams,
) -> Result<(SharedShape, CompoundReport), DropError> {
    let vhacd = VHACDParameters {
        resolution: params.resolution,
        concavity: params.concavity,
        max_convex_hulls: params.max_convex_hulls.max(1),
        ..VHACDParameters::default()
    };
    let decomposition = VHACD::decompose(&vhacd, vertices, &mesh.triangles, true);
    let mut hulls: Vec<Hull> = decomposition
        .compute_exact_convex_hulls(vertices, &mesh.triangles)
        .into_iter()
        .filter_map(|(points, _)| Hull::of(points))
        .collect();
    let vhacd_hulls = hulls.len();
    if hulls.is_empty() {
        return Err(DropError::EmptyDecomposition);
    }
    let (lo, hi) = mesh.bounding_box().unwrap_or_default();
    let voxel_m = (hi - lo).max() / f64::from(params.resolution);
    merge_hulls(&mut hulls, params.merge_added_volume_fraction, voxel_m as f32);
    let merged_hulls = hulls.len();
    let samples = enclosure_samples(mesh, params.enclosure_spacing_m);
    let uncovered = enclose(&mut hulls, &samples, params.enclosure_tolerance_m);
    let max_uncovered_m = uncovered.iter().map(|(_, d)| *d).fold(0.0_f64, f64::max);
    let parts: Vec<(Pose, SharedShape)> =
        hulls.iter().filter_map(Hull::shape).map(|s| (Pose::IDENTITY, s)).collect();
    if parts.len() != hulls.len() {
        return Err(DropError::CollisionMesh("a repaired hull is degenerate".to_string()));
    }
    let shape = SharedShape::compound(parts);
    // Hulls only grow, so only the samples that were outside can still be.
    let max_uncovered_after_m =
        uncovered.iter().map(|(p, _)| outside_m(&hulls, p)).fold(0.0_f64, f64::max);
    let report = CompoundReport {
        vhacd_hulls,
        merged_hulls,
        enclosure_samples: samples.len(),
        uncovered_samples: uncovered.len(),
        max_uncovered_m,
        max_uncovered_after_m,
    };
    Ok((shape, report))
}

/// Greedy merge: while some pair of near hulls merges at an added volume ≤ `max_added` × the
/// pair's volume,
/// merge the cheapest (ties: lowest indices). Deterministic.
fn merge_hulls(hulls: &mut Vec<Hull>, max_added: f64, gap: f32) {
    if max_added <= 0.0 {
        return;
    }
    // cost[i][j] for i < j: the merged hull and its added volume, if near and cheap enough.
    let candidate = |a: &Hull, b: &Hull| -> Option<(f64, Hull)> {
        if !a.near(b, gap) {
            return None;
        }
        let m = a.merged(b)?;
        let added = m.volume_m3 - a.volume_m3 - b.volume_m3;
        let relative = added / (a.volume_m3 + b.volume_m3);
        (relative <= max_added).then_some((relative, m))
    };
    let mut pairs: Vec<Vec<Option<(f64, Hull)>>> = (0..hulls.len())
        .map(|i| {
            (0..hulls.len())
                .map(|j| if j > i { candidate(&hulls[i], &hulls[j]) } else { None })
                .collect()
        })
        .collect();
    loop {
        let best = pairs
            .iter()
            .enumerate()
            .flat_map(|(i, row)| {
                row.iter().enumerate().filter_map(move |(j, c)| c.as_ref().map(|c| (c.0, i, j)))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let Some((_, i, j)) = best else { break };
        let Some((_, merged)) = pairs[i][j].take() else { break };
        hulls[i] = merged;
        hulls.remove(j);
        pairs.remove(j);
        for row in &mut pairs {
            row.remove(j);
        }
        for k in 0..hulls.len() {
            let (a, b) = (k.min(i), k.max(i));
            pairs[a][b] = if k == i { None } else { candidate(&hulls[a], &hulls[b]) };
        }
    }
}

/// Every vertex plus a barycentric grid on each triangle with spacing ≤ `spacing_m`.
fn enclosure_samples(mesh: &TriMesh, spacing_m: f64) -> Vec<Point3<f64>> {
    let mut out = mesh.vertices.clone();
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        let longest =
            [(b - a).norm(), (c - b).norm(), (a - c).norm()].into_iter().fold(0.0, f64::max);
        let n = ((longest / spacing_m).ceil() as usize).clamp(1, MAX_SAMPLES_PER_EDGE);
        // Interior and edge points of the grid (the corners are already in).
        for i in 0..=n {
            for j in 0..=(n - i) {
                if (i == 0 && j == 0) || i == n || j == n {
                    continue;
                }
                let (s, u) = (i as f64 / n as f64, j as f64 / n as f64);
                out.push(a + (b - a) * s + (c - a) * u);
            }
        }
        if n == 1 {
            out.push(Point3::from((a.coords + b.coords + c.coords) / 3.0));
        }
    }
    out
}

/// How far `p` lies outside the nearest hull (plane excess, 0 inside), and that hull's index.
fn nearest_hull(hulls: &[Hull], p: &Point3<f64>) -> Option<(usize, f64)> {
    hulls
        .iter()
        .map(|h| h.plane_excess_m(p).max(0.0))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
}

/// How far `p` lies outside every hull, metres (0 inside one).
fn outside_m(hulls: &[Hull], p: &Point3<f64>) -> f64 {
    nearest_hull(hulls, p).map_or(0.0, |(_, d)| d)
}

/// Adds every sample outside all hulls by more than `tolerance_m` to the hull nearest to it
/// (by plane excess), then recomputes the grown hulls. Returns the samples that were outside,
/// with their distance before the repair.
fn enclose(
    hulls: &mut [Hull],
    samples: &[Point3<f64>],
    tolerance_m: f64,
) -> Vec<(Point3<f64>, f64)> {
    let mut extra: Vec<Vec<Vector>> = vec![Vec::new(); hulls.len()];
    let mut outside = Vec::new();
    // Consecutive samples come from the same triangle: try the last hull that held one first.
    let mut last = 0usize;
    for p in samples {
        if hulls.get(last).is_some_and(|h| h.contains(p, tolerance_m)) {
            continue;
        }
        if let Some(k) = hulls.iter().position(|h| h.contains(p, tolerance_m)) {
            last = k;
            continue;
        }
        let Some((k, d)) = nearest_hull(hulls, p) else { continue };
        outside.push((*p, d));
        extra[k].push(to_vector(p));
    }
    for (h, add) in hulls.iter_mut().zip(extra) {
        if add.is_empty() {
            continue;
        }
        let points: Vec<Vector> = h.points.iter().copied().chain(add).collect();
        if let Some(grown) = Hull::of(points) {
            *h = grown;
        }
    }
    outside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_planes_face_outward() {
        let pts: Vec<Vector> = [(0., 0., 0.), (1., 0., 0.), (0., 1., 0.), (0., 0., 1.)]
            .iter()
            .map(|&(x, y, z)| Vector::new(x, y, z))
            .collect();
        let h = Hull::of(pts).unwrap();
        eprintln!("{:?}", h.planes);
        assert!((h.volume_m3 - 1.0 / 6.0).abs() < 1e-9, "{}", h.volume_m3);
        assert!(h.contains(&Point3::new(0.1, 0.1, 0.1), 0.0));
        assert!(!h.contains(&Point3::new(0.6, 0.6, 0.1), 0.0));
        assert!(!h.contains(&Point3::new(-0.1, 0.1, 0.1), 0.0));
    }
}
