//! Robot feedback on a pick (issue 15 item 4), stored with the pick record: whether the
//! grasp held. Picks are identified by the scene they were planned on and their index in
//! that scene's pick list (the API spells it `SCENE-INDEX`).

use serde::{Deserialize, Serialize};

use super::{files, Pick, SceneId, Store, StoreError};

/// Whether a grasp held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspResult {
    /// The part was taken out.
    Success,
    /// The grasp failed (the pose there is doubtful in the next run).
    Failure,
}

/// The feedback kept with a pick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickFeedback {
    /// Success or failure.
    pub result: GraspResult,
    /// When it was reported, ms since the Unix epoch.
    pub time_unix_ms: u64,
}

impl Store {
    /// Stores `feedback` with pick `index` of scene `id` (replacing earlier feedback);
    /// `None` when the scene has no such pick.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], corruption, sled failures.
    pub fn set_pick_feedback(
        &self,
        id: SceneId,
        index: usize,
        feedback: &PickFeedback,
    ) -> Result<Option<Pick>, StoreError> {
        if index >= self.picks(id)?.len() {
            return Ok(None);
        }
        self.update_scene_blob(id, &self.picks, files::PICKS_FILE, |old| {
            let mut list = match old {
                Some(o) => self.decode_picks(id, o)?,
                None => Vec::new(),
            };
            if let Some(p) = list.get_mut(index) {
                p.feedback = Some(feedback.clone());
            }
            serde_json::to_vec(&list).map_err(|source| StoreError::Json { what: "picks", source })
        })?;
        Ok(self.picks(id)?.into_iter().nth(index))
    }
}
