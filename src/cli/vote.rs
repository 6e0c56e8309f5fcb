//! The perceptual metric in the CLI (issue #13 items 4–6): the options that load a model
//! (`--metric`, shared by `glint reason` and `glint vote`), `glint vote` (re-votes the
//! candidate sets that `glint reason --candidates` wrote, so one MoPR run serves every
//! metric of the Fig. 7 comparison) and `glint metric-check` (loads a model through the
//! configured ONNX Runtime library and scores a batch: the documented setup check).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::frame::{load_frame, DepthSource, MaskSource};
use glint::bop::BopDataset;
use glint::eval::{write_results_csv, Estimate};
use glint::experiments::reason_analysis::ImageRecord;
use glint::geometry::model::{ModelParams, ObjectModel};
use glint::metric::model::{ORT_DYLIB_ENV, ORT_TESTED_VERSION};
use glint::metric::vote::{vote, VoteFrame, VoteMode, VoteParams, VotePart};
use glint::metric::{CropPreparer, MetricIo, MetricModel, RuntimeOptions};
use glint::render::RenderMesh;
use glint::results::PoseResults;

/// Voting mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VoteModeArg {
    /// Sliding windows with every object rendered (ours).
    Multi,
    /// One crop per candidate, only its object rendered ('Ours-s').
    Single,
}

/// Options that load the perceptual metric.
#[derive(Debug, Clone, clap::Args)]
pub struct MetricArgs {
    /// Perceptual metric model (ONNX, e.g. models/metric/metric_fp32.onnx): choose each
    /// object's final pose among MoPR's candidates by sliding-window voting.
    #[arg(long = "metric")]
    pub model: Option<PathBuf>,
    /// ONNX Runtime library (libonnxruntime.so.1.x of the onnxruntime wheel); default
    /// $ORT_DYLIB_PATH.
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
    /// Windows with every object rendered (multi, ours) or single-object crops (single).
    #[arg(long, value_enum, default_value_t = VoteModeArg::Multi)]
    pub vote_mode: VoteModeArg,
    /// Intra-op threads of the metric's session.
    #[arg(long, default_value_t = glint::metric::model::DEFAULT_THREADS)]
    pub metric_threads: usize,
}

impl MetricArgs {
    /// The model, when `--metric` is given.
    pub fn load(&self) -> anyhow::Result<Option<MetricModel>> {
        let Some(path) = &self.model else { return Ok(None) };
        let options = RuntimeOptions {
            library: self.ort_library.clone(),
            threads: self.metric_threads,
            ..RuntimeOptions::default()
        };
        Ok(Some(MetricModel::load(path, &options)?))
    }

    /// The vote parameters.
    pub fn params(&self) -> VoteParams {
        let mode = match self.vote_mode {
            VoteModeArg::Multi => VoteMode::Multi,
            VoteModeArg::Single => VoteMode::Single,
        };
        VoteParams { mode, ..VoteParams::default() }
    }
}

/// Render meshes and diameters of the parts, by object id.
pub fn vote_parts<'a>(
    meshes: impl Iterator<Item = (u32, &'a RenderMesh, f64)>,
) -> Vec<VotePart<'a>> {
    meshes.map(|(obj_id, mesh, diameter_m)| VotePart { obj_id, mesh, diameter_m }).collect()
}

/// Options of `glint vote`.
#[derive(Debug, Clone, clap::Args)]
pub struct VoteArgs {
    /// The candidate sets.
    #[command(flatten)]
    pub set: super::reason::CandidateSetArgs,
    /// Variant whose records are voted on (`full` unless `glint reason` ran several).
    #[arg(long, default_value = "full")]
    pub variant: String,
    /// Results CSV of the voted poses.
    #[arg(long)]
    pub out: PathBuf,
    /// The metric.
    #[command(flatten)]
    pub metric: MetricArgs,
}

fn read_record(path: &Path) -> anyhow::Result<ImageRecord> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))
}

/// `glint vote`.
pub fn vote_candidates(args: &VoteArgs) -> anyhow::Result<()> {
    let model = args.metric.load()?.context("glint vote needs --metric MODEL")?;
    let params = args.metric.params();
    let ds = BopDataset::open(&args.set.dataset)?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.set.candidates)
        .with_context(|| format!("listing {}", args.set.candidates.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    let mut records = Vec::new();
    for f in &files {
        let r = read_record(f)?;
        if r.variant == args.variant {
            records.push(r);
        }
    }
    anyhow::ensure!(
        !records.is_empty(),
        "no records of variant {} in {}",
        args.variant,
        args.set.candidates.display()
    );
    let mut scenes = BTreeMap::new();
    let mut models: BTreeMap<u32, (RenderMesh, f64)> = BTreeMap::new();
    let bar = ProgressBar::new(records.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("vote [{bar:30}] {pos}/{len} images, eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut estimates = Vec::new();
    let (mut changed, mut objects, mut seconds) = (0usize, 0usize, 0.0f64);
    for r in &records {
        if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(r.scene_id) {
            e.insert(ds.load_scene(&args.set.split, r.scene_id)?);
        }
        let frame =
            load_frame(&scenes[&r.scene_id], r.im_id, DepthSource::LowCost, MaskSource::Predicted)
                .with_context(|| format!("scene {} image {}", r.scene_id, r.im_id))?;
        let mut results = PoseResults::from_json(&r.results)?;
        for o in &results.objects {
            if let std::collections::btree_map::Entry::Vacant(e) = models.entry(o.obj_id) {
                let m = ObjectModel::from_bop(&ds.models_dir(), o.obj_id, &ModelParams::default())
                    .with_context(|| format!("loading model {}", o.obj_id))?;
                e.insert((RenderMesh::new(&m.mesh)?, m.diameter_m));
            }
        }
        let parts = vote_parts(models.iter().map(|(&id, (m, d))| (id, m, *d)));
        let vf = VoteFrame { intrinsics: frame.intrinsics, rgb: &frame.rgb };
        let start = Instant::now();
        let summary = vote(&vf, &mut results, &parts, &model, &params)
            .with_context(|| format!("voting on scene {} image {}", r.scene_id, r.im_id))?;
        let vote_s = start.elapsed().as_secs_f64();
        seconds += vote_s;
        changed += summary.winner.iter().filter(|&&w| w != 0).count();
        objects += summary.winner.len();
        for o in &results.objects {
            estimates.push(Estimate {
                scene_id: r.scene_id,
                im_id: r.im_id,
                obj_id: o.obj_id,
                score: o.score,
                cam_t_obj: o.cam_t_obj(),
                time_s: summary_time(&results) + vote_s,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_results_csv(&args.out, &estimates)?;
    println!(
        "voted {} poses in {} images ({changed} of {objects} changed from MoPR's best Ẽ), \
         {:.2} s per image -> {}",
        estimates.len(),
        records.len(),
        seconds / records.len() as f64,
        args.out.display()
    );
    Ok(())
}

/// MoPR's wall time of the record (the vote's own time is reported separately).
fn summary_time(results: &PoseResults) -> f64 {
    results.diagnostics.as_ref().map_or(0.0, |d| d.total_seconds)
}

/// Options of `glint metric-check`.
#[derive(Debug, Clone, clap::Args)]
pub struct MetricCheckArgs {
    /// The metric (required).
    #[command(flatten)]
    pub metric: MetricArgs,
    /// Pairs scored.
    #[arg(long, default_value_t = 8)]
    pub pairs: usize,
}

/// `glint metric-check`: loads the model through the runtime library and scores `pairs`
/// synthetic crops (a flat gray image against a flat render), printing what it used.
pub fn metric_check(args: &MetricCheckArgs) -> anyhow::Result<()> {
    let path = args.metric.model.clone().context("glint metric-check needs --metric MODEL")?;
    let start = Instant::now();
    let model = args.metric.load()?.context("no model")?;
    let load_s = start.elapsed().as_secs_f64();
    let io = MetricIo::pinned()?;
    let s = io.crop.size_px;
    let prep = CropPreparer::new(&io, s)?;
    let n = (s * s) as usize;
    let (mut render, mut image) = (Vec::new(), Vec::new());
    for i in 0..args.pairs.max(1) {
        let depth = vec![1000u16 + i as u16; n];
        prep.push_render(&depth, &vec![200u8; n], 0.05, &mut render)?;
        prep.push_image(&vec![128u8; n], &mut image)?;
    }
    let start = Instant::now();
    let scores = model.score(&render, &image)?;
    let library = args
        .metric
        .ort_library
        .clone()
        .or_else(|| std::env::var_os(ORT_DYLIB_ENV).map(PathBuf::from));
    println!("model      {}", path.display());
    println!(
        "runtime    {} (tested with ONNX Runtime {ORT_TESTED_VERSION})",
        library.map_or_else(|| "?".into(), |p| p.display().to_string())
    );
    println!("load       {:.3} s", load_s);
    println!(
        "scored     {} pairs in {:.4} s: {:?}",
        scores.len(),
        start.elapsed().as_secs_f64(),
        &scores[..scores.len().min(4)]
    );
    Ok(())
}
