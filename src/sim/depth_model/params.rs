//! Parameters of the LC model and its switch (the formulas are in the parent module's docs).

use super::DepthModelError;

/// The LC model's switch ([depth model](super) docs, "Two LC models").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LcModel {
    /// Depth only removed (holes, shadows, dropouts) plus noise: the simulator before the
    /// wrong-depth effects, reproduced byte for byte for the same seed.
    Holes,
    /// Also wrong depth (smoothing, bleeding, mirror images, highlight bias) and the harder
    /// segmenter degradation: the default for new datasets.
    #[default]
    Realistic,
}

impl LcModel {
    /// The name used on the command line and in dataset metadata.
    pub fn name(self) -> &'static str {
        match self {
            Self::Holes => "holes",
            Self::Realistic => "realistic",
        }
    }
}

impl std::fmt::Display for LcModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for LcModel {
    type Err = DepthModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "holes" => Ok(Self::Holes),
            "realistic" => Ok(Self::Realistic),
            _ => Err(DepthModelError::UnknownModel { name: s.to_string() }),
        }
    }
}

/// All parameters of the LC (D415-like) model; the formulas are in the [depth model](super) docs.
#[derive(Debug, Clone, PartialEq)]
pub struct LcDepthParams {
    /// Which model: [`LcModel::Holes`] ignores the fields of steps R1–R4 below.
    pub model: LcModel,
    /// Stereo baseline, metres (D415: 55 mm).
    pub baseline_m: f64,
    /// Disparity RMS error, pixels (Intel's D415 subpixel figure 0.08).
    pub subpixel_px: f64,
    /// Fraction of the axial noise variance that is spatially correlated.
    pub correlated_noise_fraction: f64,
    /// Blob size of the correlated noise, pixels.
    pub noise_cell_px: f64,
    /// Depth quantization step, metres (0 disables).
    pub depth_unit_m: f64,
    /// Smallest measurable depth, metres (D415 Min-Z at 1280×720 ≈ 0.45 m).
    pub min_depth_m: f64,
    /// Largest reported depth, metres.
    pub max_depth_m: f64,
    /// Direction towards the main light, camera frame (normalized internally).
    pub main_light_dir_cam: [f64; 3],
    /// Hole probability at an exact mirror alignment with the projector or main light.
    pub specular_hole_prob: f64,
    /// Width of the specular hole lobe at roughness 0, radians.
    pub specular_lobe_rad: f64,
    /// Extra lobe width per unit roughness, radians.
    pub specular_lobe_per_roughness_rad: f64,
    /// Hole probability of a perfectly polished metal pixel away from any highlight.
    pub metal_base_hole_prob: f64,
    /// Hole probability at fully grazing incidence.
    pub grazing_hole_prob: f64,
    /// View-angle where grazing holes start, degrees.
    pub grazing_start_deg: f64,
    /// View-angle where grazing holes reach `grazing_hole_prob`, degrees.
    pub grazing_full_deg: f64,
    /// How much earlier (degrees) grazing holes start on metal.
    pub metal_grazing_offset_deg: f64,
    /// Blob size of the hole field, pixels.
    pub hole_cell_px: f64,
    /// Depth jump that makes an edge, metres.
    pub depth_jump_m: f64,
    /// Probability that an edge pixel becomes a flying pixel.
    pub flying_pixel_prob: f64,
    /// Mean number of dropout blobs per megapixel.
    pub dropouts_per_mpx: f64,
    /// Smallest dropout radius, pixels.
    pub dropout_radius_min_px: f64,
    /// Largest dropout radius, pixels.
    pub dropout_radius_max_px: f64,
    /// R1/R2: half-size of the block-matching window, pixels (3: a 7 × 7 window, our reading
    /// of the D4 ASIC's census window at 1280×720).
    pub match_window_half_px: usize,
    /// R1: neighbours within this depth of the centre are averaged, metres (beyond: bleeding).
    pub smoothing_max_step_m: f64,
    /// R2: probability that a background pixel in a foreground window takes its depth.
    pub bleed_prob: f64,
    /// R2/R3: blob size of the coherent fields of bleeding and mirror images, pixels.
    pub artifact_cell_px: f64,
    /// R3: probability of a virtual mirror image at roughness 0 on a squarely hit surface.
    pub mirror_prob: f64,
    /// R3: path skipped before the first ray sample, metres.
    pub mirror_min_path_m: f64,
    /// R3: longest reflected path considered, metres (about a tote's width).
    pub mirror_max_path_m: f64,
    /// R3: ray-marching step, pixels at the sample's depth.
    pub mirror_step_px: f64,
    /// R3: a sample at most this far behind the visible surface is a hit, metres.
    pub mirror_hit_thickness_m: f64,
    /// R4: disparity bias on highlights, pixels (positive: disparity too small, depth too far).
    pub highlight_disparity_bias_px: f64,
    /// R4: smallest highlight weight (1 − roughness)² · exp(−θ_h²/(2w²)) that is biased.
    pub highlight_min_weight: f64,
}

impl Default for LcDepthParams {
    fn default() -> Self {
        Self {
            model: LcModel::default(),
            baseline_m: 0.055,
            subpixel_px: 0.08,
            correlated_noise_fraction: 0.5,
            noise_cell_px: 12.0,
            depth_unit_m: 0.001,
            min_depth_m: 0.45,
            max_depth_m: 10.0,
            main_light_dir_cam: [0.3, -0.4, -0.87],
            specular_hole_prob: 0.95,
            specular_lobe_rad: 0.15,
            specular_lobe_per_roughness_rad: 0.6,
            metal_base_hole_prob: 0.3,
            grazing_hole_prob: 0.9,
            grazing_start_deg: 65.0,
            grazing_full_deg: 85.0,
            metal_grazing_offset_deg: 15.0,
            hole_cell_px: 5.0,
            depth_jump_m: 0.01,
            flying_pixel_prob: 0.5,
            dropouts_per_mpx: 6.0,
            dropout_radius_min_px: 3.0,
            dropout_radius_max_px: 14.0,
            match_window_half_px: 3,
            smoothing_max_step_m: 0.01,
            bleed_prob: 0.8,
            artifact_cell_px: 6.0,
            mirror_prob: 0.6,
            mirror_min_path_m: 0.004,
            mirror_max_path_m: 0.3,
            mirror_step_px: 1.0,
            mirror_hit_thickness_m: 0.015,
            highlight_disparity_bias_px: 0.3,
            highlight_min_weight: 0.25,
        }
    }
}

impl LcDepthParams {
    pub(super) fn validate(&self) -> Result<(), DepthModelError> {
        let probs = [
            ("correlated_noise_fraction", self.correlated_noise_fraction),
            ("specular_hole_prob", self.specular_hole_prob),
            ("metal_base_hole_prob", self.metal_base_hole_prob),
            ("grazing_hole_prob", self.grazing_hole_prob),
            ("flying_pixel_prob", self.flying_pixel_prob),
            ("bleed_prob", self.bleed_prob),
            ("mirror_prob", self.mirror_prob),
            ("highlight_min_weight", self.highlight_min_weight),
        ];
        for (field, value) in probs {
            if !(0.0..=1.0).contains(&value) {
                return Err(DepthModelError::Param { field, value, reason: "expected 0..=1" });
            }
        }
        let positive = [
            ("baseline_m", self.baseline_m),
            ("noise_cell_px", self.noise_cell_px),
            ("hole_cell_px", self.hole_cell_px),
            ("specular_lobe_rad", self.specular_lobe_rad),
            ("max_depth_m", self.max_depth_m),
            ("depth_jump_m", self.depth_jump_m),
            ("dropout_radius_max_px", self.dropout_radius_max_px),
            ("artifact_cell_px", self.artifact_cell_px),
            ("mirror_step_px", self.mirror_step_px),
            ("mirror_hit_thickness_m", self.mirror_hit_thickness_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(DepthModelError::Param { field, value, reason: "expected > 0" });
            }
        }
        let non_negative = [
            ("subpixel_px", self.subpixel_px),
            ("depth_unit_m", self.depth_unit_m),
            ("min_depth_m", self.min_depth_m),
            ("specular_lobe_per_roughness_rad", self.specular_lobe_per_roughness_rad),
            ("metal_grazing_offset_deg", self.metal_grazing_offset_deg),
            ("dropouts_per_mpx", self.dropouts_per_mpx),
            ("dropout_radius_min_px", self.dropout_radius_min_px),
            ("smoothing_max_step_m", self.smoothing_max_step_m),
            ("mirror_min_path_m", self.mirror_min_path_m),
            ("mirror_max_path_m", self.mirror_max_path_m),
            ("highlight_disparity_bias_px", self.highlight_disparity_bias_px),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(DepthModelError::Param { field, value, reason: "expected >= 0" });
            }
        }
        if !(self.grazing_start_deg < self.grazing_full_deg && self.grazing_full_deg <= 90.0) {
            return Err(DepthModelError::Param {
                field: "grazing_full_deg",
                value: self.grazing_full_deg,
                reason: "expected grazing_start_deg < grazing_full_deg <= 90",
            });
        }
        if self.match_window_half_px > MAX_WINDOW_HALF_PX {
            return Err(DepthModelError::Param {
                field: "match_window_half_px",
                value: self.match_window_half_px as f64,
                reason: "expected at most 16",
            });
        }
        let l = self.main_light_dir_cam;
        if !(l.iter().all(|c| c.is_finite()) && l.iter().map(|c| c * c).sum::<f64>() > 0.0) {
            return Err(DepthModelError::Param {
                field: "main_light_dir_cam",
                value: f64::NAN,
                reason: "expected a finite non-zero direction",
            });
        }
        Ok(())
    }
}

/// Largest accepted matching-window half-size, pixels.
const MAX_WINDOW_HALF_PX: usize = 16;
