//! `glint synth`: simulated totes written as a BOP dataset (DESIGN.md §8) with glint's extras
//! (`depth_hc/`, `mask_pred/`), and preview contact sheets a person can look at.
//!
//! Layout per scene `{split}/{scene:06d}/` (one image, id 0; a pick sequence has images
//! 0..=N, see [`super::sequence`] and `bop::pick_sequence`): `rgb/000000.png`,
//! `depth/000000.png` (LC, uint16, `depth_scale` mm per unit), `depth_hc/000000.png`,
//! `mask/000000_{gt:06d}.png` (unoccluded), `mask_visib/…` (GT visible), `mask_pred/…`
//! (degraded segmenter output; file index = the GT instance the predicted segment grew from),
//! `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json` (with `visib_fract` = visible /
//! unoccluded pixels of each instance, the tote counting as an occluder), and glint's
//! `scene_sim.json` ([`SceneSimInfo`]: part, seed, LC model, pile size and density).

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::scene::{SceneError, SceneGenerator, SceneParams, SimFrame};
use super::sequence::{PickSequenceRun, SequenceCamera, SequenceError, SequenceParams};
use super::NO_INSTANCE;
use crate::bop::images::{
    write_depth_png, write_mask_png, write_rgb_png, DepthImage, ImageFileError,
};
use crate::bop::pick_sequence::{
    write_pick_sequence, InstanceMotionMm, PickRecord, PickSequenceError, PickSequenceFile,
    PickSequenceFrame, PICK_SEQUENCE_FILE, PICK_SEQUENCE_FORMAT, PICK_SEQUENCE_VERSION,
};
use crate::bop::pose::pose_to_mm;
use crate::bop::scene::{
    write_scene_camera, write_scene_gt, write_scene_gt_info, CameraEntryMm, GtEntryMm, GtInfoEntry,
    SceneCamera, SceneFileError, SceneGt, SceneGtInfo,
};
use crate::geometry::models_info::MM_PER_M;
use crate::render::viz::{instance_colour, turbo};

/// BOP depth scale of written depth PNGs: 0.1 mm per unit (ROBI-like precision, 6.5 m range).
pub const DEFAULT_DEPTH_SCALE_MM: f64 = 0.1;
/// Image id of the single image of a simulated scene.
pub const IMAGE_ID: u32 = 0;
/// Depth range of preview colormaps, metres (covers the 0.5–0.9 m camera heights).
const PREVIEW_DEPTH_RANGE_M: (f32, f32) = (0.4, 1.0);
/// LC − HC depth error at full colour in the depth-error preview, metres.
pub const PREVIEW_ERROR_RANGE_M: f32 = 0.01;
/// Preview tiles are the frame scaled down by this factor.
const PREVIEW_DOWNSCALE: u32 = 2;

/// Errors writing a simulated scene.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// Creating a folder failed.
    #[error("{path}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// An image could not be written.
    #[error(transparent)]
    Image(#[from] ImageFileError),
    /// A JSON file could not be written.
    #[error(transparent)]
    Scene(#[from] SceneFileError),
    /// The pick-sequence sidecar could not be written.
    #[error(transparent)]
    PickSequence(#[from] PickSequenceError),
    /// Simulating a tote failed.
    #[error("simulating the tote")]
    Simulation(#[from] SceneError),
    /// Simulating a pick sequence failed.
    #[error("simulating the pick sequence")]
    Sequence(#[from] SequenceError),
    /// A frame's instance is of a part type with no object id.
    #[error("an instance is of part type {part}, but only {known} object id(s) are given")]
    ObjId {
        /// The part index.
        part: usize,
        /// Object ids given.
        known: usize,
    },
    /// `scene_sim.json` could not be written.
    #[error("{path}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The preview could not be written.
    #[error("{path}")]
    Preview {
        /// The file.
        path: PathBuf,
        /// The error.
        source: image::ImageError,
    },
}

/// File name of [`SceneSimInfo`] in a scene folder.
pub const SCENE_SIM_INFO: &str = "scene_sim.json";

/// How a simulated scene was made, written beside its BOP files so results can be split by
/// pile type or sensor model later.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneSimInfo {
    /// Library part name (or the models folder's object; a mixed tote's names joined by `+`).
    pub part: String,
    /// BOP object id.
    pub obj_id: u32,
    /// Scene seed (`SceneGenerator::generate`).
    pub seed: u64,
    /// LC model (`holes` or `realistic`).
    pub lc_model: String,
    /// Instances dropped (of a pick sequence: in image 0).
    pub instances: usize,
    /// The drop's instance-count range `[min, max]`.
    pub instance_range: [usize; 2],
    /// The drop's spawn-region fraction (smaller: denser piles).
    pub spawn_region_fraction: f64,
    /// Object ids of every part type of a mixed tote (`obj_id` is the first); absent for
    /// one part.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed_obj_ids: Vec<u32>,
    /// Picks of a pick-sequence scene (images 0..=N, `pick_sequence.json`); absent for a
    /// single image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick_sequence: Option<usize>,
}

/// Writes `scene_dir/scene_sim.json`.
///
/// # Errors
/// I/O naming the file.
pub fn write_scene_sim_info(scene_dir: &Path, info: &SceneSimInfo) -> Result<(), SynthError> {
    let path = scene_dir.join(SCENE_SIM_INFO);
    let text = serde_json::to_string_pretty(info)
        .map_err(|e| SynthError::Json { path: path.clone(), source: e.into() })?;
    std::fs::write(&path, text).map_err(|source| SynthError::Json { path, source })
}

fn mkdir(p: &Path) -> Result<(), SynthError> {
    std::fs::create_dir_all(p).map_err(|source| SynthError::Io { path: p.to_path_buf(), source })
}

fn rgb_image(frame: &SimFrame) -> RgbImage {
    let k = &frame.intrinsics;
    RgbImage::from_fn(k.width, k.height, |x, y| {
        let i = 3 * (y as usize * k.width as usize + x as usize);
        Rgb([frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]])
    })
}

/// Writes one simulated frame as BOP scene `scene_id` under `split_dir`, every instance with
/// `obj_id`.
///
/// # Errors
/// I/O or encoding errors naming the file.
pub fn write_bop_scene(
    split_dir: &Path,
    scene_id: u32,
    obj_id: u32,
    frame: &SimFrame,
    depth_scale_mm: f64,
) -> Result<PathBuf, SynthError> {
    let mut scene = SceneWriter::create(split_dir, scene_id, depth_scale_mm)?;
    scene.add_image(IMAGE_ID, &[obj_id], frame, false)?;
    scene.finish()
}

/// One BOP scene folder being written, image by image (a pick sequence has several): the
/// images' files are written by [`Self::add_image`], the scene JSON files by [`Self::finish`].
#[derive(Debug)]
pub struct SceneWriter {
    dir: PathBuf,
    depth_scale_mm: f64,
    gt: SceneGt,
    info: SceneGtInfo,
    cams: SceneCamera,
}

impl SceneWriter {
    /// Creates `{split_dir}/{scene_id:06}/` and its image folders.
    ///
    /// # Errors
    /// A folder cannot be created.
    pub fn create(
        split_dir: &Path,
        scene_id: u32,
        depth_scale_mm: f64,
    ) -> Result<Self, SynthError> {
        let dir = split_dir.join(format!("{scene_id:06}"));
        for sub in ["rgb", "depth", "depth_hc", "mask", "mask_visib", "mask_pred"] {
            mkdir(&dir.join(sub))?;
        }
        Ok(Self {
            dir,
            depth_scale_mm,
            gt: SceneGt::new(),
            info: SceneGtInfo::new(),
            cams: SceneCamera::new(),
        })
    }

    /// The scene folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes image `im_id`: RGB, LC and HC depth, masks; GT instance `i` gets object id
    /// `part_obj_ids[frame.part_index[i]]`. With `world_pose` the camera entry also carries
    /// `cam_R_w2c`/`cam_t_w2c` (the tote frame), so a moving camera can be followed.
    ///
    /// # Errors
    /// A part index without an object id, I/O or encoding errors naming the file.
    pub fn add_image(
        &mut self,
        im_id: u32,
        part_obj_ids: &[u32],
        frame: &SimFrame,
        world_pose: bool,
    ) -> Result<(), SynthError> {
        let dir = &self.dir;
        let k = &frame.intrinsics;
        let (w, h) = (k.width, k.height);
        let im = format!("{im_id:06}");
        write_rgb_png(&dir.join("rgb").join(format!("{im}.png")), w, h, &frame.rgb)?;
        for (sub, depth) in [("depth", &frame.depth_lc_m), ("depth_hc", &frame.depth_hc_m)] {
            let img = DepthImage { width: w, height: h, depth_m: depth.clone() };
            write_depth_png(&dir.join(sub).join(format!("{im}.png")), &img, self.depth_scale_mm)?;
        }
        let mut gts = Vec::with_capacity(frame.cam_t_obj.len());
        let mut infos = Vec::with_capacity(frame.cam_t_obj.len());
        for (i, pose) in frame.cam_t_obj.iter().enumerate() {
            let part = frame.part_index.get(i).copied().unwrap_or(0);
            let obj_id = *part_obj_ids
                .get(part)
                .ok_or(SynthError::ObjId { part, known: part_obj_ids.len() })?;
            gts.push(GtEntryMm::from_pose(obj_id, pose));
            let v = &frame.visibility[i];
            infos.push(GtInfoEntry {
                bbox_obj: v.bbox_obj,
                bbox_visib: v.bbox_visib,
                px_count_all: v.px_count_all,
                px_count_valid: v.px_count_valid,
                px_count_visib: v.px_count_visib,
                visib_fract: if v.px_count_all > 0 {
                    v.px_count_visib as f64 / v.px_count_all as f64
                } else {
                    0.0
                },
            });
            let name = format!("{im}_{i:06}.png");
            write_mask_png(&dir.join("mask").join(&name), w, h, &frame.full_masks[i])?;
            let visib: Vec<bool> = frame.gt_ids.iter().map(|&id| id == i as u32).collect();
            write_mask_png(&dir.join("mask_visib").join(&name), w, h, &visib)?;
            let pred: Vec<bool> = frame.pred_ids.iter().map(|&id| id == i as u32).collect();
            if pred.iter().any(|&p| p) {
                write_mask_png(&dir.join("mask_pred").join(&name), w, h, &pred)?;
            }
        }
        self.gt.insert(im_id, gts);
        self.info.insert(im_id, infos);
        let (cam_r_w2c, cam_t_w2c) = if world_pose {
            let (r, t) = pose_to_mm(&frame.cam_t_world);
            (Some(r), Some(t))
        } else {
            (None, None)
        };
        self.cams.insert(
            im_id,
            CameraEntryMm {
                cam_k: k.cam_k().to_vec(),
                depth_scale: self.depth_scale_mm,
                cam_r_w2c,
                cam_t_w2c,
                depth_cam_k: None,
            },
        );
        Ok(())
    }

    /// Writes `scene_camera.json`, `scene_gt.json` and `scene_gt_info.json`; returns the
    /// scene folder.
    ///
    /// # Errors
    /// I/O or encoding errors naming the file.
    pub fn finish(self) -> Result<PathBuf, SynthError> {
        write_scene_camera(&self.dir.join("scene_camera.json"), &self.cams)?;
        write_scene_gt(&self.dir.join("scene_gt.json"), &self.gt)?;
        write_scene_gt_info(&self.dir.join("scene_gt_info.json"), &self.info)?;
        Ok(self.dir)
    }
}

/// Steps per millimetre and per degree of the values in `pick_sequence.json` (1 nm, 1 µ°):
/// `k / 10⁶` prints as a short decimal that reads back to exactly the value written.
const SIDECAR_STEPS_PER_UNIT: f64 = 1e6;

fn rounded(x: f64) -> f64 {
    (x * SIDECAR_STEPS_PER_UNIT).round() / SIDECAR_STEPS_PER_UNIT
}

/// Where and how a scene is written.
#[derive(Debug, Clone, Copy)]
pub struct SceneTarget<'a> {
    /// The split folder (`{root}/test`).
    pub split_dir: &'a Path,
    /// The scene id.
    pub scene_id: u32,
    /// Object id of each part type (as in [`SceneWriter::add_image`]).
    pub part_obj_ids: &'a [u32],
    /// BOP depth scale of the depth PNGs, mm per unit.
    pub depth_scale_mm: f64,
    /// Where to write preview contact sheets, if anywhere.
    pub preview_dir: Option<&'a Path>,
}

/// Simulates and writes one pick sequence ([`PickSequenceRun`]) as a BOP scene: images
/// 0..=`seq.picks` in pick order, `pick_sequence.json` beside the BOP files, and with a
/// preview folder one contact sheet per image (`{scene:06}_{im:06}.png`). Returns the sidecar.
///
/// # Errors
/// The simulation (drop, too few parts, re-settle, imaging) or writing failed.
pub fn write_pick_sequence_scene(
    target: &SceneTarget<'_>,
    generator: &mut SceneGenerator,
    params: &SceneParams,
    seq: &SequenceParams,
    seed: u64,
) -> Result<PickSequenceFile, SynthError> {
    let (scene_id, part_obj_ids) = (target.scene_id, target.part_obj_ids);
    let mut run = PickSequenceRun::start(generator, params, seq, seed)?;
    let mut scene = SceneWriter::create(target.split_dir, scene_id, target.depth_scale_mm)?;
    let world_pose = seq.camera != SequenceCamera::Fixed;
    let mut frames = Vec::with_capacity(seq.picks + 1);
    let mut pick = None;
    for im_id in 0..=seq.picks as u32 {
        if im_id > 0 {
            let step = run.pick()?;
            let r = &step.resettle;
            let removed_obj_id =
                *part_obj_ids.get(step.removed_part_index).ok_or(SynthError::ObjId {
                    part: step.removed_part_index,
                    known: part_obj_ids.len(),
                })?;
            pick = Some(PickRecord {
                removed_inst_id: step.removed_inst_id,
                removed_gt_index: r.removed_index,
                removed_obj_id,
                settle_steps: r.report.steps,
                at_rest: r.report.at_rest,
                max_mesh_penetration_mm: rounded(r.report.max_mesh_penetration_m * MM_PER_M),
                motion: run
                    .inst_ids()
                    .iter()
                    .zip(&r.motion)
                    .map(|(&inst_id, m)| InstanceMotionMm {
                        inst_id,
                        translation_mm: rounded(m.translation_m * MM_PER_M),
                        rotation_deg: rounded(m.rotation_rad.to_degrees()),
                    })
                    .collect(),
            });
        }
        let frame = run.frame(generator, params)?;
        scene.add_image(im_id, part_obj_ids, &frame, world_pose)?;
        if let Some(dir) = target.preview_dir {
            write_preview(&dir.join(format!("{scene_id:06}_{im_id:06}.png")), &frame)?;
        }
        frames.push(PickSequenceFrame {
            im_id,
            inst_ids: run.inst_ids().to_vec(),
            pick: pick.take(),
        });
    }
    let dir = scene.finish()?;
    let file = PickSequenceFile {
        format: PICK_SEQUENCE_FORMAT.to_string(),
        version: PICK_SEQUENCE_VERSION,
        seed,
        pick_order: seq.order.name().to_string(),
        camera: seq.camera.name().to_string(),
        frames,
    };
    write_pick_sequence(&dir.join(PICK_SEQUENCE_FILE), &file)?;
    Ok(file)
}

fn depth_tile(depth_m: &[f32], w: u32, h: u32) -> RgbImage {
    let (lo, hi) = PREVIEW_DEPTH_RANGE_M;
    RgbImage::from_fn(w, h, |x, y| {
        let d = depth_m[y as usize * w as usize + x as usize];
        if d <= 0.0 {
            Rgb([0, 0, 0])
        } else {
            Rgb(turbo(((d - lo) / (hi - lo)).clamp(0.0, 1.0)))
        }
    })
}

fn ids_tile(ids: &[u32], w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let id = ids[y as usize * w as usize + x as usize];
        if id == NO_INSTANCE {
            Rgb([40, 40, 40])
        } else {
            Rgb(instance_colour(id))
        }
    })
}

/// RGB with the GT visible contours drawn in instance colours and each pose's projected
/// origin marked: the GT pose overlay.
fn overlay_tile(frame: &SimFrame) -> RgbImage {
    let k = &frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut img = rgb_image(frame);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let id = frame.gt_ids[y * w + x];
            if id == NO_INSTANCE {
                continue;
            }
            let edge = [(0isize, 1isize), (0, -1), (1, 0), (-1, 0)].iter().any(|&(dx, dy)| {
                let j = (y as isize + dy) as usize * w + (x as isize + dx) as usize;
                frame.gt_ids[j] != id
            });
            if edge {
                img.put_pixel(x as u32, y as u32, Rgb(instance_colour(id)));
            }
        }
    }
    for (i, pose) in frame.cam_t_obj.iter().enumerate() {
        if let Some(uv) = k.project(&nalgebra::Point3::from(pose.translation.vector)) {
            let (cx, cy) = (uv.x.round() as i64, uv.y.round() as i64);
            for d in -4i64..=4 {
                for (x, y) in [(cx + d, cy), (cx, cy + d)] {
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        img.put_pixel(x as u32, y as u32, Rgb(instance_colour(i as u32)));
                    }
                }
            }
        }
    }
    img
}

/// LC depth error against the dense depth: ±`PREVIEW_ERROR_RANGE_M` maps blue (too near)
/// through white (right) to red (too far); black where the LC depth is missing.
fn depth_error_tile(frame: &SimFrame) -> RgbImage {
    let k = &frame.intrinsics;
    RgbImage::from_fn(k.width, k.height, |x, y| {
        let i = y as usize * k.width as usize + x as usize;
        let (lc, hc) = (frame.depth_lc_m[i], frame.depth_hc_m[i]);
        if lc <= 0.0 {
            return Rgb([0, 0, 0]);
        }
        let t = ((lc - hc) / PREVIEW_ERROR_RANGE_M).clamp(-1.0, 1.0);
        let fade = |c: f32| (255.0 * (1.0 - c.abs())).round() as u8;
        if t >= 0.0 {
            Rgb([255, fade(t), fade(t)])
        } else {
            Rgb([fade(t), fade(t), 255])
        }
    })
}

/// Writes the LC depth error image (full size): where the sensor model returns wrong depth.
///
/// # Errors
/// Encoding or I/O.
pub fn write_depth_error_preview(path: &Path, frame: &SimFrame) -> Result<(), SynthError> {
    depth_error_tile(frame)
        .save(path)
        .map_err(|source| SynthError::Preview { path: path.to_path_buf(), source })
}

/// Writes a preview contact sheet (2 × 3 tiles at half size): RGB, LC depth, HC depth /
/// GT visible masks, predicted masks, GT pose overlay.
///
/// # Errors
/// Encoding or I/O.
pub fn write_preview(path: &Path, frame: &SimFrame) -> Result<(), SynthError> {
    let k = &frame.intrinsics;
    let (w, h) = (k.width, k.height);
    let tiles = [
        rgb_image(frame),
        depth_tile(&frame.depth_lc_m, w, h),
        depth_tile(&frame.depth_hc_m, w, h),
        ids_tile(&frame.gt_ids, w, h),
        ids_tile(&frame.pred_ids, w, h),
        overlay_tile(frame),
    ];
    let (tw, th) = (w / PREVIEW_DOWNSCALE, h / PREVIEW_DOWNSCALE);
    let mut sheet = RgbImage::new(3 * tw, 2 * th);
    for (i, t) in tiles.iter().enumerate() {
        let small = image::imageops::resize(t, tw, th, image::imageops::FilterType::Triangle);
        image::imageops::replace(
            &mut sheet,
            &small,
            i64::from((i as u32 % 3) * tw),
            i64::from((i as u32 / 3) * th),
        );
    }
    sheet.save(path).map_err(|source| SynthError::Preview { path: path.to_path_buf(), source })
}
