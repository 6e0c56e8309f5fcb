//! Independent reference geometry for the render tests: a minimal ascii-PLY reader, a
//! brute-force Möller–Trumbore ray caster, agreement metrics, mesh builders and poses.

use std::path::Path;

use glint::geometry::{Intrinsics, TriMesh};
use glint::render::{CropWindow, RenderOutput, NO_INSTANCE};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::support::shared_models;

/// Depth agreement required with analytic / ray-cast depth, metres (0.1 mm).
pub const DEPTH_TOL_M: f64 = 1e-4;

/// Minimal ascii PLY reader (BOP models: mm, `property list uchar int vertex_indices`, extra
/// per-face properties ignored). Returns metres.
pub fn read_ascii_ply_m(path: &Path) -> TriMesh {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let (mut nv, mut nf) = (0usize, 0usize);
    for line in lines.by_ref() {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["element", "vertex", n] => nv = n.parse().unwrap(),
            ["element", "face", n] => nf = n.parse().unwrap(),
            ["end_header"] => break,
            _ => {}
        }
    }
    let vertices = (0..nv)
        .map(|_| {
            let c: Vec<f64> = lines
                .next()
                .unwrap()
                .split_whitespace()
                .take(3)
                .map(|s| s.parse::<f64>().unwrap() * 1e-3)
                .collect();
            Point3::new(c[0], c[1], c[2])
        })
        .collect();
    let triangles = (0..nf)
        .map(|_| {
            let c: Vec<u32> =
                lines.next().unwrap().split_whitespace().map(|s| s.parse().unwrap()).collect();
            assert_eq!(c[0], 3, "{}: only triangles expected", path.display());
            [c[1], c[2], c[3]]
        })
        .collect();
    TriMesh::new(vertices, triangles).unwrap()
}

pub fn cad_meshes() -> Vec<TriMesh> {
    (1..=5).map(|i| read_ascii_ply_m(&shared_models().join(format!("obj_{i:06}.ply")))).collect()
}

/// Ray-cast reference: z-depth (0 = miss) and instance index per window pixel.
pub struct RayCast {
    pub depth: Vec<f64>,
    pub id: Vec<u16>,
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
                            id[p] = i as u16;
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

/// Axis-aligned box centred at the origin, outward triangles.
pub fn cuboid(sx: f64, sy: f64, sz: f64) -> TriMesh {
    let v = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -sx / 2.0 } else { sx / 2.0 },
                if i & 2 == 0 { -sy / 2.0 } else { sy / 2.0 },
                if i & 4 == 0 { -sz / 2.0 } else { sz / 2.0 },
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

/// Icosphere of `radius` with `levels` subdivisions (20·4^levels faces), outward, with exact
/// sphere normals as vertex normals.
pub fn icosphere(radius: f64, levels: usize) -> TriMesh {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Vector3<f64>> = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::from(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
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
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::with_capacity(f.len() * 4);
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    let mut m = TriMesh::new(v.iter().map(|p| Point3::from(p * radius)).collect(), f).unwrap();
    m.normals = Some(v);
    assert!(m.signed_volume() > 0.0);
    m
}
