//! The validated settings of a [`BayesOpt`](super::BayesOpt) and its hyper-parameter policy.

#[cfg(doc)]
use super::BayesOpt;
use crate::acquisition::Acquisition;
use crate::direct::{DirectOptions, DirectVariant};
use crate::error::{Error, Result};
use crate::gp::FitOptions;

use super::{InitialDesign, TrustRegion};

/// Default [`BayesOptConfig::with_duplicate_tolerance`]: a candidate within this distance of an evaluated
/// point, per coordinate and relative to the width of the box (the ∞-norm in the unit cube), counts as
/// that point. It is far above the rounding of DIRECT's mapping from the unit cube (~1e-16) and far
/// below any spacing at which two policies would behave differently.
pub const DEFAULT_DUPLICATE_TOLERANCE: f64 = 1e-9;

/// Largest accepted [`BayesOptConfig::with_duplicate_tolerance`]: beyond it a few evaluated points would
/// exclude a noticeable share of the box, and the uniform fallback could run out of draws.
pub const MAX_DUPLICATE_TOLERANCE: f64 = 1e-2;

/// When the GP's hyper-parameters are chosen by maximum marginal likelihood (ML-II), and from where.
///
/// ```
/// use bbk_core::bo::HyperPolicy;
/// use bbk_core::gp::FitOptions;
///
/// # fn main() -> bbk_core::Result<()> {
/// let every_fifth = HyperPolicy::refit_every(5, FitOptions::default().with_starts(3)?)?;
/// assert!(HyperPolicy::refit_every(0, FitOptions::default()).is_err());
/// assert_ne!(every_fifth, HyperPolicy::Fixed);
/// // Random starts only at every fourth refit (and when the optimum moved by more than a factor 2).
/// let warm = HyperPolicy::refit_schedule(1, 4, 2.0, FitOptions::default())?;
/// assert!(HyperPolicy::refit_schedule(1, 4, 1.0, FitOptions::default()).is_err());
/// # let _ = warm;
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum HyperPolicy {
    /// Keep the hyper-parameters of the [`GpConfig`](crate::gp::GpConfig) the optimiser was built with.
    Fixed,
    /// Refit by ML-II before a model-based `ask` once at least two observations are held and at least
    /// `every` observations were added since the last refit (the first model-based `ask` with two or
    /// more observations always refits).
    ///
    /// Every search starts from the previous fit's values (a warm start). The full set of
    /// `options.starts()` starts (the warm start and random ones) runs at the first refit and at every
    /// `fresh_starts_every`-th refit after the last full one; the refits between run the warm start
    /// alone, unless its optimum *moved*: some hyper-parameter ended more than a factor `restart_factor`
    /// from where it started, a sign that the likelihood's landscape changed under the new
    /// observations, and then the full set runs from the moved optimum.
    Refit {
        /// Observations between refits (≥ 1; 1 refits before every model-based ask).
        every: usize,
        /// Settings of the marginal-likelihood search.
        options: FitOptions,
        /// Refits from one full set of starts to the next (≥ 1; 1 runs all starts at every refit).
        fresh_starts_every: usize,
        /// How far (a factor > 1, or +∞ for never) a warm start's optimum may move before the full set
        /// of starts runs.
        restart_factor: f64,
    },
}

/// Default [`HyperPolicy::Refit`] `restart_factor`: a hyper-parameter that halves or doubles in one
/// warm refit.
pub const DEFAULT_RESTART_FACTOR: f64 = 2.0;

impl HyperPolicy {
    /// Refit every `every` (≥ 1) observations with `options`, all starts at every refit.
    ///
    /// ```
    /// # use bbk_core::bo::HyperPolicy;
    /// # use bbk_core::gp::FitOptions;
    /// let policy = HyperPolicy::refit_every(1, FitOptions::default()).unwrap();
    /// assert_eq!(policy, HyperPolicy::default());
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `every` is 0.
    pub fn refit_every(every: usize, options: FitOptions) -> Result<Self> {
        Self::refit_schedule(every, 1, DEFAULT_RESTART_FACTOR, options)
    }

    /// Refit every `every` (≥ 1) observations, with the full set of starts only every
    /// `fresh_starts_every` (≥ 1) refits or when a warm start's optimum moved by more than
    /// `restart_factor` (> 1, may be +∞).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the setting out of range.
    pub fn refit_schedule(
        every: usize,
        fresh_starts_every: usize,
        restart_factor: f64,
        options: FitOptions,
    ) -> Result<Self> {
        let policy = Self::Refit {
            every,
            options,
            fresh_starts_every,
            restart_factor,
        };
        policy.validate()?;
        Ok(policy)
    }

    pub(super) fn validate(&self) -> Result<()> {
        let Self::Refit {
            every,
            fresh_starts_every,
            restart_factor,
            ..
        } = self
        else {
            return Ok(());
        };
        for (name, value) in [
            ("every", *every),
            ("fresh_starts_every", *fresh_starts_every),
        ] {
            if value == 0 {
                return Err(Error::InvalidParameter {
                    name,
                    value: 0.0,
                    reason: "must be at least 1",
                });
            }
        }
        if restart_factor.is_nan() || *restart_factor <= 1.0 {
            return Err(Error::InvalidParameter {
                name: "restart_factor",
                value: *restart_factor,
                reason: "must be greater than 1 (+inf never restarts)",
            });
        }
        Ok(())
    }
}

impl Default for HyperPolicy {
    /// Refit before every model-based ask with [`FitOptions::default`], all starts every time.
    ///
    /// ```
    /// # use bbk_core::bo::HyperPolicy;
    /// assert!(matches!(HyperPolicy::default(), HyperPolicy::Refit { every: 1, .. }));
    /// ```
    fn default() -> Self {
        Self::Refit {
            every: 1,
            options: FitOptions::default(),
            fresh_starts_every: 1,
            restart_factor: DEFAULT_RESTART_FACTOR,
        }
    }
}

/// Validated settings of a [`BayesOpt`]. Build with [`BayesOptConfig::new`] and the setters, which
/// check their argument and return an error when it is out of range.
///
/// Defaults: 1 initial uniform point (as in the paper; the session layer's default is a Latin hypercube,
/// [`DEFAULT_INITIAL_DESIGN`](crate::session::DEFAULT_INITIAL_DESIGN)), log-EI with ξ = 0, DIRECT-L with 2000 evaluations
/// per ask, [`HyperPolicy::default`], and tells restricted to the last asked point.
///
/// ```
/// use bbk_core::acquisition::Acquisition;
/// use bbk_core::bo::{BayesOptConfig, HyperPolicy};
/// use bbk_core::direct::DirectVariant;
///
/// # fn main() -> bbk_core::Result<()> {
/// let config = BayesOptConfig::new(vec![(-1.0, 1.0); 4])?
///     .with_initial_points(5)?
///     .with_acquisition(Acquisition::upper_confidence_bound(4.0)?)?
///     .with_inner_variant(DirectVariant::Original)
///     .with_inner_budget(500)?
///     .with_hyperparameters(HyperPolicy::Fixed)?
///     .with_foreign_points(true);
/// assert_eq!(config.dim(), 4);
/// assert_eq!(config.inner_optimizer().max_evaluations(), 500);
/// assert!(BayesOptConfig::new(vec![(1.0, 0.0)]).is_err());
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct BayesOptConfig {
    pub(super) bounds: Vec<(f64, f64)>,
    pub(super) initial_design: InitialDesign,
    pub(super) acquisition: Acquisition,
    pub(super) inner: DirectOptions,
    pub(super) hyper: HyperPolicy,
    pub(super) allow_foreign_points: bool,
    pub(super) duplicate_tolerance: f64,
    pub(super) trust_region: Option<TrustRegion>,
}

impl BayesOptConfig {
    /// Default settings on the parameter box `bounds` (one `(lower, upper)` per dimension).
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::Error;
    /// assert!(BayesOptConfig::new(vec![(0.0, 1.0), (-2.0, 2.0)]).is_ok());
    /// assert_eq!(BayesOptConfig::new(vec![]), Err(Error::Empty { what: "parameter box" }));
    /// assert!(matches!(
    ///     BayesOptConfig::new(vec![(0.0, 1.0), (0.0, f64::INFINITY)]),
    ///     Err(Error::InvalidBounds { dim: 1, .. })
    /// ));
    /// ```
    ///
    /// # Errors
    /// [`Error::Empty`] for an empty box, [`Error::InvalidBounds`] for a dimension whose bounds are not
    /// finite with `lower < upper` and a finite width.
    pub fn new(bounds: Vec<(f64, f64)>) -> Result<Self> {
        if bounds.is_empty() {
            return Err(Error::Empty {
                what: "parameter box",
            });
        }
        for (dim, &(lower, upper)) in bounds.iter().enumerate() {
            if !(lower.is_finite()
                && upper.is_finite()
                && lower < upper
                && (upper - lower).is_finite())
            {
                return Err(Error::InvalidBounds { dim, lower, upper });
            }
        }
        Ok(Self {
            bounds,
            initial_design: InitialDesign::Uniform { points: 1 },
            acquisition: Acquisition::LogExpectedImprovement { xi: 0.0 },
            inner: DirectOptions::default(),
            hyper: HyperPolicy::default(),
            allow_foreign_points: false,
            duplicate_tolerance: DEFAULT_DUPLICATE_TOLERANCE,
            trust_region: None,
        })
    }

    /// Number of initial points (≥ 1, default 1) before the acquisition function is used, keeping the
    /// design's kind ([`BayesOptConfig::with_initial_design`]). Told foreign points count towards it.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(config.clone().with_initial_points(0).is_err());
    /// assert_eq!(config.with_initial_points(3).unwrap().initial_points(), 3);
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for 0, [`Error::TooLarge`] above
    /// [`MAX_EVALUATIONS`](crate::limits::MAX_EVALUATIONS).
    pub fn with_initial_points(mut self, initial_points: usize) -> Result<Self> {
        crate::limits::check_count(
            "initial_points",
            initial_points as u64,
            crate::limits::MAX_EVALUATIONS,
        )?;
        self.initial_design = self.initial_design.with_points(initial_points);
        Ok(self)
    }

    /// The initial design: how many points are evaluated before the acquisition function is used,
    /// and how they are placed (default one uniform point). A
    /// [`LatinHypercube`](InitialDesign::LatinHypercube) is drawn whole from the ask's RNG at the
    /// first initial ask and handed out in order (a design point that duplicates a told foreign point
    /// is skipped); [`Uniform`](InitialDesign::Uniform) points are drawn one per ask.
    ///
    /// ```
    /// # use bbk_core::bo::{BayesOptConfig, InitialDesign};
    /// let design = InitialDesign::LatinHypercube { points: 4 };
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().with_initial_design(design).unwrap();
    /// assert_eq!((config.initial_design(), config.initial_points()), (design, 4));
    /// ```
    ///
    /// # Errors
    /// As [`BayesOptConfig::with_initial_points`] for the number of points.
    pub fn with_initial_design(self, design: InitialDesign) -> Result<Self> {
        let mut config = self.with_initial_points(design.points())?;
        config.initial_design = design;
        Ok(config)
    }

    /// The acquisition function maximised over the box (default log-EI with ξ = 0; prefer it to
    /// [`Acquisition::ExpectedImprovement`], whose flat zero regions stall DIRECT).
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::acquisition::Acquisition;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(config.clone().with_acquisition(Acquisition::ExpectedImprovement { xi: -1.0 }).is_err());
    /// assert!(config.with_acquisition(Acquisition::probability_of_improvement(0.01).unwrap()).is_ok());
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a hand-built variant with a negative or non-finite parameter.
    pub fn with_acquisition(mut self, acquisition: Acquisition) -> Result<Self> {
        // An empty batch runs exactly the parameter check.
        acquisition.evaluate_batch(&[], &[], 0.0, &mut [])?;
        self.acquisition = acquisition;
        Ok(self)
    }

    /// All options of the inner DIRECT run (already validated by [`DirectOptions`]' setters).
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::direct::DirectOptions;
    /// let inner = DirectOptions::default().with_max_iterations(50).unwrap();
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().with_inner_optimizer(inner.clone());
    /// assert_eq!(config.inner_optimizer(), &inner);
    /// ```
    #[must_use]
    pub fn with_inner_optimizer(mut self, options: DirectOptions) -> Self {
        self.inner = options;
        self
    }

    /// DIRECT or DIRECT-L (default [`DirectVariant::LocallyBiased`]) for the inner optimisation.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::direct::DirectVariant;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().with_inner_variant(DirectVariant::Original);
    /// assert_eq!(config.inner_optimizer().variant(), DirectVariant::Original);
    /// ```
    #[must_use]
    pub fn with_inner_variant(mut self, variant: DirectVariant) -> Self {
        self.inner = self.inner.with_variant(variant);
        self
    }

    /// Acquisition evaluations per ask (≥ 1, default 2000).
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(config.clone().with_inner_budget(0).is_err());
    /// assert_eq!(config.with_inner_budget(300).unwrap().inner_optimizer().max_evaluations(), 300);
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for 0.
    pub fn with_inner_budget(mut self, evaluations: usize) -> Result<Self> {
        self.inner = self.inner.with_max_evaluations(evaluations)?;
        Ok(self)
    }

    /// DIRECT's volume tolerance for the inner optimisation, in `[0, 1]` (default 1e-16, scipy's
    /// `vol_tol`; 0 lets only the budget and the length tolerance stop it). The volume is relative to
    /// the searched box, so on a peaked acquisition the default can stop DIRECT-L long before its
    /// budget: in d dimensions the best rectangle's volume falls below 1e-16 after about 33/d
    /// divisions of each side.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(config.clone().with_inner_volume_tolerance(-1.0).is_err());
    /// assert!(config.with_inner_volume_tolerance(0.0).is_ok());
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] outside `[0, 1]` or NaN.
    pub fn with_inner_volume_tolerance(mut self, tolerance: f64) -> Result<Self> {
        self.inner = self.inner.with_volume_tolerance(tolerance)?;
        Ok(self)
    }

    /// The hyper-parameter policy (default [`HyperPolicy::default`]).
    ///
    /// ```
    /// # use bbk_core::bo::{BayesOptConfig, HyperPolicy};
    /// # use bbk_core::gp::FitOptions;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(HyperPolicy::refit_every(0, FitOptions::default()).is_err());
    /// let HyperPolicy::Refit { options, .. } = HyperPolicy::default() else { unreachable!() };
    /// let bad = HyperPolicy::Refit { every: 0, options, fresh_starts_every: 1, restart_factor: 2.0 };
    /// assert!(config.clone().with_hyperparameters(bad).is_err());
    /// assert!(config.with_hyperparameters(HyperPolicy::Fixed).is_ok());
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a hand-built [`HyperPolicy::Refit`] out of range.
    pub fn with_hyperparameters(mut self, policy: HyperPolicy) -> Result<Self> {
        policy.validate()?;
        self.hyper = policy;
        Ok(self)
    }

    /// Whether [`BayesOpt::tell`] accepts points other than the last asked one (default `false`: a
    /// different θ, or a tell without a pending ask, is an error, which catches mixed-up evaluations).
    /// Allow them to seed the optimiser with earlier evaluations or to evaluate points of your own.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().with_foreign_points(true);
    /// assert!(config.allows_foreign_points());
    /// ```
    #[must_use]
    pub fn with_foreign_points(mut self, allow: bool) -> Self {
        self.allow_foreign_points = allow;
        self
    }

    /// How close (per coordinate, relative to the box's width) a candidate may come to an evaluated point
    /// before [`BayesOpt::ask`] treats it as that point and will not return it (default
    /// [`DEFAULT_DUPLICATE_TOLERANCE`]; 0 excludes exact repeats only).
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert!(config.clone().with_duplicate_tolerance(-1e-9).is_err());
    /// assert!(config.clone().with_duplicate_tolerance(0.5).is_err());
    /// assert_eq!(config.with_duplicate_tolerance(0.0).unwrap().duplicate_tolerance(), 0.0);
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `0 ≤ tolerance ≤` [`MAX_DUPLICATE_TOLERANCE`].
    pub fn with_duplicate_tolerance(mut self, tolerance: f64) -> Result<Self> {
        if !(0.0..=MAX_DUPLICATE_TOLERANCE).contains(&tolerance) {
            return Err(Error::InvalidParameter {
                name: "duplicate_tolerance",
                value: tolerance,
                reason: "must lie in [0, 1e-2] (bo::MAX_DUPLICATE_TOLERANCE)",
            });
        }
        self.duplicate_tolerance = tolerance;
        Ok(self)
    }

    /// Maximise the acquisition inside a trust region around the best θ ([`TrustRegion`]; default
    /// `None`, the whole box).
    ///
    /// ```
    /// # use bbk_core::bo::{BayesOptConfig, TrustRegion};
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// let bad = TrustRegion { successes: 0, ..TrustRegion::default() };
    /// assert!(config.clone().with_trust_region(Some(bad)).is_err());
    /// let config = config.with_trust_region(Some(TrustRegion::default())).unwrap();
    /// assert_eq!(config.trust_region(), Some(TrustRegion::default()));
    /// ```
    ///
    /// # Errors
    /// [`TrustRegion::validate`]'s.
    pub fn with_trust_region(mut self, region: Option<TrustRegion>) -> Result<Self> {
        if let Some(region) = &region {
            region.validate()?;
        }
        self.trust_region = region;
        Ok(self)
    }

    /// The trust region, if any.
    pub fn trust_region(&self) -> Option<TrustRegion> {
        self.trust_region
    }

    /// The parameter box.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// assert_eq!(BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().bounds(), &[(0.0, 1.0)]);
    /// ```
    pub fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }

    /// Dimension of θ.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// assert_eq!(BayesOptConfig::new(vec![(0.0, 1.0); 3]).unwrap().dim(), 3);
    /// ```
    pub fn dim(&self) -> usize {
        self.bounds.len()
    }

    /// Number of initial points.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// assert_eq!(BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().initial_points(), 1);
    /// ```
    pub fn initial_points(&self) -> usize {
        self.initial_design.points()
    }

    /// The initial design ([`BayesOptConfig::with_initial_design`]).
    pub fn initial_design(&self) -> InitialDesign {
        self.initial_design
    }

    /// The acquisition function.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::acquisition::Acquisition;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert_eq!(config.acquisition(), Acquisition::LogExpectedImprovement { xi: 0.0 });
    /// ```
    pub fn acquisition(&self) -> Acquisition {
        self.acquisition
    }

    /// The inner DIRECT options.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// # use bbk_core::direct::DirectOptions;
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert_eq!(config.inner_optimizer(), &DirectOptions::default());
    /// ```
    pub fn inner_optimizer(&self) -> &DirectOptions {
        &self.inner
    }

    /// The hyper-parameter policy.
    ///
    /// ```
    /// # use bbk_core::bo::{BayesOptConfig, HyperPolicy};
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert_eq!(config.hyperparameters(), &HyperPolicy::default());
    /// ```
    pub fn hyperparameters(&self) -> &HyperPolicy {
        &self.hyper
    }

    /// Whether foreign points may be told.
    ///
    /// ```
    /// # use bbk_core::bo::BayesOptConfig;
    /// assert!(!BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap().allows_foreign_points());
    /// ```
    pub fn allows_foreign_points(&self) -> bool {
        self.allow_foreign_points
    }

    /// The distance below which a candidate counts as an evaluated point.
    ///
    /// ```
    /// # use bbk_core::bo::{BayesOptConfig, DEFAULT_DUPLICATE_TOLERANCE};
    /// let config = BayesOptConfig::new(vec![(0.0, 1.0)]).unwrap();
    /// assert_eq!(config.duplicate_tolerance(), DEFAULT_DUPLICATE_TOLERANCE);
    /// ```
    pub fn duplicate_tolerance(&self) -> f64 {
        self.duplicate_tolerance
    }

    /// Index of the first of `thetas` (row-major, this box's dimension) that `x` duplicates: every
    /// coordinate within [`BayesOptConfig::with_duplicate_tolerance`] times the box's width.
    pub(super) fn duplicate_in(&self, thetas: &[f64], x: &[f64]) -> Option<usize> {
        let tolerance = self.duplicate_tolerance;
        thetas.chunks_exact(self.dim()).position(|theta| {
            theta
                .iter()
                .zip(x)
                .zip(&self.bounds)
                .all(|((&t, &c), &(lo, hi))| (t - c).abs() <= tolerance * (hi - lo))
        })
    }
}
