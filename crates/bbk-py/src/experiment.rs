//! `bbk._bbk.ThetaRun`, `experiment_run_seed`, `experiment_reset_seed`, `format_float` and
//! `RUN_HEADER`: what a program outside bbk needs to write run files that `bbk-cli experiment
//! --external` aggregates with its own (`bbk_envs::experiment`; the peers of `benches/peers/`).
//!
//! Run r of an experiment has one seed for every method ([`bbk_envs::experiment::run_seed`]); a
//! `ThetaRun` runs the θ's a program chooses as bbk's θ-methods (`random`, `cma-es`) run theirs:
//! episode i reset with `reset_seed(run seed, i)`, the domain's policy executed deterministically on
//! its parameter box, and the run file printed by the same function as bbk's.

use std::sync::{Mutex, MutexGuard};

use bbk_envs::experiment::{RUN_HEADER, ThetaRun};
use bbk_envs::search::SearchError;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::convert;
use crate::errors;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyThetaRun>()?;
    m.add_function(wrap_pyfunction!(experiment_run_seed, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_reset_seed, m)?)?;
    m.add_function(wrap_pyfunction!(format_float, m)?)?;
    m.add("RUN_HEADER", RUN_HEADER)?;
    m.add(
        "DEFAULT_INITIAL_POINTS",
        bbk_core::session::DEFAULT_INITIAL_DESIGN.points(),
    )?;
    Ok(())
}

/// A search error as a Python exception: bad arguments are `ValueError`.
fn search_error(error: SearchError) -> PyErr {
    match error {
        SearchError::Env(e) => errors::env(e),
        SearchError::Core(e) => errors::core(e),
        e if e.is_config_error() => PyValueError::new_err(e.to_string()),
        e => PyRuntimeError::new_err(e.to_string()),
    }
}

/// The seed of run `run` (from 0) on `env` in a `bbk-cli experiment` with `seed`: the same for every
/// method, so that run r of every method starts its episodes from the same states.
#[pyfunction]
fn experiment_run_seed(
    #[pyo3(from_py_with = convert::seed_argument)] seed: u64,
    env: &str,
    #[pyo3(from_py_with = convert::run_argument)] run: u64,
) -> PyResult<u64> {
    bbk_envs::registry::spec(env).map_err(errors::env)?;
    Ok(bbk_envs::experiment::run_seed(seed, env, run))
}

/// The reset seed of episode `episode` (from 0) of a run seeded with `run_seed`.
#[pyfunction]
fn experiment_reset_seed(
    #[pyo3(from_py_with = convert::run_seed_argument)] run_seed: u64,
    #[pyo3(from_py_with = convert::episode_argument)] episode: u64,
) -> PyResult<u64> {
    let episode = usize::try_from(episode)
        .map_err(|_| PyValueError::new_err(format!("episode {episode} does not fit a usize")))?;
    Ok(bbk_envs::baselines::reset_seed(run_seed, episode))
}

/// `x` as bbk's files print a float (Rust's `{}` of an `f64`: the shortest text that reads back to the
/// same bits, never an exponent; `-0`, `inf`, `NaN`).
#[pyfunction]
fn format_float(x: f64) -> String {
    format!("{x}")
}

/// One run of a method that executes one θ per episode, with the θ's chosen by the caller.
#[pyclass(module = "bbk._bbk", name = "ThetaRun", frozen)]
pub(crate) struct PyThetaRun {
    env: String,
    run: Mutex<ThetaRun>,
}

impl PyThetaRun {
    fn lock(&self) -> MutexGuard<'_, ThetaRun> {
        // A failed episode changes nothing (the θ is checked first and a run appends only whole
        // records), so a poisoned lock still guards a consistent run.
        self.run
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[pymethods]
impl PyThetaRun {
    /// A run on the domain `env` with seed `run_seed` (from `experiment_run_seed`); an unknown domain
    /// is a `ValueError` listing the known ones.
    #[new]
    fn new(
        env: &str,
        #[pyo3(from_py_with = convert::run_seed_argument)] run_seed: u64,
    ) -> PyResult<Self> {
        let run = ThetaRun::new(env, run_seed).map_err(search_error)?;
        Ok(Self {
            env: env.to_string(),
            run: Mutex::new(run),
        })
    }

    /// The domain.
    #[getter]
    fn env(&self) -> &str {
        &self.env
    }

    /// The run seed.
    #[getter]
    fn run_seed(&self) -> u64 {
        self.lock().run_seed()
    }

    /// The domain's parameter box: float64 array of shape (d, 2), rows (lo, hi).
    #[getter]
    fn parameter_box<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rows = self.lock().parameter_box().to_vec();
        let flat: Vec<f64> = rows.iter().flat_map(|&(lo, hi)| [lo, hi]).collect();
        PyArray1::from_vec(py, flat).reshape([rows.len(), 2])
    }

    /// Episodes run so far.
    #[getter]
    fn episodes(&self) -> usize {
        self.lock().records().len()
    }

    /// The reset seed of the next episode.
    #[getter]
    fn next_reset_seed(&self) -> u64 {
        self.lock().next_reset_seed()
    }

    /// Runs the next episode with `theta` (d finite values inside the parameter box, else
    /// `ValueError` and nothing runs) and returns `(episode_return, length, terminated, truncated)`.
    fn episode(
        &self,
        py: Python<'_>,
        theta: &Bound<'_, PyAny>,
    ) -> PyResult<(f64, usize, bool, bool)> {
        let d = self.lock().parameter_box().len();
        let theta = convert::vector("theta", theta, Some(d))?;
        py.detach(|| {
            let mut run = self.lock();
            run.episode(&theta)
                .map(|e| (e.episode_return, e.length, e.terminated, e.truncated))
        })
        .map_err(search_error)
    }

    /// The run file of the episodes so far, exactly as `bbk-cli experiment` writes one.
    fn csv(&self) -> String {
        self.lock().csv()
    }

    fn __repr__(&self) -> String {
        let run = self.lock();
        format!(
            "ThetaRun({:?}, run_seed={}, episodes={})",
            self.env,
            run.run_seed(),
            run.records().len()
        )
    }
}
