//! The native module `bbk._bbk` behind the Python package `bbk` (built by maturin; see `pyproject.toml`).
//!
//! The public Python API lives in `python/bbk`, a pure-Python package that re-exports these classes and
//! functions and adds what is better written in Python (Gymnasium spaces and registration, argument
//! handling and result packaging of the policy search). Everything here is a thin layer over `bbk-core` and
//! `bbk-envs`:
//!
//! * arrays cross the boundary as numpy `float64` arrays, checked by [`convert`] (shape, dtype, finite
//!   values) before any Rust code sees them, so that bad input is a `ValueError` or `TypeError` naming
//!   the argument, never a panic;
//! * the libraries' typed errors become Python exceptions by [`errors`];
//! * long computations (DIRECT, GP fits, `ask`, rollouts, checkpoints) run with the GIL released
//!   (`Python::detach`);
//! * `bbk.BayesOpt` and `bbk.policy_search` are the session of `bbk_core::session` (`bo.rs`,
//!   `spec.rs`, `search.rs`): the same specification, ask/tell pairing, episode loop and checkpoint
//!   format as `bbk-cli run`;
//! * `bbk.experiment` (`experiment.rs`) runs θ's chosen in Python as `bbk-cli experiment`'s θ-methods
//!   run theirs and prints their run files, for the peers that `--external` aggregates.
//!
//! The type stubs (`python/bbk/_bbk.pyi`) are checked against this module by `mypy.stubtest` in CI.

mod bo;
mod convert;
mod direct;
mod envs;
mod errors;
mod experiment;
mod gp;
mod interrupt;
mod model;
mod policy;
mod search;
mod spec;

use pyo3::prelude::*;

/// The native module; its contents are documented in the stubs and re-exported by `bbk`.
#[pymodule]
fn _bbk(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    policy::register(m)?;
    model::register(m)?;
    envs::register(m)?;
    gp::register(m)?;
    direct::register(m)?;
    bo::register(m)?;
    search::register(m)?;
    experiment::register(m)?;
    Ok(())
}
