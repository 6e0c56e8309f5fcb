//! Scene store: round trips, retention (count and bytes, oldest first), schema-version
//! refusal, records written by the previous glint (untyped schema-1 results, picks without a
//! scene id), concurrent commits, and crash safety against a SIGKILLed writer process
//! (`src/bin/glint-store-writer.rs`, feature `test-support`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use glint::results::{ObjectPose, PoseResults, PoseSource, POSE_RESULTS_SCHEMA};
use glint::server::sled_repo::SledRepository;
use glint::server::SceneRepository;
use glint::store::synthetic::{seed_of, synthetic_scene, SyntheticSceneParams};
use glint::store::{
    FlushPolicy, Pick, SceneId, SceneRecord, Store, StoreConfig, StoreError, SCHEMA_KEY,
    STORE_SCHEMA_VERSION,
};
use nalgebra::Isometry3;

/// Half a depth quantum at the default 0.1 mm scale, plus f32 rounding, m.
const DEPTH_TOL_M: f32 = 0.5e-4 + 2e-6;

/// Checks that `rec` holds exactly the synthetic scene of its seed tag: every frame present,
/// decodable, checksums verified (by the store) and content equal to the recomputed scene.
fn verify_scene(store: &Store, rec: &SceneRecord, params: &SyntheticSceneParams) {
    let seed = seed_of(&rec.tags).unwrap_or_else(|| panic!("scene {} has no seed tag", rec.id));
    let want = synthetic_scene(seed, params);
    assert_eq!(rec.camera_serial, want.camera_serial);
    assert_eq!(rec.created_unix_ms, want.created_unix_ms.unwrap());
    assert_eq!(rec.frames.len(), want.frames.len(), "scene {}", rec.id);
    for (i, (fr, wf)) in rec.frames.iter().zip(&want.frames).enumerate() {
        assert_eq!(fr.color_intrinsics, wf.color_intrinsics);
        assert_eq!(fr.depth_intrinsics, wf.depth_intrinsics);
        assert_eq!(fr.device_timestamp_us, wf.device_timestamp_us);
        assert_eq!(fr.frame_counter, wf.frame_counter);
        let rgb = store.frame_rgb(rec.id, i).unwrap();
        assert_eq!((rgb.width(), rgb.height()), (params.width, params.height));
        assert!(rgb.as_raw() == &wf.rgb, "scene {} frame {i}: RGB differs", rec.id);
        let depth = store.frame_depth(rec.id, i).unwrap();
        assert_depth_eq(&depth.depth_m, &wf.depth_m, rec.id, i);
        let aligned = store.frame_depth_aligned(rec.id, i).unwrap();
        match (&aligned, &wf.depth_aligned_to_color) {
            (Some(a), Some(w)) => assert_depth_eq(&a.depth_m, w, rec.id, i),
            (None, None) => {}
            _ => panic!("scene {} frame {i}: aligned depth presence differs", rec.id),
        }
    }
}

fn assert_depth_eq(got: &[f32], want: &[f32], id: SceneId, frame: usize) {
    assert_eq!(got.len(), want.len());
    for (p, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= DEPTH_TOL_M, "scene {id} frame {frame} px {p}: {g} vs {w}");
    }
}

fn small() -> SyntheticSceneParams {
    SyntheticSceneParams { width: 16, height: 12, frames: 2, aligned_depth: true }
}

#[test]
fn roundtrip_scene_frames_results_picks() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let params = SyntheticSceneParams::default();
    let ids: Vec<SceneId> =
        (0..3).map(|s| store.commit_scene(synthetic_scene(s, &params)).unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:?}");
    for &id in &ids {
        verify_scene(&store, &store.scene(id).unwrap(), &params);
    }
    let png = store.frame_rgb_png(ids[1], 1).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // list_scenes pages oldest first.
    let page: Vec<SceneId> = store.list_scenes(1, 5).unwrap().iter().map(|r| r.id).collect();
    assert_eq!(page, ids[1..]);
    assert!(store.list_scenes(3, 5).unwrap().is_empty());
    // Results and picks.
    assert_eq!(store.results(ids[0]).unwrap(), None);
    let cam_t_obj = Isometry3::translation(0.1, 0.2, 0.3);
    let results = PoseResults::new(vec![ObjectPose::new(1, &cam_t_obj, 0.7, PoseSource::Mopr)]);
    store.put_results(ids[0], &results).unwrap();
    assert_eq!(store.results(ids[0]).unwrap(), Some(results));
    let picks = [Pick::feedback(ids[0], 2, false, 10), Pick::feedback(ids[0], 2, true, 20)];
    for p in &picks {
        store.add_pick(p).unwrap();
    }
    assert_eq!(store.picks(ids[0]).unwrap(), picks);
    assert!(store.picks(ids[1]).unwrap().is_empty());
    // All picks, newest first, paged.
    store.add_pick(&Pick::feedback(ids[1], 0, true, 30)).unwrap();
    let (page, total) = store.all_picks(0, 10).unwrap();
    assert_eq!(total, 3);
    let times: Vec<u64> = page.iter().map(|p| p.time_unix_ms).collect();
    assert_eq!(times, [30, 20, 10]);
    assert_eq!(page[0].scene_id, ids[1]);
    let (page, _) = store.all_picks(1, 1).unwrap();
    assert_eq!(page, [picks[1].clone()]);
    // Errors name what is missing.
    let missing = SceneId(999);
    assert!(matches!(store.scene(missing), Err(StoreError::SceneNotFound(SceneId(999)))));
    assert!(matches!(store.picks(missing), Err(StoreError::SceneNotFound(_))));
    let err = store.frame_depth(ids[0], 2).unwrap_err();
    assert!(matches!(err, StoreError::FrameNotFound { index: 2, frames: 2, .. }), "{err}");
    // Everything survives a reopen, also with the periodic policy.
    drop(store);
    let cfg = StoreConfig { flush: FlushPolicy::Periodic(50), ..StoreConfig::default() };
    let store = Store::open(dir.path(), &cfg).unwrap();
    assert_eq!(store.stats().unwrap().scenes, 3);
    assert_eq!(store.picks(ids[0]).unwrap().len(), 2);
    verify_scene(&store, &store.scene(ids[2]).unwrap(), &params);
}

#[test]
fn retention_by_count_removes_oldest_with_results_and_picks() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = StoreConfig { max_scenes: Some(3), ..StoreConfig::default() };
    let store = Store::open(dir.path(), &cfg).unwrap();
    let first = store.commit_scene(synthetic_scene(0, &small())).unwrap();
    store.put_results(first, &PoseResults::new(Vec::new())).unwrap();
    store.add_pick(&Pick::feedback(first, 0, true, 1)).unwrap();
    let mut ids = vec![first];
    for s in 1..5 {
        ids.push(store.commit_scene(synthetic_scene(s, &small())).unwrap());
    }
    assert_eq!(store.scene_ids().unwrap(), ids[2..]);
    assert!(matches!(store.results(first), Err(StoreError::SceneNotFound(_))));
    assert!(matches!(store.picks(first), Err(StoreError::SceneNotFound(_))));
    assert!(matches!(store.frame_rgb_png(first, 0), Err(StoreError::SceneNotFound(_))));
    for rec in store.list_scenes(0, 10).unwrap() {
        verify_scene(&store, &rec, &small());
    }
    // Retention also applies on open with a tighter limit.
    drop(store);
    let cfg = StoreConfig { max_scenes: Some(1), ..StoreConfig::default() };
    let store = Store::open(dir.path(), &cfg).unwrap();
    assert_eq!(store.scene_ids().unwrap(), [ids[4]]);
}

#[test]
fn retention_by_bytes_removes_oldest_first() {
    let dir = tempfile::tempdir().unwrap();
    let one_scene_bytes = {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path(), &StoreConfig::default()).unwrap();
        s.commit_scene(synthetic_scene(0, &small())).unwrap();
        s.stats().unwrap().bytes
    };
    // Room for two and a half scenes (all seeds < 10 encode to records of the same length;
    // the random content makes PNG sizes differ by a few bytes at most).
    let max_bytes = one_scene_bytes * 5 / 2;
    let cfg = StoreConfig { max_bytes: Some(max_bytes), ..StoreConfig::default() };
    let store = Store::open(dir.path(), &cfg).unwrap();
    let ids: Vec<SceneId> =
        (0..6).map(|s| store.commit_scene(synthetic_scene(s, &small())).unwrap()).collect();
    let stats = store.stats().unwrap();
    assert!(stats.bytes <= max_bytes, "{stats:?} > {max_bytes}");
    assert_eq!(store.scene_ids().unwrap(), ids[4..], "one scene is {one_scene_bytes} B");
    assert!(stats.disk_bytes > 0);
}

/// Rewrites the schema key of a closed store (simulating a store of another glint version).
fn set_schema_version(path: &Path, version: u32) {
    let db = reopen_after_drop(path);
    db.insert(SCHEMA_KEY, &version.to_be_bytes()).unwrap();
    db.flush().unwrap();
}

#[test]
fn other_schema_versions_are_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let id = {
        let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        store.commit_scene(synthetic_scene(7, &small())).unwrap()
    };
    // Layout 1 is migrated (tests in the store module); 0 and newer ones are refused.
    for (found, word) in [(0, "older"), (STORE_SCHEMA_VERSION + 1, "newer")] {
        set_schema_version(dir.path(), found);
        let err = Store::open(dir.path(), &StoreConfig::default()).unwrap_err();
        match &err {
            StoreError::SchemaMismatch { found: f, expected, .. } => {
                assert_eq!((*f, *expected), (found, STORE_SCHEMA_VERSION));
            }
            other => panic!("expected SchemaMismatch, got {other}"),
        }
        let msg = err.to_string();
        assert!(msg.contains(&format!("version {found}")), "{msg}");
        assert!(msg.contains(&format!("version {STORE_SCHEMA_VERSION}")), "{msg}");
        assert!(msg.contains(word), "{msg}");
    }
    // Refusing did not touch the data.
    set_schema_version(dir.path(), STORE_SCHEMA_VERSION);
    let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    verify_scene(&store, &store.scene(id).unwrap(), &small());
}

/// The results slot exactly as the previous glint wrote it: `server::repo::PoseResults`
/// (schema 1) through `serde_json::to_value` (keys sorted) and `Store::put_results`.
const PREVIOUS_RESULTS: &str = concat!(
    r#"{"objects":[{"cam_r_obj":[0.0,-1.0,0.0,1.0,0.0,0.0,0.0,0.0,1.0],"#,
    r#""cam_t_obj_m":[0.01,-0.02,0.6],"obj_id":3,"score":0.8,"source":"mopr","#,
    r#""symmetric":true,"visib_fract":0.9},{"cam_r_obj":[1.0,0.0,0.0,0.0,1.0,0.0,0.0,0.0,1.0],"#,
    r#""cam_t_obj_m":[0.1,0.0,0.7],"obj_id":3,"score":0.5,"source":"external","#,
    r#""symmetric":false,"visib_fract":null}],"schema_version":1}"#
);
/// A pick list as the previous glint stored it: no `scene_id`, `next_scene` for the next id.
const PREVIOUS_PICKS: &str = concat!(
    r#"[{"instance":1,"cam_t_obj_m":[0.1,0.0,0.7],"success":true,"time_unix_ms":42,"#,
    r#""next_scene":8,"outcome":null}]"#
);

/// Writes `value` into `tree[id]` of a closed store the way the previous glint's
/// `Store::update_scene_blob` did (value and the scene's logical size together).
fn write_as_previous_version(path: &Path, tree: &str, id: SceneId, value: &str) {
    let db = reopen_after_drop(path);
    let key = id.0.to_be_bytes();
    db.open_tree(tree).unwrap().insert(key, value.as_bytes()).unwrap();
    let sizes = db.open_tree("sizes").unwrap();
    let size = u64::from_be_bytes(sizes.get(key).unwrap().unwrap().as_ref().try_into().unwrap());
    let size = size + (key.len() + value.len()) as u64;
    sizes.insert(key, &size.to_be_bytes()).unwrap();
    db.flush().unwrap();
}

#[test]
fn a_store_written_by_the_previous_version_reads_typed() {
    let dir = tempfile::tempdir().unwrap();
    let id = {
        let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        store.commit_scene(synthetic_scene(3, &small())).unwrap()
    };
    write_as_previous_version(dir.path(), "results", id, PREVIOUS_RESULTS);
    write_as_previous_version(dir.path(), "picks", id, PREVIOUS_PICKS);

    let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let r = store.results(id).unwrap().unwrap();
    assert_eq!(r.schema_version, POSE_RESULTS_SCHEMA);
    assert_eq!(r.objects.len(), 2);
    let (a, b) = (&r.objects[0], &r.objects[1]);
    assert_eq!((a.obj_id, a.score, a.symmetric, a.visib_fract), (3, 0.8, true, Some(0.9)));
    assert_eq!((a.source, b.source, b.visib_fract), (PoseSource::Mopr, PoseSource::External, None));
    assert!(a.uncertainty.is_none() && a.candidates.is_empty() && r.unposed.is_empty());
    let x = a.cam_t_obj() * nalgebra::Point3::new(1.0, 0.0, 0.0);
    assert!((x - nalgebra::Point3::new(0.01, 0.98, 0.6)).norm() < 1e-12, "{x}");
    let picks = store.picks(id).unwrap();
    assert_eq!(picks.len(), 1);
    let p = &picks[0];
    assert_eq!((p.scene_id, p.next_scene_id, p.instance), (id, Some(SceneId(8)), Some(1)));
    assert!(p.success && p.outcome.is_none() && p.time_unix_ms == 42);
    assert_eq!(store.check().unwrap().bad_size_entries, 0);

    // The server reads the same records typed, and new ones are written in schema 2.
    let repo = SledRepository::new(store.clone());
    assert_eq!(repo.pose_results(id).unwrap(), Some(r.clone()));
    assert!(repo.get(id).unwrap().unwrap().has_poses);
    assert_eq!(repo.picks(0, 10).unwrap().picks, picks);
    let more = PoseResults::new(vec![ObjectPose::new(
        5,
        &Isometry3::translation(0.0, 0.0, 0.5),
        0.9,
        PoseSource::Line2dIcp,
    )]);
    store.put_results(id, &more).unwrap();
    assert_eq!(store.results(id).unwrap(), Some(more));
    store.add_pick(&Pick::feedback(id, 0, false, 43)).unwrap();
    assert_eq!(store.picks(id).unwrap()[0], picks[0]);
    let stats = store.stats().unwrap();
    drop((repo, store));
    let db = reopen_after_drop(dir.path());
    let raw = db.open_tree("results").unwrap().get(id.0.to_be_bytes()).unwrap().unwrap();
    let raw: serde_json::Value = serde_json::from_slice(&raw).unwrap();
    assert_eq!(raw["schema_version"], POSE_RESULTS_SCHEMA);
    assert!(stats.bytes > 0);
}

/// Tries to open a sled database whose last handle was just dropped: sled's background
/// flusher holds the file lock a moment longer (CI once saw `could not acquire lock … would
/// block` right after the drop).
fn reopen_after_drop(path: &Path) -> sled::Db {
    for _ in 0..REOPEN_TRIES {
        match sled::open(path) {
            Ok(db) => return db,
            Err(_) => std::thread::sleep(std::time::Duration::from_millis(REOPEN_WAIT_MS)),
        }
    }
    sled::open(path).unwrap()
}

/// Attempts of [`reopen_after_drop`] before the last one, which reports the error.
const REOPEN_TRIES: usize = 100;
/// Wait between attempts, ms (so at most 5 s in all).
const REOPEN_WAIT_MS: u64 = 50;

#[test]
fn concurrent_commits_get_distinct_ids() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    let ids: Vec<SceneId> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4u64)
            .map(|t| {
                let store = store.clone();
                s.spawn(move || {
                    (0..3u64)
                        .map(|k| store.commit_scene(synthetic_scene(t * 10 + k, &small())).unwrap())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let distinct: BTreeSet<SceneId> = ids.iter().copied().collect();
    assert_eq!(distinct.len(), 12);
    assert_eq!(store.scene_ids().unwrap(), distinct.into_iter().collect::<Vec<_>>());
    for rec in store.list_scenes(0, 100).unwrap() {
        verify_scene(&store, &rec, &small());
    }
}

/// Acknowledgements read from each writer before it is killed.
const ACKS_PER_ROUND: usize = 6;
/// Writer processes started (and killed) one after another on the same store.
const CRASH_ROUNDS: usize = 5;

#[test]
fn sigkilled_writer_loses_no_acknowledged_scene_and_leaves_no_half_scene() {
    let dir = tempfile::tempdir().unwrap();
    let params = SyntheticSceneParams::default();
    let mut acked: Vec<(SceneId, u64)> = Vec::new();
    for round in 0..CRASH_ROUNDS {
        let mut child = Command::new(env!("CARGO_BIN_EXE_glint-store-writer"))
            .arg(dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        for _ in 0..ACKS_PER_ROUND {
            let line =
                lines.next().unwrap_or_else(|| panic!("round {round}: writer died")).unwrap();
            let mut f = line.split_whitespace();
            assert_eq!(f.next(), Some("ack"), "{line}");
            let id = SceneId(f.next().unwrap().parse().unwrap());
            let seed: u64 = f.next().unwrap().parse().unwrap();
            acked.push((id, seed));
        }
        // SIGKILL while the writer is inside its next commit.
        child.kill().unwrap();
        child.wait().unwrap();
        // Acks the writer printed before the kill but not read yet are acknowledged too (a
        // loaded machine lets the writer run ahead of this reader).
        for line in lines.map_while(Result::ok) {
            let mut f = line.split_whitespace();
            let (Some("ack"), Some(id), Some(seed)) = (f.next(), f.next(), f.next()) else {
                continue;
            };
            if let (Ok(id), Ok(seed)) = (id.parse(), seed.parse()) {
                acked.push((SceneId(id), seed));
            }
        }

        let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        for &(id, seed) in &acked {
            let rec = store.scene(id).unwrap_or_else(|e| panic!("acked scene {id}: {e}"));
            assert_eq!(seed_of(&rec.tags), Some(seed));
        }
        let listed = store.list_scenes(0, usize::MAX).unwrap();
        let acked_ids: BTreeSet<SceneId> = acked.iter().map(|a| a.0).collect();
        let listed_ids: BTreeSet<SceneId> = listed.iter().map(|r| r.id).collect();
        assert!(listed_ids.is_superset(&acked_ids));
        // At most the one in-flight commit per round may have landed unacknowledged.
        assert!(listed_ids.len() <= acked_ids.len() + round + 1, "{listed_ids:?}");
        assert_eq!(store.stats().unwrap().scenes, listed.len() as u64);
        for rec in &listed {
            verify_scene(&store, rec, &params);
        }
        let check = store.check().unwrap();
        assert_eq!(check.scenes, listed.len() as u64);
        assert!(check.is_clean(), "{check:?}");
        assert_eq!(check.frame_files, 3 * params.frames as u64 * check.scenes, "{check:?}");
    }
}

/// Runs `glint store <sub> --store DIR`; (exit status, stdout + stderr).
fn glint_store(sub: &str, dir: &Path) -> (Option<i32>, String) {
    let out =
        Command::new(env!("CARGO_BIN_EXE_glint")).args(["store", sub, "--store"]).arg(dir).output();
    let out = out.unwrap();
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code(), text)
}

/// Issue #16 item 9 through the binary: one bit-flipped frame file is named by
/// `glint store check` (exit 1, with the way forward), `glint store salvage` keeps every other
/// scene, and the daemon's store opens and reads them afterwards.
#[test]
fn store_check_names_a_flipped_blob_and_salvage_keeps_the_readable_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let ids: Vec<SceneId> = {
        let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        (0..3).map(|k| s.commit_scene(synthetic_scene(k, &small())).unwrap()).collect()
    };
    assert_eq!(glint_store("check", dir.path()).0, Some(0));
    let depth = dir
        .path()
        .join(glint::store::files::SCENES_DIR)
        .join(ids[1].0.to_string())
        .join("0.depth.png");
    let mut bytes = std::fs::read(&depth).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x01;
    std::fs::write(&depth, &bytes).unwrap();

    let (code, text) = glint_store("check", dir.path());
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains(&depth.display().to_string()), "names the file: {text}");
    assert!(text.contains("glint store salvage"), "says what to do: {text}");
    let (code, text) = glint_store("salvage", dir.path());
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("2 scenes kept"), "{text}");
    assert_eq!(glint_store("check", dir.path()).0, Some(0));
    let s = Store::open(dir.path(), &StoreConfig::default()).unwrap();
    assert_eq!(s.scene_ids().unwrap(), [ids[0], ids[2]]);
    for rec in s.list_scenes(0, 10).unwrap() {
        verify_scene(&s, &rec, &small());
    }
}
