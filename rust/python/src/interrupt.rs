//! Interrupts reach the engine: a signal handler for SIGINT and SIGTERM, chained in front of
//! Python's own, sets the engine's stop flag (echovox_core::cancel) and then runs Python's
//! handler, so a long call that runs with the GIL released ends within a few milliseconds and
//! Python raises the exception its handler raises (KeyboardInterrupt for Ctrl-C). Only signals
//! that Python itself handles are hooked (not those ignored or left at the default action).

use std::os::raw::c_int;
use std::sync::atomic::{AtomicUsize, Ordering};

use echovox_core::cancel;
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;

static PREVIOUS: [AtomicUsize; 2] = [AtomicUsize::new(0), AtomicUsize::new(0)];
const SIGNALS: [c_int; 2] = [libc::SIGINT, libc::SIGTERM];

extern "C" fn on_signal(sig: c_int) {
    cancel::request();
    let k = if sig == libc::SIGINT { 0 } else { 1 };
    let prev = PREVIOUS[k].load(Ordering::Relaxed);
    if prev != 0 && prev != libc::SIG_DFL && prev != libc::SIG_IGN {
        // SAFETY: `prev` is the one-argument handler that was installed before ours (checked
        // when it was saved: not SA_SIGINFO)
        let f: extern "C" fn(c_int) = unsafe { std::mem::transmute::<usize, extern "C" fn(c_int)>(prev) };
        f(sig);
    }
}

/// Puts the hook in front of Python's handlers of SIGINT and SIGTERM (again after Python code
/// replaced a handler with `signal.signal`); returns the names of the signals hooked.
#[pyfunction]
pub fn install_interrupt_hook() -> Vec<&'static str> {
    let mut hooked = Vec::new();
    for (k, &sig) in SIGNALS.iter().enumerate() {
        // SAFETY: plain sigaction calls on a zeroed struct; the handler only stores atomics
        // and calls the previous one-argument handler
        unsafe {
            let mut old: libc::sigaction = std::mem::zeroed();
            if libc::sigaction(sig, std::ptr::null(), &mut old) != 0 {
                continue;
            }
            let ours = on_signal as extern "C" fn(c_int) as usize;
            if old.sa_sigaction == ours {
                hooked.push(if k == 0 { "SIGINT" } else { "SIGTERM" });
                continue;
            }
            if old.sa_sigaction == libc::SIG_DFL
                || old.sa_sigaction == libc::SIG_IGN
                || old.sa_flags & libc::SA_SIGINFO != 0
            {
                continue;
            }
            PREVIOUS[k].store(old.sa_sigaction, Ordering::Relaxed);
            let mut new = old;
            new.sa_sigaction = ours;
            if libc::sigaction(sig, &new, std::ptr::null_mut()) == 0 {
                hooked.push(if k == 0 { "SIGINT" } else { "SIGTERM" });
            }
        }
    }
    hooked
}

/// Whether the engine's stop flag is set (a signal came since the last call began).
#[pyfunction]
pub fn stop_requested() -> bool {
    cancel::requested()
}

/// Sets the engine's stop flag, as a signal does (for threads that stop a call on purpose).
#[pyfunction]
pub fn request_stop() {
    cancel::request();
}

/// (done, total) of the long engine call under way.
#[pyfunction]
pub fn call_progress() -> (u64, u64) {
    echovox_core::progress::get()
}

fn on_main_thread() -> bool {
    // SAFETY: getpid and gettid take no arguments and cannot fail
    unsafe { libc::getpid() == libc::gettid() }
}

/// Before a cancellable call: runs Python's handlers of signals that came before it (raising
/// what they raise), then clears the stop flag. Only the main thread clears it: a stop that
/// came while another thread's call runs is that call's to see.
pub(crate) fn begin(py: Python<'_>) -> PyResult<()> {
    py.check_signals()?;
    if on_main_thread() {
        cancel::clear();
    }
    Ok(())
}

/// The exception of a call the stop flag ended: what Python's signal handler raises
/// (KeyboardInterrupt, or the CLI's own for SIGTERM), else KeyboardInterrupt.
pub(crate) fn interrupted() -> PyErr {
    Python::attach(|py| match py.check_signals() {
        Err(e) => e,
        Ok(()) => PyKeyboardInterrupt::new_err("interrupted"),
    })
}
