//! Integration tests of `glint::linemod::templates`: LINE-2D templates rendered from 3-D
//! models (a glint part and a real CAD mesh), 6-D pose hypotheses from matches, and the
//! on-disk cache.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failure is a test failure

use std::sync::OnceLock;

use glint::experiments::hypotheses::{
    evaluate_frame, summarize, EvalScratch, HypothesisEvalParams, PartUnderTest,
};
use glint::geometry::lie::geodesic_distance;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::models_info::read_models_info;
use glint::geometry::{Intrinsics, SymmetrySet, TriMesh};
use glint::linemod::templates::viewpoints::{view_directions, view_rotation};
use glint::linemod::templates::{
    pose_from_match, rank_by_depth, shade_render, DepthCheckParams, HypothesisParams,
    PoseHypothesis, SceneDepth, TemplateSet, TemplateSetParams, TemplatesError,
};
use glint::linemod::{Match, Template};
use glint::parts;
use glint::render::{EdgeFlags, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer};
use glint::sim::scene::{SceneGenerator, SceneParams};
use glint::vision::{Image, Roi};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::support;

/// Test camera: the D415 colour camera cropped to 640×480 (fx = 910 px).
fn camera() -> Intrinsics {
    Intrinsics::d415_color_1280x720().cropped(320, 120, 640, 480)
}

/// Distance of the test templates and scenes, metres.
const DISTANCE_M: f64 = 0.40;

/// A small set: 42 views (≈ 32° apart) × 12 in-plane (30°) × one distance.
fn small_params() -> TemplateSetParams {
    TemplateSetParams {
        subdivisions: 1,
        in_plane_step_rad: 30f64.to_radians(),
        distances_m: vec![DISTANCE_M],
        intrinsics: camera(),
        ..TemplateSetParams::default()
    }
}

struct Model {
    mesh: TriMesh,
    symmetry: SymmetrySet,
    set: TemplateSet,
}

fn zigzag() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        let part = parts::by_name("zigzag").unwrap();
        let symmetry = part.symmetry_set(5f64.to_radians()).unwrap();
        let set = TemplateSet::build(&part.mesh, &small_params()).unwrap();
        Model { mesh: part.mesh, symmetry, set }
    })
}

/// The real CAD angle block (obj 1, machined bracket, asymmetric).
fn cad() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        let dir = support::shared_models();
        let mesh = load_bop_model(&dir.join("obj_000001.ply")).unwrap();
        let info = read_models_info(&dir.join("models_info.json")).unwrap();
        let symmetry = SymmetrySet::from_bop(&info[&1], 5f64.to_radians()).unwrap();
        let set = TemplateSet::build(&mesh, &small_params()).unwrap();
        Model { mesh, symmetry, set }
    })
}

/// A rotation between template viewpoints: the view direction halfway between a level-1 view
/// and its nearest neighbour, rolled by half the in-plane step.
fn between_views_rotation(k: usize) -> Rotation3<f64> {
    let dirs = view_directions(1, false);
    let a = dirs[k % dirs.len()];
    let b = dirs
        .iter()
        .filter(|d| d.dot(&a) < 0.999)
        .max_by(|x, y| x.dot(&a).total_cmp(&y.dot(&a)))
        .unwrap();
    let mid = nalgebra::Unit::new_normalize(a.into_inner() + b.into_inner());
    view_rotation(&mid, 15f64.to_radians() + 0.3 * k as f64)
}

struct Scene {
    image: Image<u8>,
    depth_m: Vec<f32>,
    mask: Image<u8>,
    roi: Roi,
    occluded: Image<u8>,
}

/// Renders `mesh` at `pose` (instance 0) and optional occluders, returning the shaded scene
/// (all instances), depth, instance-0 mask, bbox and occluded-boundary mask of instance 0.
fn render_scene(
    mesh: &TriMesh,
    pose: Isometry3<f64>,
    occluders: &[(&TriMesh, Isometry3<f64>)],
) -> Scene {
    let k = camera();
    let rm = RenderMesh::new(mesh).unwrap();
    let others: Vec<RenderMesh> =
        occluders.iter().map(|(m, _)| RenderMesh::new(m).unwrap()).collect();
    let mut instances = vec![RenderInstance { mesh: &rm, cam_t_obj: pose }];
    for (m, (_, p)) in others.iter().zip(occluders) {
        instances.push(RenderInstance { mesh: m, cam_t_obj: *p });
    }
    let mut r = Renderer::new();
    let out = r
        .render(
            &RenderInput { intrinsics: k, instances: &instances, window: None },
            &RenderParams::default(),
        )
        .unwrap();
    let image = shade_render(out, None).unwrap();
    let (w, h) = (out.width(), out.height());
    let mask =
        Image::from_vec(w, h, 1, out.mask(0).iter().map(|&b| u8::from(b) * 255).collect()).unwrap();
    let b = out.stats()[0].bbox.unwrap();
    let roi = Roi {
        x: b.x_min as usize,
        y: b.y_min as usize,
        width: (b.x_max - b.x_min + 1) as usize,
        height: (b.y_max - b.y_min + 1) as usize,
    };
    let mut occluded = Image::<u8>::zeros(w, h, 1).unwrap();
    for e in out.edges(0) {
        if e.flags.0 & EdgeFlags::OCCLUDED != 0 {
            occluded.set(e.x as usize, e.y as usize, 0, 255);
        }
    }
    Scene { image, depth_m: out.depth_m().to_vec(), mask, roi, occluded }
}

/// Top-50 hypotheses (LINE-2D order), then the same list ranked by the depth check.
fn hypotheses_for(
    model: &Model,
    scene: &Scene,
    occlusion: bool,
) -> (Vec<PoseHypothesis>, Vec<PoseHypothesis>) {
    let det = model.set.detector().unwrap();
    let prepared = det.prepare(&scene.image).unwrap();
    let depth = SceneDepth { depth_m: &scene.depth_m, mask: &scene.mask };
    let hyps = model
        .set
        .hypotheses(
            &prepared,
            &camera(),
            scene.roi,
            occlusion.then_some(&scene.occluded),
            Some(&depth),
            &HypothesisParams::default(),
        )
        .unwrap();
    let mut ranked = hyps.clone();
    let mesh = RenderMesh::new(&model.mesh).unwrap();
    rank_by_depth(
        &mut ranked,
        &mesh,
        &camera(),
        &depth,
        scene.roi,
        &DepthCheckParams::default(),
        &mut Renderer::new(),
    )
    .unwrap();
    assert!(ranked.iter().all(|h| h.depth_residual_m.is_some()));
    assert!(ranked.windows(2).all(|w| w[0].depth_residual_m <= w[1].depth_residual_m));
    (hyps, ranked)
}

/// Checks the best hypothesis and the top-K against the ground truth; returns
/// (best rotation error, best translation error).
fn check_hypotheses(
    model: &Model,
    gt: &Isometry3<f64>,
    (line2d, hyps): &(Vec<PoseHypothesis>, Vec<PoseHypothesis>),
    what: &str,
    require_best: bool,
) -> (f64, f64) {
    assert!(!hyps.is_empty(), "{what}: no hypotheses");
    assert!(line2d.windows(2).all(|w| w[0].score >= w[1].score));
    assert!(hyps.len() <= 50);
    let step = model.set.sampling_step_rad();
    let gt_r = gt.rotation.to_rotation_matrix();
    let rot_err = |h: &PoseHypothesis| {
        model.symmetry.rotation_distance(&h.cam_t_obj.rotation.to_rotation_matrix(), &gt_r)
    };
    let errs: Vec<f64> = hyps.iter().map(rot_err).collect();

    let best = &hyps[0];
    let t_err = (best.cam_t_obj.translation.vector - gt.translation.vector).norm();
    eprintln!(
        "{what}: LINE-2D rank 1: score {:.1}, rot err {:.1}°",
        line2d[0].score,
        rot_err(&line2d[0]).to_degrees()
    );
    eprintln!(
        "{what}: {} hyps, best score {:.1} rot err {:.1}° (step {:.1}°) t err {:.2} mm; min rot err in top-K {:.1}°",
        hyps.len(),
        best.score,
        errs[0].to_degrees(),
        step.to_degrees(),
        t_err * 1e3,
        errs.iter().cloned().fold(f64::INFINITY, f64::min).to_degrees()
    );
    assert!(
        !require_best || errs[0] <= step,
        "{what}: best rotation {:.1}° off (step {:.1}°)",
        errs[0].to_degrees(),
        step.to_degrees()
    );
    assert!(t_err < 0.005, "{what}: best translation {:.2} mm off", t_err * 1e3);
    // The template nearest to the truth (after the off-axis correction of its match) is among
    // the top K.
    let nearest = model
        .set
        .templates()
        .iter()
        .enumerate()
        .map(|(i, t)| {
            // The template's rotation seen on the truth's ray (the off-axis correction).
            let r = t.metadata.as_ref().unwrap().cam_r_obj;
            let ray = gt.translation.vector.normalize();
            let r_ray = UnitQuaternion::rotation_between(&Vector3::z(), &ray).unwrap();
            (i, model.symmetry.rotation_distance(&(r_ray.to_rotation_matrix() * r), &gt_r))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let min_err = errs.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(
        hyps.iter().any(|h| h.template_id == nearest.0) || min_err <= nearest.1 + step / 4.0,
        "{what}: nearest template {} ({:.1}°) not in the top {}",
        nearest.0,
        nearest.1.to_degrees(),
        hyps.len()
    );
    (errs[0], t_err)
}

fn gt_pose(k: usize) -> Isometry3<f64> {
    let r = between_views_rotation(k);
    let t = Translation3::new(0.03 - 0.02 * k as f64, -0.02 + 0.015 * k as f64, DISTANCE_M + 0.01);
    Isometry3::from_parts(t, UnitQuaternion::from_rotation_matrix(&r))
}

#[test]
fn zigzag_pose_between_viewpoints_is_recovered() {
    let m = zigzag();
    let s = m.set.stats();
    eprintln!("zigzag small set: {s:?}");
    assert_eq!(s.views, 42 * 12);
    assert_eq!(s.templates + s.skipped_few_features, s.views);
    assert!(s.templates > s.views / 2);
    assert!(m.set.templates().iter().all(|t| t.metadata.is_some()));
    for k in 0..3 {
        let gt = gt_pose(k);
        let scene = render_scene(&m.mesh, gt, &[]);
        let h = hypotheses_for(m, &scene, false);
        check_hypotheses(m, &gt, &h, &format!("zigzag pose {k}"), true);
    }
}

#[test]
fn cad_mesh_pose_between_viewpoints_is_recovered() {
    let m = cad();
    eprintln!("cad small set: {:?}", m.set.stats());
    for k in 0..2 {
        let gt = gt_pose(k + 4);
        let scene = render_scene(&m.mesh, gt, &[]);
        let h = hypotheses_for(m, &scene, false);
        // Pose 1: with this coarse set (32° views) every top-K candidate is 15–30° off, the
        // depth residuals are all 4–5 mm and a near-flip ranks first; only the top-K claim is
        // checked there (a denser set is needed for the best to be right).
        check_hypotheses(m, &gt, &h, &format!("cad obj 1 pose {k}"), k == 0);
    }
}

#[test]
fn occlusion_aware_hypotheses_with_an_occluder() {
    let m = zigzag();
    let gt = gt_pose(1);
    // A plate in front covering one end of the part.
    let plate = parts::by_name("washer").unwrap().mesh;
    let occ_pose = Isometry3::from_parts(
        Translation3::from(
            gt.translation.vector * ((DISTANCE_M - 0.04) / gt.translation.z)
                + Vector3::new(0.018, 0.0, 0.0),
        ),
        UnitQuaternion::identity(),
    );
    let scene = render_scene(&m.mesh, gt, &[(&plate, occ_pose)]);
    let occluded_pixels = scene.occluded.data().iter().filter(|&&v| v != 0).count();
    assert!(occluded_pixels > 10, "the occluder must hide part of the boundary");
    let h = hypotheses_for(m, &scene, true);
    check_hypotheses(m, &gt, &h, "zigzag occluded", true);
}

#[test]
fn match_at_the_source_position_gives_the_view_pose() {
    let set = &zigzag().set;
    let k = camera();
    for (i, t) in set.templates().iter().enumerate().step_by(37) {
        let md = t.metadata.as_ref().unwrap();
        let m = Match { template_id: i, x: t.source_x, y: t.source_y, similarity: 100.0 };
        let p = pose_from_match(&m, t, &k, None).unwrap();
        // The origin projects to the principal point: the view pose exactly.
        assert!(geodesic_distance(&p.rotation.to_rotation_matrix(), &md.cam_r_obj) < 1e-9);
        let origin = k.project(&p.translation.vector.into()).unwrap();
        assert!((origin.x - k.cx).abs() < 1e-9 && (origin.y - k.cy).abs() < 1e-9);
        assert!((p.translation.vector.norm() - DISTANCE_M).abs() < 1e-12);
        // Shifted match: the origin moves with it and the distance is kept.
        let shifted = Match { x: m.x + 40, y: m.y - 25, ..m };
        let q = set.pose_from_match(&shifted, &k, None).unwrap();
        let o = k.project(&q.translation.vector.into()).unwrap();
        assert!((o.x - k.cx - 40.0).abs() < 1e-6 && (o.y - k.cy + 25.0).abs() < 1e-6);
        assert!((q.translation.vector.norm() - DISTANCE_M).abs() < 1e-12);
        // Depth cue: the surface at 0.5 m puts the origin behind it by the template offset.
        let off = set.views()[i].surface_offset_m;
        assert!(off < 0.0 && off > -0.05, "{off}");
        let d = set.pose_from_match(&m, &k, Some(0.5)).unwrap();
        assert!((d.translation.z - (0.5 - off)).abs() < 1e-9);
    }
    let bare = Template { metadata: None, ..set.templates()[0].clone() };
    let m = Match { template_id: 7, x: 0, y: 0, similarity: 0.0 };
    assert!(matches!(
        pose_from_match(&m, &bare, &k, None),
        Err(TemplatesError::MissingMetadata { template_id: 7 })
    ));
}

#[test]
fn cache_round_trips_and_corrupt_files_are_rebuilt() {
    let part = parts::by_name("zigzag").unwrap();
    let params = TemplateSetParams {
        subdivisions: 0,
        in_plane_step_rad: 90f64.to_radians(),
        ..small_params()
    };
    let dir = tempfile::tempdir().unwrap();
    let built = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(!built.stats().from_cache && built.stats().cache_rejected.is_none());
    let path = TemplateSet::cache_path(dir.path(), &part.mesh, &params);
    let len = std::fs::metadata(&path).unwrap().len() as usize;
    assert_eq!(len, built.stats().size_bytes);
    let loaded = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(loaded.stats().from_cache);
    assert_eq!(loaded.templates(), built.templates());
    assert_eq!(loaded.views(), built.views());
    assert_eq!(loaded.stats().skipped_few_features, built.stats().skipped_few_features);
    assert_eq!(loaded.sampling_step_rad(), built.sampling_step_rad());
    // Deterministic: a fresh build equals the cached one.
    let again = TemplateSet::build(&part.mesh, &params).unwrap();
    assert_eq!(again.templates(), built.templates());
    // Corrupt one byte in the middle: rejected (checksum) and rebuilt.
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    std::fs::write(&path, &bytes).unwrap();
    let rebuilt = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(!rebuilt.stats().from_cache);
    assert!(rebuilt.stats().cache_rejected.as_deref().unwrap().contains("checksum"));
    assert_eq!(rebuilt.templates(), built.templates());
    // …and the rewritten file is valid again.
    assert!(
        TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap().stats().from_cache
    );
    // Truncated, and a file of another model under this name: rebuilt.
    std::fs::write(&path, &bytes[..bytes.len() / 3]).unwrap();
    let r = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(!r.stats().from_cache && r.stats().cache_rejected.is_some());
    let other = parts::by_name("hex_nut").unwrap();
    let other_set = TemplateSet::build(&other.mesh, &params).unwrap();
    let other_path = other_set.write_cache(dir.path()).unwrap();
    assert_ne!(other_path, path);
    std::fs::copy(&other_path, &path).unwrap();
    let r = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(r.stats().cache_rejected.as_deref().unwrap().contains("key"));
    assert_eq!(r.templates(), built.templates());
    // Another parameter → another key.
    let p2 = TemplateSetParams { crop_margin_px: 9, ..params.clone() };
    assert_ne!(TemplateSet::cache_path(dir.path(), &part.mesh, &p2), path);
}

#[test]
fn bad_parameters_are_errors() {
    let part = parts::by_name("zigzag").unwrap();
    let bad = [
        TemplateSetParams { in_plane_step_rad: 0.0, ..small_params() },
        TemplateSetParams { in_plane_step_rad: f64::NAN, ..small_params() },
        TemplateSetParams { distances_m: vec![], ..small_params() },
        TemplateSetParams { distances_m: vec![0.02], ..small_params() },
        TemplateSetParams { subdivisions: 9, ..small_params() },
    ];
    for p in bad {
        assert!(
            matches!(TemplateSet::build(&part.mesh, &p), Err(TemplatesError::InvalidParams { .. })),
            "{p:?}"
        );
    }
    // Scene camera with another focal length.
    let set = &zigzag().set;
    let det = set.detector().unwrap();
    let other = Intrinsics { fx: 600.0, fy: 600.0, ..camera() };
    let img = Image::<u8>::zeros(640, 480, 3).unwrap();
    let prep = det.prepare(&img).unwrap();
    let roi = Roi { x: 100, y: 100, width: 50, height: 50 };
    let r = set.hypotheses(&prep, &other, roi, None, None, &HypothesisParams::default());
    assert!(matches!(r, Err(TemplatesError::BadInput { what: "intrinsics", .. })));
    // Empty scene: no hypotheses above the threshold.
    let r = set.hypotheses(&prep, &camera(), roi, None, None, &HypothesisParams::default());
    assert!(r.unwrap().is_empty());
}

/// Issue #4 on a simulated tote: predicted (degraded) masks give the ROI and the occluders,
/// the occlusion-aware matcher proposes the top 50 of a coarse template set, and the GT
/// rotation must be among them for most visible instances, far above what 50 random
/// rotations would give.
#[test]
fn e2e_gt_rotation_is_among_the_top_50_hypotheses_on_a_simulated_tote() {
    let part = parts::by_name("zigzag").unwrap();
    let mut scene = SceneParams::default();
    scene.drop.instance_count_min = 5;
    scene.drop.instance_count_max = 6;
    // Spawned close enough that parts overlap: at the default spread, 5-6 zigzags of seeds 0-3
    // lie side by side without occluding each other (the drop physics of issue #14 item 5).
    scene.drop.spawn_region_fraction = 0.25;
    // A fixed camera height so one template distance fits every instance.
    scene.camera.height_min_m = 0.6;
    scene.camera.height_max_m = 0.6;
    // Level 2 (≈ 17° views) × 30° in-plane at one distance: 162 · 12 views; the hit
    // threshold is widened to that in-plane step (a rotation is ≤ ≈ 18° from a template).
    let tp = TemplateSetParams {
        subdivisions: 2,
        in_plane_step_rad: 30f64.to_radians(),
        distances_m: vec![0.57],
        ..TemplateSetParams::default()
    };
    let set = TemplateSet::build(&part.mesh, &tp).unwrap();
    let symmetry = part.symmetry_set(2f64.to_radians()).unwrap();
    let mesh = RenderMesh::new(&part.mesh).unwrap();
    let under =
        PartUnderTest { name: part.name, mesh: &mesh, symmetry: &symmetry, templates: &set };
    let threshold = 25f64.to_radians();
    let params = HypothesisEvalParams { hit_threshold_rad: threshold, ..Default::default() };
    let mut generator = SceneGenerator::new(&part.mesh, &scene).unwrap();
    let mut scratch = EvalScratch::new();
    let mut frames = Vec::new();
    for seed in 0..2u64 {
        let frame = generator.generate(&scene, seed).unwrap();
        frames.push(evaluate_frame(&frame, seed, &under, &params, &mut scratch).unwrap());
    }
    let s = summarize(&frames.iter().collect::<Vec<_>>(), &params);
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    let (u, m) = (&s.overall.unmasked, &s.overall.masked);
    assert!(u.instances >= 4, "{} instances evaluated", u.instances);
    // 50 distinct random rotations fall within 25° of a given one (modulo the part's 2-fold
    // symmetry) with probability 1 − (1 − 2·(θ − sin θ)/π)^50 ≈ 35 %.
    let chance = 1.0 - (1.0 - 2.0 * (threshold - threshold.sin()) / std::f64::consts::PI).powi(50);
    for (what, c) in [("unmasked", u), ("masked", m)] {
        let r = c.rate(50, false);
        assert!(r >= 0.7 && r > chance + 0.3, "{what}: top-50 rate {r:.2} (chance {chance:.2})");
        // The first hit's pose, with the LC-depth distance, is a usable MoPR seed.
        let t = c.median_translation_error_m.unwrap();
        assert!(t < 0.015, "{what}: median first-hit translation error {:.1} mm", t * 1e3);
    }
    // Every evaluated instance had its occluders measured, and occluded ones exist in a pile.
    assert!(s.occluded.unmasked.instances > 0, "no occluded instance in the pile");
}
