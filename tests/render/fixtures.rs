//! Independent reference geometry for the render tests: a brute-force Möller–Trumbore ray
//! caster, agreement metrics, the real CAD meshes and poses.

use glint::geometry::{Intrinsics, TriMesh};
use glint::render::{CropWindow, RenderOutput, NO_INSTANCE};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::support::shared_models;

/// Depth agreement required with analytic / ray-cast depth, metres (0.1 mm).
pub const DEPTH_TOL_M: f64 = 1e-4;

/// The five real CAD meshes of ../shared/models/public, metres.
pub fn cad_meshes() -> Vec<TriMesh> {
    (1..=5)
        .map(|i| {
            glint::geometry::mesh_io::load_bop_model(
                &shared_models().join(format!("obj_{i:06}.ply")),
            )
            .unwrap()
        })
        .collect()
}

/// Ray-cast reference: z-depth (0 = miss) and instance index per window pixel.
pub struct RayCast {
    pub depth: Vec<f64>,
    pub id: Vec<u32>,
}

pub fn ray(k: &Intrinsics, u: f64, v: f64) -> Vector3<f64> {
    Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)
}

/// Möller–Trumbore, both faces; returns t (= z because ray.z = 1).
pub fn intersect(
    d: &Vector3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-18 {
        return None;
    }
    let inv = 1.0 / det;
    let s = -a.coords;
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = d.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&q) * inv;
    (t > 0.0).then_some(t)
}

/// Brute force over all triangles of all instances; each triangle tests the pixels of its
/// projected bounding box (plus one pixel), or the whole window if it reaches behind the
/// camera. Hits nearer than `near_m` are ignored.
pub fn raycast(
    k: &Intrinsics,
    win: CropWindow,
    scene: &[(&TriMesh, Isometry3<f64>)],
    near_m: f64,
) -> RayCast {
    let (w, h) = (win.width as usize, win.height as usize);
    let mut depth = vec![0.0; w * h];
    let mut id = vec![NO_INSTANCE; w * h];
    for (i, (mesh, pose)) in scene.iter().enumerate() {
        let cam = mesh.transformed(pose);
        for t in 0..cam.triangles.len() {
            let [a, b, c] = cam.corners(t);
            let (mut x0, mut x1, mut y0, mut y1) = (0i64, w as i64 - 1, 0i64, h as i64 - 1);
            if a.z > 0.0 && b.z > 0.0 && c.z > 0.0 {
                let uv: Vec<_> = [a, b, c].iter().map(|p| k.project(p).unwrap()).collect();
                let lo_u = uv.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
                let hi_u = uv.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
                let lo_v = uv.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
                let hi_v = uv.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
                x0 = x0.max(lo_u.floor() as i64 - 1 - win.x0 as i64);
                x1 = x1.min(hi_u.ceil() as i64 + 1 - win.x0 as i64);
                y0 = y0.max(lo_v.floor() as i64 - 1 - win.y0 as i64);
                y1 = y1.min(hi_v.ceil() as i64 + 1 - win.y0 as i64);
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let d = ray(k, (x + win.x0 as i64) as f64, (y + win.y0 as i64) as f64);
                    if let Some(z) = intersect(&d, &a, &b, &c) {
                        let p = y as usize * w + x as usize;
                        if z >= near_m && (depth[p] == 0.0 || z < depth[p]) {
                            depth[p] = z;
                            id[p] = i as u32;
                        }
                    }
                }
            }
        }
    }
    RayCast { depth, id }
}

pub struct Agreement {
    pub within_tol: f64,
    pub iou: f64,
    pub max_err_m: f64,
}

pub fn compare(out: &RenderOutput, reference: &RayCast) -> Agreement {
    let (mut both, mut union, mut good) = (0usize, 0usize, 0usize);
    let mut max_err = 0.0f64;
    for (p, &d) in out.depth_m().iter().enumerate() {
        let r = reference.depth[p];
        let (hit_r, hit_d) = (r > 0.0, d > 0.0);
        if hit_r || hit_d {
            union += 1;
        }
        if hit_r && hit_d {
            both += 1;
            let e = (f64::from(d) - r).abs();
            max_err = max_err.max(e);
            if e <= DEPTH_TOL_M {
                good += 1;
            }
        }
    }
    Agreement {
        within_tol: good as f64 / both.max(1) as f64,
        iou: both as f64 / union.max(1) as f64,
        max_err_m: max_err,
    }
}

pub fn pose(axis_angle: [f64; 3], t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
    )
}

pub fn random_pose(rng: &mut ChaCha8Rng, z_range: std::ops::Range<f64>) -> Isometry3<f64> {
    let z = rng.random_range(z_range);
    let axis =
        [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
    pose(axis, [rng.random_range(-0.08..0.08), rng.random_range(-0.05..0.05), z])
}

pub use glint::geometry::primitives::{cuboid, icosphere};
