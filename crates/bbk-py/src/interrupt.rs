//! Long Rust work that Ctrl-C (or `signal.alarm`) can interrupt.
//!
//! The work runs with the GIL released; every 50 ms it takes the GIL back for a moment and runs
//! Python's pending signal handlers (`Python::check_signals`, through [`bbk_core::interrupt`]). When a
//! handler raises (`KeyboardInterrupt` for Ctrl-C), the work stops at its next poll, leaves the
//! optimiser unchanged, and that exception is what the call raises.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use pyo3::prelude::*;

/// How often the work looks at Python's signals: short enough to feel immediate, long enough that
/// taking the GIL back costs nothing measurable.
const POLL_INTERVAL: Duration = Duration::from_millis(50);

/// Runs `work` with the GIL released and interruptible; returns its result and the exception a
/// signal handler raised meanwhile (which the caller raises instead of the result).
pub(crate) fn detach_interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce() -> T + Send,
) -> (T, Option<PyErr>) {
    let raised: Arc<Mutex<Option<PyErr>>> = Arc::default();
    let slot = Arc::clone(&raised);
    let value = py.detach(move || {
        let check = move || {
            Python::attach(|py| match py.check_signals() {
                Ok(()) => false,
                Err(error) => {
                    if let Ok(mut slot) = slot.lock() {
                        slot.get_or_insert(error);
                    }
                    true
                }
            })
        };
        bbk_core::interrupt::with_interrupt_check(POLL_INTERVAL, check, work)
    });
    let error = raised.lock().ok().and_then(|mut slot| slot.take());
    (value, error)
}

/// [`detach_interruptible`] for work returning a `bbk-core` result: the signal's exception if one was
/// raised, else the result with its error converted by `convert`.
pub(crate) fn run_interruptible<T: Send, E: Send>(
    py: Python<'_>,
    work: impl FnOnce() -> Result<T, E> + Send,
    convert: impl FnOnce(E) -> PyErr,
) -> PyResult<T> {
    match detach_interruptible(py, work) {
        (_, Some(raised)) => Err(raised),
        (result, None) => result.map_err(convert),
    }
}
