//! The pinned I/O contract of the perceptual metric model: `training/metric_io.json`, compiled
//! in with `include_str!` and read by the Python side (`training/glint_metric/io.py`) from the
//! same file, so the two cannot drift apart. It names the ONNX inputs (`render` = I_r,
//! `image` = I_g, both `[batch, 2, 128, 128]` float32) and output (`score`, `[batch]`), and
//! defines the crop preparation step by step (window size S, gray conversion, sharpening, depth
//! quantization and normalization, bilinear resize to 128×128).

use serde::Deserialize;

/// The contract file, as compiled in.
pub const METRIC_IO_JSON: &str = include_str!("../../training/metric_io.json");

/// `format` field of the contract.
pub const METRIC_IO_FORMAT: &str = "glint-metric-io";

/// The contract version this build understands.
pub const METRIC_IO_VERSION: u32 = 1;

/// Channels of each model input (I_r = depth + shading, I_g = gray + sharpened gray).
pub const INPUT_CHANNELS: u64 = 2;

/// Errors of the contract (a broken `metric_io.json` is a build-time mistake, reported
/// clearly rather than panicking).
#[derive(Debug, thiserror::Error)]
pub enum MetricIoError {
    /// The JSON does not parse into the contract's structure.
    #[error("training/metric_io.json: {source}")]
    Json {
        /// The parse error.
        #[source]
        source: serde_json::Error,
    },
    /// A field has a value this build does not accept.
    #[error("training/metric_io.json: {field}: {problem}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// A tensor dimension: fixed, or symbolic (the batch).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    /// A fixed size.
    Fixed(u64),
    /// A named, free dimension.
    Symbolic(String),
}

/// One model input or output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TensorSpec {
    /// ONNX name.
    pub name: String,
    /// Element type (`float32`).
    pub dtype: String,
    /// Shape, batch first.
    pub shape: Vec<Dim>,
    /// Channel names (inputs only).
    #[serde(default)]
    pub channels: Vec<String>,
}

/// Model inputs and outputs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ModelSpec {
    /// ONNX opset of the exported models.
    pub opset: u32,
    /// Inputs: `render` then `image`.
    pub inputs: Vec<TensorSpec>,
    /// Outputs: `score`.
    pub outputs: Vec<TensorSpec>,
}

/// S = round(per_m · l_max + offset_px).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct WindowSpec {
    /// Pixels per metre of model diameter (paper: 800).
    pub per_m: f64,
    /// Constant term, px (paper: 50).
    pub offset_px: f64,
}

/// Integer gray conversion `(w_r R + w_g G + w_b B + rounding) / 1000`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct GraySpec {
    /// Weights per mille of R, G, B (sum 1000).
    pub weights_per_mille: [u32; 3],
    /// Added before the integer division.
    pub rounding: u32,
}

/// The 3×3 integer sharpening kernel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SharpenSpec {
    /// Kernel rows.
    pub kernel: [[i32; 3]; 3],
    /// Border rule (`replicate`).
    pub border: String,
}

/// Depth quantization and background value.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct DepthSpec {
    /// Metres per u16 unit.
    pub unit_m: f64,
    /// Normalized value of background pixels.
    pub background: f64,
}

/// `v = float32(u8) · scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct AffineSpec {
    /// Multiplier.
    pub scale: f64,
    /// Offset.
    pub offset: f64,
}

/// The resize rule.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ResizeSpec {
    /// Method name (`bilinear-half-pixel-separable`).
    pub method: String,
}

/// Crop preparation.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CropSpec {
    /// Side of the network inputs, px (128).
    pub size_px: u32,
    /// Window size rule.
    pub window: WindowSpec,
    /// Gray conversion.
    pub gray: GraySpec,
    /// Sharpening.
    pub sharpen: SharpenSpec,
    /// Depth quantization and normalization.
    pub depth: DepthSpec,
    /// Shading normalization.
    pub shade: AffineSpec,
    /// Gray normalization.
    pub normalize_gray: AffineSpec,
    /// Resize.
    pub resize: ResizeSpec,
}

/// The parsed contract.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct MetricIo {
    /// [`METRIC_IO_FORMAT`].
    pub format: String,
    /// [`METRIC_IO_VERSION`].
    pub version: u32,
    /// Model inputs and outputs.
    pub model: ModelSpec,
    /// Crop preparation.
    pub crop: CropSpec,
}

fn invalid(field: &'static str, problem: impl Into<String>) -> MetricIoError {
    MetricIoError::Invalid { field, problem: problem.into() }
}

impl MetricIo {
    /// The contract compiled into this build, validated.
    ///
    /// # Errors
    /// A malformed file or a value this build does not accept, naming the field.
    pub fn pinned() -> Result<Self, MetricIoError> {
        Self::parse(METRIC_IO_JSON)
    }

    /// Parses and validates a contract text.
    ///
    /// # Errors
    /// As [`MetricIo::pinned`].
    pub fn parse(text: &str) -> Result<Self, MetricIoError> {
        let io: MetricIo =
            serde_json::from_str(text).map_err(|source| MetricIoError::Json { source })?;
        io.validate()?;
        Ok(io)
    }

    fn validate(&self) -> Result<(), MetricIoError> {
        if self.format != METRIC_IO_FORMAT {
            return Err(invalid(
                "format",
                format!("{:?} is not {METRIC_IO_FORMAT:?}", self.format),
            ));
        }
        if self.version != METRIC_IO_VERSION {
            return Err(invalid(
                "version",
                format!("{} (this build reads {METRIC_IO_VERSION})", self.version),
            ));
        }
        let size = u64::from(self.crop.size_px);
        if size == 0 {
            return Err(invalid("crop.size_px", "must be > 0"));
        }
        if self.model.inputs.len() != 2 {
            return Err(invalid("model.inputs", "expected two inputs (render, image)"));
        }
        for input in &self.model.inputs {
            let ok = input.dtype == "float32"
                && input.shape.len() == 4
                && matches!(input.shape[0], Dim::Symbolic(_))
                && input.shape[1..]
                    == [Dim::Fixed(INPUT_CHANNELS), Dim::Fixed(size), Dim::Fixed(size)];
            if !ok {
                return Err(invalid(
                    "model.inputs",
                    format!("{}: expected float32 [batch, 2, {size}, {size}]", input.name),
                ));
            }
        }
        if self.model.outputs.len() != 1 || self.model.outputs[0].shape.len() != 1 {
            return Err(invalid("model.outputs", "expected one output of shape [batch]"));
        }
        let w = self.crop.gray.weights_per_mille;
        if w.iter().sum::<u32>() != 1000 {
            return Err(invalid("crop.gray.weights_per_mille", format!("{w:?} must sum to 1000")));
        }
        let unit = self.crop.depth.unit_m;
        if !(unit.is_finite() && unit > 0.0) {
            return Err(invalid("crop.depth.unit_m", format!("{unit} must be > 0")));
        }
        let win = self.crop.window;
        if !(win.per_m.is_finite() && win.per_m > 0.0 && win.offset_px.is_finite()) {
            return Err(invalid("crop.window", "per_m must be > 0 and offset_px finite"));
        }
        Ok(())
    }

    /// Name of the I_r input (`render`).
    pub fn render_input(&self) -> &str {
        &self.model.inputs[0].name
    }

    /// Name of the I_g input (`image`).
    pub fn image_input(&self) -> &str {
        &self.model.inputs[1].name
    }

    /// Name of the score output (`score`).
    pub fn score_output(&self) -> &str {
        &self.model.outputs[0].name
    }

    /// Window side S = round(per_m · diameter_m + offset_px), px (paper: 800·l_max + 50).
    /// `None` for a non-positive, non-finite or absurd diameter (S < 1 or over `u32`).
    pub fn window_px(&self, diameter_m: f64) -> Option<u32> {
        let s = (self.crop.window.per_m * diameter_m + self.crop.window.offset_px).round();
        (diameter_m.is_finite() && diameter_m > 0.0 && s >= 1.0 && s <= f64::from(u32::MAX))
            .then_some(s as u32)
    }

    /// u8 gray of one RGB8 pixel, as the contract's integer formula.
    #[inline]
    pub fn gray(&self, r: u8, g: u8, b: u8) -> u8 {
        let [wr, wg, wb] = self.crop.gray.weights_per_mille;
        let v =
            (wr * u32::from(r) + wg * u32::from(g) + wb * u32::from(b) + self.crop.gray.rounding)
                / 1000;
        v.min(u32::from(u8::MAX)) as u8
    }

    /// u16 depth code of a rendered depth (0 = background); `None` when it does not fit.
    #[inline]
    pub fn depth_code(&self, depth_m: f32) -> Option<u16> {
        if depth_m <= 0.0 {
            return Some(0);
        }
        let q = (f64::from(depth_m) / self.crop.depth.unit_m).round();
        (q >= 1.0 && q <= f64::from(u16::MAX)).then_some(q as u16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinned_contract_parses_with_the_documented_names_and_sizes() {
        let io = MetricIo::pinned().unwrap();
        assert_eq!(io.render_input(), "render");
        assert_eq!(io.image_input(), "image");
        assert_eq!(io.score_output(), "score");
        assert_eq!(io.crop.size_px, 128);
        // The paper's S = 800·l_max + 50 for the 52.35 mm zigzag bracket.
        assert_eq!(io.window_px(0.05235), Some(92));
        assert_eq!(io.window_px(0.0), None);
    }

    #[test]
    fn gray_and_depth_codes_follow_the_formulas() {
        let io = MetricIo::pinned().unwrap();
        assert_eq!(io.gray(255, 255, 255), 255);
        assert_eq!(io.gray(0, 0, 0), 0);
        // (299·100 + 587·50 + 114·200 + 500) / 1000 = 82.55 → 82.
        assert_eq!(io.gray(100, 50, 200), 82);
        assert_eq!(io.depth_code(0.0), Some(0));
        assert_eq!(io.depth_code(0.5), Some(10_000));
        assert_eq!(io.depth_code(0.500_03), Some(10_001));
        assert_eq!(io.depth_code(4.0), None);
    }

    #[test]
    fn a_changed_contract_is_rejected_naming_the_field() {
        let bad = METRIC_IO_JSON.replace("\"version\": 1", "\"version\": 9");
        let err = MetricIo::parse(&bad).unwrap_err().to_string();
        assert!(err.contains("version"), "{err}");
        let bad = METRIC_IO_JSON.replace("[299, 587, 114]", "[299, 587, 115]");
        let err = MetricIo::parse(&bad).unwrap_err().to_string();
        assert!(err.contains("weights_per_mille"), "{err}");
    }
}
