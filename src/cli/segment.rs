//! `glint segment-eval` (issue #17 item 5): the instance-mask quality of the simulator's
//! degraded masks (`mask_pred/`), of the classical segmenter ([`glint::segment::classical`])
//! and of learned segmenters (`--model`, [`glint::segment::model`])
//! against the GT visible masks (`mask_visib/`): COCO-style mask AP50 / AP75 and the mean IoU
//! of each GT instance with its best prediction, over instances with `visib_fract` ≥
//! `--min-visib`. Also the classical masks `glint reason --masks classical` reasons on.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use image::{Rgb, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::dataset::BopScene;
use glint::bop::frame::{load_frame, DepthSource, LoadedFrame, MaskSource};
use glint::bop::BopDataset;
use glint::eval::mask_ap::DEFAULT_MIN_VISIB;
use glint::eval::{ImageMasks, MaskApAccumulator, MaskApParams, MaskApReport};
use glint::geometry::InstanceId;
use glint::render::overlay::draw_mask_layer;
use glint::render::viz;
use glint::segment::classical::{self, ClassicalParams};
use glint::segment::{SegmentFrame, SegmentModel, SegmentRuntime, Segmentation};

use super::reason::DepthArg;

/// Weight of the instance colour over the image in the preview overlay.
const PREVIEW_OVERLAY_ALPHA: f32 = 0.6;

/// Options of `glint segment-eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct SegmentEvalArgs {
    /// BOP dataset root (split folders with rgb/, depth/, mask_visib/, mask_pred/).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Depth the classical segmenter reads: the camera's (lc) or the dense simulated (hc).
    #[arg(long, value_enum, default_value = "lc")]
    pub depth: DepthArg,
    /// Only the first N scenes.
    #[arg(long)]
    pub max_scenes: Option<usize>,
    /// GT instances less visible than this (`scene_gt_info.json` `visib_fract`) are ignored.
    #[arg(long, default_value_t = DEFAULT_MIN_VISIB)]
    pub min_visib: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Classical segmenter: multiple of the depth noise in the background-plane tolerance
    /// (default: the library's).
    #[arg(long)]
    pub plane_tolerance_sigmas: Option<f64>,
    /// Classical segmenter: Sobel magnitude of a colour edge (default: the library's).
    #[arg(long)]
    pub colour_edge_sobel: Option<f64>,
    /// Classical segmenter: largest mean colour-edge magnitude along a boundary of two
    /// regions that merge (default: the library's).
    #[arg(long)]
    pub merge_max_mean_sobel: Option<f64>,
    /// Classical segmenter without the normal-crease cue.
    #[arg(long)]
    pub no_normal_edges: bool,
    /// Classical segmenter without the colour-edge cue.
    #[arg(long)]
    pub no_colour_edges: bool,
    /// Also score a learned segmenter (ONNX, `training/glint_segment`), e.g. the shipped
    /// `models/segment/segment_fp32.onnx` and `segment_int8.onnx`; repeatable.
    #[arg(long = "model")]
    pub models: Vec<PathBuf>,
    /// ONNX Runtime library for --model (default: `ORT_DYLIB_PATH`).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
    /// Intra-op threads of each model's session.
    #[arg(long, default_value_t = glint::segment::model::DEFAULT_SEGMENT_THREADS)]
    pub threads: usize,
    /// Write per image a contact sheet here: RGB | GT masks / the last segmenter's masks
    /// (classical, or the last --model) over RGB | mask_pred, each instance in its own
    /// colour.
    #[arg(long)]
    pub preview: Option<PathBuf>,
}

impl SegmentEvalArgs {
    /// The classical segmenter's parameters these options select.
    fn classical_params(&self) -> ClassicalParams {
        let mut p = ClassicalParams::default();
        if let Some(s) = self.plane_tolerance_sigmas {
            p.planes.tolerance_sigmas = s;
        }
        if let Some(s) = self.colour_edge_sobel {
            p.edges.colour_edge_sobel = s;
        }
        if let Some(s) = self.merge_max_mean_sobel {
            p.merge_max_mean_sobel = s;
        }
        p.normal_edges = !self.no_normal_edges;
        p.colour_edges = !self.no_colour_edges;
        p
    }
}

/// The classical segmentation of a loaded frame (its rgb + depth).
///
/// # Errors
/// Buffers that do not match the camera, invalid parameters.
pub fn classical_segmentation(
    frame: &LoadedFrame,
    params: &ClassicalParams,
) -> anyhow::Result<Segmentation> {
    let f = SegmentFrame { intrinsics: frame.intrinsics, rgb: &frame.rgb, depth_m: &frame.depth_m };
    classical::run(&f, params)
        .with_context(|| format!("segmenting scene {} image {}", frame.scene_id, frame.im_id))
}

/// The learned segmentation of a loaded frame.
///
/// # Errors
/// A frame the model cannot take, inference errors.
pub fn model_segmentation(
    frame: &LoadedFrame,
    model: &SegmentModel,
) -> anyhow::Result<Segmentation> {
    let f = SegmentFrame { intrinsics: frame.intrinsics, rgb: &frame.rgb, depth_m: &frame.depth_m };
    model
        .segment(&f)
        .with_context(|| format!("segmenting scene {} image {}", frame.scene_id, frame.im_id))
}

/// `glint reason --masks classical`: replaces the frame's masks by the classical segmenter's.
///
/// # Errors
/// As [`classical_segmentation`].
pub fn use_classical_masks(frame: &mut LoadedFrame) -> anyhow::Result<()> {
    frame.masks = classical_segmentation(frame, &ClassicalParams::default())?.masks;
    Ok(())
}

/// GT indices of `scene`'s image `im` less visible than `min_visib` (unknown: visible).
fn ignored_gt(scene: &BopScene, im: u32, min_visib: f64) -> Vec<InstanceId> {
    let Some(info) = scene.gt_info.as_ref().and_then(|i| i.get(&im)) else {
        return Vec::new();
    };
    info.iter()
        .enumerate()
        .filter(|(_, e)| e.visib_fract < min_visib)
        .map(|(k, _)| k as InstanceId)
        .collect()
}

fn coloured(masks: &[InstanceId], base: &RgbImage, alpha: f32) -> RgbImage {
    let mut img = base.clone();
    draw_mask_layer(&mut img, masks, alpha);
    img
}

fn write_preview(
    frame: &LoadedFrame,
    classical: &[InstanceId],
    pred: &[InstanceId],
    path: &Path,
) -> anyhow::Result<()> {
    let k = frame.intrinsics;
    let rgb = RgbImage::from_raw(k.width, k.height, frame.rgb.clone()).context("colour size")?;
    let dark = RgbImage::from_pixel(k.width, k.height, Rgb([30, 30, 30]));
    let panels = [
        rgb.clone(),
        coloured(&frame.masks, &dark, 1.0),
        coloured(classical, &rgb, PREVIEW_OVERLAY_ALPHA),
        coloured(pred, &dark, 1.0),
    ];
    let mut sheet = RgbImage::new(2 * k.width, 2 * k.height);
    for (i, p) in panels.iter().enumerate() {
        let (x, y) = ((i % 2) as u32 * k.width, (i / 2) as u32 * k.height);
        image::imageops::replace(&mut sheet, p, i64::from(x), i64::from(y));
    }
    viz::save_png(&sheet, path)?;
    Ok(())
}

/// One segmenter's figures in `glint segment-eval`.
#[derive(Debug, serde::Serialize)]
struct SegmenterReport {
    /// `classical`, or the model file.
    name: String,
    #[serde(flatten)]
    masks: MaskApReport,
    /// Mean seconds per image.
    seconds: f64,
    /// Mean seconds per image of each stage.
    stages: BTreeMap<&'static str, f64>,
}

/// What `glint segment-eval` measured.
#[derive(Debug, serde::Serialize)]
struct SegmentEvalReport {
    dataset: String,
    depth: &'static str,
    images: usize,
    mask_pred: MaskApReport,
    /// The classical segmenter, then each --model.
    segmenters: Vec<SegmenterReport>,
    /// Mean seconds per image of loading the frame (colour, depth, GT masks) from disk.
    load_frame_s: f64,
    width: u32,
    height: u32,
}

/// A segmenter under evaluation and what it has accumulated.
struct Entry {
    name: String,
    model: Option<SegmentModel>,
    acc: MaskApAccumulator,
    seconds: f64,
    stages: BTreeMap<&'static str, f64>,
}

/// `glint segment-eval`.
pub fn segment_eval(args: &SegmentEvalArgs) -> anyhow::Result<()> {
    let depth = match args.depth {
        DepthArg::Lc => DepthSource::LowCost,
        DepthArg::Hc => DepthSource::HighQuality,
    };
    let ds = BopDataset::open(&args.dataset)?;
    let mut scene_ids = ds.scene_ids(&args.split)?;
    if let Some(n) = args.max_scenes {
        scene_ids.truncate(n);
    }
    anyhow::ensure!(!scene_ids.is_empty(), "no scenes in split {}", args.split);
    let mut scenes = Vec::new();
    for &s in &scene_ids {
        scenes.push(ds.load_scene(&args.split, s)?);
    }
    let images: usize = scenes.iter().map(|s| s.image_ids().len()).sum();
    if let Some(d) = &args.preview {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let classical_params = args.classical_params();
    let params = MaskApParams { min_visib: args.min_visib, ..MaskApParams::default() };
    let runtime = SegmentRuntime { library: args.ort_library.clone(), threads: args.threads };
    let mut entries = vec![Entry {
        name: "classical".into(),
        model: None,
        acc: MaskApAccumulator::new(params.clone())?,
        seconds: 0.0,
        stages: BTreeMap::new(),
    }];
    for path in &args.models {
        entries.push(Entry {
            name: path.display().to_string(),
            model: Some(SegmentModel::load(path, &runtime)?),
            acc: MaskApAccumulator::new(params.clone())?,
            seconds: 0.0,
            stages: BTreeMap::new(),
        });
    }
    let mut pred_acc = MaskApAccumulator::new(params)?;
    let bar = ProgressBar::new(images as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} images, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("segment-eval");
    let mut load_s = 0.0f64;
    let mut size = (0, 0);
    for scene in &scenes {
        for im in scene.image_ids() {
            let what = || format!("scene {} image {im}", scene.scene_id);
            let t = Instant::now();
            let frame = load_frame(scene, im, depth, MaskSource::GroundTruth).with_context(what)?;
            load_s += t.elapsed().as_secs_f64();
            size = (frame.intrinsics.width, frame.intrinsics.height);
            let pred =
                load_frame(scene, im, depth, MaskSource::Predicted).with_context(what)?.masks;
            let ignored = ignored_gt(scene, im, args.min_visib);
            pred_acc
                .add_image(&ImageMasks {
                    gt: &frame.masks,
                    gt_ignored: &ignored,
                    pred: &pred,
                    pred_scores: None,
                })
                .with_context(what)?;
            let mut last = Vec::new();
            for e in &mut entries {
                let seg = match &e.model {
                    None => classical_segmentation(&frame, &classical_params)?,
                    Some(m) => model_segmentation(&frame, m)?,
                };
                e.seconds += seg.timings.total_s;
                for (stage, s) in &seg.timings.stages {
                    *e.stages.entry(stage).or_default() += s;
                }
                let scores: BTreeMap<InstanceId, f64> =
                    seg.instances.iter().map(|i| (i.id, i.score)).collect();
                e.acc
                    .add_image(&ImageMasks {
                        gt: &frame.masks,
                        gt_ignored: &ignored,
                        pred: &seg.masks,
                        pred_scores: Some(&scores),
                    })
                    .with_context(what)?;
                last = seg.masks;
            }
            if let Some(d) = &args.preview {
                let path = d.join(format!("{:06}_{im:06}.png", scene.scene_id));
                write_preview(&frame, &last, &pred, &path)?;
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let per = |x: f64| x / images.max(1) as f64;
    let report = SegmentEvalReport {
        dataset: args.dataset.display().to_string(),
        depth: depth.folder(),
        images,
        mask_pred: pred_acc.report(),
        segmenters: entries
            .into_iter()
            .map(|e| SegmenterReport {
                name: e.name,
                masks: e.acc.report(),
                seconds: per(e.seconds),
                stages: e.stages.into_iter().map(|(k, v)| (k, per(v))).collect(),
            })
            .collect(),
        load_frame_s: per(load_s),
        width: size.0,
        height: size.1,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{} images of {} ({}x{}, depth {}), GT instances with visib_fract >= {:.2}: {}",
        images, report.dataset, size.0, size.1, report.depth, args.min_visib, report.mask_pred.n_gt
    );
    println!(
        "{:<10} {:>7} {:>7} {:>7} {:>7} {:>10}  stages ms/frame",
        "masks", "AP50", "AP75", "mIoU", "n_pred", "ms/frame"
    );
    let row = |name: &str, r: &MaskApReport, ms: Option<f64>, stages: String| {
        let pct = |t: f64| 100.0 * r.ap_at(t).unwrap_or(0.0);
        let time = ms.map_or_else(|| "-".to_string(), |m| format!("{m:.0}"));
        println!(
            "{name:<10} {:>7.1} {:>7.1} {:>7.1} {:>7} {time:>10}  {stages}",
            pct(0.5),
            pct(0.75),
            100.0 * r.mean_iou,
            r.n_pred
        );
    };
    row("mask_pred", &report.mask_pred, None, String::new());
    for s in &report.segmenters {
        let stages: Vec<String> =
            s.stages.iter().map(|(k, v)| format!("{k} {:.0}", 1e3 * v)).collect();
        let short = Path::new(&s.name)
            .file_name()
            .map_or(s.name.clone(), |f| f.to_string_lossy().trim_end_matches(".onnx").to_string());
        row(&short, &s.masks, Some(1e3 * s.seconds), stages.join(", "));
    }
    println!(
        "loading a frame from disk {:.0} ms; segmenter / load: {}",
        1e3 * report.load_frame_s,
        report
            .segmenters
            .iter()
            .map(|s| format!("{:.2}", s.seconds / report.load_frame_s.max(f64::EPSILON)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
