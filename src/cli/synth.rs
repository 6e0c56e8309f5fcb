//! `glint synth`: simulated totes as a BOP dataset, with previews: one or several parts, sparse
//! or dense piles, the `realistic` or `holes` LC model, appendable (`--first-scene-id`).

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
use glint::sim::synth::{
    write_bop_scene, write_depth_error_preview, write_preview, write_scene_sim_info, SceneSimInfo,
    DEFAULT_DEPTH_SCALE_MM, PREVIEW_ERROR_RANGE_M,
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
    /// The parts, one after the other (`scenes` scenes each, consecutive scene ids).
    pub sources: Vec<PartSource>,
    /// Scenes per part.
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
}

/// Further seeds tried when a dense pile finds no valid resting pose (`seed + id` first, then
/// these offsets added: deterministic, and recorded in `scene_sim.json`).
const RETRY_SEED_OFFSETS: [u64; 3] = [1 << 32, 2 << 32, 3 << 32];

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
    let total = u64::from(job.scenes) * parts.len() as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("synth");
    let mut scene_id = job.first_scene_id;
    let mut retried = Vec::new();
    let mut skipped = Vec::new();
    for (source, (obj_id, mesh, _)) in job.sources.iter().zip(&parts) {
        let name = part_name(source);
        let mut generator = SceneGenerator::new(mesh, params)
            .with_context(|| format!("preparing {name} for simulation"))?;
        for _ in 0..job.scenes {
            let base_seed = job.seed.wrapping_add(u64::from(scene_id));
            let Some((frame, seed)) = generate_with_retries(&mut generator, params, base_seed)
                .with_context(|| format!("{name}: scene {scene_id}"))?
            else {
                // Dense piles of some parts find no valid rest: that scene id stays empty.
                skipped.push(format!("{name}: scene {scene_id} (seed {base_seed})"));
                bar.inc(1);
                scene_id += 1;
                continue;
            };
            if seed != base_seed {
                retried.push(format!("{scene_id} (seed {seed})"));
            }
            let dir =
                write_bop_scene(&split_dir, scene_id, *obj_id, &frame, DEFAULT_DEPTH_SCALE_MM)?;
            let info = SceneSimInfo {
                part: name.clone(),
                obj_id: *obj_id,
                seed,
                lc_model: params.lc_model().name().to_string(),
                instances: frame.cam_t_obj.len(),
                instance_range: [params.drop.instance_count_min, params.drop.instance_count_max],
                spawn_region_fraction: params.drop.spawn_region_fraction,
            };
            write_scene_sim_info(&dir, &info)?;
            if job.preview {
                write_preview(&preview_dir.join(format!("{scene_id:06}.png")), &frame)?;
                let error_path = preview_dir.join(format!("{scene_id:06}_depth_error.png"));
                write_depth_error_preview(&error_path, &frame)?;
            }
            bar.inc(1);
            scene_id += 1;
        }
    }
    bar.finish();
    println!(
        "wrote {} scenes, ids {}..{} ({} part(s), LC model {}, {}-{} instances, spawn fraction \
         {}) to {}",
        total as usize - skipped.len(),
        job.first_scene_id,
        scene_id,
        parts.len(),
        params.lc_model(),
        params.drop.instance_count_min,
        params.drop.instance_count_max,
        params.drop.spawn_region_fraction,
        split_dir.display()
    );
    if !retried.is_empty() {
        println!("no valid resting pile at the first seed, retried: {}", retried.join(", "));
    }
    if !skipped.is_empty() {
        println!(
            "{} scene(s) not written, no valid resting pile at any of {} seeds: {}",
            skipped.len(),
            1 + RETRY_SEED_OFFSETS.len(),
            skipped.join(", ")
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

/// [`SceneGenerator::generate`] at `seed`, then at the [`RETRY_SEED_OFFSETS`] when the drop
/// finds no valid resting pile (dense piles); the frame and the seed that made it, or `None`
/// when no seed gave a valid pile.
fn generate_with_retries(
    generator: &mut SceneGenerator,
    params: &SceneParams,
    seed: u64,
) -> Result<Option<(SimFrame, u64)>, SceneError> {
    for s in std::iter::once(seed).chain(RETRY_SEED_OFFSETS.iter().map(|o| seed.wrapping_add(*o))) {
        match generator.generate(params, s) {
            Ok(frame) => return Ok(Some((frame, s))),
            Err(SceneError::Drop(DropError::NoValidScene { .. })) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(None)
}
