//! Resting-scene checks on the actual meshes: containment in the tote and interpenetration
//! between instances (sampled surface points tested against the other instance's oriented
//! trimesh; the depth is the distance to its surface).

use nalgebra::{Isometry3, Point3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::Vector;
use rapier3d::parry::query::PointQuery;

use super::{PartModel, SettleReport, Tote};
use crate::geometry::mesh::TriMesh;

/// Seed of the fixed surface sampling of a part (samples are part data, not scene data).
const SURFACE_SAMPLE_SEED: u64 = 0x5EED_5A3F;

/// Up to `count` vertices (evenly strided: sharp corners are where overlaps start) plus
/// `count` area-weighted random points on the surface, model frame.
pub(crate) fn surface_samples(mesh: &TriMesh, count: usize) -> Vec<Vector> {
    let stride = mesh.vertices.len().div_ceil(count.max(1)).max(1);
    let mut out: Vec<Vector> = mesh
        .vertices
        .iter()
        .step_by(stride)
        .map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in 0..mesh.triangles.len() {
        total += 0.5 * mesh.face_normal_scaled(t).norm();
        cumulative.push(total);
    }
    if total <= 0.0 {
        return out;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SURFACE_SAMPLE_SEED);
    for _ in 0..count {
        let a = rng.random::<f64>() * total;
        let t = cumulative.partition_point(|&c| c < a).min(mesh.triangles.len() - 1);
        let [p0, p1, p2] = mesh.corners(t);
        let (mut r1, mut r2): (f64, f64) = (rng.random(), rng.random());
        if r1 + r2 > 1.0 {
            (r1, r2) = (1.0 - r1, 1.0 - r2);
        }
        let p = p0 + (p1 - p0) * r1 + (p2 - p0) * r2;
        out.push(Vector::new(p.x as f32, p.y as f32, p.z as f32));
    }
    out
}

/// Deepest point of instance `a`'s surface samples inside instance `b`, metres (0 if none).
pub fn pair_penetration_m(
    part_a: &PartModel,
    world_t_a: &Isometry3<f64>,
    part_b: &PartModel,
    world_t_b: &Isometry3<f64>,
) -> f64 {
    let b_t_a = world_t_b.inverse() * world_t_a;
    let mut deepest = 0.0_f64;
    for s in &part_a.surface_samples {
        let p = b_t_a * Point3::new(f64::from(s.x), f64::from(s.y), f64::from(s.z));
        let q = Vector::new(p.x as f32, p.y as f32, p.z as f32);
        let proj = part_b.inside_mesh.project_local_point(q, false);
        if proj.is_inside {
            deepest = deepest.max(f64::from((proj.point - q).length()));
        }
    }
    deepest
}

/// Deepest interpenetration between any two instances at the given poses (`parts[i]` is the
/// part of instance `i`), metres, tested both ways on pairs whose bounding spheres overlap.
pub fn max_mesh_penetration_m(parts: &[&PartModel], world_t_obj: &[Isometry3<f64>]) -> f64 {
    let mut deepest = 0.0_f64;
    for (i, (pa, a)) in parts.iter().zip(world_t_obj).enumerate() {
        for (pb, b) in parts.iter().zip(world_t_obj).skip(i + 1) {
            let reach = pa.bounding_radius_m + pb.bounding_radius_m;
            if (a.translation.vector - b.translation.vector).norm() > reach {
                continue;
            }
            deepest =
                deepest.max(pair_penetration_m(pa, a, pb, b)).max(pair_penetration_m(pb, b, pa, a));
        }
    }
    deepest
}

/// Deepest mesh vertex outside the tote's inner volume, metres (`parts[i]`: instance `i`'s).
pub fn max_tote_violation_m(
    parts: &[&PartModel],
    tote: &Tote,
    world_t_obj: &[Isometry3<f64>],
) -> f64 {
    parts
        .iter()
        .zip(world_t_obj)
        .flat_map(|(part, pose)| {
            part.mesh.vertices.iter().map(move |v| tote.violation_m(&(pose * v)))
        })
        .fold(0.0_f64, f64::max)
}

/// Containment and mesh interpenetration of a scene (steps/at_rest/attempts left at defaults).
pub(super) fn verify(
    parts: &[&PartModel],
    tote: &Tote,
    world_t_obj: &[Isometry3<f64>],
) -> SettleReport {
    SettleReport {
        steps: 0,
        at_rest: false,
        attempts: 0,
        max_mesh_penetration_m: max_mesh_penetration_m(parts, world_t_obj),
        max_tote_violation_m: max_tote_violation_m(parts, tote, world_t_obj),
        max_contact_penetration_m: 0.0,
    }
}
