//! The learned perceptual metric (paper §III-C, DESIGN §6): what it reads and the data it is
//! trained on.
//!
//! - [`io`]: the pinned model contract (input/output names, shapes, crop preparation), parsed
//!   from `training/metric_io.json`, the one file the Python training side reads too.
//! - [`data`]: the metric learning stage in simulation (`glint metric-data`): per crop window,
//!   renders I_r of T⁰ and of k' perturbations Tⁱ, the camera's gray crop I_g, and the window
//!   Chamfer errors e_i, written in a versioned on-disk format that `training/` reads.
//!
//! The ONNX inference side (ort sessions, batched scoring, sliding-window voting) builds on
//! these two and is not here yet.

pub mod data;
pub mod io;

pub use io::{MetricIo, MetricIoError};
