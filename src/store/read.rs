//! Reads of committed scenes: records from the index, frames from the scene folders (size and
//! checksum verified). A read racing a delete answers [`StoreError::SceneNotFound`], never a
//! damage error: a file missing under a scene the index no longer lists was deleted, not lost.

use image::RgbImage;

use super::files::{self, FileProblem};
use super::record::{BlobKind, FrameRef, SceneId, SceneRecord};
use super::{Store, StoreError};
use crate::bop::png::{self, DepthImage};

impl Store {
    /// The committed scene `id`.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], sled failures, an undecodable record.
    pub fn scene(&self, id: SceneId) -> Result<SceneRecord, StoreError> {
        let v = self.scenes.get(id.key()).map_err(self.sled_err("read scene"))?;
        let v = v.ok_or(StoreError::SceneNotFound(id))?;
        self.decode_record(id, &v)
    }

    pub(crate) fn decode_record(&self, id: SceneId, v: &[u8]) -> Result<SceneRecord, StoreError> {
        let rec: SceneRecord = serde_json::from_slice(v)
            .map_err(|e| self.corrupt(format!("scene {id} record: {e}")))?;
        if rec.id != id {
            return Err(self.corrupt(format!("scene key {id} holds record of scene {}", rec.id)));
        }
        Ok(rec)
    }

    /// Whether the index lists scene `id`.
    ///
    /// # Errors
    /// sled failures.
    pub fn contains(&self, id: SceneId) -> Result<bool, StoreError> {
        self.scenes.contains_key(id.key()).map_err(self.sled_err("read scene"))
    }

    /// Up to `limit` committed scenes, oldest first, skipping the first `offset`.
    ///
    /// # Errors
    /// sled failures, undecodable records.
    pub fn list_scenes(&self, offset: usize, limit: usize) -> Result<Vec<SceneRecord>, StoreError> {
        self.scenes
            .iter()
            .skip(offset)
            .take(limit)
            .map(|kv| {
                let (k, v) = kv.map_err(self.sled_err("list scenes"))?;
                let id = SceneId::from_key(&k)
                    .ok_or_else(|| self.corrupt(format!("scene key of {} bytes", k.len())))?;
                self.decode_record(id, &v)
            })
            .collect()
    }

    /// The newest committed scene's id (ids only grow), without listing the others.
    ///
    /// # Errors
    /// sled failures; a malformed key.
    pub fn latest_scene_id(&self) -> Result<Option<SceneId>, StoreError> {
        let Some((k, _)) = self.sizes.last().map_err(self.sled_err("read the newest scene id"))?
        else {
            return Ok(None);
        };
        SceneId::from_key(&k)
            .map(Some)
            .ok_or_else(|| self.corrupt(format!("size key of {} bytes", k.len())))
    }

    /// Ids of all committed scenes, oldest first.
    ///
    /// # Errors
    /// sled failures.
    pub fn scene_ids(&self) -> Result<Vec<SceneId>, StoreError> {
        self.sizes
            .iter()
            .keys()
            .map(|k| {
                let k = k.map_err(self.sled_err("list scene ids"))?;
                SceneId::from_key(&k)
                    .ok_or_else(|| self.corrupt(format!("size key of {} bytes", k.len())))
            })
            .collect()
    }

    /// The file of frame `index`'s `kind` image, read and verified; `None` for an aligned
    /// depth the frame does not have.
    pub(super) fn blob(
        &self,
        id: SceneId,
        index: usize,
        kind: BlobKind,
    ) -> Result<Option<(FrameRef, Vec<u8>)>, StoreError> {
        let rec = self.scene(id)?;
        let frames = rec.frames.len();
        let fr = rec.frames.into_iter().nth(index).ok_or(StoreError::FrameNotFound {
            scene: id,
            index,
            frames,
        })?;
        let want = match kind {
            BlobKind::Rgb => fr.rgb_png,
            BlobKind::Depth => fr.depth_png,
            BlobKind::DepthAligned => match fr.depth_aligned_png {
                Some(b) => b,
                None => return Ok(None),
            },
        };
        let path = files::frame_file(&self.path, id, index, kind);
        match files::read_verified(&path, want) {
            Ok(bytes) => Ok(Some((fr, bytes))),
            // Deleted since the record was read: the scene is gone, nothing is damaged.
            Err(FileProblem::Missing) if !self.contains(id)? => Err(StoreError::SceneNotFound(id)),
            Err(problem) => Err(StoreError::DamagedScene {
                scene: id,
                file: path,
                problem: problem.to_string(),
            }),
        }
    }

    /// The RGB PNG of frame `index` of scene `id`, as stored (checksum verified).
    ///
    /// # Errors
    /// Unknown scene or frame, a damaged file, sled failures.
    pub fn frame_rgb_png(&self, id: SceneId, index: usize) -> Result<Vec<u8>, StoreError> {
        let (_, png) = self
            .blob(id, index, BlobKind::Rgb)?
            .ok_or_else(|| self.corrupt(format!("scene {id} frame {index}: no RGB reference")))?;
        Ok(png)
    }

    /// The decoded RGB image of frame `index`.
    ///
    /// # Errors
    /// As [`Store::frame_rgb_png`], plus PNG decoding.
    pub fn frame_rgb(&self, id: SceneId, index: usize) -> Result<RgbImage, StoreError> {
        let png = self.frame_rgb_png(id, index)?;
        png::decode_rgb_png(&png).map_err(|source| StoreError::Codec {
            scene: id,
            index,
            what: "rgb",
            source,
        })
    }

    /// The depth image (depth camera's image, metres) of frame `index`.
    ///
    /// # Errors
    /// Unknown scene or frame, a damaged file, decoding, sled failures.
    pub fn frame_depth(&self, id: SceneId, index: usize) -> Result<DepthImage, StoreError> {
        let (fr, png) = self
            .blob(id, index, BlobKind::Depth)?
            .ok_or_else(|| self.corrupt(format!("scene {id} frame {index}: no depth reference")))?;
        Self::decode_depth(id, index, &fr, &png, "depth")
    }

    /// The colour-registered depth of frame `index` (metres), `None` if it was not stored.
    ///
    /// # Errors
    /// As [`Store::frame_depth`].
    pub fn frame_depth_aligned(
        &self,
        id: SceneId,
        index: usize,
    ) -> Result<Option<DepthImage>, StoreError> {
        match self.blob(id, index, BlobKind::DepthAligned)? {
            Some((fr, png)) => Self::decode_depth(id, index, &fr, &png, "aligned depth").map(Some),
            None => Ok(None),
        }
    }

    fn decode_depth(
        id: SceneId,
        index: usize,
        fr: &FrameRef,
        png: &[u8],
        what: &'static str,
    ) -> Result<DepthImage, StoreError> {
        png::decode_depth_png(png, fr.depth_scale_mm).map_err(|source| StoreError::Codec {
            scene: id,
            index,
            what,
            source,
        })
    }
}
