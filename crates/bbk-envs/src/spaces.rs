//! Action and observation spaces, described as Gymnasium describes them.

use bbk_core::policy::ActionSpace as PolicyActionSpace;

use crate::error::EnvError;

/// `Discrete(n)`: the actions `0, 1, …, n − 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Discrete {
    /// Number of actions.
    pub n: usize,
}

impl Discrete {
    /// True when `action` is one of the space's actions.
    pub fn contains(&self, action: usize) -> bool {
        action < self.n
    }
}

/// `Box(low, high, dtype=float32)`: a box of float32 observations.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Lower bounds, one per component (may be `-f32::MAX` or `-∞` as in Gymnasium).
    pub low: Vec<f32>,
    /// Upper bounds, one per component.
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// Symmetric box `[-high, high]`.
    pub fn symmetric(high: &[f32]) -> Self {
        Self {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
        }
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.high.len()
    }

    /// True when every component of `observation` lies inside the box.
    pub fn contains(&self, observation: &[f32]) -> bool {
        observation.len() == self.dim()
            && observation
                .iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(o, (l, h))| l <= o && o <= h)
    }
}

/// An environment's action space, as Gymnasium has them: `Discrete(n)` or a `Box` of real vectors.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionSpace {
    /// The actions `0..n`.
    Discrete(Discrete),
    /// Real action vectors within a box (an environment clips to it, as Gymnasium's continuous
    /// environments do).
    Box(BoxSpace),
}

impl ActionSpace {
    /// `Discrete(n)`.
    pub const fn discrete(n: usize) -> Self {
        Self::Discrete(Discrete { n })
    }

    /// The number of actions of a discrete space, `None` for a box.
    pub fn num_discrete(&self) -> Option<usize> {
        match self {
            Self::Discrete(d) => Some(d.n),
            Self::Box(_) => None,
        }
    }

    /// The number of actions, for a method that needs discrete actions (tabular Q-learning, LSPI,
    /// the discrete policy families). Errors: [`EnvError::WrongActionKind`] for a box.
    pub fn require_discrete(&self, env: &'static str) -> Result<usize, EnvError> {
        self.num_discrete().ok_or(EnvError::WrongActionKind {
            env,
            expected: "discrete",
            got: "continuous",
        })
    }

    /// The space as a policy sees it (its kind and row width, no bounds).
    pub fn for_policy(&self) -> PolicyActionSpace {
        match self {
            Self::Discrete(d) => PolicyActionSpace::Discrete { n: d.n },
            Self::Box(b) => PolicyActionSpace::Continuous { dim: b.dim() },
        }
    }
}

impl From<Discrete> for ActionSpace {
    fn from(space: Discrete) -> Self {
        Self::Discrete(space)
    }
}

/// One action handed to [`Env::step`](crate::Env::step): an index for a discrete space, a real vector
/// for a box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action<'a> {
    /// One of `0..n`.
    Discrete(usize),
    /// A real vector of the box's dimension.
    Continuous(&'a [f64]),
}

impl From<usize> for Action<'_> {
    fn from(action: usize) -> Self {
        Self::Discrete(action)
    }
}

impl<'a> From<&'a [f64]> for Action<'a> {
    fn from(action: &'a [f64]) -> Self {
        Self::Continuous(action)
    }
}
