//! The pick policy's answers, computed once per version of a scene's results (issue 15 item
//! 9): `next-pick` and the per-pose verdicts of `scenes/{id}/poses` run the gripper and wall
//! checks of [`crate::picking`] against every neighbour's voxels, about 2 ms per request on
//! the appliance, while a robot polls them many times per second between two results. The
//! answer depends only on the results, the policy and the part library, so it is kept with
//! the results it was computed from and reused while the repository hands out the same
//! results ([`super::SceneRepository::shared_pose_results`]: the same `Arc` until a write)
//! under the same policy and library. Holding the `Arc`s keeps their addresses from being
//! reused, so pointer equality is identity.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use crate::picking::policy::RejectReason;
use crate::picking::{choose_next_pick, NextPick, PartLibrary, PickPolicy, PickingError};
use crate::results::PoseResults;

/// What was computed for one version of the results.
#[derive(Debug)]
struct Entry {
    results: Arc<PoseResults>,
    library: Arc<PartLibrary>,
    policy: PickPolicy,
    pick: Option<Result<NextPick, PickingError>>,
    verdicts: Option<Arc<Vec<Option<RejectReason>>>>,
}

/// The cache (one entry: the results robots ask about are the newest).
#[derive(Debug, Default)]
pub struct PolicyCache {
    entry: Mutex<Option<Entry>>,
}

impl PolicyCache {
    fn lock(&self) -> MutexGuard<'_, Option<Entry>> {
        self.entry.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The entry for these inputs, replacing one for other inputs.
    fn entry<'a>(
        slot: &'a mut Option<Entry>,
        results: &Arc<PoseResults>,
        library: &Arc<PartLibrary>,
        policy: &PickPolicy,
    ) -> &'a mut Entry {
        let same = slot.as_ref().is_some_and(|e| {
            Arc::ptr_eq(&e.results, results)
                && Arc::ptr_eq(&e.library, library)
                && e.policy == *policy
        });
        if !same {
            *slot = None;
        }
        slot.get_or_insert_with(|| Entry {
            results: results.clone(),
            library: library.clone(),
            policy: policy.clone(),
            pick: None,
            verdicts: None,
        })
    }

    /// [`choose_next_pick`] of these inputs, computed at most once per version.
    ///
    /// # Errors
    /// The policy's answer when nothing can be picked.
    pub fn next_pick(
        &self,
        results: &Arc<PoseResults>,
        library: &Arc<PartLibrary>,
        policy: &PickPolicy,
    ) -> Result<NextPick, PickingError> {
        let mut slot = self.lock();
        let e = Self::entry(&mut slot, results, library, policy);
        e.pick.get_or_insert_with(|| choose_next_pick(results, policy, library)).clone()
    }

    /// [`PickPolicy::verdicts`] of these inputs, computed at most once per version.
    pub fn verdicts(
        &self,
        results: &Arc<PoseResults>,
        library: &Arc<PartLibrary>,
        policy: &PickPolicy,
    ) -> Arc<Vec<Option<RejectReason>>> {
        let mut slot = self.lock();
        let e = Self::entry(&mut slot, results, library, policy);
        e.verdicts.get_or_insert_with(|| Arc::new(policy.verdicts(results, library))).clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_follow_the_results_version_not_their_content() {
        let cache = PolicyCache::default();
        let library = Arc::new(PartLibrary::default());
        let policy = PickPolicy::default();
        let a = Arc::new(PoseResults::new(Vec::new()));
        let first = cache.next_pick(&a, &library, &policy);
        assert!(matches!(first, Err(PickingError::NothingPickable { .. })), "{first:?}");
        assert_eq!(cache.next_pick(&a, &library, &policy), first);
        assert!(cache.verdicts(&a, &library, &policy).is_empty());
        // Equal content, another version: recomputed (the same answer here).
        let b = Arc::new(PoseResults::clone(&a));
        assert_eq!(cache.next_pick(&b, &library, &policy), first);
        let held = cache.lock();
        assert!(held.as_ref().is_some_and(|e| Arc::ptr_eq(&e.results, &b)));
        drop(held);
        // Another policy: the entry is replaced.
        let other = PickPolicy { approach_distance_m: policy.approach_distance_m + 0.01, ..policy };
        let _ = cache.next_pick(&b, &library, &other);
        assert!(cache.lock().as_ref().is_some_and(|e| e.policy == other));
    }
}
