//! Evaluation (DESIGN.md §8): ADD / ADD-S pose errors, one-to-one matching of estimates to
//! ground truth, precision / recall / accuracy of ADD-S(0.1d), BOP results CSV, and the
//! instance-mask quality of segmenters (COCO-style mask AP, mean IoU). Metrics and matching
//! only: the experiment harnesses that produce what is scored live in
//! [`crate::experiments`].

pub mod mask_ap;
pub mod matching;
pub mod pose_error;
pub mod results_csv;

pub use mask_ap::{ImageMasks, MaskApAccumulator, MaskApParams, MaskApReport};
pub use matching::{evaluate, Counts, EvalReport, GtInstance, MatchParams, ObjectEval};
pub use pose_error::AddsEvaluator;
pub use results_csv::{read_results_csv, write_results_csv, Estimate};
