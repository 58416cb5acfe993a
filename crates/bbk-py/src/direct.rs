//! `bbk.direct_minimize`: DIRECT and DIRECT-L ([`bbk_core::direct`]) over a Python callable.
//!
//! The objective is Python, so the GIL is held for the whole run (each evaluation calls back into
//! the interpreter; the work between evaluations is small). The first exception raised by `f`, or the
//! first unusable value it returns, stops the run: the remaining points of that iteration are handed
//! to the Rust optimiser as NaN without calling `f`, which makes it return at once with an error, and
//! the recorded Python exception is raised instead.

use bbk_core::direct::{DirectOptions, DirectResult, DirectStop, DirectVariant, minimize_scalar};
use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert;
use crate::errors;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDirectResult>()?;
    m.add_function(wrap_pyfunction!(direct_minimize, m)?)
}

/// The outcome of ``direct_minimize``, with the field names of ``scipy.optimize.OptimizeResult``.
#[pyclass(module = "bbk._bbk", name = "DirectResult", frozen)]
pub(crate) struct PyDirectResult {
    x: Vec<f64>,
    /// f(x), the best value found (``inf`` only if every evaluated point was infeasible).
    #[pyo3(get)]
    fun: f64,
    /// Number of evaluations of f (calls of the Python callable).
    #[pyo3(get)]
    nfev: usize,
    /// Number of iterations; the initial sampling is iteration 1 (as scipy's ``nit``).
    #[pyo3(get)]
    nit: usize,
    /// Why the run stopped, with scipy's codes: 1 evaluation budget spent, 2 iteration limit,
    /// 3 ``f_min`` reached within ``f_min_rtol``, 4 rectangle volume below ``vol_tol``, 5 rectangle
    /// size below ``len_tol``, -6 no rectangle can be divided further (floating-point resolution).
    #[pyo3(get)]
    status: i32,
    /// True when a convergence criterion stopped the run (status 3, 4 or 5), as in scipy.
    #[pyo3(get)]
    success: bool,
    /// Why the run stopped, in words (scipy's messages where scipy has the same stop).
    #[pyo3(get)]
    message: String,
    /// Zero-based index of the evaluation that produced ``x``.
    #[pyo3(get)]
    best_evaluation: usize,
}

#[pymethods]
impl PyDirectResult {
    /// The best point found (a new array of shape (d,) on each access).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.x)
    }

    fn __repr__(&self) -> String {
        format!(
            "DirectResult(x={:?}, fun={}, nfev={}, nit={}, status={}, success={}, message={:?})",
            self.x,
            self.fun,
            self.nfev,
            self.nit,
            self.status,
            if self.success { "True" } else { "False" },
            self.message
        )
    }
}

/// `value` as Python's `str(value)` writes it (as scipy's messages do).
fn py_str(py: Python<'_>, value: f64) -> String {
    pyo3::types::PyFloat::new(py, value)
        .str()
        .map_or_else(|_| value.to_string(), |s| s.to_string())
}

/// A `bbk-core` option error as a `ValueError` naming the Python argument.
fn option_error(name: &'static str) -> impl Fn(bbk_core::Error) -> PyErr {
    move |error| PyValueError::new_err(format!("{name}: {error}"))
}

fn result(
    py: Python<'_>,
    r: DirectResult,
    options: &DirectOptions,
    rtol: f64,
    vol: f64,
    len: f64,
) -> PyDirectResult {
    let (rtol, vol, len) = (py_str(py, rtol), py_str(py, vol), py_str(py, len));
    let (status, message) = match r.stop {
        DirectStop::MaxEvaluations => (
            1,
            format!(
                "Number of function evaluations done is larger than maxfun={}",
                options.max_evaluations()
            ),
        ),
        DirectStop::MaxIterations => (
            2,
            format!(
                "Number of iterations is larger than maxiter={}",
                options.max_iterations()
            ),
        ),
        DirectStop::TargetReached => (
            3,
            format!(
                "The best function value found is within a relative error={rtol} of the (known) global optimum f_min"
            ),
        ),
        DirectStop::MinVolume => (
            4,
            format!(
                "The volume of the hyperrectangle containing the lowest function value found is below vol_tol={vol}"
            ),
        ),
        DirectStop::MinLength => (
            5,
            format!(
                "The side length measure of the hyperrectangle containing the lowest function value found is below len_tol={len}"
            ),
        ),
        _ => (
            -6,
            "Maximum number of levels has been reached: no selected rectangle can be divided further"
                .to_owned(),
        ),
    };
    PyDirectResult {
        x: r.x,
        fun: r.fun,
        nfev: r.evaluations,
        nit: r.iterations,
        status,
        success: (3..=5).contains(&status),
        message,
        best_evaluation: r.best_evaluation,
    }
}

fn variant_of(locally_biased: Option<bool>, variant: Option<&str>) -> PyResult<DirectVariant> {
    let Some(name) = variant else {
        // scipy's default: DIRECT-L.
        return Ok(if locally_biased.unwrap_or(true) {
            DirectVariant::LocallyBiased
        } else {
            DirectVariant::Original
        });
    };
    let chosen = match name.to_ascii_lowercase().as_str() {
        "direct" => DirectVariant::Original,
        "direct-l" | "direct_l" => DirectVariant::LocallyBiased,
        "direct-textbook" | "direct_textbook" => DirectVariant::OriginalTextbook,
        _ => {
            return Err(PyValueError::new_err(format!(
                "variant: unknown variant {name:?}; known variants are 'direct', 'direct-l' and 'direct-textbook'"
            )));
        }
    };
    if let Some(biased) = locally_biased
        && biased != (chosen == DirectVariant::LocallyBiased)
    {
        return Err(PyValueError::new_err(format!(
            "locally_biased={} contradicts variant={name:?}; pass one of them",
            if biased { "True" } else { "False" }
        )));
    }
    Ok(chosen)
}

/// Minimises ``f(x, *args)`` over the box ``bounds`` (shape (d, 2): a (lo, hi) row per dimension,
/// lo < hi, finite; or a ``scipy.optimize.Bounds``) by DIRECT-L (Gablonsky & Kelley 2001; the
/// default, as in scipy) or, with ``locally_biased=False``, DIRECT (Jones, Perttunen & Stuckman 1993). Returns a ``DirectResult`` with scipy's field names (``x``,
/// ``fun``, ``nfev``, ``nit``, ``status``, ``success``, ``message``).
///
/// ``variant`` names the variant instead: ``"direct"`` (scipy's ``locally_biased=False``; it
/// reproduces scipy's evaluation counts), ``"direct-l"`` (scipy's default ``locally_biased=True``)
/// or ``"direct-textbook"`` (DIRECT with the textbook potentially-optimal test).
/// Give at most one of ``locally_biased`` and ``variant`` (or two that agree).
///
/// ``f`` gets a new float64 array of shape (d,) and must return a real number. ``+inf`` marks an
/// infeasible point (never reported as the best, explored last); NaN or ``-inf`` is a ``ValueError``
/// and a non-number a ``TypeError``, both naming the zero-based evaluation. An exception raised by
/// ``f`` stops the run and propagates unchanged; ``f`` is not called again after it.
///
/// Stops (checked after each iteration): ``max_evaluations`` is a hard cap on calls of ``f``;
/// ``max_iterations`` (default none); ``f_min`` reached within ``f_min_rtol`` (relative, absolute if
/// ``f_min == 0``); the best rectangle's volume ≤ ``vol_tol`` or size ≤ ``len_tol`` (unit-cube
/// coordinates). ``eps`` is Jones' ε of the potentially-optimal test.
///
/// The GIL is held throughout: every evaluation calls Python.
#[pyfunction]
#[pyo3(signature = (
    f,
    bounds,
    *,
    args = None,
    max_evaluations = 2000,
    max_iterations = None,
    locally_biased = None,
    variant = None,
    eps = 1e-4,
    f_min = None,
    f_min_rtol = 1e-4,
    vol_tol = 1e-16,
    len_tol = 1e-6,
))]
#[allow(clippy::too_many_arguments)]
fn direct_minimize(
    py: Python<'_>,
    f: &Bound<'_, PyAny>,
    bounds: &Bound<'_, PyAny>,
    args: Option<&Bound<'_, PyTuple>>,
    #[pyo3(from_py_with = crate::convert::max_evaluations)] max_evaluations: usize,
    #[pyo3(from_py_with = crate::convert::optional_max_iterations)] max_iterations: Option<usize>,
    locally_biased: Option<bool>,
    variant: Option<&str>,
    eps: f64,
    f_min: Option<f64>,
    f_min_rtol: f64,
    vol_tol: f64,
    len_tol: f64,
) -> PyResult<PyDirectResult> {
    if !f.is_callable() {
        return Err(PyTypeError::new_err(format!(
            "f must be callable, got {}",
            f.get_type().name()?
        )));
    }
    // A `scipy.optimize.Bounds` (anything with `lb` and `ub`) as the (d, 2) array it stands for.
    let bounds = if bounds.hasattr("lb")? && bounds.hasattr("ub")? {
        let numpy = py.import("numpy")?;
        let lb = numpy.call_method1("atleast_1d", (bounds.getattr("lb")?,))?;
        let ub = numpy.call_method1("atleast_1d", (bounds.getattr("ub")?,))?;
        let pairs = numpy
            .call_method1("column_stack", ((lb, ub),))
            .map_err(|e| {
                PyValueError::new_err(format!("bounds: lb and ub do not pair up ({e})"))
            })?;
        convert::bounds("bounds", &pairs)?
    } else {
        convert::bounds("bounds", bounds)?
    };
    let mut options = DirectOptions::default()
        .with_variant(variant_of(locally_biased, variant)?)
        .with_max_evaluations(max_evaluations)
        .map_err(option_error("max_evaluations"))?
        .with_epsilon(convert::finite("eps", eps)?)
        .map_err(option_error("eps"))?
        .with_target_relative_tolerance(f_min_rtol)
        .map_err(option_error("f_min_rtol"))?
        .with_volume_tolerance(vol_tol)
        .map_err(option_error("vol_tol"))?
        .with_length_tolerance(len_tol)
        .map_err(option_error("len_tol"))?;
    if let Some(iterations) = max_iterations {
        options = options
            .with_max_iterations(iterations)
            .map_err(option_error("max_iterations"))?;
    }
    if let Some(target) = f_min {
        options = options
            .with_target(convert::finite("f_min", target)?)
            .map_err(option_error("f_min"))?;
    }
    let extra: Vec<Bound<'_, PyAny>> = args.map_or_else(Vec::new, |a| a.iter().collect());

    let mut failure: Option<PyErr> = None;
    let mut calls = 0usize;
    let outcome = minimize_scalar(&options, &bounds, |x| {
        if failure.is_some() {
            return f64::NAN;
        }
        let evaluation = calls;
        calls += 1;
        let call = || -> PyResult<f64> {
            let point = PyArray1::from_slice(py, x).into_any();
            let mut items = Vec::with_capacity(extra.len() + 1);
            items.push(point);
            items.extend(extra.iter().cloned());
            let arguments = PyTuple::new(py, items)?;
            let value = f.call1(arguments)?;
            let number: f64 = value.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "f returned {} at evaluation {evaluation} (x = {x:?}); expected a real number",
                    value
                        .get_type()
                        .name()
                        .map_or_else(|_| "an object".to_owned(), |n| n.to_string())
                ))
            })?;
            if number.is_nan() || number == f64::NEG_INFINITY {
                return Err(PyValueError::new_err(format!(
                    "f returned {number} at evaluation {evaluation} (x = {x:?}); the objective must \
                     be a real number or +inf (an infeasible point)"
                )));
            }
            Ok(number)
        };
        match call() {
            Ok(v) => v,
            Err(e) => {
                failure = Some(e);
                f64::NAN
            }
        }
    });
    if let Some(error) = failure {
        return Err(error);
    }
    let outcome = outcome.map_err(errors::core)?;
    Ok(result(py, outcome, &options, f_min_rtol, vol_tol, len_tol))
}
