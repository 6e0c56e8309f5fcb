//! `glint reason`: MoPR (and its ablations and baselines) on a BOP dataset, written as BOP
//! results CSVs, optional candidate sets as JSON and previews (issue #12 items 5, 8, 10).
//!
//! Reads only what the appliance would have: colour, depth (`depth/` LC or `depth_hc/`), the
//! instance masks (`mask_pred/` or `mask_visib/`), the camera, the models, and from
//! `scene_gt.json` the object id of each scene's part type. Template sets are built with the
//! dataset's camera at distances covering the observed depths and cached on disk.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use image::RgbImage;
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::frame::{load_frame, DepthSource, LoadedFrame, MaskSource};
use glint::bop::BopDataset;
use glint::eval::{write_results_csv, Estimate};
use glint::experiments::reason_analysis::{ImageRecord, TraceRecord};
use glint::geometry::model::{ModelParams, ObjectModel};
use glint::geometry::NO_INSTANCE;
use glint::linemod::templates::{TemplateSet, TemplateSetParams};
use glint::metric::vote::{vote, VoteFrame};
use glint::mopr::baseline::{baseline, BaselineKind};
use glint::mopr::objective::StageSeconds;
use glint::mopr::{
    self, reason_incremental, Ablation, IncrementalParams, MixtureKind, MoprFrame, MoprOutput,
    MoprParams, Objective, PartModel, PartParams, PreviousFrame,
};
use glint::render::{viz, RenderInput, RenderInstance, RenderParams, Renderer};
use glint::results::{ReasoningMode, StoredPose};

/// Images sampled to find the depth range.
const DEPTH_RANGE_SAMPLE_IMAGES: usize = 20;
/// Contour thickness of previews, px.
const PREVIEW_CONTOUR_PX: u32 = 2;
/// GT contours in previews.
const PREVIEW_GT_RGB: [u8; 3] = [255, 255, 255];

/// A variant of the run: full MoPR, a Tab. 1 ablation or a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// Full MoPR (paper Tab. 1 row 6).
    Full,
    /// Row 1: Euclidean BGMM on rotation vectors (no Lie group), symmetry-aware.
    RotationVector,
    /// Row 2: Lie-group BGMM without symmetry awareness.
    NoSymmetry,
    /// Row 3: the original ELBO (Eq. 14) instead of Ẽ.
    OriginalElbo,
    /// Row 4: without the L* bounds (and without L*).
    NoBounds,
    /// Row 5: without the boundary likelihood p_B.
    NoBoundary,
    /// Without the collision likelihood p_C.
    NoCollision,
    /// Without occlusion EM (u fixed at 0.5).
    NoOcclusionEm,
    /// LINE-2D top-1 + ICP, no reasoning.
    Baseline,
    /// LINE-2D top-K + ICP, best by depth, no reasoning.
    BaselineDepth,
    /// Incremental MoPR (issue #14, DESIGN §5.5): each scene's first image in full, every
    /// later image from the previous image's result (pick sequences).
    Incremental,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Self::Full => "full",
            Self::RotationVector => "rotation-vector",
            Self::NoSymmetry => "no-symmetry",
            Self::OriginalElbo => "original-elbo",
            Self::NoBounds => "no-bounds",
            Self::NoBoundary => "no-boundary",
            Self::NoCollision => "no-collision",
            Self::NoOcclusionEm => "no-occlusion-em",
            Self::Baseline => "baseline",
            Self::BaselineDepth => "baseline-depth",
            Self::Incremental => "incremental",
        }
    }

    fn ablation(self) -> Ablation {
        let a = Ablation::default();
        match self {
            Self::RotationVector => Ablation { mixture: MixtureKind::RotationVector, ..a },
            Self::NoSymmetry => Ablation { mixture: MixtureKind::LieNoSymmetry, ..a },
            Self::OriginalElbo => Ablation { objective: Objective::OriginalElbo, ..a },
            Self::NoBounds => Ablation { objective: Objective::NoLinemod, ..a },
            Self::NoBoundary => Ablation { boundary: false, ..a },
            Self::NoCollision => Ablation { collision: false, ..a },
            Self::NoOcclusionEm => Ablation { occlusion_em: false, ..a },
            Self::Full | Self::Baseline | Self::BaselineDepth | Self::Incremental => a,
        }
    }
}

/// Depth folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DepthArg {
    /// `depth/` (the low-cost camera).
    Lc,
    /// `depth_hc/` (dense simulated depth).
    Hc,
}

/// Where the instance masks come from: `pred`, `gt`, `classical`, `model` or `model:PATH`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MasksArg {
    /// `mask_pred/` (the simulator's degraded masks).
    Pred,
    /// `mask_visib/` (GT visible masks).
    Gt,
    /// Computed from each frame's rgb + depth by the classical segmenter (issue #17).
    Classical,
    /// Computed from each frame's rgb + depth by the learned segmenter (issue #17): the given
    /// ONNX model, or the shipped one ([`glint::config::default_segment_model`]).
    Model(Option<PathBuf>),
}

impl std::str::FromStr for MasksArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "pred" => Ok(Self::Pred),
            "gt" => Ok(Self::Gt),
            "classical" => Ok(Self::Classical),
            "model" => Ok(Self::Model(None)),
            _ => match s.strip_prefix("model:") {
                Some(path) if !path.is_empty() => Ok(Self::Model(Some(PathBuf::from(path)))),
                _ => Err(format!(
                    "`{s}`: expected pred, gt, classical, model or model:PATH (an ONNX segmenter)"
                )),
            },
        }
    }
}

/// Options of `glint reason`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReasonArgs {
    /// BOP dataset root (models/ with models_info.json, split folders).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Results CSV (with several variants: one file per variant, `STEM_VARIANT.csv`).
    #[arg(long)]
    pub out: PathBuf,
    /// Depth: the camera's (lc) or the dense simulated one (hc).
    #[arg(long, value_enum, default_value = "lc")]
    pub depth: DepthArg,
    /// Instance masks: the simulator's degraded ones (pred), GT visible (gt), or computed from
    /// each frame by the classical segmenter (classical) or the learned one (model: the
    /// shipped models/segment/segment_fp32.onnx; model:PATH another; the runtime library is
    /// --ort-library or $ORT_DYLIB_PATH).
    #[arg(long, default_value = "pred", value_parser = clap::builder::ValueParser::new(str::parse::<MasksArg>))]
    pub masks: MasksArg,
    /// Write each image's typed results (candidate sets, diagnostics) as JSON here.
    #[arg(long)]
    pub candidates: Option<PathBuf>,
    /// Variants to run (comma-separated or repeated); default full.
    #[arg(long = "ablation", value_enum, value_delimiter = ',')]
    pub ablations: Vec<Variant>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of MoPR's sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write previews (estimated contours coloured by score | GT contours) here.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Template cache folder (default: the user cache folder).
    #[arg(long)]
    pub templates_cache: Option<PathBuf>,
    /// Only the first N scenes.
    #[arg(long)]
    pub max_scenes: Option<usize>,
    /// LINE-2D hypotheses drawn before depth keeps the top K (default K: the paper's step 3).
    #[arg(long)]
    pub hypothesis_pool: Option<usize>,
    /// Minimum score of a reported pose.
    #[arg(long)]
    pub min_score: Option<f64>,
    /// Which pose the bounds of Eq. 15 are tested on (default: sample).
    #[arg(long, value_enum)]
    pub bound_check: Option<BoundCheckArg>,
    /// Outer iterations N (default 5).
    #[arg(long)]
    pub outer_iterations: Option<usize>,
    /// CEM iterations M (default 5).
    #[arg(long)]
    pub cem_iterations: Option<usize>,
    /// LINE-2D against the colour image instead of the instance masks.
    #[arg(long)]
    pub rgb_linemod: bool,
    /// Clip of each nearest-neighbour distance of L_D, mm (default: the library's).
    #[arg(long)]
    pub chamfer_clip_mm: Option<f64>,
    /// L_D threshold, mm (default 7; the paper's is 5).
    #[arg(long)]
    pub depth_threshold_mm: Option<f64>,
    /// Pick-sequence datasets (issue #14): reason each scene's first image in full and every
    /// later one incrementally from the previous image's result (the `incremental` variant;
    /// `--ablation full,incremental` runs both on the same images in one process and prints
    /// the time per incremental update against the full run's).
    #[arg(long)]
    pub incremental: bool,
    /// Outer iterations of an incremental update (default: `IncrementalParams`' 1).
    #[arg(long)]
    pub incremental_outer_iterations: Option<usize>,
    /// CEM rounds of an object refined in an incremental update (default 1).
    #[arg(long)]
    pub incremental_cem_iterations: Option<usize>,
    /// Keep unchanged instances the previous image could not pose unposed instead of
    /// reasoning about them again (`IncrementalParams::unposed_retries` 0).
    #[arg(long, conflicts_with = "incremental_unposed_retries")]
    pub incremental_no_retry: bool,
    /// Updates in a row an unchanged instance without a pose is reasoned again (default
    /// `IncrementalParams`' 1; the count restarts when something near it changes).
    #[arg(long)]
    pub incremental_unposed_retries: Option<u32>,
    /// Updates in a row an unchanged pose scoring below the keep score is re-scored
    /// (default `IncrementalParams`' 1; `u32::MAX` = every update, as before issue #14's
    /// speed fix).
    #[arg(long)]
    pub incremental_rescores: Option<u32>,
    /// Let a refinement of an unchanged instance (no pose before, or a low-scored one) that
    /// keeps no candidate escalate to LINE-2D and the full CEM
    /// (`IncrementalParams::escalate_unchanged`; default: it keeps its previous result).
    #[arg(long)]
    pub incremental_escalate_unchanged: bool,
    /// Previous poses scoring below this are re-scored, not kept, in an incremental update
    /// (default `IncrementalParams`' 0.5).
    #[arg(long)]
    pub incremental_keep_min_score: Option<f64>,
    /// Re-run every object in every outer iteration, as Algorithm 1 is written, instead of
    /// skipping objects whose context has not changed (`MoprParams::skip_settled`).
    #[arg(long)]
    pub no_skip_settled: bool,
    /// The perceptual metric: with `--metric MODEL` each object's final pose is its
    /// candidates' vote winner (paper §III-C) instead of the best Ẽ.
    #[command(flatten)]
    pub metric: super::vote::MetricArgs,
}

/// The user cache folder of glint (`$XDG_CACHE_HOME/glint`, else `~/.cache/glint`).
pub fn cache_dir() -> PathBuf {
    glint::config::user_cache_dir()
}

/// Median mask depths of a sample of images: the range the templates must cover.
fn depth_range(
    frames: &[(u32, u32)],
    scenes: &BTreeMap<u32, glint::bop::dataset::BopScene>,
    depth: DepthSource,
    masks: MaskSource,
) -> anyhow::Result<(f64, f64)> {
    let step = frames.len().div_ceil(DEPTH_RANGE_SAMPLE_IMAGES).max(1);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &(s, im) in frames.iter().step_by(step) {
        let f = load_frame(&scenes[&s], im, depth, masks)?;
        let mut per: BTreeMap<u32, Vec<f32>> = BTreeMap::new();
        for (&id, &z) in f.masks.iter().zip(&f.depth_m) {
            if id != NO_INSTANCE && z > 0.0 {
                per.entry(id).or_default().push(z);
            }
        }
        for mut v in per.into_values() {
            let mid = v.len() / 2;
            let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
            lo = lo.min(f64::from(*m));
            hi = hi.max(f64::from(*m));
        }
    }
    anyhow::ensure!(hi > 0.0, "no valid depth inside any mask of the sampled images");
    Ok((lo, hi))
}

/// The parts `obj_ids` of a dataset, with LINE-2D templates for its camera at distances
/// covering the depths observed in `frames` (cached in `cache`).
pub(super) fn dataset_parts(
    ds: &BopDataset,
    scenes: &BTreeMap<u32, glint::bop::dataset::BopScene>,
    frames: &[(u32, u32)],
    (depth, masks): (DepthSource, MaskSource),
    obj_ids: &[u32],
    cache: &Path,
) -> anyhow::Result<BTreeMap<u32, PartModel>> {
    anyhow::ensure!(
        !obj_ids.is_empty(),
        "scene_gt.json names no object: which part does the tote hold?"
    );
    let &(s0, im0) = frames.first().context("no images")?;
    let first = load_frame(&scenes[&s0], im0, depth, masks)?;
    let (zmin, zmax) = depth_range(frames, scenes, depth, masks)?;
    let mut tparams =
        TemplateSetParams { intrinsics: first.intrinsics, ..TemplateSetParams::default() };
    tparams.distances_m = TemplateSetParams::distances_covering(zmin, zmax);
    let mut parts: BTreeMap<u32, PartModel> = BTreeMap::new();
    for &obj in obj_ids {
        let model = ObjectModel::from_bop(&ds.models_dir(), obj, &ModelParams::default())
            .with_context(|| format!("loading model {obj}"))?;
        eprintln!(
            "templates for obj {obj} ({} distances {:?} m) ...",
            tparams.distances_m.len(),
            tparams.distances_m
        );
        let templates = TemplateSet::load_or_build(&model.mesh, &tparams, cache)
            .with_context(|| format!("templates of obj {obj}"))?;
        let part = PartModel::new(model, templates, &PartParams::default())?;
        parts.insert(obj, part);
    }
    Ok(parts)
}

/// `--bound-check` ([`mopr::BoundCheck`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BoundCheckArg {
    /// The sample drawn from SaL-BGMM, before local ICP.
    Sample,
    /// The refined candidate, after local ICP.
    Candidate,
}

fn mopr_params(args: &ReasonArgs, variant: Variant) -> MoprParams {
    let mut p =
        MoprParams { seed: args.seed, ablation: variant.ablation(), ..MoprParams::default() };
    if let Some(n) = args.hypothesis_pool {
        p.hypothesis_pool = n.max(p.samples);
    }
    if let Some(s) = args.min_score {
        p.min_score = s;
    }
    if let Some(b) = args.bound_check {
        p.bound_check = match b {
            BoundCheckArg::Sample => mopr::BoundCheck::Sample,
            BoundCheckArg::Candidate => mopr::BoundCheck::Candidate,
        };
    }
    if let Some(n) = args.outer_iterations {
        p.outer_iterations = n;
    }
    if let Some(n) = args.cem_iterations {
        p.cem_iterations = n;
    }
    if args.rgb_linemod {
        p.linemod_source = mopr::LinemodSource::Rgb;
    }
    if let Some(mm) = args.chamfer_clip_mm {
        p.chamfer_clip_m = mm / 1000.0;
    }
    if let Some(mm) = args.depth_threshold_mm {
        p.depth_threshold_m = mm / 1000.0;
    }
    if args.no_skip_settled {
        p.skip_settled = false;
    }
    p
}

fn preview(
    frame: &LoadedFrame,
    out: &MoprOutput,
    parts: &BTreeMap<u32, PartModel>,
    path: &Path,
) -> anyhow::Result<()> {
    let k = frame.intrinsics;
    let base =
        RgbImage::from_raw(k.width, k.height, frame.rgb.clone()).context("colour image size")?;
    let mut renderer = Renderer::new();
    let rp = RenderParams { normals: false, ..RenderParams::default() };
    let draw = |img: &mut RgbImage,
                poses: &[(u32, nalgebra::Isometry3<f64>, [u8; 3])],
                renderer: &mut Renderer|
     -> anyhow::Result<()> {
        let instances: Vec<RenderInstance<'_>> = poses
            .iter()
            .filter_map(|(obj, pose, _)| {
                parts.get(obj).map(|p| RenderInstance { mesh: &p.mesh, cam_t_obj: *pose })
            })
            .collect();
        let colours: Vec<Option<[u8; 3]>> = poses
            .iter()
            .filter(|(obj, _, _)| parts.contains_key(obj))
            .map(|(_, _, c)| Some(*c))
            .collect();
        if instances.is_empty() {
            return Ok(());
        }
        let o = renderer
            .render(&RenderInput { intrinsics: k, instances: &instances, window: None }, &rp)?;
        viz::draw_contours(img, o, &colours, PREVIEW_CONTOUR_PX);
        Ok(())
    };
    let mut est = base.clone();
    let poses: Vec<_> = out
        .results
        .objects
        .iter()
        .map(|o| (o.obj_id, o.cam_t_obj(), viz::score_colour(o.score)))
        .collect();
    draw(&mut est, &poses, &mut renderer)?;
    let sheet = if frame.gt.is_empty() {
        est
    } else {
        let mut gt = base;
        let poses: Vec<_> = frame.gt.iter().map(|(obj, p)| (*obj, *p, PREVIEW_GT_RGB)).collect();
        draw(&mut gt, &poses, &mut renderer)?;
        let mut s = RgbImage::new(2 * k.width, k.height);
        image::imageops::replace(&mut s, &est, 0, 0);
        image::imageops::replace(&mut s, &gt, i64::from(k.width), 0);
        s
    };
    viz::save_png(&sheet, path)?;
    Ok(())
}

/// `glint reason`.
pub fn reason(args: &ReasonArgs) -> anyhow::Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting the thread count")?;
    }
    let mut variants = args.ablations.clone();
    if args.incremental && !variants.contains(&Variant::Incremental) {
        variants.push(Variant::Incremental);
    }
    if variants.is_empty() {
        variants.push(Variant::Full);
    }
    let depth = match args.depth {
        DepthArg::Lc => DepthSource::LowCost,
        DepthArg::Hc => DepthSource::HighQuality,
    };
    let masks = match &args.masks {
        MasksArg::Pred => MaskSource::Predicted,
        MasksArg::Gt => MaskSource::GroundTruth,
        // Masks for the template depth range; each frame's are replaced below.
        MasksArg::Classical | MasksArg::Model(_) => MaskSource::Predicted,
    };
    let segmenter = match &args.masks {
        MasksArg::Model(path) => {
            let path = path.clone().unwrap_or_else(glint::config::default_segment_model);
            let runtime = glint::segment::SegmentRuntime {
                library: args.metric.ort_library.clone(),
                ..Default::default()
            };
            Some(glint::segment::SegmentModel::load(&path, &runtime)?)
        }
        _ => None,
    };
    let ds = BopDataset::open(&args.dataset)?;
    let mut scene_ids = ds.scene_ids(&args.split)?;
    if let Some(n) = args.max_scenes {
        scene_ids.truncate(n);
    }
    anyhow::ensure!(
        !scene_ids.is_empty(),
        "no scenes in split {} of {}",
        args.split,
        args.dataset.display()
    );
    let mut scenes = BTreeMap::new();
    let mut frames = Vec::new();
    for &s in &scene_ids {
        let scene = ds.load_scene(&args.split, s)?;
        for im in scene.image_ids() {
            frames.push((s, im));
        }
        scenes.insert(s, scene);
    }
    // Parts: every obj_id of the scenes' GT, with templates for the dataset's camera.
    let mut obj_ids: Vec<u32> = Vec::new();
    for scene in scenes.values() {
        for list in scene.gt.values() {
            obj_ids.extend(list.iter().map(|g| g.obj_id));
        }
    }
    obj_ids.sort_unstable();
    obj_ids.dedup();
    let cache = args.templates_cache.clone().unwrap_or_else(|| cache_dir().join("templates"));
    let parts = dataset_parts(&ds, &scenes, &frames, (depth, masks), &obj_ids, &cache)?;
    let metric = args.metric.load()?;
    let vote_params = args.metric.params();
    if let Some(d) = &args.candidates {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    if let Some(d) = &args.preview {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let bar = ProgressBar::new((frames.len() * variants.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} images, {elapsed} elapsed, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("reason");
    let mut per_variant: Vec<Vec<Estimate>> = vec![Vec::new(); variants.len()];
    let mut seconds = vec![0.0f64; variants.len()];
    let mut prepare_seconds = vec![0.0f64; variants.len()];
    let mut stages = vec![StageSeconds::default(); variants.len()];
    let mut times = FrameTimes::new(variants.len());
    let mut previous: Option<(u32, LoadedFrame, MoprOutput)> = None;
    for &(s, im) in &frames {
        let mut frame = load_frame(&scenes[&s], im, depth, masks)
            .with_context(|| format!("scene {s} image {im}"))?;
        if args.masks == MasksArg::Classical {
            super::segment::use_classical_masks(&mut frame)?;
        }
        if let Some(model) = &segmenter {
            frame.masks = super::segment::model_segmentation(&frame, model)?.masks;
        }
        let mf = MoprFrame {
            intrinsics: frame.intrinsics,
            rgb: &frame.rgb,
            depth_m: &frame.depth_m,
            masks: &frame.masks,
        };
        // The parts of the whole scene (a pick sequence keeps one part list over its images,
        // which incremental runs rely on).
        let these: Vec<&PartModel> =
            scene_obj_ids(&scenes[&s]).iter().filter_map(|o| parts.get(o)).collect();
        anyhow::ensure!(!these.is_empty(), "scene {s} image {im}: no GT object id to reason about");
        for (vi, &variant) in variants.iter().enumerate() {
            bar.set_message(format!("{} scene {s}", variant.name()));
            let params = mopr_params(args, variant);
            let mut changes = None;
            let mut out = match variant {
                Variant::Baseline => baseline(&mf, &these, &params, BaselineKind::Top1Icp)?,
                Variant::BaselineDepth => {
                    baseline(&mf, &these, &params, BaselineKind::DepthRankedIcp)?
                }
                Variant::Incremental => match previous.as_ref().filter(|p| p.0 == s) {
                    Some((_, pf, po)) => {
                        let pf = PreviousFrame {
                            intrinsics: pf.intrinsics,
                            depth_m: &pf.depth_m,
                            masks: &pf.masks,
                            output: po,
                        };
                        let mut inc = IncrementalParams::default();
                        if let Some(n) = args.incremental_outer_iterations {
                            inc.outer_iterations = n;
                        }
                        if let Some(n) = args.incremental_cem_iterations {
                            inc.warm_cem_iterations = n;
                        }
                        if args.incremental_no_retry {
                            inc.unposed_retries = 0;
                        }
                        if let Some(n) = args.incremental_unposed_retries {
                            inc.unposed_retries = n;
                        }
                        if let Some(n) = args.incremental_rescores {
                            inc.doubtful_rescores = n;
                        }
                        inc.escalate_unchanged |= args.incremental_escalate_unchanged;
                        if let Some(x) = args.incremental_keep_min_score {
                            inc.keep_min_score = x;
                        }
                        let inc_out = reason_incremental(&pf, &mf, &these, &params, &inc)?;
                        changes = Some(serde_json::to_value(&inc_out.changes)?);
                        inc_out.output
                    }
                    None => mopr::reason(&mf, &these, &params)?,
                },
                _ => mopr::reason(&mf, &these, &params)?,
            };
            if let Some(m) = &metric {
                let vote_start = std::time::Instant::now();
                let vp = super::vote::vote_parts(
                    these.iter().map(|p| (p.obj_id(), &p.mesh, p.model.diameter_m)),
                );
                let vf = VoteFrame { intrinsics: frame.intrinsics, rgb: &frame.rgb };
                vote(&vf, &mut out.results, &vp, m, &vote_params)
                    .with_context(|| format!("voting on scene {s} image {im}"))?;
                out.timings.total_seconds += vote_start.elapsed().as_secs_f64();
            }
            seconds[vi] += out.timings.total_seconds;
            times.record(vi, (s, im), &out);
            if variant == Variant::Incremental {
                previous = Some((s, frame.clone(), out.clone()));
            }
            prepare_seconds[vi] += out.timings.prepare_seconds;
            stages[vi].add(&out.timings.stages);
            for o in &out.results.objects {
                per_variant[vi].push(Estimate {
                    scene_id: s,
                    im_id: im,
                    obj_id: o.obj_id,
                    score: o.score,
                    cam_t_obj: o.cam_t_obj(),
                    time_s: out.timings.total_seconds,
                });
            }
            let suffix =
                if variants.len() > 1 { format!("_{}", variant.name()) } else { String::new() };
            if let Some(d) = &args.candidates {
                let path = d.join(format!("{s:06}_{im:06}{suffix}.json"));
                let traces: Vec<TraceRecord> = out
                    .objects
                    .iter()
                    .map(|t| TraceRecord {
                        mask_id: t.mask_id,
                        hypotheses: t.hypotheses.iter().map(StoredPose::from_isometry).collect(),
                        candidates: t
                            .candidates
                            .iter()
                            .map(|c| StoredPose::from_isometry(&c.cam_t_obj))
                            .collect(),
                    })
                    .collect();
                let record = ImageRecord {
                    scene_id: s,
                    im_id: im,
                    variant: variant.name().to_string(),
                    results: out.results.to_json()?,
                    occlusion_history: out.occlusion_history.clone(),
                    traces,
                    changes,
                };
                std::fs::write(&path, serde_json::to_vec(&record)?)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            if let Some(d) = &args.preview {
                preview(&frame, &out, &parts, &d.join(format!("{s:06}_{im:06}{suffix}.png")))?;
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    for (vi, variant) in variants.iter().enumerate() {
        let path = if variants.len() > 1 {
            let stem = args
                .out
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "results".into());
            args.out.with_file_name(format!("{stem}_{}.csv", variant.name()))
        } else {
            args.out.clone()
        };
        write_results_csv(&path, &per_variant[vi])?;
        println!(
            "{:>16}: {} poses in {} images, {:.2} s per image -> {}",
            variant.name(),
            per_variant[vi].len(),
            frames.len(),
            seconds[vi] / frames.len() as f64,
            path.display()
        );
    }
    print_stage_table(&variants, &seconds, &prepare_seconds, &stages, frames.len());
    times.print_incremental(&variants);
    Ok(())
}

/// Every object id of a scene's GT, over all its images.
fn scene_obj_ids(scene: &glint::bop::dataset::BopScene) -> Vec<u32> {
    let mut ids: Vec<u32> = scene.gt.values().flatten().map(|g| g.obj_id).collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// Wall seconds and reasoning mode per variant and image (issue #14 item 3: the time per
/// incremental update against the full run on the same images).
struct FrameTimes {
    per_variant: Vec<BTreeMap<(u32, u32), (f64, ReasoningMode)>>,
}

impl FrameTimes {
    fn new(variants: usize) -> Self {
        Self { per_variant: vec![BTreeMap::new(); variants] }
    }

    fn record(&mut self, vi: usize, key: (u32, u32), out: &MoprOutput) {
        let mode = out.results.diagnostics.as_ref().map_or(ReasoningMode::Full, |d| d.mode);
        self.per_variant[vi].insert(key, (out.timings.total_seconds, mode));
    }

    fn print_incremental(&self, variants: &[Variant]) {
        let Some(inc) = variants.iter().position(|&v| v == Variant::Incremental) else {
            return;
        };
        let updates: Vec<(&(u32, u32), f64, ReasoningMode)> = self.per_variant[inc]
            .iter()
            .filter(|(_, (_, m))| *m != ReasoningMode::Full)
            .map(|(k, (t, m))| (k, *t, *m))
            .collect();
        if updates.is_empty() {
            println!("incremental: no image after a scene's first (not a pick-sequence dataset?)");
            return;
        }
        let fallbacks =
            updates.iter().filter(|(_, _, m)| *m == ReasoningMode::IncrementalFallback).count();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let inc_s: Vec<f64> = updates.iter().map(|u| u.1).collect();
        let mut line = format!(
            "incremental: {} updates ({} fell back to full), {:.3} s per update (median {:.3})",
            updates.len(),
            fallbacks,
            mean(&inc_s),
            median_of(&inc_s)
        );
        if let Some(full) = variants.iter().position(|&v| v == Variant::Full) {
            let full_s: Vec<f64> = updates
                .iter()
                .filter_map(|u| self.per_variant[full].get(u.0))
                .map(|f| f.0)
                .collect();
            if full_s.len() == updates.len() && mean(&inc_s) > 0.0 {
                line.push_str(&format!(
                    "; full on the same images {:.3} s: {:.1}x faster",
                    mean(&full_s),
                    mean(&full_s) / mean(&inc_s)
                ));
            }
        }
        println!("{line}");
    }
}

fn median_of(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(0.0)
}

/// Issue #12 item 9: wall seconds per image of each variant and the per-stage split
/// (thread-seconds per image: the parallel stages sum over worker threads).
fn print_stage_table(
    variants: &[Variant],
    wall: &[f64],
    prepare: &[f64],
    stages: &[StageSeconds],
    images: usize,
) {
    let per = |x: f64| x / images.max(1) as f64;
    let mut header = format!("{:<16}{:>8}{:>9}", "variant", "wall s", "prepare");
    for (name, _) in StageSeconds::default().rows() {
        header.push_str(&format!("{name:>15}"));
    }
    println!("per image (stages in thread-seconds):");
    println!("{header}");
    for (vi, v) in variants.iter().enumerate() {
        let mut row = format!("{:<16}{:>8.2}{:>9.2}", v.name(), per(wall[vi]), per(prepare[vi]));
        for (_, secs) in stages[vi].rows() {
            row.push_str(&format!("{:>15.2}", per(secs)));
        }
        println!("{row}");
    }
    if let (Some(full), Some(base)) = (
        variants.iter().position(|&v| v == Variant::Full),
        variants.iter().position(|&v| v == Variant::Baseline),
    ) {
        if wall[base] > 0.0 {
            println!("full / baseline wall time: {:.2}", wall[full] / wall[base]);
        }
    }
}

/// Where the candidate sets of a `glint reason --candidates` run are, and what they were made
/// from (`glint analyze-reason`, `glint vote`).
#[derive(Debug, Clone, clap::Args)]
pub struct CandidateSetArgs {
    /// BOP dataset root the candidate sets were made from.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// The folder `glint reason --candidates` wrote.
    #[arg(long)]
    pub candidates: PathBuf,
}

/// Options of `glint analyze-reason`.
#[derive(Debug, Clone, clap::Args)]
pub struct AnalyzeReasonArgs {
    /// The candidate sets.
    #[command(flatten)]
    pub set: CandidateSetArgs,
    /// Variant to analyze.
    #[arg(long, value_enum, default_value = "full")]
    pub variant: Variant,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// `glint analyze-reason`: where each GT instance is lost, and the occlusion-latent agreement.
pub fn analyze_reason(args: &AnalyzeReasonArgs) -> anyhow::Result<()> {
    let ds = BopDataset::open(&args.set.dataset)?;
    let a = glint::experiments::reason_analysis::analyze(
        &ds,
        &args.set.split,
        &args.set.candidates,
        args.variant.name(),
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&a)?);
        return Ok(());
    }
    println!("GT instances >= 10 % visible: {}", a.instances);
    let pct = |n: usize| if a.instances == 0 { 0.0 } else { 100.0 * n as f64 / a.instances as f64 };
    for (fate, n) in &a.fates {
        println!("  {fate:<28} {n:>5}  {:>5.1} %", pct(*n));
    }
    println!("per object:");
    for (obj, fates) in &a.fates_by_object {
        let total: usize = fates.values().sum();
        let row: Vec<String> = fates.iter().map(|(f, n)| format!("{f} {n}")).collect();
        println!("  obj {obj:>3} ({total:>3}): {}", row.join(", "));
    }
    println!("occlusion latents agreeing with the GT front/back relation:");
    for (step, (pairs, agree)) in a.occlusion_agreement.iter().enumerate() {
        let label =
            if step == 0 { "initial (0.5)".to_string() } else { format!("after {step} E-step(s)") };
        let rate = if *pairs == 0 { 0.0 } else { 100.0 * agree / *pairs as f64 };
        println!("  {label:<20} {rate:>5.1} % of {pairs} pairs");
    }
    Ok(())
}
