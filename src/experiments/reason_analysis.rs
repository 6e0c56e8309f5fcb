//! Where each instance is lost (issue #12 item 7) and how often the estimated occlusion
//! latents agree with the ground truth (item 3): reads what `glint reason --candidates DIR`
//! wrote (typed results with candidate sets, {T*} per object, p(u) per outer iteration) and
//! the dataset's ground truth, and classifies every GT instance at least 10 % visible:
//!
//! - **correct**: the pose MoPR gave its mask is within ADD-S 0.1·d;
//! - **wrong, right candidate**: wrong pose, but a final candidate was right (selection lost it);
//! - **wrong, right hypothesis**: no right candidate, but a rotation of {T*} was within 20° of
//!   the GT (modulo symmetry): the CEM lost it;
//! - **wrong, no hypothesis**: not even {T*} had the rotation (the hypothesis stage's ceiling);
//! - **unposed** with its reason (mask too small, no depth, every candidate rejected, …);
//! - **no mask**: no input mask has the instance's index (the segmenter lost or merged it).
//!
//! Masks are matched to GT instances by index (glint's `mask_pred/` and `mask_visib/` files are
//! named by the GT instance they come from). The GT front/back relation of a neighbouring
//! pair (i, j): i is occluded by j when more of j's visible mask lies inside i's full
//! (unoccluded, `mask/`) silhouette than the other way round; pairs where neither covers the
//! other are not counted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::bop::dataset::{BopDataset, BopError};
use crate::bop::images::{read_mask_png, ImageFileError};
use crate::eval::AddsEvaluator;
use crate::geometry::mesh_io::load_bop_model;
use crate::geometry::model::ModelError;
use crate::geometry::SymmetrySet;
use crate::results::{OcclusionLatent, PoseResults, ResultsError, StoredPose};

/// Rotation within this angle of GT (modulo symmetry) counts as the right view in {T*}
/// (the hypothesis harness's threshold, [`super::hypotheses::DEFAULT_HIT_THRESHOLD_DEG`]).
pub const HYPOTHESIS_HIT_DEG: f64 = super::hypotheses::DEFAULT_HIT_THRESHOLD_DEG;
/// GT instances below this visible fraction are not classified (BOP's targets).
pub const MIN_VISIB_FRACT: f64 = 0.1;

/// The amodal and the visible mask of one GT instance.
type AmodalAndVisible = (Vec<bool>, Vec<bool>);
/// ADD-S correctness fraction of the diameter.
pub const CORRECT_FRACTION: f64 = 0.1;

/// Errors of the analysis.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] BopError),
    /// A candidates file could not be read.
    #[error("{path}: {problem}")]
    Candidates {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Results in a candidates file did not decode.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// A mask image failed.
    #[error(transparent)]
    Image(#[from] ImageFileError),
    /// A model failed to load.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A model mesh failed to load.
    #[error(transparent)]
    Mesh(#[from] crate::geometry::mesh_io::MeshIoError),
}

/// One object's trace as `glint reason --candidates` writes it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TraceRecord {
    /// Mask id.
    pub mask_id: u32,
    /// {T*} of the last outer iteration.
    pub hypotheses: Vec<StoredPose>,
    /// Final candidates.
    pub candidates: Vec<StoredPose>,
}

/// What `glint reason --candidates` writes per image.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImageRecord {
    /// Scene.
    pub scene_id: u32,
    /// Image.
    pub im_id: u32,
    /// Variant name.
    pub variant: String,
    /// The typed results (schema JSON).
    pub results: serde_json::Value,
    /// p(u) per outer iteration, then the final E-step.
    #[serde(default)]
    pub occlusion_history: Vec<Vec<OcclusionLatent>>,
    /// Per-object traces.
    #[serde(default)]
    pub traces: Vec<TraceRecord>,
    /// An incremental run's change detection (`mopr::incremental::ChangeReport`: the verdict
    /// per instance, the camera check, any fallback); absent for full runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub changes: Option<serde_json::Value>,
}

/// The fate of one GT instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fate {
    /// Right pose.
    Correct,
    /// Wrong pose; a final candidate was right.
    WrongRightCandidate,
    /// Wrong pose; {T*} had the right rotation.
    WrongRightHypothesis,
    /// Wrong pose; {T*} did not have the rotation.
    WrongNoHypothesis,
    /// No pose: mask too small.
    UnposedMaskTooSmall,
    /// No pose: no depth.
    UnposedNoDepth,
    /// No pose: no LINE-2D hypothesis.
    UnposedNoHypothesis,
    /// No pose: every candidate rejected; {T*} had the right rotation.
    RejectedRightHypothesis,
    /// No pose: every candidate rejected; {T*} did not have it.
    RejectedNoHypothesis,
    /// No pose: score below the minimum.
    UnposedLowScore,
    /// No input mask for it.
    NoMask,
}

/// Counts per fate and the occlusion agreement.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Analysis {
    /// GT instances classified (≥ 10 % visible).
    pub instances: usize,
    /// Count per fate.
    pub fates: BTreeMap<String, usize>,
    /// Count per fate and obj_id.
    pub fates_by_object: BTreeMap<u32, BTreeMap<String, usize>>,
    /// Per history step (0 = initial p(u) = 0.5): pairs with a GT relation, and how many had
    /// `p(u_ij = 1) ≥ 0.5` exactly when i is occluded by j in the GT (ties at 0.5 count half).
    pub occlusion_agreement: Vec<(usize, f64)>,
}

fn fate_name(f: Fate) -> String {
    serde_json::to_value(f).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
}

struct ObjectEval {
    evaluator: AddsEvaluator,
    diameter_m: f64,
    symmetry: SymmetrySet,
}

/// Runs the analysis over every `*.json` in `candidates` whose variant is `variant`.
///
/// # Errors
/// Unreadable files, or GT that does not decode.
pub fn analyze(
    dataset: &BopDataset,
    split: &str,
    candidates: &Path,
    variant: &str,
) -> Result<Analysis, AnalysisError> {
    let infos = dataset.models_info()?;
    let mut objects: BTreeMap<u32, ObjectEval> = BTreeMap::new();
    let mut out = Analysis::default();
    let mut agree: Vec<(usize, f64)> = Vec::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(candidates)
        .map_err(|e| AnalysisError::Candidates {
            path: candidates.to_path_buf(),
            problem: e.to_string(),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    for path in files {
        let text = std::fs::read_to_string(&path).map_err(|e| AnalysisError::Candidates {
            path: path.clone(),
            problem: e.to_string(),
        })?;
        let rec: ImageRecord = serde_json::from_str(&text).map_err(|e| {
            AnalysisError::Candidates { path: path.clone(), problem: e.to_string() }
        })?;
        if rec.variant != variant {
            continue;
        }
        let results = PoseResults::from_json(&rec.results)?;
        let scene = dataset.load_scene(split, rec.scene_id)?;
        let gt = scene.gt.get(&rec.im_id).cloned().unwrap_or_default();
        let info =
            scene.gt_info.as_ref().and_then(|i| i.get(&rec.im_id)).cloned().unwrap_or_default();
        for (g, entry) in gt.iter().enumerate() {
            let visib = info.get(g).map_or(1.0, |i| i.visib_fract);
            if visib < MIN_VISIB_FRACT {
                continue;
            }
            if let std::collections::btree_map::Entry::Vacant(slot) = objects.entry(entry.obj_id) {
                let mesh = load_bop_model(
                    &dataset.models_dir().join(format!("obj_{:06}.ply", entry.obj_id)),
                )?;
                let Some(mi) = infos.get(&entry.obj_id) else {
                    return Err(AnalysisError::Candidates {
                        path: dataset.models_dir().join("models_info.json"),
                        problem: format!("obj {} has no entry", entry.obj_id),
                    });
                };
                let symmetry = SymmetrySet::from_bop(
                    mi,
                    crate::geometry::symmetry::DEFAULT_CONTINUOUS_STEP_RAD,
                )
                .unwrap_or_else(|_| SymmetrySet::identity());
                let evaluator =
                    AddsEvaluator::new(&mesh.vertices).map_err(|e| AnalysisError::Candidates {
                        path: dataset.models_dir(),
                        problem: format!("obj {}: {e}", entry.obj_id),
                    })?;
                slot.insert(ObjectEval { evaluator, diameter_m: mi.diameter / 1000.0, symmetry });
            }
            let Some(obj) = objects.get(&entry.obj_id) else { continue };
            let Ok(gt_pose) = entry.pose() else { continue };
            let mask_id = g as u32;
            let right = |p: &Isometry3<f64>| {
                obj.evaluator.adds(p, &gt_pose) < CORRECT_FRACTION * obj.diameter_m
            };
            let trace = rec.traces.iter().find(|t| t.mask_id == mask_id);
            let hyp_hit = trace.is_some_and(|t| {
                t.hypotheses.iter().any(|h| {
                    obj.symmetry.rotation_distance(
                        &h.to_isometry().rotation.to_rotation_matrix(),
                        &gt_pose.rotation.to_rotation_matrix(),
                    ) < HYPOTHESIS_HIT_DEG.to_radians()
                })
            });
            let fate = if let Some(o) = results.objects.iter().find(|o| o.mask_id == Some(mask_id))
            {
                if right(&o.cam_t_obj()) {
                    Fate::Correct
                } else if o.candidates.iter().any(|c| right(&c.pose.to_isometry())) {
                    Fate::WrongRightCandidate
                } else if hyp_hit {
                    Fate::WrongRightHypothesis
                } else {
                    Fate::WrongNoHypothesis
                }
            } else if let Some(u) = results.unposed.iter().find(|u| u.mask_id == mask_id) {
                use crate::results::NoPoseReason as R;
                match u.reason {
                    R::MaskTooSmall => Fate::UnposedMaskTooSmall,
                    R::NoValidDepth => Fate::UnposedNoDepth,
                    R::NoHypothesis => Fate::UnposedNoHypothesis,
                    R::AllCandidatesRejected if hyp_hit => Fate::RejectedRightHypothesis,
                    R::AllCandidatesRejected => Fate::RejectedNoHypothesis,
                    R::LowScore => Fate::UnposedLowScore,
                }
            } else {
                Fate::NoMask
            };
            out.instances += 1;
            *out.fates.entry(fate_name(fate)).or_default() += 1;
            *out.fates_by_object
                .entry(entry.obj_id)
                .or_default()
                .entry(fate_name(fate))
                .or_default() += 1;
        }
        // Occlusion agreement against the amodal masks.
        if rec.occlusion_history.is_empty() {
            continue;
        }
        let mut masks: BTreeMap<u32, AmodalAndVisible> = BTreeMap::new();
        let mut load = |id: u32| -> Result<Option<AmodalAndVisible>, AnalysisError> {
            if let Some(m) = masks.get(&id) {
                return Ok(Some(m.clone()));
            }
            let full = scene.mask_path("mask", rec.im_id, id as usize);
            let vis = scene.mask_path("mask_visib", rec.im_id, id as usize);
            if !(full.is_file() && vis.is_file()) {
                return Ok(None);
            }
            let m = (read_mask_png(&full)?.2, read_mask_png(&vis)?.2);
            masks.insert(id, m.clone());
            Ok(Some(m))
        };
        for (step, latents) in rec.occlusion_history.iter().enumerate() {
            if agree.len() <= step {
                agree.push((0, 0.0));
            }
            for l in latents {
                let (Some((full_i, vis_i)), Some((full_j, vis_j))) = (load(l.i)?, load(l.j)?)
                else {
                    continue;
                };
                let cover = |vis: &[bool], full: &[bool]| {
                    vis.iter().zip(full).filter(|(a, b)| **a && **b).count()
                };
                let j_over_i = cover(&vis_j, &full_i);
                let i_over_j = cover(&vis_i, &full_j);
                if j_over_i == i_over_j {
                    continue;
                }
                let gt_i_occluded = j_over_i > i_over_j;
                let score = if (l.p_occluded - 0.5).abs() < 1e-12 {
                    0.5
                } else if (l.p_occluded > 0.5) == gt_i_occluded {
                    1.0
                } else {
                    0.0
                };
                agree[step].0 += 1;
                agree[step].1 += score;
            }
        }
    }
    out.occlusion_agreement = agree;
    Ok(out)
}
