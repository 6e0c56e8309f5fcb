//! One simulated tote frame, wired end to end (DESIGN.md §4): drop → camera → render →
//! metal shading, HC and LC depth, degraded segmentation. Stage seeds derive from the scene
//! seed, so the same seed gives the same scene.

use nalgebra::Isometry3;

use super::camera::{place_camera, CameraParams, SimCamera as PlacedCamera};
use super::depth_model::{
    hc_depth, lc_depth, DepthInputs, DepthModelError, HcDepthParams, LcDepthParams, LcModel,
    SurfaceClass,
};
use super::drop::{
    drop_mixed, DecompositionParams, DropError, DropParams, DropScene, DropState, PartModel,
};
use super::segmentation::{degrade_segmentation, SegmentationError, SegmentationParams};
use super::shading::{
    random_materials, shade, MetalKind, ShadingError, ShadingInputs, ShadingParams,
};
use super::NO_INSTANCE;
use crate::geometry::pinhole::Intrinsics;
use crate::render::{
    self, CropWindow, RenderError, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer,
};

/// Offsets that derive each stage's seed from the scene seed (distinct streams).
const SEED_DROP: u64 = 0x1;
const SEED_CAMERA: u64 = 0x2;
const SEED_MATERIALS: u64 = 0x3;
const SEED_SHADING: u64 = 0x4;
const SEED_LC: u64 = 0x5;
const SEED_HC: u64 = 0x6;
const SEED_SEGMENTATION: u64 = 0x7;

/// The seed of stage `k` of the scene of `seed` (distinct streams per stage).
fn stage_seed(seed: u64, k: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k)
}

/// Errors of scene generation, naming the stage; the stage's error is the source (so
/// `{:#}` prints each message once).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// Physics drop.
    #[error("drop")]
    Drop(#[from] DropError),
    /// Rendering.
    #[error("render")]
    Render(#[from] RenderError),
    /// Depth models.
    #[error("depth model")]
    Depth(#[from] DepthModelError),
    /// Shading.
    #[error("shading")]
    Shading(#[from] ShadingError),
    /// Segmentation degradation.
    #[error("segmentation")]
    Segmentation(#[from] SegmentationError),
    /// A scene to render names a part type the generator does not have.
    #[error("an instance is of part type {index}, but the generator has {parts} part type(s)")]
    PartIndex {
        /// The part index.
        index: usize,
        /// Part types of the generator.
        parts: usize,
    },
}

/// All parameters of a simulated frame, with documented defaults per stage. The defaults are
/// the [`LcModel::Realistic`] setting; [`SceneParams::set_lc_model`] switches depth and
/// segmentation together.
#[derive(Debug, Clone, Default)]
pub struct SceneParams {
    /// Physics drop.
    pub drop: DropParams,
    /// Convex decomposition of the part for the physics.
    pub decomposition: DecompositionParams,
    /// Camera placement.
    pub camera: CameraParams,
    /// Metal of the parts.
    pub metal: MetalKindParam,
    /// Shading.
    pub shading: ShadingParams,
    /// LC (D415-like) depth.
    pub lc: LcDepthParams,
    /// HC (dense) depth.
    pub hc: HcDepthParams,
    /// Segmentation degradation.
    pub segmentation: SegmentationParams,
}

impl SceneParams {
    /// The defaults with the LC model `model` ([`LcModel::Holes`] reproduces the simulator
    /// before the wrong-depth effects byte for byte).
    pub fn with_lc_model(model: LcModel) -> Self {
        let mut p = Self::default();
        p.set_lc_model(model);
        p
    }

    /// Switches the LC depth model and the segmenter degradation that goes with it.
    pub fn set_lc_model(&mut self, model: LcModel) {
        self.lc.model = model;
        self.segmentation.set_lc_model(model);
    }

    /// The LC model in use.
    pub fn lc_model(&self) -> LcModel {
        self.lc.model
    }
}

/// The metal of a scene's parts (default steel).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MetalKindParam(pub MetalKind);

impl Default for MetalKindParam {
    fn default() -> Self {
        Self(MetalKind::Steel)
    }
}

/// Per GT instance: visibility statistics for `scene_gt_info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceVisibility {
    /// Box of the whole projected object `[x, y, w, h]` (−1s when outside the image).
    pub bbox_obj: [i64; 4],
    /// Box of the visible part.
    pub bbox_visib: [i64; 4],
    /// Pixels of the unoccluded object.
    pub px_count_all: u64,
    /// Visible pixels with valid LC depth.
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
}

/// A simulated frame. Buffers are row-major `width × height`.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// Colour intrinsics.
    pub intrinsics: Intrinsics,
    /// World → camera.
    pub cam_t_world: Isometry3<f64>,
    /// GT poses of the parts in the camera frame.
    pub cam_t_obj: Vec<Isometry3<f64>>,
    /// Part type of each instance: an index into the meshes of [`SceneGenerator::new_mixed`]
    /// (all 0 for one part).
    pub part_index: Vec<usize>,
    /// Shaded RGB, interleaved.
    pub rgb: Vec<u8>,
    /// D415-like depth, metres, 0 = missing.
    pub depth_lc_m: Vec<f32>,
    /// Dense depth, metres.
    pub depth_hc_m: Vec<f32>,
    /// Visible GT instance per pixel ([`NO_INSTANCE`] elsewhere).
    pub gt_ids: Vec<u32>,
    /// Degraded segmentation per pixel ([`NO_INSTANCE`] elsewhere).
    pub pred_ids: Vec<u32>,
    /// Unoccluded mask of each instance (for `mask/`).
    pub full_masks: Vec<Vec<bool>>,
    /// Visibility statistics per instance.
    pub visibility: Vec<InstanceVisibility>,
}

fn bbox_of(mask: impl Iterator<Item = bool>, width: usize) -> ([i64; 4], u64) {
    let (mut x0, mut y0, mut x1, mut y1, mut n) = (i64::MAX, i64::MAX, -1i64, -1i64, 0u64);
    for (i, m) in mask.enumerate() {
        if m {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
            n += 1;
        }
    }
    if n == 0 {
        ([-1, -1, -1, -1], 0)
    } else {
        ([x0, y0, x1 - x0 + 1, y1 - y0 + 1], n)
    }
}

/// Prepared, reusable inputs for generating many frames of one part type, or of a mixed tote
/// of several.
pub struct SceneGenerator {
    parts: Vec<PartModel>,
    part_meshes: Vec<RenderMesh>,
    renderer: Renderer,
}

impl std::fmt::Debug for SceneGenerator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let hulls: Vec<usize> = self.parts.iter().map(PartModel::hull_count).collect();
        f.debug_struct("SceneGenerator").field("hulls", &hulls).finish()
    }
}

impl SceneGenerator {
    /// Prepares a part (convex decomposition for physics, render mesh).
    ///
    /// # Errors
    /// A mesh the physics or the renderer cannot use.
    pub fn new(mesh: &crate::geometry::TriMesh, params: &SceneParams) -> Result<Self, SceneError> {
        Self::new_mixed(&[mesh], params)
    }

    /// Prepares several part types for mixed totes (issue #14): every tote holds instances of
    /// all of them ([`drop_mixed`]); [`SimFrame::part_index`] tells which is which. With one
    /// mesh this is [`Self::new`].
    ///
    /// # Errors
    /// No mesh, or a mesh the physics or the renderer cannot use.
    pub fn new_mixed(
        meshes: &[&crate::geometry::TriMesh],
        params: &SceneParams,
    ) -> Result<Self, SceneError> {
        let parts = meshes
            .iter()
            .map(|m| PartModel::new(m, &params.decomposition))
            .collect::<Result<Vec<_>, _>>()?;
        if parts.is_empty() {
            return Err(SceneError::PartIndex { index: 0, parts: 0 });
        }
        let part_meshes = meshes.iter().map(|m| RenderMesh::new(m)).collect::<Result<_, _>>()?;
        Ok(Self { parts, part_meshes, renderer: Renderer::new() })
    }

    /// Number of part types.
    pub fn part_count(&self) -> usize {
        self.parts.len()
    }

    /// Generates one frame from `seed`.
    ///
    /// # Errors
    /// Any stage's error.
    pub fn generate(&mut self, params: &SceneParams, seed: u64) -> Result<SimFrame, SceneError> {
        let scene = self.drop_tote(params, seed)?.into_scene();
        self.render(params, &scene, seed, seed)
    }

    /// The physics stage of [`Self::generate`] alone: the settled tote of `seed`, kept live so
    /// picks can re-settle it ([`super::drop::settle_after_pick`]).
    ///
    /// # Errors
    /// Invalid drop parameters, or no valid drop.
    pub fn drop_tote(&self, params: &SceneParams, seed: u64) -> Result<DropState, SceneError> {
        Ok(drop_mixed(&self.parts, &params.drop, stage_seed(seed, SEED_DROP))?)
    }

    /// The camera placement [`Self::render`] uses for `camera_seed`.
    pub fn camera(params: &SceneParams, camera_seed: u64) -> PlacedCamera {
        place_camera(&params.camera, stage_seed(camera_seed, SEED_CAMERA))
    }

    /// The imaging stages of [`Self::generate`] for a given settled `scene`: the camera is
    /// placed from `camera_seed`, sensor noise, materials and segmentation come from
    /// `noise_seed`. `generate(seed)` = `render(drop_tote(seed), seed, seed)`.
    ///
    /// # Errors
    /// Any imaging stage's error.
    pub fn render(
        &mut self,
        params: &SceneParams,
        scene: &DropScene,
        camera_seed: u64,
        noise_seed: u64,
    ) -> Result<SimFrame, SceneError> {
        self.render_with_camera(params, scene, &Self::camera(params, camera_seed), noise_seed)
    }

    /// [`Self::render`] from a given camera (pick sequences with a jittered camera).
    ///
    /// # Errors
    /// Any imaging stage's error.
    pub fn render_with_camera(
        &mut self,
        params: &SceneParams,
        scene: &DropScene,
        cam: &PlacedCamera,
        noise_seed: u64,
    ) -> Result<SimFrame, SceneError> {
        let s = |k: u64| stage_seed(noise_seed, k);
        let k = cam.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let cam_t_obj: Vec<Isometry3<f64>> =
            scene.world_t_obj.iter().map(|p| cam.cam_t_world * p).collect();
        let n = cam_t_obj.len();
        let tote_mesh = RenderMesh::new(&scene.tote.mesh())?;
        let mut instances: Vec<RenderInstance<'_>> = Vec::with_capacity(n + 1);
        for (p, &part) in cam_t_obj.iter().zip(&scene.part_index) {
            let mesh = self
                .part_meshes
                .get(part)
                .ok_or(SceneError::PartIndex { index: part, parts: self.part_meshes.len() })?;
            instances.push(RenderInstance { mesh, cam_t_obj: *p });
        }
        instances.push(RenderInstance { mesh: &tote_mesh, cam_t_obj: cam.cam_t_world });
        let input = RenderInput { intrinsics: k, instances: &instances, window: None };
        let out = self.renderer.render(&input, &RenderParams::default())?;
        let depth_m = out.depth_m().to_vec();
        let normals = out.normals().to_vec();
        let gt_ids: Vec<u32> = out
            .instance_ids()
            .iter()
            .map(|&id| if (id as usize) < n { id } else { NO_INSTANCE })
            .collect();
        let surface: Vec<SurfaceClass> = gt_ids
            .iter()
            .map(|&id| if id == NO_INSTANCE { SurfaceClass::Diffuse } else { SurfaceClass::Metal })
            .collect();
        let materials = random_materials(params.metal.0, n, s(SEED_MATERIALS));
        let roughness: Vec<f32> = materials.iter().map(|m| m.roughness).collect();
        let depth_inputs = DepthInputs {
            width: k.width,
            height: k.height,
            depth_m: &depth_m,
            normals_cam: &normals,
            instance_ids: &gt_ids,
            surface: &surface,
            roughness: &roughness,
            intrinsics: &k,
        };
        let lc = lc_depth(&depth_inputs, &params.lc, s(SEED_LC))?;
        let hc = hc_depth(&depth_inputs, &params.hc, s(SEED_HC))?;
        let shading_inputs = ShadingInputs {
            width: k.width,
            height: k.height,
            depth_m: &depth_m,
            normals_cam: &normals,
            instance_ids: &gt_ids,
            materials: &materials,
            intrinsics: &k,
        };
        let rgb = shade(&shading_inputs, &params.shading, s(SEED_SHADING))?.rgb;
        let pred = degrade_segmentation(
            &gt_ids,
            Some(&depth_m),
            k.width,
            k.height,
            &params.segmentation,
            s(SEED_SEGMENTATION),
        )?;
        // Unoccluded masks: each part alone, rendered in the full frame without edges/normals.
        let alone_params = RenderParams { normals: false, edges: false, ..RenderParams::default() };
        let mut full_masks = Vec::with_capacity(n);
        let mut visibility = Vec::with_capacity(n);
        for (i, inst) in instances.iter().take(n).enumerate() {
            let one = [*inst];
            let input =
                RenderInput { intrinsics: k, instances: &one, window: Some(CropWindow::full(&k)) };
            let alone = self.renderer.render(&input, &alone_params)?;
            let full: Vec<bool> =
                alone.instance_ids().iter().map(|&id| id != render::NO_INSTANCE).collect();
            let (bbox_obj, px_all) = bbox_of(full.iter().copied(), w);
            let (bbox_visib, px_visib) = bbox_of(gt_ids.iter().map(|&id| id == i as u32), w);
            let px_valid = gt_ids
                .iter()
                .zip(&lc.depth.depth_m)
                .filter(|(&id, &d)| id == i as u32 && d > 0.0)
                .count() as u64;
            visibility.push(InstanceVisibility {
                bbox_obj,
                bbox_visib,
                px_count_all: px_all,
                px_count_valid: px_valid,
                px_count_visib: px_visib,
            });
            full_masks.push(full);
        }
        debug_assert_eq!(w * h, gt_ids.len());
        Ok(SimFrame {
            intrinsics: k,
            cam_t_world: cam.cam_t_world,
            cam_t_obj,
            part_index: scene.part_index.clone(),
            rgb,
            depth_lc_m: lc.depth.depth_m,
            depth_hc_m: hc.depth_m,
            gt_ids,
            pred_ids: pred.ids,
            full_masks,
            visibility,
        })
    }
}
