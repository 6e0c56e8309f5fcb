//! Evaluation of a BOP results CSV against a BOP dataset's ground truth (`glint eval`):
//! loads each object's model points (the mesh vertices, as the BOP toolkit uses), its
//! diameter and symmetry flag from `models_info.json`, and runs [`crate::eval::evaluate`] with
//! the visibility rule (`visib_fract` from each scene's `scene_gt_info.json`).
//!
//! A scene without `scene_gt_info.json` is an error, naming the file, unless the minimum
//! visible fraction is 0: then its instances, of unknown visibility, all count (as targets and
//! in recall, and estimates matched to them are never ignored). Scenes with the file keep the
//! rule's 0.1 floor for ignored estimates.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use super::dataset::{BopDataset, BopError, SCENE_GT_INFO};
use crate::eval::matching::MatchingError;
use crate::eval::{evaluate, AddsEvaluator, Estimate, EvalReport, MatchParams, ObjectEval};
use crate::geometry::mesh_io::{load_bop_model, MeshIoError};
use crate::geometry::models_info::MM_PER_M;

/// Errors of dataset evaluation.
#[derive(Debug, thiserror::Error)]
pub enum DatasetEvalError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] BopError),
    /// A model mesh could not be read.
    #[error(transparent)]
    Mesh(#[from] MeshIoError),
    /// An object is in the GT or the results but not in `models_info.json`.
    #[error("obj_id {obj_id} is in the {place} but not in {models_info}")]
    UnknownObject {
        /// The object.
        obj_id: u32,
        /// "ground truth" or "results".
        place: &'static str,
        /// The models_info.json path.
        models_info: String,
    },
    /// The visibility rule needs `visib_fract` but a scene has no `scene_gt_info.json`.
    #[error(
        "{path} is missing: the visibility rule (min visible fraction {min_visib}) needs each \
         instance's visib_fract; regenerate the scene or evaluate with min visible fraction 0 \
         (`--min-visib 0`) to count every instance"
    )]
    NoVisibility {
        /// The missing file.
        path: PathBuf,
        /// The threshold asked for.
        min_visib: f64,
    },
    /// Invalid matching parameters.
    #[error(transparent)]
    Params(MatchingError),
    /// Building the evaluator or matching failed.
    #[error("obj_id {obj_id}: {problem}")]
    Eval {
        /// The object.
        obj_id: u32,
        /// What went wrong.
        problem: String,
    },
}

/// Evaluates `estimates` against the GT of `split` (all splits when `None`).
///
/// # Errors
/// Dataset, model or consistency errors, each naming the file or object.
pub fn evaluate_dataset(
    dataset: &BopDataset,
    split: Option<&str>,
    estimates: &[Estimate],
    params: &MatchParams,
) -> Result<EvalReport, DatasetEvalError> {
    let splits = match split {
        Some(s) => vec![s.to_string()],
        None => dataset.splits()?,
    };
    let mut gt = Vec::new();
    for s in &splits {
        let split_gt = dataset.gt_instances(s)?;
        // Without visibility every instance counts: only asked for with min_visib 0.
        if params.min_visib > 0.0 {
            if let Some(g) = split_gt.iter().find(|g| g.visib_fract.is_none()) {
                return Err(DatasetEvalError::NoVisibility {
                    path: dataset.scene_dir(s, g.scene_id).join(SCENE_GT_INFO),
                    min_visib: params.min_visib,
                });
            }
        }
        gt.extend(split_gt);
    }
    let infos = dataset.models_info()?;
    let info_path = dataset.models_dir().join("models_info.json").display().to_string();
    let mut needed = BTreeSet::new();
    for g in &gt {
        if !infos.contains_key(&g.obj_id) {
            return Err(DatasetEvalError::UnknownObject {
                obj_id: g.obj_id,
                place: "ground truth",
                models_info: info_path,
            });
        }
        needed.insert(g.obj_id);
    }
    for e in estimates {
        if !infos.contains_key(&e.obj_id) {
            return Err(DatasetEvalError::UnknownObject {
                obj_id: e.obj_id,
                place: "results",
                models_info: info_path,
            });
        }
        needed.insert(e.obj_id);
    }
    let mut objects = BTreeMap::new();
    for obj_id in needed {
        let info = &infos[&obj_id];
        let mesh = load_bop_model(&dataset.models_dir().join(format!("obj_{obj_id:06}.ply")))?;
        let evaluator = AddsEvaluator::new(&mesh.vertices)
            .map_err(|e| DatasetEvalError::Eval { obj_id, problem: e.to_string() })?;
        let symmetric =
            !info.symmetries_discrete.is_empty() || !info.symmetries_continuous.is_empty();
        objects.insert(
            obj_id,
            ObjectEval { evaluator, diameter_m: info.diameter / MM_PER_M, symmetric },
        );
    }
    evaluate(estimates, &gt, &objects, params).map_err(|e| match e {
        MatchingError::UnknownObject(obj_id) => {
            DatasetEvalError::Eval { obj_id, problem: "no evaluation model".into() }
        }
        MatchingError::Param { .. } => DatasetEvalError::Params(e),
    })
}
