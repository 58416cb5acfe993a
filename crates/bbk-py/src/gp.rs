//! `bbk.GaussianProcess`: Gaussian-process regression with a squared-exponential or Matérn 5/2 kernel.
//!
//! A thin layer over [`bbk_core::gp`]: the constructor records the kernel and the initial
//! hyper-parameters, `fit` builds a [`GpConfig`] for the data's dimension and fits it (optionally by
//! maximum marginal likelihood, ML-II) with the GIL released, `predict` and `log_marginal_likelihood`
//! read the fitted model.

use std::sync::{Arc, Mutex};

use bbk_core::gp::{FitOptions, Gp, GpConfig};
use bbk_core::kernel::{Kernel, Matern52, Points, SquaredExponential};
use numpy::PyArray1;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rand::SeedableRng;

use crate::convert;
use crate::errors;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGaussianProcess>()
}

/// The kernel names `GaussianProcess` accepts, for error messages.
const KERNEL_NAMES: &str = "'se' (aliases 'squared_exponential', 'rbf') and 'matern52'";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum KernelKind {
    SquaredExponential,
    Matern52,
}

impl KernelKind {
    fn parse(name: &str) -> PyResult<Self> {
        match name.to_ascii_lowercase().as_str() {
            "se" | "squared_exponential" | "rbf" => Ok(Self::SquaredExponential),
            "matern52" => Ok(Self::Matern52),
            _ => Err(PyValueError::new_err(format!(
                "kernel: unknown kernel {name:?}; known kernels are {KERNEL_NAMES}"
            ))),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::SquaredExponential => "se",
            Self::Matern52 => "matern52",
        }
    }
}

/// Length-scales as given: one for every dimension, or one per dimension.
#[derive(Debug, Clone, PartialEq)]
enum Scales {
    Scalar(f64),
    PerDimension(Vec<f64>),
}

impl Scales {
    fn for_dim(&self, d: usize) -> PyResult<Vec<f64>> {
        match self {
            Self::Scalar(v) => Ok(vec![*v; d]),
            Self::PerDimension(v) if v.len() == d => Ok(v.clone()),
            Self::PerDimension(v) => Err(PyValueError::new_err(format!(
                "length_scale has {} values but X has {d} columns",
                v.len()
            ))),
        }
    }
}

/// A fitted model of either kernel.
#[derive(Debug)]
enum Fitted {
    Se(Gp<SquaredExponential>),
    Matern(Gp<Matern52>),
}

impl Fitted {
    fn dim(&self) -> usize {
        match self {
            Self::Se(gp) => gp.data().dim(),
            Self::Matern(gp) => gp.data().dim(),
        }
    }
    fn len(&self) -> usize {
        match self {
            Self::Se(gp) => gp.len(),
            Self::Matern(gp) => gp.len(),
        }
    }
    fn length_scales(&self) -> Vec<f64> {
        match self {
            Self::Se(gp) => gp
                .config()
                .kernel()
                .precisions()
                .iter()
                .map(|rho| 1.0 / rho.sqrt())
                .collect(),
            Self::Matern(gp) => gp.config().kernel().length_scales(),
        }
    }
    fn variances(&self) -> (f64, f64) {
        match self {
            Self::Se(gp) => (gp.config().signal_variance(), gp.config().noise_variance()),
            Self::Matern(gp) => (gp.config().signal_variance(), gp.config().noise_variance()),
        }
    }
    fn log_marginal_likelihood(&self) -> f64 {
        match self {
            Self::Se(gp) => gp.log_marginal_likelihood(),
            Self::Matern(gp) => gp.log_marginal_likelihood(),
        }
    }
    fn predict(&self, query: &Points) -> bbk_core::Result<bbk_core::gp::Prediction> {
        match self {
            Self::Se(gp) => gp.predict(query),
            Self::Matern(gp) => gp.predict(query),
        }
    }
}

/// Everything `fit` needs, copied out of the Python object so that the fit runs without the GIL.
#[derive(Debug, Clone)]
struct Settings {
    kind: KernelKind,
    length_scale: Scales,
    signal_variance: f64,
    noise_variance: f64,
    signal_variance_bounds: Option<(f64, f64)>,
    noise_variance_bounds: Option<(f64, f64)>,
    optimize_noise: bool,
    optimize: bool,
    n_restarts: usize,
    max_evaluations_per_start: usize,
    seed: u64,
}

fn configure<K: Kernel>(settings: &Settings, kernel: K) -> bbk_core::Result<GpConfig<K>> {
    let mut config = GpConfig::new(kernel)
        .with_signal_variance(settings.signal_variance)?
        .with_noise_variance(settings.noise_variance)?
        .with_fixed_noise(!settings.optimize_noise);
    if let Some((lo, hi)) = settings.signal_variance_bounds {
        config = config.with_signal_variance_bounds(lo, hi)?;
    }
    if let Some((lo, hi)) = settings.noise_variance_bounds {
        config = config.with_noise_variance_bounds(lo, hi)?;
    }
    Ok(config)
}

fn fit_config<K: Kernel<Data = Points>>(
    settings: &Settings,
    config: &GpConfig<K>,
    x: Points,
    y: &[f64],
    optimize: bool,
) -> bbk_core::Result<Gp<K>> {
    if optimize {
        let options = FitOptions::default()
            .with_starts(settings.n_restarts.saturating_add(1))?
            .with_max_evaluations_per_start(settings.max_evaluations_per_start)?;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(settings.seed);
        Ok(config.fit_hyperparameters(x, y, &options, &mut rng)?.gp)
    } else {
        config.fit(x, y)
    }
}

/// Fits `settings`' model with length-scales `scales` (one per column of `x`).
fn fit(
    settings: &Settings,
    scales: &[f64],
    x: Points,
    y: &[f64],
    optimize: bool,
) -> bbk_core::Result<Fitted> {
    match settings.kind {
        KernelKind::SquaredExponential => {
            let rho: Vec<f64> = scales.iter().map(|l| 1.0 / (l * l)).collect();
            let config = configure(settings, SquaredExponential::new(&rho)?)?;
            fit_config(settings, &config, x, y, optimize).map(Fitted::Se)
        }
        KernelKind::Matern52 => {
            let config = configure(settings, Matern52::new(scales)?)?;
            fit_config(settings, &config, x, y, optimize).map(Fitted::Matern)
        }
    }
}

fn positive(name: &str, value: f64) -> PyResult<f64> {
    let value = convert::finite(name, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} must be > 0, got {value}"
        )))
    }
}

fn positive_bounds(name: &str, bounds: Option<(f64, f64)>) -> PyResult<Option<(f64, f64)>> {
    let Some((lo, hi)) = bounds else {
        return Ok(None);
    };
    let lo = positive(&format!("{name}[0]"), lo)?;
    let hi = positive(&format!("{name}[1]"), hi)?;
    if lo > hi {
        return Err(PyValueError::new_err(format!(
            "{name}: lower bound {lo} is above upper bound {hi}"
        )));
    }
    Ok(Some((lo, hi)))
}

/// A positive scalar or 1-D array: (values, whether it was a scalar).
fn scales_argument(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, bool)> {
    let ndim: usize = obj
        .py()
        .import("numpy")?
        .call_method1("ndim", (obj,))?
        .extract()?;
    let values = if ndim == 0 {
        let value: f64 = obj.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(format!(
                "{name}: expected a positive real number or a 1-D array of them"
            ))
        })?;
        vec![convert::finite(name, value)?]
    } else {
        convert::vector(name, obj, None)?
    };
    for (i, &v) in values.iter().enumerate() {
        if v <= 0.0 {
            return Err(PyValueError::new_err(format!(
                "{name} must be > 0, got {v} at index {i}"
            )));
        }
    }
    Ok((values, ndim == 0))
}

fn array_or_scalar(py: Python<'_>, scales: &Scales, map: impl Fn(f64) -> f64) -> Py<PyAny> {
    match scales {
        Scales::Scalar(v) => map(*v)
            .into_pyobject(py)
            .map(|f| f.into_any().unbind())
            .unwrap_or_else(|e| match e {}),
        Scales::PerDimension(v) => PyArray1::from_vec(py, v.iter().map(|&l| map(l)).collect())
            .into_any()
            .unbind(),
    }
}

/// Gaussian-process regression on standardised targets, with a squared-exponential (`"se"`) or
/// Matérn 5/2 (`"matern52"`) kernel with one length-scale per input dimension (ARD).
///
/// The model (see ``docs/gp.md``): targets are standardised, ``ỹ = (y − mean(y)) / std(y)``
/// (population standard deviation), and ``ỹ = f(x) + ε`` with ``f ~ GP(0, σ_f² k)`` and
/// ``ε ~ N(0, σ_n²)``. ``signal_variance`` σ_f² and ``noise_variance`` σ_n² are on the standardised
/// scale. This is scikit-learn's ``GaussianProcessRegressor(normalize_y=True)`` with kernel
/// ``ConstantKernel(σ_f²) * RBF(ℓ)`` (or ``Matern(ℓ, nu=2.5)``) and ``alpha=σ_n²``.
///
/// Kernels, with ``r² = Σ_d (x_d − x'_d)² / ℓ_d² = Σ_d ρ_d (x_d − x'_d)²``:
///
/// * ``"se"``: ``k = exp(−r²/2)``. The Rust kernel is parameterised by precisions ``ρ_d = 1/ℓ_d²``
///   (Wilson et al. 2011); pass either ``length_scale`` ℓ or ``rho`` ρ.
/// * ``"matern52"``: ``k = (1 + √5 r + 5r²/3) exp(−√5 r)``, parameterised by ``length_scale`` ℓ.
///
/// ``length_scale`` (or ``rho``) is a positive scalar (the same for every dimension) or an array
/// with one value per column of ``X``; default ``length_scale=1``.
///
/// With ``optimize=True`` (here or in ``fit``), ``fit`` first chooses ℓ, σ_f² and (unless
/// ``optimize_noise=False``) σ_n² by maximising the log marginal likelihood (ML-II): a bounded
/// Nelder–Mead search in log space from the initial values plus ``n_restarts`` random starts drawn
/// from a generator seeded by ``seed`` (so the result is reproducible). Search bounds: ℓ in
/// [1e-5, 1e5], ``signal_variance_bounds`` (default (1e-3, 1e3)), ``noise_variance_bounds``
/// (default (1e-8, 1)); each widens to include its initial value.
///
/// Every ``fit`` starts again from the constructor's hyper-parameters; the properties report those
/// of the fitted model (after ML-II, the optimised ones). ``fit`` and ``predict`` release the GIL.
#[pyclass(module = "bbk._bbk", name = "GaussianProcess", frozen)]
pub(crate) struct PyGaussianProcess {
    settings: Settings,
    fitted: Mutex<Option<Arc<Fitted>>>,
}

impl PyGaussianProcess {
    fn fitted(&self) -> Option<Arc<Fitted>> {
        self.fitted
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    fn fitted_or_err(&self, what: &str) -> PyResult<Arc<Fitted>> {
        self.fitted().ok_or_else(|| {
            PyRuntimeError::new_err(format!(
                "GaussianProcess.{what}: the model is not fitted; call fit(X, y) first"
            ))
        })
    }
}

#[pymethods]
impl PyGaussianProcess {
    #[new]
    #[pyo3(signature = (
        kernel = "se",
        *,
        length_scale = None,
        rho = None,
        signal_variance = 1.0,
        noise_variance = 1e-6,
        optimize = false,
        optimize_noise = true,
        signal_variance_bounds = None,
        noise_variance_bounds = None,
        n_restarts = 4,
        max_evaluations_per_start = 500,
        seed = 0,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        kernel: &str,
        length_scale: Option<&Bound<'_, PyAny>>,
        rho: Option<&Bound<'_, PyAny>>,
        signal_variance: f64,
        noise_variance: f64,
        optimize: bool,
        optimize_noise: bool,
        signal_variance_bounds: Option<(f64, f64)>,
        noise_variance_bounds: Option<(f64, f64)>,
        #[pyo3(from_py_with = crate::convert::n_restarts)] n_restarts: usize,
        #[pyo3(from_py_with = crate::convert::max_evaluations_per_start)] max_evaluations_per_start: usize,
        #[pyo3(from_py_with = crate::convert::seed_argument)] seed: u64,
    ) -> PyResult<Self> {
        let kind = KernelKind::parse(kernel)?;
        let (scales, scalar) = match (length_scale, rho) {
            (Some(_), Some(_)) => {
                return Err(PyValueError::new_err(
                    "pass either length_scale or rho (rho = 1/length_scale**2), not both",
                ));
            }
            (Some(l), None) => scales_argument("length_scale", l)?,
            (None, Some(r)) => {
                let (rho, scalar) = scales_argument("rho", r)?;
                (rho.iter().map(|r| 1.0 / r.sqrt()).collect(), scalar)
            }
            (None, None) => (vec![1.0], true),
        };
        let length_scale = if scalar {
            Scales::Scalar(scales[0])
        } else {
            Scales::PerDimension(scales)
        };
        if max_evaluations_per_start == 0 {
            return Err(PyValueError::new_err(
                "max_evaluations_per_start must be at least 1",
            ));
        }
        Ok(Self {
            settings: Settings {
                kind,
                length_scale,
                signal_variance: positive("signal_variance", signal_variance)?,
                noise_variance: positive("noise_variance", noise_variance)?,
                signal_variance_bounds: positive_bounds(
                    "signal_variance_bounds",
                    signal_variance_bounds,
                )?,
                noise_variance_bounds: positive_bounds(
                    "noise_variance_bounds",
                    noise_variance_bounds,
                )?,
                optimize_noise,
                optimize,
                n_restarts,
                max_evaluations_per_start,
                seed,
            },
            fitted: Mutex::new(None),
        })
    }

    /// Fits the model to inputs ``X`` (shape (n, d)) and targets ``y`` (shape (n,)), replacing any
    /// earlier fit. ``optimize`` (default: the constructor's) chooses the hyper-parameters by maximum
    /// marginal likelihood first. Returns ``self``. Runs with the GIL released.
    ///
    /// Raises ``ValueError`` for bad shapes or values (naming the argument) and
    /// ``bbk.NumericalError`` if the covariance cannot be factorised even after the jitter ladder.
    #[pyo3(signature = (X, y, optimize = None))]
    #[allow(non_snake_case)]
    fn fit<'py>(
        slf: &Bound<'py, Self>,
        X: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
        optimize: Option<bool>,
    ) -> PyResult<Bound<'py, Self>> {
        let this = slf.get();
        let (values, rows, columns) = convert::matrix("X", X, None)?;
        let targets = convert::vector("y", y, None)?;
        if targets.len() != rows {
            return Err(PyValueError::new_err(format!(
                "y: expected one target per row of X ({rows}), got {}",
                targets.len()
            )));
        }
        let scales = this.settings.length_scale.for_dim(columns)?;
        let points = Points::from_flat(columns, values).map_err(errors::core)?;
        let settings = this.settings.clone();
        let optimize = optimize.unwrap_or(settings.optimize);
        // Interruptible by Ctrl-C: the model is replaced only when the fit finishes.
        let fitted = crate::interrupt::run_interruptible(
            slf.py(),
            || fit(&settings, &scales, points, &targets, optimize),
            errors::core,
        )?;
        *this.fitted.lock().unwrap_or_else(|e| e.into_inner()) = Some(Arc::new(fitted));
        Ok(slf.clone())
    }

    /// Posterior of the latent function at ``X`` (shape (m, d)), on the targets' scale: the mean
    /// (shape (m,)); with ``return_std=True`` the tuple (mean, std), with ``return_var=True`` the
    /// tuple (mean, variance). The standard deviation is that of f, without observation noise (as
    /// scikit-learn's with ``alpha``). Raises ``RuntimeError`` before ``fit``. Runs with the GIL
    /// released.
    #[pyo3(signature = (X, return_std = false, return_var = false))]
    #[allow(non_snake_case)]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
        return_std: bool,
        return_var: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        if return_std && return_var {
            return Err(PyValueError::new_err(
                "predict: return_std and return_var cannot both be true",
            ));
        }
        let fitted = self.fitted_or_err("predict")?;
        let (values, _, columns) = convert::matrix("X", X, Some(fitted.dim()))?;
        let query = Points::from_flat(columns, values).map_err(errors::core)?;
        let prediction = py.detach(|| fitted.predict(&query)).map_err(errors::core)?;
        let mean = PyArray1::from_vec(py, prediction.mean.clone()).into_any();
        if return_std {
            let std = PyArray1::from_vec(py, prediction.std()).into_any();
            Ok(PyTuple::new(py, [mean, std])?.into_any())
        } else if return_var {
            let var = PyArray1::from_vec(py, prediction.variance).into_any();
            Ok(PyTuple::new(py, [mean, var])?.into_any())
        } else {
            Ok(mean)
        }
    }

    /// Log marginal likelihood of the fitted model, of the standardised targets:
    /// ``−½ ỹᵀ(σ_f²K + σ_n²I)⁻¹ỹ − ½ log det(σ_f²K + σ_n²I) − (n/2) log 2π`` (what scikit-learn's
    /// ``log_marginal_likelihood_value_`` is with ``normalize_y=True``). Raises ``RuntimeError``
    /// before ``fit``.
    fn log_marginal_likelihood(&self) -> PyResult<f64> {
        Ok(self
            .fitted_or_err("log_marginal_likelihood")?
            .log_marginal_likelihood())
    }

    /// The canonical kernel name: ``"se"`` or ``"matern52"``.
    #[getter]
    fn kernel(&self) -> &'static str {
        self.settings.kind.name()
    }

    /// True once ``fit`` has succeeded.
    #[getter]
    fn is_fitted(&self) -> bool {
        self.fitted().is_some()
    }

    /// Number of training points of the fit (0 before ``fit``).
    #[getter]
    fn n_samples(&self) -> usize {
        self.fitted().map_or(0, |f| f.len())
    }

    /// Length-scales ℓ of the fitted model (array of shape (d,)); before ``fit``, the initial value as
    /// given (a float or an array).
    #[getter]
    fn length_scale(&self, py: Python<'_>) -> Py<PyAny> {
        match self.fitted() {
            Some(f) => PyArray1::from_vec(py, f.length_scales())
                .into_any()
                .unbind(),
            None => array_or_scalar(py, &self.settings.length_scale, |l| l),
        }
    }

    /// Precisions ρ = 1/ℓ² (the squared-exponential kernel's own parameters), like ``length_scale``.
    #[getter]
    fn rho(&self, py: Python<'_>) -> Py<PyAny> {
        match self.fitted() {
            Some(f) => PyArray1::from_vec(
                py,
                f.length_scales().iter().map(|l| 1.0 / (l * l)).collect(),
            )
            .into_any()
            .unbind(),
            None => array_or_scalar(py, &self.settings.length_scale, |l| 1.0 / (l * l)),
        }
    }

    /// Signal variance σ_f² (standardised scale) of the fitted model, or the initial one before ``fit``.
    #[getter]
    fn signal_variance(&self) -> f64 {
        self.fitted()
            .map_or(self.settings.signal_variance, |f| f.variances().0)
    }

    /// Noise variance σ_n² (standardised scale) of the fitted model, or the initial one before ``fit``.
    #[getter]
    fn noise_variance(&self) -> f64 {
        self.fitted()
            .map_or(self.settings.noise_variance, |f| f.variances().1)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let length_scale = self.length_scale(py).bind(py).repr()?.to_string();
        let fitted = match self.fitted() {
            Some(f) => format!(", fitted on {} points of dimension {}", f.len(), f.dim()),
            None => String::new(),
        };
        let float = |v: f64| -> PyResult<String> {
            Ok(pyo3::types::PyFloat::new(py, v).repr()?.to_string())
        };
        Ok(format!(
            "GaussianProcess(kernel='{}', length_scale={length_scale}, signal_variance={}, \
             noise_variance={}, optimize={}{fitted})",
            self.kernel(),
            float(self.signal_variance())?,
            float(self.noise_variance())?,
            if self.settings.optimize {
                "True"
            } else {
                "False"
            },
        ))
    }
}
