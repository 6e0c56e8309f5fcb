use super::synthetic::{synthetic_scene, SyntheticSceneParams};
use super::*;

fn small() -> SyntheticSceneParams {
    SyntheticSceneParams { width: 8, height: 6, frames: 1, aligned_depth: false }
}

#[test]
fn ids_are_monotonic_and_never_reused_after_delete_and_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = StoreConfig::default();
    let a;
    let b;
    {
        let s = Store::open(dir.path(), &cfg).unwrap();
        a = s.commit_scene(synthetic_scene(0, &small())).unwrap();
        b = s.commit_scene(synthetic_scene(1, &small())).unwrap();
        assert!(b > a);
        s.delete_scene(b).unwrap();
    }
    let s = Store::open(dir.path(), &cfg).unwrap();
    let c = s.commit_scene(synthetic_scene(2, &small())).unwrap();
    assert!(c > b, "{c} after deleted {b}");
    assert_eq!(s.scene_ids().unwrap(), vec![a, c]);
}

#[test]
fn invalid_scenes_are_refused_and_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let mut empty = synthetic_scene(0, &small());
    empty.frames.clear();
    assert!(matches!(s.commit_scene(empty), Err(StoreError::InvalidScene { .. })));
    let mut short = synthetic_scene(0, &small());
    short.frames[0].rgb.pop();
    let err = s.commit_scene(short).unwrap_err();
    assert!(matches!(err, StoreError::Codec { what: "rgb", .. }), "{err}");
    let mut far = synthetic_scene(0, &small());
    far.frames[0].depth_m[3] = 100.0;
    let err = s.commit_scene(far).unwrap_err();
    assert!(err.to_string().contains("exceeds the 16-bit range"), "{err}");
    let mut huge = synthetic_scene(0, &small());
    huge.frames[0].color_intrinsics.pinhole.width = MAX_IMAGE_SIDE_PX + 1;
    assert!(matches!(s.commit_scene(huge), Err(StoreError::InvalidScene { frame: 0, .. })));
    assert_eq!(s.stats().unwrap().scenes, 0);
}

#[test]
fn scene_larger_than_max_bytes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = StoreConfig { max_bytes: Some(100), ..StoreConfig::default() };
    let s = Store::open(dir.path(), &cfg).unwrap();
    let err = s.commit_scene(synthetic_scene(0, &small())).unwrap_err();
    assert!(matches!(err, StoreError::SceneTooLarge { max_bytes: 100, .. }), "{err}");
}

#[test]
fn foreign_sled_data_is_refused_as_unversioned() {
    let dir = tempfile::tempdir().unwrap();
    {
        let db = sled::open(dir.path()).unwrap();
        db.insert(b"something", b"else").unwrap();
        db.flush().unwrap();
    }
    let err = Store::open(dir.path(), &StoreConfig::default()).unwrap_err();
    assert!(matches!(err, StoreError::Unversioned { .. }), "{err}");
}

#[test]
fn bad_config_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    for cfg in [
        StoreConfig { depth_scale_mm: 0.0, ..StoreConfig::default() },
        StoreConfig { max_scenes: Some(0), ..StoreConfig::default() },
        StoreConfig { flush: FlushPolicy::Periodic(0), ..StoreConfig::default() },
    ] {
        assert!(matches!(Store::open(dir.path(), &cfg), Err(StoreError::Config(_))), "{cfg:?}");
    }
}

#[test]
fn stats_bytes_track_results_and_picks() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let id = s.commit_scene(synthetic_scene(0, &small())).unwrap();
    let b0 = s.stats().unwrap().bytes;
    let cam_t_obj = nalgebra::Isometry3::translation(0.0, 0.0, 0.5);
    let pose =
        crate::results::ObjectPose::new(1, &cam_t_obj, 0.5, crate::results::PoseSource::Mopr);
    let results = crate::results::PoseResults::new(vec![pose]);
    s.put_results(id, &results).unwrap();
    let b1 = s.stats().unwrap().bytes;
    let json_len = serde_json::to_vec(&results.to_json().unwrap()).unwrap().len() as u64;
    assert_eq!(b1, b0 + 8 + json_len);
    // Replacing results adjusts, not accumulates.
    s.put_results(id, &results).unwrap();
    assert_eq!(s.stats().unwrap().bytes, b1);
    s.add_pick(&Pick::feedback(id, 0, true, 5)).unwrap();
    assert!(s.stats().unwrap().bytes > b1);
    s.delete_scene(id).unwrap();
    assert_eq!(s.stats().unwrap().bytes, 0);
    assert_eq!(s.frames.len(), 0);
    assert!(matches!(s.put_results(id, &results), Err(StoreError::SceneNotFound(_))));
}

#[test]
fn check_reports_orphans_and_damaged_blobs() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let id = s.commit_scene(synthetic_scene(0, &small())).unwrap();
    let clean = s.check().unwrap();
    assert_eq!((clean.scenes, clean.blobs, clean.orphan_blobs, clean.bad_blobs), (1, 2, 0, 0));
    // Damage: overwrite the depth PNG, add a blob of a scene that does not exist.
    s.frames.insert(frame_key(id, 0, BlobKind::Depth), b"junk".as_slice()).unwrap();
    s.frames.insert(frame_key(SceneId(77), 0, BlobKind::Rgb), b"x".as_slice()).unwrap();
    let bad = s.check().unwrap();
    assert_eq!((bad.orphan_blobs, bad.bad_blobs, bad.blobs), (1, 1, 3));
    let err = s.frame_depth(id, 0).unwrap_err();
    assert!(matches!(err, StoreError::Corrupt { .. }), "{err}");
}
