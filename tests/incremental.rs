//! Incremental MoPR (issue #14 item 6, DESIGN §5.5) on small simulated pick sequences: an
//! unchanged frame keeps every result and runs no ICP, a pick re-reasons the part that lay
//! under the picked one, a camera move falls back to a full run; and MoPR on a mixed tote of
//! two part types names each instance's part. Heavy (`e2e_`): one or two parts, coarse
//! templates, 4–5 instances, shortened loops.

use glint::eval::pose_error::{is_correct, AddsEvaluator};
use glint::mopr::incremental::{Change, Fallback};
use glint::mopr::{
    self, reason_incremental, IncrementalOutput, IncrementalParams, MoprOutput, MoprParams,
    PartModel, PreviousFrame,
};
use glint::parts;
use glint::results::ReasoningMode;
use glint::sim::scene::{SceneGenerator, SceneParams, SimFrame};
use glint::sim::sequence::{PickSequenceRun, SequenceParams};
use nalgebra::Translation3;

use super::mopr::{frame_of, part_model, small_params, small_tote_params, tote};

fn previous<'a>(f: &'a SimFrame, out: &'a MoprOutput) -> PreviousFrame<'a> {
    PreviousFrame {
        intrinsics: f.intrinsics,
        depth_m: &f.depth_lc_m,
        masks: &f.pred_ids,
        output: out,
    }
}

/// Incremental MoPR of `f1` from `f0` and its result, default thresholds.
fn incremental(
    f0: &SimFrame,
    out0: &MoprOutput,
    f1: &SimFrame,
    part: &PartModel,
    params: &MoprParams,
) -> IncrementalOutput {
    incremental_with(f0, out0, f1, part, params, &IncrementalParams::default())
}

fn incremental_with(
    f0: &SimFrame,
    out0: &MoprOutput,
    f1: &SimFrame,
    part: &PartModel,
    params: &MoprParams,
    inc: &IncrementalParams,
) -> IncrementalOutput {
    reason_incremental(&previous(f0, out0), &frame_of(f1), &[part], params, inc).unwrap()
}

fn scene_params() -> SceneParams {
    small_tote_params((4, 5))
}

#[test]
fn e2e_incremental_on_an_unchanged_frame_keeps_every_result_and_runs_no_icp() {
    let part = part_model("hex_nut");
    let f = tote("hex_nut", 3);
    let params = small_params();
    let full = mopr::reason(&frame_of(&f), &[&part], &params).unwrap();
    assert!(full.results.objects.len() >= 2);
    // Nothing re-scored on purpose: low-scored poses and unposed instances are kept too.
    let keep_all =
        IncrementalParams { keep_min_score: 0.0, unposed_retries: 0, ..Default::default() };
    let inc = incremental_with(&f, &full, &f, &part, &params, &keep_all);
    assert!(inc.changes.fallback.is_none(), "{:?}", inc.changes.fallback);
    assert!(inc.changes.removed.is_empty());
    let retried: Vec<_> =
        inc.changes.instances.iter().filter(|c| c.change != Change::Unchanged).collect();
    assert!(retried.is_empty(), "changed on an identical frame: {retried:?}");
    // The previous poses, untouched: same poses, scores, candidates, in the same order.
    assert_eq!(inc.output.results.objects, full.results.objects);
    assert_eq!(inc.output.results.unposed.len(), full.results.unposed.len());
    // Nothing was evaluated: no ICP, no rendering of candidates.
    assert_eq!(inc.output.timings.stages.icp, 0.0);
    assert!(inc.output.objects.iter().all(|t| t.evaluated == 0));
    let d = inc.output.results.diagnostics.as_ref().unwrap();
    assert_eq!(d.mode, ReasoningMode::Incremental);
    let counts = d.changes.unwrap();
    assert_eq!(counts.kept as usize, inc.changes.instances.len());
}

#[test]
fn e2e_incremental_re_reasons_the_part_under_the_picked_one() {
    let part = part_model("hex_nut");
    let nut = parts::by_name("hex_nut").unwrap();
    let scene = scene_params();
    let mut generator = SceneGenerator::new(&nut.mesh, &scene).unwrap();
    // Seed 28: the topmost nut rests on another, which shows 11 % more after the pick
    // (checked below; in seeds 0–39 of this sparse tote only 24 and 28 stack).
    let mut run = PickSequenceRun::start(
        &generator,
        &scene,
        &SequenceParams { picks: 1, ..SequenceParams::default() },
        28,
    )
    .unwrap();
    let f0 = run.frame(&mut generator, &scene).unwrap();
    let ids0 = run.inst_ids().to_vec();
    run.pick().unwrap();
    let f1 = run.frame(&mut generator, &scene).unwrap();
    let ids1 = run.inst_ids().to_vec();
    // The parts below the picked one: visible area grew by at least 8 %.
    let below: Vec<usize> = (0..ids1.len())
        .filter(|&g1| {
            let g0 = ids0.iter().position(|&id| id == ids1[g1]).unwrap();
            let (a, b) = (f0.visibility[g0].px_count_visib, f1.visibility[g1].px_count_visib);
            b as f64 > 1.08 * a as f64 && b > 400
        })
        .collect();
    assert!(!below.is_empty(), "seed 28 should uncover a part");
    let params = small_params();
    let full = mopr::reason(&frame_of(&f0), &[&part], &params).unwrap();
    let inc = incremental(&f0, &full, &f1, &part, &params);
    assert!(inc.changes.fallback.is_none(), "{:?}", inc.changes.fallback);
    // The picked nut's mask (and any fragment the segmenter split off in the first image).
    assert!(!inc.changes.removed.is_empty(), "{:?}", inc.changes);
    for g1 in below {
        // Its predicted mask: the one covering most of its GT visible pixels.
        let mut votes = std::collections::BTreeMap::<u32, usize>::new();
        for (&g, &p) in f1.gt_ids.iter().zip(&f1.pred_ids) {
            if g == g1 as u32 && p != glint::geometry::NO_INSTANCE {
                *votes.entry(p).or_default() += 1;
            }
        }
        let (&mask, _) = votes.iter().max_by_key(|(_, n)| **n).unwrap();
        let c = inc.changes.instances.iter().find(|c| c.mask_id == mask).unwrap();
        assert_ne!(c.change, Change::Unchanged, "{c:?}");
        if let Some(t) = inc.output.objects.iter().find(|t| t.mask_id == mask) {
            assert!(t.evaluated > 0, "mask {mask} was not re-reasoned");
        }
    }
    // The other nuts did not move: kept, or only re-scored where their pose scored low (the
    // shortened loops of these tests score below the keep score); none re-localised.
    let still = inc
        .changes
        .instances
        .iter()
        .filter(|c| matches!(c.change, Change::Unchanged | Change::Doubtful))
        .count();
    assert!(still >= 1, "{:?}", inc.changes);
    assert!(
        inc.changes.instances.iter().all(|c| !matches!(c.change, Change::Moved | Change::New)),
        "{:?}",
        inc.changes
    );
    // The re-reasoned result is as good: every pose is ADD-S correct against the new GT.
    let adds = AddsEvaluator::new(&part.model.samples.points).unwrap();
    for o in &inc.output.results.objects {
        let ok = f1
            .cam_t_obj
            .iter()
            .any(|g| is_correct(adds.adds(&o.cam_t_obj(), g), part.diameter_m(), 0.1));
        assert!(ok, "pose of mask {:?} is wrong", o.mask_id);
    }
}

#[test]
fn e2e_incremental_falls_back_to_a_full_run_when_the_camera_moved() {
    let part = part_model("hex_nut");
    let nut = parts::by_name("hex_nut").unwrap();
    let scene = scene_params();
    let mut generator = SceneGenerator::new(&nut.mesh, &scene).unwrap();
    let state = generator.drop_tote(&scene, 3).unwrap();
    let camera = SceneGenerator::camera(&scene, 3);
    let f0 = generator.render_with_camera(&scene, state.scene(), &camera, 3).unwrap();
    // One outer iteration is enough to see a full run.
    let params =
        glint::mopr::MoprParams { outer_iterations: 1, cem_iterations: 2, ..small_params() };
    let full = mopr::reason(&frame_of(&f0), &[&part], &params).unwrap();
    // The camera 5 mm farther away (depth), then 5 mm sideways (image shift).
    for (shift, what) in [([0.0, 0.0, 0.005], "depth"), ([0.005, 0.0, 0.0], "image")] {
        let mut moved = camera.clone();
        moved.cam_t_world = Translation3::new(shift[0], shift[1], shift[2]) * camera.cam_t_world;
        let f1 = generator.render_with_camera(&scene, state.scene(), &moved, 3).unwrap();
        let inc = incremental(&f0, &full, &f1, &part, &params);
        let f = inc.changes.fallback.clone();
        match what {
            "depth" => assert!(
                matches!(
                    f,
                    Some(Fallback::CameraMovedDepth { .. } | Fallback::TooMuchChanged { .. })
                ),
                "{what}: {f:?}"
            ),
            // 5 mm along the camera's x at about 0.65 m: the image moves right by ~7 px.
            _ => assert!(
                matches!(f, Some(Fallback::CameraMovedImage { dx_px, dy_px }) if dx_px >= 4 && dy_px.abs() <= 1),
                "{what}: {f:?} ({:?})",
                inc.changes.image_shift
            ),
        }
        let d = inc.output.results.diagnostics.as_ref().unwrap();
        assert_eq!(d.mode, ReasoningMode::IncrementalFallback, "{what}");
        assert!(d.note.contains("fell back"), "{}", d.note);
        // A full run: every instance reasoned.
        assert!(inc.output.objects.iter().any(|t| t.evaluated > 0));
    }
}

#[test]
fn e2e_mopr_names_the_part_of_each_instance_of_a_mixed_tote() {
    let names = ["hex_nut", "zigzag"];
    let models: Vec<_> = names.iter().map(|n| part_model(n)).collect();
    let library: Vec<_> = names.iter().map(|n| parts::by_name(n).unwrap()).collect();
    let meshes: Vec<_> = library.iter().map(|p| &p.mesh).collect();
    let scene = small_tote_params((5, 5));
    let mut generator = SceneGenerator::new_mixed(&meshes, &scene).unwrap();
    let f = generator.generate(&scene, 4).unwrap();
    let refs: Vec<_> = models.iter().collect();
    let out = mopr::reason(&frame_of(&f), &refs, &small_params()).unwrap();
    assert!(out.results.objects.len() >= 2, "{} poses", out.results.objects.len());
    // Each pose's obj_id is the part of the GT instance its mask covers most.
    let (mut right, mut total) = (0, 0);
    for o in &out.results.objects {
        let mask = o.mask_id.unwrap();
        let mut votes = std::collections::BTreeMap::<u32, usize>::new();
        for (&g, &p) in f.gt_ids.iter().zip(&f.pred_ids) {
            if p == mask && g != glint::geometry::NO_INSTANCE {
                *votes.entry(g).or_default() += 1;
            }
        }
        let (&g, _) = votes.iter().max_by_key(|(_, n)| **n).unwrap();
        let truth = models[f.part_index[g as usize]].obj_id();
        total += 1;
        right += usize::from(o.obj_id == truth);
    }
    eprintln!("mixed tote: {right} of {total} poses name the right part");
    assert!(right as f64 >= 0.75 * total as f64, "{right} of {total}");
}
