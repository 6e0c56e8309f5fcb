//! The pinned I/O contract of the learned segmenter: `training/segment_io.json`, compiled in
//! with `include_str!` and read by the Python side (`training/glint_segment/io.py`) from the
//! same file, so the two cannot drift apart. It names the ONNX input (`rgbd`, `[1, 5, 360,
//! 640]` float32) and outputs (`foreground` logits, `center` heatmap, `offset` vectors at
//! output stride 2), the frame preparation ([`super::prepare`]) and the decoding parameters
//! ([`super::decode`]).

use serde::Deserialize;

/// The contract file, as compiled in.
pub const SEGMENT_IO_JSON: &str = include_str!("../../training/segment_io.json");

/// `format` field of the contract.
pub const SEGMENT_IO_FORMAT: &str = "glint-segment-io";

/// The contract version this build understands.
pub const SEGMENT_IO_VERSION: u32 = 1;

/// Channels of the prepared input: r, g, b, depth, valid.
pub const INPUT_CHANNELS: usize = 5;

/// Errors of the contract (a broken `segment_io.json` is a build-time mistake, reported
/// clearly rather than panicking).
#[derive(Debug, thiserror::Error)]
pub enum SegmentIoError {
    /// The JSON does not parse into the contract's structure.
    #[error("training/segment_io.json: {source}")]
    Json {
        /// The parse error.
        #[source]
        source: serde_json::Error,
    },
    /// A field has a value this build does not accept.
    #[error("training/segment_io.json: {field}: {problem}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// One model input or output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TensorSpec {
    /// ONNX name.
    pub name: String,
    /// Element type (`float32`).
    pub dtype: String,
    /// Shape (batch of 1 first).
    pub shape: Vec<u64>,
}

/// Model input and outputs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ModelSpec {
    /// ONNX opset of the exported models.
    pub opset: u32,
    /// Inputs: `rgbd`.
    pub inputs: Vec<TensorSpec>,
    /// Outputs: `foreground`, `center`, `offset`.
    pub outputs: Vec<TensorSpec>,
}

/// `prepare.depth`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct DepthSpec {
    /// Metres per unit of the normalized depth channel.
    pub scale_m: f64,
}

/// `prepare.rgb`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct RgbSpec {
    /// Subtracted after scaling to [0, 1].
    pub offset: f32,
}

/// `prepare`: frame → network input.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct PrepareSpec {
    /// Input width, px.
    pub width: u32,
    /// Input height, px.
    pub height: u32,
    /// Colour normalization.
    pub rgb: RgbSpec,
    /// Depth normalization.
    pub depth: DepthSpec,
}

/// `decode`: network outputs → instance masks.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct DecodeSpec {
    /// Output width, px.
    pub output_width: u32,
    /// Output height, px.
    pub output_height: u32,
    /// A part pixel has a foreground logit above this.
    pub foreground_logit_threshold: f32,
    /// A centre peak is at least this.
    pub center_threshold: f32,
    /// Half-size of the peak window, output px.
    pub nms_radius: u32,
    /// At most this many peaks.
    pub max_instances: usize,
    /// A vote farther than this from every peak is dropped, output px.
    pub max_vote_distance_px: f32,
    /// Instances with fewer output pixels are dropped.
    pub min_pixels: usize,
}

/// The whole contract.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SegmentIo {
    /// `glint-segment-io`.
    pub format: String,
    /// Contract version.
    pub version: u32,
    /// Model tensors.
    pub model: ModelSpec,
    /// Frame preparation.
    pub prepare: PrepareSpec,
    /// Output decoding.
    pub decode: DecodeSpec,
}

impl SegmentIo {
    /// The contract compiled into this build, checked.
    ///
    /// # Errors
    /// [`SegmentIoError`] when the compiled-in file is broken.
    pub fn pinned() -> Result<Self, SegmentIoError> {
        Self::parse(SEGMENT_IO_JSON)
    }

    /// Parses and checks a contract.
    ///
    /// # Errors
    /// [`SegmentIoError::Json`], or [`SegmentIoError::Invalid`] naming the first bad field.
    pub fn parse(json: &str) -> Result<Self, SegmentIoError> {
        let io: Self =
            serde_json::from_str(json).map_err(|source| SegmentIoError::Json { source })?;
        io.check()?;
        Ok(io)
    }

    fn check(&self) -> Result<(), SegmentIoError> {
        let invalid = |field, problem: String| Err(SegmentIoError::Invalid { field, problem });
        if self.format != SEGMENT_IO_FORMAT || self.version != SEGMENT_IO_VERSION {
            return invalid(
                "format",
                format!(
                    "{} v{}, this build reads {SEGMENT_IO_FORMAT} v{SEGMENT_IO_VERSION}",
                    self.format, self.version
                ),
            );
        }
        let (w, h) = (u64::from(self.prepare.width), u64::from(self.prepare.height));
        let (ow, oh) = (u64::from(self.decode.output_width), u64::from(self.decode.output_height));
        if w == 0 || h == 0 || ow == 0 || oh == 0 {
            return invalid("prepare/decode", "zero input or output size".into());
        }
        let want_in = [1, INPUT_CHANNELS as u64, h, w];
        match self.model.inputs.as_slice() {
            [i] if i.shape == want_in && i.dtype == "float32" => {}
            other => {
                return invalid("model.inputs", format!("{other:?}, expected one {want_in:?}"))
            }
        }
        let want_out = [("foreground", 1), ("center", 1), ("offset", 2)];
        if self.model.outputs.len() != want_out.len() {
            return invalid("model.outputs", format!("{} outputs", self.model.outputs.len()));
        }
        for (o, (name, c)) in self.model.outputs.iter().zip(want_out) {
            if o.name != name || o.shape != [1, c, oh, ow] || o.dtype != "float32" {
                return invalid(
                    "model.outputs",
                    format!("{o:?}: expected {name} float32 [1, {c}, {oh}, {ow}]"),
                );
            }
        }
        let d = &self.decode;
        if self.prepare.depth.scale_m.is_nan()
            || self.prepare.depth.scale_m <= 0.0
            || !d.max_vote_distance_px.is_finite()
            || !d.center_threshold.is_finite()
            || !d.foreground_logit_threshold.is_finite()
            || d.max_instances == 0
        {
            return invalid("decode", format!("{d:?} / {:?}", self.prepare.depth));
        }
        Ok(())
    }

    /// Name of the input tensor.
    pub fn input_name(&self) -> &str {
        &self.model.inputs[0].name
    }

    /// Names of the output tensors: foreground, center, offset.
    pub fn output_names(&self) -> [&str; 3] {
        [&self.model.outputs[0].name, &self.model.outputs[1].name, &self.model.outputs[2].name]
    }

    /// Values of the prepared input (5 × height × width).
    pub fn input_len(&self) -> usize {
        INPUT_CHANNELS * self.prepare.width as usize * self.prepare.height as usize
    }

    /// Pixels of one output plane.
    pub fn output_pixels(&self) -> usize {
        self.decode.output_width as usize * self.decode.output_height as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pinned_contract_parses() {
        let io = SegmentIo::pinned().unwrap();
        assert_eq!(io.input_name(), "rgbd");
        assert_eq!(io.output_names(), ["foreground", "center", "offset"]);
        assert_eq!(io.input_len(), 5 * 640 * 360);
        assert_eq!(io.output_pixels(), 320 * 180);
    }

    #[test]
    fn a_contract_with_wrong_shapes_is_refused() {
        let bad = SEGMENT_IO_JSON.replacen("[1, 5, 360, 640]", "[1, 4, 360, 640]", 1);
        let e = SegmentIo::parse(&bad).unwrap_err().to_string();
        assert!(e.contains("model.inputs"), "{e}");
        let bad = SEGMENT_IO_JSON.replacen("\"version\": 1", "\"version\": 2", 1);
        assert!(SegmentIo::parse(&bad).unwrap_err().to_string().contains("v2"));
    }
}
