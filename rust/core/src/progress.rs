//! Progress of the long engine call under way: how many of its pieces of work (planes, points,
//! frames) are done out of how many. One process-wide pair of counters, set by the call that
//! [`begin`]s and read by whoever shows progress (the bindings poll it from another thread
//! while the call runs with the GIL released). Calls that run at the same time share it, so it
//! is a display aid only: nothing is computed from it.

use std::sync::atomic::{AtomicU64, Ordering};

static DONE: AtomicU64 = AtomicU64::new(0);
static TOTAL: AtomicU64 = AtomicU64::new(0);

/// Starts counting `total` pieces of work.
pub fn begin(total: u64) {
    DONE.store(0, Ordering::Relaxed);
    TOTAL.store(total, Ordering::Relaxed);
}

/// Counts `pieces` more pieces as done.
#[inline]
pub fn advance(pieces: u64) {
    DONE.fetch_add(pieces, Ordering::Relaxed);
}

/// (done, total) of the call under way (or of the last one).
pub fn get() -> (u64, u64) {
    let total = TOTAL.load(Ordering::Relaxed);
    (DONE.load(Ordering::Relaxed).min(total), total)
}
