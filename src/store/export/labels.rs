//! Pseudo-labels of one stored scene (issue 15 items 4 and 5): its pose results as BOP
//! `scene_gt.json` entries, and the sidecar `scene_pseudo_labels.json` that says how far to
//! trust each one (score, uncertainty, who chose the pose, the metric's vote, the robot's
//! grasp outcomes). The same files go into `glint export` folders and the HTTP archive
//! (`GET scenes/{id}/bop`): [`scene_label_files`] is the one serializer of both.
//!
//! # Which poses are labels
//! Every posed object of the results slot is a label in `scene_gt.json` unless it is
//! *withheld*: its latest grasp outcome is a failure, or the results mark it doubtful (a grasp
//! failed near it in an earlier scene) and no later grasp on it succeeded (a success confirms
//! a pose, issue 15 item 4). Withheld poses are listed in the sidecar with the reason; with
//! [`LabelPolicy::include_doubtful`] they are labels too, flagged there. Instances without a
//! pose are listed with MoPR's reason.
//!
//! # Grasp outcome of a pick
//! The robot's feedback (`POST picks/{id}/result`) when given; else a pick reported with
//! `success: false` is a failure; a pick reported as a success without feedback confirms
//! nothing (`success` defaults to true in `POST picks`).
//!
//! # Which instance a pick targeted
//! A pick that names a results instance (`instance` with the position it planned from, or
//! the plain feedback of [`Pick::feedback`]) targets that instance; a pick that gives only a
//! position targets the nearest pose within [`PICK_MATCH_RADIUS_M`]; a simulated pick of a
//! ground-truth index (`instance` with a camera outcome and no position) and anything else is
//! listed as unattributed.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::bop::dataset::SCENE_GT;
use crate::bop::scene::{scene_json_bytes, EstEntryMm, GtEntryMm, SceneGt, ScenePoseEst};
use crate::geometry::models_info::MM_PER_M;
use crate::results::{ObjectPose, PoseResults, PoseSource, UnposedInstance};
use crate::store::{GraspResult, Pick, PickFeedback, SceneId};

/// `format` of the sidecar written by this build; bump on any incompatible change.
pub const PSEUDO_LABEL_FORMAT: &str = "glint.pseudo_labels/1";
/// File name of the sidecar in a scene folder.
pub const PSEUDO_LABELS_FILE: &str = "scene_pseudo_labels.json";
/// File name of glint's pose estimates (every pose with its score, withheld ones too).
pub const SCENE_POSE_EST: &str = "scene_pose_est.json";
/// Image id of the one image of an exported scene (the scene's first frame, the one its
/// results describe).
pub const IMAGE_ID: u32 = 0;
/// A position-only pick targets the nearest pose whose origin is at most this far away,
/// metres: the radius within which the daemon marks a pose doubtful after a failed grasp.
pub const PICK_MATCH_RADIUS_M: f64 = 0.02;

/// Which poses become labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LabelPolicy {
    /// Doubtful and failed-grasp poses are labels too (flagged in the sidecar).
    pub include_doubtful: bool,
}

/// The stored scene a sidecar describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SceneMeta {
    /// The store's id of the scene.
    pub id: SceneId,
    /// Its capture time, ms since the Unix epoch.
    pub captured_unix_ms: u64,
}

/// Why a posed object is not a label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WithheldReason {
    /// The latest grasp on it failed.
    FailedGrasp,
    /// The results mark it doubtful and no grasp on it succeeded since.
    Doubtful,
}

/// Why a pick is attributed to no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnattributedReason {
    /// The scene has no results.
    NoResults,
    /// It names an instance the results do not have.
    UnknownInstance,
    /// A simulated pick of a ground-truth index, not of a pose.
    SimGroundTruthIndex,
    /// No pose within [`PICK_MATCH_RADIUS_M`] of its position.
    NoPoseNear,
    /// It names neither an instance nor a position.
    NoTarget,
}

/// Spread of a pose, in the units of the BOP files beside it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UncertaintyMm {
    /// RMS σ of the rotation, radians.
    pub rotation_sigma_rad: f64,
    /// RMS σ of the translation, millimetres.
    pub translation_sigma_mm: f64,
}

/// The perceptual metric's vote among an object's candidates (paper §III-C), when it ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct VoteSummary {
    /// Candidates that got votes.
    pub candidates_voted: usize,
    /// All votes cast for the object.
    pub total_votes: u32,
    /// Votes of the best-voted candidate (the winner).
    pub winner_votes: u32,
}

/// One pick on the scene, as a weak label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickLabel {
    /// Its index in the scene's picks (the API's pick id is `SCENE-INDEX`).
    pub pick_index: usize,
    /// When it was reported, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// The `success` flag of the report.
    pub reported_success: bool,
    /// The robot's feedback, once given.
    pub feedback: Option<PickFeedback>,
    /// The outcome it counts as (module docs); `None` confirms nothing.
    pub grasp: Option<GraspResult>,
    /// Why it targets no pose (only in `unattributed_picks`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unattributed: Option<UnattributedReason>,
}

/// What the sidecar says about one posed object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelInfo {
    /// Index of its entry in the image's `scene_gt.json` list; `None` when withheld.
    pub gt_index: Option<usize>,
    /// Its index in the results (the `instance` of picks and `next-pick`).
    pub instance: usize,
    /// BOP object id.
    pub obj_id: u32,
    /// The pose's score in `[0, 1]`.
    pub score: f64,
    /// Spread of the estimate, when known.
    pub uncertainty: Option<UncertaintyMm>,
    /// Who chose the pose: `mopr` (best Ẽ), `mopr_metric` (the metric's vote), ….
    pub source: PoseSource,
    /// The metric's vote, when it ran.
    pub vote: Option<VoteSummary>,
    /// Size of the final candidate set {T} kept with the pose.
    pub candidates: usize,
    /// Best Ẽ among the candidates, when kept.
    pub best_candidate_elbo: Option<f64>,
    /// Estimated visible fraction, when known.
    pub visib_fract: Option<f64>,
    /// The part is symmetric: the rotation is one representative.
    pub symmetric: bool,
    /// The input mask the pose explains, when known.
    pub mask_id: Option<u32>,
    /// The results mark the pose doubtful.
    pub doubtful: bool,
    /// Why it is not in `scene_gt.json`; with `include_doubtful`, why it would not be.
    pub withheld: Option<WithheldReason>,
    /// The outcome of the latest pick on it that has one (module docs).
    pub grasp: Option<GraspResult>,
    /// Picks that targeted it, in report order.
    pub picks: Vec<PickLabel>,
}

/// The sidecar entry of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageLabels {
    /// Whether the scene's results slot is filled.
    pub has_results: bool,
    /// The labels of `scene_gt.json`, in its order (`labels[i]` describes entry `i`).
    pub labels: Vec<LabelInfo>,
    /// Posed objects kept out of `scene_gt.json`.
    pub withheld: Vec<LabelInfo>,
    /// Input instances without a pose, with the reason.
    pub unposed: Vec<UnposedInstance>,
    /// Picks on the scene that target no pose.
    pub unattributed_picks: Vec<PickLabel>,
}

/// `scene_pseudo_labels.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PseudoLabelSidecar {
    /// [`PSEUDO_LABEL_FORMAT`].
    pub format: String,
    /// The store's id of the scene.
    pub store_scene_id: SceneId,
    /// Capture time, ms since the Unix epoch.
    pub captured_unix_ms: u64,
    /// The policy the labels were chosen with.
    pub policy: LabelPolicy,
    /// Image id (as a string key, like BOP's files) → its labels.
    pub images: BTreeMap<String, ImageLabels>,
}

/// Pseudo-labels of one image: the `scene_gt.json` list and the sidecar entry.
#[derive(Debug, Clone, PartialEq)]
pub struct PseudoLabels {
    /// `scene_gt.json` entries (mm).
    pub gt: Vec<GtEntryMm>,
    /// The sidecar entry; `image.labels[i]` describes `gt[i]`.
    pub image: ImageLabels,
}

/// The outcome a pick counts as (module docs).
fn grasp_of(p: &Pick) -> Option<GraspResult> {
    match &p.feedback {
        Some(f) => Some(f.result),
        None => (!p.success).then_some(GraspResult::Failure),
    }
}

/// The results instance pick `p` targeted, or why none.
fn target_of(p: &Pick, results: Option<&PoseResults>) -> Result<usize, UnattributedReason> {
    let results = results.ok_or(UnattributedReason::NoResults)?;
    match (p.instance, p.cam_t_obj_m) {
        (Some(_), None) if p.outcome.is_some() => Err(UnattributedReason::SimGroundTruthIndex),
        (Some(i), _) => {
            let i = i as usize;
            if i < results.objects.len() {
                Ok(i)
            } else {
                Err(UnattributedReason::UnknownInstance)
            }
        }
        (None, Some(at)) => results
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| (i, (Vector3::from(at) - Vector3::from(o.cam_t_obj_m)).norm()))
            .filter(|&(_, d_m)| d_m <= PICK_MATCH_RADIUS_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
            .ok_or(UnattributedReason::NoPoseNear),
        (None, None) => Err(UnattributedReason::NoTarget),
    }
}

fn vote_of(o: &ObjectPose) -> Option<VoteSummary> {
    let votes: Vec<u32> = o.candidates.iter().filter_map(|c| c.votes).collect();
    if votes.is_empty() {
        return None;
    }
    Some(VoteSummary {
        candidates_voted: votes.iter().filter(|&&v| v > 0).count(),
        total_votes: votes.iter().sum(),
        winner_votes: votes.iter().copied().max().unwrap_or(0),
    })
}

fn info_of(instance: usize, o: &ObjectPose, doubtful: bool, picks: Vec<PickLabel>) -> LabelInfo {
    // Picks are in report order: the last one with an outcome is the latest word.
    let grasp = picks.iter().rev().find_map(|p| p.grasp);
    let withheld = match grasp {
        Some(GraspResult::Failure) => Some(WithheldReason::FailedGrasp),
        Some(GraspResult::Success) => None,
        None => doubtful.then_some(WithheldReason::Doubtful),
    };
    LabelInfo {
        gt_index: None,
        instance,
        obj_id: o.obj_id,
        score: o.score,
        uncertainty: o.uncertainty.map(|u| UncertaintyMm {
            rotation_sigma_rad: u.rotation_sigma_rad,
            translation_sigma_mm: u.translation_sigma_m * MM_PER_M,
        }),
        source: o.source,
        vote: vote_of(o),
        candidates: o.candidates.len(),
        best_candidate_elbo: o.candidates.iter().map(|c| c.elbo).reduce(f64::max),
        visib_fract: o.visib_fract,
        symmetric: o.symmetric,
        mask_id: o.mask_id,
        doubtful,
        withheld,
        grasp,
        picks,
    }
}

/// The pseudo-labels of a scene with `results` (if any) and `picks` (the scene's picks, in
/// report order), under `policy`.
pub fn pseudo_labels(
    results: Option<&PoseResults>,
    picks: &[Pick],
    policy: &LabelPolicy,
) -> PseudoLabels {
    let n = results.map_or(0, |r| r.objects.len());
    let mut per_instance: Vec<Vec<PickLabel>> = vec![Vec::new(); n];
    let mut unattributed_picks = Vec::new();
    for (pick_index, p) in picks.iter().enumerate() {
        let mut label = PickLabel {
            pick_index,
            time_unix_ms: p.time_unix_ms,
            reported_success: p.success,
            feedback: p.feedback.clone(),
            grasp: grasp_of(p),
            unattributed: None,
        };
        match target_of(p, results) {
            Ok(i) => per_instance[i].push(label),
            Err(reason) => {
                label.unattributed = Some(reason);
                unattributed_picks.push(label);
            }
        }
    }
    let mut gt = Vec::new();
    let mut image = ImageLabels {
        has_results: results.is_some(),
        labels: Vec::new(),
        withheld: Vec::new(),
        unposed: results.map(|r| r.unposed.clone()).unwrap_or_default(),
        unattributed_picks,
    };
    if let Some(r) = results {
        for ((i, o), picks) in r.objects.iter().enumerate().zip(per_instance) {
            let doubtful = r.doubtful.iter().any(|&d| d as usize == i);
            let mut info = info_of(i, o, doubtful, picks);
            if info.withheld.is_none() || policy.include_doubtful {
                info.gt_index = Some(gt.len());
                gt.push(GtEntryMm::from_rowmajor_m(o.obj_id, &o.cam_r_obj, &o.cam_t_obj_m));
                image.labels.push(info);
            } else {
                image.withheld.push(info);
            }
        }
    }
    PseudoLabels { gt, image }
}

/// The label files of a scene folder, in the order they are written: `scene_gt.json`, the
/// sidecar, and `scene_pose_est.json` (every pose with its score) when the results slot is
/// filled. The one serializer of the pseudo-labels for both the export folder and the HTTP
/// archive.
///
/// # Errors
/// JSON encoding (a non-finite score or pose).
pub fn scene_label_files(
    scene: SceneMeta,
    results: Option<&PoseResults>,
    picks: &[Pick],
    policy: &LabelPolicy,
) -> Result<Vec<(&'static str, Vec<u8>)>, serde_json::Error> {
    let PseudoLabels { gt, image } = pseudo_labels(results, picks, policy);
    let sidecar = PseudoLabelSidecar {
        format: PSEUDO_LABEL_FORMAT.to_string(),
        store_scene_id: scene.id,
        captured_unix_ms: scene.captured_unix_ms,
        policy: *policy,
        images: BTreeMap::from([(IMAGE_ID.to_string(), image)]),
    };
    let mut files = vec![
        (SCENE_GT, scene_json_bytes(&SceneGt::from([(IMAGE_ID, gt)]))?),
        (PSEUDO_LABELS_FILE, serde_json::to_vec_pretty(&sidecar)?),
    ];
    if let Some(r) = results {
        let est: Vec<EstEntryMm> = r
            .objects
            .iter()
            .map(|o| EstEntryMm {
                pose: GtEntryMm::from_rowmajor_m(o.obj_id, &o.cam_r_obj, &o.cam_t_obj_m),
                score: o.score,
            })
            .collect();
        files.push((SCENE_POSE_EST, scene_json_bytes(&ScenePoseEst::from([(IMAGE_ID, est)]))?));
    }
    Ok(files)
}
