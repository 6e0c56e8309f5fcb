//! A BOP dataset folder: `models/` (`models_info.json`, `obj_XXXXXX.ply`) and split folders
//! `{split}/{scene:06d}/` with `scene_camera.json`, `scene_gt.json`, optional
//! `scene_gt_info.json`, `rgb/` (or `gray/`), `depth/`, `mask_visib/` and glint's extras
//! `depth_hc/` and `mask_pred/`. Real BOP datasets (with optional files absent) read too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::scene::{
    read_scene_camera, read_scene_gt, read_scene_gt_info, SceneCamera, SceneFileError, SceneGt,
    SceneGtInfo,
};
use crate::eval::GtInstance;
use crate::geometry::models_info::{read_models_info, ModelsInfoError, ModelsInfoMm};

/// File name of the camera file in a scene folder.
pub const SCENE_CAMERA: &str = "scene_camera.json";
/// File name of the GT file in a scene folder.
pub const SCENE_GT: &str = "scene_gt.json";
/// File name of the GT info file in a scene folder.
pub const SCENE_GT_INFO: &str = "scene_gt_info.json";

/// Errors opening or reading a BOP dataset.
#[derive(Debug, thiserror::Error)]
pub enum BopError {
    /// The dataset root, a split or a scene folder is missing.
    #[error("{path}: {problem}")]
    Missing {
        /// The missing path.
        path: PathBuf,
        /// What was expected there.
        problem: String,
    },
    /// Listing a directory failed.
    #[error("{path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A scene file is malformed.
    #[error(transparent)]
    Scene(#[from] SceneFileError),
    /// `models_info.json` is malformed.
    #[error(transparent)]
    ModelsInfo(#[from] ModelsInfoError),
    /// `scene_gt_info.json` lists another number of instances than `scene_gt.json`.
    #[error(
        "{path}: image {im_id} has {gt} instances in {SCENE_GT} but {info} in {SCENE_GT_INFO}"
    )]
    GtInfoMismatch {
        /// The scene folder.
        path: PathBuf,
        /// The image id.
        im_id: u32,
        /// Instances in `scene_gt.json`.
        gt: usize,
        /// Entries in `scene_gt_info.json`.
        info: usize,
    },
    /// `scene_gt.json` and `scene_camera.json` disagree.
    #[error("{path}: image {im_id} has ground truth but no camera entry in {SCENE_CAMERA}")]
    Inconsistent {
        /// The scene folder.
        path: PathBuf,
        /// The image id.
        im_id: u32,
    },
}

/// The annotation files of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct BopScene {
    /// The scene folder.
    pub dir: PathBuf,
    /// Scene id.
    pub scene_id: u32,
    /// `scene_camera.json`.
    pub camera: SceneCamera,
    /// `scene_gt.json` (empty if the scene has no GT, as in BOP test splits).
    pub gt: SceneGt,
    /// `scene_gt_info.json` if present.
    pub gt_info: Option<SceneGtInfo>,
}

impl BopScene {
    /// Image ids, ascending.
    pub fn image_ids(&self) -> Vec<u32> {
        self.camera.keys().copied().collect()
    }

    /// Path of the RGB image (`rgb/` PNG or JPEG, else `gray/`), if present.
    pub fn rgb_path(&self, im_id: u32) -> Option<PathBuf> {
        ["rgb", "gray"].iter().flat_map(|d| ["png", "jpg"].map(|e| (d, e))).find_map(|(d, e)| {
            let p = self.dir.join(d).join(format!("{im_id:06}.{e}"));
            p.exists().then_some(p)
        })
    }

    /// Path of the depth PNG in sub-folder `kind` (`depth` for the camera's, `depth_hc` for
    /// glint's dense simulated depth).
    pub fn depth_path(&self, kind: &str, im_id: u32) -> PathBuf {
        self.dir.join(kind).join(format!("{im_id:06}.png"))
    }

    /// Path of the mask of GT instance `gt_index` in sub-folder `kind` (`mask_visib`,
    /// `mask`, `mask_pred`).
    pub fn mask_path(&self, kind: &str, im_id: u32, gt_index: usize) -> PathBuf {
        self.dir.join(kind).join(format!("{im_id:06}_{gt_index:06}.png"))
    }
}

/// A BOP dataset root.
#[derive(Debug, Clone)]
pub struct BopDataset {
    root: PathBuf,
}

fn list_dir(path: &Path) -> Result<Vec<PathBuf>, BopError> {
    let rd = std::fs::read_dir(path)
        .map_err(|source| BopError::Io { path: path.to_path_buf(), source })?;
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|source| BopError::Io { path: path.to_path_buf(), source })?;
        out.push(entry.path());
    }
    out.sort();
    Ok(out)
}

impl BopDataset {
    /// Opens a dataset root (must be a directory).
    ///
    /// # Errors
    /// [`BopError::Missing`] when the root is not a directory.
    pub fn open(root: &Path) -> Result<Self, BopError> {
        if !root.is_dir() {
            return Err(BopError::Missing {
                path: root.to_path_buf(),
                problem: "not a BOP dataset directory".into(),
            });
        }
        Ok(Self { root: root.to_path_buf() })
    }

    /// The root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `models/` (or `models_eval/` when only that exists).
    pub fn models_dir(&self) -> PathBuf {
        let m = self.root.join("models");
        let eval = self.root.join("models_eval");
        if !m.exists() && eval.exists() {
            eval
        } else {
            m
        }
    }

    /// Reads `models/models_info.json`.
    ///
    /// # Errors
    /// Missing or malformed file.
    pub fn models_info(&self) -> Result<ModelsInfoMm, BopError> {
        Ok(read_models_info(&self.models_dir().join("models_info.json"))?)
    }

    /// Split folders: directories that contain at least one scene folder (6-digit name).
    ///
    /// # Errors
    /// Listing failure.
    pub fn splits(&self) -> Result<Vec<String>, BopError> {
        let mut out = Vec::new();
        for p in list_dir(&self.root)? {
            if !p.is_dir() {
                continue;
            }
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
            if name.starts_with("models") {
                continue;
            }
            if !self.scene_ids(&name)?.is_empty() {
                out.push(name);
            }
        }
        Ok(out)
    }

    /// Scene ids of a split (folders named by an integer).
    ///
    /// # Errors
    /// Listing failure or a missing split.
    pub fn scene_ids(&self, split: &str) -> Result<Vec<u32>, BopError> {
        let dir = self.root.join(split);
        if !dir.is_dir() {
            return Err(BopError::Missing { path: dir, problem: "split folder not found".into() });
        }
        let mut ids: Vec<u32> = list_dir(&dir)?
            .into_iter()
            .filter(|p| p.is_dir())
            .filter_map(|p| p.file_name().and_then(|n| n.to_str()).and_then(|n| n.parse().ok()))
            .collect();
        ids.sort_unstable();
        Ok(ids)
    }

    /// The folder of a scene.
    pub fn scene_dir(&self, split: &str, scene_id: u32) -> PathBuf {
        self.root.join(split).join(format!("{scene_id:06}"))
    }

    /// Reads one scene's annotation files (`scene_gt.json` and `scene_gt_info.json` optional).
    ///
    /// # Errors
    /// A missing scene folder or `scene_camera.json`, a malformed file (naming file and field),
    /// or GT for an image without a camera entry.
    pub fn load_scene(&self, split: &str, scene_id: u32) -> Result<BopScene, BopError> {
        let dir = self.scene_dir(split, scene_id);
        let cam_path = dir.join(SCENE_CAMERA);
        if !cam_path.is_file() {
            return Err(BopError::Missing {
                path: cam_path,
                problem: "scene camera file not found".into(),
            });
        }
        let camera = read_scene_camera(&cam_path)?;
        let gt_path = dir.join(SCENE_GT);
        let gt = if gt_path.is_file() { read_scene_gt(&gt_path)? } else { SceneGt::new() };
        let info_path = dir.join(SCENE_GT_INFO);
        let gt_info =
            if info_path.is_file() { Some(read_scene_gt_info(&info_path)?) } else { None };
        if let Some(&im_id) = gt.keys().find(|k| !camera.contains_key(k)) {
            return Err(BopError::Inconsistent { path: dir, im_id });
        }
        Ok(BopScene { dir, scene_id, camera, gt, gt_info })
    }

    /// All GT instances of a split, in metres, for evaluation, with their `visib_fract` from
    /// `scene_gt_info.json` (`None` when the scene has no such file).
    ///
    /// # Errors
    /// As [`BopDataset::load_scene`], or a `scene_gt_info.json` that does not list the same
    /// instances.
    pub fn gt_instances(&self, split: &str) -> Result<Vec<GtInstance>, BopError> {
        let mut out = Vec::new();
        for scene_id in self.scene_ids(split)? {
            let scene = self.load_scene(split, scene_id)?;
            for (&im_id, list) in &scene.gt {
                let info = match &scene.gt_info {
                    Some(info) => {
                        let entries = info.get(&im_id).map_or(&[][..], Vec::as_slice);
                        if entries.len() != list.len() {
                            return Err(BopError::GtInfoMismatch {
                                path: scene.dir.clone(),
                                im_id,
                                gt: list.len(),
                                info: entries.len(),
                            });
                        }
                        Some(entries)
                    }
                    None => None,
                };
                for (gt_index, g) in list.iter().enumerate() {
                    // Poses were validated on read.
                    let cam_t_obj = g.pose().map_err(|source| {
                        BopError::Scene(SceneFileError::Pose {
                            path: scene.dir.join(SCENE_GT),
                            im_id,
                            instance: gt_index,
                            source,
                        })
                    })?;
                    out.push(GtInstance {
                        scene_id,
                        im_id,
                        obj_id: g.obj_id,
                        gt_index,
                        cam_t_obj,
                        visib_fract: info.map(|e| e[gt_index].visib_fract),
                    });
                }
            }
        }
        Ok(out)
    }

    /// Object ids present in a split's GT, with instance counts.
    ///
    /// # Errors
    /// As [`BopDataset::gt_instances`].
    pub fn object_counts(&self, split: &str) -> Result<BTreeMap<u32, usize>, BopError> {
        let mut m = BTreeMap::new();
        for g in self.gt_instances(split)? {
            *m.entry(g.obj_id).or_insert(0) += 1;
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bop::scene::{
        write_scene_camera, write_scene_gt, write_scene_gt_info, CameraEntryMm, GtEntryMm,
        GtInfoEntry,
    };
    use nalgebra::Isometry3;

    fn make(root: &Path) {
        let dir = root.join("test/000001");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::create_dir_all(root.join("models")).unwrap();
        let mut cams = SceneCamera::new();
        for im in 0..2 {
            cams.insert(
                im,
                CameraEntryMm {
                    cam_k: vec![900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0],
                    depth_scale: 0.1,
                    cam_r_w2c: None,
                    cam_t_w2c: None,
                    depth_cam_k: None,
                },
            );
        }
        write_scene_camera(&dir.join(SCENE_CAMERA), &cams).unwrap();
        let mut gt = SceneGt::new();
        gt.insert(0, vec![GtEntryMm::from_pose(2, &Isometry3::translation(0.0, 0.0, 0.7)); 3]);
        gt.insert(1, vec![GtEntryMm::from_pose(2, &Isometry3::translation(0.0, 0.1, 0.7))]);
        write_scene_gt(&dir.join(SCENE_GT), &gt).unwrap();
    }

    #[test]
    fn reads_a_minimal_dataset_without_optional_files() {
        let tmp = tempfile::tempdir().unwrap();
        make(tmp.path());
        let ds = BopDataset::open(tmp.path()).unwrap();
        assert_eq!(ds.splits().unwrap(), vec!["test".to_string()]);
        assert_eq!(ds.scene_ids("test").unwrap(), vec![1]);
        let s = ds.load_scene("test", 1).unwrap();
        assert!(s.gt_info.is_none());
        assert_eq!(s.image_ids(), vec![0, 1]);
        assert_eq!(ds.gt_instances("test").unwrap().len(), 4);
        assert_eq!(ds.object_counts("test").unwrap()[&2], 4);
        assert!(s.mask_path("mask_visib", 1, 2).ends_with("mask_visib/000001_000002.png"));
    }

    #[test]
    fn visibility_comes_from_scene_gt_info_and_must_match_the_gt() {
        let tmp = tempfile::tempdir().unwrap();
        make(tmp.path());
        let ds = BopDataset::open(tmp.path()).unwrap();
        assert!(ds.gt_instances("test").unwrap().iter().all(|g| g.visib_fract.is_none()));
        let entry = |v: f64| GtInfoEntry {
            bbox_obj: [0, 0, 1, 1],
            bbox_visib: [0, 0, 1, 1],
            px_count_all: 100,
            px_count_valid: 50,
            px_count_visib: (100.0 * v) as u64,
            visib_fract: v,
        };
        let mut info = SceneGtInfo::new();
        info.insert(0, vec![entry(1.0), entry(0.05), entry(0.3)]);
        info.insert(1, vec![entry(0.6)]);
        let path = ds.scene_dir("test", 1).join(SCENE_GT_INFO);
        write_scene_gt_info(&path, &info).unwrap();
        let v: Vec<Option<f64>> =
            ds.gt_instances("test").unwrap().iter().map(|g| g.visib_fract).collect();
        assert_eq!(v, vec![Some(1.0), Some(0.05), Some(0.3), Some(0.6)]);
        info.get_mut(&0).unwrap().pop();
        write_scene_gt_info(&path, &info).unwrap();
        assert!(matches!(
            ds.gt_instances("test"),
            Err(BopError::GtInfoMismatch { im_id: 0, gt: 3, info: 2, .. })
        ));
    }

    #[test]
    fn missing_and_inconsistent_parts_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        assert!(BopDataset::open(&tmp.path().join("nope")).is_err());
        make(tmp.path());
        let ds = BopDataset::open(tmp.path()).unwrap();
        let e = ds.load_scene("test", 7).unwrap_err().to_string();
        assert!(e.contains("000007") && e.contains("scene_camera"), "{e}");
        let dir = ds.scene_dir("test", 1);
        let mut cams = read_scene_camera(&dir.join(SCENE_CAMERA)).unwrap();
        cams.remove(&1);
        write_scene_camera(&dir.join(SCENE_CAMERA), &cams).unwrap();
        assert!(matches!(ds.load_scene("test", 1), Err(BopError::Inconsistent { im_id: 1, .. })));
        assert!(ds.models_info().unwrap_err().to_string().contains("models_info.json"));
    }
}
