//! Actions as data: the action spaces a policy can act in, and stored actions as rows.
//!
//! Gymnasium's two action spaces that policy search meets are `Discrete(n)` (an index) and `Box(d)` (a
//! real vector). bbk stores the actions of a trajectory one row per step, row-major: a discrete action is
//! a row of one index (`usize`), a box action a row of d reals (`f64`). A policy family names its element
//! type ([`ActionElement`]); code that does not know the family (the session, checkpoints, the wheel)
//! passes rows as [`ActionRows`] (borrowed) or [`Actions`] (owned), which carry their kind.
//!
//! ```
//! use bbk_core::policy::{ActionRows, ActionSpace, Actions};
//!
//! let discrete = ActionSpace::discrete(3)?;
//! assert_eq!(discrete.row_width(), 1);
//! let pendulum = ActionSpace::continuous(1)?;
//! assert_eq!(pendulum.row_width(), 1);
//!
//! // Two steps of a 2-dimensional box action, row-major.
//! let rows = Actions::Continuous { dim: 2, values: vec![0.5, -1.0, 0.0, 2.0] };
//! assert_eq!(rows.as_rows().steps(), 2);
//! assert!(matches!(rows.as_rows(), ActionRows::Continuous { dim: 2, .. }));
//! # Ok::<(), bbk_core::Error>(())
//! ```

use crate::error::{Error, Result};

/// The set a policy's actions come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum ActionSpace {
    /// `n` ≥ 1 actions `0..n` (Gymnasium's `Discrete(n)`); an action is a row of one index.
    Discrete {
        /// Number of actions.
        n: usize,
    },
    /// Real vectors of `dim` ≥ 1 components (Gymnasium's `Box` of shape `(dim,)`); an action is a row of
    /// `dim` reals. Bounds, when an environment has them, belong to the environment (it clips), not to
    /// the policy's density.
    Continuous {
        /// Number of components.
        dim: usize,
    },
}

impl ActionSpace {
    /// `Discrete(n)`. Errors: [`Error::Empty`] for n = 0.
    pub fn discrete(n: usize) -> Result<Self> {
        if n == 0 {
            return Err(Error::Empty {
                what: "discrete action space",
            });
        }
        Ok(Self::Discrete { n })
    }

    /// `Box(dim)`. Errors: [`Error::Empty`] for dim = 0.
    pub fn continuous(dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(Error::Empty {
                what: "continuous action space",
            });
        }
        Ok(Self::Continuous { dim })
    }

    /// Values per stored action row: 1 for a discrete action, `dim` for a continuous one.
    pub fn row_width(&self) -> usize {
        match *self {
            Self::Discrete { .. } => 1,
            Self::Continuous { dim } => dim,
        }
    }

    /// The number of actions of a discrete space, `None` for a continuous one.
    pub fn num_discrete(&self) -> Option<usize> {
        match *self {
            Self::Discrete { n } => Some(n),
            Self::Continuous { .. } => None,
        }
    }
}

/// Stored actions of some steps, borrowed, with their kind: what the session and the front ends pass
/// without knowing the policy family.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionRows<'a> {
    /// One index per step.
    Discrete(&'a [usize]),
    /// `dim` reals per step, row-major.
    Continuous {
        /// Components per action.
        dim: usize,
        /// steps × dim values.
        values: &'a [f64],
    },
}

impl<'a> ActionRows<'a> {
    /// Number of steps (rows). A continuous buffer whose length is not a multiple of `dim` counts its
    /// whole rows; [`ActionElement::rows_of`] refuses it.
    pub fn steps(&self) -> usize {
        match *self {
            Self::Discrete(a) => a.len(),
            Self::Continuous { dim, values } => values.len().checked_div(dim).unwrap_or(0),
        }
    }

    /// The rows `start..end` (in steps).
    ///
    /// # Panics
    /// If the range is out of bounds, like slice indexing.
    pub fn slice(&self, start: usize, end: usize) -> ActionRows<'a> {
        match *self {
            Self::Discrete(a) => Self::Discrete(&a[start..end]),
            Self::Continuous { dim, values } => Self::Continuous {
                dim,
                values: &values[start * dim..end * dim],
            },
        }
    }

    /// An owned copy.
    pub fn to_owned_rows(&self) -> Actions {
        match *self {
            Self::Discrete(a) => Actions::Discrete(a.to_vec()),
            Self::Continuous { dim, values } => Actions::Continuous {
                dim,
                values: values.to_vec(),
            },
        }
    }
}

impl<'a> From<&'a [usize]> for ActionRows<'a> {
    fn from(actions: &'a [usize]) -> Self {
        Self::Discrete(actions)
    }
}

impl<'a, const N: usize> From<&'a [usize; N]> for ActionRows<'a> {
    fn from(actions: &'a [usize; N]) -> Self {
        Self::Discrete(actions)
    }
}

impl<'a> From<&'a Vec<usize>> for ActionRows<'a> {
    fn from(actions: &'a Vec<usize>) -> Self {
        Self::Discrete(actions)
    }
}

/// Stored actions, owned: [`ActionRows`] that can be kept and serialised.
///
/// Serialised untagged: discrete actions as a plain array of indices (the format checkpoints have always
/// had), continuous ones as `{"dim": d, "values": [...]}`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum Actions {
    /// One index per step.
    Discrete(Vec<usize>),
    /// `dim` reals per step, row-major.
    Continuous {
        /// Components per action.
        dim: usize,
        /// steps × dim values.
        values: Vec<f64>,
    },
}

impl Actions {
    /// The rows, borrowed.
    pub fn as_rows(&self) -> ActionRows<'_> {
        match self {
            Self::Discrete(a) => ActionRows::Discrete(a),
            Self::Continuous { dim, values } => ActionRows::Continuous { dim: *dim, values },
        }
    }
}

impl From<Vec<usize>> for Actions {
    fn from(actions: Vec<usize>) -> Self {
        Self::Discrete(actions)
    }
}

/// The element type of a policy family's stored action rows: `usize` (one per step) for discrete
/// actions, `f64` (`dim` per step) for continuous ones.
pub trait ActionElement: Copy + std::fmt::Debug + PartialEq + Send + Sync + 'static {
    /// The rows as a typed slice, if they are of this element's kind and hold no partial row (whether
    /// their width fits a policy is checked where the policy is known, by the number of values per step).
    /// Errors: [`Error::WrongActionKind`] for the other kind, [`Error::DimensionMismatch`] for a partial
    /// row.
    fn rows_of(rows: ActionRows<'_>) -> Result<&[Self]>;

    /// Typed rows of `width` values each, with their kind.
    fn as_rows(actions: &[Self], width: usize) -> ActionRows<'_>;
}

impl ActionElement for usize {
    fn rows_of(rows: ActionRows<'_>) -> Result<&[Self]> {
        match rows {
            ActionRows::Discrete(a) => Ok(a),
            ActionRows::Continuous { .. } => Err(Error::WrongActionKind {
                expected: "discrete",
                got: "continuous",
            }),
        }
    }

    fn as_rows(actions: &[Self], _width: usize) -> ActionRows<'_> {
        ActionRows::Discrete(actions)
    }
}

impl ActionElement for f64 {
    fn rows_of(rows: ActionRows<'_>) -> Result<&[Self]> {
        match rows {
            ActionRows::Continuous { dim, values } => {
                if dim == 0 {
                    return Err(Error::Empty {
                        what: "continuous action dimension",
                    });
                }
                if !values.len().is_multiple_of(dim) {
                    return Err(Error::DimensionMismatch {
                        what: "continuous actions (length must be a multiple of the action dimension)",
                        expected: values.len().div_ceil(dim) * dim,
                        got: values.len(),
                    });
                }
                Ok(values)
            }
            ActionRows::Discrete(_) => Err(Error::WrongActionKind {
                expected: "continuous",
                got: "discrete",
            }),
        }
    }

    fn as_rows(actions: &[Self], width: usize) -> ActionRows<'_> {
        ActionRows::Continuous {
            dim: width,
            values: actions,
        }
    }
}
