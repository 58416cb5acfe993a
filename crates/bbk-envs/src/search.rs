//! Policy search by Bayesian optimisation: Algorithm 1 of Wilson, Fern & Tadepalli (2011) run on one of
//! the paper's domains.
//!
//! [`run_search`] repeats, until the episode budget N is spent:
//!
//! 1. ask the optimiser for θ (uniform in the box for the first [`SearchConfig::initial_points`]
//!    policies, afterwards the maximiser of the acquisition function);
//! 2. execute the *deterministic* policy (the most probable action in every state) for E episodes;
//! 3. score θ by the Monte Carlo return, the mean of the E episode returns;
//! 4. tell the optimiser: for the behaviour kernel the data item is an [`EvaluatedPolicy`] holding the E
//!    trajectories (features and actions of every step), for the vector kernels θ itself.
//!
//! # Randomness
//! Everything flows from [`SearchConfig::seed`]:
//! * the optimiser's generator (initial random θ, random starts of the hyper-parameter search) is
//!   [`Pcg64::from_seed`]`(seed)`;
//! * episode `i` (zero-based, counted over the whole search) is reset with [`episode_seed`]`(seed, i)`,
//!   the first 64-bit word of numpy's `SeedSequence([seed words…, i words…, 0x5EA4C4])`. The tag keeps
//!   the episode stream apart from the optimiser's, and distinct episodes get unrelated start states.
//!
//! The same configuration therefore gives the same records bit for bit (apart from the wall-clock
//! `seconds` fields).
//!
//! # Hyper-parameters
//! A kernel parameter given explicitly (`alpha: Some(..)`, `rho: Some(..)`, `length_scales: Some(..)`)
//! is kept fixed; `None` starts it at its default (α = 1 as in the paper, ρ = 1 and length-scale 1 per
//! dimension) and fits it. In both cases the GP's signal and noise variances are refitted by maximum
//! marginal likelihood before every model-based ask ([`HyperPolicy::default`]).
//!
//! # Indefinite Gram matrices
//! The behaviour kernel's Gram matrix of Monte Carlo divergence estimates can be indefinite. The GP
//! repairs every covariance it factorises (jitter ladder, then eigenvalue clipping; see
//! `bbk_core::linalg::Cholesky::factor_repairing`) and counts the repairs; [`SearchSummary::gram_repairs`]
//! holds the counts summed over the whole search, and [`SearchSummary::clipped_divergences`] how many
//! negative divergence estimates were clipped to 0 (the usual cause).
//!
//! ```
//! use bbk_envs::search::{KernelChoice, SearchConfig, run_search};
//!
//! let mut config = SearchConfig::new("mountain-car", KernelChoice::behavior());
//! config.episodes = 3;
//! config.direct_budget = 200;
//! let mut returns = Vec::new();
//! let summary = run_search(&config, &mut |record| returns.push(record.episode_return))?;
//! assert_eq!(returns.len(), 3);
//! assert_eq!(summary.best_return, returns.iter().copied().fold(f64::NEG_INFINITY, f64::max));
//! # Ok::<(), bbk_envs::search::SearchError>(())
//! ```

use std::time::Instant;

use bbk_core::bo::{BayesOpt, BayesOptConfig, HyperPolicy};
use bbk_core::direct::DirectVariant;
use bbk_core::gp::{GpConfig, RepairStats};
use bbk_core::kernel::{
    BehaviorData, BehaviorKernel, ClippedEstimates, Dataset, Estimator, EvaluatedPolicy, Kernel,
    Matern52, Points, SquaredExponential,
};
use bbk_core::linalg::JitterLadder;
use bbk_core::policy::Policy;

use crate::domains::DomainEnv;
use crate::error::EnvError;
pub use crate::observation_policy::{ObservationPolicy, UNBOUNDED};
use crate::registry;
use crate::rollout::{ActionMode, Trajectory, rollout_into};
use crate::seeding::{Pcg64, SeedSequence, seed_to_u32_words};

/// Default total episode budget N.
pub const DEFAULT_EPISODES: usize = 30;

/// Default α of the behaviour kernel (the paper's value).
pub const DEFAULT_ALPHA: f64 = 1.0;

/// Default precision ρ of the squared exponential and length-scale of the Matérn kernel, per dimension.
pub const DEFAULT_SCALE: f64 = 1.0;

/// Default number of acquisition evaluations DIRECT may spend per ask.
pub const DEFAULT_DIRECT_BUDGET: usize = 2000;

/// Default ceiling of the GP's jitter ladder, relative to the mean diagonal of the covariance (the
/// ladder runs from 1e-12 by factors of 10 and stops at the first jitter that factorises): `bbk_core`'s
/// default. The behaviour kernel's indefinite Gram matrices are repaired by the GP itself;
/// jitter alone did not suffice (cart-pole, seed 0, failed even at 1.0).
pub const DEFAULT_MAX_JITTER: f64 = 1e-4;

/// The entropy word that separates the episode seeds from the optimiser's generator.
pub const EPISODE_STREAM_TAG: u32 = 0x005E_A4C4;

/// The covariance function of the GP over policies.
#[derive(Debug, Clone, PartialEq)]
pub enum KernelChoice {
    /// The behaviour-based kernel `exp(−α·D)`.
    Behavior {
        /// The scale α (> 0), kept fixed; `None` fits it by marginal likelihood starting from
        /// [`DEFAULT_ALPHA`].
        alpha: Option<f64>,
        /// How the divergence D is estimated.
        estimator: Estimator,
    },
    /// The squared exponential kernel over θ, as in the paper's baseline.
    SquaredExponential {
        /// Per-dimension precisions (each > 0, one per parameter), kept fixed; `None` fits them starting
        /// from [`DEFAULT_SCALE`].
        rho: Option<Vec<f64>>,
    },
    /// The Matérn 5/2 kernel over θ.
    Matern {
        /// Per-dimension length-scales (each > 0, one per parameter), kept fixed; `None` fits them
        /// starting from [`DEFAULT_SCALE`].
        length_scales: Option<Vec<f64>>,
    },
}

impl KernelChoice {
    /// The behaviour kernel with the paper's α = 1 (fixed) and [`Estimator::Paper`].
    pub fn behavior() -> Self {
        Self::Behavior {
            alpha: Some(DEFAULT_ALPHA),
            estimator: Estimator::Paper,
        }
    }

    /// The kernel's short name: `behavior`, `se` or `matern`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Behavior { .. } => "behavior",
            Self::SquaredExponential { .. } => "se",
            Self::Matern { .. } => "matern",
        }
    }
}

/// Settings of a policy search. Build with [`SearchConfig::new`], adjust the public fields, and let
/// [`run_search`] (or [`SearchConfig::validate`]) check them.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchConfig {
    /// One of [`registry::names`].
    pub domain: String,
    /// The GP's kernel.
    pub kernel: KernelChoice,
    /// Total episode budget N (≥ 1, a multiple of `episodes_per_theta`).
    pub episodes: usize,
    /// Episodes E run for each evaluated θ (≥ 1); θ is scored by the mean of their returns.
    pub episodes_per_theta: usize,
    /// The seed all randomness flows from (see the module documentation).
    pub seed: u64,
    /// Uniform random θ's before the GP is used (≥ 1; the paper uses 1).
    pub initial_points: usize,
    /// The DIRECT variant that maximises the acquisition function.
    pub direct_variant: DirectVariant,
    /// Acquisition evaluations DIRECT may spend per ask (≥ 1).
    pub direct_budget: usize,
    /// Largest diagonal jitter, relative to the mean diagonal of the covariance, that the GP may add
    /// when a covariance matrix is numerically indefinite (> 0; see [`DEFAULT_MAX_JITTER`]).
    pub max_jitter: f64,
}

impl SearchConfig {
    /// Defaults: [`DEFAULT_EPISODES`] episodes, one per θ, seed 0, one initial random point,
    /// DIRECT-L with [`DEFAULT_DIRECT_BUDGET`] evaluations.
    pub fn new(domain: impl Into<String>, kernel: KernelChoice) -> Self {
        Self {
            domain: domain.into(),
            kernel,
            episodes: DEFAULT_EPISODES,
            episodes_per_theta: 1,
            seed: 0,
            initial_points: 1,
            direct_variant: DirectVariant::LocallyBiased,
            direct_budget: DEFAULT_DIRECT_BUDGET,
            max_jitter: DEFAULT_MAX_JITTER,
        }
    }

    /// Number of evaluated policies, N / E.
    pub fn evaluations(&self) -> usize {
        self.episodes / self.episodes_per_theta.max(1)
    }

    /// Checks every setting and returns the domain's parameter box.
    ///
    /// # Errors
    /// [`SearchError::UnknownDomain`] (listing the supported names) and [`SearchError::InvalidConfig`]
    /// naming the first setting out of range.
    pub fn validate(&self) -> Result<Vec<(f64, f64)>, SearchError> {
        let domain = search_domain(&self.domain)?;
        let parameter_box = domain.parameter_box();
        let dim = parameter_box.len();
        let invalid =
            |setting: &'static str, reason: String| SearchError::InvalidConfig { setting, reason };
        if self.episodes == 0 {
            return Err(invalid("episodes", "must be at least 1".into()));
        }
        if self.episodes_per_theta == 0 {
            return Err(invalid("episodes_per_theta", "must be at least 1".into()));
        }
        if !self.episodes.is_multiple_of(self.episodes_per_theta) {
            return Err(invalid(
                "episodes",
                format!(
                    "{} is not a multiple of the episodes per θ ({})",
                    self.episodes, self.episodes_per_theta
                ),
            ));
        }
        if self.initial_points == 0 {
            return Err(invalid("initial_points", "must be at least 1".into()));
        }
        if !(self.max_jitter.is_finite() && self.max_jitter >= 1e-12) {
            return Err(invalid(
                "max_jitter",
                format!("must be finite and ≥ 1e-12, got {}", self.max_jitter),
            ));
        }
        if self.direct_budget == 0 {
            return Err(invalid("direct_budget", "must be at least 1".into()));
        }
        let positive = |setting: &'static str, values: &[f64]| -> Result<(), SearchError> {
            if values.len() != dim {
                return Err(invalid(
                    setting,
                    format!(
                        "needs {dim} values (one per policy parameter of {}), got {}",
                        self.domain,
                        values.len()
                    ),
                ));
            }
            match values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                Some(v) => Err(invalid(setting, format!("must be finite and > 0, got {v}"))),
                None => Ok(()),
            }
        };
        match &self.kernel {
            KernelChoice::Behavior { alpha, .. } => {
                if let Some(a) = alpha
                    && !(a.is_finite() && *a > 0.0)
                {
                    return Err(invalid("alpha", format!("must be finite and > 0, got {a}")));
                }
            }
            KernelChoice::SquaredExponential { rho: Some(rho) } => positive("rho", rho)?,
            KernelChoice::Matern {
                length_scales: Some(scales),
            } => positive("length_scales", scales)?,
            _ => {}
        }
        Ok(parameter_box)
    }
}

/// What went wrong in a search.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SearchError {
    /// The domain name is not one of [`registry::names`].
    #[error("unknown environment `{name}`; supported: {supported}")]
    UnknownDomain {
        /// The name asked for.
        name: String,
        /// The supported names, comma-separated.
        supported: String,
    },
    /// A setting is out of range.
    #[error("invalid {setting}: {reason}")]
    InvalidConfig {
        /// The setting.
        setting: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// An environment or rollout failed.
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    /// The optimiser or GP failed.
    #[error("Bayesian optimisation: {0}")]
    Core(#[from] bbk_core::Error),
}

impl SearchError {
    /// True for errors in the configuration (as opposed to failures while running).
    pub fn is_config_error(&self) -> bool {
        matches!(
            self,
            Self::UnknownDomain { .. } | Self::InvalidConfig { .. }
        )
    }
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    /// Episodes run so far, this one included (1..=N).
    pub episode: usize,
    /// Zero-based index of the evaluated θ this episode belongs to.
    pub evaluation: usize,
    /// The policy parameters.
    pub theta: Vec<f64>,
    /// This episode's undiscounted return.
    pub episode_return: f64,
    /// This episode's number of steps.
    pub length: usize,
    /// The episode ended by the task (goal or failure) rather than the time limit.
    pub terminated: bool,
    /// The best Monte Carlo return of the θ's evaluated so far, this episode's θ included. Records are
    /// emitted once all E episodes of a θ have run.
    pub best_return: f64,
    /// Wall-clock seconds since the search started.
    pub seconds: f64,
}

/// The outcome of a search.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchSummary {
    /// The best Monte Carlo return over the evaluated θ's.
    pub best_return: f64,
    /// The `episode` count at which the best θ finished its evaluation (its last episode, 1..=N; the
    /// earliest among ties).
    pub best_episode: usize,
    /// The best θ.
    pub best_theta: Vec<f64>,
    /// Episodes run (N).
    pub episodes: usize,
    /// Wall-clock seconds of the whole search.
    pub seconds: f64,
    /// For a goal domain ([`registry::EnvSpec::goal`]), when every episode of the best θ reached the goal: its episode length (the
    /// longest of its E episodes). `None` otherwise.
    pub steps_to_goal: Option<usize>,
    /// How often the GP's covariance needed jitter or eigenvalue clipping, summed over the search (the
    /// first fit, every refit's fit and every append; see `BayesOpt::repair_stats`).
    pub gram_repairs: RepairStats,
    /// Behaviour kernel: negative divergence estimates between evaluated θ's clipped to 0, out of the
    /// n(n − 1)/2 pairs of the n evaluated θ's. `None` for the SE and Matérn kernels, which estimate
    /// nothing.
    pub clipped_divergences: Option<ClippedEstimates>,
}

/// The reset seed of episode `index` (zero-based) of a search seeded with `seed`: the first word of
/// numpy's `SeedSequence([seed words…, index words…, EPISODE_STREAM_TAG]).generate_state(1, uint64)`.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    let mut words = seed_to_u32_words(seed);
    words.extend(seed_to_u32_words(index));
    words.push(EPISODE_STREAM_TAG);
    SeedSequence::from_entropy_words(&words).generate_state_u64(1)[0]
}

/// The environment [`run_search`] runs for `name` (one of [`registry::names`]), with its policy
/// family: [`registry::make_search_domain`] with the error of a search.
///
/// # Errors
/// [`SearchError::UnknownDomain`] listing the supported names.
pub fn search_domain(name: &str) -> Result<Box<dyn DomainEnv>, SearchError> {
    registry::make_search_domain(name).map_err(|error| match error {
        EnvError::UnknownEnvironment { name, known } => SearchError::UnknownDomain {
            name,
            supported: known,
        },
        other => other.into(),
    })
}

/// Runs Algorithm 1 with `config`, calling `observer` with every finished episode, in order.
///
/// # Errors
/// The errors of [`SearchConfig::validate`] before anything runs, then [`SearchError::Env`] and
/// [`SearchError::Core`] from rollouts and the optimiser.
pub fn run_search(
    config: &SearchConfig,
    observer: &mut dyn FnMut(&EpisodeRecord),
) -> Result<SearchSummary, SearchError> {
    let bounds = config.validate()?;
    let dim = bounds.len();
    let bo_config = BayesOptConfig::new(bounds)?
        .initial_points(config.initial_points)?
        .inner_variant(config.direct_variant)
        .inner_budget(config.direct_budget)?
        .hyperparameters(HyperPolicy::default())?;
    let jitter = JitterLadder::new(1e-12, 10.0, config.max_jitter)?;
    let mut domain = search_domain(&config.domain)?;
    let policy = domain.policy();
    let runner = Runner {
        config,
        policy,
        domain: domain.as_mut(),
        observer,
        start: Instant::now(),
    };
    match &config.kernel {
        KernelChoice::Behavior { alpha, estimator } => {
            let mut kernel = BehaviorKernel::new(alpha.unwrap_or(DEFAULT_ALPHA), *estimator)?;
            kernel.set_fixed(0, alpha.is_some())?;
            let data = BehaviorData::new(policy, *estimator);
            let bo = BayesOpt::new(bo_config, GpConfig::new(kernel).with_jitter(jitter), data)?;
            runner.run(bo, |bo, theta, batch, value| {
                bo.tell(
                    theta,
                    EvaluatedPolicy {
                        theta,
                        features: &batch.features,
                        actions: &batch.actions,
                        lengths: &batch.lengths,
                    },
                    value,
                )
            })
        }
        KernelChoice::SquaredExponential { rho } => {
            let default = vec![DEFAULT_SCALE; dim];
            let kernel = fix_all(
                SquaredExponential::new(rho.as_ref().unwrap_or(&default))?,
                rho.is_some(),
            )?;
            run_vector_kernel(runner, bo_config, kernel, jitter, dim)
        }
        KernelChoice::Matern { length_scales } => {
            let default = vec![DEFAULT_SCALE; dim];
            let kernel = fix_all(
                Matern52::new(length_scales.as_ref().unwrap_or(&default))?,
                length_scales.is_some(),
            )?;
            run_vector_kernel(runner, bo_config, kernel, jitter, dim)
        }
    }
}

fn fix_all<K: Kernel>(mut kernel: K, fixed: bool) -> Result<K, SearchError> {
    for index in 0..kernel.hyperparameters().len() {
        kernel.set_fixed(index, fixed)?;
    }
    Ok(kernel)
}

/// The trajectories of one evaluated θ, concatenated as [`EvaluatedPolicy`] wants them.
#[derive(Debug, Default)]
struct Batch {
    features: Vec<f64>,
    actions: Vec<usize>,
    lengths: Vec<usize>,
    returns: Vec<f64>,
    terminated: Vec<bool>,
}

/// Algorithm 1 with a kernel over θ itself (SE, Matérn): the data are the evaluated points.
fn run_vector_kernel<K: Kernel<Data = Points, Query = Points>>(
    runner: Runner<'_>,
    bo_config: BayesOptConfig,
    kernel: K,
    jitter: JitterLadder,
    dim: usize,
) -> Result<SearchSummary, SearchError> {
    let bo = BayesOpt::new(
        bo_config,
        GpConfig::new(kernel).with_jitter(jitter),
        Points::new(dim)?,
    )?;
    runner.run(bo, |bo, theta, _, value| bo.tell_point(theta, value))
}

struct Runner<'a> {
    config: &'a SearchConfig,
    policy: Policy,
    domain: &'a mut dyn DomainEnv,
    observer: &'a mut dyn FnMut(&EpisodeRecord),
    start: Instant,
}

impl Runner<'_> {
    fn run<K: Kernel<Query = Points>>(
        self,
        mut bo: BayesOpt<K>,
        mut tell: impl FnMut(&mut BayesOpt<K>, &[f64], &Batch, f64) -> bbk_core::Result<()>,
    ) -> Result<SearchSummary, SearchError>
    where
        K::Data: Dataset,
    {
        let mut rng = Pcg64::from_seed(self.config.seed);
        let per_theta = self.config.episodes_per_theta;
        let mut trajectory = Trajectory::default();
        let mut batch = Batch::default();
        // (value, evaluation index, steps to goal) of the best θ.
        let mut best: Option<(f64, usize, Vec<f64>, Option<usize>)> = None;
        let goal_domain = registry::spec(&self.config.domain).is_ok_and(|s| s.goal);
        for evaluation in 0..self.config.evaluations() {
            let theta = bo.ask(&mut rng)?;
            batch.features.clear();
            batch.actions.clear();
            batch.lengths.clear();
            batch.returns.clear();
            batch.terminated.clear();
            for e in 0..per_theta {
                let index = (evaluation * per_theta + e) as u64;
                rollout_into(
                    self.domain,
                    &self.policy,
                    &theta,
                    ActionMode::Deterministic,
                    episode_seed(self.config.seed, index),
                    &mut trajectory,
                )?;
                batch.features.extend_from_slice(trajectory.features());
                batch.actions.extend_from_slice(trajectory.actions());
                batch.lengths.push(trajectory.len());
                batch.returns.push(trajectory.episode_return());
                batch.terminated.push(trajectory.terminated());
            }
            let value = batch.returns.iter().sum::<f64>() / per_theta as f64;
            tell(&mut bo, &theta, &batch, value)?;
            if best.as_ref().is_none_or(|b| value > b.0) {
                let reached = goal_domain && batch.terminated.iter().all(|&t| t);
                let steps = reached.then(|| batch.lengths.iter().copied().max().unwrap_or(0));
                best = Some((value, evaluation, theta.clone(), steps));
            }
            let best_return = best.as_ref().map_or(value, |b| b.0);
            let seconds = self.start.elapsed().as_secs_f64();
            for e in 0..per_theta {
                (self.observer)(&EpisodeRecord {
                    episode: evaluation * per_theta + e + 1,
                    evaluation,
                    theta: theta.clone(),
                    episode_return: batch.returns[e],
                    length: batch.lengths[e],
                    terminated: batch.terminated[e],
                    best_return,
                    seconds,
                });
            }
        }
        let (best_return, evaluation, best_theta, steps_to_goal) =
            best.ok_or(SearchError::InvalidConfig {
                setting: "episodes",
                reason: "must be at least 1".into(),
            })?;
        Ok(SearchSummary {
            best_return,
            best_episode: (evaluation + 1) * per_theta,
            best_theta,
            episodes: self.config.episodes,
            seconds: self.start.elapsed().as_secs_f64(),
            steps_to_goal,
            gram_repairs: bo.repair_stats(),
            clipped_divergences: bo.clipped_estimates(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quick(domain: &str, kernel: KernelChoice, episodes: usize) -> SearchConfig {
        let mut config = SearchConfig::new(domain, kernel);
        config.episodes = episodes;
        config.direct_budget = 300;
        config
    }

    fn collect(config: &SearchConfig) -> (Vec<EpisodeRecord>, SearchSummary) {
        let mut records = Vec::new();
        let summary = run_search(config, &mut |r| records.push(r.clone())).expect("search runs");
        (records, summary)
    }

    /// The repair and clip counts against what the loop must have done: one fit, one refit before every
    /// model-based ask with two or more observations (the default policy), one append per later tell.
    fn check_reports(config: &SearchConfig, summary: &SearchSummary) {
        let n = config.evaluations();
        let refits = n.saturating_sub(config.initial_points.max(2));
        let r = summary.gram_repairs;
        assert_eq!(r.fast_appends + r.refactoring_appends, n - 1, "{r:?}");
        assert_eq!(
            r.factorisations,
            1 + refits + r.refactoring_appends,
            "{r:?}"
        );
        assert!(r.repaired() <= r.factorisations, "{r:?}");
        match (&config.kernel, summary.clipped_divergences) {
            (KernelChoice::Behavior { .. }, Some(c)) => {
                assert_eq!(c.pairs, n * (n - 1) / 2);
                assert!(c.clipped <= c.pairs, "{c:?}");
            }
            (KernelChoice::Behavior { .. }, None) => panic!("the behaviour kernel reports clips"),
            (_, clipped) => assert_eq!(clipped, None),
        }
    }

    #[test]
    fn summary_agrees_with_the_records_on_every_domain_and_kernel() {
        for domain in registry::domain_names() {
            for kernel in [
                KernelChoice::behavior(),
                KernelChoice::SquaredExponential { rho: None },
            ] {
                let config = quick(domain, kernel.clone(), 4);
                let (records, summary) = collect(&config);
                assert_eq!(records.len(), 4, "{domain} {kernel:?}");
                check_reports(&config, &summary);
                let max = records
                    .iter()
                    .map(|r| r.episode_return)
                    .fold(f64::NEG_INFINITY, f64::max);
                assert_eq!(summary.best_return.to_bits(), max.to_bits());
                let first = records
                    .iter()
                    .find(|r| r.episode_return.to_bits() == max.to_bits())
                    .expect("max is a record");
                assert_eq!(summary.best_episode, first.episode);
                assert_eq!(summary.best_theta, first.theta);
                assert_eq!(records.last().map(|r| r.best_return), Some(max));
                for (i, r) in records.iter().enumerate() {
                    assert_eq!(r.episode, i + 1);
                    assert!(r.length >= 1);
                }
                if !registry::spec(domain).expect("registered").goal {
                    assert_eq!(summary.steps_to_goal, None);
                } else if let Some(steps) = summary.steps_to_goal {
                    assert!(first.terminated);
                    assert_eq!(steps, first.length);
                }
            }
        }
    }

    #[test]
    fn same_seed_same_records() {
        let mut config = quick("cartpole", KernelChoice::behavior(), 3);
        config.seed = 11;
        let strip = |(records, summary): (Vec<EpisodeRecord>, SearchSummary)| {
            let records: Vec<_> = records
                .into_iter()
                .map(|r| (r.theta, r.episode_return.to_bits(), r.length))
                .collect();
            (records, summary.best_theta, summary.best_return.to_bits())
        };
        assert_eq!(strip(collect(&config)), strip(collect(&config)));
        config.seed = 12;
        let other = strip(collect(&config));
        config.seed = 11;
        assert_ne!(strip(collect(&config)).0[0].0, other.0[0].0);
    }

    #[test]
    fn several_episodes_per_theta_are_averaged() {
        let mut config = quick("cartpole", KernelChoice::behavior(), 4);
        config.episodes_per_theta = 2;
        let (records, summary) = collect(&config);
        // Two evaluated θ's: one pair of divergence estimates.
        check_reports(&config, &summary);
        assert_eq!(records.len(), 4);
        assert_eq!(records[0].theta, records[1].theta);
        assert_eq!((records[0].evaluation, records[3].evaluation), (0, 1));
        let means = [
            (records[0].episode_return + records[1].episode_return) / 2.0,
            (records[2].episode_return + records[3].episode_return) / 2.0,
        ];
        assert_eq!(
            summary.best_return.to_bits(),
            means[0].max(means[1]).to_bits()
        );
        assert_eq!(summary.best_episode % 2, 0);
    }

    #[test]
    fn bad_settings_are_typed_config_errors() {
        let base = SearchConfig::new("acrobot", KernelChoice::behavior());
        let mut cases = Vec::new();
        let mut c = base.clone();
        c.episodes = 0;
        cases.push(c);
        let mut c = base.clone();
        c.episodes_per_theta = 0;
        cases.push(c);
        let mut c = base.clone();
        c.episodes = 5;
        c.episodes_per_theta = 2;
        cases.push(c);
        let mut c = base.clone();
        c.direct_budget = 0;
        cases.push(c);
        for alpha in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let mut c = base.clone();
            c.kernel = KernelChoice::Behavior {
                alpha: Some(alpha),
                estimator: Estimator::Paper,
            };
            cases.push(c);
        }
        let mut c = base.clone();
        c.kernel = KernelChoice::SquaredExponential {
            rho: Some(vec![1.0]),
        };
        cases.push(c);
        for c in cases {
            let error = run_search(&c, &mut |_| panic!("nothing runs")).expect_err("invalid");
            assert!(error.is_config_error(), "{error}");
        }
        let error = SearchConfig::new("pendulum", KernelChoice::behavior())
            .validate()
            .expect_err("unknown");
        assert!(error.to_string().contains("mountain-car"), "{error}");
    }

    #[test]
    fn an_indefinite_gram_matrix_is_repaired_not_fatal() {
        // Cart-pole, seed 0, α = 1, jitter up to the signal variance: without the repair the 15th
        // policy's Gram matrix cannot be factorised and the search aborts with NotPositiveDefinite
        // (which policies are reached, and so whether this happens, depends on the whole path).
        let mut config = SearchConfig::new("cartpole", KernelChoice::behavior());
        config.episodes = 16;
        config.max_jitter = 1.0;
        let (records, summary) = collect(&config);
        assert_eq!(records.len(), 16);
        assert!(summary.best_return.is_finite());
        // The summary says so: this search clips negative divergences and repairs the Gram (measured:
        // 6 of 120 pairs clipped, three factorisations jittered).
        check_reports(&config, &summary);
        assert!(
            summary.gram_repairs.repaired() > 0,
            "{:?}",
            summary.gram_repairs
        );
        assert!(summary.clipped_divergences.is_some_and(|c| c.clipped > 0));
    }

    #[test]
    fn gymnasium_environments_are_searched_with_an_observation_policy() {
        for name in registry::gymnasium_names() {
            let (records, summary) = collect(&quick(name, KernelChoice::behavior(), 3));
            assert_eq!(records.len(), 3, "{name}");
            assert!(summary.best_return.is_finite());
        }
        let domain = search_domain("MountainCar-v0").expect("known");
        assert_eq!(domain.feature_dim(), 3);
        // Three actions: a softmax over [position, velocity, 1].
        assert_eq!(domain.policy().num_actions(), 3);
        assert_eq!(
            domain.parameter_box().len(),
            domain.policy().num_parameters()
        );
        let acrobot = search_domain("Acrobot-v1").expect("known");
        assert_eq!(acrobot.feature_dim(), 7); // 6 observations and the bias
        assert_eq!(acrobot.policy().num_actions(), 3);
    }

    #[test]
    fn episode_seeds_are_distinct() {
        let seeds: std::collections::HashSet<u64> = (0..100).map(|i| episode_seed(7, i)).collect();
        assert_eq!(seeds.len(), 100);
        assert_ne!(episode_seed(7, 0), episode_seed(8, 0));
    }
}
