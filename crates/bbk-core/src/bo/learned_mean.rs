//! A prior mean of the returns learned from the evaluated episodes, which the GP's residual corrects:
//! the model-based prior mean of Wilson, Fern & Tadepalli's journal version (JMLR 2014), as the
//! optimiser sees it. [`crate::model::ModelMean`] is the one bbk has.
//!
//! With a learned mean `h`, [`BayesOpt`](super::BayesOpt) models the residual `y − h(θ)` with its GP
//! and a candidate's posterior mean is `h(θ)` plus the residual's; the variance is the residual's and
//! the incumbent of the acquisition is the best *return*. The residual of an evaluated θ takes `h`
//! without that evaluation's own episodes (leave one evaluation out), so that a model that has seen
//! the episodes does not predict them back and leave the GP nothing to learn. Every ask recomputes
//! those residuals, since each new evaluation changes the model.

use crate::error::Result;
use crate::model::EvaluationSteps;

/// A prior mean of the return learned from the evaluations' episodes.
pub trait LearnedMean: Send + std::fmt::Debug {
    /// Adds the steps of evaluation `index` (evaluations are numbered from 0 in the order told).
    ///
    /// # Errors
    /// Invalid steps (typed errors naming the problem); nothing changes on error.
    fn tell(&mut self, index: usize, steps: &EvaluationSteps<'_>) -> Result<()>;

    /// The steps told for evaluation `index` (a checkpoint stores them).
    fn steps(&self, index: usize) -> Option<EvaluationSteps<'_>>;

    /// Removes the last evaluation told again (the optimiser's tell failed after [`LearnedMean::tell`]).
    fn forget_last(&mut self);

    /// The prior mean of the return at every θ of `thetas` (row-major), without the episodes of
    /// evaluation `exclude`, into `out`.
    ///
    /// # Errors
    /// Lengths that do not fit, and the model's own errors.
    fn prior_means(&self, thetas: &[f64], exclude: Option<usize>, out: &mut [f64]) -> Result<()>;
}
