//! Integration tests of the simulated totes (`glint::sim`): a full physics drop of an elongated
//! hexagonal prism, checked with an exact convex inside test independent of the library's own
//! mesh check; determinism; re-settling after a pick; the tote mesh and camera together; every
//! library part and the long thin user parts of issue #14 (a hex bolt, a thin pin).

use glint::bop::models::{write_bop_models, ModelToWrite};
use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::primitives::{fan_prism, regular_polygon};
use glint::parts::{dowel_pin, hex_bolt, DowelPinParams, HexBoltParams};
use glint::sim::camera::{place_camera, CameraParams};
use glint::sim::drop::{
    drop_instances, settle_after_pick, DecompositionParams, DropError, DropParams, DropScene,
    PartModel,
};
use glint::sim::scene::{SceneError, SceneGenerator, SceneParams};
use nalgebra::{Isometry3, Point3, Vector3};

/// Across-flats radius and half length of the test prism, metres.
const PRISM_RADIUS_M: f64 = 0.012;
const PRISM_HALF_LENGTH_M: f64 = 0.035;

/// A closed hexagonal prism along z, outward counter-clockwise triangles.
fn hex_prism(r: f64, hl: f64) -> TriMesh {
    fan_prism(&regular_polygon(r, 6), hl)
}

/// Outward face planes (unit normal, offset) of a convex mesh, model frame.
fn planes(mesh: &TriMesh) -> Vec<(Vector3<f64>, f64)> {
    (0..mesh.triangles.len())
        .map(|t| {
            let n = mesh.face_normal_scaled(t).normalize();
            (n, n.dot(&mesh.corners(t)[0].coords))
        })
        .collect()
}

/// Exact depth of a model-frame point inside a convex mesh (0 outside).
fn convex_depth(planes: &[(Vector3<f64>, f64)], p: &Point3<f64>) -> f64 {
    let slack = planes.iter().map(|(n, d)| d - n.dot(&p.coords)).fold(f64::MAX, f64::min);
    slack.max(0.0)
}

/// Vertices, edge midpoints and a grid on every face: surface points of the prism.
fn surface_points(mesh: &TriMesh) -> Vec<Point3<f64>> {
    let mut pts = Vec::new();
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        for i in 0..=6 {
            for j in 0..=(6 - i) {
                let (s, u) = (i as f64 / 6.0, j as f64 / 6.0);
                pts.push(a + (b - a) * s + (c - a) * u);
            }
        }
    }
    pts
}

fn deepest_overlap(mesh: &TriMesh, poses: &[Isometry3<f64>]) -> f64 {
    let pl = planes(mesh);
    let pts = surface_points(mesh);
    let mut deepest = 0.0_f64;
    for (i, a) in poses.iter().enumerate() {
        for (j, b) in poses.iter().enumerate() {
            if i == j {
                continue;
            }
            let b_t_a = b.inverse() * a;
            for p in &pts {
                deepest = deepest.max(convex_depth(&pl, &(b_t_a * p)));
            }
        }
    }
    deepest
}

fn ten_prisms() -> Result<(TriMesh, PartModel, DropParams), glint::sim::drop::DropError> {
    let mesh = hex_prism(PRISM_RADIUS_M, PRISM_HALF_LENGTH_M);
    let part = PartModel::new(&mesh, &DecompositionParams::default())?;
    let params =
        DropParams { instance_count_min: 10, instance_count_max: 10, ..Default::default() };
    Ok((mesh, part, params))
}

fn assert_valid_rest(mesh: &TriMesh, scene: &DropScene, count: usize) {
    assert_eq!(scene.world_t_obj.len(), count);
    assert!(scene.report.at_rest, "{:?}", scene.report);
    // Inside the tote: every vertex within the inner footprint and above the floor (1 mm).
    let t = &scene.tote.params;
    for pose in &scene.world_t_obj {
        for v in &mesh.vertices {
            let p = pose * v;
            assert!(p.z >= -0.001, "vertex below the floor: {p}");
            assert!(p.x.abs() <= 0.5 * t.inner_size_x_m + 0.001, "through a wall: {p}");
            assert!(p.y.abs() <= 0.5 * t.inner_size_y_m + 0.001, "through a wall: {p}");
        }
        assert!(pose.translation.z < t.wall_height_m, "an instance rests above the walls");
    }
    // Settled, not hovering: a single layer of 24 mm-wide prisms has centres near 12 mm.
    let mean_z = scene.world_t_obj.iter().map(|p| p.translation.z).sum::<f64>() / count as f64;
    assert!(mean_z < 0.03, "mean centre height {mean_z} m");
    let exact = deepest_overlap(mesh, &scene.world_t_obj);
    assert!(exact <= 0.001, "prisms interpenetrate by {exact} m");
    assert!(scene.report.max_mesh_penetration_m <= 0.001);
    // The library's sampled check agrees with the exact one to within a millimetre.
    assert!((scene.report.max_mesh_penetration_m - exact).abs() < 0.001);
}

#[test]
fn drop_ten_prisms_comes_to_rest_inside_without_overlap_and_is_deterministic() {
    let (mesh, part, params) = ten_prisms().unwrap();
    let start = std::time::Instant::now();
    let a = drop_instances(&part, &params, 42).unwrap().into_scene();
    eprintln!(
        "drop of 10 prisms: {:.2} s, {} steps, {} attempt(s), {} hull(s), mesh penetration {:.5} m, contact depth {:.5} m",
        start.elapsed().as_secs_f64(),
        a.report.steps,
        a.report.attempts,
        part.hull_count(),
        a.report.max_mesh_penetration_m,
        a.report.max_contact_penetration_m,
    );
    assert_valid_rest(&mesh, &a, 10);
    let b = drop_instances(&part, &params, 42).unwrap().into_scene();
    assert_eq!(a.world_t_obj, b.world_t_obj, "same seed must give bitwise identical poses");
    let c = drop_instances(&part, &params, 43).unwrap().into_scene();
    assert_ne!(a.world_t_obj, c.world_t_obj);
    assert_valid_rest(&mesh, &c, 10);
}

#[test]
fn settle_after_pick_keeps_a_valid_pile() {
    let (mesh, part, params) = ten_prisms().unwrap();
    let mut state = drop_instances(&part, &params, 7).unwrap();
    // Pick the highest instance, as a robot would.
    let top = state
        .scene()
        .world_t_obj
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.translation.z.total_cmp(&b.1.translation.z))
        .map(|(i, _)| i)
        .unwrap();
    let report = settle_after_pick(&mut state, top).unwrap();
    assert!(report.at_rest);
    assert_valid_rest(&mesh, state.scene(), 9);
}

#[test]
fn camera_sees_the_settled_parts() {
    let (_, part, params) = ten_prisms().unwrap();
    let scene = drop_instances(&part, &params, 3).unwrap().into_scene();
    let cam = place_camera(&CameraParams::default(), 3);
    let k = &cam.intrinsics;
    for pose in &scene.world_t_obj {
        let p_cam = cam.cam_t_world * Point3::from(pose.translation.vector);
        let uv = k.project(&p_cam).unwrap();
        assert!(p_cam.z > 0.3 && p_cam.z < 0.95);
        assert!(
            uv.x >= 0.0 && uv.x < f64::from(k.width) && uv.y >= 0.0 && uv.y < f64::from(k.height)
        );
    }
    let tote_mesh = scene.tote.mesh();
    assert!(tote_mesh.validate().is_ok());
}

/// The long thin parts of issue #14 as a user gives them to `glint synth --models DIR
/// --obj-id N`: an ISO 4014 M10×50 hex bolt (shank 5× its diameter, 16 mm head) and an
/// ISO 8734 Ø3×40 dowel pin, written as BOP models and read back.
fn long_thin_user_parts() -> Vec<(&'static str, TriMesh)> {
    let parts = [
        hex_bolt(&HexBoltParams::default()).unwrap(),
        dowel_pin(&DowelPinParams::default()).unwrap(),
    ];
    let dir = tempfile::tempdir().unwrap();
    let models: Vec<ModelToWrite<'_>> = parts
        .iter()
        .enumerate()
        .map(|(i, p)| ModelToWrite {
            obj_id: i as u32 + 1,
            mesh_m: &p.mesh,
            info: p.models_info_mm(),
        })
        .collect();
    write_bop_models(dir.path(), &models).unwrap();
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let path = dir.path().join(format!("obj_{:06}.ply", i + 1));
            (p.name, load_bop_model(&path).unwrap())
        })
        .collect()
}

/// Every library part, and the long thin user parts, drop into the tote for one seed: 8–12
/// instances at rest, inside the tote, actual meshes interpenetrating by at most 1 mm
/// (`DropParams` defaults), and the same seed gives the same poses.
#[test]
fn every_library_part_drops_at_rest_without_interpenetration() {
    let params = DropParams::default();
    let library = glint::parts::library().unwrap().into_iter().map(|p| (p.name, p.mesh));
    for (name, mesh) in library.chain(long_thin_user_parts()) {
        let t0 = std::time::Instant::now();
        let model = PartModel::new(&mesh, &DecompositionParams::default()).unwrap();
        let scene = drop_instances(&model, &params, 2)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .into_scene();
        let r = &scene.report;
        eprintln!(
            "{}: {} hulls, {} instances, {} steps, {} attempt(s), mesh penetration {:.5} m, \
             tote violation {:.5} m, {:.2} s",
            name,
            model.hull_count(),
            scene.world_t_obj.len(),
            r.steps,
            r.attempts,
            r.max_mesh_penetration_m,
            r.max_tote_violation_m,
            t0.elapsed().as_secs_f64()
        );
        let n = scene.world_t_obj.len();
        assert!((8..=12).contains(&n), "{name}: {n} instances");
        assert!(r.at_rest, "{name}");
        assert!(r.max_mesh_penetration_m <= 1e-3, "{name}: {}", r.max_mesh_penetration_m);
        assert!(r.max_tote_violation_m <= 1e-3, "{name}: {}", r.max_tote_violation_m);
        if name == "gear" {
            let again = drop_instances(&model, &params, 2).unwrap().into_scene();
            assert_eq!(again.world_t_obj, scene.world_t_obj, "same seed, same poses");
        }
    }
}

/// Issue #14 item 5: `glint synth --models DIR --obj-id N` with a long hex bolt failed for 2
/// of 3 seeds ("no valid resting scene after 4 drops (last: meshes interpenetrate by
/// 0.0015 m)"). Each of 5 synth seeds of the bolt and of a Ø3 × 40 mm pin must now give a
/// valid pile on the *first* drop (one attempt: retries are not the fix).
#[test]
fn long_thin_user_parts_drop_on_the_first_try_for_every_seed() {
    let mut params = SceneParams::default();
    params.drop.max_attempts = 1;
    for (name, mesh) in long_thin_user_parts() {
        let generator = SceneGenerator::new(&mesh, &params).unwrap();
        for seed in 0..5 {
            let state = generator
                .drop_tote(&params, seed)
                .unwrap_or_else(|e| panic!("{name}, seed {seed}: {:#}", anyhow::Error::new(e)));
            let r = &state.scene().report;
            eprintln!(
                "{name} seed {seed}: {} instances, {} steps, mesh penetration {:.5} m",
                state.scene().world_t_obj.len(),
                r.steps,
                r.max_mesh_penetration_m
            );
            assert!(r.at_rest && r.max_mesh_penetration_m <= 1e-3, "{name}, seed {seed}: {r:?}");
        }
    }
}

/// The CLI prints errors as their chain (`{:#}`): each message appears once, not repeated
/// after a second colon.
#[test]
fn drop_failure_message_is_printed_once() {
    let e = SceneError::Drop(DropError::NoValidScene {
        attempts: 4,
        last_failure: "meshes interpenetrate by 0.0015 m".into(),
    });
    let text = format!("{:#}", anyhow::Error::new(e).context("scene 0"));
    assert_eq!(
        text,
        "scene 0: drop: no valid resting scene after 4 drops (last: meshes interpenetrate by \
         0.0015 m)"
    );
}
