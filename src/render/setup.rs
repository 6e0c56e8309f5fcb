//! Per-instance geometry setup: vertices to camera frame, quick rejection by bounding sphere,
//! near-plane / guard-band clipping in camera space, snapping to the sub-pixel grid and the
//! triangle setup (edge functions, inverse-depth plane) that the raster loop consumes.

use super::{BackFaces, RenderInstance};

/// Fractional bits of snapped screen coordinates (1/256 px).
pub(crate) const SUBPIXEL_BITS: u32 = 8;
const SUBPIXEL_SCALE: f64 = (1u32 << SUBPIXEL_BITS) as f64;
/// Rounding offset turning a floor shift into a ceiling.
const SUBPIXEL_CEIL: i64 = (1i64 << SUBPIXEL_BITS) - 1;
/// Projected coordinates are kept within ±GUARD_BAND_PX (triangles beyond are clipped in camera
/// space), so snapped coordinates stay below 2^28 and edge-function products below 2^59: no
/// i64 overflow.
const GUARD_BAND_PX: f64 = 1_048_576.0;
/// Offset making truncation a floor for every snapped coordinate (|X| < 2^29 after the guard
/// band), plus ½ for round-half-up; exact in f64.
const SNAP_OFFSET: f64 = 2_147_483_648.5;
const SNAP_OFFSET_INT: i64 = 2_147_483_648;

/// Rounds a scaled coordinate to the sub-pixel grid (round half up) without a libm call.
#[inline]
fn snap_coord(scaled: f64) -> i64 {
    (scaled + SNAP_OFFSET) as i64 - SNAP_OFFSET_INT
}

/// Vertex capacity of a clipped polygon: a triangle clipped by 5 planes.
const MAX_CLIP_VERTS: usize = 8;

/// Camera and window, in the form the setup needs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct View {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub near_m: f64,
    /// Window, full-image pixels, inclusive.
    pub x_lo: i32,
    pub x_hi: i32,
    pub y_lo: i32,
    pub y_hi: i32,
}

/// A triangle ready for rasterization. Edge function k is `E = a·X + b·Y + c` on snapped
/// coordinates; a pixel centre is inside when all three are ≥ 0 (the top-left rule is folded
/// into `c`).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct TriSetup {
    pub ea: [i64; 3],
    pub eb: [i64; 3],
    pub ec: [i64; 3],
    /// Pixel bounds clipped to the window, full-image, inclusive.
    pub x_min: i32,
    pub x_max: i32,
    pub y_min: i32,
    pub y_max: i32,
    /// Reference pixel of the depth plane (unclipped bounding-box corner: window-independent).
    pub x_ref: i32,
    pub y_ref: i32,
    /// Inverse depth: `iz = iz_ref + iz_dy·(y − y_ref) + iz_dx·(x − x_ref)`, 1/m.
    pub iz_dx: f32,
    pub iz_dy: f32,
    pub iz_ref: f32,
    /// Inverse depth range of the (clipped) triangle, to clamp extrapolation at snapped edges.
    pub iz_lo: f32,
    pub iz_hi: f32,
    /// Triangle index in the mesh.
    pub face: u32,
    /// Unit camera-frame face normal, facing the camera.
    pub normal: [f32; 3],
}

/// Per-instance scratch, reused across renders.
#[derive(Debug, Default)]
pub(crate) struct InstanceScratch {
    /// Camera-frame vertices, metres.
    pub cam: Vec<[f64; 3]>,
    /// Snapped screen positions of vertices (valid where `ok`).
    pub fixed: Vec<[i64; 2]>,
    /// Vertex in front of the near plane and inside the guard band.
    pub ok: Vec<bool>,
    /// Triangle setups of this instance that touch the window.
    pub setups: Vec<TriSetup>,
}

impl InstanceScratch {
    pub fn reserved_bytes(&self) -> usize {
        use std::mem::size_of;
        self.cam.capacity() * size_of::<[f64; 3]>()
            + self.fixed.capacity() * size_of::<[i64; 2]>()
            + self.ok.capacity()
            + self.setups.capacity() * size_of::<TriSetup>()
    }
}

/// Inverse-depth plane of a camera-frame triangle, screen-space coefficients:
/// `1/z(u, v) = pa·u + pb·v + pc` (exact: the ray-plane intersection of the pixel ray).
#[derive(Debug, Clone, Copy)]
struct Plane {
    pa: f64,
    pb: f64,
    pc: f64,
    /// Unit normal facing the camera.
    normal: [f32; 3],
}

fn plane(view: &View, a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> Option<Plane> {
    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    // n·X = d on the plane; the pixel ray X = z·((u−cx)/fx, (v−cy)/fy, 1) gives
    // 1/z = n·r / d.
    let d = n[0] * a[0] + n[1] * a[1] + n[2] * a[2];
    let inv_d = 1.0 / d;
    if !inv_d.is_finite() || d == 0.0 {
        return None;
    }
    let (inv_fx, inv_fy) = (1.0 / view.fx, 1.0 / view.fy);
    let pa = n[0] * inv_fx * inv_d;
    let pb = n[1] * inv_fy * inv_d;
    let pc = (n[2] - n[0] * view.cx * inv_fx - n[1] * view.cy * inv_fy) * inv_d;
    // Facing the camera: n·a < 0 (the camera centre is on the side the normal points to).
    let scale = -d.signum() / (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let normal = [(n[0] * scale) as f32, (n[1] * scale) as f32, (n[2] * scale) as f32];
    Some(Plane { pa, pb, pc, normal })
}

/// Emits the setup of one snapped triangle if it covers pixels of the window.
#[allow(clippy::too_many_arguments)]
#[inline]
fn emit<F: FnOnce() -> Option<(Plane, f64, f64)>>(
    out: &mut Vec<TriSetup>,
    view: &View,
    face: u32,
    p: [[i64; 2]; 3],
    cull: bool,
    plane_of: F,
) {
    let [a, mut b, mut c] = p;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area == 0 {
        return;
    }
    // With +Y down, a triangle counter-clockwise seen from outside (outward normal toward the
    // camera) has negative `area` on screen.
    let front = area < 0;
    if cull && !front {
        return;
    }
    let min_x = a[0].min(b[0]).min(c[0]);
    let max_x = a[0].max(b[0]).max(c[0]);
    let min_y = a[1].min(b[1]).min(c[1]);
    let max_y = a[1].max(b[1]).max(c[1]);
    // Pixel centres X = x·256 inside [min, max].
    let x_ref = ((min_x + SUBPIXEL_CEIL) >> SUBPIXEL_BITS) as i32;
    let y_ref = ((min_y + SUBPIXEL_CEIL) >> SUBPIXEL_BITS) as i32;
    let x_min = x_ref.max(view.x_lo);
    let y_min = y_ref.max(view.y_lo);
    let x_max = ((max_x >> SUBPIXEL_BITS) as i32).min(view.x_hi);
    let y_max = ((max_y >> SUBPIXEL_BITS) as i32).min(view.y_hi);
    if x_min > x_max || y_min > y_max {
        return;
    }
    let Some((pl, iz_lo, iz_hi)) = plane_of() else {
        return;
    };
    if area < 0 {
        std::mem::swap(&mut b, &mut c);
    }
    let mut s = TriSetup {
        x_min,
        x_max,
        y_min,
        y_max,
        x_ref,
        y_ref,
        iz_dx: pl.pa as f32,
        iz_dy: pl.pb as f32,
        iz_ref: (pl.pa * f64::from(x_ref) + pl.pb * f64::from(y_ref) + pl.pc) as f32,
        iz_lo: iz_lo as f32,
        iz_hi: iz_hi as f32,
        face,
        normal: pl.normal,
        ..TriSetup::default()
    };
    // Orientation is now such that the interior has E > 0 for edges a→b, b→c, c→a.
    for (k, (from, to)) in [(a, b), (b, c), (c, a)].into_iter().enumerate() {
        let dx = to[0] - from[0];
        let dy = to[1] - from[1];
        // E(P) = dx·(P.y − from.y) − dy·(P.x − from.x).
        let ea = -dy;
        let eb = dx;
        // Top-left rule: pixels exactly on a top or left edge are inside, on other edges not.
        let top_left = dy < 0 || (dy == 0 && dx > 0);
        let bias = if top_left { 0 } else { -1 };
        s.ea[k] = ea;
        s.eb[k] = eb;
        s.ec[k] = -(ea * from[0] + eb * from[1]) + bias;
    }
    out.push(s);
}

#[inline]
fn snap(view: &View, p: &[f64; 3]) -> [i64; 2] {
    // Same arithmetic as the vertex pass, so shared vertices snap identically.
    let inv_z = 1.0 / p[2];
    let u = (view.fx * p[0] * inv_z + view.cx).clamp(-GUARD_BAND_PX, GUARD_BAND_PX);
    let v = (view.fy * p[1] * inv_z + view.cy).clamp(-GUARD_BAND_PX, GUARD_BAND_PX);
    [snap_coord(u * SUBPIXEL_SCALE), snap_coord(v * SUBPIXEL_SCALE)]
}

/// Whether the bounding sphere may reach the window's view frustum (conservative).
fn sphere_may_be_visible(view: &View, c: &[f64; 3], r: f64) -> bool {
    if c[2] + r < view.near_m {
        return false;
    }
    // Half-spaces of the window frustum through the camera centre, e.g. left side
    // u ≥ x_lo − ½ ⇔ fx·x + (cx − x_lo + ½)·z ≥ 0.
    let xl = f64::from(view.x_lo) - 0.5;
    let xh = f64::from(view.x_hi) + 0.5;
    let yl = f64::from(view.y_lo) - 0.5;
    let yh = f64::from(view.y_hi) + 0.5;
    let planes = [
        [view.fx, 0.0, view.cx - xl],
        [-view.fx, 0.0, xh - view.cx],
        [0.0, view.fy, view.cy - yl],
        [0.0, -view.fy, yh - view.cy],
    ];
    planes.iter().all(|n| {
        let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        n[0] * c[0] + n[1] * c[1] + n[2] * c[2] >= -r * norm
    })
}

/// Clips a convex camera-frame polygon against `n·p + d ≥ 0` (Sutherland–Hodgman).
fn clip_polygon(
    src: &[[f64; 3]],
    dst: &mut [[f64; 3]; MAX_CLIP_VERTS + 1],
    n: [f64; 3],
    d: f64,
) -> usize {
    let dist = |p: &[f64; 3]| n[0] * p[0] + n[1] * p[1] + n[2] * p[2] + d;
    let mut count = 0;
    for i in 0..src.len() {
        let p = &src[i];
        let q = &src[(i + 1) % src.len()];
        let (dp, dq) = (dist(p), dist(q));
        if dp >= 0.0 && count < dst.len() {
            dst[count] = *p;
            count += 1;
        }
        if (dp >= 0.0) != (dq >= 0.0) && count < dst.len() {
            let t = dp / (dp - dq);
            dst[count] =
                [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2])];
            count += 1;
        }
    }
    count
}

/// Transforms, culls, clips and sets up every triangle of `inst` that touches the window.
pub(crate) fn prepare(
    s: &mut InstanceScratch,
    inst: &RenderInstance<'_>,
    view: &View,
    back_faces: BackFaces,
) {
    s.setups.clear();
    let mesh = inst.mesh;
    let pose = &inst.cam_t_obj;
    let sphere_c = pose * mesh.sphere.centre;
    if !sphere_may_be_visible(view, &[sphere_c.x, sphere_c.y, sphere_c.z], mesh.sphere.radius_m) {
        return;
    }
    let cull = match back_faces {
        BackFaces::Auto => mesh.watertight,
        BackFaces::Cull => true,
        BackFaces::Keep => false,
    };
    let r = pose.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = &pose.translation.vector;
    let nv = mesh.positions.len();
    s.cam.resize(nv, [0.0; 3]);
    s.fixed.resize(nv, [0; 2]);
    s.ok.resize(nv, false);
    for (i, p) in mesh.positions.iter().enumerate() {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let c = [
            r[(0, 0)] * x + r[(0, 1)] * y + r[(0, 2)] * z + t.x,
            r[(1, 0)] * x + r[(1, 1)] * y + r[(1, 2)] * z + t.y,
            r[(2, 0)] * x + r[(2, 1)] * y + r[(2, 2)] * z + t.z,
        ];
        s.cam[i] = c;
        let mut ok = false;
        if c[2] >= view.near_m {
            let inv_z = 1.0 / c[2];
            let u = view.fx * c[0] * inv_z + view.cx;
            let v = view.fy * c[1] * inv_z + view.cy;
            if u.abs() <= GUARD_BAND_PX && v.abs() <= GUARD_BAND_PX {
                s.fixed[i] = [snap_coord(u * SUBPIXEL_SCALE), snap_coord(v * SUBPIXEL_SCALE)];
                ok = true;
            }
        }
        s.ok[i] = ok;
    }
    let InstanceScratch { cam, fixed, ok, setups } = s;
    for (f, tri) in mesh.triangles.iter().enumerate() {
        let [i0, i1, i2] = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
        let (a, b, c) = (&cam[i0], &cam[i1], &cam[i2]);
        if ok[i0] && ok[i1] && ok[i2] {
            emit(setups, view, f as u32, [fixed[i0], fixed[i1], fixed[i2]], cull, || {
                let iz_lo = 1.0 / a[2].max(b[2]).max(c[2]);
                let iz_hi = 1.0 / a[2].min(b[2]).min(c[2]);
                plane(view, a, b, c).map(|p| (p, iz_lo, iz_hi))
            });
            continue;
        }
        if a[2] < view.near_m && b[2] < view.near_m && c[2] < view.near_m {
            continue;
        }
        clip_and_emit(setups, view, f as u32, [*a, *b, *c], cull);
    }
}

/// Slow path: a triangle crossing the near plane or the guard band.
fn clip_and_emit(out: &mut Vec<TriSetup>, view: &View, face: u32, tri: [[f64; 3]; 3], cull: bool) {
    let g = GUARD_BAND_PX;
    let planes: [([f64; 3], f64); 5] = [
        ([0.0, 0.0, 1.0], -view.near_m),
        ([view.fx, 0.0, view.cx + g], 0.0),
        ([-view.fx, 0.0, g - view.cx], 0.0),
        ([0.0, view.fy, view.cy + g], 0.0),
        ([0.0, -view.fy, g - view.cy], 0.0),
    ];
    let mut buf_a = [[0.0; 3]; MAX_CLIP_VERTS + 1];
    let mut buf_b = [[0.0; 3]; MAX_CLIP_VERTS + 1];
    buf_a[..3].copy_from_slice(&tri);
    let mut count = 3;
    for (n, d) in planes {
        count = clip_polygon(&buf_a[..count], &mut buf_b, n, d);
        if count < 3 {
            return;
        }
        std::mem::swap(&mut buf_a, &mut buf_b);
    }
    let poly = &buf_a[..count];
    let Some(pl) = plane(view, &tri[0], &tri[1], &tri[2]) else {
        return;
    };
    let z_max = poly.iter().map(|p| p[2]).fold(view.near_m, f64::max);
    let z_min = poly.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min).max(view.near_m);
    let snapped: [[i64; 2]; MAX_CLIP_VERTS + 1] = std::array::from_fn(|i| {
        if i < count {
            snap(view, &[poly[i][0], poly[i][1], poly[i][2].max(view.near_m)])
        } else {
            [0; 2]
        }
    });
    for k in 1..count - 1 {
        emit(out, view, face, [snapped[0], snapped[k], snapped[k + 1]], cull, || {
            Some((pl, 1.0 / z_max, 1.0 / z_min))
        });
    }
}
