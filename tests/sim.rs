//! Integration tests of the simulated totes (`glint::sim`): a full physics drop of an elongated
//! hexagonal prism, checked with an exact convex inside test independent of the library's own
//! mesh check; determinism; re-settling after a pick; the tote mesh and camera together.

use glint::geometry::mesh::TriMesh;
use glint::geometry::primitives::{fan_prism, regular_polygon};
use glint::sim::camera::{place_camera, CameraParams};
use glint::sim::drop::{
    drop_instances, settle_after_pick, DecompositionParams, DropParams, DropScene, PartModel,
};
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

/// Every library part drops into the tote for one seed: 8–12 instances at rest, inside the
/// tote, actual meshes interpenetrating by at most 1 mm (`DropParams` defaults), and the same
/// seed gives the same poses.
#[test]
fn every_library_part_drops_at_rest_without_interpenetration() {
    let params = DropParams::default();
    for part in glint::parts::library().unwrap() {
        let t0 = std::time::Instant::now();
        let model = PartModel::new(&part.mesh, &DecompositionParams::default()).unwrap();
        let scene = drop_instances(&model, &params, 2)
            .unwrap_or_else(|e| panic!("{}: {e}", part.name))
            .into_scene();
        let r = &scene.report;
        eprintln!(
            "{}: {} hulls, {} instances, {} steps, {} attempt(s), mesh penetration {:.5} m, \
             tote violation {:.5} m, {:.2} s",
            part.name,
            model.hull_count(),
            scene.world_t_obj.len(),
            r.steps,
            r.attempts,
            r.max_mesh_penetration_m,
            r.max_tote_violation_m,
            t0.elapsed().as_secs_f64()
        );
        let n = scene.world_t_obj.len();
        assert!((8..=12).contains(&n), "{}: {n} instances", part.name);
        assert!(r.at_rest, "{}", part.name);
        assert!(r.max_mesh_penetration_m <= 1e-3, "{}: {}", part.name, r.max_mesh_penetration_m);
        assert!(r.max_tote_violation_m <= 1e-3, "{}: {}", part.name, r.max_tote_violation_m);
        if part.name == "gear" {
            let again = drop_instances(&model, &params, 2).unwrap().into_scene();
            assert_eq!(again.world_t_obj, scene.world_t_obj, "same seed, same poses");
        }
    }
}
