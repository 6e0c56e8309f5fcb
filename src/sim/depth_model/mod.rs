//! Depth sensor models (DESIGN.md §4 "Two depth models"): *HC*, dense and accurate (stands in
//! for the high-end camera of the metric-learning stage), and *LC*, a D415-like active stereo
//! camera that makes the problem hard.
//!
//! The LC model, in order, from the ideal rendered depth:
//! 1. **Stereo shadow**: the depth is registered to the reference imager; the second imager
//!    sits `baseline_m` (55 mm) to its right. A pixel at column u with depth z appears in the
//!    second image at u − d, d = fx·b/z. Scanning a row right to left, a pixel whose second-image
//!    column is not left of every second-image column to its right is occluded there (the
//!    ordering constraint is violated by a nearer surface): no match, no depth. This leaves the
//!    band on the far side of the left edge of every foreground object, ≈ fx·b·(1/z_bg − 1/z_fg)
//!    pixels wide.
//! 2. **Specular and grazing holes** with probability
//!    p = 1 − (1 − p_spec)(1 − p_base)(1 − p_graze):
//!    * p_spec (metal only) = `specular_hole_prob` · (1 − roughness)² · exp(−θ_h²/(2w²)),
//!      θ_h the angle between
//!      the normal and the half-vector of (projector = camera centre, main light) and the view
//!      direction (maximum over both sources), w = `specular_lobe_rad` +
//!      `specular_lobe_per_roughness_rad` · roughness: near-mirror reflections of the projector
//!      or a lamp saturate the IR imagers;
//!    * p_base (metal only) = `metal_base_hole_prob` · (1 − roughness): a polished surface
//!      reflects the projected pattern away, leaving no texture to match;
//!    * p_graze = `grazing_hole_prob` · smoothstep(θ_v; start, full), θ_v the angle between the
//!      normal and the view ray (metal starts `metal_grazing_offset_deg` earlier).
//!
//!    Holes are drawn by thresholding a spatially coherent uniform field (blobs of
//!    `hole_cell_px`), so they come in patches as on the real sensor while each pixel keeps
//!    marginal probability p.
//! 3. **Flying pixels**: a valid pixel 4-adjacent to a jump larger than `depth_jump_m` takes,
//!    with probability `flying_pixel_prob`, a depth mixed between its own and the neighbour's.
//! 4. **Axial noise**: σ_z = z² · `subpixel_px` / (fx · b) (disparity error of `subpixel_px`
//!    propagated through z = fx·b/d). With subpixel 0.08 (Intel's D415 figure) this gives ≈ 0.8
//!    mm at 0.7 m and, at 2 m with the depth imager's fx, the datasheet's ≤ 2 % bound by a wide
//!    margin (the datasheet figure also covers calibration). A fraction of the variance is
//!    spatially correlated (`correlated_noise_fraction`, blobs of `noise_cell_px`): the real
//!    sensor's error is a low-frequency wobble plus white noise. Then quantization to
//!    `depth_unit_m` (the D415's z16 unit is 1 mm by default).
//! 5. **Clustered dropouts**: a Poisson number of random elliptical blobs per megapixel.
//! 6. **Range**: depths below `min_depth_m` (D415 Min-Z at 1280×720) or above `max_depth_m` → 0.
//!
//! Simplifications: the reference imager is taken to be the colour camera (the real colour
//! sensor sits ~15 mm from the left IR imager), fx of the colour intrinsics is used for
//! disparity, and projector shadows are ignored (passive texture fills them on a real sensor).
//!
//! # Two LC models: the switch [`LcModel`]
//!
//! The steps above only *remove* depth: what survives is accurate up to small noise, and a plain
//! LINE-2D + ICP pipeline looks as good as reasoning. A real D415 on shiny metal also returns
//! *wrong* depth. [`LcModel::Holes`] is the model above alone, exactly as it was before the
//! wrong-depth effects existed (the same seed gives the same bytes; a fixture test pins it).
//! [`LcModel::Realistic`] (the default) adds, between steps 2 and 3, on the pixels that
//! survived the shadows and holes (each effect in its own stream, so holes, noise and dropouts
//! are the same draws as in `Holes`):
//!
//! * **R1 Smoothing of fine structure** ([`block_matching`]): the depth becomes the mean
//!   disparity of the valid pixels of the (2·`match_window_half_px` + 1)² matching window within
//!   `smoothing_max_step_m` of the centre: relief narrower than the window is rounded and
//!   pulled towards its surroundings.
//! * **R2 Foreground bleeding** ([`block_matching`]): a valid pixel whose window holds a valid
//!   pixel more than `depth_jump_m` nearer takes that nearest depth (the foreground wins the
//!   window), with probability `bleed_prob` drawn from a coherent field (blobs of
//!   `artifact_cell_px`: the fattened band varies along an edge as the texture does).
//! * **R3 Virtual images of mirror reflections** ([`specular`]): on a valid metal pixel the view
//!   ray is reflected about the normal and marched in screen space over the rendered depth
//!   (from `mirror_min_path_m` up to `mirror_max_path_m`, steps of `mirror_step_px`, hit
//!   tolerance `mirror_hit_thickness_m`). If it hits a surface Q, the pixel reports the virtual
//!   image's depth z + |PQ|·z/|CP| with probability
//!   p = `mirror_prob` · (1 − roughness)² · |n_Q · r| — growing with smoothness (a rough
//!   surface blurs the reflected texture below what the matcher can lock onto; the same
//!   (1 − roughness)² as the specular peak) and with how squarely the reflected surface faces the
//!   ray (a grazing hit shows a smeared, dim pattern). Drawn from a coherent field: reflections
//!   come in patches. Rays that leave the image or hit nothing keep the pixel's depth.
//! * **R4 Disparity bias on highlights** ([`specular`]): a valid metal pixel whose highlight
//!   weight (1 − roughness)² · exp(−θ_h²/(2w²)) (θ_h and w as in step 2) is at least
//!   `highlight_min_weight` and that is not a mirror pixel has its disparity reduced by
//!   `highlight_disparity_bias_px` (positive = too far): z' = fx·b / (fx·b/z − δ), an error
//!   ∝ z² (≈ 2.9 mm at 0.7 m for 0.3 px with the D415's fx·b ≈ 50 px·m).
//!
//! Steps 3–6 (flying pixels, noise, dropouts, range) then act on this wrong depth. Which pixels
//! were made wrong, and how, is in [`LcDepth::artifacts`]. `Realistic` also selects the harder
//! segmenter degradation ([`crate::sim::segmentation::SegmentationParams::for_lc_model`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use rayon::prelude::*;

mod block_matching;
mod params;
mod specular;

pub use params::{LcDepthParams, LcModel};

use super::noise::{normal, CoherentField};
use super::{check_ids, check_len, BufferError, NO_INSTANCE};
use crate::geometry::pinhole::Intrinsics;

/// Errors of the depth models.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthModelError {
    /// A buffer does not match the image.
    #[error(transparent)]
    Buffer(#[from] BufferError),
    /// Intrinsics and buffers disagree on the image size.
    #[error("intrinsics are {intrinsics_w}×{intrinsics_h} but the buffers are {width}×{height}")]
    IntrinsicsSize {
        /// Intrinsics width.
        intrinsics_w: u32,
        /// Intrinsics height.
        intrinsics_h: u32,
        /// Buffer width.
        width: u32,
        /// Buffer height.
        height: u32,
    },
    /// An LC model name that is neither `holes` nor `realistic`.
    #[error("unknown LC model {name:?}: expected `holes` or `realistic`")]
    UnknownModel {
        /// The name given.
        name: String,
    },
    /// A parameter is out of range.
    #[error("depth model parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// Material class of a pixel as the depth sensor sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfaceClass {
    /// A metal part (specular).
    Metal,
    /// Tote, floor or any matte surface.
    Diffuse,
}

/// The ideal per-pixel buffers of one view (row-major, `width × height`).
#[derive(Debug, Clone, Copy)]
pub struct DepthInputs<'a> {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Ideal depth (z along the optical axis), metres; 0 = nothing.
    pub depth_m: &'a [f32],
    /// Unit surface normals, camera frame (pointing towards the camera).
    pub normals_cam: &'a [[f32; 3]],
    /// Instance id per pixel, [`NO_INSTANCE`] for tote / floor / background.
    pub instance_ids: &'a [u32],
    /// Material class per pixel.
    pub surface: &'a [SurfaceClass],
    /// Roughness (GGX-style, 0 = mirror … 1 = matte) per instance.
    pub roughness: &'a [f32],
    /// Camera intrinsics (their size must match the buffers).
    pub intrinsics: &'a Intrinsics,
}

impl DepthInputs<'_> {
    fn validate(&self) -> Result<(), DepthModelError> {
        check_len("depth_m", self.depth_m, self.width, self.height)?;
        check_len("normals_cam", self.normals_cam, self.width, self.height)?;
        check_len("instance_ids", self.instance_ids, self.width, self.height)?;
        check_len("surface", self.surface, self.width, self.height)?;
        check_ids(self.instance_ids, self.roughness.len())?;
        if self.intrinsics.width != self.width || self.intrinsics.height != self.height {
            return Err(DepthModelError::IntrinsicsSize {
                intrinsics_w: self.intrinsics.width,
                intrinsics_h: self.intrinsics.height,
                width: self.width,
                height: self.height,
            });
        }
        Ok(())
    }

    fn roughness_at(&self, i: usize) -> f64 {
        match self.instance_ids[i] {
            NO_INSTANCE => 1.0,
            id => f64::from(self.roughness[id as usize]).clamp(0.0, 1.0),
        }
    }
}

/// A depth image, metres, 0 = no measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Depth per pixel, metres; 0 = invalid.
    pub depth_m: Vec<f32>,
}

/// Why an LC pixel has no depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelStatus {
    /// Valid measurement.
    Valid,
    /// Nothing in the ideal depth.
    NoSurface,
    /// Occluded in the second imager.
    StereoShadow,
    /// Specular or grazing hole.
    Hole,
    /// Clustered dropout blob.
    Dropout,
    /// Outside the measurable range.
    OutOfRange,
}

/// Which wrong-depth effect of [`LcModel::Realistic`] set a valid pixel's depth (smoothing, R1,
/// touches nearly every pixel a little and is not tagged).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthArtifact {
    /// None (always so under [`LcModel::Holes`]).
    None,
    /// R2: took the depth of a nearer surface in its matching window.
    Bleeding,
    /// R3: the virtual image of a mirror reflection.
    Mirror,
    /// R4: disparity bias on a highlight.
    HighlightBias,
}

/// Output of the LC model: the depth and the cause of each missing pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct LcDepth {
    /// The simulated depth.
    pub depth: DepthMap,
    /// Per-pixel status.
    pub status: Vec<PixelStatus>,
    /// Per-pixel wrong-depth effect (all [`DepthArtifact::None`] under [`LcModel::Holes`]).
    pub artifacts: Vec<DepthArtifact>,
}

/// Parameters of the HC (dense, accurate) model.
#[derive(Debug, Clone, PartialEq)]
pub struct HcDepthParams {
    /// Gaussian noise σ along z, metres (≤ 0.5 mm by design).
    pub sigma_m: f64,
}

impl Default for HcDepthParams {
    fn default() -> Self {
        Self { sigma_m: 0.0003 }
    }
}

/// HC model: every surface pixel valid, z + N(0, σ²).
///
/// # Errors
/// Mismatched buffers or a negative / non-finite σ.
pub fn hc_depth(
    inputs: &DepthInputs<'_>,
    params: &HcDepthParams,
    seed: u64,
) -> Result<DepthMap, DepthModelError> {
    inputs.validate()?;
    if !(params.sigma_m.is_finite() && params.sigma_m >= 0.0) {
        return Err(DepthModelError::Param {
            field: "sigma_m",
            value: params.sigma_m,
            reason: "expected a finite value >= 0",
        });
    }
    let w = inputs.width as usize;
    let mut depth_m = inputs.depth_m.to_vec();
    depth_m.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = row_rng(seed, STREAM_HC, v);
        for z in row.iter_mut().filter(|z| **z > 0.0) {
            *z = (f64::from(*z) + params.sigma_m * normal(&mut rng)).max(0.0) as f32;
        }
    });
    Ok(DepthMap { width: inputs.width, height: inputs.height, depth_m })
}

/// RNG streams of the per-row generators (one per stage so stages stay independent).
const STREAM_HC: u64 = 1;
const STREAM_FLYING: u64 = 2;
const STREAM_NOISE: u64 = 3;
/// Stream of the coherent fields of the wrong-depth effects (R2, R3).
const STREAM_ARTIFACTS: u64 = 4;
/// Rows per stream block (streams are `stage * ROW_STREAMS + row`).
const ROW_STREAMS: u64 = 1 << 20;

fn row_rng(seed: u64, stage: u64, row: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stage * ROW_STREAMS + row as u64);
    rng
}

fn smoothstep(x: f64, a: f64, b: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, 1.0]
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Per-pixel hole probability (step 2 of the module doc). `view` is the unit direction from the
/// surface towards the camera.
fn hole_probability(
    params: &LcDepthParams,
    normal: [f64; 3],
    view: [f64; 3],
    light: [f64; 3],
    metal: bool,
    roughness: f64,
) -> f64 {
    let n = normalize(normal);
    let cos_v = dot(n, view).clamp(-1.0, 1.0);
    let theta_v = cos_v.abs().acos().to_degrees();
    let offset = if metal { params.metal_grazing_offset_deg } else { 0.0 };
    let p_graze = params.grazing_hole_prob
        * smoothstep(theta_v, params.grazing_start_deg - offset, params.grazing_full_deg - offset);
    if !metal {
        return p_graze;
    }
    let lobe = specular_lobe_rad(params, roughness);
    let theta_h = half_angle_rad(n, cos_v, view, light);
    // A rougher surface spreads the highlight (wider lobe) and lowers its peak (GGX peak
    // ∝ 1/α²), so fewer pixels saturate.
    let peak = params.specular_hole_prob * (1.0 - roughness) * (1.0 - roughness);
    let p_spec = peak * (-(theta_h * theta_h) / (2.0 * lobe * lobe)).exp();
    let p_base = params.metal_base_hole_prob * (1.0 - roughness);
    1.0 - (1.0 - p_spec) * (1.0 - p_base) * (1.0 - p_graze)
}

/// Width w of the specular lobe at `roughness`, radians (step 2 of the module doc).
fn specular_lobe_rad(params: &LcDepthParams, roughness: f64) -> f64 {
    params.specular_lobe_rad + params.specular_lobe_per_roughness_rad * roughness
}

/// θ_h: the smaller angle between the unit normal `n` and the half-vectors of (projector, view)
/// and (main light, view); `cos_v` = n · view.
fn half_angle_rad(n: [f64; 3], cos_v: f64, view: [f64; 3], light: [f64; 3]) -> f64 {
    let half_light = normalize([light[0] + view[0], light[1] + view[1], light[2] + view[2]]);
    // The projector sits at the camera: its half-vector is the view direction itself.
    cos_v.clamp(-1.0, 1.0).acos().min(dot(n, half_light).clamp(-1.0, 1.0).acos())
}

/// Highlight weight (1 − roughness)² · exp(−θ_h²/(2w²)) of a metal pixel (step R4).
fn highlight_weight(
    params: &LcDepthParams,
    normal: [f64; 3],
    view: [f64; 3],
    light: [f64; 3],
    roughness: f64,
) -> f64 {
    let n = normalize(normal);
    let theta_h = half_angle_rad(n, dot(n, view).clamp(-1.0, 1.0), view, light);
    let lobe = specular_lobe_rad(params, roughness);
    (1.0 - roughness) * (1.0 - roughness) * (-(theta_h * theta_h) / (2.0 * lobe * lobe)).exp()
}

/// Steps R1–R4 of [`LcModel::Realistic`] (module docs): the depth the matcher reports on the
/// valid pixels of `status` (others keep the ideal depth), and which effect set it.
fn wrong_depth(
    inputs: &DepthInputs<'_>,
    params: &LcDepthParams,
    status: &[PixelStatus],
    light: [f64; 3],
    seed: u64,
) -> (Vec<f32>, Vec<DepthArtifact>) {
    let (w, k) = (inputs.width as usize, inputs.intrinsics);
    let ideal = inputs.depth_m;
    let half = params.match_window_half_px;
    let mut rng = row_rng(seed, STREAM_ARTIFACTS, 0);
    let bleed_field =
        CoherentField::new(inputs.width, inputs.height, params.artifact_cell_px, &mut rng);
    let mirror_field =
        CoherentField::new(inputs.width, inputs.height, params.artifact_cell_px, &mut rng);
    // R1, then R2 from the ideal depth's window minimum.
    let mut depth_m =
        block_matching::smooth_fine_structure(ideal, status, w, half, params.smoothing_max_step_m);
    let window_min = block_matching::window_min_depth(ideal, status, w, half);
    let mut artifacts = vec![DepthArtifact::None; ideal.len()];
    let screen = specular::ScreenSpace { depth_m: ideal, intrinsics: k };
    let march = specular::MarchParams {
        min_path_m: params.mirror_min_path_m,
        max_path_m: params.mirror_max_path_m,
        step_px: params.mirror_step_px,
        thickness_m: params.mirror_hit_thickness_m,
    };
    let fxb = k.fx * params.baseline_m;
    depth_m.par_chunks_mut(w).zip(artifacts.par_chunks_mut(w)).enumerate().for_each(
        |(v, (row, tags))| {
            for u in 0..w {
                let i = v * w + u;
                if status[i] != PixelStatus::Valid {
                    continue;
                }
                if let Some(z_fg) =
                    block_matching::bleed_foreground(ideal, &window_min, i, params.depth_jump_m)
                {
                    if bleed_field.uniform_at(u, v) < params.bleed_prob {
                        row[u] = z_fg;
                        tags[u] = DepthArtifact::Bleeding;
                    }
                }
                if inputs.surface[i] != SurfaceClass::Metal {
                    continue;
                }
                let r = inputs.roughness_at(i);
                let p = k.deproject(u as f64, v as f64, f64::from(ideal[i]));
                let p = [p.x, p.y, p.z];
                let view_in = normalize(p);
                let n = normalize(inputs.normals_cam[i].map(f64::from));
                // R3: one uniform per pixel; march only where the bound on p can be met.
                let p_max = params.mirror_prob * (1.0 - r) * (1.0 - r);
                let x = mirror_field.uniform_at(u, v);
                if x < p_max {
                    let ray = specular::reflect(view_in, n);
                    if let Some(hit) = specular::mirror_hit(&screen, p, ray, &march) {
                        let n_q = normalize(inputs.normals_cam[hit.pixel].map(f64::from));
                        if x < p_max * dot(n_q, ray).abs() {
                            row[u] = specular::virtual_depth_m(p, hit.path_m) as f32;
                            tags[u] = DepthArtifact::Mirror;
                            continue;
                        }
                    }
                }
                // R4.
                let view = [-view_in[0], -view_in[1], -view_in[2]];
                if highlight_weight(params, n, view, light, r) >= params.highlight_min_weight {
                    let z = f64::from(row[u]);
                    if let Some(zb) =
                        specular::biased_depth_m(z, fxb, params.highlight_disparity_bias_px)
                    {
                        row[u] = zb as f32;
                        tags[u] = DepthArtifact::HighlightBias;
                    }
                }
            }
        },
    );
    (depth_m, artifacts)
}

/// Marks pixels occluded in the second imager (step 1 of the module doc).
fn stereo_shadow(depth_m: &[f32], width: usize, fx: f64, baseline_m: f64) -> Vec<bool> {
    let mut shadow = vec![false; depth_m.len()];
    shadow.par_chunks_mut(width).zip(depth_m.par_chunks(width)).for_each(|(out, row)| {
        let mut min_right = f64::INFINITY;
        for u in (0..width).rev() {
            let z = f64::from(row[u]);
            if z <= 0.0 {
                continue;
            }
            let u2 = u as f64 - fx * baseline_m / z;
            // Half a pixel of slack: neighbours on one surface never flip order.
            if u2 > min_right + SHADOW_SLACK_PX {
                out[u] = true;
            }
            min_right = min_right.min(u2);
        }
    });
    shadow
}

/// Order-violation slack of the stereo shadow test, pixels.
const SHADOW_SLACK_PX: f64 = 0.5;

/// LC (D415-like) model; see the module documentation.
///
/// # Errors
/// Mismatched buffers or invalid parameters.
pub fn lc_depth(
    inputs: &DepthInputs<'_>,
    params: &LcDepthParams,
    seed: u64,
) -> Result<LcDepth, DepthModelError> {
    inputs.validate()?;
    params.validate()?;
    let (w, h) = (inputs.width as usize, inputs.height as usize);
    let k = inputs.intrinsics;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let hole_field = CoherentField::new(inputs.width, inputs.height, params.hole_cell_px, &mut rng);
    let noise_field =
        CoherentField::new(inputs.width, inputs.height, params.noise_cell_px, &mut rng);
    let ideal = inputs.depth_m;
    let shadow = stereo_shadow(ideal, w, k.fx, params.baseline_m);
    let light = normalize(params.main_light_dir_cam);

    // Steps 1–2: shadows and holes.
    let mut status = vec![PixelStatus::Valid; w * h];
    status.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, s) in row.iter_mut().enumerate() {
            let i = v * w + u;
            let z = f64::from(ideal[i]);
            if z <= 0.0 {
                *s = PixelStatus::NoSurface;
                continue;
            }
            if shadow[i] {
                *s = PixelStatus::StereoShadow;
                continue;
            }
            let p = k.deproject(u as f64, v as f64, z);
            let view = normalize([-p.x, -p.y, -p.z]);
            let nrm = inputs.normals_cam[i].map(f64::from);
            let metal = inputs.surface[i] == SurfaceClass::Metal;
            let prob = hole_probability(params, nrm, view, light, metal, inputs.roughness_at(i));
            if hole_field.uniform_at(u, v) < prob {
                *s = PixelStatus::Hole;
            }
        }
    });

    // Steps R1–R4 (realistic model only).
    let (matched, artifacts) = match params.model {
        LcModel::Holes => (None, vec![DepthArtifact::None; w * h]),
        LcModel::Realistic => {
            let (d, a) = wrong_depth(inputs, params, &status, light, seed);
            (Some(d), a)
        }
    };
    let base: &[f32] = matched.as_deref().unwrap_or(ideal);

    // Step 3: flying pixels from the ideal (holes) or matched (realistic) depth.
    let mut depth_m = base.to_vec();
    depth_m.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = row_rng(seed, STREAM_FLYING, v);
        for (u, out) in row.iter_mut().enumerate() {
            let i = v * w + u;
            if status[i] != PixelStatus::Valid {
                continue;
            }
            let z = base[i];
            let neighbours = [
                (u > 0).then(|| i - 1),
                (u + 1 < w).then(|| i + 1),
                (v > 0).then(|| i - w),
                (v + 1 < h).then(|| i + w),
            ];
            let jump = neighbours
                .into_iter()
                .flatten()
                .map(|j| base[j])
                .filter(|&zj| zj > 0.0 && f64::from((zj - z).abs()) > params.depth_jump_m)
                .max_by(|a, b| (a - z).abs().total_cmp(&(b - z).abs()));
            if let Some(zj) = jump {
                if rng.random::<f64>() < params.flying_pixel_prob {
                    let t: f32 = rng.random_range(0.0..1.0);
                    *out = z + t * (zj - z);
                }
            }
        }
    });

    // Step 4: axial noise and quantization.
    let fxb = k.fx * params.baseline_m;
    let corr = params.correlated_noise_fraction.sqrt();
    let white = (1.0 - params.correlated_noise_fraction).sqrt();
    depth_m.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = row_rng(seed, STREAM_NOISE, v);
        for (u, z) in row.iter_mut().enumerate() {
            let i = v * w + u;
            if status[i] != PixelStatus::Valid {
                *z = 0.0;
                continue;
            }
            let zf = f64::from(*z);
            let sigma = zf * zf * params.subpixel_px / fxb;
            let g = corr * noise_field.normal_at(u, v) + white * normal(&mut rng);
            let mut zn = zf + sigma * g;
            if params.depth_unit_m > 0.0 {
                zn = (zn / params.depth_unit_m).round() * params.depth_unit_m;
            }
            *z = zn as f32;
        }
    });

    // Step 5: clustered dropouts.
    let mean = params.dropouts_per_mpx * (w * h) as f64 / 1e6;
    let blobs =
        if mean > 0.0 { Poisson::new(mean).map_or(0, |d| d.sample(&mut rng) as usize) } else { 0 };
    let r_lo = params.dropout_radius_min_px.min(params.dropout_radius_max_px);
    let r_hi = params.dropout_radius_max_px;
    for _ in 0..blobs.min(MAX_DROPOUT_BLOBS) {
        let cu = rng.random_range(0.0..w as f64);
        let cv = rng.random_range(0.0..h as f64);
        let ra = rng.random_range(r_lo..=r_hi);
        let rb = rng.random_range(r_lo..=r_hi);
        let angle = rng.random_range(0.0..std::f64::consts::PI);
        let (c, s) = (angle.cos(), angle.sin());
        let reach = ra.max(rb).ceil() as i64;
        for dv in -reach..=reach {
            for du in -reach..=reach {
                let (u, v) = (cu as i64 + du, cv as i64 + dv);
                if u < 0 || v < 0 || u >= w as i64 || v >= h as i64 {
                    continue;
                }
                let (x, y) = (du as f64, dv as f64);
                let (a, b) = ((c * x + s * y) / ra, (-s * x + c * y) / rb);
                let i = v as usize * w + u as usize;
                if a * a + b * b <= 1.0 && status[i] == PixelStatus::Valid {
                    status[i] = PixelStatus::Dropout;
                    depth_m[i] = 0.0;
                }
            }
        }
    }

    // Step 6: range.
    for (z, s) in depth_m.iter_mut().zip(status.iter_mut()) {
        if *s == PixelStatus::Valid
            && (f64::from(*z) < params.min_depth_m || f64::from(*z) > params.max_depth_m)
        {
            *s = PixelStatus::OutOfRange;
            *z = 0.0;
        }
    }
    Ok(LcDepth {
        depth: DepthMap { width: inputs.width, height: inputs.height, depth_m },
        status,
        artifacts,
    })
}

/// Cap on dropout blobs (guards absurd rates).
const MAX_DROPOUT_BLOBS: usize = 100_000;

#[cfg(test)]
mod tests;
