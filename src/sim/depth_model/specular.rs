//! Wrong depth from specular reflection (steps R3–R4 of the `realistic` LC model, see the
//! parent module).
//!
//! * **Virtual images of mirror reflections** ([`mirror_hit`], [`virtual_depth_m`]): a polished
//!   metal surface carries almost no texture of its own; what both imagers see on it is the
//!   mirror image of the rest of the scene (the projector's dots on a neighbouring part, the
//!   tote floor or wall). Stereo triangulates that texture where it appears to be, on the
//!   *virtual image* behind the mirror: at the unfolded path length camera → mirror point P →
//!   reflected surface point Q along the view ray. Its depth is
//!   z_v = z_P + |PQ| · z_P / |CP| (the path beyond P projected onto the optical axis), too far
//!   by the reflected path. The reflected ray is marched in screen space over the frame's own
//!   rendered depth (only surfaces the camera sees can be hit: an approximation that misses
//!   the undersides of parts and anything outside the image, where the pixel keeps its
//!   depth).
//! * **Disparity bias on highlights** ([`biased_depth_m`]): a near-specular highlight is not
//!   painted on the surface; each imager sees the light source's virtual image, which on a
//!   convex metal surface lies *behind* the surface (a convex mirror's virtual focus), and the
//!   saturated blob's centroid is matched there. The disparity is therefore systematically
//!   too small by a few tenths of a pixel (positive `highlight_disparity_bias_px` = disparity
//!   reduced = depth too far): z' = fx·b / (fx·b / z − δ) ≈ z + z²·δ / (fx·b), growing with z².

use super::dot;
use crate::geometry::pinhole::Intrinsics;

/// What a reflected ray hit: the path length from the mirror point and the hit pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct MirrorHit {
    /// |PQ|, metres.
    pub path_m: f64,
    /// Pixel index of Q.
    pub pixel: usize,
}

/// The scene as the ray marcher sees it: the ideal depth of the frame.
pub(super) struct ScreenSpace<'a> {
    /// Ideal depth, metres, row-major; 0 = nothing.
    pub depth_m: &'a [f32],
    /// The camera.
    pub intrinsics: &'a Intrinsics,
}

/// How the reflected ray is marched (fields of `LcDepthParams`).
#[derive(Debug, Clone, Copy)]
pub(super) struct MarchParams {
    /// Path skipped before the first sample (avoids hitting the mirror's own pixel), metres.
    pub min_path_m: f64,
    /// Longest path considered, metres.
    pub max_path_m: f64,
    /// Step along the ray, in pixels at the current sample's depth.
    pub step_px: f64,
    /// A sample behind the visible surface by at most this much is a hit (more: it passes
    /// behind an occluder), metres.
    pub thickness_m: f64,
}

/// Bisection steps refining a hit between the last sample in front and the first behind.
const REFINE_STEPS: usize = 12;

impl ScreenSpace<'_> {
    /// Visible depth at the pixel of camera-frame point `p`, with the pixel index; `None`
    /// outside the image or in front of the camera plane.
    fn surface_at(&self, p: [f64; 3]) -> Option<(f64, usize)> {
        if p[2] <= 0.0 {
            return None;
        }
        let k = self.intrinsics;
        let (u, v) = ((k.fx * p[0] / p[2] + k.cx).round(), (k.fy * p[1] / p[2] + k.cy).round());
        if u < 0.0 || v < 0.0 || u >= f64::from(k.width) || v >= f64::from(k.height) {
            return None;
        }
        let i = v as usize * k.width as usize + u as usize;
        Some((f64::from(self.depth_m[i]), i))
    }
}

/// Marches the ray `p + t·r` (camera frame, `r` unit) over the screen-space scene; the first
/// sample at most `thickness_m` behind the visible surface is the hit, refined by bisection.
pub(super) fn mirror_hit(
    scene: &ScreenSpace<'_>,
    p: [f64; 3],
    r: [f64; 3],
    march: &MarchParams,
) -> Option<MirrorHit> {
    let at = |t: f64| [p[0] + t * r[0], p[1] + t * r[1], p[2] + t * r[2]];
    // Signed distance of the sample behind the visible surface (positive: behind).
    let behind = |t: f64| {
        let s = at(t);
        scene.surface_at(s).and_then(|(z, i)| (z > 0.0).then_some((s[2] - z, i)))
    };
    let fx = scene.intrinsics.fx;
    let (mut t_prev, mut t) = (0.0, march.min_path_m);
    while t <= march.max_path_m {
        let s = at(t);
        scene.surface_at(s)?;
        match behind(t) {
            Some((d, _)) if d >= 0.0 && d <= march.thickness_m => {
                let (mut lo, mut hi) = (t_prev, t);
                for _ in 0..REFINE_STEPS {
                    let mid = 0.5 * (lo + hi);
                    match behind(mid) {
                        Some((d, _)) if d >= 0.0 => hi = mid,
                        _ => lo = mid,
                    }
                }
                let (_, pixel) = behind(hi)?;
                return Some(MirrorHit { path_m: hi, pixel });
            }
            _ => {}
        }
        t_prev = t;
        t += march.step_px * s[2] / fx;
    }
    None
}

/// The mirror direction of the view ray `d` (unit, camera → surface) about the unit normal.
pub(super) fn reflect(d: [f64; 3], n: [f64; 3]) -> [f64; 3] {
    let k = 2.0 * dot(d, n);
    [d[0] - k * n[0], d[1] - k * n[1], d[2] - k * n[2]]
}

/// Depth of the virtual image of a reflected point: `path_m` beyond the mirror point `p`
/// (camera frame), projected onto the optical axis.
pub(super) fn virtual_depth_m(p: [f64; 3], path_m: f64) -> f64 {
    let range = dot(p, p).sqrt();
    p[2] + path_m * p[2] / range
}

/// Depth after a disparity bias of `bias_px` (positive: disparity too small, depth too far);
/// `fxb` = fx · baseline. `None` when the biased disparity is not positive.
pub(super) fn biased_depth_m(z_m: f64, fxb: f64, bias_px: f64) -> Option<f64> {
    let d = fxb / z_m - bias_px;
    (d > 0.0).then(|| fxb / d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflection_and_virtual_depth_are_the_unfolded_path() {
        // A 45° mirror sends a downward ray sideways.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let r = reflect([0.0, 0.0, 1.0], [0.0, s, -s]);
        assert!((r[0]).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12 && r[2].abs() < 1e-12);
        // On the optical axis the virtual image is simply path further away.
        assert!((virtual_depth_m([0.0, 0.0, 0.6], 0.1) - 0.7).abs() < 1e-12);
        // Off axis only the axial part of the unfolded path adds to z.
        let p = [0.3, 0.0, 0.4];
        assert!((virtual_depth_m(p, 0.5) - (0.4 + 0.5 * 0.8)).abs() < 1e-12);
    }

    #[test]
    fn highlight_bias_pushes_depth_back_by_z_squared() {
        let fxb = 920.0 * 0.055;
        let (z1, z2) = (0.5, 1.0);
        let e1 = biased_depth_m(z1, fxb, 0.3).unwrap() - z1;
        let e2 = biased_depth_m(z2, fxb, 0.3).unwrap() - z2;
        assert!(e1 > 0.0 && (e1 - z1 * z1 * 0.3 / fxb).abs() < 0.05 * e1, "{e1}");
        assert!((e2 / e1 - 4.0).abs() < 0.1, "ratio {}", e2 / e1);
        assert!(biased_depth_m(z1, fxb, 0.0) == Some(z1));
        assert!(biased_depth_m(z1, fxb, fxb / z1).is_none());
    }

    #[test]
    fn march_finds_a_floor_and_misses_when_leaving_the_image() {
        let k = Intrinsics::d415_color_1280x720().scaled(0.25);
        let depth = vec![0.8f32; (k.width * k.height) as usize];
        let scene = ScreenSpace { depth_m: &depth, intrinsics: &k };
        let march =
            MarchParams { min_path_m: 0.004, max_path_m: 0.3, step_px: 1.0, thickness_m: 0.015 };
        // Straight down from 0.7 m: the floor is 0.1 m away.
        let hit = mirror_hit(&scene, [0.0, 0.0, 0.7], [0.0, 0.0, 1.0], &march).unwrap();
        assert!((hit.path_m - 0.1).abs() < 0.002, "{}", hit.path_m);
        // Upwards, towards the camera: nothing to hit.
        assert!(mirror_hit(&scene, [0.0, 0.0, 0.7], [0.0, 0.0, -1.0], &march).is_none());
        // Sideways: the ray leaves the image before reaching the floor.
        assert!(mirror_hit(&scene, [0.0, 0.0, 0.7], [1.0, 0.0, 0.0], &march).is_none());
        // Beyond the longest path.
        let far = MarchParams { max_path_m: 0.05, ..march };
        assert!(mirror_hit(&scene, [0.0, 0.0, 0.7], [0.0, 0.0, 1.0], &far).is_none());
    }
}
