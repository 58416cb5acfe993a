//! Cooperative interruption of long computations by their caller (Ctrl-C in Python).
//!
//! An ask (DIRECT over the acquisition), a hyper-parameter fit and a restore can run for minutes. A
//! front end that must stay interruptible installs a check with [`with_interrupt_check`] around the
//! call. The computation polls it between bounded chunks of work (a DIRECT iteration, a likelihood
//! evaluation, an appended observation), at most once per `interval`. Once the check says stop, the
//! computation returns [`Error::Interrupted`] and leaves the optimiser as it was before the call.
//!
//! The check is kept per thread: the computation polls it on the thread that called it (the parallel
//! inner loops never do; the parallel starts of a fit stop on a flag that the calling thread sets
//! when its check trips), and one call's check never leaks into another thread's work.
//!
//! ```
//! use bbk_core::{Error, interrupt};
//! use std::time::Duration;
//!
//! // A check that asks to stop at once: a loop that polls it ends with `Error::Interrupted`.
//! let result = interrupt::with_interrupt_check(Duration::ZERO, || true, || {
//!     for _ in 0..1000 {
//!         interrupt::poll()?;
//!     }
//!     Ok::<_, Error>(())
//! });
//! assert!(matches!(result, Err(Error::Interrupted)));
//! // Without a check, polling never stops anything.
//! assert!(interrupt::poll().is_ok());
//! ```

use std::cell::RefCell;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};

struct Check {
    ask: Box<dyn FnMut() -> bool>,
    interval: Duration,
    last: Option<Instant>,
    tripped: bool,
}

thread_local! {
    static CHECK: RefCell<Option<Check>> = const { RefCell::new(None) };
}

/// Runs `work` with `check` installed for this thread: computations inside poll it at most once per
/// `interval`, and stop with [`Error::Interrupted`] once it returns true. The previous check (if any)
/// is restored afterwards.
pub fn with_interrupt_check<R>(
    interval: Duration,
    check: impl FnMut() -> bool + 'static,
    work: impl FnOnce() -> R,
) -> R {
    let installed = Check {
        ask: Box::new(check),
        interval,
        last: None,
        tripped: false,
    };
    let previous = CHECK.with(|c| c.replace(Some(installed)));
    // Restores the previous check even if `work` unwinds.
    struct Restore(Option<Option<Check>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            if let Some(previous) = self.0.take() {
                CHECK.with(|c| *c.borrow_mut() = previous);
            }
        }
    }
    let _restore = Restore(Some(previous));
    work()
}

/// `Err(Error::Interrupted)` when this thread's check (see [`with_interrupt_check`]) asks to stop;
/// `Ok(())` without a check, between polls, or when the check says go on. Once a check has asked to
/// stop, every later poll under it does too, so that every level of a computation unwinds.
pub fn poll() -> Result<()> {
    let stop = CHECK.with(|c| {
        // A check that itself polls (it should not) sees no check rather than a double borrow.
        let Ok(mut slot) = c.try_borrow_mut() else {
            return false;
        };
        let Some(check) = slot.as_mut() else {
            return false;
        };
        if check.tripped {
            return true;
        }
        let now = Instant::now();
        if check
            .last
            .is_some_and(|last| now.duration_since(last) < check.interval)
        {
            return false;
        }
        check.last = Some(now);
        check.tripped = (check.ask)();
        check.tripped
    });
    if stop {
        Err(Error::Interrupted)
    } else {
        Ok(())
    }
}
