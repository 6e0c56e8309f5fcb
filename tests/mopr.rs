//! End-to-end MoPR (issue #12) on a small simulated tote: LC depth and predicted masks in,
//! ADD-S-correct poses out, the same seed giving the same bytes, and instances without a pose
//! reported with their reason. Heavy (`e2e_`): one part, a coarse template set at one
//! distance, a few instances, shortened loops.

use glint::eval::pose_error::{is_correct, AddsEvaluator};
use glint::geometry::model::{ModelParams, ObjectModel};
use glint::geometry::NO_INSTANCE;
use glint::linemod::templates::{TemplateSet, TemplateSetParams};
use glint::mopr::baseline::{baseline, BaselineKind};
use glint::mopr::{self, MoprFrame, MoprParams, PartModel, PartParams};
use glint::parts;
use glint::results::NoPoseReason;
use glint::sim::scene::{SceneGenerator, SceneParams, SimFrame};

/// ADD-S threshold as a fraction of the diameter (BOP's 0.1 d).
const ADDS_FRACTION: f64 = 0.1;
/// Instances at least this visible count for recall.
const MIN_VISIB: f64 = 0.5;

pub(super) fn part_model(name: &str) -> PartModel {
    let part = parts::by_name(name).unwrap();
    let mp = ModelParams::default();
    let symmetries = part.symmetry_set(mp.continuous_symmetry_step_rad).unwrap();
    let model = ObjectModel::new(part.obj_id, part.mesh.clone(), symmetries, &mp).unwrap();
    // Level 2 (≈ 17° views) × 30° in-plane at the one distance of the fixed camera.
    let tp = TemplateSetParams {
        subdivisions: 2,
        in_plane_step_rad: 30f64.to_radians(),
        distances_m: vec![0.57],
        ..TemplateSetParams::default()
    };
    let templates = TemplateSet::build(&part.mesh, &tp).unwrap();
    PartModel::new(model, templates, &PartParams::default()).unwrap()
}

/// A small tote of `instances` (min, max) parts under a camera at 0.6 m (the templates'
/// one distance).
pub(super) fn small_tote_params(instances: (usize, usize)) -> SceneParams {
    let mut scene = SceneParams::default();
    (scene.drop.instance_count_min, scene.drop.instance_count_max) = instances;
    scene.camera.height_min_m = 0.6;
    scene.camera.height_max_m = 0.6;
    scene
}

/// The tote of `seed` with 4–5 `name` parts.
pub(super) fn tote(name: &str, seed: u64) -> SimFrame {
    tote_of(name, seed, (4, 5))
}

/// The tote of `seed` with `instances` (min, max) `name` parts.
pub(super) fn tote_of(name: &str, seed: u64, instances: (usize, usize)) -> SimFrame {
    let part = parts::by_name(name).unwrap();
    let scene = small_tote_params(instances);
    let mut generator = SceneGenerator::new(&part.mesh, &scene).unwrap();
    generator.generate(&scene, seed).unwrap()
}

pub(super) fn small_params() -> MoprParams {
    MoprParams {
        outer_iterations: 2,
        cem_iterations: 3,
        samples: 30,
        hypothesis_pool: 30,
        ..MoprParams::default()
    }
}

pub(super) fn frame_of(f: &SimFrame) -> MoprFrame<'_> {
    MoprFrame { intrinsics: f.intrinsics, rgb: &f.rgb, depth_m: &f.depth_lc_m, masks: &f.pred_ids }
}

/// (precision, recall over instances ≥ [`MIN_VISIB`] visible, posed count).
fn adds_scores(f: &SimFrame, part: &PartModel, out: &mopr::MoprOutput) -> (f64, f64, usize) {
    let pts: Vec<_> = part.model.samples.points.clone();
    let adds = AddsEvaluator::new(&pts).unwrap();
    let d = part.diameter_m();
    let correct = |est: &nalgebra::Isometry3<f64>, gt: &nalgebra::Isometry3<f64>| {
        is_correct(adds.adds(est, gt), d, ADDS_FRACTION)
    };
    let ests: Vec<_> = out.results.objects.iter().map(|o| o.cam_t_obj()).collect();
    let good = ests.iter().filter(|e| f.cam_t_obj.iter().any(|g| correct(e, g))).count();
    let visible: Vec<usize> = (0..f.cam_t_obj.len())
        .filter(|&k| {
            let v = &f.visibility[k];
            v.px_count_all > 0 && v.px_count_visib as f64 / v.px_count_all as f64 >= MIN_VISIB
        })
        .collect();
    let found =
        visible.iter().filter(|&&k| ests.iter().any(|e| correct(e, &f.cam_t_obj[k]))).count();
    let precision = if ests.is_empty() { 0.0 } else { good as f64 / ests.len() as f64 };
    let recall = if visible.is_empty() { 1.0 } else { found as f64 / visible.len() as f64 };
    (precision, recall, ests.len())
}

#[test]
fn e2e_mopr_poses_a_simulated_tote_and_is_deterministic() {
    let part = part_model("hex_nut");
    let f = tote("hex_nut", 3);
    let params = small_params();
    let out = mopr::reason(&frame_of(&f), &[&part], &params).unwrap();
    let (precision, recall, posed) = adds_scores(&f, &part, &out);
    eprintln!("MoPR: {posed} poses, precision {precision:.2}, recall {recall:.2}");
    assert!(posed >= 2, "only {posed} poses");
    assert!(precision >= 0.75, "precision {precision:.2}");
    assert!(recall >= 0.6, "recall {recall:.2}");
    // Scores order poses by reliability: in [0, 1], and every pose has candidates and a spread.
    for o in &out.results.objects {
        assert!((0.0..=1.0).contains(&o.score), "score {}", o.score);
        assert!(!o.candidates.is_empty());
        assert!(o.uncertainty.is_some_and(|u| u.rotation_sigma_rad.is_finite()));
    }
    // Every predicted mask is accounted for: a pose or a reason.
    let mut masks: Vec<u32> = f.pred_ids.iter().copied().filter(|&id| id != NO_INSTANCE).collect();
    masks.sort_unstable();
    masks.dedup();
    let accounted = out.results.objects.len() + out.results.unposed.len();
    assert_eq!(accounted, masks.len(), "{} masks, {accounted} accounted for", masks.len());
    // Occlusion latents were estimated (history: initial + one per outer iteration's E-step).
    assert_eq!(out.occlusion_history.len(), params.outer_iterations + 1);
    // Same seed, same poses, candidates and reasons (the diagnostics' stage times aside).
    let again = mopr::reason(&frame_of(&f), &[&part], &params).unwrap();
    let without_times = |o: &mopr::MoprOutput| {
        let mut v = o.results.to_json().unwrap();
        v.as_object_mut().unwrap().remove("diagnostics");
        v
    };
    assert_eq!(without_times(&out), without_times(&again));
}

#[test]
fn e2e_mopr_reports_an_instance_without_depth_instead_of_dropping_it() {
    let part = part_model("hex_nut");
    let f = tote("hex_nut", 5);
    // Erase the depth inside the largest predicted mask.
    let mut counts = std::collections::BTreeMap::<u32, usize>::new();
    for &id in f.pred_ids.iter().filter(|&&id| id != NO_INSTANCE) {
        *counts.entry(id).or_default() += 1;
    }
    let (&target, _) = counts.iter().max_by_key(|(_, n)| **n).unwrap();
    let mut depth = f.depth_lc_m.clone();
    for (z, &id) in depth.iter_mut().zip(&f.pred_ids) {
        if id == target {
            *z = 0.0;
        }
    }
    let frame = MoprFrame { depth_m: &depth, ..frame_of(&f) };
    let params = MoprParams { outer_iterations: 1, cem_iterations: 1, ..small_params() };
    for out in [
        mopr::reason(&frame, &[&part], &params).unwrap(),
        baseline(&frame, &[&part], &params, BaselineKind::Top1Icp).unwrap(),
    ] {
        let u = out.results.unposed.iter().find(|u| u.mask_id == target).expect("target reported");
        assert_eq!(u.reason, NoPoseReason::NoValidDepth, "{u:?}");
        assert!(out.results.objects.iter().all(|o| o.mask_id != Some(target)));
    }
}

#[test]
fn e2e_mopr_bounds_hold_for_the_sample_and_local_icp_may_leave_them() {
    use glint::mopr::objective::{Context, Rejection, Workspace};
    use glint::mopr::pose_mixture::PoseMixture;
    use glint::mopr::BoundCheck;
    use nalgebra::{Isometry3, UnitQuaternion, Vector3};
    use rand::SeedableRng;

    let part = part_model("hex_nut");
    let f = tote("hex_nut", 3);
    let params = MoprParams { cem_iterations: 1, ..small_params() };
    let scene = mopr::scene::Scene::prepare(&frame_of(&f), &[&part], &params).unwrap();
    // The most visible prepared instance and its GT pose (predicted masks carry the GT index).
    let i = (0..scene.instances.len()).max_by_key(|&i| scene.instances[i].pixel_count).unwrap();
    let gt = f.cam_t_obj[scene.instances[i].mask_id as usize];
    // Bounds as narrow as 0.3° around a hypothesis 6° off the GT (about an axis in the image
    // plane): the hypothesis is inside, the GT outside, a view 90° away far outside.
    let tilt = |deg: f64| {
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(deg.to_radians(), 0.0, 0.0));
        Isometry3::from_parts(gt.translation, gt.rotation * r)
    };
    let hypothesis = tilt(6.0);
    let symmetries = &part.model.symmetries;
    let fit =
        PoseMixture::fit(&[hypothesis], symmetries, mopr::MixtureKind::SalBgmm, 1, 0).unwrap();
    let bounds = fit.bounds(3.0, 0.1f64.to_radians(), 0.002);
    let mut ws = Workspace::new();
    let run = |check: BoundCheck, start: &[Isometry3<f64>], ws: &mut Workspace| {
        let p = MoprParams { bound_check: check, ..params.clone() };
        let ctx = Context::new(&scene, i, &part, Vec::new(), Some(&bounds), None, &p, ws).unwrap();
        assert!(ctx.outside_bounds(&hypothesis).is_none());
        assert_eq!(ctx.outside_bounds(&gt), Some(Rejection::RotationBound));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let icp_before = ws.seconds.icp;
        let out = mopr::cem::run(&ctx, start, &mut Vec::new(), None, &mut rng, 0, ws).unwrap();
        (out, ws.seconds.icp - icp_before)
    };
    // On the sample: local ICP moves the hypothesis out of the bounds, and it still stands.
    let (out, _) = run(BoundCheck::Sample, &[hypothesis], &mut ws);
    let best = *out.best().expect("the refined hypothesis passes");
    let p = MoprParams { bound_check: BoundCheck::Sample, ..params.clone() };
    let ctx = Context::new(&scene, i, &part, Vec::new(), Some(&bounds), None, &p, &mut ws).unwrap();
    assert_eq!(ctx.outside_bounds(&best.cam_t_obj), Some(Rejection::RotationBound));
    // On the candidate: the same refined pose is rejected.
    let (out, _) = run(BoundCheck::Candidate, &[hypothesis], &mut ws);
    assert!(out.best().is_none() && out.rejections.rotation_bound == 1, "{}", out.rejections);
    // A sample outside the bounds is rejected before local ICP (none runs).
    let (out, icp_seconds) = run(BoundCheck::Sample, &[tilt(90.0)], &mut ws);
    assert_eq!((out.evaluated, out.rejections.rotation_bound), (1, 1));
    assert_eq!(icp_seconds, 0.0);
}
