//! `glint export` through the binary (issue 15 item 5): a store with a scene, its results and
//! a pick with the robot's feedback becomes a BOP folder whose `scene_gt.json` reads back with
//! glint's BOP reader and whose sidecar carries the pick outcome; a non-empty output folder
//! and a missing store are refused with a clear message.

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

use glint::bop::BopDataset;
use glint::results::{ObjectPose, PoseResults, PoseSource};
use glint::store::export::{DEFAULT_SPLIT, PSEUDO_LABELS_FILE, PSEUDO_LABEL_FORMAT};
use glint::store::synthetic::{synthetic_scene, SyntheticSceneParams};
use glint::store::{GraspResult, Pick, PickFeedback, SceneId, Store, StoreConfig};
use nalgebra::{Isometry3, Vector3};

/// Runs `glint export ARGS`; (exit status, stdout + stderr).
fn glint_export(args: &[&OsStr]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_glint")).arg("export").args(args).output().unwrap();
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code(), text)
}

fn export_args<'a>(store: &'a Path, out: &'a Path) -> Vec<&'a OsStr> {
    vec![OsStr::new("--store"), store.as_os_str(), OsStr::new("--out"), out.as_os_str()]
}

/// A store with one scene, two poses and a failed pick on the second (robot feedback).
fn store_with_feedback(dir: &Path) -> (SceneId, PoseResults) {
    let store = Store::open(dir, &StoreConfig::default()).unwrap();
    let params = SyntheticSceneParams { width: 16, height: 12, frames: 1, aligned_depth: true };
    let id = store.commit_scene(synthetic_scene(4, &params)).unwrap();
    let at = |x: f64| Isometry3::new(Vector3::new(x, 0.01, 0.55), Vector3::new(0.2, 0.4, -1.3));
    let results = PoseResults::new(vec![
        ObjectPose::new(3, &at(0.0), 0.9, PoseSource::Mopr),
        ObjectPose::new(5, &at(0.1), 0.6, PoseSource::MoprMetric),
    ]);
    store.put_results(id, &results).unwrap();
    store.add_pick(&Pick::feedback(id, 1, true, 1_000)).unwrap();
    let failure = PickFeedback { result: GraspResult::Failure, time_unix_ms: 2_000 };
    assert!(store.set_pick_feedback(id, 0, &failure).unwrap().is_some());
    store.close(std::time::Duration::from_secs(10)).unwrap();
    (id, results)
}

#[test]
fn glint_export_writes_pseudo_labels_with_the_pick_outcome() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let out = tmp.path().join("bop");
    let (id, results) = store_with_feedback(&store);
    let (code, text) = glint_export(&export_args(&store, &out));
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("1 scenes, 1 images, 1 labels (1 withheld"), "{text}");
    assert!(text.contains("0 skipped"), "{text}");

    let ds = BopDataset::open(&out).unwrap();
    let scene = ds.load_scene(DEFAULT_SPLIT, u32::try_from(id.0).unwrap()).unwrap();
    let gt = &scene.gt[&0];
    assert_eq!(gt.len(), 1, "the pose whose grasp failed is withheld");
    let want = results.objects[0].cam_t_obj();
    let got = gt[0].pose().unwrap();
    assert_eq!(gt[0].obj_id, 3);
    assert!((got.translation.vector - want.translation.vector).norm() < 1e-6);
    assert!(got.rotation.angle_to(&want.rotation) < 1e-6);
    for f in ["rgb/000000.png", "depth/000000.png", "scene_pose_est.json"] {
        assert!(scene.dir.join(f).is_file(), "{f}");
    }
    let side: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene.dir.join(PSEUDO_LABELS_FILE)).unwrap())
            .unwrap();
    assert_eq!(side["format"], PSEUDO_LABEL_FORMAT);
    let im = &side["images"]["0"];
    assert_eq!(im["labels"][0]["gt_index"], 0);
    assert_eq!(im["labels"][0]["source"], "mopr");
    let w = &im["withheld"][0];
    assert_eq!((w["instance"].as_u64(), w["withheld"].as_str()), (Some(1), Some("failed_grasp")));
    assert_eq!(w["source"], "mopr_metric");
    assert_eq!(w["picks"][0]["feedback"]["result"], "failure");
    assert_eq!(w["picks"][0]["feedback"]["time_unix_ms"], 2_000);

    // Again into the same folder: refused, nothing touched.
    let (code, text) = glint_export(&export_args(&store, &out));
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("not empty"), "{text}");
    assert!(scene.dir.join(PSEUDO_LABELS_FILE).is_file());
    // --include-doubtful labels it too; --json prints the summary.
    let all = tmp.path().join("all");
    let mut args = export_args(&store, &all);
    args.extend([OsStr::new("--include-doubtful"), OsStr::new("--json")]);
    let (code, text) = glint_export(&args);
    assert_eq!(code, Some(0), "{text}");
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!((summary["labels"].as_u64(), summary["withheld"].as_u64()), (Some(2), Some(0)));
}

#[test]
fn glint_export_refuses_a_missing_store() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("no-store");
    let (code, text) = glint_export(&export_args(&missing, &tmp.path().join("out")));
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("no scene store here (no such folder)"), "{text}");
    assert!(!missing.exists(), "the store folder is not created");
}
