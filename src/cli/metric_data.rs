//! `glint metric-data`: the perceptual metric's training data from simulated BOP scenes
//! (`glint::metric::data`; paper §III-C).

use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Isometry3;

use glint::bop::dataset::BopScene;
use glint::bop::frame::{load_frame, DepthSource, MaskSource};
use glint::bop::BopDataset;
use glint::geometry::model::{ModelParams, ObjectModel};
use glint::geometry::Intrinsics;
use glint::metric::data::perturb::DEFAULT_E_TILDE;
use glint::metric::data::{
    GtPoseSource, MetricDataError, MetricDataGenerator, MetricDataParams, MetricDataWriter,
    MetricPart, PoseSource, SceneInput, Variant, WindowRecord, DEFAULT_GRID_PASSES,
    DEFAULT_MIN_OBJECT_FRACTION, DEFAULT_PERTURBATIONS,
};
use glint::mopr::{self, MoprFrame, MoprParams, PartModel};

/// T⁰ counts as right within this ADD-S fraction of the diameter (BOP's 0.1 d).
const T0_CORRECT_FRACTION: f64 = glint::eval::pose_error::DEFAULT_CORRECT_FRACTION_OF_DIAMETER;
/// Quantiles printed for the window errors e.
const SUMMARY_QUANTILES: [f64; 5] = [0.1, 0.25, 0.5, 0.75, 0.9];

/// Where T⁰ comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseSourceArg {
    /// The simulator's ground truth (an oracle: for comparison and fixtures).
    Gt,
    /// MoPR on the dense depth (`depth_hc/`) with the predicted masks (`mask_pred/`): the
    /// paper's metric learning stage, no ground truth used.
    Mopr,
}

/// T⁰ = MoPR's poses on the HC depth and the predicted masks (paper §III-C: the metric
/// learning stage in simulation). Unposed instances are left out of T⁰ (they stay in the
/// camera image, as they would on the appliance).
struct MoprPoseSource {
    /// The selected scenes, loaded once.
    scenes: BTreeMap<u32, BopScene>,
    part: PartModel,
    params: MoprParams,
}

impl PoseSource for MoprPoseSource {
    fn name(&self) -> &'static str {
        "mopr"
    }

    fn initial_poses(
        &mut self,
        scene: &SceneInput<'_>,
    ) -> Result<Vec<Isometry3<f64>>, MetricDataError> {
        let err = |detail: String| MetricDataError::PoseSource { source_name: "mopr", detail };
        let sc = self
            .scenes
            .get(&scene.scene_id)
            .ok_or_else(|| err(format!("scene {} was not selected", scene.scene_id)))?;
        let f = load_frame(sc, scene.im_id, DepthSource::HighQuality, MaskSource::Predicted)
            .map_err(|e| err(format!("scene {} image {}: {e}", scene.scene_id, scene.im_id)))?;
        let frame = MoprFrame {
            intrinsics: f.intrinsics,
            rgb: &f.rgb,
            depth_m: &f.depth_m,
            masks: &f.masks,
        };
        let out = mopr::reason(&frame, &[&self.part], &self.params)
            .map_err(|e| err(format!("scene {} image {}: {e}", scene.scene_id, scene.im_id)))?;
        let obj_id = self.part.obj_id();
        Ok(out
            .results
            .objects
            .iter()
            .filter(|o| o.obj_id == obj_id)
            .map(|o| o.cam_t_obj())
            .collect())
    }
}

/// Which crops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VariantArg {
    /// Multi-object windows on a stride-S grid (ours).
    Multi,
    /// One crop per object, only it rendered ('Ours-s').
    Single,
}

/// Options of `glint metric-data`.
#[derive(Debug, Clone, clap::Args)]
pub struct MetricDataArgs {
    /// BOP dataset root (`glint synth` output: models/, SPLIT/SCENE/rgb, scene_gt.json, ...).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split (default: the dataset's only split).
    #[arg(long)]
    pub split: Option<String>,
    /// Object id (default: the only one in models_info.json).
    #[arg(long)]
    pub obj_id: Option<u32>,
    /// Output file (`.glmd`, format of `glint::metric::data::format`).
    #[arg(long)]
    pub out: PathBuf,
    /// Multi-object windows or single-object crops.
    #[arg(long, value_enum, default_value_t = VariantArg::Multi)]
    pub variant: VariantArg,
    /// Source of T⁰.
    #[arg(long, value_enum, default_value_t = PoseSourceArg::Mopr)]
    pub poses: PoseSourceArg,
    /// k', perturbations per window.
    #[arg(long, default_value_t = DEFAULT_PERTURBATIONS)]
    pub perturbations: usize,
    /// ẽ: perturbation range in units of 0.1·diameter (see metric::data::perturb).
    #[arg(long, default_value_t = DEFAULT_E_TILDE)]
    pub e_tilde: f64,
    /// Grid passes per image, each with its own seeded origin.
    #[arg(long, default_value_t = DEFAULT_GRID_PASSES)]
    pub grid_passes: u32,
    /// Visible area that makes an object count as contained in a window, fraction of S².
    #[arg(long, default_value_t = DEFAULT_MIN_OBJECT_FRACTION)]
    pub min_object_fraction: f64,
    /// Only scenes with ids in FIRST..=LAST (`FIRST-LAST`), e.g. to hold scenes out.
    #[arg(long, value_parser = parse_scene_range)]
    pub scenes: Option<(u32, u32)>,
    /// Seed of every random draw (same seed: byte-identical file).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Parses `FIRST-LAST` (inclusive) for `--scenes`.
///
/// # Errors
/// A message naming what is wrong.
pub fn parse_scene_range(s: &str) -> Result<(u32, u32), String> {
    let num = |t: &str| t.trim().parse::<u32>().map_err(|e| format!("scene id {t:?}: {e}"));
    let (a, b) = match s.split_once('-') {
        Some((a, b)) => (num(a)?, num(b)?),
        None => (num(s)?, num(s)?),
    };
    if a > b {
        return Err(format!("scene range {s:?}: FIRST must be <= LAST"));
    }
    Ok((a, b))
}

fn pick_split(ds: &BopDataset, split: Option<&str>) -> anyhow::Result<String> {
    if let Some(s) = split {
        return Ok(s.to_string());
    }
    match ds.splits()?.as_slice() {
        [one] => Ok(one.clone()),
        [] => bail!("{}: no split with scenes", ds.root().display()),
        many => bail!("{}: several splits {many:?}, pick one with --split", ds.root().display()),
    }
}

fn pick_obj(ds: &BopDataset, obj_id: Option<u32>) -> anyhow::Result<u32> {
    let infos = ds.models_info()?;
    match obj_id {
        Some(id) if infos.contains_key(&id) => Ok(id),
        Some(id) => bail!("obj_id {id} is not in {}/models_info.json", ds.models_dir().display()),
        None => match infos.keys().copied().collect::<Vec<_>>().as_slice() {
            [one] => Ok(*one),
            ids => bail!("models_info.json has objects {ids:?}: pick one with --obj-id"),
        },
    }
}

fn read_rgb(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?.to_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

fn quantiles_mm(mut e_m: Vec<f64>) -> String {
    if e_m.is_empty() {
        return "-".into();
    }
    e_m.sort_by(f64::total_cmp);
    SUMMARY_QUANTILES
        .iter()
        .map(|q| {
            let i = ((e_m.len() - 1) as f64 * q).round() as usize;
            format!("p{:.0} {:.2}", q * 100.0, e_m[i] * 1e3)
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// e and ADD-S (metres) of every perturbation of `records` (sample 0, T⁰ itself, left out).
fn perturbation_errors(records: &[WindowRecord]) -> impl Iterator<Item = (f64, f64)> + '_ {
    records.iter().flat_map(|r| r.meta.samples.iter().skip(1).map(|s| (s.e_m, s.adds_m)))
}

fn summary(errors: &[(f64, f64)], diameter_m: f64) -> String {
    let positives = errors.iter().filter(|(_, adds)| *adds < 0.1 * diameter_m).count();
    format!(
        "e (mm): {}\nperturbations with ADD-S < 0.1 d: {positives} of {}",
        quantiles_mm(errors.iter().map(|(e, _)| *e).collect()),
        errors.len()
    )
}

/// `glint metric-data`.
pub fn metric_data(args: &MetricDataArgs) -> anyhow::Result<()> {
    let ds = BopDataset::open(&args.dataset)?;
    let split = pick_split(&ds, args.split.as_deref())?;
    let obj_id = pick_obj(&ds, args.obj_id)?;
    let model = ObjectModel::from_bop(&ds.models_dir(), obj_id, &ModelParams::default())
        .with_context(|| format!("loading object {obj_id}"))?;
    let diameter_m = model.diameter_m;
    let variant = match args.variant {
        VariantArg::Multi => Variant::Multi,
        VariantArg::Single => Variant::Single,
    };
    let params = MetricDataParams {
        perturbations: args.perturbations,
        e_tilde: args.e_tilde,
        variant,
        min_object_fraction: args.min_object_fraction,
        grid_passes: args.grid_passes,
        seed: args.seed,
    };
    let generator = MetricDataGenerator::new(MetricPart::new(&model)?, params)?;
    let adds = &generator.part().adds;
    let scene_ids: Vec<u32> = ds
        .scene_ids(&split)?
        .into_iter()
        .filter(|id| args.scenes.is_none_or(|(a, b)| (a..=b).contains(id)))
        .collect();
    if scene_ids.is_empty() {
        bail!("{}/{split}: no scenes selected", ds.root().display());
    }
    let mut source: Box<dyn PoseSource> = match args.poses {
        PoseSourceArg::Gt => Box::new(GtPoseSource),
        PoseSourceArg::Mopr => {
            let mut scenes = BTreeMap::new();
            let mut frames = Vec::new();
            for &id in &scene_ids {
                let sc = ds.load_scene(&split, id)?;
                frames.extend(sc.image_ids().into_iter().map(|im| (id, im)));
                scenes.insert(id, sc);
            }
            let cache = super::reason::cache_dir().join("templates");
            let io = (DepthSource::HighQuality, MaskSource::Predicted);
            let mut parts =
                super::reason::dataset_parts(&ds, &scenes, &frames, io, &[obj_id], &cache)?;
            let part = parts.remove(&obj_id).context("no part prepared")?;
            let params = MoprParams { seed: args.seed, ..MoprParams::default() };
            Box::new(MoprPoseSource { scenes, part, params })
        }
    };
    // How good T⁰ is (GT is read only for this count): poses within ADD-S 0.1 d of a GT pose.
    let (mut t0_total, mut t0_correct) = (0usize, 0usize);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut writer: Option<MetricDataWriter> = None;
    let mut errors: Vec<(f64, f64)> = Vec::new();
    let bar = ProgressBar::new(scene_ids.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenes, {msg}, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("metric-data");
    for scene_id in scene_ids {
        let scene = ds.load_scene(&split, scene_id)?;
        for im_id in scene.image_ids() {
            let rgb_path = scene
                .rgb_path(im_id)
                .with_context(|| format!("{}: no rgb image {im_id}", scene.dir.display()))?;
            let (w, h, rgb) = read_rgb(&rgb_path)?;
            let cam = &scene.camera[&im_id];
            let cam_k: [f64; 9] = cam.cam_k.as_slice().try_into().with_context(|| {
                format!("{}: cam_K of image {im_id} is not 9 numbers", scene.dir.display())
            })?;
            let intrinsics = Intrinsics::from_cam_k(&cam_k, w, h)?;
            let gt = scene
                .gt
                .get(&im_id)
                .map(|list| {
                    list.iter()
                        .filter(|g| g.obj_id == obj_id)
                        .map(|g| g.pose().map_err(anyhow::Error::msg))
                        .collect::<anyhow::Result<Vec<_>>>()
                })
                .transpose()?
                .unwrap_or_default();
            let input = SceneInput {
                scene_id,
                im_id,
                intrinsics,
                rgb: &rgb,
                gt_cam_t_obj: &gt,
                depth_hc_m: None,
            };
            let t0 = source.initial_poses(&input)?;
            t0_total += t0.len();
            t0_correct += t0
                .iter()
                .filter(|p| gt.iter().any(|g| adds.adds(p, g) < T0_CORRECT_FRACTION * diameter_m))
                .count();
            let records = generator
                .scene_records(&input, &t0)
                .with_context(|| format!("scene {scene_id} image {im_id}"))?;
            let w = writer.get_or_insert_with(|| {
                MetricDataWriter::new(&args.out, generator.header(&command, source.name(), w, h))
            });
            if (w.header().image_width, w.header().image_height)
                != (intrinsics.width, intrinsics.height)
            {
                bail!("scene {scene_id}: image size differs from the first scene's");
            }
            for r in &records {
                w.push(r)?;
            }
            errors.extend(perturbation_errors(&records));
        }
        bar.set_message(format!("{} windows", writer.as_ref().map_or(0, MetricDataWriter::len)));
        bar.inc(1);
    }
    bar.finish();
    let writer = writer.context("no images found")?;
    let n = writer.len();
    let bytes = writer.finish()?;
    println!(
        "wrote {n} windows ({} samples each, S = {} px) to {} ({:.1} MB)",
        args.perturbations + 1,
        generator.window_px(),
        args.out.display(),
        bytes as f64 / 1e6
    );
    println!("{}", summary(&errors, diameter_m));
    println!(
        "T⁰ from {}: {t0_total} poses, {t0_correct} within ADD-S 0.1 d of a ground-truth pose",
        source.name()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_ranges_parse() {
        assert_eq!(parse_scene_range("3-7"), Ok((3, 7)));
        assert_eq!(parse_scene_range("4"), Ok((4, 4)));
        assert!(parse_scene_range("7-3").is_err());
        assert!(parse_scene_range("a-3").is_err());
    }
}
