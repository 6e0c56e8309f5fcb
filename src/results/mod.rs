//! Typed pose results (DESIGN §2 `results/`): what MoPR and the perceptual metric produce for
//! one image and what the store keeps in a scene's results slot: per instance the best pose
//! T' with its score and uncertainty (the spread of the fitted SaL-BGMM, paper §III-B-2), the
//! final candidate set {T} with its Ẽ values (the metric votes among them, §III-C), the
//! reason for every instance without a pose, and diagnostics (timings per stage, p(u)).
//!
//! This is a domain type: it knows nothing of HTTP or sled. The server serializes it as is;
//! the store keeps it as JSON through [`PoseResults::to_json`] / [`PoseResults::from_json`],
//! which read every earlier schema ([`POSE_RESULTS_SCHEMA`] history below).
//!
//! # Schema history
//! - 1 (`server::repo`, before MoPR): `{schema_version, objects: [{obj_id, cam_r_obj,
//!   cam_t_obj_m, score, symmetric?, visib_fract?, source}]}`.
//! - 2: adds per object `uncertainty`, `mask_id`, `candidates`, `vote`; per scene `unposed`
//!   and `diagnostics`. A schema-1 record reads as schema 2 with those empty.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Version of the [`PoseResults`] schema written by this build.
pub const POSE_RESULTS_SCHEMA: u32 = 2;

/// Oldest schema [`PoseResults::from_json`] still reads.
pub const OLDEST_READABLE_SCHEMA: u32 = 1;

/// Errors reading or writing results.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// The record is not valid JSON of any known schema.
    #[error("pose results (schema {schema}): {source}")]
    Decode {
        /// The schema the record claims.
        schema: u32,
        /// What serde found wrong.
        #[source]
        source: serde_json::Error,
    },
    /// The record has no `schema_version` number.
    #[error("pose results record has no schema_version")]
    MissingSchema,
    /// The record was written by a newer glint.
    #[error(
        "pose results schema {found} is newer than this build's {POSE_RESULTS_SCHEMA}; \
         upgrade glint to read it"
    )]
    NewerSchema {
        /// The schema found.
        found: u32,
    },
    /// The record is older than the oldest readable schema.
    #[error(
        "pose results schema {found} is older than {OLDEST_READABLE_SCHEMA}, the oldest readable"
    )]
    OlderSchema {
        /// The schema found.
        found: u32,
    },
    /// Encoding failed (only for non-finite numbers, which JSON cannot carry).
    #[error("encoding pose results: {0}")]
    Encode(#[source] serde_json::Error),
}

/// Who produced a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// MoPR (paper §III-B, Algorithm 1): T' = the candidate with the best Ẽ.
    Mopr,
    /// MoPR's candidates, chosen by the learned perceptual metric's sliding-window vote
    /// (paper §III-C).
    MoprMetric,
    /// LINE-2D + ICP, no reasoning (baseline).
    Line2dIcp,
    /// Ground truth of a simulated scene (evaluation only).
    GroundTruth,
    /// Written by another system through the repository.
    External,
}

/// Spread of the pose estimate: the SaL-BGMM component the pose lies in (paper Eq. 6–11),
/// as one standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseUncertainty {
    /// Root-mean-square σ of the rotation component in its tangent space, radians
    /// (`sqrt(trace(Σ_R)/3)`).
    pub rotation_sigma_rad: f64,
    /// Root-mean-square σ of the translation component, metres (`sqrt(trace(Σ_t)/3)`).
    pub translation_sigma_m: f64,
}

impl PoseUncertainty {
    /// From the two 3×3 covariances (rad², m²).
    pub fn from_covariances(rotation: &Matrix3<f64>, translation: &Matrix3<f64>) -> Self {
        let rms = |m: &Matrix3<f64>| (m.trace().max(0.0) / 3.0).sqrt();
        Self { rotation_sigma_rad: rms(rotation), translation_sigma_m: rms(translation) }
    }
}

/// A pose as stored: row-major rotation and translation in metres (the BOP layout, in metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StoredPose {
    /// Rotation model → camera, row-major 3×3.
    pub cam_r_obj: [f64; 9],
    /// Translation model → camera, metres.
    pub cam_t_obj_m: [f64; 3],
}

impl StoredPose {
    /// From an isometry.
    pub fn from_isometry(cam_t_obj: &Isometry3<f64>) -> Self {
        let r = cam_t_obj.rotation.to_rotation_matrix();
        let m = r.matrix();
        let mut cam_r_obj = [0.0; 9];
        for (i, v) in cam_r_obj.iter_mut().enumerate() {
            *v = m[(i / 3, i % 3)];
        }
        let t = cam_t_obj.translation.vector;
        Self { cam_r_obj, cam_t_obj_m: [t.x, t.y, t.z] }
    }

    /// As an isometry (the rotation re-orthonormalized, so rounded records stay rigid).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let m = Matrix3::from_row_slice(&self.cam_r_obj);
        let r = Rotation3::from_matrix(&m);
        let t = Vector3::from(self.cam_t_obj_m);
        Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r))
    }
}

/// One candidate of an instance's final set {T} (Algorithm 1, last CEM round).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// The candidate pose.
    #[serde(flatten)]
    pub pose: StoredPose,
    /// Its softened ELBO Ẽ (paper Eq. 15; higher is better), with the other instances at
    /// their final T'.
    pub elbo: f64,
    /// Votes from the perceptual metric's sliding windows (paper §III-C), when it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub votes: Option<u32>,
}

/// One estimated object pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPose {
    /// BOP object id.
    pub obj_id: u32,
    /// Rotation model → camera, row-major 3×3.
    pub cam_r_obj: [f64; 9],
    /// Translation model → camera, metres.
    pub cam_t_obj_m: [f64; 3],
    /// Confidence in `[0, 1]` (higher is better); orders poses by reliability.
    pub score: f64,
    /// The part has symmetries: `cam_r_obj` is one representative of its equivalence class
    /// (compare with ADD-S; a grasp must be valid for every representative).
    #[serde(default)]
    pub symmetric: bool,
    /// Estimated visible fraction of the object in `[0, 1]`, when the estimator gives one
    /// (occluded parts are poor picks).
    #[serde(default)]
    pub visib_fract: Option<f64>,
    /// Who produced the pose.
    pub source: PoseSource,
    /// Spread of the estimate (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<PoseUncertainty>,
    /// The input instance mask this pose explains (its id in the mask map), when known
    /// (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_id: Option<u32>,
    /// The final candidate set {T} with Ẽ (schema 2); empty when not kept.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<Candidate>,
}

impl ObjectPose {
    /// A pose with no uncertainty, mask or candidates.
    pub fn new(obj_id: u32, cam_t_obj: &Isometry3<f64>, score: f64, source: PoseSource) -> Self {
        let p = StoredPose::from_isometry(cam_t_obj);
        Self {
            obj_id,
            cam_r_obj: p.cam_r_obj,
            cam_t_obj_m: p.cam_t_obj_m,
            score,
            symmetric: false,
            visib_fract: None,
            source,
            uncertainty: None,
            mask_id: None,
            candidates: Vec::new(),
        }
    }

    /// The pose as an isometry.
    pub fn cam_t_obj(&self) -> Isometry3<f64> {
        StoredPose { cam_r_obj: self.cam_r_obj, cam_t_obj_m: self.cam_t_obj_m }.to_isometry()
    }
}

/// Why an input instance got no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoPoseReason {
    /// The mask is smaller than the smallest instance the matcher can use.
    MaskTooSmall,
    /// Too few valid depth pixels inside the mask for the depth constraint and ICP.
    NoValidDepth,
    /// LINE-2D found no hypothesis above its threshold.
    NoHypothesis,
    /// Every candidate failed the collision or depth threshold (Algorithm 1).
    AllCandidatesRejected,
    /// The pose was found but scored below the configured minimum.
    LowScore,
}

/// An input instance without a pose, with the reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnposedInstance {
    /// Its id in the mask map.
    pub mask_id: u32,
    /// Why.
    pub reason: NoPoseReason,
    /// Human-readable detail (counts, thresholds).
    #[serde(default)]
    pub detail: String,
}

/// Wall time of one stage, summed over the image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    /// Stage name (`hypotheses`, `icp`, `render`, `collision`, `depth`, `boundary`,
    /// `salbgmm`, …).
    pub stage: String,
    /// Seconds (CPU-summed over worker threads for parallel stages).
    pub seconds: f64,
}

/// How the result was reasoned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ReasoningMode {
    /// Every instance from scratch.
    #[default]
    Full,
    /// From the previous frame's result, re-reasoning only what changed (DESIGN §5.5).
    Incremental,
    /// Incremental was asked for but fell back to a full run (the reason is in
    /// [`ReasoningDiagnostics::note`]).
    IncrementalFallback,
}

/// Estimated occlusion latent of one neighbouring pair (paper Eq. 13).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OcclusionLatent {
    /// Mask id of object i.
    pub i: u32,
    /// Mask id of object j.
    pub j: u32,
    /// p(u_ij = 1): probability that i is occluded by j at their overlapping boundary.
    pub p_occluded: f64,
}

/// Diagnostics of one reasoning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ReasoningDiagnostics {
    /// Full or incremental.
    #[serde(default)]
    pub mode: ReasoningMode,
    /// Wall time of the whole image, seconds.
    pub total_seconds: f64,
    /// Per-stage times.
    #[serde(default)]
    pub stages: Vec<StageTiming>,
    /// Outer iterations (N of Algorithm 1) run.
    #[serde(default)]
    pub outer_iterations: u32,
    /// Final p(u) of every neighbouring pair.
    #[serde(default)]
    pub occlusion: Vec<OcclusionLatent>,
    /// Free-text note (e.g. why an incremental run fell back).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub note: String,
    /// What an incremental run found changed since the previous frame (absent for full runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub changes: Option<ChangeCounts>,
}

/// Instances of an incremental run by what happened to them (DESIGN §5.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ChangeCounts {
    /// Unchanged and away from any change: the previous result kept untouched.
    pub kept: u32,
    /// Unchanged in place but next to a change, or reshaped without moving: re-reasoned from
    /// the previous candidates.
    pub refined: u32,
    /// Moved: re-localised (LINE-2D afresh), warm-started from the previous pose.
    pub relocalized: u32,
    /// No previous instance: reasoned from scratch.
    pub new: u32,
    /// Previous instances with no counterpart (the picked part, or merged masks).
    pub removed: u32,
    /// Of `refined`: unchanged instances the previous frame could not pose, tried again.
    #[serde(default)]
    pub retried: u32,
    /// Of `refined`: unchanged instances whose previous pose scored below the keep score,
    /// re-scored.
    #[serde(default)]
    pub rescored: u32,
    /// Refinements that kept no candidate and escalated to LINE-2D and the full CEM.
    #[serde(default)]
    pub escalated: u32,
}

/// The pose-results slot of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseResults {
    /// [`POSE_RESULTS_SCHEMA`] at write time.
    pub schema_version: u32,
    /// Estimated poses; the index is the instance number picks refer to.
    pub objects: Vec<ObjectPose>,
    /// Input instances without a pose (schema 2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unposed: Vec<UnposedInstance>,
    /// How the poses were found (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<ReasoningDiagnostics>,
    /// Instances (indices into `objects`) whose pose is doubtful: a grasp failed on the part
    /// there in the previous scene, so the next-pick policy does not offer them again until
    /// they are re-reasoned from a new view (issue 15 item 4; schema 2, optional).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub doubtful: Vec<u32>,
}

impl PoseResults {
    /// Results of the current schema with no unposed instances and no diagnostics.
    pub fn new(objects: Vec<ObjectPose>) -> Self {
        Self {
            schema_version: POSE_RESULTS_SCHEMA,
            objects,
            unposed: Vec::new(),
            diagnostics: None,
            doubtful: Vec::new(),
        }
    }

    /// Serializes in the current schema.
    ///
    /// # Errors
    /// [`ResultsError::Encode`] for non-finite numbers.
    pub fn to_json(&self) -> Result<serde_json::Value, ResultsError> {
        let mut v = self.clone();
        v.schema_version = POSE_RESULTS_SCHEMA;
        serde_json::to_value(&v).map_err(ResultsError::Encode)
    }

    /// Reads a record of any schema from [`OLDEST_READABLE_SCHEMA`] to
    /// [`POSE_RESULTS_SCHEMA`] and returns it in the current one.
    ///
    /// # Errors
    /// A missing, older or newer schema number; fields that do not decode.
    pub fn from_json(value: &serde_json::Value) -> Result<Self, ResultsError> {
        let schema = value
            .get("schema_version")
            .and_then(serde_json::Value::as_u64)
            .ok_or(ResultsError::MissingSchema)?;
        let schema =
            u32::try_from(schema).map_err(|_| ResultsError::NewerSchema { found: u32::MAX })?;
        if schema > POSE_RESULTS_SCHEMA {
            return Err(ResultsError::NewerSchema { found: schema });
        }
        if schema < OLDEST_READABLE_SCHEMA {
            return Err(ResultsError::OlderSchema { found: schema });
        }
        // Schema 1 is schema 2 without the optional fields, which all default.
        let mut r: PoseResults = serde_json::from_value(value.clone())
            .map_err(|source| ResultsError::Decode { schema, source })?;
        r.schema_version = POSE_RESULTS_SCHEMA;
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A record exactly as schema 1 (`server::repo::PoseResults` before MoPR) wrote it.
    const SCHEMA_1_RECORD: &str = r#"{"schema_version":1,"objects":[{"obj_id":3,
        "cam_r_obj":[1.0,0.0,0.0,0.0,1.0,0.0,0.0,0.0,1.0],"cam_t_obj_m":[0.01,-0.02,0.6],
        "score":0.8,"symmetric":true,"visib_fract":0.9,"source":"mopr"},
        {"obj_id":3,"cam_r_obj":[0.0,-1.0,0.0,1.0,0.0,0.0,0.0,0.0,1.0],
        "cam_t_obj_m":[0.1,0.0,0.7],"score":0.5,"source":"external"}]}"#;

    #[test]
    fn reads_a_schema_1_record() {
        let v: serde_json::Value = serde_json::from_str(SCHEMA_1_RECORD).unwrap();
        let r = PoseResults::from_json(&v).unwrap();
        assert_eq!(r.schema_version, POSE_RESULTS_SCHEMA);
        assert_eq!(r.objects.len(), 2);
        assert!(r.objects[0].symmetric);
        assert_eq!(r.objects[0].visib_fract, Some(0.9));
        assert!(!r.objects[1].symmetric);
        assert_eq!(r.objects[1].uncertainty, None);
        assert!(r.objects[1].candidates.is_empty());
        assert!(r.unposed.is_empty() && r.diagnostics.is_none());
        let t = r.objects[1].cam_t_obj();
        let x = t * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((x - nalgebra::Point3::new(0.1, 1.0, 0.7)).norm() < 1e-12);
    }

    #[test]
    fn schema_2_round_trips_and_refuses_newer_or_missing_schemas() {
        let pose = Isometry3::new(Vector3::new(0.01, 0.02, 0.5), Vector3::new(0.3, -0.2, 1.0));
        let mut o = ObjectPose::new(7, &pose, 0.9, PoseSource::Mopr);
        o.uncertainty =
            Some(PoseUncertainty { rotation_sigma_rad: 0.02, translation_sigma_m: 1e-3 });
        o.mask_id = Some(4);
        o.candidates =
            vec![Candidate { pose: StoredPose::from_isometry(&pose), elbo: -1.5, votes: Some(3) }];
        let mut r = PoseResults::new(vec![o]);
        r.unposed.push(UnposedInstance {
            mask_id: 2,
            reason: NoPoseReason::NoValidDepth,
            detail: "12 valid pixels".into(),
        });
        r.diagnostics = Some(ReasoningDiagnostics {
            total_seconds: 1.5,
            stages: vec![StageTiming { stage: "icp".into(), seconds: 0.4 }],
            outer_iterations: 5,
            occlusion: vec![OcclusionLatent { i: 4, j: 2, p_occluded: 0.8 }],
            ..Default::default()
        });
        let v = r.to_json().unwrap();
        assert_eq!(v["schema_version"], 2);
        assert_eq!(PoseResults::from_json(&v).unwrap(), r);
        let back = r.objects[0].cam_t_obj();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-9);

        let mut newer = v.clone();
        newer["schema_version"] = 3.into();
        assert!(matches!(
            PoseResults::from_json(&newer),
            Err(ResultsError::NewerSchema { found: 3 })
        ));
        let mut none = v;
        none.as_object_mut().unwrap().remove("schema_version");
        assert!(matches!(PoseResults::from_json(&none), Err(ResultsError::MissingSchema)));
        let bad = serde_json::json!({"schema_version": 1, "objects": [{"obj_id": "x"}]});
        assert!(matches!(
            PoseResults::from_json(&bad),
            Err(ResultsError::Decode { schema: 1, .. })
        ));
    }

    #[test]
    fn uncertainty_is_the_rms_sigma() {
        let u = PoseUncertainty::from_covariances(
            &Matrix3::from_diagonal(&Vector3::new(1e-4, 4e-4, 4e-4)),
            &Matrix3::from_diagonal(&Vector3::new(3e-6, 3e-6, 3e-6)),
        );
        assert!((u.rotation_sigma_rad - 0.01732).abs() < 1e-4);
        assert!((u.translation_sigma_m - 3e-6f64.sqrt()).abs() < 1e-12);
    }
}
