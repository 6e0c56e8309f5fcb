//! The BOP dataset format (reference/algorithms.md §7), glint's interchange format for
//! scenes, models and results: scene JSON files, the PNG codec (depth, RGB, masks) and image
//! files, and a dataset reader.
//! Millimetres appear only in the file-level types (`*Mm`); typed poses are metres.

pub mod dataset;
pub mod evaluate;
pub mod frame;
pub mod images;
pub mod models;
pub mod pick_sequence;
pub mod png;
pub mod pose;
pub mod scene;

pub use dataset::{BopDataset, BopError};
