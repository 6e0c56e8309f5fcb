//! Disk space: the reserve that new scenes may not eat into, and the ballast file that keeps
//! the index writable on a disk someone else filled (DESIGN.md §7 "Store", issue #16 item 6).
//!
//! - **Reserve** ([`super::StoreConfig::min_free_bytes`], at most [`MAX_RESERVE_FRACTION`]
//!   of the file system): a commit that would leave less free is refused
//!   ([`StoreError::InsufficientSpace`], HTTP 507), so captures stop before the disk is full
//!   while deletes, results and picks (small) keep working.
//! - **Ballast** ([`super::StoreConfig::ballast_bytes`], at most [`MAX_BALLAST_FRACTION`]): a
//!   pre-allocated file [`BALLAST_FILE`] in the store folder. When less is free than it holds
//!   (another process filled the disk), it is deleted before the index writes, so a delete
//!   (which frees a scene's files at once) and opening the store still work. It grows back
//!   from what later deletes free: half of the free space, up to its size, once that is at
//!   least [`MIN_PARTIAL_BALLAST_BYTES`], so after the disk is filled again (by the same
//!   other program) a restart still finds room for the index (found by `bench/full_disk.py`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use fs2::FileExt;

use super::error::StoreError;

/// Default disk-space reserve, bytes: 256 MiB.
pub const DEFAULT_MIN_FREE_BYTES: u64 = 256 * 1024 * 1024;
/// The reserve is at most this fraction of the file system (a small test volume keeps room
/// for scenes).
pub const MAX_RESERVE_FRACTION: f64 = 0.10;
/// Default ballast, bytes: 16 MiB (32 sled segments: ample for deleting every scene).
pub const DEFAULT_BALLAST_BYTES: u64 = 16 * 1024 * 1024;
/// The ballast is at most this fraction of the file system.
pub const MAX_BALLAST_FRACTION: f64 = 0.05;
/// Smallest ballast worth allocating after a release, bytes: 1 MiB (two sled segments, what
/// the index needs to open and to log a few deletes).
pub const MIN_PARTIAL_BALLAST_BYTES: u64 = 1024 * 1024;
/// The ballast file's name in the store folder.
pub const BALLAST_FILE: &str = "ballast";

/// Space figures of the store's file system, bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiskSpace {
    /// Available to an unprivileged writer.
    pub available: u64,
    /// File-system size.
    pub total: u64,
    /// The reserve in force (the configured one, capped by [`MAX_RESERVE_FRACTION`]).
    pub reserve: u64,
    /// The ballast size in force (capped by [`MAX_BALLAST_FRACTION`]).
    pub ballast: u64,
}

fn fraction_of(total: u64, fraction: f64) -> u64 {
    (total as f64 * fraction) as u64
}

/// No simulated figure ([`DiskGuard::simulate_available`]).
const NOT_SIMULATED: u64 = u64::MAX;

/// The store's disk-space policy.
#[derive(Debug, Clone)]
pub(crate) struct DiskGuard {
    dir: PathBuf,
    min_free_bytes: u64,
    ballast_bytes: u64,
    /// Available bytes to report instead of the file system's (tests of a full disk without
    /// root); [`NOT_SIMULATED`] = the real figure. Shared by the store's clones.
    simulated_available: Arc<AtomicU64>,
}

impl DiskGuard {
    pub(crate) fn new(dir: &Path, min_free_bytes: u64, ballast_bytes: u64) -> Self {
        Self {
            dir: dir.to_path_buf(),
            min_free_bytes,
            ballast_bytes,
            simulated_available: Arc::new(AtomicU64::new(NOT_SIMULATED)),
        }
    }

    /// Reports `available` bytes free from now on (`None`: the real figure again).
    #[cfg(any(test, feature = "test-support"))]
    pub(crate) fn simulate_available(&self, available: Option<u64>) {
        self.simulated_available.store(available.unwrap_or(NOT_SIMULATED), Ordering::Relaxed);
    }

    fn ballast_path(&self) -> PathBuf {
        self.dir.join(BALLAST_FILE)
    }

    /// The figures now; `None` when the file system cannot tell (then nothing is enforced).
    pub(crate) fn space(&self) -> Option<DiskSpace> {
        let s = fs2::statvfs(&self.dir).ok()?;
        let total = s.total_space();
        let simulated = self.simulated_available.load(Ordering::Relaxed);
        Some(DiskSpace {
            available: if simulated == NOT_SIMULATED { s.available_space() } else { simulated },
            total,
            reserve: self.min_free_bytes.min(fraction_of(total, MAX_RESERVE_FRACTION)),
            ballast: self.ballast_bytes.min(fraction_of(total, MAX_BALLAST_FRACTION)),
        })
    }

    /// Refuses a commit of `needed` bytes that would leave less than the reserve free.
    pub(crate) fn ensure_room(&self, needed: u64) -> Result<(), StoreError> {
        let Some(s) = self.space() else { return Ok(()) };
        if s.available < needed.saturating_add(s.reserve) {
            return Err(StoreError::InsufficientSpace {
                path: self.dir.clone(),
                available: s.available,
                needed,
                reserve: s.reserve,
            });
        }
        Ok(())
    }

    /// Before the index writes: deletes the ballast when less is free than it holds, so the
    /// write can land. Returns whether it was released.
    pub(crate) fn release_if_low(&self) -> bool {
        let Some(s) = self.space() else { return false };
        let path = self.ballast_path();
        if s.available >= s.ballast.max(1) || !path.exists() {
            return false;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => {
                tracing::warn!(
                    "{}: only {} bytes free: released the ballast so deletes and the index \
                     keep working; delete scenes or lower store.max_bytes",
                    self.dir.display(),
                    s.available
                );
                true
            }
            Err(e) => {
                tracing::warn!("releasing the ballast {}: {e}", path.display());
                false
            }
        }
    }

    /// The ballast size to hold, of `pool` bytes it may take (free plus what it holds): all
    /// of it when there is room beside it, else half of the pool (the other half stays
    /// free), when that is worth holding; 0 otherwise.
    fn ballast_target(s: &DiskSpace, pool: u64) -> u64 {
        let size = s.ballast.min(pool / 2);
        if size < MIN_PARTIAL_BALLAST_BYTES.min(s.ballast) {
            0
        } else {
            size
        }
    }

    /// Allocates the ballast when it is missing, or grows one that a full disk left small
    /// ([`Self::ballast_target`]).
    pub(crate) fn refill(&self) {
        let Some(s) = self.space() else { return };
        let path = self.ballast_path();
        let held = std::fs::metadata(&path).map_or(0, |m| m.len());
        let target = Self::ballast_target(&s, s.available.saturating_add(held));
        if target <= held {
            return;
        }
        let made = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .and_then(|f| {
                f.allocate(target)?;
                f.sync_all()
            });
        if let Err(e) = made {
            // A file system without fallocate: no ballast, nothing else changes.
            tracing::debug!("allocating the ballast {}: {e}", path.display());
            let _ = std::fs::remove_file(&path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reserve_and_ballast_are_capped_by_the_file_system() {
        let dir = tempfile::tempdir().unwrap();
        let g = DiskGuard::new(dir.path(), u64::MAX, u64::MAX);
        let s = g.space().unwrap();
        assert_eq!(s.reserve, fraction_of(s.total, MAX_RESERVE_FRACTION));
        assert_eq!(s.ballast, fraction_of(s.total, MAX_BALLAST_FRACTION));
        // A scene of everything that is free would eat into the reserve: refused.
        match g.ensure_room(s.available) {
            Err(StoreError::InsufficientSpace { needed, reserve, .. }) => {
                assert_eq!((needed, reserve), (s.available, s.reserve));
            }
            other => panic!("{other:?}"),
        }
        let small = DiskGuard::new(dir.path(), 0, 0);
        small.ensure_room(1).unwrap();
        assert!(!small.release_if_low());
    }

    #[test]
    fn ballast_is_allocated_once_and_released_only_when_low() {
        let dir = tempfile::tempdir().unwrap();
        let g = DiskGuard::new(dir.path(), 0, 4096);
        g.refill();
        let ballast = dir.path().join(BALLAST_FILE);
        assert_eq!(std::fs::metadata(&ballast).unwrap().len(), 4096);
        // Plenty free: kept.
        assert!(!g.release_if_low());
        assert!(ballast.exists());
        // Less free than the ballast holds: released, and not refilled until there is room.
        g.simulate_available(Some(100));
        assert!(g.release_if_low());
        assert!(!ballast.exists());
        g.refill();
        assert!(!ballast.exists());
        g.simulate_available(None);
        g.refill();
        assert!(ballast.exists());
    }

    /// Issue #16 item 6 (found by `bench/full_disk.py`): after a release, deletes that free
    /// less than the ballast still grow a partial one (half of what is free), so a restart on
    /// a disk filled again finds room; it grows to full size once there is room.
    #[test]
    fn a_released_ballast_grows_back_from_half_of_what_is_free() {
        let dir = tempfile::tempdir().unwrap();
        let full = 4 * MIN_PARTIAL_BALLAST_BYTES;
        let g = DiskGuard::new(dir.path(), 0, full);
        let ballast = dir.path().join(BALLAST_FILE);
        let len = || std::fs::metadata(&ballast).map_or(0, |m| m.len());
        // Less than twice the minimum free: nothing worth holding.
        g.simulate_available(Some(MIN_PARTIAL_BALLAST_BYTES));
        g.refill();
        assert_eq!(len(), 0);
        // A delete freed 3 MiB: half of it becomes ballast.
        g.simulate_available(Some(3 * MIN_PARTIAL_BALLAST_BYTES));
        g.refill();
        assert_eq!(len(), 3 * MIN_PARTIAL_BALLAST_BYTES / 2);
        // Low again: released before the next index write.
        assert!(g.release_if_low());
        assert_eq!(len(), 0);
        // Room again: the full size.
        g.simulate_available(None);
        g.refill();
        assert_eq!(len(), full);
    }
}
