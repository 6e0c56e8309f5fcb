//! Metal shading of the simulated colour image (DESIGN.md §4 "Rendering"): per-pixel buffers
//! (depth, camera-frame normals, instance ids) → RGB8.
//!
//! Per pixel, with p the camera-frame point, v the unit direction to the camera, n the normal:
//! * **Metal parts**: Cook–Torrance with the GGX distribution D, Smith–GGX masking G and
//!   Schlick's Fresnel F = F0 + (1 − F0)(1 − v·h)⁵ with a per-metal F0 (RGB, linear):
//!   L = Σ_lights D·G·F / (4 (n·l)(n·v)) · E_l (n·l), α = roughness². Lights are spheres of
//!   radius r: their size widens the lobe (Karis 2013, α' = min(1, α + r/(2d)), energy
//!   renormalized by (α/α')²). The environment is reflected along r = 2(n·v)n − v from a
//!   hemisphere (sky above `up_cam`, ground below), blurred towards the normal's irradiance as
//!   roughness grows, weighted by F(n·v). A small diffuse albedo models scratches and dirt.
//! * **Tote and floor** ([`NO_INSTANCE`]): Lambertian, albedo/π · Σ E_l (n·l) + albedo ·
//!   hemisphere(n).
//! * No cast shadows or inter-reflections (the inputs are single-view buffers).
//!
//! Sensor: radiance × exposure, highlights clamped at `highlight_clamp` (bounds bloom), a slight
//! Gaussian blur (optics), clipping to [0, 1] (saturation), shot noise (σ² = x / full well) and
//! read noise, gamma encoding, 8-bit quantization. Everything seeded.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::noise::normal;
use super::{check_ids, check_len, BufferError, NO_INSTANCE};
use crate::geometry::pinhole::Intrinsics;

mod brdf;
#[cfg(test)]
mod tests;

pub use brdf::shade_pixel;

/// Errors of the shading stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShadingError {
    /// A buffer does not match the image.
    #[error(transparent)]
    Buffer(#[from] BufferError),
    /// A parameter is out of range.
    #[error("shading parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// Metals with their normal-incidence reflectance (linear sRGB, from measured complex indices
/// of refraction, as tabulated for real-time PBR) and a typical roughness range for machined or
/// plated parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetalKind {
    /// Chrome plating: F0 ≈ 0.55, very smooth.
    Chrome,
    /// Machined steel / iron: F0 ≈ 0.56–0.58, moderately rough.
    Steel,
    /// Aluminium: F0 ≈ 0.91–0.92, rough to satin.
    Aluminium,
}

impl MetalKind {
    /// Normal-incidence Fresnel reflectance, linear RGB.
    pub fn f0_rgb(self) -> [f32; 3] {
        match self {
            Self::Chrome => [0.549, 0.556, 0.554],
            Self::Steel => [0.562, 0.565, 0.578],
            Self::Aluminium => [0.913, 0.922, 0.924],
        }
    }

    /// Range of per-instance roughness drawn by [`random_materials`].
    pub fn roughness_range(self) -> (f32, f32) {
        match self {
            Self::Chrome => (0.04, 0.12),
            Self::Steel => (0.15, 0.4),
            Self::Aluminium => (0.25, 0.5),
        }
    }
}

/// Material of one part instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetalMaterial {
    /// Normal-incidence reflectance, linear RGB.
    pub f0_rgb: [f32; 3],
    /// Perceptual roughness (GGX α = roughness²), 0 = mirror … 1 = matte. Also feed it to the
    /// LC depth model.
    pub roughness: f32,
}

/// One material per instance: the metal's F0, roughness uniform in its range.
pub fn random_materials(kind: MetalKind, count: usize, seed: u64) -> Vec<MetalMaterial> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = kind.roughness_range();
    (0..count)
        .map(|_| MetalMaterial { f0_rgb: kind.f0_rgb(), roughness: rng.random_range(lo..=hi) })
        .collect()
}

/// A spherical lamp, camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLight {
    /// Centre, camera frame, metres.
    pub position_cam_m: [f64; 3],
    /// Radiant intensity per channel (irradiance at 1 m, linear units).
    pub intensity_rgb: [f64; 3],
    /// Radius, metres (0 = point light).
    pub radius_m: f64,
}

/// Lighting, materials of the tote and sensor model.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadingParams {
    /// Fewest lamps drawn by [`random_lights`].
    pub light_count_min: usize,
    /// Most lamps drawn by [`random_lights`].
    pub light_count_max: usize,
    /// Lamp distance from the optical axis, metres (min).
    pub light_lateral_min_m: f64,
    /// Lamp distance from the optical axis, metres (max).
    pub light_lateral_max_m: f64,
    /// Lamp z in the camera frame, metres (min; negative = behind/above the camera).
    pub light_z_min_m: f64,
    /// Lamp z in the camera frame, metres (max).
    pub light_z_max_m: f64,
    /// Lamp intensity range (each channel scaled by a slight colour tint).
    pub light_intensity_min: f64,
    /// Lamp intensity range, max.
    pub light_intensity_max: f64,
    /// Largest per-channel tint deviation of a lamp (warm/cool white).
    pub light_tint: f64,
    /// Lamp radius range, metres (min).
    pub light_radius_min_m: f64,
    /// Lamp radius range, metres (max).
    pub light_radius_max_m: f64,
    /// Environment radiance above the horizon, linear RGB.
    pub env_sky_rgb: [f64; 3],
    /// Environment radiance below the horizon, linear RGB.
    pub env_ground_rgb: [f64; 3],
    /// World up in the camera frame (a downward-looking camera: −z).
    pub up_cam: [f64; 3],
    /// Albedo of the tote and floor (grey-blue plastic), linear RGB.
    pub tote_albedo_rgb: [f64; 3],
    /// Diffuse albedo of metal (scratches, dust).
    pub metal_diffuse_albedo: f64,
    /// Exposure multiplier on radiance.
    pub exposure: f64,
    /// Radiance (after exposure) clamp applied before the blur, full scale = 1.
    pub highlight_clamp: f64,
    /// Optical blur σ, pixels (0 disables).
    pub blur_sigma_px: f64,
    /// Full-well capacity, electrons (shot noise σ = sqrt(x · fw) / fw).
    pub full_well_electrons: f64,
    /// Read noise σ, fraction of full scale.
    pub read_noise: f64,
    /// Display gamma of the 8-bit encoding.
    pub gamma: f64,
}

impl Default for ShadingParams {
    fn default() -> Self {
        Self {
            light_count_min: 2,
            light_count_max: 4,
            light_lateral_min_m: 0.2,
            light_lateral_max_m: 0.9,
            light_z_min_m: -0.6,
            light_z_max_m: 0.0,
            light_intensity_min: 0.8,
            light_intensity_max: 1.6,
            light_tint: 0.08,
            light_radius_min_m: 0.03,
            light_radius_max_m: 0.12,
            env_sky_rgb: [0.22, 0.22, 0.24],
            env_ground_rgb: [0.06, 0.055, 0.05],
            up_cam: [0.0, 0.0, -1.0],
            tote_albedo_rgb: [0.30, 0.34, 0.40],
            metal_diffuse_albedo: 0.03,
            exposure: 1.0,
            highlight_clamp: 4.0,
            blur_sigma_px: 0.6,
            full_well_electrons: 6000.0,
            read_noise: 0.003,
            gamma: 2.2,
        }
    }
}

impl ShadingParams {
    fn validate(&self) -> Result<(), ShadingError> {
        let positive = [
            ("exposure", self.exposure),
            ("highlight_clamp", self.highlight_clamp),
            ("full_well_electrons", self.full_well_electrons),
            ("gamma", self.gamma),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ShadingError::Param { field, value, reason: "expected > 0" });
            }
        }
        let non_negative = [
            ("blur_sigma_px", self.blur_sigma_px),
            ("read_noise", self.read_noise),
            ("metal_diffuse_albedo", self.metal_diffuse_albedo),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ShadingError::Param { field, value, reason: "expected >= 0" });
            }
        }
        if self.blur_sigma_px > MAX_BLUR_SIGMA_PX {
            return Err(ShadingError::Param {
                field: "blur_sigma_px",
                value: self.blur_sigma_px,
                reason: "expected at most 10 px",
            });
        }
        Ok(())
    }
}

/// Largest optical blur, pixels.
const MAX_BLUR_SIGMA_PX: f64 = 10.0;

/// Seeded lamps around the optical axis, per [`ShadingParams`].
pub fn random_lights(params: &ShadingParams, seed: u64) -> Vec<PointLight> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (cmin, cmax) = (
        params.light_count_min.min(params.light_count_max),
        params.light_count_max.max(params.light_count_min),
    );
    let count = rng.random_range(cmin..=cmax);
    let span = |rng: &mut ChaCha8Rng, a: f64, b: f64| a + (b - a) * rng.random::<f64>();
    (0..count)
        .map(|_| {
            let r = span(&mut rng, params.light_lateral_min_m, params.light_lateral_max_m);
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let z = span(&mut rng, params.light_z_min_m, params.light_z_max_m);
            let i = span(&mut rng, params.light_intensity_min, params.light_intensity_max);
            let tint = params.light_tint * (2.0 * rng.random::<f64>() - 1.0);
            PointLight {
                position_cam_m: [r * phi.cos(), r * phi.sin(), z],
                intensity_rgb: [i * (1.0 + tint), i, i * (1.0 - tint)],
                radius_m: span(&mut rng, params.light_radius_min_m, params.light_radius_max_m),
            }
        })
        .collect()
}

/// The per-pixel buffers of one view (row-major).
#[derive(Debug, Clone, Copy)]
pub struct ShadingInputs<'a> {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Depth, metres; 0 = nothing (rendered black).
    pub depth_m: &'a [f32],
    /// Unit normals, camera frame.
    pub normals_cam: &'a [[f32; 3]],
    /// Instance id per pixel, [`NO_INSTANCE`] for tote / floor.
    pub instance_ids: &'a [u32],
    /// Material per instance.
    pub materials: &'a [MetalMaterial],
    /// Intrinsics (for camera-frame positions).
    pub intrinsics: &'a Intrinsics,
}

/// A shaded view.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadedImage {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// 8-bit RGB, interleaved, row-major (`image::RgbImage` layout).
    pub rgb: Vec<u8>,
    /// Linear radiance × exposure per pixel, before blur, clipping and noise.
    pub radiance_rgb: Vec<[f32; 3]>,
    /// The lamps used.
    pub lights: Vec<PointLight>,
}

/// Shades a view under [`random_lights`] drawn from the same seed.
///
/// # Errors
/// Mismatched buffers, unknown instance ids or invalid parameters.
pub fn shade(
    inputs: &ShadingInputs<'_>,
    params: &ShadingParams,
    seed: u64,
) -> Result<ShadedImage, ShadingError> {
    let lights = random_lights(params, seed);
    shade_with_lights(inputs, params, &lights, seed)
}

/// Shades a view under the given lamps; `seed` drives the sensor noise.
///
/// # Errors
/// Mismatched buffers, unknown instance ids or invalid parameters.
pub fn shade_with_lights(
    inputs: &ShadingInputs<'_>,
    params: &ShadingParams,
    lights: &[PointLight],
    seed: u64,
) -> Result<ShadedImage, ShadingError> {
    params.validate()?;
    check_len("depth_m", inputs.depth_m, inputs.width, inputs.height)?;
    check_len("normals_cam", inputs.normals_cam, inputs.width, inputs.height)?;
    check_len("instance_ids", inputs.instance_ids, inputs.width, inputs.height)?;
    check_ids(inputs.instance_ids, inputs.materials.len())?;
    let w = inputs.width as usize;
    let k = inputs.intrinsics;
    let mut radiance = vec![[0.0_f32; 3]; inputs.depth_m.len()];
    radiance.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, out) in row.iter_mut().enumerate() {
            let i = v * w + u;
            let z = f64::from(inputs.depth_m[i]);
            if z <= 0.0 {
                continue;
            }
            let p = k.deproject(u as f64, v as f64, z);
            let material = match inputs.instance_ids[i] {
                NO_INSTANCE => None,
                id => Some(&inputs.materials[id as usize]),
            };
            let n = inputs.normals_cam[i].map(f64::from);
            let l = shade_pixel([p.x, p.y, p.z], n, material, lights, params);
            *out = l.map(|c| (c * params.exposure) as f32);
        }
    });
    let rgb = sensor(&radiance, inputs.width, inputs.height, params, seed);
    Ok(ShadedImage {
        width: inputs.width,
        height: inputs.height,
        rgb,
        radiance_rgb: radiance,
        lights: lights.to_vec(),
    })
}

/// Separable Gaussian blur of an RGB float image.
fn blur(img: &[[f32; 3]], width: usize, sigma_px: f64) -> Vec<[f32; 3]> {
    if sigma_px <= 0.0 {
        return img.to_vec();
    }
    let radius = (3.0 * sigma_px).ceil() as usize;
    let mut kernel: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let x = i as f64 - radius as f64;
            (-(x * x) / (2.0 * sigma_px * sigma_px)).exp() as f32
        })
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let height = img.len() / width;
    let pass = |src: &[[f32; 3]], horizontal: bool| {
        let mut dst = vec![[0.0_f32; 3]; src.len()];
        dst.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
            for (u, out) in row.iter_mut().enumerate() {
                let mut acc = [0.0_f32; 3];
                for (t, &kw) in kernel.iter().enumerate() {
                    let o = t as i64 - radius as i64;
                    let (su, sv) = if horizontal {
                        ((u as i64 + o).clamp(0, width as i64 - 1) as usize, v)
                    } else {
                        (u, (v as i64 + o).clamp(0, height as i64 - 1) as usize)
                    };
                    let s = src[sv * width + su];
                    for c in 0..3 {
                        acc[c] += kw * s[c];
                    }
                }
                *out = acc;
            }
        });
        dst
    };
    let h = pass(img, true);
    pass(&h, false)
}

/// RNG stream of the sensor noise rows.
const STREAM_SENSOR: u64 = 1 << 40;

/// Clamp, blur, saturate, add noise, gamma-encode, quantize.
fn sensor(radiance: &[[f32; 3]], width: u32, height: u32, p: &ShadingParams, seed: u64) -> Vec<u8> {
    let w = width as usize;
    let clamp = p.highlight_clamp as f32;
    let clamped: Vec<[f32; 3]> = radiance.iter().map(|c| c.map(|x| x.clamp(0.0, clamp))).collect();
    let blurred = blur(&clamped, w, p.blur_sigma_px);
    let mut rgb = vec![0u8; 3 * w * height as usize];
    rgb.par_chunks_mut(3 * w).enumerate().for_each(|(v, row)| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(STREAM_SENSOR + v as u64);
        for u in 0..w {
            let c = blurred[v * w + u];
            for ch in 0..3 {
                // Noise on the unclipped signal, then saturation: a pixel driven past full
                // scale stays at 255.
                let x = f64::from(c[ch]).max(0.0);
                let shot = (x.min(1.0) / p.full_well_electrons).sqrt();
                let noisy =
                    (x + shot * normal(&mut rng) + p.read_noise * normal(&mut rng)).clamp(0.0, 1.0);
                let encoded = noisy.powf(1.0 / p.gamma);
                row[3 * u + ch] = (encoded * 255.0 + rng.random::<f64>()).floor().min(255.0) as u8;
            }
        }
    });
    rgb
}
