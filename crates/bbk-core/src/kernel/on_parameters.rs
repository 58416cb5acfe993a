//! A kernel on parameter vectors θ, applied to any training data that carries θ's.
//!
//! The vector kernels ([`SquaredExponential`](super::SquaredExponential), [`Matern52`](super::Matern52))
//! are written over [`Points`]. Training data of other kinds (the behaviour kernel's evaluated policies)
//! hold a θ per input as well; [`ParameterRows`] hands those out as [`Points`] without a copy, and
//! [`OnParameters`] runs the inner kernel's own batched code on them. So a kernel on θ and a kernel on
//! behaviour share one data type and can be summed or multiplied.

use std::marker::PhantomData;

use faer::MatMut;

use super::{BehaviorData, Dataset, HyperParameter, Kernel, Points};
use crate::error::Result;

/// Training data whose inputs each carry a parameter vector θ.
pub trait ParameterRows: Dataset {
    /// The θ of every input, one row each in input order (`len()` rows).
    fn parameter_rows(&self) -> &Points;
}

impl ParameterRows for Points {
    fn parameter_rows(&self) -> &Points {
        self
    }
}

impl ParameterRows for BehaviorData {
    /// The evaluated policies' θ's ([`BehaviorData::theta_points`]).
    fn parameter_rows(&self) -> &Points {
        self.theta_points()
    }
}

/// A kernel `K` on θ (over [`Points`]) acting on the θ's of training data `D`: `k(x_i, x_j) =
/// K(θ_i, θ_j)`, with candidate θ's as queries.
///
/// Every method hands the data's θ rows ([`ParameterRows::parameter_rows`], a borrow) to the inner
/// kernel's batched method, so the formulas, the checks and the hyper-parameters (names included) are
/// the inner kernel's.
///
/// ```
/// use bbk_core::kernel::{Kernel, OnParameters, Points, SquaredExponential};
///
/// let se = SquaredExponential::new(&[2.0])?;
/// let on_points: OnParameters<_, Points> = OnParameters::new(se.clone());
/// let x = Points::from_rows(&[[0.0], [1.0]])?;
/// let mut g = faer::Mat::<f64>::zeros(2, 2);
/// on_points.gram(&x, g.as_mut());
/// assert_eq!(g[(0, 1)], se.eval(&[0.0], &[1.0]));
/// assert_eq!(on_points.hyperparameters()[0].name, "rho[0]");
/// # Ok::<(), bbk_core::Error>(())
/// ```
pub struct OnParameters<K, D> {
    inner: K,
    /// `fn() -> D` so that the adaptor is `Send` and `Sync` whatever `D` is: it holds no `D`.
    _data: PhantomData<fn() -> D>,
}

impl<K, D> OnParameters<K, D> {
    /// `inner` applied to the θ's of data of type `D`.
    pub fn new(inner: K) -> Self {
        Self {
            inner,
            _data: PhantomData,
        }
    }

    /// The kernel on θ.
    pub fn inner(&self) -> &K {
        &self.inner
    }

    /// The kernel on θ, to change.
    pub fn inner_mut(&mut self) -> &mut K {
        &mut self.inner
    }

    /// The kernel on θ, taken out.
    pub fn into_inner(self) -> K {
        self.inner
    }
}

// Written out rather than derived: a derive would demand `D: Clone` and `D: Debug` for no reason.
impl<K: Clone, D> Clone for OnParameters<K, D> {
    fn clone(&self) -> Self {
        Self::new(self.inner.clone())
    }
}

impl<K: std::fmt::Debug, D> std::fmt::Debug for OnParameters<K, D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnParameters")
            .field("inner", &self.inner)
            .finish()
    }
}

impl<K, D> Kernel for OnParameters<K, D>
where
    K: Kernel<Data = Points, Query = Points>,
    D: ParameterRows,
{
    type Data = D;
    type Query = Points;

    fn query_len(&self, query: &Points) -> usize {
        self.inner.query_len(query)
    }
    fn check_data(&self, data: &D) -> Result<()> {
        self.inner.check_data(data.parameter_rows())
    }
    fn check_query(&self, query: &Points, data: &D) -> Result<()> {
        self.inner.check_query(query, data.parameter_rows())
    }
    fn gram(&self, data: &D, out: MatMut<'_, f64>) {
        self.inner.gram(data.parameter_rows(), out);
    }
    fn gram_row(&self, data: &D, i: usize, out: &mut [f64]) {
        self.inner.gram_row(data.parameter_rows(), i, out);
    }
    fn cross(&self, query: &Points, data: &D, out: MatMut<'_, f64>) {
        self.inner.cross(query, data.parameter_rows(), out);
    }
    fn query_diagonal(&self, query: &Points, out: &mut [f64]) {
        self.inner.query_diagonal(query, out);
    }
    fn gram_gradient_contractions(
        &self,
        data: &D,
        weights: faer::MatRef<'_, f64>,
        out: &mut [f64],
    ) -> bool {
        self.inner
            .gram_gradient_contractions(data.parameter_rows(), weights, out)
    }
    fn hyperparameters(&self) -> Vec<HyperParameter> {
        self.inner.hyperparameters()
    }
    fn set_log_hyperparameters(&mut self, log_values: &[f64]) -> Result<()> {
        self.inner.set_log_hyperparameters(log_values)
    }
    fn set_fixed(&mut self, index: usize, fixed: bool) -> Result<()> {
        self.inner.set_fixed(index, fixed)
    }
    fn set_log_bounds(&mut self, index: usize, lower: f64, upper: f64) -> Result<()> {
        self.inner.set_log_bounds(index, lower, upper)
    }
    fn label(&self) -> &'static str {
        self.inner.label()
    }
}
