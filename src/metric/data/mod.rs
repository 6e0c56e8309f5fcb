//! Training data of the perceptual metric: the metric learning stage in simulation (paper
//! §III-C, DESIGN §6), behind `glint metric-data`.
//!
//! For each scene a [`PoseSource`] gives T⁰, one pose per object. Each crop window of side
//! S = 800·l_max + 50 px ([`MetricIo::window_px`]) gives one [`WindowRecord`]:
//! - I_g: the u8 gray crop of the camera image ([`window::gray_crop`]);
//! - sample 0: I_r of T⁰ — every posed object rendered into the window (u16 depth codes and
//!   u8 n·v shading, [`window::render_planes`]);
//! - samples 1..=k' (k' = 32): I_r with one contained object moved by a random perturbation
//!   ([`perturb`]; the moved object cycles through the window's objects in a seeded order,
//!   the others stay at T⁰, as when voting scores one object's candidate with the others at
//!   T'), with e_i = the window Chamfer distance between the rendered points of Tⁱ and T⁰
//!   ([`chamfer`], metres) and the moved object's ADD-S to its T⁰ (for the pose-conditioned
//!   triplet baseline, positives ADD-S < 0.1·d).
//!
//! # Windows
//! - [`Variant::Multi`] (ours): the stride-S grid of windows ([`window::grid_windows`]) with a
//!   seeded origin per image and pass (the paper's random crops, tiled so that every object is
//!   seen); a window is kept when at least one object has `min_object_px` visible pixels in it
//!   (default 1 % of S², [`DEFAULT_MIN_OBJECT_FRACTION`]), and those objects are the ones
//!   perturbed. Objects with fewer pixels are still rendered, never moved.
//! - [`Variant::Single`] ('Ours-s'): one window per object with `min_object_px` visible
//!   pixels in the full T⁰ render, centred on the projection of its bounding-sphere centre at
//!   T⁰; only that object is rendered. Inference centres each candidate's crop on its own
//!   render; training keeps T⁰'s centre so that the 33 samples share one I_g (the
//!   perturbations move the part by at most 0.25·d, well inside the window).
//!
//! # Determinism
//! Every window draws from its own ChaCha8 stream seeded by (seed, scene, image, window
//! position, variant), so the output is byte-identical for a seed whatever the thread count.

pub mod chamfer;
pub mod format;
pub mod perturb;
pub mod window;

use std::collections::BTreeSet;
use std::path::PathBuf;

use nalgebra::{Isometry3, Point3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use self::chamfer::{window_points, PointCloud};
use self::perturb::{Perturbation, PerturbationRange, DEFAULT_E_TILDE};
use self::window::{centred_window, gray_crop, grid_windows, render_planes, RenderPlanes};
use crate::eval::pose_error::PoseErrorError;
use crate::eval::AddsEvaluator;
use crate::geometry::model::ObjectModel;
use crate::geometry::Intrinsics;
use crate::linemod::templates::TemplatesError;
use crate::metric::{MetricIo, MetricIoError};
use crate::render::{
    CropWindow, RenderError, RenderInput, RenderInstance, RenderMesh, RenderOutput, RenderParams,
    Renderer,
};

pub use format::{read_metric_data, MetricDataHeader, MetricDataWriter};

/// k', perturbations per window (paper: 32).
pub const DEFAULT_PERTURBATIONS: usize = 32;
/// Default visible area that makes an object "contained" in a window, as a fraction of S².
pub const DEFAULT_MIN_OBJECT_FRACTION: f64 = 0.01;
/// Default number of grid passes per image.
pub const DEFAULT_GRID_PASSES: u32 = 1;
/// Perturbations redrawn when one leaves nothing rendered in the window.
pub const MAX_RESAMPLES: usize = 16;
/// Stream tags of the seeds (distinct streams for grid origins and windows).
const SEED_TAG_GRID: u64 = 0x6772_6964;
const SEED_TAG_WINDOW: u64 = 0x7769_6e64;

/// Errors of metric data generation and I/O.
#[derive(Debug, thiserror::Error)]
pub enum MetricDataError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// A data file is malformed or does not match its header.
    #[error("{path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// An input has the wrong size or content.
    #[error("{what}: {detail}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// A rendered depth does not fit the u16 depth code of the contract.
    #[error("rendered depth {depth_m} m does not fit the u16 depth code (training/metric_io.json crop.depth)")]
    DepthRange {
        /// The depth.
        depth_m: f32,
    },
    /// Shading a render failed.
    #[error("shading a render: {source}")]
    Shade {
        /// The error.
        #[source]
        source: TemplatesError,
    },
    /// Rendering a window failed.
    #[error("scene {scene_id}, window at ({x0}, {y0}): {source}")]
    Render {
        /// Scene id.
        scene_id: u32,
        /// Window left, px.
        x0: u32,
        /// Window top, px.
        y0: u32,
        /// The error.
        #[source]
        source: RenderError,
    },
    /// Every redrawn perturbation left the window without rendered points.
    #[error("scene {scene_id}, window at ({x0}, {y0}): {MAX_RESAMPLES} perturbations of object {object} left nothing rendered in the window")]
    NoPoints {
        /// Scene id.
        scene_id: u32,
        /// Window left, px.
        x0: u32,
        /// Window top, px.
        y0: u32,
        /// The perturbed object.
        object: usize,
    },
    /// The part model cannot be prepared.
    #[error("part {obj_id}: {detail}")]
    Part {
        /// BOP object id.
        obj_id: u32,
        /// What is wrong.
        detail: String,
    },
    /// The ADD-S evaluator rejected the model points.
    #[error("ADD-S of the part: {0}")]
    Adds(#[from] PoseErrorError),
    /// The pinned model contract is broken.
    #[error(transparent)]
    Contract(#[from] MetricIoError),
    /// The pose source failed.
    #[error("pose source {source_name}: {detail}")]
    PoseSource {
        /// Its name.
        source_name: &'static str,
        /// What failed.
        detail: String,
    },
}

/// Which crops are made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Multi-object windows on a grid (ours).
    #[default]
    Multi,
    /// One crop per object, only that object rendered ('Ours-s').
    Single,
}

/// Parameters of generation (defaults: the paper's).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricDataParams {
    /// k' ([`DEFAULT_PERTURBATIONS`]).
    pub perturbations: usize,
    /// ẽ, the perturbation range ([`perturb`], [`DEFAULT_E_TILDE`]).
    pub e_tilde: f64,
    /// Multi-object windows or single-object crops.
    pub variant: Variant,
    /// Contained-object threshold as a fraction of S² ([`DEFAULT_MIN_OBJECT_FRACTION`]).
    pub min_object_fraction: f64,
    /// Grid passes per image, each with a seeded origin ([`DEFAULT_GRID_PASSES`]).
    pub grid_passes: u32,
    /// Seed of every random draw.
    pub seed: u64,
}

impl Default for MetricDataParams {
    fn default() -> Self {
        Self {
            perturbations: DEFAULT_PERTURBATIONS,
            e_tilde: DEFAULT_E_TILDE,
            variant: Variant::Multi,
            min_object_fraction: DEFAULT_MIN_OBJECT_FRACTION,
            grid_passes: DEFAULT_GRID_PASSES,
            seed: 0,
        }
    }
}

/// One object of a window, at T⁰.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectMeta {
    /// Index of the object in the scene (its GT index for simulated scenes).
    pub index: u32,
    /// Visible pixels of the object in the window at T⁰.
    pub visible_px: u32,
    /// Rotation of T⁰, row-major.
    pub cam_r_obj: [f64; 9],
    /// Translation of T⁰, metres.
    pub cam_t_obj_m: [f64; 3],
}

/// One sample of a window: T⁰ (sample 0) or a perturbation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleMeta {
    /// The moved object (`None` for sample 0, T⁰ itself).
    pub target: Option<u32>,
    /// e_i: window Chamfer distance to the T⁰ render, metres.
    pub e_m: f64,
    /// ADD-S of the moved object to its T⁰, metres.
    pub adds_m: f64,
    /// Rotation angle of the perturbation, radians.
    pub rotation_rad: f64,
    /// Translation length of the perturbation, metres.
    pub translation_m: f64,
    /// Rotation of the moved object, row-major (`None` for sample 0).
    pub cam_r_obj: Option<[f64; 9]>,
    /// Translation of the moved object, metres (`None` for sample 0).
    pub cam_t_obj_m: Option<[f64; 3]>,
}

/// Where a record's window lies and what it holds (the JSON part of a record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowMeta {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Window left, full-image px.
    pub x0: u32,
    /// Window top, full-image px.
    pub y0: u32,
    /// The contained objects (those perturbed).
    pub objects: Vec<ObjectMeta>,
    /// K = k' + 1 samples, sample 0 = T⁰.
    pub samples: Vec<SampleMeta>,
}

/// One window: I_g and the K renders I_r (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct WindowRecord {
    /// Position and samples.
    pub meta: WindowMeta,
    /// u8 gray crop, S×S row-major.
    pub gray: Vec<u8>,
    /// Depth codes per sample, S×S each.
    pub depth: Vec<Vec<u16>>,
    /// n·v shading per sample, S×S each.
    pub shade: Vec<Vec<u8>>,
}

/// One camera image with what is known about it.
#[derive(Debug, Clone, Copy)]
pub struct SceneInput<'a> {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Intrinsics (and image size).
    pub intrinsics: Intrinsics,
    /// RGB8 image, row-major.
    pub rgb: &'a [u8],
    /// Ground-truth poses (simulated scenes; empty when unknown).
    pub gt_cam_t_obj: &'a [Isometry3<f64>],
    /// Dense high-quality depth, metres (`depth_hc/`), for a MoPR pose source.
    pub depth_hc_m: Option<&'a [f32]>,
}

/// Where T⁰ comes from. The metric learning stage takes MoPR's best poses on HC depth
/// (`glint metric-data --poses mopr`, the default: MoPR sits beside this module, so the binary
/// implements that source); [`GtPoseSource`] (the simulator's ground truth) is the oracle for
/// comparisons and fixtures.
pub trait PoseSource {
    /// Name written to the file header (`gt` or `mopr`).
    fn name(&self) -> &'static str;
    /// T⁰ of every object of the scene.
    ///
    /// # Errors
    /// Whatever keeps the source from posing the scene.
    fn initial_poses(
        &mut self,
        scene: &SceneInput<'_>,
    ) -> Result<Vec<Isometry3<f64>>, MetricDataError>;
}

/// T⁰ = the simulator's ground truth (an oracle; the appliance's own labels come from MoPR).
#[derive(Debug, Clone, Copy, Default)]
pub struct GtPoseSource;

impl PoseSource for GtPoseSource {
    fn name(&self) -> &'static str {
        "gt"
    }

    fn initial_poses(
        &mut self,
        scene: &SceneInput<'_>,
    ) -> Result<Vec<Isometry3<f64>>, MetricDataError> {
        if scene.gt_cam_t_obj.is_empty() {
            return Err(MetricDataError::PoseSource {
                source_name: "gt",
                detail: format!(
                    "scene {} image {} has no ground truth",
                    scene.scene_id, scene.im_id
                ),
            });
        }
        Ok(scene.gt_cam_t_obj.to_vec())
    }
}

/// The part, prepared once: render mesh, ADD-S evaluator, diameter, centre.
#[derive(Debug)]
pub struct MetricPart {
    /// BOP object id.
    pub obj_id: u32,
    /// Render mesh.
    pub mesh: RenderMesh,
    /// ADD-S over the model's surface samples.
    pub adds: AddsEvaluator,
    /// Diameter l_max, metres.
    pub diameter_m: f64,
}

impl MetricPart {
    /// Prepares `model`.
    ///
    /// # Errors
    /// A mesh the renderer rejects or a model without surface samples.
    pub fn new(model: &ObjectModel) -> Result<Self, MetricDataError> {
        let mesh = RenderMesh::new(&model.mesh)
            .map_err(|e| MetricDataError::Part { obj_id: model.obj_id, detail: e.to_string() })?;
        let adds = AddsEvaluator::new(&model.samples.points)?;
        Ok(Self { obj_id: model.obj_id, mesh, adds, diameter_m: model.diameter_m })
    }

    fn centre(&self) -> Point3<f64> {
        self.mesh.bounding_sphere().centre
    }
}

/// splitmix64 over a sequence of words: a well-mixed seed for one stream.
fn seed_of(words: &[u64]) -> u64 {
    words.iter().fold(0x853C_49E6_748F_EA9B, |acc, &w| {
        let mut z = (acc ^ w).wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    })
}

fn pose_meta(p: &Isometry3<f64>) -> ([f64; 9], [f64; 3]) {
    let r = p.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows = [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ];
    let t = p.translation.vector;
    (rows, [t.x, t.y, t.z])
}

/// A window to make and the objects rendered in it (indices into T⁰).
struct WindowJob {
    window: CropWindow,
    rendered: Vec<usize>,
}

/// The generator: the part, the contract and the parameters.
#[derive(Debug)]
pub struct MetricDataGenerator {
    io: MetricIo,
    part: MetricPart,
    params: MetricDataParams,
    window_px: u32,
    range: PerturbationRange,
    min_object_px: u32,
    render_params: RenderParams,
}

impl MetricDataGenerator {
    /// A generator for `part`.
    ///
    /// # Errors
    /// A broken contract, a diameter that gives no window size, or parameters out of range.
    pub fn new(part: MetricPart, params: MetricDataParams) -> Result<Self, MetricDataError> {
        let io = MetricIo::pinned()?;
        let window_px = io.window_px(part.diameter_m).ok_or_else(|| MetricDataError::Part {
            obj_id: part.obj_id,
            detail: format!("diameter {} m gives no window size", part.diameter_m),
        })?;
        let bad = |detail: String| MetricDataError::BadInput { what: "params", detail };
        if params.perturbations == 0 {
            return Err(bad("perturbations must be >= 1".into()));
        }
        if !(params.e_tilde.is_finite() && params.e_tilde > 0.0) {
            return Err(bad(format!("e_tilde {} must be > 0", params.e_tilde)));
        }
        if !(0.0..=1.0).contains(&params.min_object_fraction) || params.grid_passes == 0 {
            return Err(bad("min_object_fraction must be in [0, 1], grid_passes >= 1".into()));
        }
        let area = f64::from(window_px) * f64::from(window_px);
        let min_object_px = ((params.min_object_fraction * area).ceil() as u32).max(1);
        let range = PerturbationRange::from_e_tilde(params.e_tilde, part.diameter_m);
        let render_params = RenderParams { edges: false, ..RenderParams::default() };
        Ok(Self { io, part, params, window_px, range, min_object_px, render_params })
    }

    /// Window side S, px.
    pub fn window_px(&self) -> u32 {
        self.window_px
    }

    /// The part.
    pub fn part(&self) -> &MetricPart {
        &self.part
    }

    /// The parameters.
    pub fn params(&self) -> &MetricDataParams {
        &self.params
    }

    /// The header of a file made by this generator (`records` is filled in on write).
    pub fn header(
        &self,
        command: &str,
        pose_source: &str,
        image_width: u32,
        image_height: u32,
    ) -> MetricDataHeader {
        let k = self.params.perturbations + 1;
        MetricDataHeader {
            format: format::FORMAT_NAME.into(),
            version: format::FORMAT_VERSION,
            doc: format::LAYOUT_DOC.into(),
            variant: self.params.variant,
            pose_source: pose_source.into(),
            command: command.into(),
            seed: self.params.seed,
            glint_version: env!("CARGO_PKG_VERSION").into(),
            obj_id: self.part.obj_id,
            diameter_m: self.part.diameter_m,
            window_px: self.window_px,
            image_width,
            image_height,
            perturbations: self.params.perturbations,
            samples_per_window: k,
            e_tilde: self.params.e_tilde,
            translation_max_m: self.range.translation_max_m,
            rotation_max_rad: self.range.rotation_max_rad,
            min_object_px: self.min_object_px,
            grid_passes: self.params.grid_passes,
            depth_unit_m: self.io.crop.depth.unit_m,
            planes: MetricDataHeader::planes_for(self.window_px, k),
            records: 0,
        }
    }

    fn instances<'m>(&'m self, poses: &[Isometry3<f64>]) -> Vec<RenderInstance<'m>> {
        poses.iter().map(|&cam_t_obj| RenderInstance { mesh: &self.part.mesh, cam_t_obj }).collect()
    }

    fn jobs(
        &self,
        scene: &SceneInput<'_>,
        t0: &[Isometry3<f64>],
    ) -> Result<Vec<WindowJob>, MetricDataError> {
        let (k, s) = (&scene.intrinsics, self.window_px);
        match self.params.variant {
            Variant::Multi => {
                let mut starts = BTreeSet::new();
                for pass in 0..self.params.grid_passes {
                    let seed = seed_of(&[
                        self.params.seed,
                        u64::from(scene.scene_id),
                        u64::from(scene.im_id),
                        u64::from(pass),
                        SEED_TAG_GRID,
                    ]);
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    let offset = (rng.random_range(0..s), rng.random_range(0..s));
                    starts.extend(grid_windows(k, s, offset).iter().map(|w| (w.y0, w.x0)));
                }
                let all: Vec<usize> = (0..t0.len()).collect();
                Ok(starts
                    .into_iter()
                    .map(|(y0, x0)| WindowJob {
                        window: CropWindow { x0, y0, width: s, height: s },
                        rendered: all.clone(),
                    })
                    .collect())
            }
            Variant::Single => {
                let input =
                    RenderInput { intrinsics: *k, instances: &self.instances(t0), window: None };
                let mut renderer = Renderer::new();
                let full = renderer.render(&input, &self.render_params).map_err(|source| {
                    MetricDataError::Render { scene_id: scene.scene_id, x0: 0, y0: 0, source }
                })?;
                let centre = self.part.centre();
                Ok(full
                    .stats()
                    .iter()
                    .enumerate()
                    .filter(|(_, st)| st.pixel_count >= self.min_object_px)
                    .filter_map(|(i, _)| {
                        let uv = k.project(&(t0[i] * centre))?;
                        let window = centred_window(k, s, uv.x, uv.y)?;
                        Some(WindowJob { window, rendered: vec![i] })
                    })
                    .collect())
            }
        }
    }

    /// The records of one image: every kept window, in row-major window order (multi) or
    /// object order (single).
    ///
    /// # Errors
    /// Inputs of the wrong size, render failures, depths outside the depth code, or a window
    /// whose perturbations keep leaving it empty.
    pub fn scene_records(
        &self,
        scene: &SceneInput<'_>,
        t0: &[Isometry3<f64>],
    ) -> Result<Vec<WindowRecord>, MetricDataError> {
        let k = &scene.intrinsics;
        let pixels = k.width as usize * k.height as usize;
        if scene.rgb.len() != 3 * pixels {
            return Err(MetricDataError::BadInput {
                what: "rgb",
                detail: format!(
                    "{} bytes for a {}x{} RGB8 image",
                    scene.rgb.len(),
                    k.width,
                    k.height
                ),
            });
        }
        if self.window_px > k.width || self.window_px > k.height {
            return Err(MetricDataError::BadInput {
                what: "image",
                detail: format!(
                    "{}x{} is smaller than the window S = {}",
                    k.width, k.height, self.window_px
                ),
            });
        }
        let jobs = self.jobs(scene, t0)?;
        let records: Vec<Option<WindowRecord>> = jobs
            .par_iter()
            .map_init(Renderer::new, |renderer, job| self.window_record(renderer, scene, t0, job))
            .collect::<Result<_, _>>()?;
        Ok(records.into_iter().flatten().collect())
    }

    /// Renders `instances` into `win`: the rendered points and the quantized planes, or
    /// `None` when nothing is rendered.
    fn sample_of(
        &self,
        renderer: &mut Renderer,
        scene: &SceneInput<'_>,
        win: &CropWindow,
        instances: &[RenderInstance<'_>],
    ) -> Result<Option<(PointCloud, RenderPlanes)>, MetricDataError> {
        let input = RenderInput { intrinsics: scene.intrinsics, instances, window: Some(*win) };
        let out = renderer.render(&input, &self.render_params).map_err(|source| {
            MetricDataError::Render { scene_id: scene.scene_id, x0: win.x0, y0: win.y0, source }
        })?;
        self.cloud_and_planes(scene, win, out)
    }

    fn cloud_and_planes(
        &self,
        scene: &SceneInput<'_>,
        win: &CropWindow,
        out: &RenderOutput,
    ) -> Result<Option<(PointCloud, RenderPlanes)>, MetricDataError> {
        match PointCloud::new(window_points(&scene.intrinsics, win, out.depth_m())) {
            Some(cloud) => Ok(Some((cloud, render_planes(&self.io, out)?))),
            None => Ok(None),
        }
    }

    /// e of one perturbation (tests and diagnostics): the window Chamfer distance between the
    /// render of `t0` and that with object `target` moved by `p`; `None` when either render
    /// leaves the window empty.
    ///
    /// # Errors
    /// As [`MetricDataGenerator::scene_records`].
    pub fn window_error(
        &self,
        scene: &SceneInput<'_>,
        win: &CropWindow,
        t0: &[Isometry3<f64>],
        target: usize,
        p: &Perturbation,
    ) -> Result<Option<f64>, MetricDataError> {
        let mut renderer = Renderer::new();
        let mut instances = self.instances(t0);
        let Some((base, _)) = self.sample_of(&mut renderer, scene, win, &instances)? else {
            return Ok(None);
        };
        if let Some(inst) = instances.get_mut(target) {
            inst.cam_t_obj = p.apply(&t0[target], &self.part.centre());
        }
        let moved = self.sample_of(&mut renderer, scene, win, &instances)?;
        Ok(moved.map(|(cloud, _)| cloud.chamfer(&base)))
    }

    fn window_record(
        &self,
        renderer: &mut Renderer,
        scene: &SceneInput<'_>,
        t0: &[Isometry3<f64>],
        job: &WindowJob,
    ) -> Result<Option<WindowRecord>, MetricDataError> {
        let win = job.window;
        let render_err = |source| MetricDataError::Render {
            scene_id: scene.scene_id,
            x0: win.x0,
            y0: win.y0,
            source,
        };
        let base_poses: Vec<Isometry3<f64>> = job.rendered.iter().map(|&i| t0[i]).collect();
        let mut instances = self.instances(&base_poses);
        let input =
            RenderInput { intrinsics: scene.intrinsics, instances: &instances, window: Some(win) };
        let base = renderer.render(&input, &self.render_params).map_err(render_err)?;
        // Positions (in `job.rendered`) of the contained objects.
        let contained: Vec<usize> = base
            .stats()
            .iter()
            .enumerate()
            .filter(|(_, st)| st.pixel_count >= self.min_object_px)
            .map(|(pos, _)| pos)
            .collect();
        if contained.is_empty() {
            return Ok(None);
        }
        let objects = contained
            .iter()
            .map(|&pos| {
                let (cam_r_obj, cam_t_obj_m) = pose_meta(&base_poses[pos]);
                ObjectMeta {
                    index: job.rendered[pos] as u32,
                    visible_px: base.stats()[pos].pixel_count,
                    cam_r_obj,
                    cam_t_obj_m,
                }
            })
            .collect();
        let Some((base_cloud, base_planes)) = self.cloud_and_planes(scene, &win, base)? else {
            return Ok(None);
        };
        let seed = seed_of(&[
            self.params.seed,
            u64::from(scene.scene_id),
            u64::from(scene.im_id),
            u64::from(win.x0),
            u64::from(win.y0),
            self.params.variant as u64,
            SEED_TAG_WINDOW,
        ]);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut order = contained.clone();
        order.shuffle(&mut rng);
        let k = self.params.perturbations + 1;
        let mut samples = Vec::with_capacity(k);
        samples.push(SampleMeta {
            target: None,
            e_m: 0.0,
            adds_m: 0.0,
            rotation_rad: 0.0,
            translation_m: 0.0,
            cam_r_obj: None,
            cam_t_obj_m: None,
        });
        let (mut depth, mut shade) = (Vec::with_capacity(k), Vec::with_capacity(k));
        depth.push(base_planes.depth);
        shade.push(base_planes.shade);
        let centre = self.part.centre();
        for i in 1..k {
            let pos = order[(i - 1) % order.len()];
            let t0_target = base_poses[pos];
            let mut drawn = None;
            for _ in 0..MAX_RESAMPLES {
                let p = Perturbation::sample(&self.range, &mut rng);
                let pose = p.apply(&t0_target, &centre);
                instances[pos].cam_t_obj = pose;
                if let Some((cloud, planes)) = self.sample_of(renderer, scene, &win, &instances)? {
                    drawn = Some((p, pose, cloud, planes));
                    break;
                }
            }
            instances[pos].cam_t_obj = t0_target;
            let Some((p, pose, cloud, planes)) = drawn else {
                return Err(MetricDataError::NoPoints {
                    scene_id: scene.scene_id,
                    x0: win.x0,
                    y0: win.y0,
                    object: job.rendered[pos],
                });
            };
            let (cam_r_obj, cam_t_obj_m) = pose_meta(&pose);
            samples.push(SampleMeta {
                target: Some(job.rendered[pos] as u32),
                e_m: cloud.chamfer(&base_cloud),
                adds_m: self.part.adds.adds(&pose, &t0_target),
                rotation_rad: p.angle_rad,
                translation_m: p.translation_m.norm(),
                cam_r_obj: Some(cam_r_obj),
                cam_t_obj_m: Some(cam_t_obj_m),
            });
            depth.push(planes.depth);
            shade.push(planes.shade);
        }
        let gray = gray_crop(&self.io, scene.rgb, scene.intrinsics.width, &win)?;
        let meta = WindowMeta {
            scene_id: scene.scene_id,
            im_id: scene.im_id,
            x0: win.x0,
            y0: win.y0,
            objects,
            samples,
        };
        Ok(Some(WindowRecord { meta, gray, depth, shade }))
    }
}

#[cfg(test)]
mod tests;
