//! Committing a scene: encode its frames, check the limits (bytes, disk reserve), reserve an
//! id, write and `fsync` its folder, then make it visible in one index transaction.

use sled::transaction::{abort, Transactional};

use super::files;
use super::record::{BlobKind, FrameRef, NewScene, SceneId, SceneRecord};
use super::{
    blob_ref, entry_bytes, now_unix_ms, read_u64, FrameCompression, Store, StoreError,
    MAX_FRAMES_PER_SCENE, MAX_IMAGE_SIDE_PX, NEXT_ID_KEY,
};
use crate::bop::png;

/// Encoded frames of a scene, ready to write.
pub(crate) struct EncodedFrame {
    pub(crate) reference: FrameRef,
    pub(crate) rgb: Vec<u8>,
    pub(crate) depth: Vec<u8>,
    pub(crate) depth_aligned: Option<Vec<u8>>,
}

impl EncodedFrame {
    /// The images with what they are.
    pub(crate) fn files(&self) -> impl Iterator<Item = (BlobKind, &[u8])> {
        [
            Some((BlobKind::Rgb, self.rgb.as_slice())),
            Some((BlobKind::Depth, self.depth.as_slice())),
            self.depth_aligned.as_deref().map(|a| (BlobKind::DepthAligned, a)),
        ]
        .into_iter()
        .flatten()
    }
}

/// The result of an encoding thread; a panic in the encoder is re-raised here (it is a bug,
/// not a frame problem).
fn joined<T>(h: std::thread::ScopedJoinHandle<'_, T>) -> T {
    match h.join() {
        Ok(v) => v,
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

/// Checks and encodes a scene's frames (depth at `scale` mm per unit). The images of a frame
/// are encoded in parallel (colour, depth and aligned depth are independent), so the
/// capture waits for the slowest image, not for their sum.
pub(crate) fn encode_frames(
    scene: &NewScene,
    scale: f64,
    compression: FrameCompression,
) -> Result<Vec<EncodedFrame>, StoreError> {
    if scene.frames.is_empty() {
        return Err(StoreError::InvalidScene { frame: 0, problem: "no frames".into() });
    }
    if scene.frames.len() > MAX_FRAMES_PER_SCENE {
        return Err(StoreError::InvalidScene {
            frame: MAX_FRAMES_PER_SCENE,
            problem: format!(
                "{} frames, at most {MAX_FRAMES_PER_SCENE} per scene",
                scene.frames.len()
            ),
        });
    }
    let level = compression.png_level();
    let codec =
        |index, what| move |source| StoreError::Codec { scene: SceneId(0), index, what, source };
    scene
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let c = &f.color_intrinsics.pinhole;
            let d = &f.depth_intrinsics.pinhole;
            for (name, w, h) in [("colour", c.width, c.height), ("depth", d.width, d.height)] {
                if w == 0 || h == 0 || w > MAX_IMAGE_SIDE_PX || h > MAX_IMAGE_SIDE_PX {
                    return Err(StoreError::InvalidScene {
                        frame: i,
                        problem: format!("{name} image {w}x{h} outside 1..={MAX_IMAGE_SIDE_PX} px"),
                    });
                }
            }
            // Scoped OS threads, not rayon: the global pool may be busy with long jobs, and a
            // capture must not queue behind them.
            let (rgb, depth, depth_aligned) = std::thread::scope(|scope| {
                let depth = scope
                    .spawn(|| png::encode_depth_png(d.width, d.height, &f.depth_m, scale, level));
                let aligned = f.depth_aligned_to_color.as_ref().map(|a| {
                    scope.spawn(move || png::encode_depth_png(c.width, c.height, a, scale, level))
                });
                let rgb = png::encode_rgb_png(c.width, c.height, &f.rgb, level);
                (rgb, joined(depth), aligned.map(joined))
            });
            let rgb = rgb.map_err(codec(i, "rgb"))?;
            let depth = depth.map_err(codec(i, "depth"))?;
            let depth_aligned = depth_aligned.transpose().map_err(codec(i, "aligned depth"))?;
            Ok(EncodedFrame {
                reference: FrameRef {
                    color_intrinsics: f.color_intrinsics,
                    depth_intrinsics: f.depth_intrinsics,
                    device_timestamp_us: f.device_timestamp_us,
                    frame_counter: f.frame_counter,
                    depth_scale_mm: scale,
                    rgb_png: blob_ref(&rgb),
                    depth_png: blob_ref(&depth),
                    depth_aligned_png: depth_aligned.as_deref().map(blob_ref),
                },
                rgb,
                depth,
                depth_aligned,
            })
        })
        .collect()
}

impl Store {
    /// Reserves the next scene id (the counter never goes back, so ids are never reused for
    /// committed scenes).
    fn next_id(&self) -> Result<SceneId, StoreError> {
        let mut bad_len = None;
        let old = self
            .meta
            .fetch_and_update(NEXT_ID_KEY, |old| {
                let n = match old {
                    None => 1,
                    Some(v) => match read_u64(v) {
                        Some(n) => n,
                        None => {
                            bad_len = Some(v.len());
                            return Some(v.to_vec());
                        }
                    },
                };
                Some(n.saturating_add(1).to_be_bytes().to_vec())
            })
            .map_err(self.sled_err("reserve scene id"))?;
        if let Some(len) = bad_len {
            return Err(self.corrupt(format!("scene-id counter has {len} bytes, not 8")));
        }
        Ok(SceneId(old.as_deref().and_then(read_u64).unwrap_or(1)))
    }

    /// Commits a scene and its frames atomically, flushes per the [`super::FlushPolicy`],
    /// then applies retention. Returns the new id (greater than every earlier id).
    ///
    /// # Errors
    /// Invalid frames (sizes, depth out of the 16-bit range), [`StoreError::SceneTooLarge`],
    /// [`StoreError::InsufficientSpace`] (the disk-space reserve), I/O and sled failures. On
    /// error nothing of the scene is visible.
    pub fn commit_scene(&self, scene: NewScene) -> Result<SceneId, StoreError> {
        let encoded =
            encode_frames(&scene, self.config.depth_scale_mm, self.config.frame_compression)?;
        let created_unix_ms = scene.created_unix_ms.unwrap_or_else(now_unix_ms);
        let frame_bytes: u64 =
            encoded.iter().flat_map(EncodedFrame::files).map(|(_, b)| b.len() as u64).sum();
        let mut record = SceneRecord {
            id: SceneId(u64::MAX),
            created_unix_ms,
            camera_name: scene.camera_name,
            camera_serial: scene.camera_serial,
            tags: scene.tags,
            frames: encoded.iter().map(|e| e.reference.clone()).collect(),
        };
        // Upper bound of the record size (the id is not known yet): check the limits up front.
        let json_max = serde_json::to_vec(&record)
            .map_err(|source| StoreError::Json { what: "scene record", source })?;
        let bound = frame_bytes + entry_bytes(&record.id.key(), &json_max);
        if let Some(max_bytes) = self.config.max_bytes {
            if bound > max_bytes {
                return Err(StoreError::SceneTooLarge { bytes: bound, max_bytes });
            }
        }
        // The folder holds the record and the frames once more than the index accounts.
        self.disk.ensure_room(bound + json_max.len() as u64)?;
        self.disk.release_if_low();

        let id = self.next_id()?;
        record.id = id;
        let json = serde_json::to_vec(&record)
            .map_err(|source| StoreError::Json { what: "scene record", source })?;
        if let Err(e) = self.write_scene_folder(id, &encoded, &json) {
            let _ = files::remove_scene_dir(&self.path, id);
            return Err(e);
        }
        let size = frame_bytes + entry_bytes(&id.key(), &json);
        let committed = (&self.scenes, &self.sizes)
            .transaction(|(scenes, sizes)| {
                if scenes.get(id.key())?.is_some() {
                    return abort(self.corrupt(format!("scene id {id} is already committed")));
                }
                scenes.insert(&id.key(), json.as_slice())?;
                sizes.insert(&id.key(), &size.to_be_bytes())?;
                Ok(())
            })
            .map_err(self.tx_err("commit scene"));
        if let Err(e) = committed {
            let _ = files::remove_scene_dir(&self.path, id);
            return Err(e);
        }
        self.flush_if_every_commit(|| format!("commit of scene {id}"))?;
        self.apply_retention()?;
        Ok(id)
    }

    /// Writes a new scene's folder: frames, then the record, each `fsync`ed, then the folder
    /// and its parent.
    fn write_scene_folder(
        &self,
        id: SceneId,
        encoded: &[EncodedFrame],
        record_json: &[u8],
    ) -> Result<(), StoreError> {
        let parent = self.path.join(files::SCENES_DIR);
        let dir = files::scene_dir(&self.path, id);
        // A leftover of an interrupted commit under a reused id (never acknowledged).
        files::remove_scene_dir(&self.path, id)?;
        std::fs::create_dir_all(&dir).map_err(files::io_err(&dir, "creating scene folder"))?;
        for (i, e) in encoded.iter().enumerate() {
            for (kind, bytes) in e.files() {
                files::write_synced(&files::frame_file(&self.path, id, i, kind), bytes)?;
            }
        }
        files::write_synced(&dir.join(files::RECORD_FILE), record_json)?;
        files::sync_dir(&dir)?;
        files::sync_dir(&parent)
    }
}
