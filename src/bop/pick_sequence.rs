//! `pick_sequence.json`: glint's sidecar of a pick-sequence scene (issue #14), written by
//! `glint synth --pick-sequence N` next to the BOP files of the scene.
//!
//! A pick-sequence scene is one tote seen N + 1 times: image `k` (im_id `k`) shows it after
//! `k` picks, each pick removing one part and letting the others re-settle. BOP's
//! `scene_gt.json` lists the instances of each image without holes, so a removed part simply
//! disappears from the later images' lists and the *GT index* of a part (its position in that
//! list, also the `{im_id}_{gt_index}` of its mask files) can shrink from image to image.
//! The sidecar gives every physical part a stable **`inst_id`**: its GT index in image 0. For
//! each image, `inst_ids[g]` is the `inst_id` of GT entry `g`; remaining parts keep their
//! relative order, so `inst_ids` is strictly increasing. Each later image also names the pick
//! that led to it and how far every remaining part moved in the re-settle.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Value of [`PickSequenceFile::format`].
pub const PICK_SEQUENCE_FORMAT: &str = "glint.pick_sequence";
/// Current [`PickSequenceFile::version`].
pub const PICK_SEQUENCE_VERSION: u32 = 1;
/// File name of the sidecar inside a scene folder.
pub const PICK_SEQUENCE_FILE: &str = "pick_sequence.json";

/// Errors reading or writing a sidecar.
#[derive(Debug, thiserror::Error)]
pub enum PickSequenceError {
    /// I/O.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// Not the sidecar's JSON layout.
    #[error("{path}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde saw.
        #[source]
        source: serde_json::Error,
    },
    /// The layout is right but the content is inconsistent.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// The whole sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickSequenceFile {
    /// Always [`PICK_SEQUENCE_FORMAT`].
    pub format: String,
    /// [`PICK_SEQUENCE_VERSION`] of the writer.
    pub version: u32,
    /// Seed of the sequence (the tote's drop and camera; frame `k`'s sensor noise derives from
    /// it and `k`).
    pub seed: u64,
    /// How the picked part was chosen: `top` (the part whose highest point is highest) or
    /// `random` (seeded).
    pub pick_order: String,
    /// The camera: `fixed` (one pose for every image) or `jitter` (a small seeded offset per
    /// image; `scene_camera.json` carries each image's `cam_R_w2c`/`cam_t_w2c`).
    pub camera: String,
    /// One entry per image, in pick order (`frames[k].im_id == k`).
    pub frames: Vec<PickSequenceFrame>,
}

/// One image of the sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickSequenceFrame {
    /// The image id.
    pub im_id: u32,
    /// `inst_ids[g]`: the stable id of GT entry `g` of this image (module docs).
    pub inst_ids: Vec<u32>,
    /// The pick that led to this image; `None` for image 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick: Option<PickRecord>,
}

/// One pick and the re-settle after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickRecord {
    /// Stable id of the removed part.
    pub removed_inst_id: u32,
    /// Its GT index in the previous image.
    pub removed_gt_index: usize,
    /// Its object id.
    pub removed_obj_id: u32,
    /// Physics steps of the re-settle.
    pub settle_steps: usize,
    /// Whether the remaining parts came to rest within the step cap.
    pub at_rest: bool,
    /// Deepest interpenetration of two remaining meshes after the re-settle, mm.
    pub max_mesh_penetration_mm: f64,
    /// Motion of each remaining part in the re-settle, in this image's GT order.
    pub motion: Vec<InstanceMotionMm>,
}

/// How far one part moved in a re-settle, in the tote (world) frame, so camera jitter does not
/// enter it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceMotionMm {
    /// Stable id of the part.
    pub inst_id: u32,
    /// Displacement of the model origin, mm.
    pub translation_mm: f64,
    /// Angle of the relative rotation, degrees (raw: a turn about a symmetry axis counts).
    pub rotation_deg: f64,
}

impl PickSequenceFile {
    /// Checks the invariants the module docs state: format and version, `im_id`s 0, 1, …,
    /// strictly increasing `inst_ids`, image 0 without a pick and every later image with one
    /// that removed exactly one part of the previous image, motions for exactly the parts left.
    ///
    /// # Errors
    /// [`PickSequenceError::Invalid`] naming the first broken invariant.
    pub fn validate(&self, path: &Path) -> Result<(), PickSequenceError> {
        let bad =
            |problem: String| PickSequenceError::Invalid { path: path.to_path_buf(), problem };
        if self.format != PICK_SEQUENCE_FORMAT || self.version != PICK_SEQUENCE_VERSION {
            return Err(bad(format!(
                "format {} version {}, expected {PICK_SEQUENCE_FORMAT} version {PICK_SEQUENCE_VERSION}",
                self.format, self.version
            )));
        }
        for (k, frame) in self.frames.iter().enumerate() {
            if frame.im_id as usize != k {
                return Err(bad(format!("frame {k} has im_id {}", frame.im_id)));
            }
            if frame.inst_ids.windows(2).any(|w| w[0] >= w[1]) {
                return Err(bad(format!("image {k}: inst_ids are not strictly increasing")));
            }
            match (k, &frame.pick) {
                (0, None) => {}
                (0, Some(_)) => return Err(bad("image 0 has a pick".into())),
                (_, None) => return Err(bad(format!("image {k} has no pick"))),
                (_, Some(pick)) => {
                    let before = &self.frames[k - 1].inst_ids;
                    let mut expected = before.clone();
                    if before.get(pick.removed_gt_index) != Some(&pick.removed_inst_id) {
                        return Err(bad(format!(
                            "image {k}: removed inst_id {} is not GT {} of image {}",
                            pick.removed_inst_id,
                            pick.removed_gt_index,
                            k - 1
                        )));
                    }
                    expected.remove(pick.removed_gt_index);
                    if expected != frame.inst_ids {
                        return Err(bad(format!("image {k}: inst_ids do not follow the pick")));
                    }
                    let moved: Vec<u32> = pick.motion.iter().map(|m| m.inst_id).collect();
                    if moved != frame.inst_ids {
                        return Err(bad(format!("image {k}: motion does not list the parts left")));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Writes a sidecar (pretty JSON, deterministic bytes).
///
/// # Errors
/// Serialization or I/O, naming the file.
pub fn write_pick_sequence(path: &Path, file: &PickSequenceFile) -> Result<(), PickSequenceError> {
    let bytes = serde_json::to_vec_pretty(file)
        .map_err(|source| PickSequenceError::Json { path: path.to_path_buf(), source })?;
    std::fs::write(path, bytes)
        .map_err(|source| PickSequenceError::Io { path: path.to_path_buf(), source })
}

/// Reads and validates a sidecar.
///
/// # Errors
/// I/O, a layout that is not the sidecar's, or broken invariants ([`PickSequenceFile::validate`]).
pub fn read_pick_sequence(path: &Path) -> Result<PickSequenceFile, PickSequenceError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| PickSequenceError::Io { path: path.to_path_buf(), source })?;
    let file: PickSequenceFile = serde_json::from_str(&text)
        .map_err(|source| PickSequenceError::Json { path: path.to_path_buf(), source })?;
    file.validate(path)?;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_frames() -> PickSequenceFile {
        PickSequenceFile {
            format: PICK_SEQUENCE_FORMAT.into(),
            version: PICK_SEQUENCE_VERSION,
            seed: 3,
            pick_order: "top".into(),
            camera: "fixed".into(),
            frames: vec![
                PickSequenceFrame { im_id: 0, inst_ids: vec![0, 1, 2], pick: None },
                PickSequenceFrame {
                    im_id: 1,
                    inst_ids: vec![0, 2],
                    pick: Some(PickRecord {
                        removed_inst_id: 1,
                        removed_gt_index: 1,
                        removed_obj_id: 4,
                        settle_steps: 40,
                        at_rest: true,
                        max_mesh_penetration_mm: 0.0,
                        motion: vec![
                            InstanceMotionMm { inst_id: 0, translation_mm: 0.5, rotation_deg: 1.0 },
                            InstanceMotionMm { inst_id: 2, translation_mm: 0.0, rotation_deg: 0.0 },
                        ],
                    }),
                },
            ],
        }
    }

    #[test]
    fn round_trips_and_validates() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(PICK_SEQUENCE_FILE);
        let file = two_frames();
        write_pick_sequence(&path, &file).unwrap();
        assert_eq!(read_pick_sequence(&path).unwrap(), file);
    }

    #[test]
    fn inconsistent_files_are_rejected() {
        let p = Path::new("x.json");
        let mut f = two_frames();
        f.frames[1].inst_ids = vec![0, 1];
        assert!(f.validate(p).unwrap_err().to_string().contains("do not follow"));
        let mut f = two_frames();
        if let Some(pick) = f.frames[1].pick.as_mut() {
            pick.removed_gt_index = 0;
        }
        assert!(f.validate(p).unwrap_err().to_string().contains("is not GT 0"));
        let mut f = two_frames();
        f.frames[0].pick = f.frames[1].pick.clone();
        assert!(f.validate(p).is_err());
        let mut f = two_frames();
        f.version = 9;
        assert!(f.validate(p).is_err());
    }
}
