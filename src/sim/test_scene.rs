//! Analytic per-pixel buffers for the unit tests of the per-pixel stages: a camera looking
//! straight down at a floor plane with planar and cylindrical "part" patches (ray-cast exactly,
//! no renderer).

use super::depth_model::SurfaceClass;
use super::NO_INSTANCE;
use crate::geometry::pinhole::Intrinsics;

/// One analytic primitive.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Patch {
    /// Rectangle centred at `c`, unit axes `a`, `b` with half sizes `ha`, `hb` (camera frame).
    Rect { c: [f64; 3], a: [f64; 3], b: [f64; 3], ha: f64, hb: f64 },
    /// Cylinder with axis along camera x, centre `c`, radius `r`, half length `hl`.
    CylinderX { c: [f64; 3], r: f64, hl: f64 },
}

/// Buffers of a synthetic view.
pub(crate) struct Scene {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    pub depth_m: Vec<f32>,
    pub normals_cam: Vec<[f32; 3]>,
    pub instance_ids: Vec<u32>,
    pub surface: Vec<SurfaceClass>,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// A rectangle tilted by `tilt_rad` about camera x (then about y by `tilt_y_rad`).
pub(crate) fn tilted_rect(c: [f64; 3], tilt_rad: f64, tilt_y_rad: f64, ha: f64, hb: f64) -> Patch {
    let (s, co) = tilt_rad.sin_cos();
    let b = [0.0, co, s];
    let (sy, cy) = tilt_y_rad.sin_cos();
    let a = [cy, 0.0, sy];
    // Re-orthogonalize b against a.
    let d = dot(a, b);
    let b = [b[0] - d * a[0], b[1] - d * a[1], b[2] - d * a[2]];
    let n = dot(b, b).sqrt();
    Patch::Rect { c, a, b: [b[0] / n, b[1] / n, b[2] / n], ha, hb }
}

/// Ray-casts the floor (depth `floor_z_m`, facing the camera) and the patches (instance i =
/// patch i, metal).
pub(crate) fn render(intrinsics: &Intrinsics, floor_z_m: f64, patches: &[Patch]) -> Scene {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    let mut scene = Scene {
        width: intrinsics.width,
        height: intrinsics.height,
        intrinsics: *intrinsics,
        depth_m: vec![0.0; w * h],
        normals_cam: vec![[0.0, 0.0, -1.0]; w * h],
        instance_ids: vec![NO_INSTANCE; w * h],
        surface: vec![SurfaceClass::Diffuse; w * h],
    };
    for v in 0..h {
        for u in 0..w {
            let d = [
                (u as f64 - intrinsics.cx) / intrinsics.fx,
                (v as f64 - intrinsics.cy) / intrinsics.fy,
                1.0,
            ];
            let mut best = (floor_z_m, [0.0, 0.0, -1.0], NO_INSTANCE);
            for (id, patch) in patches.iter().enumerate() {
                if let Some((t, n)) = intersect(patch, d) {
                    if t < best.0 {
                        best = (t, n, id as u32);
                    }
                }
            }
            let i = v * w + u;
            scene.depth_m[i] = best.0 as f32;
            scene.normals_cam[i] = best.1.map(|x| x as f32);
            scene.instance_ids[i] = best.2;
            if best.2 != NO_INSTANCE {
                scene.surface[i] = SurfaceClass::Metal;
            }
        }
    }
    scene
}

/// Depth along z (d has z = 1) and the camera-facing unit normal.
fn intersect(patch: &Patch, d: [f64; 3]) -> Option<(f64, [f64; 3])> {
    match *patch {
        Patch::Rect { c, a, b, ha, hb } => {
            let mut n = cross(a, b);
            let nd = dot(n, d);
            if nd.abs() < 1e-12 {
                return None;
            }
            let t = dot(n, c) / nd;
            let p = [t * d[0] - c[0], t * d[1] - c[1], t * d[2] - c[2]];
            if t <= 0.0 || dot(p, a).abs() > ha || dot(p, b).abs() > hb {
                return None;
            }
            if nd > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            Some((t, n))
        }
        Patch::CylinderX { c, r, hl } => {
            // (t dy − cy)² + (t dz − cz)² = r².
            let qa = d[1] * d[1] + d[2] * d[2];
            let qb = -2.0 * (d[1] * c[1] + d[2] * c[2]);
            let qc = c[1] * c[1] + c[2] * c[2] - r * r;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                return None;
            }
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            if t <= 0.0 || (t * d[0] - c[0]).abs() > hl {
                return None;
            }
            let n = [0.0, (t * d[1] - c[1]) / r, (t * d[2] - c[2]) / r];
            Some((t, n))
        }
    }
}

/// The standard test view: 640×360 (D415 colour intrinsics halved), floor at 0.7 m, three
/// plates (facing, tilted 25° and 50°) and a lying cylinder.
pub(crate) fn standard() -> Scene {
    standard_at(0.5)
}

/// [`standard`] with the D415 colour intrinsics scaled by `scale` (1 = 1280×720).
pub(crate) fn standard_at(scale: f64) -> Scene {
    let k = Intrinsics::d415_color_1280x720().scaled(scale);
    let patches = [
        tilted_rect([-0.08, -0.05, 0.66], 0.0, 0.0, 0.03, 0.02),
        tilted_rect([0.08, -0.05, 0.66], 25f64.to_radians(), 0.0, 0.03, 0.02),
        tilted_rect([-0.08, 0.06, 0.66], 0.0, 50f64.to_radians(), 0.02, 0.03),
        Patch::CylinderX { c: [0.08, 0.06, 0.675], r: 0.015, hl: 0.04 },
    ];
    render(&k, 0.7, &patches)
}
