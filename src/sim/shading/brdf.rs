//! Per-pixel radiance: GGX / Smith / Schlick for metal, Lambert for the tote (module doc of
//! [`super`]).

use std::f64::consts::PI;

use super::{MetalMaterial, PointLight, ShadingParams};

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalize(v: V3) -> V3 {
    let n = dot(v, v).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, -1.0]
    }
}

/// Smallest GGX α (avoids a singular delta lobe for roughness 0).
const MIN_ALPHA: f64 = 1e-3;

/// GGX normal distribution D(n·h; α).
fn ggx_d(n_dot_h: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    a2 / (PI * d * d)
}

/// Smith–GGX masking of one direction.
fn smith_g1(n_dot_x: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    2.0 * n_dot_x / (n_dot_x + (a2 + (1.0 - a2) * n_dot_x * n_dot_x).sqrt())
}

/// Schlick's Fresnel approximation.
fn schlick(f0: f64, cos: f64) -> f64 {
    f0 + (1.0 - f0) * (1.0 - cos.clamp(0.0, 1.0)).powi(5)
}

/// Hemisphere environment radiance in direction `d`: sky above, ground below, smooth blend.
fn environment(d: V3, params: &ShadingParams) -> V3 {
    let t = 0.5 * (1.0 + dot(normalize(params.up_cam), d)).clamp(0.0, 2.0);
    let (s, g) = (params.env_sky_rgb, params.env_ground_rgb);
    [g[0] + t * (s[0] - g[0]), g[1] + t * (s[1] - g[1]), g[2] + t * (s[2] - g[2])]
}

/// Linear radiance (before exposure) leaving camera-frame point `p_cam` with normal `normal`
/// towards the camera, for a metal `material` or the diffuse tote (`None`).
pub fn shade_pixel(
    p_cam: V3,
    normal: V3,
    material: Option<&MetalMaterial>,
    lights: &[PointLight],
    params: &ShadingParams,
) -> [f64; 3] {
    let v = normalize([-p_cam[0], -p_cam[1], -p_cam[2]]);
    let mut n = normalize(normal);
    if dot(n, v) < 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    let n_dot_v = dot(n, v).max(1e-4);
    let mut out = [0.0; 3];
    let (albedo, metal) = match material {
        None => (params.tote_albedo_rgb, None),
        Some(m) => ([params.metal_diffuse_albedo; 3], Some(m)),
    };
    for light in lights {
        let to_l = [
            light.position_cam_m[0] - p_cam[0],
            light.position_cam_m[1] - p_cam[1],
            light.position_cam_m[2] - p_cam[2],
        ];
        let d2 = dot(to_l, to_l).max(1e-8);
        let l = normalize(to_l);
        let n_dot_l = dot(n, l);
        if n_dot_l <= 0.0 {
            continue;
        }
        let irradiance = light.intensity_rgb.map(|i| i / d2 * n_dot_l);
        for c in 0..3 {
            out[c] += albedo[c] / PI * irradiance[c];
        }
        if let Some(m) = metal {
            let alpha = (f64::from(m.roughness).powi(2)).max(MIN_ALPHA);
            let alpha_l = (alpha + light.radius_m / (2.0 * d2.sqrt())).min(1.0);
            let norm = (alpha / alpha_l).powi(2);
            let h = normalize([l[0] + v[0], l[1] + v[1], l[2] + v[2]]);
            let d = ggx_d(dot(n, h).max(0.0), alpha_l);
            let g = smith_g1(n_dot_v, alpha_l) * smith_g1(n_dot_l, alpha_l);
            let v_dot_h = dot(v, h);
            for c in 0..3 {
                let f = schlick(f64::from(m.f0_rgb[c]), v_dot_h);
                out[c] += norm * d * g * f / (4.0 * n_dot_l * n_dot_v) * irradiance[c];
            }
        }
    }
    let env_n = environment(n, params);
    for c in 0..3 {
        out[c] += albedo[c] * env_n[c];
    }
    if let Some(m) = metal {
        let r = normalize([
            2.0 * n_dot_v * n[0] - v[0],
            2.0 * n_dot_v * n[1] - v[1],
            2.0 * n_dot_v * n[2] - v[2],
        ]);
        let env_r = environment(r, params);
        let rough = f64::from(m.roughness).clamp(0.0, 1.0);
        for c in 0..3 {
            let f = schlick(f64::from(m.f0_rgb[c]), n_dot_v);
            out[c] += f * (env_r[c] + rough * (env_n[c] - env_r[c]));
        }
    }
    out
}
