use super::check::{inspect, salvage, Inspection};
use super::record::{frame_key, BlobKind};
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
        assert!(!files::scene_dir(dir.path(), b).exists(), "a delete frees the folder at once");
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
    let cause = std::error::Error::source(&err).map(ToString::to_string).unwrap_or_default();
    assert!(cause.contains("exceeds the 16-bit range"), "{err}: {cause}");
    let mut huge = synthetic_scene(0, &small());
    huge.frames[0].color_intrinsics.pinhole.width = MAX_IMAGE_SIDE_PX + 1;
    assert!(matches!(s.commit_scene(huge), Err(StoreError::InvalidScene { frame: 0, .. })));
    assert_eq!(s.stats().unwrap().scenes, 0);
    assert!(files::scene_dirs(dir.path()).unwrap().is_empty());
}

#[test]
fn scene_larger_than_max_bytes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = StoreConfig { max_bytes: Some(100), ..StoreConfig::default() };
    let s = Store::open(dir.path(), &cfg).unwrap();
    let err = s.commit_scene(synthetic_scene(0, &small())).unwrap_err();
    assert!(matches!(err, StoreError::SceneTooLarge { max_bytes: 100, .. }), "{err}");
}

/// Issue #16 item 6: a commit that would eat into the disk reserve is refused before anything
/// is written; deletes and reads keep working.
#[test]
fn the_disk_reserve_refuses_commits_but_not_deletes() {
    let dir = tempfile::tempdir().unwrap();
    let id = {
        let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        s.commit_scene(synthetic_scene(0, &small())).unwrap()
    };
    let cfg = StoreConfig { min_free_bytes: 1 << 30, ..StoreConfig::default() };
    let s = Store::open(dir.path(), &cfg).unwrap();
    s.simulate_available_bytes(Some(1000));
    let err = s.commit_scene(synthetic_scene(1, &small())).unwrap_err();
    match &err {
        StoreError::InsufficientSpace { available: 1000, reserve, .. } => {
            assert_eq!(*reserve, s.disk_space().unwrap().reserve);
        }
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("store.min_free_bytes"), "{err}");
    assert_eq!(s.scene_ids().unwrap(), [id]);
    assert_eq!(files::scene_dirs(dir.path()).unwrap().len(), 1, "nothing written");
    assert!(s.ensure_room(1).is_err());
    s.frame_rgb(id, 0).unwrap();
    s.delete_scene(id).unwrap();
    assert_eq!(s.stats().unwrap().scenes, 0);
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

/// Issue #16 item 9: a second user of a store is told who holds it, once.
#[test]
fn a_held_store_names_its_holder() {
    let dir = tempfile::tempdir().unwrap();
    let _first = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let err = Store::open(dir.path(), &StoreConfig::default()).unwrap_err();
    match &err {
        StoreError::Locked { pid, .. } => {
            if cfg!(target_os = "linux") {
                assert_eq!(*pid, Some(std::process::id()), "{err}");
            }
        }
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("another glint uses this store"), "{err}");
    assert!(!err.to_string().contains("WouldBlock"), "{err}");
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
    // The mirrors hold what the index holds.
    let dir_of = files::scene_dir(dir.path(), id);
    let mirrored = std::fs::read(dir_of.join(files::PICKS_FILE)).unwrap();
    assert_eq!(Some(mirrored.as_slice()), s.picks.get(id.key()).unwrap().as_deref());
    assert!(s.check().unwrap().is_clean());
    s.delete_scene(id).unwrap();
    assert_eq!(s.stats().unwrap().bytes, 0);
    assert!(!dir_of.exists());
    assert!(matches!(s.put_results(id, &results), Err(StoreError::SceneNotFound(_))));
    assert!(matches!(
        s.add_pick(&Pick::feedback(id, 0, true, 6)),
        Err(StoreError::SceneNotFound(_))
    ));
}

/// Issue #16 item 8: a read of a scene deleted under it is "not found", a file missing under
/// a listed scene is damage that names the file.
#[test]
fn missing_files_are_not_found_after_a_delete_and_damage_before() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let id = s.commit_scene(synthetic_scene(0, &small())).unwrap();
    let file = files::frame_file(dir.path(), id, 0, BlobKind::Depth);
    std::fs::remove_file(&file).unwrap();
    match s.frame_depth(id, 0).unwrap_err() {
        StoreError::DamagedScene { scene, file: f, problem } => {
            assert_eq!((scene, f, problem.as_str()), (id, file, "missing"));
        }
        other => panic!("{other}"),
    }
    s.delete_scene(id).unwrap();
    assert!(matches!(s.frame_depth(id, 0), Err(StoreError::SceneNotFound(_))));
}

#[test]
fn check_reports_damage_stale_mirrors_and_orphans_and_salvage_keeps_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let ids: Vec<SceneId> =
        (0..3).map(|k| s.commit_scene(synthetic_scene(k, &small())).unwrap()).collect();
    s.add_pick(&Pick::feedback(ids[2], 0, true, 5)).unwrap();
    let clean = s.check().unwrap();
    assert!(clean.is_clean(), "{clean:?}");
    assert_eq!((clean.scenes, clean.frame_files), (3, 6));
    // Damage: flip a bit of scene 0's depth PNG, drop scene 2's picks mirror, add a folder of
    // a scene that was never committed.
    let depth = files::frame_file(dir.path(), ids[0], 0, BlobKind::Depth);
    let mut bytes = std::fs::read(&depth).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x10;
    std::fs::write(&depth, &bytes).unwrap();
    std::fs::remove_file(files::scene_dir(dir.path(), ids[2]).join(files::PICKS_FILE)).unwrap();
    std::fs::create_dir_all(files::scene_dir(dir.path(), SceneId(77))).unwrap();
    let bad = s.check().unwrap();
    assert_eq!(bad.damaged.len(), 1, "{bad:?}");
    assert_eq!((bad.damaged[0].scene, &bad.damaged[0].file), (ids[0], &depth));
    assert!(bad.damaged[0].problem.contains("checksum"), "{bad:?}");
    assert_eq!(bad.stale_mirrors.len(), 1, "{bad:?}");
    assert_eq!(bad.orphan_folders, [SceneId(77)]);
    // The damaged scene fails alone; the others read.
    assert!(matches!(s.frame_depth(ids[0], 0), Err(StoreError::DamagedScene { .. })));
    s.frame_depth(ids[1], 0).unwrap();
    drop(s);

    let report = salvage(dir.path(), &StoreConfig::default()).unwrap();
    assert!(!report.index_rebuilt);
    assert_eq!((report.kept, report.mirrors_rewritten), (2, 1));
    assert_eq!(report.quarantined.len(), 1, "{report:?}");
    assert!(!files::scene_dir(dir.path(), SceneId(77)).exists(), "an empty leftover goes");
    let q = report.quarantine.unwrap();
    assert!(q.join(format!("scene-{}", ids[0])).join("0.depth.png").exists());
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert!(s.check().unwrap().is_clean());
    assert_eq!(s.scene_ids().unwrap(), ids[1..]);
    assert_eq!(s.picks(ids[2]).unwrap().len(), 1);
}

/// First byte flipped in sled's log (after the segment header).
const INDEX_FLIP_OFFSET: usize = 100;
/// Bytes between two flipped bytes.
const INDEX_FLIP_STRIDE: usize = 97;

/// Issue #16 item 9: one damaged index file stops sled from opening; the error says so and
/// how to recover, and salvage rebuilds the index from the scene folders.
#[test]
fn a_damaged_index_is_named_and_salvage_rebuilds_it_from_the_folders() {
    let dir = tempfile::tempdir().unwrap();
    let ids: Vec<SceneId> = {
        let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        let ids = (0..3).map(|k| s.commit_scene(synthetic_scene(k, &small())).unwrap()).collect();
        let cam_t_obj = nalgebra::Isometry3::translation(0.0, 0.0, 0.5);
        let pose =
            crate::results::ObjectPose::new(1, &cam_t_obj, 0.5, crate::results::PoseSource::Mopr);
        s.put_results(SceneId(2), &crate::results::PoseResults::new(vec![pose])).unwrap();
        ids
    };
    let db = dir.path().join("db");
    let mut bytes = std::fs::read(&db).unwrap();
    // Bits all over the written log (sled pre-allocates the rest of the segment as zeros).
    let used = bytes.iter().rposition(|&b| b != 0).unwrap();
    for at in (INDEX_FLIP_OFFSET..used).step_by(INDEX_FLIP_STRIDE) {
        bytes[at] ^= 0x01;
    }
    std::fs::write(&db, &bytes).unwrap();
    // sled refuses a damaged log, or drops it from the damage on (then the schema key is gone
    // and the folders remain): either way the store does not open as if empty.
    let err = Store::open(dir.path(), &StoreConfig::default()).unwrap_err();
    assert!(
        matches!(err, StoreError::IndexCorrupt { .. } | StoreError::IndexMissing { .. }),
        "{err}"
    );
    assert!(err.is_damage());
    assert!(err.to_string().contains("glint store salvage"), "{err}");
    match inspect(dir.path(), &StoreConfig::default()).unwrap() {
        Inspection::Unreadable { readable, damaged, .. } => {
            assert_eq!((readable, damaged.len()), (ids.clone(), 0));
        }
        other => panic!("{other:?}"),
    }
    let report = salvage(dir.path(), &StoreConfig::default()).unwrap();
    assert!(report.index_rebuilt);
    assert_eq!(report.kept, 3);
    assert!(report.quarantine.unwrap().join("index").join("db").exists());
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert_eq!(s.scene_ids().unwrap(), ids);
    assert!(s.results(SceneId(2)).unwrap().is_some());
    assert!(s.check().unwrap().is_clean());
    // Ids stay monotonic across the rebuild.
    assert!(s.commit_scene(synthetic_scene(9, &small())).unwrap() > ids[2]);
}

#[test]
fn a_lost_index_beside_scene_folders_is_not_a_new_store() {
    let dir = tempfile::tempdir().unwrap();
    {
        let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        s.commit_scene(synthetic_scene(0, &small())).unwrap();
    }
    for entry in std::fs::read_dir(dir.path()).unwrap() {
        let p = entry.unwrap().path();
        if p.file_name().is_some_and(|n| n != files::SCENES_DIR && n != disk::BALLAST_FILE) {
            if p.is_dir() {
                std::fs::remove_dir_all(&p).unwrap();
            } else {
                std::fs::remove_file(&p).unwrap();
            }
        }
    }
    let err = Store::open(dir.path(), &StoreConfig::default()).unwrap_err();
    assert!(matches!(err, StoreError::IndexMissing { scenes: 1, .. }), "{err}");
    assert_eq!(salvage(dir.path(), &StoreConfig::default()).unwrap().kept, 1);
    assert_eq!(
        Store::open(dir.path(), &StoreConfig::default()).unwrap().stats().unwrap().scenes,
        1
    );
}

/// Writes scene `seed` the way layout 1 committed it: record, frames in the `frames` tree,
/// size, counter.
fn commit_as_layout_1(db: &sled::Db, seed: u64) -> SceneId {
    let meta = db.open_tree("meta").unwrap();
    let next = meta.get(NEXT_ID_KEY).unwrap().map_or(1, |v| read_u64(&v).unwrap());
    meta.insert(NEXT_ID_KEY, &(next + 1).to_be_bytes()).unwrap();
    let id = SceneId(next);
    let scene = synthetic_scene(seed, &SyntheticSceneParams::default());
    let frames = db.open_tree("frames").unwrap();
    let encoded =
        write::encode_frames(&scene, DEFAULT_DEPTH_SCALE_MM, FrameCompression::Fast).unwrap();
    for (i, e) in encoded.iter().enumerate() {
        for (kind, png) in e.files() {
            frames.insert(frame_key(id, i as u32, kind), png).unwrap();
        }
    }
    let refs = encoded.into_iter().map(|e| e.reference).collect();
    let rec = SceneRecord {
        id,
        created_unix_ms: scene.created_unix_ms.unwrap(),
        camera_name: scene.camera_name,
        camera_serial: scene.camera_serial,
        tags: scene.tags,
        frames: refs,
    };
    db.open_tree("scenes").unwrap().insert(id.key(), serde_json::to_vec(&rec).unwrap()).unwrap();
    db.open_tree("sizes").unwrap().insert(id.key(), &1u64.to_be_bytes()).unwrap();
    id
}

#[test]
fn a_layout_1_store_is_migrated_to_scene_folders() {
    let dir = tempfile::tempdir().unwrap();
    let ids = {
        let db = sled::open(dir.path()).unwrap();
        db.insert(SCHEMA_KEY, &MIGRATED_SCHEMA_VERSION.to_be_bytes()).unwrap();
        let ids: Vec<SceneId> = (0..2).map(|k| commit_as_layout_1(&db, k)).collect();
        let picks = serde_json::to_vec(&[Pick::feedback(ids[1], 0, true, 7)]).unwrap();
        db.open_tree("picks").unwrap().insert(ids[1].key(), picks).unwrap();
        db.flush().unwrap();
        ids
    };
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert!(!s.db.tree_names().iter().any(|n| n.as_ref() == b"frames"));
    assert_eq!(s.db.get(SCHEMA_KEY).unwrap().unwrap().as_ref(), STORE_SCHEMA_VERSION.to_be_bytes());
    let want = synthetic_scene(1, &SyntheticSceneParams::default());
    assert_eq!(s.frame_rgb(ids[1], 1).unwrap().into_raw(), want.frames[1].rgb);
    assert!(s.frame_depth_aligned(ids[0], 0).unwrap().is_some());
    assert_eq!(s.picks(ids[1]).unwrap().len(), 1);
    let check = s.check().unwrap();
    assert!(check.is_clean(), "{check:?}");
    assert_eq!(check.frame_files, 2 * 2 * 3);
    // Sizes were recomputed for the new layout (the old entries said 1 byte).
    assert!(s.stats().unwrap().bytes > 1000);
}

/// Folders the index does not list: a finished delete's leftover and an interrupted commit
/// go; a complete scene (an index that lost it) is verified and taken back; one whose files
/// do not verify goes to quarantine.
#[test]
fn open_reconciles_folders_with_the_index() {
    let dir = tempfile::tempdir().unwrap();
    let (kept, deleted) = {
        let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        let a = s.commit_scene(synthetic_scene(0, &small())).unwrap();
        let b = s.commit_scene(synthetic_scene(1, &small())).unwrap();
        let c = s.commit_scene(synthetic_scene(2, &small())).unwrap();
        // Scene b: as if its delete had stopped after the index transaction.
        let b_dir = files::scene_dir(dir.path(), b);
        let saved = dir.path().join("saved-b");
        std::fs::rename(&b_dir, &saved).unwrap();
        s.delete_scene(b).unwrap();
        std::fs::rename(&saved, &b_dir).unwrap();
        files::write_synced(&b_dir.join(files::DELETED_MARKER), b"").unwrap();
        // Scene c: the index loses it (its folder stays complete).
        for tree in [&s.scenes, &s.sizes] {
            tree.remove(c.key()).unwrap();
        }
        s.db.flush().unwrap();
        // An interrupted commit: a folder without its record.
        std::fs::create_dir_all(files::scene_dir(dir.path(), SceneId(40))).unwrap();
        (vec![a, c], b)
    };
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert_eq!(s.scene_ids().unwrap(), kept);
    assert!(!files::scene_dir(dir.path(), deleted).exists());
    assert!(!files::scene_dir(dir.path(), SceneId(40)).exists());
    s.frame_rgb(kept[1], 0).unwrap();
    assert!(s.check().unwrap().is_clean());
    assert!(s.commit_scene(synthetic_scene(3, &small())).unwrap() > kept[1]);
}

#[test]
fn close_flushes_within_its_bound_and_frees_the_lock() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let id = s.commit_scene(synthetic_scene(0, &small())).unwrap();
    s.close(Duration::from_secs(30)).unwrap();
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert_eq!(s.scene_ids().unwrap(), [id]);
}
