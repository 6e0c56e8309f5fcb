//! BOP scene files (reference/algorithms.md §7, bop_toolkit `docs/bop_datasets_format.md`):
//! `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json`. Files are in millimetres;
//! the typed values here are in metres.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::pose::{pose_from_mm, pose_mm_from_rowmajor_m, pose_to_mm, PoseMmError};

/// Errors of BOP scene files.
#[derive(Debug, thiserror::Error)]
pub enum SceneFileError {
    /// I/O.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// JSON that is not the BOP layout.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde saw (with line and column).
        source: serde_json::Error,
    },
    /// A field with an invalid value.
    #[error("{path}: image {im_id}: field `{field}`: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The image id key.
        im_id: String,
        /// The field.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A GT instance whose pose fields do not form a pose.
    #[error("{path}: image {im_id}, instance {instance}: {source}")]
    Pose {
        /// The file.
        path: PathBuf,
        /// The image id.
        im_id: u32,
        /// Index of the instance in the image's list.
        instance: usize,
        /// What is wrong with the pose.
        #[source]
        source: PoseMmError,
    },
}

/// One entry of `scene_camera.json` as written (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraEntryMm {
    /// Row-major 3×3 intrinsics.
    #[serde(rename = "cam_K")]
    pub cam_k: Vec<f64>,
    /// Depth in mm = PNG value × depth_scale.
    pub depth_scale: f64,
    /// World-to-camera rotation, row-major (optional).
    #[serde(rename = "cam_R_w2c", default, skip_serializing_if = "Option::is_none")]
    pub cam_r_w2c: Option<Vec<f64>>,
    /// World-to-camera translation, mm (optional).
    #[serde(rename = "cam_t_w2c", default, skip_serializing_if = "Option::is_none")]
    pub cam_t_w2c: Option<Vec<f64>>,
    /// glint extension: row-major 3×3 intrinsics of the depth image when it is not registered
    /// to the colour image (`cam_K` is the colour camera's); absent in plain BOP files.
    #[serde(rename = "depth_cam_K", default, skip_serializing_if = "Option::is_none")]
    pub depth_cam_k: Option<Vec<f64>>,
}

/// One GT instance of `scene_gt.json` as written (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtEntryMm {
    /// Model-to-camera rotation, row-major.
    #[serde(rename = "cam_R_m2c")]
    pub cam_r_m2c: Vec<f64>,
    /// Model-to-camera translation, mm.
    #[serde(rename = "cam_t_m2c")]
    pub cam_t_m2c: Vec<f64>,
    /// Object id.
    pub obj_id: u32,
}

/// One pose estimate of glint's `scene_pose_est.json` (mm): the `scene_gt.json` entry of the
/// estimated pose plus its score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstEntryMm {
    /// The estimated pose and object id, in the `scene_gt.json` layout.
    #[serde(flatten)]
    pub pose: GtEntryMm,
    /// The estimate's score (higher is better).
    pub score: f64,
}

/// One GT-info entry of `scene_gt_info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtInfoEntry {
    /// Bounding box of the whole projected object `[x, y, w, h]`, px.
    pub bbox_obj: [i64; 4],
    /// Bounding box of the visible part, px (−1s when invisible).
    pub bbox_visib: [i64; 4],
    /// Pixels of the whole projected object.
    pub px_count_all: u64,
    /// Of those, pixels with valid depth.
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// Visible fraction.
    pub visib_fract: f64,
}

/// `scene_camera.json`: image id → camera entry.
pub type SceneCamera = BTreeMap<u32, CameraEntryMm>;
/// `scene_gt.json`: image id → instances.
pub type SceneGt = BTreeMap<u32, Vec<GtEntryMm>>;
/// `scene_gt_info.json`: image id → per-instance info.
pub type SceneGtInfo = BTreeMap<u32, Vec<GtInfoEntry>>;
/// `scene_pose_est.json`: image id → pose estimates.
pub type ScenePoseEst = BTreeMap<u32, Vec<EstEntryMm>>;

fn read_json<T: for<'de> Deserialize<'de>>(
    path: &Path,
) -> Result<BTreeMap<String, T>, SceneFileError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| SceneFileError::Io { path: path.to_path_buf(), source })?;
    serde_json::from_str(&text)
        .map_err(|source| SceneFileError::Json { path: path.to_path_buf(), source })
}

/// A scene file's contents (image id → entry, ids as string keys as BOP writes them), pretty
/// JSON: what the `write_scene_*` functions write, for writers that do not go to a file (the
/// HTTP export's archive).
///
/// # Errors
/// Serialization failure (non-string map keys cannot occur here; kept for the serializer).
pub fn scene_json_bytes<T: Serialize>(
    map: &BTreeMap<u32, T>,
) -> Result<Vec<u8>, serde_json::Error> {
    let as_strings: BTreeMap<String, &T> = map.iter().map(|(k, v)| (k.to_string(), v)).collect();
    serde_json::to_vec_pretty(&as_strings)
}

fn write_json<T: Serialize>(path: &Path, map: &BTreeMap<u32, T>) -> Result<(), SceneFileError> {
    let bytes = scene_json_bytes(map)
        .map_err(|source| SceneFileError::Json { path: path.to_path_buf(), source })?;
    std::fs::write(path, bytes)
        .map_err(|source| SceneFileError::Io { path: path.to_path_buf(), source })
}

fn field_err(path: &Path, im_id: &str, field: &str, problem: String) -> SceneFileError {
    SceneFileError::Field {
        path: path.to_path_buf(),
        im_id: im_id.to_string(),
        field: field.to_string(),
        problem,
    }
}

fn keyed<T>(path: &Path, raw: BTreeMap<String, T>) -> Result<BTreeMap<u32, T>, SceneFileError> {
    raw.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>()
                .map(|id| (id, v))
                .map_err(|_| field_err(path, &k, "<key>", format!("`{k}` is not an image id")))
        })
        .collect()
}

fn check_len(path: &Path, im: u32, field: &str, v: &[f64], n: usize) -> Result<(), SceneFileError> {
    if v.len() != n {
        return Err(field_err(
            path,
            &im.to_string(),
            field,
            format!("expected {n} numbers, found {}", v.len()),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(field_err(path, &im.to_string(), field, "non-finite value".into()));
    }
    Ok(())
}

/// Reads and validates `scene_camera.json`.
///
/// # Errors
/// I/O, layout, non-integer keys, wrong lengths, non-positive focal lengths or depth scale.
pub fn read_scene_camera(path: &Path) -> Result<SceneCamera, SceneFileError> {
    let cams = keyed(path, read_json::<CameraEntryMm>(path)?)?;
    for (im, c) in &cams {
        check_len(path, *im, "cam_K", &c.cam_k, 9)?;
        if !(c.cam_k[0] > 0.0 && c.cam_k[4] > 0.0) {
            return Err(field_err(
                path,
                &im.to_string(),
                "cam_K",
                "focal lengths must be positive".into(),
            ));
        }
        if !(c.depth_scale.is_finite() && c.depth_scale > 0.0) {
            return Err(field_err(
                path,
                &im.to_string(),
                "depth_scale",
                format!("{} must be positive", c.depth_scale),
            ));
        }
        if let Some(r) = &c.cam_r_w2c {
            check_len(path, *im, "cam_R_w2c", r, 9)?;
        }
        if let Some(t) = &c.cam_t_w2c {
            check_len(path, *im, "cam_t_w2c", t, 3)?;
        }
        if let Some(k) = &c.depth_cam_k {
            check_len(path, *im, "depth_cam_K", k, 9)?;
        }
    }
    Ok(cams)
}

/// Reads and validates `scene_gt.json`.
///
/// # Errors
/// I/O, layout, wrong lengths, a rotation that is not one.
pub fn read_scene_gt(path: &Path) -> Result<SceneGt, SceneFileError> {
    let gt = keyed(path, read_json::<Vec<GtEntryMm>>(path)?)?;
    for (im, list) in &gt {
        for (instance, g) in list.iter().enumerate() {
            check_len(path, *im, "cam_R_m2c", &g.cam_r_m2c, 9)?;
            check_len(path, *im, "cam_t_m2c", &g.cam_t_m2c, 3)?;
            g.pose().map_err(|source| SceneFileError::Pose {
                path: path.to_path_buf(),
                im_id: *im,
                instance,
                source,
            })?;
        }
    }
    Ok(gt)
}

/// Reads `scene_gt_info.json`.
///
/// # Errors
/// I/O or layout.
pub fn read_scene_gt_info(path: &Path) -> Result<SceneGtInfo, SceneFileError> {
    keyed(path, read_json::<Vec<GtInfoEntry>>(path)?)
}

/// Writes `scene_camera.json`.
///
/// # Errors
/// I/O.
pub fn write_scene_camera(path: &Path, cams: &SceneCamera) -> Result<(), SceneFileError> {
    write_json(path, cams)
}

/// Writes `scene_gt.json`.
///
/// # Errors
/// I/O.
pub fn write_scene_gt(path: &Path, gt: &SceneGt) -> Result<(), SceneFileError> {
    write_json(path, gt)
}

/// Writes `scene_gt_info.json`.
///
/// # Errors
/// I/O.
pub fn write_scene_gt_info(path: &Path, info: &SceneGtInfo) -> Result<(), SceneFileError> {
    write_json(path, info)
}

impl GtEntryMm {
    /// From a pose in metres.
    pub fn from_pose(obj_id: u32, cam_t_obj: &Isometry3<f64>) -> Self {
        let (cam_r_m2c, cam_t_m2c) = pose_to_mm(cam_t_obj);
        Self { cam_r_m2c, cam_t_m2c, obj_id }
    }

    /// From a row-major rotation and a translation in metres (as typed results keep poses).
    pub fn from_rowmajor_m(obj_id: u32, cam_r_obj: &[f64; 9], cam_t_obj_m: &[f64; 3]) -> Self {
        let (cam_r_m2c, cam_t_m2c) = pose_mm_from_rowmajor_m(cam_r_obj, cam_t_obj_m);
        Self { cam_r_m2c, cam_t_m2c, obj_id }
    }

    /// The pose in metres (validated on read, so this re-validates cheaply).
    ///
    /// # Errors
    /// As [`pose_from_mm`].
    pub fn pose(&self) -> Result<Isometry3<f64>, PoseMmError> {
        pose_from_mm(&self.cam_r_m2c, &self.cam_t_m2c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn scene_files_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, 0.02, 0.7),
            UnitQuaternion::from_euler_angles(0.4, -0.3, 2.9),
        );
        let mut gt = SceneGt::new();
        gt.insert(0, vec![GtEntryMm::from_pose(3, &pose)]);
        let p = dir.path().join("scene_gt.json");
        write_scene_gt(&p, &gt).unwrap();
        let back = read_scene_gt(&p).unwrap();
        let q = back[&0][0].pose().unwrap();
        assert!((q.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(q.rotation.angle_to(&pose.rotation) < 1e-9);
        let mut cams = SceneCamera::new();
        cams.insert(
            0,
            CameraEntryMm {
                cam_k: vec![910.0, 0.0, 640.0, 0.0, 910.0, 360.0, 0.0, 0.0, 1.0],
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: None,
                depth_cam_k: None,
            },
        );
        let p = dir.path().join("scene_camera.json");
        write_scene_camera(&p, &cams).unwrap();
        assert_eq!(read_scene_camera(&p).unwrap(), cams);
    }

    #[test]
    fn malformed_files_name_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("scene_camera.json");
        std::fs::write(&p, r#"{"0": {"cam_K": [1,0,0,0,1,0,0,0], "depth_scale": 1}}"#).unwrap();
        let e = read_scene_camera(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_camera.json") && e.contains("cam_K") && e.contains("expected 9"),
            "{e}"
        );
        std::fs::write(&p, r#"{"0": {"cam_K": [1,0,0,0,1,0,0,0,1], "depth_scale": 0}}"#).unwrap();
        assert!(read_scene_camera(&p).unwrap_err().to_string().contains("depth_scale"));
        let p = dir.path().join("scene_gt.json");
        std::fs::write(
            &p,
            r#"{"0": [{"cam_R_m2c": [2,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,500], "obj_id": 1}]}"#,
        )
        .unwrap();
        let e = read_scene_gt(&p).unwrap_err();
        assert!(
            matches!(
                &e,
                SceneFileError::Pose {
                    im_id: 0,
                    instance: 0,
                    source: PoseMmError::NotARotation { .. },
                    ..
                }
            ),
            "{e}"
        );
        let e = e.to_string();
        assert!(e.contains("scene_gt.json") && e.contains("not a rotation"), "{e}");
        std::fs::write(&p, r#"{"0": [{"cam_t_m2c": [0,0,500], "obj_id": 1}]}"#).unwrap();
        let e = read_scene_gt(&p).unwrap_err().to_string();
        assert!(e.contains("cam_R_m2c"), "{e}");
    }
}
