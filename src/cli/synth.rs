//! `glint synth`: simulated totes as a BOP dataset, with previews: one or several parts, sparse
//! or dense piles, the `realistic` or `holes` LC model, appendable (`--first-scene-id`); mixed
//! totes of several part types (`--mixed`) and pick sequences (`--pick-sequence N`, issue #14).

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::models_info::{read_models_info, write_models_info, ModelInfoMm};
use glint::parts::{by_name, library};

use super::DEFAULT_SYNTH_PART;
use glint::sim::drop::DropError;
use glint::sim::scene::{SceneError, SceneGenerator, SceneParams, SimFrame};
use glint::sim::sequence::{
    CameraJitterParams, PickOrder, SequenceCamera, SequenceError, SequenceParams,
};
use glint::sim::synth::{
    write_depth_error_preview, write_pick_sequence_scene, write_preview, write_scene_sim_info,
    SceneSimInfo, SceneTarget, SceneWriter, SynthError, DEFAULT_DEPTH_SCALE_MM, IMAGE_ID,
    PREVIEW_ERROR_RANGE_M,
};

/// BOP split the scenes are written to.
pub const SYNTH_SPLIT: &str = "test";

/// Where the part comes from.
#[derive(Debug, Clone)]
pub enum PartSource {
    /// A part of the embedded library, by name.
    Library(String),
    /// Object `obj_id` of a BOP models folder.
    Models {
        /// The folder.
        dir: PathBuf,
        /// The object.
        obj_id: u32,
    },
}

/// `--pick-order`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PickOrderArg {
    /// The part whose highest point is highest.
    Top,
    /// A seeded random part.
    Random,
}

fn load_part(source: &PartSource) -> anyhow::Result<(u32, TriMesh, ModelInfoMm)> {
    match source {
        PartSource::Library(name) => {
            let p = by_name(name)?;
            let info = p.models_info_mm();
            Ok((p.obj_id, p.mesh, info))
        }
        PartSource::Models { dir, obj_id } => {
            let infos = read_models_info(&dir.join("models_info.json"))?;
            let info = infos
                .get(obj_id)
                .with_context(|| {
                    format!("obj_id {obj_id} is not in {}/models_info.json", dir.display())
                })?
                .clone();
            let mesh = load_bop_model(&dir.join(format!("obj_{obj_id:06}.ply")))?;
            Ok((*obj_id, mesh, info))
        }
    }
}

/// What `glint synth` makes.
#[derive(Debug, Clone)]
pub struct SynthJob {
    /// The parts: one after the other (`scenes` scenes each, consecutive scene ids), or with
    /// `mixed` all of them in every tote.
    pub sources: Vec<PartSource>,
    /// Scenes per part (mixed: scenes in all).
    pub scenes: u32,
    /// Scene `id` uses seed `seed + id`.
    pub seed: u64,
    /// Dataset root.
    pub out: PathBuf,
    /// Also write preview contact sheets.
    pub preview: bool,
    /// Id of the first scene written (a later run can append, e.g. dense piles after sparse
    /// ones; models already in `models/` are kept).
    pub first_scene_id: u32,
    /// Simulation parameters (pile, LC model, …).
    pub params: SceneParams,
    /// Mixed totes (issue #14): every tote holds instances of all `sources`, split between
    /// them ([`glint::sim::drop::drop_mixed`]). With one source this changes nothing.
    pub mixed: bool,
    /// Pick sequences: each scene is one tote imaged `picks + 1` times.
    pub sequence: Option<SequenceParams>,
}

/// Further seeds tried when a dense pile finds no valid resting pose (`seed + id` first, then
/// these offsets added: deterministic, and recorded in `scene_sim.json`).
const RETRY_SEED_OFFSETS: [u64; 3] = [1 << 32, 2 << 32, 3 << 32];

/// The part sources of `--parts` (see [`library_sources`]) or `--models DIR --obj-id 1,2`.
///
/// # Errors
/// `--models` without `--obj-id`, or a bad `--parts` list.
pub fn part_sources(
    parts: &[String],
    models: Option<PathBuf>,
    obj_ids: Vec<u32>,
) -> anyhow::Result<Vec<PartSource>> {
    match models {
        Some(dir) => {
            anyhow::ensure!(!obj_ids.is_empty(), "--models needs --obj-id");
            Ok(obj_ids
                .into_iter()
                .map(|obj_id| PartSource::Models { dir: dir.clone(), obj_id })
                .collect())
        }
        None => library_sources(parts),
    }
}

/// `--parts` names as sources: none → the default part, `all` → the whole library.
///
/// # Errors
/// An unknown part name (listing the valid ones), or `all` beside other names.
pub fn library_sources(names: &[String]) -> anyhow::Result<Vec<PartSource>> {
    let names: Vec<String> = match names {
        [] => vec![DEFAULT_SYNTH_PART.to_string()],
        [all] if all == ALL_PARTS => library()?.into_iter().map(|p| p.name.to_string()).collect(),
        _ => {
            anyhow::ensure!(
                !names.iter().any(|n| n == ALL_PARTS),
                "--parts {ALL_PARTS} cannot be combined with other names"
            );
            names.to_vec()
        }
    };
    for n in &names {
        by_name(n)?;
    }
    Ok(names.into_iter().map(PartSource::Library).collect())
}

/// `--parts` value meaning every library part.
const ALL_PARTS: &str = "all";

/// The pick sequence of `--pick-sequence N --pick-order … [--camera-jitter]`.
pub fn sequence_params(picks: usize, order: PickOrderArg, camera_jitter: bool) -> SequenceParams {
    SequenceParams {
        picks,
        order: match order {
            PickOrderArg::Top => PickOrder::Top,
            PickOrderArg::Random => PickOrder::Random,
        },
        camera: if camera_jitter {
            SequenceCamera::Jitter(CameraJitterParams::default())
        } else {
            SequenceCamera::Fixed
        },
    }
}

fn part_name(source: &PartSource) -> String {
    match source {
        PartSource::Library(name) => name.clone(),
        PartSource::Models { dir, obj_id } => format!("{}#{obj_id}", dir.display()),
    }
}

/// Writes `models/` with the parts of this run, keeping the models an earlier run wrote.
fn write_models(dir: &Path, parts: &[(u32, TriMesh, ModelInfoMm)]) -> anyhow::Result<()> {
    let info_path = dir.join("models_info.json");
    let mut infos =
        if info_path.is_file() { read_models_info(&info_path)? } else { Default::default() };
    let models: Vec<ModelToWrite<'_>> = parts
        .iter()
        .map(|(obj_id, mesh, info)| ModelToWrite {
            obj_id: *obj_id,
            mesh_m: mesh,
            info: info.clone(),
        })
        .collect();
    write_bop_models(dir, &models)?;
    for (obj_id, _, info) in parts {
        infos.insert(*obj_id, info.clone());
    }
    write_models_info(&info_path, &infos)?;
    Ok(())
}

/// The part types of one tote: their names (joined with `+` in `scene_sim.json`), object ids
/// and meshes.
struct ToteParts<'a> {
    names: Vec<String>,
    obj_ids: Vec<u32>,
    meshes: Vec<&'a TriMesh>,
}

/// The totes a job makes: one group per part, or with `mixed` one group of all parts.
fn tote_groups<'a>(job: &SynthJob, parts: &'a [(u32, TriMesh, ModelInfoMm)]) -> Vec<ToteParts<'a>> {
    let all: Vec<(String, &'a (u32, TriMesh, ModelInfoMm))> =
        job.sources.iter().map(part_name).zip(parts).collect();
    let group = |members: &[(String, &'a (u32, TriMesh, ModelInfoMm))]| ToteParts {
        names: members.iter().map(|(n, _)| n.clone()).collect(),
        obj_ids: members.iter().map(|(_, p)| p.0).collect(),
        meshes: members.iter().map(|(_, p)| &p.1).collect(),
    };
    if job.mixed {
        vec![group(&all)]
    } else {
        all.chunks(1).map(group).collect()
    }
}

/// What was written, for the summary.
#[derive(Default)]
struct Tally {
    written: usize,
    retried: Vec<String>,
    skipped: Vec<String>,
    unsettled: usize,
}

/// `glint synth`.
pub fn synth(job: &SynthJob) -> anyhow::Result<()> {
    let parts: Vec<(u32, TriMesh, ModelInfoMm)> =
        job.sources.iter().map(load_part).collect::<anyhow::Result<_>>()?;
    write_models(&job.out.join("models"), &parts)?;
    let params = &job.params;
    let split_dir = job.out.join(SYNTH_SPLIT);
    let preview_dir = job.out.join("preview");
    if job.preview {
        std::fs::create_dir_all(&preview_dir)
            .with_context(|| format!("creating {}", preview_dir.display()))?;
    }
    let groups = tote_groups(job, &parts);
    let total = u64::from(job.scenes) * groups.len() as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("synth");
    let mut scene_id = job.first_scene_id;
    let mut tally = Tally::default();
    for group in &groups {
        let name = group.names.join("+");
        let mut generator = SceneGenerator::new_mixed(&group.meshes, params)
            .with_context(|| format!("preparing {name} for simulation"))?;
        for _ in 0..job.scenes {
            let target = SceneTarget {
                split_dir: &split_dir,
                scene_id,
                part_obj_ids: &group.obj_ids,
                depth_scale_mm: DEFAULT_DEPTH_SCALE_MM,
                preview_dir: job.preview.then_some(preview_dir.as_path()),
            };
            write_scene(job, &target, &mut generator, &name, &mut tally)
                .with_context(|| format!("{name}: scene {scene_id}"))?;
            bar.inc(1);
            scene_id += 1;
        }
    }
    bar.finish();
    let what = match &job.sequence {
        Some(seq) => format!("pick sequences of {} images", seq.picks + 1),
        None => "scenes".to_string(),
    };
    println!(
        "wrote {} {what}, ids {}..{} ({} part(s){}, LC model {}, {}-{} instances, spawn \
         fraction {}) to {}",
        tally.written,
        job.first_scene_id,
        scene_id,
        parts.len(),
        if job.mixed { " in every tote" } else { "" },
        params.lc_model(),
        params.drop.instance_count_min,
        params.drop.instance_count_max,
        params.drop.spawn_region_fraction,
        split_dir.display()
    );
    if !tally.retried.is_empty() {
        println!("no valid resting pile at the first seed, retried: {}", tally.retried.join(", "));
    }
    if !tally.skipped.is_empty() {
        println!(
            "{} scene(s) not written, no valid resting pile at any of {} seeds: {}",
            tally.skipped.len(),
            1 + RETRY_SEED_OFFSETS.len(),
            tally.skipped.join(", ")
        );
    }
    if tally.unsettled > 0 {
        println!(
            "note: {} re-settle(s) hit the step cap (`at_rest: false` in pick_sequence.json)",
            tally.unsettled
        );
    }
    if job.preview {
        println!(
            "previews: {0}/*.png (contact sheets), {0}/*_depth_error.png (LC − HC depth: blue \
             too near, red too far, full colour at ±{1:.0} mm)",
            preview_dir.display(),
            PREVIEW_ERROR_RANGE_M * 1e3
        );
    }
    Ok(())
}

/// One scene of the job (a single image, or a pick sequence) with its `scene_sim.json`, at the
/// scene's seed or a retry seed ([`RETRY_SEED_OFFSETS`]) when the pile finds no valid rest; a
/// scene no seed makes is left out and tallied.
fn write_scene(
    job: &SynthJob,
    target: &SceneTarget<'_>,
    generator: &mut SceneGenerator,
    name: &str,
    tally: &mut Tally,
) -> anyhow::Result<()> {
    let params = &job.params;
    let scene_id = target.scene_id;
    let base_seed = job.seed.wrapping_add(u64::from(scene_id));
    let mut written = None;
    for s in seeds_to_try(base_seed) {
        let outcome = match &job.sequence {
            Some(seq) => write_pick_sequence_scene(target, generator, params, seq, s).map(|f| {
                let unsettled =
                    f.frames.iter().filter_map(|f| f.pick.as_ref()).filter(|p| !p.at_rest).count();
                (f.frames.first().map_or(0, |f| f.inst_ids.len()), unsettled)
            }),
            None => write_single_image(target, generator, params, s).map(|n| (n, 0)),
        };
        match outcome {
            Ok(done) => {
                written = Some((s, done));
                break;
            }
            Err(e) if no_valid_rest(&e) => {}
            Err(e) => return Err(e.into()),
        }
    }
    let Some((seed, (instances, unsettled))) = written else {
        // Dense piles of some parts find no valid rest: that scene id stays empty.
        tally.skipped.push(format!("{name}: scene {scene_id} (seed {base_seed})"));
        return Ok(());
    };
    if seed != base_seed {
        tally.retried.push(format!("{scene_id} (seed {seed})"));
    }
    tally.written += 1;
    tally.unsettled += unsettled;
    let info = SceneSimInfo {
        part: name.to_string(),
        obj_id: target.part_obj_ids.first().copied().unwrap_or_default(),
        mixed_obj_ids: if target.part_obj_ids.len() > 1 {
            target.part_obj_ids.to_vec()
        } else {
            Vec::new()
        },
        seed,
        lc_model: params.lc_model().name().to_string(),
        instances,
        instance_range: [params.drop.instance_count_min, params.drop.instance_count_max],
        spawn_region_fraction: params.drop.spawn_region_fraction,
        pick_sequence: job.sequence.as_ref().map(|s| s.picks),
    };
    let dir = target.split_dir.join(format!("{scene_id:06}"));
    write_scene_sim_info(&dir, &info)?;
    Ok(())
}

/// The scene seed, then the retry seeds.
fn seeds_to_try(seed: u64) -> impl Iterator<Item = u64> {
    std::iter::once(seed).chain(RETRY_SEED_OFFSETS.iter().map(move |o| seed.wrapping_add(*o)))
}

/// The drop found no valid resting pile (a dense pile; another seed may).
fn no_valid_rest(e: &SynthError) -> bool {
    let scene = match e {
        SynthError::Simulation(s) | SynthError::Sequence(SequenceError::Scene(s)) => s,
        _ => return false,
    };
    matches!(scene, SceneError::Drop(DropError::NoValidScene { .. }))
}

/// One tote, one image (the plain `glint synth` scene) with its previews; the instance count.
fn write_single_image(
    target: &SceneTarget<'_>,
    generator: &mut SceneGenerator,
    params: &SceneParams,
    seed: u64,
) -> Result<usize, SynthError> {
    let frame: SimFrame = generator.generate(params, seed)?;
    let mut scene = SceneWriter::create(target.split_dir, target.scene_id, target.depth_scale_mm)?;
    scene.add_image(IMAGE_ID, target.part_obj_ids, &frame, false)?;
    scene.finish()?;
    if let Some(dir) = target.preview_dir {
        let id = target.scene_id;
        write_preview(&dir.join(format!("{id:06}.png")), &frame)?;
        write_depth_error_preview(&dir.join(format!("{id:06}_depth_error.png")), &frame)?;
    }
    Ok(frame.cam_t_obj.len())
}
