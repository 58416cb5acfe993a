//! The one error type of `bbk-core`.
//!
//! Every fallible public function returns [`Result`]. Each variant carries the evidence a user needs to
//! find the problem (which argument, which index, which value), in the manner of faer's
//! `NonPositivePivot { index }`.

/// Errors reported by `bbk-core`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A collection that must hold at least one element was empty.
    #[error("{what} is empty")]
    Empty {
        /// What was empty ("training inputs", "bounds", ...).
        what: &'static str,
    },

    /// Two things that must agree in size did not.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was being checked.
        what: &'static str,
        /// The size that was required.
        expected: usize,
        /// The size that was given.
        got: usize,
    },

    /// A value that must be finite was NaN or infinite.
    #[error("{what} has a non-finite value {value} at index {index}")]
    NonFinite {
        /// Which input held the value.
        what: &'static str,
        /// Flat index of the offending value.
        index: usize,
        /// The value itself.
        value: f64,
    },

    /// A box constraint was empty, inverted or not finite.
    #[error(
        "bounds of dimension {dim} are invalid: lower {lower} and upper {upper} must be finite with lower < upper"
    )]
    InvalidBounds {
        /// The dimension whose bounds are wrong.
        dim: usize,
        /// The lower bound given.
        lower: f64,
        /// The upper bound given.
        upper: f64,
    },

    /// A scalar parameter (hyper-parameter, option, budget) was out of its domain.
    #[error("parameter `{name}` = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The parameter's name as the user knows it.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The domain it must lie in.
        reason: &'static str,
    },

    /// The covariance matrix could not be factorised even after adding jitter.
    #[error(
        "covariance matrix of size {size} is not positive definite: Cholesky failed at pivot {pivot} \
         after {attempts} attempts, the last with jitter {jitter:e} (relative {relative_jitter:e} of the mean diagonal)"
    )]
    NotPositiveDefinite {
        /// Order of the matrix.
        size: usize,
        /// Index of the first non-positive pivot in the last attempt.
        pivot: usize,
        /// Number of factorisations tried.
        attempts: usize,
        /// Absolute jitter added to the diagonal in the last attempt.
        jitter: f64,
        /// The same jitter relative to the mean diagonal.
        relative_jitter: f64,
    },

    /// An objective handed to an optimiser returned something unusable.
    #[error("objective returned {value} at evaluation {evaluation}: {reason}")]
    BadObjectiveValue {
        /// Zero-based index of the evaluation.
        evaluation: usize,
        /// The value returned.
        value: f64,
        /// Why it cannot be used.
        reason: &'static str,
    },

    /// Hyper-parameter fitting found no start point with a finite marginal likelihood.
    #[error(
        "hyper-parameter fit failed: none of {starts} starts gave a finite log marginal likelihood"
    )]
    FitFailed {
        /// Number of start points tried.
        starts: usize,
    },

    /// An element of an input slice was finite but outside the function's domain (e.g. a negative
    /// standard deviation).
    #[error("{what} has an invalid value {value} at index {index}: {reason}")]
    OutOfDomain {
        /// Which input held the value.
        what: &'static str,
        /// Flat index of the offending value.
        index: usize,
        /// The value itself.
        value: f64,
        /// The domain it must lie in.
        reason: &'static str,
    },
    /// [`BayesOpt::tell`](crate::bo::BayesOpt::tell) got a θ that differs from the point the last
    /// [`BayesOpt::ask`](crate::bo::BayesOpt::ask) returned, and the configuration does not accept
    /// foreign points.
    #[error(
        "told point differs from the last asked point at coordinate {index}: asked {asked}, told {told} \
         (allow foreign points in the configuration to tell other points)"
    )]
    UnaskedPoint {
        /// First coordinate that differs.
        index: usize,
        /// The asked value of that coordinate.
        asked: f64,
        /// The told value of that coordinate.
        told: f64,
    },

    /// [`BayesOpt::tell`](crate::bo::BayesOpt::tell) was called with no point pending from
    /// [`BayesOpt::ask`](crate::bo::BayesOpt::ask), and the configuration does not accept foreign
    /// points.
    #[error(
        "tell without a pending ask: call ask first, or allow foreign points in the configuration"
    )]
    NothingAsked,

    /// A name (of a kernel, estimator, environment, hyper-parameter …) that is not one of the known ones.
    #[error("unknown {what} `{name}`; known: {known}")]
    UnknownName {
        /// What kind of thing was named.
        what: &'static str,
        /// The name given.
        name: String,
        /// The accepted names, comma-separated.
        known: String,
    },

    /// A saved search state (checkpoint) that cannot be restored: damaged, of another format or version,
    /// or inconsistent with itself.
    #[error("invalid checkpoint: {reason}")]
    InvalidCheckpoint {
        /// What is wrong with it.
        reason: String,
    },

    /// A hyper-parameter was addressed by a name the kernel does not have.
    #[error("unknown hyper-parameter `{name}`; the kernel's hyper-parameters are: {}", .known.join(", "))]
    UnknownHyperParameter {
        /// The name given.
        name: String,
        /// Every name the kernel has, in the order of
        /// [`Kernel::hyperparameters`](crate::kernel::Kernel::hyperparameters).
        known: Vec<String>,
    },

    /// The caller's interrupt check asked the computation to stop ([`crate::interrupt`]); the optimiser
    /// is as it was before the call.
    #[error("interrupted")]
    Interrupted,

    /// A count above its documented maximum ([`crate::limits`]).
    #[error("{what} = {value} exceeds the maximum {max} (bbk_core::limits)")]
    TooLarge {
        /// The count.
        what: &'static str,
        /// The value given.
        value: u64,
        /// Its maximum.
        max: u64,
    },

    /// Actions of one kind (discrete or continuous) were given where the other kind is needed.
    #[error("{got} actions were given to a policy with {expected} actions")]
    WrongActionKind {
        /// The kind the policy acts in: "discrete" or "continuous".
        expected: &'static str,
        /// The kind given.
        got: &'static str,
    },

    /// A preset adds the model-based prior mean, which simulates observations and so needs the
    /// policy's features as a [`FeatureMap`](crate::model::FeatureMap), and none was given.
    #[error(
        "preset `{preset}` adds the model-based prior mean, which simulates observations and needs the \
         policy's features as a feature map; give one, or use preset `model-free` (the same search \
         without the model)"
    )]
    PresetNeedsFeatures {
        /// The preset's name.
        preset: &'static str,
    },
}

impl Error {
    /// True for errors in what the caller passed (arguments, settings, files): a usage error, exit code 2
    /// in `bbk-cli` and `ValueError` in the wheel. False for numerical failures while running (a
    /// covariance that cannot be factorised, a hyper-parameter fit that finds nothing finite, an
    /// objective that returned garbage), which are exit code 1 and `RuntimeError`.
    ///
    /// ```
    /// use bbk_core::Error;
    /// assert!(Error::Empty { what: "parameter box" }.is_input_error());
    /// assert!(!Error::FitFailed { starts: 5 }.is_input_error());
    /// ```
    pub fn is_input_error(&self) -> bool {
        !matches!(
            self,
            Self::NotPositiveDefinite { .. }
                | Self::FitFailed { .. }
                | Self::BadObjectiveValue { .. }
                | Self::Interrupted
        )
    }
}

/// `Result` with [`Error`] as the default error type.
pub type Result<T, E = Error> = core::result::Result<T, E>;

/// Checks that every value is finite, naming the first that is not.
pub(crate) fn ensure_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: values[index],
        }),
    }
}

/// Checks that a scalar parameter is finite and strictly positive.
pub(crate) fn ensure_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Checks that a length is the one required, naming what was measured.
pub(crate) fn ensure_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::DimensionMismatch {
            what,
            expected,
            got,
        })
    }
}
