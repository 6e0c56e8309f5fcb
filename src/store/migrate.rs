//! Layout 1 → 2: layout 1 kept every frame PNG in the sled tree `frames` (key = scene id ‖
//! frame index ‖ [`BlobKind`]), so one damaged sled file stopped the whole store and deleted
//! scenes freed no space until sled compacted. The migration writes each scene's folder
//! ([`super::files`]) from the index, then switches the schema key, then drops the tree. It
//! is idempotent: interrupted, it runs again on the next open.

use super::files;
use super::record::{frame_key, BlobKind, SceneId};
use super::{entry_bytes, Store, StoreError, SCHEMA_KEY, STORE_SCHEMA_VERSION};

/// The layout-1 tree of frame PNGs.
pub(crate) const FRAMES_TREE: &str = "frames";

/// Whether the index still has a `frames` tree.
fn has_frames_tree(store: &Store) -> bool {
    store.db.tree_names().iter().any(|n| n.as_ref() == FRAMES_TREE.as_bytes())
}

/// Migrates the open layout-1 `store` in place.
pub(crate) fn layout_1_to_2(store: &Store) -> Result<(), StoreError> {
    let frames = store.db.open_tree(FRAMES_TREE).map_err(store.sled_err("open tree"))?;
    let mut migrated = 0usize;
    let mut missing = 0usize;
    for kv in store.scenes.iter() {
        let (k, v) = kv.map_err(store.sled_err("list scenes"))?;
        let id = SceneId::from_key(&k)
            .ok_or_else(|| store.corrupt(format!("scene key of {} bytes", k.len())))?;
        let rec = store.decode_record(id, &v)?;
        let dir = files::scene_dir(&store.path, id);
        std::fs::create_dir_all(&dir).map_err(files::io_err(&dir, "creating scene folder"))?;
        let mut size = entry_bytes(&k, &v);
        for (i, fr) in rec.frames.iter().enumerate() {
            let kinds = [
                Some(BlobKind::Rgb),
                Some(BlobKind::Depth),
                fr.depth_aligned_png.map(|_| BlobKind::DepthAligned),
            ];
            for kind in kinds.into_iter().flatten() {
                let key = frame_key(id, i as u32, kind);
                match frames.get(key).map_err(store.sled_err("read frame"))? {
                    Some(png) => {
                        files::write_synced(&files::frame_file(&store.path, id, i, kind), &png)?;
                        size += png.len() as u64;
                    }
                    // Stays missing: reads and `glint store check` name the damaged scene.
                    None => missing += 1,
                }
            }
        }
        files::write_synced(&dir.join(files::RECORD_FILE), &v)?;
        for (tree, name) in
            [(&store.results, files::RESULTS_FILE), (&store.picks, files::PICKS_FILE)]
        {
            if let Some(value) = tree.get(&k).map_err(store.sled_err("read scene data"))? {
                files::write_synced(&dir.join(name), &value)?;
                size += entry_bytes(&k, &value);
            }
        }
        files::sync_dir(&dir)?;
        store.sizes.insert(&k, &size.to_be_bytes()).map_err(store.sled_err("write size"))?;
        migrated += 1;
    }
    let scenes_dir = store.path.join(files::SCENES_DIR);
    if scenes_dir.exists() {
        files::sync_dir(&scenes_dir)?;
    }
    store
        .db
        .insert(SCHEMA_KEY, &STORE_SCHEMA_VERSION.to_be_bytes())
        .map_err(store.sled_err("write schema version"))?;
    store.db.flush().map_err(store.sled_err("flush"))?;
    drop_leftover_frames_tree(store)?;
    tracing::info!(
        "{}: migrated the store from layout 1 to {STORE_SCHEMA_VERSION}: {migrated} scenes, \
         frames moved from the index into scene folders{}",
        store.path.display(),
        if missing > 0 {
            format!(" ({missing} frame images were already missing)")
        } else {
            String::new()
        }
    );
    Ok(())
}

/// Drops the layout-1 `frames` tree of a migrated store (a migration interrupted after the
/// schema switch leaves it).
pub(crate) fn drop_leftover_frames_tree(store: &Store) -> Result<(), StoreError> {
    if has_frames_tree(store) {
        store.db.drop_tree(FRAMES_TREE).map_err(store.sled_err("drop frames tree"))?;
        store.db.flush().map_err(store.sled_err("flush"))?;
    }
    Ok(())
}
