//! `glint parts …` and `glint demo`: the part library as BOP models and as pictures.

use std::path::{Path, PathBuf};

use anyhow::Context;
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::geometry::pinhole::Intrinsics;
use glint::parts::{library, Part};
use glint::render::viz::{depth_image, edge_image, instance_image, normal_image, save_png};
use glint::render::{RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer};
use glint::sim::scene::SceneParams;

/// Side of one picture tile of a part's contact sheet, px.
const TILE_PX: u32 = 256;
/// Focal length of the close-up camera, px (≈ 53° field of view at 256 px).
const TILE_FOCAL_PX: f64 = 256.0;
/// Distance of the close-up camera from the part centre, as a multiple of the diameter.
const VIEW_DISTANCE_DIAMETERS: f64 = 2.2;
/// Viewpoints of a contact sheet: (elevation, azimuth) in degrees.
const VIEWS_DEG: [(f64, f64); 4] = [(70.0, 0.0), (35.0, 45.0), (10.0, 135.0), (-30.0, 250.0)];
/// Distance of the overview layout from the camera, m (the appliance's working range).
const OVERVIEW_DISTANCE_M: f64 = 0.6;
/// Grid spacing of the overview layout, m.
const OVERVIEW_SPACING_M: f64 = 0.085;

/// `glint parts list`.
pub fn parts_list() -> anyhow::Result<()> {
    println!(
        "{:>3} {:<14} {:>9} {:>9} {:>10}  symmetry",
        "id", "name", "triangles", "diam mm", "volume cm3"
    );
    for p in library()? {
        let info = p.models_info_mm();
        let sym = p.symmetry_set(glint::geometry::symmetry::DEFAULT_CONTINUOUS_STEP_RAD)?;
        let desc = match (p.symmetry.discrete.len(), p.symmetry.continuous.len()) {
            (0, 0) => "none".to_string(),
            (d, 0) => format!("discrete, {} elements", d + 1),
            (d, c) => format!("{c} continuous axis, {} discrete; {} sampled", d + 1, sym.len()),
        };
        println!(
            "{:>3} {:<14} {:>9} {:>9.2} {:>10.3}  {desc}",
            p.obj_id,
            p.name,
            p.mesh.triangles.len(),
            info.diameter,
            p.mesh.signed_volume() * 1e6
        );
    }
    Ok(())
}

/// `glint parts export --out DIR`: a BOP `models/` folder. Returns the PLY paths.
pub fn parts_export(out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let parts = library()?;
    let models: Vec<ModelToWrite<'_>> = parts
        .iter()
        .map(|p| ModelToWrite { obj_id: p.obj_id, mesh_m: &p.mesh, info: p.models_info_mm() })
        .collect();
    let paths = write_bop_models(out, &models)?;
    println!("wrote {} models and models_info.json to {}", paths.len(), out.display());
    Ok(paths)
}

/// Camera pose looking at the origin from `(elevation, azimuth)` at `distance_m`.
fn look_at_origin(elevation_deg: f64, azimuth_deg: f64, distance_m: f64) -> Isometry3<f64> {
    let (el, az) = (elevation_deg.to_radians(), azimuth_deg.to_radians());
    let eye = Point3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * distance_m;
    // Camera +Z towards the target, +Y down the image.
    let forward = (-eye.coords).normalize();
    let up_hint = if forward.z.abs() > 0.99 { Vector3::y() } else { Vector3::z() };
    let right = forward.cross(&up_hint).normalize();
    let down = forward.cross(&right);
    let world_r_cam = nalgebra::Rotation3::from_basis_unchecked(&[right, down, forward]);
    let world_t_cam = Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&world_r_cam),
    );
    world_t_cam.inverse()
}

fn sheet(tiles: &[Vec<RgbImage>]) -> RgbImage {
    let rows = tiles.len() as u32;
    let cols = tiles.iter().map(|r| r.len()).max().unwrap_or(0) as u32;
    let mut img = RgbImage::new(cols * TILE_PX, rows * TILE_PX);
    for (r, row) in tiles.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            image::imageops::replace(
                &mut img,
                t,
                i64::from(c as u32 * TILE_PX),
                i64::from(r as u32 * TILE_PX),
            );
        }
    }
    img
}

fn render_part_sheet(
    renderer: &mut Renderer,
    part: &Part,
    out_dir: &Path,
) -> anyhow::Result<PathBuf> {
    let mesh = RenderMesh::new(&part.mesh).with_context(|| format!("preparing {}", part.name))?;
    let k = Intrinsics::new(
        TILE_FOCAL_PX,
        TILE_FOCAL_PX,
        (TILE_PX as f64 - 1.0) / 2.0,
        (TILE_PX as f64 - 1.0) / 2.0,
        TILE_PX,
        TILE_PX,
    )?;
    let distance = VIEW_DISTANCE_DIAMETERS * part.diameter_m();
    let mut rows = Vec::with_capacity(VIEWS_DEG.len());
    for &(el, az) in &VIEWS_DEG {
        let instances =
            [RenderInstance { mesh: &mesh, cam_t_obj: look_at_origin(el, az, distance) }];
        let input = RenderInput { intrinsics: k, instances: &instances, window: None };
        let rendered = renderer.render(&input, &RenderParams::default())?;
        rows.push(vec![depth_image(rendered, None), normal_image(rendered), edge_image(rendered)]);
    }
    let path = out_dir.join(format!("{:02}_{}.png", part.obj_id, part.name));
    save_png(&sheet(&rows), &path)?;
    Ok(path)
}

/// Renders all parts laid out on a grid under the D415 colour camera at the working distance.
fn render_overview(
    renderer: &mut Renderer,
    parts: &[Part],
    out_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let meshes = parts.iter().map(|p| RenderMesh::new(&p.mesh)).collect::<Result<Vec<_>, _>>()?;
    let cols = 5usize;
    let instances: Vec<RenderInstance<'_>> = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let (r, c) = ((i / cols) as f64, (i % cols) as f64);
            let x = (c - (cols as f64 - 1.0) / 2.0) * OVERVIEW_SPACING_M;
            let y = (r - 0.5) * OVERVIEW_SPACING_M * 1.2;
            let tilt =
                UnitQuaternion::from_euler_angles(0.6 + 0.3 * c, -0.4 + 0.2 * r, 0.5 * i as f64);
            RenderInstance {
                mesh: m,
                cam_t_obj: Isometry3::from_parts(
                    Translation3::new(x, y, OVERVIEW_DISTANCE_M),
                    tilt,
                ),
            }
        })
        .collect();
    let input = RenderInput {
        intrinsics: Intrinsics::d415_color_1280x720(),
        instances: &instances,
        window: None,
    };
    let rendered = renderer.render(&input, &RenderParams::default())?;
    let mut paths = Vec::new();
    for (name, img) in [
        ("overview_depth.png", depth_image(rendered, None)),
        ("overview_normals.png", normal_image(rendered)),
        ("overview_instances.png", instance_image(rendered)),
        ("overview_edges.png", edge_image(rendered)),
    ] {
        let p = out_dir.join(name);
        save_png(&img, &p)?;
        paths.push(p);
    }
    Ok(paths)
}

/// `glint parts render --out DIR`: one contact sheet per part (rows: viewpoints; columns:
/// depth, normals, contour edges) and an overview of all parts under the D415 camera.
pub fn parts_render(out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let parts = library()?;
    let mut renderer = Renderer::new();
    for p in &parts {
        let path = render_part_sheet(&mut renderer, p, out)?;
        println!("  {}", path.display());
    }
    for path in render_overview(&mut renderer, &parts, out)? {
        println!("  {}", path.display());
    }
    Ok(())
}

/// Part of the demo's simulated totes.
pub const DEFAULT_SYNTH_PART: &str = "zigzag";
/// Scenes of the demo.
const DEMO_SCENES: u32 = 2;
/// Seed of the demo.
const DEMO_SEED: u64 = 1;

/// `glint demo --out DIR`: the main job on the embedded default — the part library as BOP
/// models and pictures, then simulated totes of one part with previews.
pub fn demo(out: &Path) -> anyhow::Result<()> {
    parts_export(&out.join("models"))?;
    println!("rendering the part library:");
    parts_render(&out.join("renders"))?;
    println!("simulating totes of `{DEFAULT_SYNTH_PART}`:");
    super::synth(&super::SynthJob {
        sources: vec![super::PartSource::Library(DEFAULT_SYNTH_PART.to_string())],
        scenes: DEMO_SCENES,
        seed: DEMO_SEED,
        out: out.join("totes"),
        preview: true,
        first_scene_id: 0,
        params: SceneParams::default(),
        mixed: false,
        sequence: None,
    })?;
    println!("done: open {0}/renders/*.png and {0}/totes/preview/*.png", out.display());
    Ok(())
}
