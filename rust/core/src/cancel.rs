//! Cancellation of long engine calls. One process-wide flag: the bindings set it when the
//! process receives an interrupt (SIGINT, SIGTERM) and clear it before a call starts; long loops
//! call [`check`] between pieces of work (a frame, a chunk of planes, a block of points) and end
//! with [`CoreError::cancelled`], which the bindings turn into the Python exception of the
//! signal. A check is one relaxed atomic load, so loops may check as often as every few
//! microseconds of work. (The flag is the process's: it is exercised from the Python tests, one
//! call at a time, not from Rust unit tests that run in parallel with the engine's others.)

use std::sync::atomic::{AtomicBool, Ordering};

use crate::CoreError;

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks every running engine call to stop (async-signal-safe: one atomic store).
pub fn request() {
    REQUESTED.store(true, Ordering::Relaxed);
}

/// Clears a request (the bindings call it before a call starts, after Python has handled
/// any signal that came before).
pub fn clear() {
    REQUESTED.store(false, Ordering::Relaxed);
}

/// Whether a stop has been asked for.
#[inline]
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// `Err(CoreError::cancelled())` once a stop has been asked for.
#[inline]
pub fn check() -> crate::Result<()> {
    if requested() {
        Err(CoreError::cancelled())
    } else {
        Ok(())
    }
}
