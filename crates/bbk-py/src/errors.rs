//! The libraries' typed errors as Python exceptions.
//!
//! Bad arguments (shapes, values, unknown names, a θ that was not asked) are `ValueError`; a numerical
//! failure that no argument explains (a GP fit that fails even after every repair) is
//! `bbk.NumericalError`, a subclass of `RuntimeError`; calls in the wrong order on an environment
//! (`step` before `reset`, after the episode ended) are `RuntimeError`. The message is always the
//! library's, which names the argument, index and value.

use bbk_core::session::CheckpointIoError;
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

create_exception!(
    _bbk,
    NumericalError,
    PyRuntimeError,
    "A numerical computation failed although its inputs were valid (for example a Gaussian-process fit whose covariance stayed indefinite after every repair)."
);

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NumericalError", m.py().get_type::<NumericalError>())?;
    Ok(())
}

/// A `bbk-core` error as a Python exception: `ValueError` for bad input
/// ([`bbk_core::Error::is_input_error`]), `bbk.NumericalError` for a numerical failure.
pub(crate) fn core(error: bbk_core::Error) -> PyErr {
    if error.is_input_error() {
        PyValueError::new_err(error.to_string())
    } else {
        NumericalError::new_err(error.to_string())
    }
}

/// A checkpoint that could not be read or written: `OSError` for the operating system's refusals
/// (missing file, permissions, not a regular file), `ValueError` for content that is not a valid
/// checkpoint (or one too large to be one).
pub(crate) fn checkpoint(error: CheckpointIoError) -> PyErr {
    match error {
        CheckpointIoError::Io { .. } | CheckpointIoError::NotRegularFile { .. } => {
            PyOSError::new_err(error.to_string())
        }
        CheckpointIoError::Invalid { ref source, .. } if !source.is_input_error() => {
            NumericalError::new_err(error.to_string())
        }
        _ => PyValueError::new_err(error.to_string()),
    }
}

/// A `bbk-envs` error as a Python exception.
pub(crate) fn env(error: bbk_envs::error::EnvError) -> PyErr {
    use bbk_envs::error::EnvError as E;
    match error {
        E::NotReset { .. } | E::EpisodeOver { .. } => PyRuntimeError::new_err(error.to_string()),
        E::Core(core_error) => core(core_error),
        _ => PyValueError::new_err(error.to_string()),
    }
}
