//! `bbk.BayesOpt`: ask/tell Bayesian optimisation over policy parameters, with state that survives a
//! restart.
//!
//! The optimiser is built exactly as `bbk_envs::search::run_search` builds it (the same box, DIRECT-L
//! budget, ML-II refit before every model-based ask, jitter ladder and one numpy-compatible PCG64 stream
//! from the seed), so a Python loop that asks, runs the episode and tells reproduces `bbk-cli run` bit for
//! bit on the same environment (tested in `tests/test_bo.py`).
//!
//! **Saving.** The saved state is the settings, every told observation (θ, return and, for the behaviour
//! kernel, the trajectories) and the pending θ. Loading replays the run: a fresh optimiser asks again
//! (recomputing every refit and DIRECT search, with the GIL released) and is told the stored
//! observations. The replayed asks are compared with the stored θ's bit for bit, so `restored_exactly`
//! says whether the continuation is the one the uninterrupted run would have taken (it is unless the
//! state came from another machine or bbk version, in which case the observations are still all there
//! and the search continues from them).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use bbk_core::bo::{BayesOpt, BayesOptConfig, HyperPolicy};
use bbk_core::direct::DirectVariant;
use bbk_core::gp::GpConfig;
use bbk_core::kernel::{
    BehaviorData, BehaviorKernel, Estimator, EvaluatedPolicy, Kernel, Matern52, Points,
    SquaredExponential,
};
use bbk_core::linalg::JitterLadder;
use bbk_core::policy::{Policy, PolicyKind};
use bbk_envs::search::{DEFAULT_ALPHA, DEFAULT_SCALE};
use bbk_envs::seeding::Pcg64;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyType;
use serde::{Deserialize, Serialize};

use crate::convert;
use crate::errors;
use crate::policy::PyPolicy;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBayesOpt>()?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    Ok(())
}

/// The reset seed of episode `index` (from 0, counted over the whole search) of a search with `seed`:
/// the one `bbk-cli run` and `bbk.policy_search` use, the first word of numpy's
/// `SeedSequence([seed words..., index words..., 0x5EA4C4]).generate_state(1, uint64)`.
#[pyfunction]
fn episode_seed(seed: u64, index: u64) -> u64 {
    bbk_envs::search::episode_seed(seed, index)
}

/// Format tag and version of a saved state.
const STATE_FORMAT: &str = "bbk.BayesOpt";
const STATE_VERSION: u32 = 1;

/// The policy family as saved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum PolicySpec {
    Logistic { features: usize },
    Softmax { actions: usize, features: usize },
    FactoredLogistic { choices: usize, features: usize },
}

impl PolicySpec {
    fn of(policy: Policy) -> Self {
        let features = policy.feature_dim();
        match policy.kind() {
            PolicyKind::Softmax { actions } => Self::Softmax { actions, features },
            PolicyKind::FactoredLogistic { choices } => {
                Self::FactoredLogistic { choices, features }
            }
            _ => Self::Logistic { features },
        }
    }

    fn policy(self) -> PyResult<Policy> {
        match self {
            Self::Logistic { features } => Policy::logistic(features),
            Self::Softmax { actions, features } => Policy::softmax(actions, features),
            Self::FactoredLogistic { choices, features } => {
                Policy::factored_logistic(choices, features)
            }
        }
        .map_err(errors::core)
    }
}

/// Everything the optimiser was built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Settings {
    policy: PolicySpec,
    bounds: Vec<(f64, f64)>,
    /// "behavior", "se" or "matern".
    kernel: String,
    /// Behaviour kernel: α, `None` = fitted by ML-II from 1.
    alpha: Option<f64>,
    /// Behaviour kernel: "paper", "per-step" or "exact-kl".
    estimator: String,
    /// SE: precisions ρ; Matérn: length-scales; `None` = fitted from 1.
    scales: Option<Vec<f64>>,
    seed: u64,
    initial_points: usize,
    /// "direct-l" or "direct".
    direct: String,
    direct_budget: usize,
    max_jitter: f64,
}

/// One told observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Observation {
    theta: Vec<f64>,
    value: f64,
    /// Behaviour kernel: the trajectories (row-major steps × k, one action per step, lengths).
    features: Vec<f64>,
    actions: Vec<usize>,
    lengths: Vec<usize>,
}

/// The saved file.
#[derive(Debug, Serialize, Deserialize)]
struct SavedState {
    format: String,
    version: u32,
    bbk_version: String,
    settings: Settings,
    observations: Vec<Observation>,
    pending: Option<Vec<f64>>,
}

// One optimiser per pyclass instance: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
enum Engine {
    Behavior(BayesOpt<BehaviorKernel>),
    SquaredExponential(BayesOpt<SquaredExponential>),
    Matern(BayesOpt<Matern52>),
}

impl Engine {
    fn build(settings: &Settings) -> PyResult<Self> {
        let policy = settings.policy.policy()?;
        let dim = settings.bounds.len();
        if dim != policy.num_parameters() {
            return Err(PyValueError::new_err(format!(
                "bounds: expected one (lo, hi) row per policy parameter ({}), got {dim}",
                policy.num_parameters()
            )));
        }
        let variant = match settings.direct.as_str() {
            "direct-l" => DirectVariant::LocallyBiased,
            "direct" => DirectVariant::Original,
            other => {
                return Err(PyValueError::new_err(format!(
                    "direct: unknown variant {other:?}; known: \"direct-l\", \"direct\""
                )));
            }
        };
        let core = errors::core;
        let config = BayesOptConfig::new(settings.bounds.clone())
            .map_err(core)?
            .initial_points(settings.initial_points)
            .map_err(core)?
            .inner_variant(variant)
            .inner_budget(settings.direct_budget)
            .map_err(core)?
            .hyperparameters(HyperPolicy::default())
            .map_err(core)?
            // The pairing of tell with the last ask is checked by `BayesOptState::tell` (which also
            // allows the replay of a saved state to tell its stored θ's).
            .allow_foreign_points(true);
        if !(settings.max_jitter.is_finite() && settings.max_jitter > 0.0) {
            return Err(PyValueError::new_err(format!(
                "max_jitter must be finite and > 0, got {}",
                settings.max_jitter
            )));
        }
        let jitter = JitterLadder::new(1e-12, 10.0, settings.max_jitter).map_err(core)?;
        let scales = |what: &str| -> PyResult<Vec<f64>> {
            match &settings.scales {
                None => Ok(vec![DEFAULT_SCALE; dim]),
                Some(s) if s.len() == dim => Ok(s.clone()),
                Some(s) if s.len() == 1 => Ok(vec![s[0]; dim]),
                Some(s) => Err(PyValueError::new_err(format!(
                    "{what}: expected 1 or {dim} values (one per policy parameter), got {}",
                    s.len()
                ))),
            }
        };
        match settings.kernel.as_str() {
            "behavior" => {
                let estimator = match settings.estimator.as_str() {
                    "paper" => Estimator::Paper,
                    "per-step" => Estimator::PerStep,
                    "exact-kl" => Estimator::ExactKl,
                    other => {
                        return Err(PyValueError::new_err(format!(
                            "estimator: unknown estimator {other:?}; known: \"paper\", \"per-step\", \"exact-kl\""
                        )));
                    }
                };
                let mut kernel =
                    BehaviorKernel::new(settings.alpha.unwrap_or(DEFAULT_ALPHA), estimator)
                        .map_err(core)?;
                kernel
                    .set_fixed(0, settings.alpha.is_some())
                    .map_err(core)?;
                let data = BehaviorData::new(policy, estimator);
                Ok(Self::Behavior(
                    BayesOpt::new(config, GpConfig::new(kernel).with_jitter(jitter), data)
                        .map_err(core)?,
                ))
            }
            "se" => Ok(Self::SquaredExponential(vector_optimiser(
                config,
                SquaredExponential::new(&scales("rho")?).map_err(core)?,
                settings.scales.is_some(),
                jitter,
            )?)),
            "matern" => Ok(Self::Matern(vector_optimiser(
                config,
                Matern52::new(&scales("length_scale")?).map_err(core)?,
                settings.scales.is_some(),
                jitter,
            )?)),
            other => Err(PyValueError::new_err(format!(
                "kernel: unknown kernel {other:?}; known: \"behavior\", \"se\", \"matern\""
            ))),
        }
    }

    fn ask(&mut self, rng: &mut Pcg64) -> bbk_core::Result<Vec<f64>> {
        match self {
            Self::Behavior(bo) => bo.ask(rng),
            Self::SquaredExponential(bo) => bo.ask(rng),
            Self::Matern(bo) => bo.ask(rng),
        }
    }

    fn tell(&mut self, observation: &Observation) -> bbk_core::Result<()> {
        let Observation {
            theta,
            value,
            features,
            actions,
            lengths,
        } = observation;
        match self {
            Self::Behavior(bo) => bo.tell(
                theta,
                EvaluatedPolicy {
                    theta,
                    features,
                    actions,
                    lengths,
                },
                *value,
            ),
            Self::SquaredExponential(bo) => bo.tell_point(theta, *value),
            Self::Matern(bo) => bo.tell_point(theta, *value),
        }
    }

    fn is_behavior(&self) -> bool {
        matches!(self, Self::Behavior(_))
    }

    /// The current kernel hyper-parameters (name, value) and the GP's signal and noise variances, once
    /// a model exists.
    fn hyperparameters(&self) -> Option<Vec<(String, f64)>> {
        fn of<K: Kernel<Query = Points>>(bo: &BayesOpt<K>) -> Option<Vec<(String, f64)>>
        where
            K::Data: bbk_core::kernel::Dataset,
        {
            let gp = bo.gp()?;
            let config = gp.config();
            let mut out: Vec<(String, f64)> = config
                .kernel()
                .hyperparameters()
                .iter()
                .map(|h| (h.name.to_string(), h.value()))
                .collect();
            out.push(("signal_variance".into(), config.signal_variance()));
            out.push(("noise_variance".into(), config.noise_variance()));
            Some(out)
        }
        match self {
            Self::Behavior(bo) => of(bo),
            Self::SquaredExponential(bo) => of(bo),
            Self::Matern(bo) => of(bo),
        }
    }
}

/// The optimiser of a kernel over θ itself, its hyper-parameters fixed unless they are to be fitted.
fn vector_optimiser<K: Kernel<Data = Points, Query = Points>>(
    config: BayesOptConfig,
    mut kernel: K,
    fixed: bool,
    jitter: JitterLadder,
) -> PyResult<BayesOpt<K>> {
    for index in 0..kernel.hyperparameters().len() {
        kernel.set_fixed(index, fixed).map_err(errors::core)?;
    }
    let points = Points::new(config.dim()).map_err(errors::core)?;
    BayesOpt::new(config, GpConfig::new(kernel).with_jitter(jitter), points).map_err(errors::core)
}

/// The optimiser and everything needed to save it.
struct BayesOptState {
    settings: Settings,
    policy: Policy,
    engine: Engine,
    rng: Pcg64,
    observations: Vec<Observation>,
    pending: Option<Vec<f64>>,
    restored_exactly: bool,
}

impl BayesOptState {
    fn new(settings: Settings) -> PyResult<Self> {
        Ok(Self {
            policy: settings.policy.policy()?,
            engine: Engine::build(&settings)?,
            rng: Pcg64::from_seed(settings.seed),
            settings,
            observations: Vec::new(),
            pending: None,
            restored_exactly: true,
        })
    }

    fn ask(&mut self) -> PyResult<Vec<f64>> {
        let theta = self.engine.ask(&mut self.rng).map_err(errors::core)?;
        self.pending = Some(theta.clone());
        Ok(theta)
    }

    /// Tells a checked observation, which must be the pending θ.
    fn tell(&mut self, observation: Observation) -> PyResult<()> {
        match &self.pending {
            None => {
                return Err(PyValueError::new_err(
                    "tell: nothing is pending; call ask() first and tell the θ it returned",
                ));
            }
            Some(pending) if !bits_equal(pending, &observation.theta) => {
                return Err(PyValueError::new_err(
                    "tell: theta is not the point returned by the last ask() (it must be the same \
                     values; tell each asked θ once, in order)",
                ));
            }
            Some(_) => {}
        }
        self.engine.tell(&observation).map_err(errors::core)?;
        self.observations.push(observation);
        self.pending = None;
        Ok(())
    }

    /// A fresh optimiser with `saved`'s settings, replayed: ask, then tell the stored observation.
    fn replay(saved: SavedState) -> PyResult<Self> {
        let mut state = Self::new(saved.settings)?;
        for observation in saved.observations {
            let asked = state.ask()?;
            state.restored_exactly &= bits_equal(&asked, &observation.theta);
            state.pending = Some(observation.theta.clone());
            state.tell(observation)?;
        }
        if let Some(pending) = saved.pending {
            let asked = state.ask()?;
            state.restored_exactly &= bits_equal(&asked, &pending);
            state.pending = Some(pending);
        }
        Ok(state)
    }

    fn saved(&self) -> SavedState {
        SavedState {
            format: STATE_FORMAT.into(),
            version: STATE_VERSION,
            bbk_version: env!("CARGO_PKG_VERSION").into(),
            settings: self.settings.clone(),
            observations: self.observations.clone(),
            pending: self.pending.clone(),
        }
    }

    /// (θ, value) of the first of the largest values, from the optimiser itself.
    fn best(&self) -> Option<(&[f64], f64)> {
        match &self.engine {
            Engine::Behavior(bo) => bo.best(),
            Engine::SquaredExponential(bo) => bo.best(),
            Engine::Matern(bo) => bo.best(),
        }
    }
}

fn bits_equal(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed to disk, then
/// renamed over `path`, so that a crash leaves either the old or the new file, never a torn one.
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let directory = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("the path names no file"))?;
    let temporary = directory.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut file = std::fs::File::create(&temporary)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&temporary, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    result
}

/// Bayesian optimisation of an episode return over policy parameters θ in a box, by ask and tell.
///
/// ``ask()`` returns the next θ to run (uniform in the box for the first ``initial_points`` policies,
/// afterwards the maximiser of Expected Improvement found by DIRECT-L); run the policy for an episode
/// and ``tell(theta, episode_return, features=..., actions=...)``. With ``kernel="behavior"`` (Wilson,
/// Fern & Tadepalli 2011) the GP relates policies by the symmetric KL divergence of their trajectory
/// distributions, estimated from the stored trajectories, so ``tell`` needs the trajectory: the policy
/// features of every visited state (``features``, shape (T, k)) and the action taken there
/// (``actions``, shape (T,)). ``kernel="se"`` / ``"matern"`` work on θ alone.
///
/// Kernel hyper-parameters (``alpha`` of the behaviour kernel, ``rho`` -- precisions -- of the squared
/// exponential, ``length_scale`` of the Matern 5/2) are fixed at the given value, 1 by default as in the
/// paper and in ``bbk-cli run``; ``"fit"`` fits them by maximum marginal likelihood from 1. The GP's
/// signal and noise variances are always refitted before every model-based ask. All randomness flows
/// from ``seed``.
#[pyclass(module = "bbk._bbk", name = "BayesOpt")]
pub(crate) struct PyBayesOpt {
    state: Mutex<BayesOptState>,
}

impl PyBayesOpt {
    fn lock(&self) -> MutexGuard<'_, BayesOptState> {
        // A panic cannot happen while the lock is held (every failure is a typed error), but if one
        // did, the state is still the last consistent one: `tell` commits only after success.
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[pymethods]
impl PyBayesOpt {
    #[new]
    #[pyo3(signature = (
        policy,
        bounds,
        *,
        kernel = "behavior",
        alpha = None,
        estimator = "paper",
        rho = None,
        length_scale = None,
        seed = 0,
        initial_points = 1,
        direct = "direct-l",
        // Literals, so that the text signature (and the stubs checked against it) show them; the test
        // below keeps them equal to bbk-cli's defaults.
        direct_budget = 2000,
        max_jitter = 1e-4,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        policy: &PyPolicy,
        bounds: &Bound<'_, PyAny>,
        kernel: &str,
        alpha: Option<&Bound<'_, PyAny>>,
        estimator: &str,
        rho: Option<&Bound<'_, PyAny>>,
        length_scale: Option<&Bound<'_, PyAny>>,
        seed: u64,
        initial_points: usize,
        direct: &str,
        direct_budget: usize,
        max_jitter: f64,
    ) -> PyResult<Self> {
        let bounds = convert::bounds("bounds", bounds)?;
        let kernel = match kernel {
            "behavior" | "behaviour" => "behavior",
            "se" | "squared_exponential" => "se",
            "matern" | "matern52" => "matern",
            other => {
                return Err(PyValueError::new_err(format!(
                    "kernel: unknown kernel {other:?}; known: \"behavior\", \"se\", \"matern\""
                )));
            }
        };
        // A hyper-parameter is a value (kept fixed), "fit" (fitted by ML-II from the default 1) or None
        // (the default 1, fixed: the paper's α and bbk-cli's defaults).
        let wants_fit = |v: Option<&Bound<'_, PyAny>>| v.and_then(|v| v.extract::<String>().ok());
        let alpha = match (alpha, wants_fit(alpha)) {
            (None, _) => Some(DEFAULT_ALPHA),
            (Some(_), Some(text)) if text == "fit" => None,
            (Some(_), Some(text)) => {
                return Err(PyValueError::new_err(format!(
                    "alpha must be a number > 0 or \"fit\", got {text:?}"
                )));
            }
            (Some(v), None) => {
                let a: f64 = v.extract().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err("alpha must be a number > 0 or \"fit\"")
                })?;
                if !(a.is_finite() && a > 0.0) {
                    return Err(PyValueError::new_err(format!(
                        "alpha must be finite and > 0 (or \"fit\"), got {a}"
                    )));
                }
                Some(a)
            }
        };
        let scale_values = |name: &str,
                            v: Option<&Bound<'_, PyAny>>|
         -> PyResult<Option<Vec<f64>>> {
            let Some(v) = v else {
                return Ok(Some(vec![DEFAULT_SCALE]));
            };
            match wants_fit(Some(v)) {
                Some(text) if text == "fit" => return Ok(None),
                Some(text) => {
                    return Err(PyValueError::new_err(format!(
                        "{name} must be a number or array of numbers > 0, or \"fit\", got {text:?}"
                    )));
                }
                None => {}
            }
            let ndim: usize = py.import("numpy")?.call_method1("ndim", (v,))?.extract()?;
            let values = if ndim == 0 {
                vec![convert::finite(name, v.extract::<f64>()?)?]
            } else {
                convert::vector(name, v, None)?
            };
            if let Some(bad) = values.iter().find(|x| **x <= 0.0) {
                return Err(PyValueError::new_err(format!(
                    "{name}: every value must be > 0, got {bad}"
                )));
            }
            Ok(Some(values))
        };
        let scales = match kernel {
            "se" => {
                if length_scale.is_some() {
                    return Err(PyValueError::new_err(
                        "length_scale is a parameter of the Matérn kernel; the squared exponential takes rho (precisions)",
                    ));
                }
                scale_values("rho", rho)?
            }
            "matern" => {
                if rho.is_some() {
                    return Err(PyValueError::new_err(
                        "rho is a parameter of the squared exponential; the Matérn kernel takes length_scale",
                    ));
                }
                scale_values("length_scale", length_scale)?
            }
            _ => {
                if rho.is_some() || length_scale.is_some() {
                    // (None is the default; anything else is a mistake.)
                    return Err(PyValueError::new_err(
                        "rho and length_scale belong to the \"se\" and \"matern\" kernels; the behaviour kernel takes alpha",
                    ));
                }
                None
            }
        };
        if direct_budget == 0 {
            return Err(PyValueError::new_err(
                "direct_budget must be at least 1 (acquisition evaluations per ask)",
            ));
        }
        if initial_points == 0 {
            return Err(PyValueError::new_err(
                "initial_points must be at least 1 (uniform random policies before the model is used)",
            ));
        }
        let settings = Settings {
            policy: PolicySpec::of(policy.inner),
            bounds,
            kernel: kernel.into(),
            alpha,
            estimator: estimator.into(),
            scales,
            seed,
            initial_points,
            direct: direct.into(),
            direct_budget,
            max_jitter,
        };
        Ok(Self {
            state: Mutex::new(BayesOptState::new(settings)?),
        })
    }

    /// The next θ to evaluate (shape (num_parameters,)); it stays pending until told. Asking again
    /// before telling replaces it. Runs with the GIL released.
    fn ask<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let theta = py.detach(|| self.lock().ask())?;
        Ok(PyArray1::from_vec(py, theta))
    }

    /// Reports the return of the pending θ (the one the last ``ask()`` gave). For the behaviour kernel
    /// pass the trajectory: ``features`` (T, k) policy features of the visited states and ``actions``
    /// (T,) the actions taken; several episodes of the same θ may be concatenated with ``lengths`` giving
    /// each one's number of steps (default: one episode). For "se"/"matern" the trajectory is not
    /// needed and, if given, is checked and ignored. On error nothing changes.
    #[pyo3(signature = (theta, episode_return, features = None, actions = None, lengths = None))]
    fn tell(
        &self,
        py: Python<'_>,
        theta: &Bound<'_, PyAny>,
        episode_return: f64,
        features: Option<&Bound<'_, PyAny>>,
        actions: Option<&Bound<'_, PyAny>>,
        lengths: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let (p, k, a, behavior) = {
            let state = self.lock();
            (
                state.policy.num_parameters(),
                state.policy.feature_dim(),
                state.policy.num_actions(),
                state.engine.is_behavior(),
            )
        };
        let theta = convert::vector("theta", theta, Some(p))?;
        let value = convert::finite("episode_return", episode_return)?;
        let trajectory = match (features, actions) {
            (Some(features), Some(actions)) => {
                let (features, rows, _) = convert::matrix("features", features, Some(k))?;
                let actions = convert::indices("actions", actions)?;
                if actions.len() != rows {
                    return Err(PyValueError::new_err(format!(
                        "actions: expected one per row of features ({rows}), got {}",
                        actions.len()
                    )));
                }
                if let Some(i) = actions.iter().position(|&x| x >= a) {
                    return Err(PyValueError::new_err(format!(
                        "actions[{i}] = {} is not an action of the policy (0..{a})",
                        actions[i]
                    )));
                }
                let lengths = match lengths {
                    None => vec![rows],
                    Some(l) => {
                        let l = convert::indices("lengths", l)?;
                        if l.contains(&0) || l.iter().sum::<usize>() != rows {
                            return Err(PyValueError::new_err(format!(
                                "lengths: every episode needs ≥ 1 step and they must add up to the rows of features ({rows}), got {l:?}"
                            )));
                        }
                        l
                    }
                };
                Some((features, actions, lengths))
            }
            (None, None) => {
                if lengths.is_some() {
                    return Err(PyValueError::new_err(
                        "lengths given without features and actions",
                    ));
                }
                None
            }
            _ => {
                return Err(PyValueError::new_err(
                    "features and actions go together: pass both or neither",
                ));
            }
        };
        let observation = match (trajectory, behavior) {
            (Some((features, actions, lengths)), true) => Observation {
                theta,
                value,
                features,
                actions,
                lengths,
            },
            (None, true) => {
                return Err(PyValueError::new_err(
                    "the behaviour kernel compares policies by their trajectories: pass features= (T, k) and actions= (T,) of the episode",
                ));
            }
            (_, false) => Observation {
                theta,
                value,
                features: Vec::new(),
                actions: Vec::new(),
                lengths: Vec::new(),
            },
        };
        py.detach(|| self.lock().tell(observation))
    }

    /// (θ, return) of the best observation so far (the first of equal returns), or None.
    fn best<'py>(&self, py: Python<'py>) -> Option<(Bound<'py, PyArray1<f64>>, f64)> {
        let state = self.lock();
        state
            .best()
            .map(|(theta, value)| (PyArray1::from_slice(py, theta), value))
    }

    /// Every observation so far, in order, as (θ, return) pairs.
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> Vec<(Bound<'py, PyArray1<f64>>, f64)> {
        let state = self.lock();
        state
            .observations
            .iter()
            .map(|o| (PyArray1::from_slice(py, &o.theta), o.value))
            .collect()
    }

    /// The evaluated θ's, shape (n, num_parameters).
    #[getter]
    fn thetas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let state = self.lock();
        let p = state.policy.num_parameters();
        let flat: Vec<f64> = state
            .observations
            .iter()
            .flat_map(|o| o.theta.iter().copied())
            .collect();
        PyArray1::from_vec(py, flat).reshape([state.observations.len(), p])
    }

    /// The observed returns, shape (n,).
    #[getter]
    fn values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let state = self.lock();
        PyArray1::from_vec(py, state.observations.iter().map(|o| o.value).collect())
    }

    /// The θ returned by the last ask() and not yet told, or None.
    #[getter]
    fn pending<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        let state = self.lock();
        state
            .pending
            .as_ref()
            .map(|theta| PyArray1::from_slice(py, theta))
    }

    /// The policy family searched over.
    #[getter]
    fn policy(&self) -> PyPolicy {
        PyPolicy {
            inner: self.lock().policy,
        }
    }

    /// The parameter box, shape (num_parameters, 2).
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let state = self.lock();
        let flat: Vec<f64> = state
            .settings
            .bounds
            .iter()
            .flat_map(|&(lo, hi)| [lo, hi])
            .collect();
        PyArray1::from_vec(py, flat).reshape([state.settings.bounds.len(), 2])
    }

    /// "behavior", "se" or "matern".
    #[getter]
    fn kernel(&self) -> String {
        self.lock().settings.kernel.clone()
    }

    /// The seed all randomness flows from.
    #[getter]
    fn seed(&self) -> u64 {
        self.lock().settings.seed
    }

    /// The GP's current hyper-parameters by name (kernel parameters, ``signal_variance``,
    /// ``noise_variance``), or None before the first tell.
    #[getter]
    fn hyperparameters(&self) -> Option<Vec<(String, f64)>> {
        self.lock().engine.hyperparameters()
    }

    /// After ``load``: whether the replayed asks gave the stored θ's bit for bit, so that the run
    /// continues exactly as the uninterrupted one would have (True for an optimiser never loaded).
    #[getter]
    fn restored_exactly(&self) -> bool {
        self.lock().restored_exactly
    }

    fn __len__(&self) -> usize {
        self.lock().observations.len()
    }

    fn __repr__(&self) -> String {
        let state = self.lock();
        format!(
            "BayesOpt(kernel={:?}, parameters={}, observations={}, seed={})",
            state.settings.kernel,
            state.policy.num_parameters(),
            state.observations.len(),
            state.settings.seed
        )
    }

    /// Saves the whole state (settings, every observation with its trajectories, the pending θ) to
    /// ``path`` as JSON, atomically (a crash leaves the old file or the new one). Call it after every
    /// ``tell`` and no evaluated episode is lost on a restart.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let bytes = {
            let state = self.lock();
            serde_json::to_vec(&state.saved())
                .map_err(|e| PyValueError::new_err(format!("cannot serialise the state: {e}")))?
        };
        py.detach(|| write_atomically(&path, &bytes))
            .map_err(|e| PyOSError::new_err(format!("cannot write {}: {e}", path.display())))
    }

    /// The optimiser saved at ``path`` by ``save``, replayed from its observations (the asks are
    /// recomputed with the GIL released; see ``restored_exactly``).
    #[classmethod]
    fn load(_cls: &Bound<'_, PyType>, py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path)
            .map_err(|e| PyOSError::new_err(format!("cannot read {}: {e}", path.display())))?;
        let saved: SavedState = serde_json::from_slice(&bytes).map_err(|e| {
            PyValueError::new_err(format!(
                "{} is not a saved bbk.BayesOpt state: {e}",
                path.display()
            ))
        })?;
        if saved.format != STATE_FORMAT || saved.version != STATE_VERSION {
            return Err(PyValueError::new_err(format!(
                "{}: format {:?} version {} is not {STATE_FORMAT:?} version {STATE_VERSION}",
                path.display(),
                saved.format,
                saved.version
            )));
        }
        let state = py.detach(|| BayesOptState::replay(saved))?;
        Ok(Self {
            state: Mutex::new(state),
        })
    }
}

#[cfg(test)]
mod tests {
    use bbk_envs::search::{DEFAULT_DIRECT_BUDGET, DEFAULT_MAX_JITTER};

    #[test]
    fn signature_defaults_are_bbk_cli_defaults() {
        assert_eq!(DEFAULT_DIRECT_BUDGET, 2000);
        assert_eq!(DEFAULT_MAX_JITTER.to_bits(), 1e-4f64.to_bits());
    }
}
