//! A counting allocator: the system allocator plus the bytes live now, the most live since
//! the last [`Usage::start`], and the largest single request since then. The harness holds
//! each input's peak against a limit ("no unbounded allocation").

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

static LIVE: AtomicU64 = AtomicU64::new(0);
static PEAK: AtomicU64 = AtomicU64::new(0);
static LARGEST: AtomicU64 = AtomicU64::new(0);

/// The counting allocator (install with `#[global_allocator]`).
pub struct Counting;

fn grew(bytes: u64) {
    let live = LIVE.fetch_add(bytes, Ordering::Relaxed) + bytes;
    PEAK.fetch_max(live, Ordering::Relaxed);
    LARGEST.fetch_max(bytes, Ordering::Relaxed);
}

fn shrank(bytes: u64) {
    LIVE.fetch_sub(bytes, Ordering::Relaxed);
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged (so the
// `GlobalAlloc` contract is `System`'s) and only updates atomic counters besides.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller upholds `alloc`'s contract (non-zero size), passed on as is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size() as u64);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size() as u64);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by this allocator (so by `System`) with `layout`.
        unsafe { System.dealloc(ptr, layout) };
        shrank(layout.size() as u64);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr`/`layout` come from this allocator, `new_size` is the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            shrank(layout.size() as u64);
            grew(new_size as u64);
        }
        p
    }
}

/// The allocations of one input.
#[derive(Debug, Clone, Copy)]
pub struct Usage {
    baseline: u64,
}

/// What [`Usage::finish`] measured.
#[derive(Debug, Clone, Copy)]
pub struct Measured {
    /// Most bytes live above the baseline at any moment.
    pub peak: u64,
    /// Largest single allocation.
    pub largest: u64,
}

impl Usage {
    /// Starts measuring (the live bytes now are the baseline).
    pub fn start() -> Self {
        let baseline = LIVE.load(Ordering::Relaxed);
        PEAK.store(baseline, Ordering::Relaxed);
        LARGEST.store(0, Ordering::Relaxed);
        Self { baseline }
    }

    /// What was used since [`Usage::start`].
    pub fn finish(self) -> Measured {
        Measured {
            peak: PEAK.load(Ordering::Relaxed).saturating_sub(self.baseline),
            largest: LARGEST.load(Ordering::Relaxed),
        }
    }
}
