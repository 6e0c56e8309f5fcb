//! Scene store: round trips, retention (count and bytes, oldest first), schema-version
//! refusal, concurrent commits, and crash safety against a SIGKILLed writer process
//! (`src/bin/glint-store-writer.rs`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use glint::store::synthetic::{seed_of, synthetic_scene, SyntheticSceneParams};
use glint::store::{
    FlushPolicy, Pick, SceneId, SceneRecord, Store, StoreConfig, StoreError, SCHEMA_KEY,
    STORE_SCHEMA_VERSION,
};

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
    let results = serde_json::json!({"poses": [{"obj": 1, "t": [0.1, 0.2, 0.3]}]});
    store.put_results(ids[0], &results).unwrap();
    assert_eq!(store.results(ids[0]).unwrap(), Some(results));
    let picks = [Pick::feedback(2, false, 10), Pick::feedback(2, true, 20)];
    for p in &picks {
        store.add_pick(ids[0], p.clone()).unwrap();
    }
    assert_eq!(store.picks(ids[0]).unwrap(), picks);
    assert!(store.picks(ids[1]).unwrap().is_empty());
    // All picks, newest first, paged.
    store.add_pick(ids[1], Pick::feedback(0, true, 30)).unwrap();
    let (page, total) = store.all_picks(0, 10).unwrap();
    assert_eq!(total, 3);
    let times: Vec<u64> = page.iter().map(|(_, p)| p.time_unix_ms).collect();
    assert_eq!(times, [30, 20, 10]);
    assert_eq!(page[0].0, ids[1]);
    let (page, _) = store.all_picks(1, 1).unwrap();
    assert_eq!(page, [(ids[0], picks[1].clone())]);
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
    store.put_results(first, &serde_json::json!([1])).unwrap();
    store.add_pick(first, Pick::feedback(0, true, 1)).unwrap();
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
    let db = sled::open(path).unwrap();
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
    for (found, word) in [(STORE_SCHEMA_VERSION - 1, "older"), (STORE_SCHEMA_VERSION + 1, "newer")]
    {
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
        assert_eq!((check.orphan_blobs, check.bad_blobs, check.bad_size_entries), (0, 0, 0));
        assert_eq!(check.blobs, 3 * params.frames as u64 * check.scenes, "{check:?}");
    }
}
