//! One image of a BOP scene as the appliance's algorithms read it: colour, depth (the
//! camera's `depth/` or glint's dense `depth_hc/`), the instance-mask map built from the
//! per-instance mask PNGs (`mask_visib/` or glint's segmenter stand-in `mask_pred/`) and the
//! camera. Only the object ids of `scene_gt.json` are read from the ground truth (which part
//! type the tote holds); its poses are returned separately, for previews and evaluation.

use std::path::PathBuf;

use nalgebra::Isometry3;

use super::dataset::{BopError, BopScene};
use super::images::{read_depth_png, read_mask_png, ImageFileError};
use crate::geometry::{InstanceId, Intrinsics, NO_INSTANCE};

/// Errors of loading a frame.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// A depth or mask file failed to decode.
    #[error(transparent)]
    Image(#[from] ImageFileError),
    /// The colour image failed to decode (PNG or JPEG).
    #[error("{path}: {source}")]
    Colour {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// A required file is missing.
    #[error("{path}: {problem}")]
    Missing {
        /// The file.
        path: PathBuf,
        /// What is missing.
        problem: String,
    },
    /// Files disagree on the image size.
    #[error("{path}: {width}x{height}, but the camera says {cam_width}x{cam_height}")]
    Size {
        /// The file.
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The colour image's width.
        cam_width: u32,
        /// The colour image's height.
        cam_height: u32,
    },
    /// The camera entry is not usable.
    #[error("{path}: image {im_id}: {problem}")]
    Camera {
        /// `scene_camera.json`.
        path: PathBuf,
        /// Image id.
        im_id: u32,
        /// What is wrong.
        problem: String,
    },
    /// A pose in the GT is invalid.
    #[error(transparent)]
    Dataset(#[from] BopError),
}

/// Which depth folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthSource {
    /// `depth/`: the camera's (the simulator's LC model).
    LowCost,
    /// `depth_hc/`: glint's dense simulated depth (the metric learning stage's HC stand-in).
    HighQuality,
}

impl DepthSource {
    /// The folder name.
    pub fn folder(self) -> &'static str {
        match self {
            Self::LowCost => "depth",
            Self::HighQuality => "depth_hc",
        }
    }
}

/// Which mask folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskSource {
    /// `mask_pred/`: the degraded segmentation (what a segmenter would give).
    Predicted,
    /// `mask_visib/`: the GT visible masks.
    GroundTruth,
}

impl MaskSource {
    /// The folder name.
    pub fn folder(self) -> &'static str {
        match self {
            Self::Predicted => "mask_pred",
            Self::GroundTruth => "mask_visib",
        }
    }
}

/// A loaded image.
#[derive(Debug, Clone)]
pub struct LoadedFrame {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// The colour camera.
    pub intrinsics: Intrinsics,
    /// Interleaved RGB.
    pub rgb: Vec<u8>,
    /// z-depth, metres, 0 = missing.
    pub depth_m: Vec<f32>,
    /// Instance map: the pixel's mask file index (the GT instance index of the file name),
    /// [`NO_INSTANCE`] elsewhere. Where two mask files overlap, the smaller mask wins (the
    /// more specific segment).
    pub masks: Vec<InstanceId>,
    /// Object ids of the scene's GT (the part types the tote holds), ascending, unique.
    pub obj_ids: Vec<u32>,
    /// GT poses `(obj_id, cam_t_obj)` by GT index, for previews and evaluation only.
    pub gt: Vec<(u32, Isometry3<f64>)>,
}

/// Loads image `im_id` of `scene` (module docs).
///
/// # Errors
/// Missing colour or depth image, size mismatches, undecodable files, a bad camera entry.
pub fn load_frame(
    scene: &BopScene,
    im_id: u32,
    depth: DepthSource,
    masks: MaskSource,
) -> Result<LoadedFrame, FrameError> {
    let cam_path = scene.dir.join("scene_camera.json");
    let cam = scene.camera.get(&im_id).ok_or_else(|| FrameError::Camera {
        path: cam_path.clone(),
        im_id,
        problem: "no entry".into(),
    })?;
    let rgb_path = scene.rgb_path(im_id).ok_or_else(|| FrameError::Missing {
        path: scene.dir.join("rgb"),
        problem: format!("no colour image {im_id:06}"),
    })?;
    let img = image::open(&rgb_path)
        .map_err(|source| FrameError::Colour { path: rgb_path.clone(), source })?;
    let rgb_img = img.to_rgb8();
    let (w, h) = (rgb_img.width(), rgb_img.height());
    let k: [f64; 9] = cam.cam_k.as_slice().try_into().map_err(|_| FrameError::Camera {
        path: cam_path.clone(),
        im_id,
        problem: format!("cam_K has {} entries", cam.cam_k.len()),
    })?;
    let intrinsics = Intrinsics::from_cam_k(&k, w, h).map_err(|e| FrameError::Camera {
        path: cam_path.clone(),
        im_id,
        problem: e.to_string(),
    })?;
    let depth_path = scene.depth_path(depth.folder(), im_id);
    if !depth_path.is_file() {
        return Err(FrameError::Missing {
            path: depth_path,
            problem: "depth image not found".into(),
        });
    }
    let d = read_depth_png(&depth_path, cam.depth_scale)?;
    if (d.width, d.height) != (w, h) {
        return Err(FrameError::Size {
            path: depth_path,
            width: d.width,
            height: d.height,
            cam_width: w,
            cam_height: h,
        });
    }
    let gt_list = scene.gt.get(&im_id).cloned().unwrap_or_default();
    let mut obj_ids: Vec<u32> = gt_list.iter().map(|g| g.obj_id).collect();
    obj_ids.sort_unstable();
    obj_ids.dedup();
    let mut gt = Vec::with_capacity(gt_list.len());
    for g in &gt_list {
        let pose = g.pose().map_err(|problem| FrameError::Camera {
            path: scene.dir.join("scene_gt.json"),
            im_id,
            problem: format!("GT pose: {problem}"),
        })?;
        gt.push((g.obj_id, pose));
    }
    // Masks: every file `{im}_{index}.png` present for the GT indices; smaller masks win.
    let n = (w * h) as usize;
    let mut loaded: Vec<(usize, Vec<bool>, usize)> = Vec::new();
    for index in 0..gt_list.len() {
        let p = scene.mask_path(masks.folder(), im_id, index);
        if !p.is_file() {
            continue;
        }
        let (mw, mh, m) = read_mask_png(&p)?;
        if (mw, mh) != (w, h) {
            return Err(FrameError::Size {
                path: p,
                width: mw,
                height: mh,
                cam_width: w,
                cam_height: h,
            });
        }
        let count = m.iter().filter(|&&b| b).count();
        if count > 0 {
            loaded.push((index, m, count));
        }
    }
    loaded.sort_by(|a, b| b.2.cmp(&a.2).then(a.0.cmp(&b.0)));
    let mut map = vec![NO_INSTANCE; n];
    for (index, m, _) in &loaded {
        for (dst, &on) in map.iter_mut().zip(m) {
            if on {
                *dst = *index as InstanceId;
            }
        }
    }
    Ok(LoadedFrame {
        scene_id: scene.scene_id,
        im_id,
        intrinsics,
        rgb: rgb_img.into_raw(),
        depth_m: d.depth_m,
        masks: map,
        obj_ids,
        gt,
    })
}
