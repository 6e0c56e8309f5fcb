use nalgebra::{Isometry3, Vector3};

use super::labels::{UnattributedReason, WithheldReason};
use super::*;
use crate::bop::dataset::BopDataset;
use crate::bop::images::read_depth_png;
use crate::camera::{PickOutcome, PickSettle};
use crate::results::{
    Candidate, NoPoseReason, ObjectPose, PoseResults, PoseSource, PoseUncertainty, StoredPose,
    UnposedInstance,
};
use crate::store::synthetic::{synthetic_scene, SyntheticSceneParams};
use crate::store::{GraspResult, Pick, PickFeedback};

fn params() -> SyntheticSceneParams {
    SyntheticSceneParams { width: 16, height: 12, frames: 2, aligned_depth: true }
}

fn pose(x_m: f64, y_m: f64) -> Isometry3<f64> {
    Isometry3::new(Vector3::new(x_m, y_m, 0.6), Vector3::new(0.3, -1.1, 2.0))
}

/// Three poses: 0 MoPR with uncertainty, 1 chosen by the metric's vote, 2 doubtful.
fn results() -> PoseResults {
    let mut a = ObjectPose::new(1, &pose(0.0, 0.0), 0.9, PoseSource::Mopr);
    a.uncertainty = Some(PoseUncertainty { rotation_sigma_rad: 0.02, translation_sigma_m: 0.001 });
    a.visib_fract = Some(0.8);
    let mut b = ObjectPose::new(2, &pose(0.1, 0.0), 0.7, PoseSource::MoprMetric);
    let cand =
        |elbo, votes| Candidate { pose: StoredPose::from_isometry(&pose(0.1, 0.0)), elbo, votes };
    b.candidates = vec![cand(-1.0, Some(7)), cand(-2.0, Some(3)), cand(-3.0, Some(0))];
    let c = ObjectPose::new(1, &pose(0.0, 0.1), 0.5, PoseSource::Mopr);
    let mut r = PoseResults::new(vec![a, b, c]);
    r.doubtful = vec![2];
    r.unposed.push(UnposedInstance {
        mask_id: 9,
        reason: NoPoseReason::NoValidDepth,
        detail: "3 valid pixels".into(),
    });
    r
}

fn with_feedback(mut p: Pick, result: GraspResult, time_unix_ms: u64) -> Pick {
    p.feedback = Some(PickFeedback { result, time_unix_ms });
    p
}

fn sim_pick(scene: SceneId) -> Pick {
    let mut p = Pick::feedback(scene, 0, true, 50);
    p.outcome = Some(PickOutcome {
        removed_index: 0,
        removed_cam_t_obj_m: [0.0, 0.0, 0.6],
        match_distance_m: 0.0,
        instances_before: 3,
        instances_after: 2,
        settle: PickSettle {
            steps: 1,
            at_rest: true,
            max_displacement_m: 0.0,
            max_mesh_penetration_m: 0.0,
            elapsed_s: 0.0,
        },
        refilled: false,
    });
    p
}

/// Picks on `scene`: a failed robot pick on instance 0 then a successful one (the latest word
/// counts: a label), a position pick 5 mm from pose 1 that failed (withheld), and a success
/// on the doubtful pose 2 (confirmed: a label), plus a simulated pick (unattributed).
fn picks(scene: SceneId) -> Vec<Pick> {
    let mut near_1 = Pick::feedback(scene, 0, true, 30);
    near_1.instance = None;
    near_1.cam_t_obj_m = Some([0.105, 0.0, 0.6]);
    vec![
        with_feedback(Pick::feedback(scene, 0, true, 10), GraspResult::Failure, 11),
        with_feedback(Pick::feedback(scene, 0, true, 20), GraspResult::Success, 21),
        with_feedback(near_1, GraspResult::Failure, 31),
        with_feedback(Pick::feedback(scene, 2, true, 40), GraspResult::Success, 41),
        sim_pick(scene),
    ]
}

fn store_with_scenes(dir: &Path, n: u64) -> (Store, Vec<SceneId>) {
    let store = Store::open(&dir.join("store"), &StoreConfig::default()).unwrap();
    let ids = (0..n).map(|s| store.commit_scene(synthetic_scene(s, &params())).unwrap()).collect();
    (store, ids)
}

fn sidecar(dir: &Path) -> PseudoLabelSidecar {
    serde_json::from_slice(&std::fs::read(dir.join(PSEUDO_LABELS_FILE)).unwrap()).unwrap()
}

#[test]
fn export_round_trips_through_the_bop_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let (store, ids) = store_with_scenes(tmp.path(), 2);
    let r = results();
    store.put_results(ids[0], &r).unwrap();
    for p in picks(ids[0]) {
        store.add_pick(&p).unwrap();
    }
    let out = tmp.path().join("bop");
    let mut calls = Vec::new();
    let summary =
        export_store(&store, &out, &ExportOptions::default(), |d, t| calls.push((d, t))).unwrap();
    assert_eq!(calls, [(1, 2), (2, 2)]);
    assert_eq!((summary.scenes, summary.images, summary.labels), (2, 2, 2), "{summary:?}");
    assert_eq!((summary.withheld, summary.unposed, summary.picks), (1, 1, 4), "{summary:?}");
    assert_eq!((summary.without_results, summary.extra_frames), (1, 2), "{summary:?}");
    assert!(summary.skipped.is_empty());

    let ds = BopDataset::open(&out).unwrap();
    let scene_ids: Vec<u64> =
        ds.scene_ids(DEFAULT_SPLIT).unwrap().into_iter().map(u64::from).collect();
    assert_eq!(scene_ids, [ids[0].0, ids[1].0]);
    let scene = ds.load_scene(DEFAULT_SPLIT, ids[0].0 as u32).unwrap();
    assert!(scene.gt_info.is_none(), "no scene_gt_info.json is made up");
    // Labels: poses 0 and 2 (confirmed by a success); 1 is withheld (failed grasp).
    let gt = &scene.gt[&IMAGE_ID];
    let labelled = [0, 2];
    assert_eq!(gt.len(), labelled.len());
    for (g, &i) in gt.iter().zip(&labelled) {
        let want = r.objects[i].cam_t_obj();
        let got = g.pose().unwrap();
        assert_eq!(g.obj_id, r.objects[i].obj_id);
        assert!((got.translation.vector - want.translation.vector).norm() < 1e-6);
        assert!(got.rotation.angle_to(&want.rotation) < 1e-6);
    }
    // Images: the stored PNGs, colour-registered depth at the stored scale.
    let cam = &scene.camera[&IMAGE_ID];
    assert_eq!(cam.depth_scale, crate::store::DEFAULT_DEPTH_SCALE_MM);
    assert!(cam.depth_cam_k.is_none(), "registered depth");
    assert_eq!(
        std::fs::read(scene.dir.join(RGB_FILE)).unwrap(),
        store.frame_rgb_png(ids[0], 0).unwrap()
    );
    let depth = read_depth_png(&scene.dir.join(DEPTH_FILE), cam.depth_scale).unwrap();
    assert_eq!(depth.depth_m, store.frame_depth_aligned(ids[0], 0).unwrap().unwrap().depth_m);
    assert!(scene.dir.join(labels::SCENE_POSE_EST).is_file());

    // The sidecar: labels[i] describes scene_gt entry i; picks land on their instance.
    let side = sidecar(&scene.dir);
    assert_eq!(side.format, PSEUDO_LABEL_FORMAT);
    assert_eq!(side.store_scene_id, ids[0]);
    let im = &side.images[&IMAGE_ID.to_string()];
    assert!(im.has_results);
    let instances: Vec<usize> = im.labels.iter().map(|l| l.instance).collect();
    assert_eq!(instances, labelled);
    for (k, l) in im.labels.iter().enumerate() {
        assert_eq!(l.gt_index, Some(k));
    }
    let first = &im.labels[0];
    assert_eq!(first.source, PoseSource::Mopr);
    let u = first.uncertainty.unwrap();
    assert!((u.translation_sigma_mm - 1.0).abs() < 1e-12 && u.rotation_sigma_rad == 0.02);
    assert_eq!(first.visib_fract, Some(0.8));
    let pick_times: Vec<u64> = first.picks.iter().map(|p| p.time_unix_ms).collect();
    assert_eq!(pick_times, [10, 20]);
    assert_eq!((first.grasp, first.withheld), (Some(GraspResult::Success), None));
    let confirmed = &im.labels[1];
    assert!(confirmed.doubtful && confirmed.withheld.is_none(), "a success confirms it");
    let w = &im.withheld[0];
    assert_eq!((w.instance, w.gt_index, w.withheld), (1, None, Some(WithheldReason::FailedGrasp)));
    assert_eq!((w.picks.len(), w.picks[0].pick_index), (1, 2), "matched by position");
    assert_eq!(w.source, PoseSource::MoprMetric);
    let vote = w.vote.unwrap();
    assert_eq!((vote.candidates_voted, vote.total_votes, vote.winner_votes), (2, 10, 7));
    assert_eq!((w.candidates, w.best_candidate_elbo), (3, Some(-1.0)));
    assert_eq!(im.unposed[0].mask_id, 9);
    assert_eq!(im.unattributed_picks.len(), 1);
    assert_eq!(
        im.unattributed_picks[0].unattributed,
        Some(UnattributedReason::SimGroundTruthIndex)
    );

    // The scene without results: an empty scene_gt.json, said so in the sidecar.
    let bare = ds.load_scene(DEFAULT_SPLIT, ids[1].0 as u32).unwrap();
    assert!(bare.gt[&IMAGE_ID].is_empty());
    let im = &sidecar(&bare.dir).images[&IMAGE_ID.to_string()];
    assert!(!im.has_results && im.labels.is_empty() && im.withheld.is_empty());
    assert!(!bare.dir.join(labels::SCENE_POSE_EST).exists());
}

#[test]
fn doubtful_poses_are_withheld_unless_asked_for() {
    let r = results();
    let plain = pseudo_labels(Some(&r), &[], &LabelPolicy::default());
    assert_eq!(plain.gt.len(), 2);
    assert_eq!(plain.image.withheld[0].instance, 2);
    assert_eq!(plain.image.withheld[0].withheld, Some(WithheldReason::Doubtful));
    let all = pseudo_labels(Some(&r), &[], &LabelPolicy { include_doubtful: true });
    assert_eq!(all.gt.len(), 3);
    assert!(all.image.withheld.is_empty());
    let flagged = &all.image.labels[2];
    assert_eq!((flagged.gt_index, flagged.doubtful), (Some(2), true));
    assert_eq!(flagged.withheld, Some(WithheldReason::Doubtful), "says why it is doubtful");
    // A pick reported failed without feedback is a failure; a default success says nothing.
    let mut failed = Pick::feedback(SceneId(1), 0, false, 5);
    let l = pseudo_labels(Some(&r), std::slice::from_ref(&failed), &LabelPolicy::default());
    assert_eq!(l.image.withheld[0].withheld, Some(WithheldReason::FailedGrasp));
    failed.success = true;
    let l = pseudo_labels(Some(&r), &[failed], &LabelPolicy::default());
    assert_eq!((l.gt.len(), l.image.labels[0].grasp), (2, None));
}

#[test]
fn picks_without_a_pose_are_unattributed() {
    let r = results();
    let mut far = Pick::feedback(SceneId(1), 0, true, 1);
    far.instance = None;
    far.cam_t_obj_m = Some([0.5, 0.5, 0.6]);
    let unknown = Pick::feedback(SceneId(1), 9, true, 2);
    let l = pseudo_labels(Some(&r), &[far.clone(), unknown], &LabelPolicy::default());
    let why: Vec<_> = l.image.unattributed_picks.iter().map(|p| p.unattributed).collect();
    assert_eq!(
        why,
        [Some(UnattributedReason::NoPoseNear), Some(UnattributedReason::UnknownInstance)]
    );
    let none = pseudo_labels(None, &[far], &LabelPolicy::default());
    assert!(none.gt.is_empty() && !none.image.has_results);
    assert_eq!(none.image.unattributed_picks[0].unattributed, Some(UnattributedReason::NoResults));
}

#[test]
fn options_filter_scenes() {
    let tmp = tempfile::tempdir().unwrap();
    let (store, ids) = store_with_scenes(tmp.path(), 3);
    store.put_results(ids[1], &results()).unwrap();
    let out = tmp.path().join("posed");
    let opts = ExportOptions { only_posed: true, ..ExportOptions::default() };
    let s = export_store(&store, &out, &opts, |_, _| {}).unwrap();
    assert_eq!((s.scenes, s.unlabelled_left_out), (1, 2));
    let out = tmp.path().join("since");
    let opts = ExportOptions { since: Some(ids[1]), split: "x".into(), ..ExportOptions::default() };
    let s = export_store(&store, &out, &opts, |_, _| {}).unwrap();
    assert_eq!(s.scenes, 2);
    assert!(out.join("x").join(format!("{:06}", ids[2])).is_dir());
    assert!(!out.join("x").join(format!("{:06}", ids[0])).exists());
}

#[test]
fn a_damaged_scene_is_skipped_and_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (store, ids) = store_with_scenes(tmp.path(), 3);
    let file = files::frame_file(&store.path, ids[1], 0, BlobKind::Rgb);
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&file, bytes).unwrap();
    let out = tmp.path().join("bop");
    let s = export_store(&store, &out, &ExportOptions::default(), |_, _| {}).unwrap();
    assert_eq!(s.scenes, 2);
    assert_eq!(s.skipped.len(), 1);
    assert_eq!(s.skipped[0].id, ids[1]);
    assert!(s.skipped[0].problem.contains(&file.display().to_string()), "{}", s.skipped[0].problem);
    assert!(!out.join(DEFAULT_SPLIT).join(format!("{:06}", ids[1])).exists());
}

#[test]
fn refuses_a_full_output_folder_and_a_missing_store() {
    let tmp = tempfile::tempdir().unwrap();
    let (store, _) = store_with_scenes(tmp.path(), 1);
    let out = tmp.path().join("full");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let e = export_store(&store, &out, &ExportOptions::default(), |_, _| {}).unwrap_err();
    assert!(matches!(e, ExportError::OutputNotEmpty { .. }), "{e}");
    assert_eq!(std::fs::read(out.join("keep.txt")).unwrap(), b"mine");
    // An empty folder is fine.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    export_store(&store, &empty, &ExportOptions::default(), |_, _| {}).unwrap();

    let cfg = StoreConfig::default();
    let missing = tmp.path().join("nowhere");
    let e = open_for_export(&missing, &cfg).unwrap_err();
    assert!(matches!(e, ExportError::NoStore { problem: "no such folder", .. }), "{e}");
    assert!(!missing.exists(), "not created");
    let e = open_for_export(&empty, &cfg).unwrap_err();
    assert!(matches!(e, ExportError::NoStore { .. }), "{e}");
}
