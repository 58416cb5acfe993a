//! The error type of `bbk-envs`.

/// Errors reported by environments, the registry and rollouts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// `make` was given a name that is not registered.
    #[error("unknown environment `{name}`; known: {known}")]
    UnknownEnvironment {
        /// The name asked for.
        name: String,
        /// Every registered name, comma-separated.
        known: String,
    },

    /// An action outside the discrete action space.
    #[error("action {action} is outside the action space Discrete({actions}) of {env}")]
    InvalidAction {
        /// The environment.
        env: &'static str,
        /// The action given.
        action: usize,
        /// Number of actions.
        actions: usize,
    },

    /// An action of one kind (discrete or continuous) where the environment or the method needs the
    /// other.
    #[error("{env}: {got} actions were given where {expected} actions are needed")]
    WrongActionKind {
        /// The environment.
        env: &'static str,
        /// The kind needed: "discrete" or "continuous".
        expected: &'static str,
        /// The kind given.
        got: &'static str,
    },

    /// `step` before the first `reset`.
    #[error("{env}: step called before reset")]
    NotReset {
        /// The environment.
        env: &'static str,
    },

    /// `step` after the episode terminated or was truncated.
    #[error("{env}: the episode has ended (terminated or truncated); call reset")]
    EpisodeOver {
        /// The environment.
        env: &'static str,
    },

    /// The first `reset` needs a seed: bbk never draws entropy from the operating system.
    #[error("{env}: the first reset needs a seed (all randomness in bbk flows from a seed)")]
    MissingSeed {
        /// The environment.
        env: &'static str,
    },

    /// A state or parameter that must be finite was not.
    #[error("{what} has a non-finite value {value} at index {index}")]
    NonFinite {
        /// What held the value.
        what: &'static str,
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
    },

    /// Two sizes that must agree did not.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was checked.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Given size.
        got: usize,
    },

    /// An error from `bbk-core` (policies, parameters).
    #[error(transparent)]
    Core(#[from] bbk_core::Error),
}

/// `Result` with [`EnvError`].
pub type Result<T, E = EnvError> = core::result::Result<T, E>;

pub(crate) fn ensure_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(EnvError::NonFinite {
            what,
            index,
            value: values[index],
        }),
    }
}
