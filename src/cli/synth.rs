//! `glint synth`: simulated totes as a BOP dataset, with previews; mixed totes of several
//! part types (`--parts a,b`) and pick sequences (`--pick-sequence N`, issue #14).

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::models_info::{read_models_info, ModelInfoMm};
use glint::parts::by_name;
use glint::sim::scene::{SceneGenerator, SceneParams};
use glint::sim::sequence::{CameraJitterParams, PickOrder, SequenceCamera, SequenceParams};
use glint::sim::synth::{
    write_pick_sequence_scene, write_preview, SceneTarget, SceneWriter, DEFAULT_DEPTH_SCALE_MM,
    IMAGE_ID,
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

/// The part sources of `--parts a,b` or `--models DIR --obj-id 1,2` (no part: the demo's).
pub fn part_sources(
    parts: Vec<String>,
    models: Option<PathBuf>,
    obj_ids: Vec<u32>,
) -> anyhow::Result<Vec<PartSource>> {
    let sources: Vec<PartSource> = match models {
        Some(dir) => {
            anyhow::ensure!(!obj_ids.is_empty(), "--models needs --obj-id");
            obj_ids
                .into_iter()
                .map(|obj_id| PartSource::Models { dir: dir.clone(), obj_id })
                .collect()
        }
        None if parts.is_empty() => {
            vec![PartSource::Library(super::DEFAULT_SYNTH_PART.to_string())]
        }
        None => parts.into_iter().map(PartSource::Library).collect(),
    };
    Ok(sources)
}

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

/// `glint synth`: `scenes` totes of the given parts (several parts: a mixed tote, instances
/// split between them), each a single image or, with `sequence`, a pick sequence of
/// `sequence.picks + 1` images.
pub fn synth(
    sources: &[PartSource],
    scenes: u32,
    seed: u64,
    out: &Path,
    preview: bool,
    sequence: Option<&SequenceParams>,
) -> anyhow::Result<()> {
    let loaded = sources.iter().map(load_part).collect::<anyhow::Result<Vec<_>>>()?;
    let models: Vec<ModelToWrite<'_>> = loaded
        .iter()
        .map(|(obj_id, mesh, info)| ModelToWrite {
            obj_id: *obj_id,
            mesh_m: mesh,
            info: info.clone(),
        })
        .collect();
    write_bop_models(&out.join("models"), &models)?;
    let obj_ids: Vec<u32> = loaded.iter().map(|(id, _, _)| *id).collect();
    let meshes: Vec<&TriMesh> = loaded.iter().map(|(_, mesh, _)| mesh).collect();
    let params = SceneParams::default();
    let mut generator = SceneGenerator::new_mixed(&meshes, &params)
        .context("preparing the parts for simulation")?;
    let split_dir = out.join(SYNTH_SPLIT);
    let preview_dir = out.join("preview");
    if preview {
        std::fs::create_dir_all(&preview_dir)
            .with_context(|| format!("creating {}", preview_dir.display()))?;
    }
    let bar = ProgressBar::new(u64::from(scenes));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix("synth");
    let mut unsettled = 0usize;
    for scene_id in 0..scenes {
        let scene_seed = seed.wrapping_add(u64::from(scene_id));
        let target = SceneTarget {
            split_dir: &split_dir,
            scene_id,
            part_obj_ids: &obj_ids,
            depth_scale_mm: DEFAULT_DEPTH_SCALE_MM,
            preview_dir: preview.then_some(preview_dir.as_path()),
        };
        match sequence {
            Some(seq) => {
                let file =
                    write_pick_sequence_scene(&target, &mut generator, &params, seq, scene_seed)
                        .with_context(|| format!("scene {scene_id}"))?;
                unsettled += file
                    .frames
                    .iter()
                    .filter_map(|f| f.pick.as_ref())
                    .filter(|p| !p.at_rest)
                    .count();
            }
            None => write_single_image(&target, &mut generator, &params, scene_seed)
                .with_context(|| format!("scene {scene_id}"))?,
        }
        bar.inc(1);
    }
    bar.finish();
    let ids: Vec<String> = obj_ids.iter().map(u32::to_string).collect();
    let what = match sequence {
        Some(seq) => format!("pick sequences of {} images", seq.picks + 1),
        None => "scenes".to_string(),
    };
    println!("wrote {scenes} {what} of obj {} to {}", ids.join(", "), split_dir.display());
    if unsettled > 0 {
        println!("note: {unsettled} re-settle(s) hit the step cap (`at_rest: false` in pick_sequence.json)");
    }
    if preview {
        println!("previews: {}/*.png", preview_dir.display());
    }
    Ok(())
}

/// One tote, one image (the plain `glint synth` scene).
fn write_single_image(
    target: &SceneTarget<'_>,
    generator: &mut SceneGenerator,
    params: &SceneParams,
    seed: u64,
) -> anyhow::Result<()> {
    let frame = generator.generate(params, seed)?;
    let mut scene = SceneWriter::create(target.split_dir, target.scene_id, target.depth_scale_mm)?;
    scene.add_image(IMAGE_ID, target.part_obj_ids, &frame, false)?;
    scene.finish()?;
    if let Some(dir) = target.preview_dir {
        write_preview(&dir.join(format!("{:06}.png", target.scene_id)), &frame)?;
    }
    Ok(())
}
