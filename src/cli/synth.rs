//! `glint synth`: simulated totes as a BOP dataset, with previews.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::models_info::{read_models_info, ModelInfoMm};
use glint::parts::by_name;
use glint::sim::scene::{SceneGenerator, SceneParams};
use glint::sim::synth::{write_bop_scene, write_preview, DEFAULT_DEPTH_SCALE_MM};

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

/// `glint synth`.
pub fn synth(
    source: &PartSource,
    scenes: u32,
    seed: u64,
    out: &Path,
    preview: bool,
) -> anyhow::Result<()> {
    let (obj_id, mesh, info) = load_part(source)?;
    write_bop_models(&out.join("models"), &[ModelToWrite { obj_id, mesh_m: &mesh, info }])?;
    let params = SceneParams::default();
    let mut generator =
        SceneGenerator::new(&mesh, &params).context("preparing the part for simulation")?;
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
    for scene_id in 0..scenes {
        let scene_seed = seed.wrapping_add(u64::from(scene_id));
        let frame =
            generator.generate(&params, scene_seed).with_context(|| format!("scene {scene_id}"))?;
        write_bop_scene(&split_dir, scene_id, obj_id, &frame, DEFAULT_DEPTH_SCALE_MM)?;
        if preview {
            write_preview(&preview_dir.join(format!("{scene_id:06}.png")), &frame)?;
        }
        bar.inc(1);
    }
    bar.finish();
    println!("wrote {scenes} scenes of obj {obj_id} to {}", split_dir.display());
    if preview {
        println!("previews: {}/*.png", preview_dir.display());
    }
    Ok(())
}
