//! The learned perceptual metric (paper §III-C, DESIGN §6): what it reads, the data it is
//! trained on, and how the device runs it.
//!
//! - [`io`]: the pinned model contract (input/output names, shapes, crop preparation), parsed
//!   from `training/metric_io.json`, the one file the Python training side reads too.
//! - [`data`]: the metric learning stage in simulation (`glint metric-data`): per crop window,
//!   renders I_r of T⁰ and of k' perturbations Tⁱ, the camera's gray crop I_g, and the window
//!   Chamfer errors e_i, written in a versioned on-disk format that `training/` reads.
//! - [`crop`]: the native S×S planes → the 2×128×128 network inputs, bit-exact with
//!   `training/glint_metric/crop.py`.
//! - [`model`]: the exported ONNX model (fp32 or int8) run through `ort` with the ONNX Runtime
//!   library of the `onnxruntime` wheel; one session per model, batched scoring.
//! - [`vote`]: the self-training stage's sliding-window voting among MoPR's candidates.

pub mod crop;
pub mod data;
pub mod io;
pub mod model;
pub mod vote;

pub use crop::{CropError, CropPreparer};
pub use io::{MetricIo, MetricIoError};
pub use model::{MetricModel, MetricModelError, RuntimeOptions};
