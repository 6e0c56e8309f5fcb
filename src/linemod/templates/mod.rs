//! LINE-2D templates rendered from a 3-D model (paper §III-B-1: the hypotheses of Case 2
//! come from templates of the CAD model; DESIGN.md §5.1; Hinterstoisser et al., ACCV 2012
//! §3.1 for the viewpoint sampling).
//!
//! [`TemplateSet::build`] renders the model from every viewpoint of [`TemplateSetParams`]
//! (subdivided icosahedron × in-plane rotations × distances, [`viewpoints`]), shades the
//! render by n·v into a grey 3-channel image ([`shade_render`]), crops it to the object's
//! bounding box + margin and extracts a template whose [`TemplateMetadata`] records the view
//! rotation, the distance and the offset from the template corner to the projected model
//! origin; so a match at (x, y) gives a full 6-D pose ([`pose_from_match`]).
//! [`TemplateSet::load_or_build`] caches the set on disk ([`cache`]).
//! [`TemplateSet::hypotheses`] turns the top-K matches of one instance into pose hypotheses.

pub mod cache;
mod hypotheses;
mod score;
mod verify;
pub mod viewpoints;

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2};
use rayon::prelude::*;

pub use cache::{cache_key, CacheReject};
pub use hypotheses::{
    observed_depth_median, pose_from_match, DepthCue, HypothesisParams, PoseHypothesis, SceneDepth,
};
pub use score::PoseScore;

use super::{extract_template, Line2dParams, LinemodError, Template, TemplateMetadata};
use crate::geometry::{Intrinsics, TriMesh};
use crate::render::{
    CropWindow, RenderError, RenderInput, RenderInstance, RenderMesh, RenderOutput, RenderParams,
    Renderer,
};
use crate::vision::{Image, Roi, VisionError};
pub use verify::{rank_by_depth, DepthCheckParams};

/// Grey level of a surface seen edge-on (n·v = 0); background is 0, so every silhouette pixel
/// has a step of at least this much (well above LINE-2D's strong threshold after blurring).
pub const SHADE_BASE: u8 = 90;
/// Added grey level for a surface facing the camera (|n·v| = 1).
pub const SHADE_GAIN: f32 = 165.0;
/// Largest icosahedron subdivision level (level 5 = 10 242 views).
pub const MAX_SUBDIVISIONS: u32 = 5;
/// Largest number of views (directions × in-plane × distances) a set may have.
pub const MAX_VIEWS: usize = 2_000_000;
/// Smallest accepted ratio of a template distance to the model's bounding-sphere radius (the
/// camera must be well outside the model).
pub const MIN_DISTANCE_OVER_RADIUS: f64 = 1.5;

/// Errors of model-template generation and pose hypotheses.
#[derive(Debug, thiserror::Error)]
pub enum TemplatesError {
    /// Rendering failed.
    #[error("rendering view {view}: {source}")]
    Render {
        /// View index.
        view: usize,
        /// The renderer's error.
        source: RenderError,
    },
    /// Preparing the render mesh failed.
    #[error("render mesh: {0}")]
    Mesh(RenderError),
    /// LINE-2D failed (other than too few features, which skips a view).
    #[error(transparent)]
    Linemod(#[from] LinemodError),
    /// An image operation failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// A parameter is out of range.
    #[error("invalid template-set parameter {field} = {value}")]
    InvalidParams {
        /// Field name.
        field: &'static str,
        /// Its value, printed.
        value: String,
    },
    /// Reading or writing the cache failed.
    #[error("template cache {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A template lacks the viewpoint metadata needed for a pose.
    #[error("template {template_id} has no viewpoint metadata")]
    MissingMetadata {
        /// Template index.
        template_id: usize,
    },
    /// An input does not fit (sizes, intrinsics).
    #[error("{what}: {detail}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
}

/// Viewpoint sampling and rendering parameters of a template set.
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateSetParams {
    /// Icosahedron subdivision level (0: 12 views 63° apart, 1: 42 views ≈ 32°, 2: 162 views
    /// ≈ 17°, 3: 642 views ≈ 8.6°). Default 2.
    pub subdivisions: u32,
    /// Only views from the model's upper hemisphere (z ≥ 0): for a top-down camera and parts
    /// resting on their base. Default `false` (bin-picked parts lie in any orientation).
    pub hemisphere: bool,
    /// In-plane (roll) step about the optical axis, radians. Default 15°.
    pub in_plane_step_rad: f64,
    /// Camera-to-origin distances, metres. Default 0.50, 0.60, 0.72, 0.86 m: a geometric
    /// series of ratio 1.2, so with LINE-2D's tolerance of roughly ±10 % of scale around each
    /// they cover 0.45–0.95 m, the sim camera's 0.5–0.9 m above the tote floor
    /// (`sim::camera::CameraParams`). (Issue #4: the former 0.45–0.65 m left the parts of
    /// the upper half of that range at a 15–30 % scale error and the GT rotation out of the
    /// top 50.)
    pub distances_m: Vec<f64>,
    /// Camera the templates are rendered with; match with images of the same camera.
    /// Default [`Intrinsics::d415_color_1280x720`].
    pub intrinsics: Intrinsics,
    /// Margin around the object's bounding box kept when cropping a view, px. Default 8.
    pub crop_margin_px: u32,
    /// LINE-2D parameters of extraction (and of the matching detector).
    pub line2d: Line2dParams,
}

impl Default for TemplateSetParams {
    fn default() -> Self {
        TemplateSetParams {
            subdivisions: 2,
            hemisphere: false,
            in_plane_step_rad: 15f64.to_radians(),
            distances_m: vec![0.50, 0.60, 0.72, 0.86],
            intrinsics: Intrinsics::d415_color_1280x720(),
            crop_margin_px: 8,
            line2d: Line2dParams::default(),
        }
    }
}

/// The default template distances cover camera-to-part distances of about this range, m;
/// other ranges get a geometric series of the same ratio ([`TemplateSetParams::distances_covering`]).
pub const DEFAULT_DISTANCE_COVERAGE_M: (f64, f64) = (0.45, 0.95);
/// Ratio of consecutive template distances (LINE-2D tolerates about ±10 % of scale).
pub const DISTANCE_RATIO: f64 = 1.2;
/// Anchor of the geometric distance series, m.
const DISTANCE_ANCHOR_M: f64 = 0.5;
/// Margin below the nearest distance covered by [`TemplateSetParams::distances_covering`].
const NEAR_MARGIN: f64 = 0.95;
/// Margin above the farthest distance covered.
const FAR_MARGIN: f64 = 1.1;

impl TemplateSetParams {
    /// Template distances covering camera-to-part distances `zmin_m..=zmax_m`: the defaults
    /// when the range lies inside [`DEFAULT_DISTANCE_COVERAGE_M`], else the geometric series
    /// of ratio [`DISTANCE_RATIO`] through 0.5 m spanning the range with a margin (images of
    /// a dataset, or a camera mounted nearer than the defaults assume).
    pub fn distances_covering(zmin_m: f64, zmax_m: f64) -> Vec<f64> {
        let (lo, hi) = DEFAULT_DISTANCE_COVERAGE_M;
        if zmin_m >= lo && zmax_m <= hi {
            return Self::default().distances_m;
        }
        let k = |z: f64| (z / DISTANCE_ANCHOR_M).ln() / DISTANCE_RATIO.ln();
        let k0 = k(zmin_m * NEAR_MARGIN).floor() as i32;
        let k1 = k(zmax_m * FAR_MARGIN).ceil() as i32;
        (k0..=k1).map(|i| DISTANCE_ANCHOR_M * DISTANCE_RATIO.powi(i)).collect()
    }

    /// Checks ranges.
    ///
    /// # Errors
    /// [`TemplatesError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), TemplatesError> {
        let bad = |field: &'static str, value: String| {
            Err(TemplatesError::InvalidParams { field, value })
        };
        if self.subdivisions > MAX_SUBDIVISIONS {
            return bad("subdivisions", self.subdivisions.to_string());
        }
        if !(self.in_plane_step_rad.is_finite()
            && self.in_plane_step_rad > 0.0
            && self.in_plane_step_rad <= std::f64::consts::TAU)
        {
            return bad("in_plane_step_rad", self.in_plane_step_rad.to_string());
        }
        if self.distances_m.is_empty()
            || self.distances_m.iter().any(|d| !(d.is_finite() && *d > 0.0))
        {
            return bad("distances_m", format!("{:?}", self.distances_m));
        }
        let k = &self.intrinsics;
        if Intrinsics::new(k.fx, k.fy, k.cx, k.cy, k.width, k.height).is_err() {
            return bad("intrinsics", format!("{k:?}"));
        }
        self.line2d.validate()?;
        let views = viewpoints::view_directions(self.subdivisions, self.hemisphere).len()
            * viewpoints::in_plane_angles(self.in_plane_step_rad).len()
            * self.distances_m.len();
        if views > MAX_VIEWS {
            return bad("views", views.to_string());
        }
        Ok(())
    }

    /// Feeds every field (and the shading constants) into the cache-key hash.
    pub(crate) fn hash_into(&self, h: &mut crate::hash::Fnv1a64) {
        h.u64(u64::from(self.subdivisions));
        h.u64(u64::from(self.hemisphere));
        h.f64(self.in_plane_step_rad);
        h.u64(self.distances_m.len() as u64);
        for d in &self.distances_m {
            h.f64(*d);
        }
        let k = &self.intrinsics;
        for v in [k.fx, k.fy, k.cx, k.cy] {
            h.f64(v);
        }
        h.u64(u64::from(k.width));
        h.u64(u64::from(k.height));
        h.u64(u64::from(self.crop_margin_px));
        let l = &self.line2d;
        h.f64(f64::from(l.weak_threshold));
        h.f64(f64::from(l.strong_threshold));
        h.u64(l.num_features as u64);
        h.u64(l.t_pyramid.len() as u64);
        for t in &l.t_pyramid {
            h.u64(*t as u64);
        }
        h.u64(u64::from(SHADE_BASE));
        h.f64(f64::from(SHADE_GAIN));
    }
}

/// Per-template facts beyond [`TemplateMetadata`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemplateView {
    /// Median rendered z-depth over the view's mask minus the origin distance, metres
    /// (negative: the visible surface is in front of the origin); used to refine the
    /// distance from observed depth ([`DepthCue`]).
    pub surface_offset_m: f64,
}

/// Consecutive templates `start..end` of one rendering distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceRun {
    /// Camera-to-origin distance of the run's templates, metres (NaN without metadata).
    pub distance_m: f64,
    /// First template index.
    pub start: usize,
    /// One past the last template index.
    pub end: usize,
}

/// Build (or load) facts of a template set.
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateSetStats {
    /// Views rendered (directions × in-plane × distances).
    pub views: usize,
    /// Templates kept.
    pub templates: usize,
    /// Views skipped because a pyramid level had too few strong border features (or the
    /// object was not visible).
    pub skipped_few_features: usize,
    /// Seconds spent building (rendering + extraction) when the set was built.
    pub build_seconds: f64,
    /// Size of the encoded set (the cache file), bytes.
    pub size_bytes: usize,
    /// Seconds spent loading the cache (0 when built).
    pub load_seconds: f64,
    /// Whether the set came from a valid cache file.
    pub from_cache: bool,
    /// Why an existing cache file was rejected and rebuilt, if one was.
    pub cache_rejected: Option<String>,
}

/// Templates of one model with their viewpoints.
#[derive(Debug, Clone)]
pub struct TemplateSet {
    templates: Vec<Template>,
    views: Vec<TemplateView>,
    /// View rotation of each template as a unit quaternion (identity without metadata), for
    /// nearest-view lookups ([`TemplateSet::nearest_template`]).
    view_rotations: Vec<UnitQuaternion<f64>>,
    params: TemplateSetParams,
    key: u64,
    sampling_step_rad: f64,
    stats: TemplateSetStats,
}

/// Grey 3-channel image of instance `id` of a render, shaded by |n·v| (the camera-frame
/// normal's z): `SHADE_BASE + SHADE_GAIN·|n_z|` on the instance, 0 elsewhere (other
/// instances included). Used for templates and for synthetic scenes alike.
///
/// # Errors
/// [`TemplatesError::BadInput`] when the render has no normals; image-size errors.
pub fn shade_render(
    out: &RenderOutput,
    id: Option<crate::render::InstanceId>,
) -> Result<Image<u8>, TemplatesError> {
    let normals = out.normals();
    let ids = out.instance_ids();
    if normals.len() != ids.len() || ids.is_empty() {
        return Err(TemplatesError::BadInput {
            what: "render",
            detail: "rendered without normals (RenderParams::normals = false)".into(),
        });
    }
    let mut im = Image::<u8>::zeros(out.width(), out.height(), 3)?;
    for ((px, n), &i) in im.data_mut().chunks_exact_mut(3).zip(normals).zip(ids) {
        let shown = match id {
            Some(id) => i == id,
            None => i != crate::render::NO_INSTANCE,
        };
        if shown {
            let v = (f32::from(SHADE_BASE) + SHADE_GAIN * n[2].abs()).round().min(255.0) as u8;
            px.fill(v);
        }
    }
    Ok(im)
}

/// The view rotation of every template (identity for a template without metadata).
fn view_rotations(templates: &[Template]) -> Vec<UnitQuaternion<f64>> {
    templates
        .iter()
        .map(|t| {
            t.metadata.as_ref().map_or(UnitQuaternion::identity(), |m| {
                UnitQuaternion::from_rotation_matrix(&m.cam_r_obj)
            })
        })
        .collect()
}

/// Median of a slice of positive depths (sorts it).
pub(crate) fn median(values: &mut [f32]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f32::total_cmp);
    Some(f64::from(*m))
}

/// One view to render.
struct ViewSpec {
    pose: Isometry3<f64>,
}

/// Per-thread scratch of the build.
struct BuildScratch {
    renderer: Renderer,
    depths: Vec<f32>,
}

impl TemplateSet {
    /// Renders and extracts every view of `params` (parallel over views, one [`Renderer`]
    /// per thread).
    ///
    /// # Errors
    /// Invalid parameters or mesh, a distance too close to the model, rendering errors.
    pub fn build(mesh: &TriMesh, params: &TemplateSetParams) -> Result<Self, TemplatesError> {
        let start = Instant::now();
        params.validate()?;
        let render_mesh = RenderMesh::new(mesh).map_err(TemplatesError::Mesh)?;
        let sphere = render_mesh.bounding_sphere();
        let radius = sphere.radius_m + sphere.centre.coords.norm();
        if let Some(d) = params.distances_m.iter().find(|&&d| d < MIN_DISTANCE_OVER_RADIUS * radius)
        {
            return Err(TemplatesError::InvalidParams {
                field: "distances_m",
                value: format!(
                    "{d} m is within {MIN_DISTANCE_OVER_RADIUS}× the model radius {radius} m"
                ),
            });
        }
        let dirs = viewpoints::view_directions(params.subdivisions, params.hemisphere);
        let angles = viewpoints::in_plane_angles(params.in_plane_step_rad);
        let mut specs = Vec::with_capacity(dirs.len() * angles.len() * params.distances_m.len());
        // Distance-major order: the templates of one distance are contiguous
        // ([`TemplateSet::distance_runs`]), so a depth-selected scale is a sub-slice.
        for &d in &params.distances_m {
            for dir in &dirs {
                for &a in &angles {
                    let r = viewpoints::view_rotation(dir, a);
                    let pose = Isometry3::from_parts(
                        Translation3::new(0.0, 0.0, d),
                        UnitQuaternion::from_rotation_matrix(&r),
                    );
                    specs.push(ViewSpec { pose });
                }
            }
        }
        let results: Vec<Result<Option<(Template, TemplateView)>, TemplatesError>> = specs
            .par_iter()
            .enumerate()
            .map_init(
                || BuildScratch { renderer: Renderer::new(), depths: Vec::new() },
                |s, (i, spec)| render_view(s, &render_mesh, radius, spec, params, i),
            )
            .collect();
        let mut templates = Vec::with_capacity(results.len());
        let mut views = Vec::with_capacity(results.len());
        let mut skipped = 0;
        for r in results {
            match r? {
                Some((t, v)) => {
                    templates.push(t);
                    views.push(v);
                }
                None => skipped += 1,
            }
        }
        let step = viewpoints::view_spacing_rad(&dirs).max(params.in_plane_step_rad);
        let key = cache_key(mesh, params);
        let build_seconds = start.elapsed().as_secs_f64();
        let view_rotations = view_rotations(&templates);
        let mut set = TemplateSet {
            view_rotations,
            stats: TemplateSetStats {
                views: specs.len(),
                templates: templates.len(),
                skipped_few_features: skipped,
                build_seconds,
                size_bytes: 0,
                load_seconds: 0.0,
                from_cache: false,
                cache_rejected: None,
            },
            templates,
            views,
            params: params.clone(),
            key,
            sampling_step_rad: step,
        };
        set.stats.size_bytes = set.encode().len();
        Ok(set)
    }

    /// The cache file name of a model + parameters inside `dir`.
    pub fn cache_path(dir: &Path, mesh: &TriMesh, params: &TemplateSetParams) -> PathBuf {
        dir.join(format!("templates_{:016x}.bin", cache_key(mesh, params)))
    }

    /// Loads the set from `dir` (file [`TemplateSet::cache_path`]) if a valid cache exists;
    /// otherwise builds it and writes the cache (atomically: temporary file + rename). A
    /// corrupt or mismatched file is rebuilt and overwritten; the reason is in
    /// [`TemplateSetStats::cache_rejected`].
    ///
    /// # Errors
    /// As [`TemplateSet::build`]; I/O errors creating `dir` or writing the file.
    pub fn load_or_build(
        mesh: &TriMesh,
        params: &TemplateSetParams,
        dir: &Path,
    ) -> Result<Self, TemplatesError> {
        params.validate()?;
        let path = Self::cache_path(dir, mesh, params);
        let key = cache_key(mesh, params);
        let mut rejected = None;
        match std::fs::read(&path) {
            Ok(bytes) => {
                let start = Instant::now();
                match cache::decode(&bytes, key, params.line2d.t_pyramid.len()) {
                    Ok(d) => {
                        let dirs =
                            viewpoints::view_directions(params.subdivisions, params.hemisphere);
                        let step =
                            viewpoints::view_spacing_rad(&dirs).max(params.in_plane_step_rad);
                        return Ok(TemplateSet {
                            view_rotations: view_rotations(&d.templates),
                            stats: TemplateSetStats {
                                views: d.info.views as usize,
                                templates: d.templates.len(),
                                skipped_few_features: d.info.skipped as usize,
                                build_seconds: d.info.build_seconds,
                                size_bytes: bytes.len(),
                                load_seconds: start.elapsed().as_secs_f64(),
                                from_cache: true,
                                cache_rejected: None,
                            },
                            templates: d.templates,
                            views: d.views,
                            params: params.clone(),
                            key,
                            sampling_step_rad: step,
                        });
                    }
                    Err(e) => rejected = Some(e.0),
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(TemplatesError::Io { path, source }),
        }
        let mut set = Self::build(mesh, params)?;
        set.stats.cache_rejected = rejected;
        set.write_cache(dir)?;
        Ok(set)
    }

    /// Writes the cache file into `dir` (created if missing); returns its path.
    ///
    /// # Errors
    /// [`TemplatesError::Io`].
    pub fn write_cache(&self, dir: &Path) -> Result<PathBuf, TemplatesError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TemplatesError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(format!("templates_{:016x}.bin", self.key));
        let tmp = dir.join(format!("templates_{:016x}.bin.tmp{}", self.key, std::process::id()));
        std::fs::write(&tmp, self.encode()).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        Ok(path)
    }

    fn encode(&self) -> Vec<u8> {
        cache::encode(
            self.key,
            self.params.line2d.t_pyramid.len(),
            cache::CachedInfo {
                views: self.stats.views as u32,
                skipped: self.stats.skipped_few_features as u32,
                build_seconds: self.stats.build_seconds,
            },
            &self.templates,
            &self.views,
        )
    }

    /// The templates (every one has [`Template::metadata`]).
    pub fn templates(&self) -> &[Template] {
        &self.templates
    }

    /// Per-template view facts, parallel to [`TemplateSet::templates`].
    pub fn views(&self) -> &[TemplateView] {
        &self.views
    }

    /// View rotations of the templates, parallel to [`TemplateSet::templates`].
    pub fn view_quaternions(&self) -> &[UnitQuaternion<f64>] {
        &self.view_rotations
    }

    /// The parameters.
    pub fn params(&self) -> &TemplateSetParams {
        &self.params
    }

    /// The cache key (model + parameters hash).
    pub fn key(&self) -> u64 {
        self.key
    }

    /// Build / load statistics.
    pub fn stats(&self) -> &TemplateSetStats {
        &self.stats
    }

    /// The rotation sampling step: the larger of the out-of-plane view spacing (largest
    /// nearest-neighbour angle between view directions) and the in-plane step, radians.
    pub fn sampling_step_rad(&self) -> f64 {
        self.sampling_step_rad
    }

    /// Runs of consecutive templates rendered at the same distance, in template order
    /// (one run per distance for a set built by [`TemplateSet::build`]).
    pub fn distance_runs(&self) -> Vec<DistanceRun> {
        let mut runs: Vec<DistanceRun> = Vec::new();
        for (i, t) in self.templates.iter().enumerate() {
            let d = t.metadata.as_ref().map_or(f64::NAN, |m| m.distance_m);
            match runs.last_mut() {
                Some(r) if r.distance_m == d => r.end = i + 1,
                _ => runs.push(DistanceRun { distance_m: d, start: i, end: i + 1 }),
            }
        }
        runs
    }

    /// A LINE-2D detector with the set's parameters (prepare scene images with it).
    ///
    /// # Errors
    /// Invalid LINE-2D parameters (validated at build, so only for a hand-edited set).
    pub fn detector(&self) -> Result<super::Detector, TemplatesError> {
        Ok(super::Detector::new(self.params.line2d.clone())?)
    }
}

/// Renders view `index` and extracts its template; `Ok(None)` when skipped.
fn render_view(
    s: &mut BuildScratch,
    mesh: &RenderMesh,
    radius_m: f64,
    spec: &ViewSpec,
    params: &TemplateSetParams,
    index: usize,
) -> Result<Option<(Template, TemplateView)>, TemplatesError> {
    let k = &params.intrinsics;
    let d = spec.pose.translation.vector.z;
    // The bounding sphere (about the origin, conservative) projects within this many pixels
    // of the principal point.
    let r_px = k.fx.max(k.fy) * radius_m / (d - radius_m).max(f64::EPSILON);
    let half = r_px.ceil() + f64::from(params.crop_margin_px) + 2.0;
    let clip = |c: f64, size: u32| {
        let lo = (c - half).floor().clamp(0.0, f64::from(size - 1)) as u32;
        let hi = (c + half).ceil().clamp(0.0, f64::from(size - 1)) as u32;
        (lo, hi - lo + 1)
    };
    let (x0, width) = clip(k.cx, k.width);
    let (y0, height) = clip(k.cy, k.height);
    let window = CropWindow { x0, y0, width, height };
    let instances = [RenderInstance { mesh, cam_t_obj: spec.pose }];
    let input = RenderInput { intrinsics: *k, instances: &instances, window: Some(window) };
    let rp = RenderParams { edges: false, ..RenderParams::default() };
    let out = s
        .renderer
        .render(&input, &rp)
        .map_err(|source| TemplatesError::Render { view: index, source })?;
    let Some(bbox) = out.stats().first().and_then(|st| st.bbox) else {
        return Ok(None);
    };
    let m = params.crop_margin_px;
    let cx0 = bbox.x_min.saturating_sub(m);
    let cy0 = bbox.y_min.saturating_sub(m);
    let cx1 = (bbox.x_max + m).min(width - 1);
    let cy1 = (bbox.y_max + m).min(height - 1);
    let roi = Roi {
        x: cx0 as usize,
        y: cy0 as usize,
        width: (cx1 - cx0 + 1) as usize,
        height: (cy1 - cy0 + 1) as usize,
    };
    let shaded = shade_render(out, Some(0))?.crop(roi)?;
    let ids = out.instance_ids();
    let mask_full = Image::from_vec(
        out.width(),
        out.height(),
        1,
        ids.iter().map(|&i| if i == 0 { 255u8 } else { 0 }).collect(),
    )?;
    let mask = mask_full.crop(roi)?;
    s.depths.clear();
    s.depths.extend(
        out.depth_m().iter().zip(ids).filter(|&(&z, &i)| i == 0 && z > 0.0).map(|(&z, _)| z),
    );
    let surface = median(&mut s.depths).map_or(0.0, |z| z - d);
    let mut t = match extract_template(&shaded, &mask, &params.line2d) {
        Ok(t) => t,
        Err(LinemodError::NotEnoughFeatures { .. }) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let crop_x = (x0 + cx0) as i32;
    let crop_y = (y0 + cy0) as i32;
    t.source_x += crop_x;
    t.source_y += crop_y;
    let origin = k.project(&Point3::from(spec.pose.translation.vector)).unwrap_or_default();
    t.metadata = Some(TemplateMetadata {
        cam_r_obj: spec.pose.rotation.to_rotation_matrix(),
        distance_m: d,
        origin_offset_px: Vector2::new(
            origin.x - f64::from(t.source_x),
            origin.y - f64::from(t.source_y),
        ),
    });
    Ok(Some((t, TemplateView { surface_offset_m: surface })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_distances_cover_the_observed_range() {
        let d0 = TemplateSetParams::default().distances_m;
        assert_eq!(TemplateSetParams::distances_covering(0.5, 0.9), d0);
        for (zmin, zmax) in [(1.1, 1.6), (0.3, 0.46)] {
            let d = TemplateSetParams::distances_covering(zmin, zmax);
            assert!(d.first().is_some_and(|&a| a <= zmin * NEAR_MARGIN), "{d:?}");
            assert!(d.last().is_some_and(|&b| b >= zmax * FAR_MARGIN), "{d:?}");
            assert!(d.windows(2).all(|w| (w[1] / w[0] - DISTANCE_RATIO).abs() < 1e-9));
        }
    }
}
