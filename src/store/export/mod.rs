//! Pseudo-label export of a scene store as a BOP dataset (issue 15 item 5, `glint export`),
//! so a downstream pose network can train on what the appliance labelled:
//!
//! ```text
//! <out>/<split>/<store scene id:06>/      one BOP scene per stored scene, one image (000000)
//!     scene_camera.json                   cam_K of the colour image, depth_scale (mm/unit)
//!     rgb/000000.png                      the stored colour PNG, byte for byte
//!     depth/000000.png                    the stored uint16 depth PNG, byte for byte
//!                                         (colour-registered when stored, else the depth
//!                                         camera's image with its `depth_cam_K` beside)
//!     scene_gt.json                       pseudo-labels: obj_id, cam_R_m2c, cam_t_m2c (mm)
//!     scene_pseudo_labels.json            sidecar: scores, uncertainty, vote, pick outcomes
//!     scene_pose_est.json                 every pose with its score, when results exist
//! ```
//!
//! One BOP scene per stored scene, numbered by the store's scene id: a stored scene is one
//! bin state with its own results and picks, and the id ties a label back to the appliance's
//! record. Only the first frame is exported (the results slot describes it); further frames of
//! a scene are counted in the summary. Which poses are labels and how picks are attributed is
//! [`labels`]'s. `scene_gt_info.json` is not written: its boxes and pixel counts need the
//! objects rendered against the depth, which the store does not keep, and a made-up one would
//! mislead training.
//!
//! The store is opened without upkeep (nothing is deleted or reconciled). A scene whose files
//! are damaged (checksum, missing, undecodable record or results) is skipped and named in the
//! summary, never fatal; the output folder must not exist or be empty.

pub mod labels;

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::check::chain;
use super::files;
use super::record::BlobKind;
use super::{SceneId, SceneRecord, Store, StoreConfig, StoreError, Upkeep};
use crate::bop::dataset::SCENE_CAMERA;
use crate::bop::scene::{scene_json_bytes, CameraEntryMm, SceneCamera};
use crate::camera::intrinsics::StreamIntrinsics;
pub use labels::{
    pseudo_labels, scene_label_files, LabelPolicy, PseudoLabelSidecar, PseudoLabels, SceneMeta,
    IMAGE_ID, PSEUDO_LABELS_FILE, PSEUDO_LABEL_FORMAT,
};

/// Default split folder of an export.
pub const DEFAULT_SPLIT: &str = "appliance";
/// Colour image of a scene folder.
pub const RGB_FILE: &str = "rgb/000000.png";
/// Depth image of a scene folder.
pub const DEPTH_FILE: &str = "depth/000000.png";

/// Errors of the export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// No store at the path.
    #[error("{path}: no scene store here ({problem})")]
    NoStore {
        /// The path given.
        path: PathBuf,
        /// What was found instead.
        problem: &'static str,
    },
    /// The store does not open or its index cannot be listed.
    #[error("reading the scene store")]
    Store(#[from] StoreError),
    /// The output folder already holds something.
    #[error("{path}: the output folder is not empty; give a new or empty folder")]
    OutputNotEmpty {
        /// The folder.
        path: PathBuf,
    },
    /// Writing the output failed.
    #[error("{path}: {op}")]
    Output {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A scene's JSON could not be encoded (a non-finite number in its results).
    #[error("scene {scene}: encoding its BOP files")]
    Json {
        /// The scene.
        scene: SceneId,
        /// serde's error.
        #[source]
        source: serde_json::Error,
    },
}

/// What to export.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportOptions {
    /// Split folder under the output root.
    pub split: String,
    /// Only scenes with at least one label in `scene_gt.json`.
    pub only_posed: bool,
    /// Only scenes with an id at least this.
    pub since: Option<SceneId>,
    /// Which poses are labels.
    pub policy: LabelPolicy,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            split: DEFAULT_SPLIT.to_string(),
            only_posed: false,
            since: None,
            policy: LabelPolicy::default(),
        }
    }
}

/// A scene left out because its data is damaged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkippedScene {
    /// The scene.
    pub id: SceneId,
    /// What is wrong (the error and its causes).
    pub problem: String,
}

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ExportSummary {
    /// Scene folders written.
    pub scenes: usize,
    /// Images written (one per scene).
    pub images: usize,
    /// `scene_gt.json` entries.
    pub labels: usize,
    /// Posed objects withheld from `scene_gt.json` (listed in the sidecars).
    pub withheld: usize,
    /// Instances without a pose.
    pub unposed: usize,
    /// Picks attributed to a pose.
    pub picks: usize,
    /// Scenes without results (exported with an empty `scene_gt.json`).
    pub without_results: usize,
    /// Scenes left out by `only_posed`.
    pub unlabelled_left_out: usize,
    /// Frames after the first, not exported.
    pub extra_frames: usize,
    /// Scenes skipped for damage.
    pub skipped: Vec<SkippedScene>,
}

/// The `scene_camera.json` entry of an image: the colour camera's `cam_K`, and the depth
/// camera's as glint's `depth_cam_K` when the depth is not registered to the colour image.
pub fn camera_entry(
    color: &StreamIntrinsics,
    depth: &StreamIntrinsics,
    depth_registered: bool,
    depth_scale_mm: f64,
) -> CameraEntryMm {
    CameraEntryMm {
        cam_k: color.pinhole.cam_k().to_vec(),
        depth_scale: depth_scale_mm,
        cam_r_w2c: None,
        cam_t_w2c: None,
        depth_cam_k: (!depth_registered).then(|| depth.pinhole.cam_k().to_vec()),
    }
}

/// Opens the store at `path` for reading an export from: it must exist (a missing folder is
/// not created), and nothing is deleted or reconciled.
///
/// # Errors
/// [`ExportError::NoStore`] for a missing folder or one without a store, the store's open
/// errors (locked, damaged index with the salvage hint, other schema).
pub fn open_for_export(path: &Path, config: &StoreConfig) -> Result<Store, ExportError> {
    if !path.is_dir() {
        let problem = if path.exists() { "not a folder" } else { "no such folder" };
        return Err(ExportError::NoStore { path: path.to_path_buf(), problem });
    }
    let has_index = path.join(super::SLED_LOCK_FILE).is_file();
    if !has_index && !path.join(files::SCENES_DIR).is_dir() {
        return Err(ExportError::NoStore {
            path: path.to_path_buf(),
            problem: "neither a store index nor scene folders",
        });
    }
    Ok(Store::open_with(path, config, Upkeep::INSPECT)?)
}

/// One scene read back from the store, ready to write.
struct SceneFiles {
    files: Vec<(&'static str, Vec<u8>)>,
    labels: PseudoLabels,
    has_results: bool,
    extra_frames: usize,
}

/// The first frame's PNG of `kind`, verified.
fn frame_png(store: &Store, id: SceneId, kind: BlobKind) -> Result<Option<Vec<u8>>, StoreError> {
    store.blob(id, 0, kind).map(|b| b.map(|(_, png)| png))
}

fn read_scene(
    store: &Store,
    rec: &SceneRecord,
    policy: &LabelPolicy,
) -> Result<SceneFiles, SceneProblem> {
    let id = rec.id;
    let fr = rec.frames.first().ok_or_else(|| {
        SceneProblem::Damaged(store.corrupt(format!("scene {id} record lists no frames")))
    })?;
    let results = store.results(id)?;
    let picks = store.picks(id)?;
    let rgb = frame_png(store, id, BlobKind::Rgb)?;
    let aligned = frame_png(store, id, BlobKind::DepthAligned)?;
    let registered = aligned.is_some();
    let depth = match aligned {
        Some(png) => Some(png),
        None => frame_png(store, id, BlobKind::Depth)?,
    };
    let (Some(rgb), Some(depth)) = (rgb, depth) else {
        return Err(SceneProblem::Damaged(
            store.corrupt(format!("scene {id}: no image reference")),
        ));
    };
    let camera =
        camera_entry(&fr.color_intrinsics, &fr.depth_intrinsics, registered, fr.depth_scale_mm);
    let json = |source| SceneProblem::Json(ExportError::Json { scene: id, source });
    let mut files = vec![
        (SCENE_CAMERA, scene_json_bytes(&SceneCamera::from([(IMAGE_ID, camera)])).map_err(json)?),
        (RGB_FILE, rgb),
        (DEPTH_FILE, depth),
    ];
    let meta = SceneMeta { id, captured_unix_ms: rec.created_unix_ms };
    files.extend(scene_label_files(meta, results.as_ref(), &picks, policy).map_err(json)?);
    Ok(SceneFiles {
        files,
        labels: pseudo_labels(results.as_ref(), &picks, policy),
        has_results: results.is_some(),
        extra_frames: rec.frames.len().saturating_sub(1),
    })
}

/// Why a scene could not be read: its own damage (skipped) or not (fatal).
enum SceneProblem {
    /// The scene's data is damaged: skip it.
    Damaged(StoreError),
    /// Fatal.
    Json(ExportError),
}

impl From<StoreError> for SceneProblem {
    fn from(e: StoreError) -> Self {
        Self::Damaged(e)
    }
}

/// Whether a read error is the scene's own (skip it) rather than the store's (stop).
fn scene_local(e: &StoreError) -> bool {
    !matches!(e, StoreError::Sled { .. } | StoreError::IndexCorrupt { .. })
}

/// Creates `out` or checks it is an empty folder.
fn prepare_output(out: &Path) -> Result<(), ExportError> {
    let io = |op| move |source| ExportError::Output { path: out.to_path_buf(), op, source };
    if out.exists() {
        let mut entries = std::fs::read_dir(out).map_err(io("reading the output folder"))?;
        if entries.next().is_some() {
            return Err(ExportError::OutputNotEmpty { path: out.to_path_buf() });
        }
    }
    std::fs::create_dir_all(out).map_err(io("creating the output folder"))
}

fn write_scene(dir: &Path, files: &[(&'static str, Vec<u8>)]) -> Result<(), ExportError> {
    for (name, bytes) in files {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|source| ExportError::Output {
                path: parent.to_path_buf(),
                op: "creating a scene folder",
                source,
            })?;
        }
        std::fs::write(&path, bytes).map_err(|source| ExportError::Output {
            path: path.clone(),
            op: "writing",
            source,
        })?;
    }
    Ok(())
}

/// Exports `store` to `out` as a BOP dataset (module docs); `progress(done, total)` is called
/// after each scene.
///
/// # Errors
/// A non-empty output folder, write failures, a failing index; never a damaged scene (it is
/// skipped and listed in the summary).
pub fn export_store(
    store: &Store,
    out: &Path,
    options: &ExportOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<ExportSummary, ExportError> {
    prepare_output(out)?;
    let ids: Vec<SceneId> = store
        .scene_ids()?
        .into_iter()
        .filter(|&id| options.since.is_none_or(|s| id >= s))
        .collect();
    let split = out.join(&options.split);
    let mut summary = ExportSummary::default();
    for (done, &id) in ids.iter().enumerate() {
        let read = store
            .scene(id)
            .map_err(SceneProblem::from)
            .and_then(|rec| read_scene(store, &rec, &options.policy));
        match read {
            Ok(scene) => {
                let labels = scene.labels.gt.len();
                if options.only_posed && labels == 0 {
                    summary.unlabelled_left_out += 1;
                } else {
                    write_scene(&split.join(format!("{id:06}")), &scene.files)?;
                    summary.scenes += 1;
                    summary.images += 1;
                    summary.labels += labels;
                    summary.withheld += scene.labels.image.withheld.len();
                    summary.unposed += scene.labels.image.unposed.len();
                    summary.picks += scene
                        .labels
                        .image
                        .labels
                        .iter()
                        .chain(&scene.labels.image.withheld)
                        .map(|l| l.picks.len())
                        .sum::<usize>();
                    summary.without_results += usize::from(!scene.has_results);
                    summary.extra_frames += scene.extra_frames;
                }
            }
            Err(SceneProblem::Damaged(e)) if scene_local(&e) => {
                summary.skipped.push(SkippedScene { id, problem: chain(&e) });
            }
            Err(SceneProblem::Damaged(e)) => return Err(e.into()),
            Err(SceneProblem::Json(e)) => return Err(e),
        }
        progress(done + 1, ids.len());
    }
    Ok(summary)
}

#[cfg(test)]
mod tests;
