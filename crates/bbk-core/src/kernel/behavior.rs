//! The behaviour-based kernel of Wilson, Fern & Tadepalli (2011).
//!
//! Two policies are similar when they *behave* alike, whatever their parameters. The kernel is
//!
//! `K(θi, θj) = exp(−α · D(θi, θj))`,
//!
//! with D the symmetric Kullback–Leibler divergence between the trajectory distributions of the two
//! policies. For a trajectory ξ = (s₀, a₀, s₁, …) the environment's dynamics cancel in the likelihood
//! ratio: `log P(ξ|θi) / P(ξ|θj) = Σ_t [log π_θi(a_t|s_t) − log π_θj(a_t|s_t)]`, so D can be estimated
//! from stored trajectories and the policies alone.
//!
//! # Data and queries
//! [`BehaviorData`] holds the evaluated policies θ₁…θₙ with all their trajectories (a policy may have
//! E ≥ 1 of them). It caches `Σ_t log π_θj(a_t|s_t)` of every evaluated policy j over every stored
//! trajectory and the matrix of pairwise divergence estimates; [`Dataset::push`] extends both in O(n·T_new + S) policy
//! evaluations (S stored steps, T_new the new policy's steps), never recomputing old pairs. Queries are bare
//! parameter vectors ([`Points`]): a candidate θ has no trajectories of its own.
//!
//! The estimators, their numerics and the clipping are documented on [`BehaviorKernel`].
//!
//! ```
//! use bbk_core::gp::GpConfig;
//! use bbk_core::kernel::{BehaviorData, BehaviorKernel, Dataset, Estimator, EvaluatedPolicy, Points};
//! use bbk_core::policy::Policy;
//!
//! // A logistic policy over (bias, state); two evaluated policies with hand-made trajectories.
//! let policy = Policy::logistic(2)?;
//! let mut data = BehaviorData::new(policy, Estimator::Paper);
//! data.push(EvaluatedPolicy {
//!     theta: &[0.5, -1.0],
//!     features: &[1.0, 0.0, 1.0, 1.0, 1.0, -1.0], // 3 steps × 2 features
//!     actions: &[1, 0, 1],
//!     lengths: &[2, 1], // two trajectories
//! })?;
//! data.push(EvaluatedPolicy {
//!     theta: &[-0.5, 2.0],
//!     features: &[1.0, 1.0, 1.0, 0.5],
//!     actions: &[1, 1],
//!     lengths: &[2],
//! })?;
//! assert!(data.divergence(0, 1) > 0.0);
//!
//! let kernel = BehaviorKernel::new(0.5, Estimator::Paper)?;
//! let candidates = Points::from_rows(&[[0.5, -1.0], [3.0, 3.0]])?;
//! // A candidate equal to an evaluated policy is at divergence exactly 0 from it (w = 1).
//! let mut d = faer::Mat::<f64>::zeros(2, 2);
//! kernel.candidate_divergences(&candidates, &data, d.as_mut())?;
//! assert_eq!(d[(0, 0)], 0.0);
//! assert!(d[(1, 0)] > 0.0);
//!
//! let gp = GpConfig::new(kernel).with_noise_variance(1e-6)?.fit(data, &[1.0, 3.0])?;
//! let p = gp.predict(&candidates)?;
//! assert!(p.mean.iter().all(|m| m.is_finite()));
//! # Ok::<(), bbk_core::Error>(())
//! ```

use std::ops::Range;

use faer::MatMut;
use rayon::prelude::*;

use super::{ClippedEstimates, Dataset, HyperParameter, Kernel, Points, validate_log_bounds};
use crate::error::{Error, Result, ensure_finite, ensure_len, ensure_positive};
use crate::policy::Policy;
use crate::policy::columns::{
    StepColumns, append_signed_logits, binary_block_kl, binary_block_sum,
};

/// Moved to [`crate::linalg`]; re-exported here (and as `kernel::repair_psd`) for existing callers.
pub use crate::linalg::repair_psd;

#[cfg(test)]
mod tests;

/// How the divergence between two policies is estimated from stored trajectories; see the
/// documentation of [`BehaviorKernel`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Estimator {
    /// Monte Carlo over the trajectories of both policies (evaluated pairs), importance sampling over the
    /// evaluated policy's trajectories (candidates), as in the paper.
    #[default]
    Paper,
    /// As [`Estimator::Paper`] with each trajectory's log ratio divided by its length.
    PerStep,
    /// The exact symmetric KL between the action distributions at each visited state, summed along the
    /// trajectory and averaged over trajectories.
    ExactKl,
}

/// One evaluated policy handed to [`Dataset::push`] of [`BehaviorData`]: its parameters and the
/// trajectories it produced.
#[derive(Debug, Clone, Copy)]
pub struct EvaluatedPolicy<'a> {
    /// The policy's parameters θ (length [`Policy::num_parameters`]).
    pub theta: &'a [f64],
    /// Row-major features of every step of every trajectory, steps × k, trajectories one after another.
    pub features: &'a [f64],
    /// The action taken at each step.
    pub actions: &'a [usize],
    /// Length of each trajectory (each ≥ 1); they add up to the number of steps. At least one.
    pub lengths: &'a [usize],
}

/// The training set of the behaviour kernel: evaluated policies, all their trajectories, and the caches
/// that make appends cheap.
///
/// Memory: θ's, S stored steps (row-major features and actions, plus signed feature columns for the
/// logistic families, c·k·S values for c binary choices), the per-trajectory log-probability sums of every
/// evaluated policy over every stored trajectory (n × total trajectories), S × A all-action
/// log-probabilities for [`Estimator::ExactKl`] with the softmax policy (S × c signed logits of the
/// producing policy with a logistic family), and the n(n + 1)/2 divergences. With a fixed number of
/// trajectories per policy the sums and divergences grow like n², the steps like n.
#[derive(Debug, Clone, PartialEq)]
pub struct BehaviorData {
    policy: Policy,
    estimator: Estimator,
    /// Evaluated θ's, one row each (n × p): kept as [`Points`] so that a kernel on θ can read them
    /// without a copy ([`super::ParameterRows`]).
    thetas: Points,
    /// Stored steps, row-major S × k.
    features: Vec<f64>,
    actions: Vec<usize>,
    /// Length of every stored trajectory.
    lengths: Vec<usize>,
    /// `traj_offsets[j]..traj_offsets[j + 1]` are the trajectories of policy j (n + 1 entries).
    traj_offsets: Vec<usize>,
    /// `step_offsets[j]..step_offsets[j + 1]` are the steps of policy j (n + 1 entries).
    step_offsets: Vec<usize>,
    /// The stored steps again, column by column, for the hot loop (logistic families only).
    columns: StepColumns,
    /// `sums[j][τ]` = Σ over trajectory τ of log π_θj, by `trajectory_sums`.
    sums: Vec<Vec<f64>>,
    /// [`Estimator::ExactKl`] with the softmax policy only: `own[t·A + a] = log π_owner(a | s_t)` under
    /// the policy that produced step t (S × A); empty otherwise.
    own: Vec<f64>,
    /// [`Estimator::ExactKl`] with a logistic family only: `owner_logits[f][t]` = the signed logit of
    /// choice f at step t under the policy that produced step t (one column per choice); empty otherwise.
    owner_logits: Vec<Vec<f64>>,
    /// Clipped divergence estimates, packed lower triangle: row i holds `D(i, 0..=i)`.
    divergence: Vec<f64>,
    /// Number of clipped estimates in each row.
    clipped: Vec<usize>,
}

impl BehaviorData {
    /// An empty training set for policies of shape `policy`, with divergences estimated by `estimator`
    /// (the [`BehaviorKernel`] using it must have the same estimator).
    pub fn new(policy: Policy, estimator: Estimator) -> Self {
        Self {
            policy,
            estimator,
            thetas: Points::with_validated_dim(policy.num_parameters()),
            features: Vec::new(),
            actions: Vec::new(),
            lengths: Vec::new(),
            traj_offsets: vec![0],
            step_offsets: vec![0],
            columns: StepColumns::new(policy),
            sums: Vec::new(),
            own: Vec::new(),
            owner_logits: match (estimator, policy.binary_factors()) {
                (Estimator::ExactKl, Some(choices)) => vec![Vec::new(); choices],
                _ => Vec::new(),
            },
            divergence: Vec::new(),
            clipped: Vec::new(),
        }
    }

    /// The policy shape.
    pub fn policy(&self) -> Policy {
        self.policy
    }

    /// The estimator the cached divergences were computed with.
    pub fn estimator(&self) -> Estimator {
        self.estimator
    }

    /// Number of evaluated policies n.
    pub fn len(&self) -> usize {
        self.sums.len()
    }

    /// True when no policy has been evaluated.
    pub fn is_empty(&self) -> bool {
        self.sums.is_empty()
    }

    /// Parameters θj of evaluated policy j.
    ///
    /// # Panics
    /// If `j >= len()`, like slice indexing.
    pub fn theta(&self, j: usize) -> &[f64] {
        self.thetas.row(j)
    }

    /// All evaluated θ's, row-major n × p.
    pub fn thetas(&self) -> &[f64] {
        self.thetas.as_flat()
    }

    /// All evaluated θ's as points of dimension p, one per evaluated policy.
    pub fn theta_points(&self) -> &Points {
        &self.thetas
    }

    /// All stored features, row-major S × k.
    pub fn features(&self) -> &[f64] {
        &self.features
    }

    /// All stored actions (S).
    pub fn actions(&self) -> &[usize] {
        &self.actions
    }

    /// Lengths of all stored trajectories.
    pub fn lengths(&self) -> &[usize] {
        &self.lengths
    }

    /// Number of stored steps S.
    pub fn num_steps(&self) -> usize {
        self.actions.len()
    }

    /// Indices (into [`lengths`](Self::lengths)) of the trajectories of policy j.
    ///
    /// # Panics
    /// If `j >= len()`.
    pub fn trajectories_of(&self, j: usize) -> Range<usize> {
        self.traj_offsets[j]..self.traj_offsets[j + 1]
    }

    /// Step indices of the trajectories of policy j.
    ///
    /// # Panics
    /// If `j >= len()`.
    pub fn steps_of(&self, j: usize) -> Range<usize> {
        self.step_offsets[j]..self.step_offsets[j + 1]
    }

    /// The cache `Σ_t log π_θj(a_t | s_t)` over each stored trajectory (one entry per trajectory of every
    /// evaluated policy, in storage order): all the kernel needs of policy j's log-probabilities.
    ///
    /// # Panics
    /// If `j >= len()`.
    pub fn trajectory_log_probs(&self, j: usize) -> &[f64] {
        &self.sums[j]
    }

    /// Whether the exact KL is computed from the column store and the owners' logits (a logistic family)
    /// rather than from all-action log-probabilities (the softmax policy).
    fn exact_from_columns(&self) -> bool {
        !self.owner_logits.is_empty()
    }

    /// The stored steps, for the per-block sums.
    fn steps(&self) -> StepsView<'_> {
        StepsView {
            features: &self.features,
            actions: &self.actions,
            columns: &self.columns,
        }
    }

    /// The cached divergence estimate between evaluated policies i and j, after clipping at zero
    /// (0 on the diagonal, possibly +∞, never NaN).
    ///
    /// # Panics
    /// If `i` or `j` is `>= len()`.
    pub fn divergence(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        assert!(i < self.len(), "policy index {i} out of range");
        self.divergence[i * (i + 1) / 2 + j]
    }

    /// The raw (unclipped) estimate between evaluated policies i and j, recomputed from the caches.
    /// Symmetric in i and j bit for bit; may be negative for [`Estimator::Paper`] and
    /// [`Estimator::PerStep`].
    ///
    /// # Panics
    /// If `i` or `j` is `>= len()`.
    pub fn estimate_pair(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        assert!(i < self.len(), "policy index {i} out of range");
        if i == j {
            return 0.0;
        }
        match self.estimator {
            Estimator::Paper => self.monte_carlo_pair(i, j, false),
            Estimator::PerStep => self.monte_carlo_pair(i, j, true),
            Estimator::ExactKl => self.exact_pair(i, j),
        }
    }

    /// Number of evaluated-pair estimates that were negative and clipped to zero.
    pub fn clipped_count(&self) -> usize {
        self.clipped.iter().sum()
    }

    /// Number of evaluated pairs i > j, i.e. n(n − 1)/2.
    pub fn pair_count(&self) -> usize {
        let n = self.len();
        n * n.saturating_sub(1) / 2
    }

    /// Validates a new policy; returns its number of steps.
    fn validate(&self, item: &EvaluatedPolicy<'_>) -> Result<usize> {
        let policy = self.policy;
        ensure_len(
            "policy parameters θ",
            policy.num_parameters(),
            item.theta.len(),
        )?;
        ensure_finite("policy parameters θ", item.theta)?;
        let k = policy.feature_dim();
        if !item.features.len().is_multiple_of(k) {
            return Err(Error::DimensionMismatch {
                what: "trajectory features (length must be a multiple of the feature dimension)",
                expected: item.features.len().div_ceil(k) * k,
                got: item.features.len(),
            });
        }
        let steps = item.features.len() / k;
        ensure_len(
            "trajectory actions (one per step)",
            steps,
            item.actions.len(),
        )?;
        ensure_finite("trajectory features", item.features)?;
        let a = policy.num_actions();
        if let Some(index) = item.actions.iter().position(|&x| x >= a) {
            return Err(Error::OutOfDomain {
                what: "trajectory actions",
                index,
                value: item.actions[index] as f64,
                reason: "an action must be below the policy's number of actions",
            });
        }
        if item.lengths.is_empty() {
            return Err(Error::Empty {
                what: "trajectories of an evaluated policy",
            });
        }
        if let Some(index) = item.lengths.iter().position(|&l| l == 0) {
            return Err(Error::OutOfDomain {
                what: "trajectory lengths",
                index,
                value: 0.0,
                reason: "a trajectory needs at least one step",
            });
        }
        crate::policy::check_lengths(item.lengths, steps)?;
        Ok(steps)
    }

    /// All-action log-probabilities of θ at stored or new steps, row-major steps × A.
    fn all_action_log_probs(
        &self,
        theta: &[f64],
        features: &[f64],
        out: &mut Vec<f64>,
    ) -> Result<()> {
        let k = self.policy.feature_dim();
        let a = self.policy.num_actions();
        out.clear();
        for x in features.chunks_exact(k) {
            for action in 0..a {
                out.push(self.policy.log_prob(theta, x, action)?);
            }
        }
        Ok(())
    }

    /// Per-trajectory sums of the exact step divergences between θ and the producing policies over the
    /// stored trajectories `trajectories` (starting at stored step `first_step`) into `out`; logistic
    /// families with [`Estimator::ExactKl`] only. Sequential; computed block by block exactly as the
    /// candidates' tiles are, so both give the same bits.
    fn trajectory_divergences(
        &self,
        theta: &[f64],
        first_step: usize,
        trajectories: Range<usize>,
        out: &mut Vec<f64>,
    ) {
        debug_assert!(self.exact_from_columns());
        out.clear();
        pulp::Arch::new().dispatch(TrajectorySums {
            policy: self.policy,
            thetas: theta,
            steps: self.steps(),
            quantity: Quantity::ExactKl(&self.owner_logits),
            first_step,
            lengths: &self.lengths[trajectories],
            buf: &mut [0.0; SUM_BLOCK],
            out: Sink::Append(out),
        });
    }

    /// Monte Carlo estimate between evaluated i and j (from the per-trajectory sums).
    fn monte_carlo_pair(&self, i: usize, j: usize, per_step: bool) -> f64 {
        let half = |a: usize, b: usize| {
            let range = self.trajectories_of(a);
            let count = range.len() as f64;
            let mut total = 0.0;
            for tau in range {
                let ratio = self.sums[a][tau] - self.sums[b][tau];
                total += if per_step {
                    ratio / self.lengths[tau] as f64
                } else {
                    ratio
                };
            }
            total / count
        };
        half(i, j) + half(j, i)
    }

    /// Exact-KL estimate between evaluated i and j.
    fn exact_pair(&self, i: usize, j: usize) -> f64 {
        if self.exact_from_columns() {
            // Mean over the trajectories of `owner` of the per-trajectory sums of the step divergences
            // between `partner` and `owner`.
            let mut sums = Vec::new();
            let mut half = |owner: usize, partner: usize| {
                let range = self.trajectories_of(owner);
                let count = range.len() as f64;
                self.trajectory_divergences(
                    self.theta(partner),
                    self.step_offsets[owner],
                    range,
                    &mut sums,
                );
                sums.iter().sum::<f64>() / count
            };
            return 0.5 * (half(i, j) + half(j, i));
        }
        let a = self.policy.num_actions();
        let k = self.policy.feature_dim();
        let mut other = Vec::new();
        // Mean over the trajectories of `owner` of Σ_t k(s_t), the other policy evaluated on the fly.
        let half = |owner: usize, partner: usize, other: &mut Vec<f64>| {
            let steps = self.steps_of(owner);
            self.all_action_log_probs(
                self.theta(partner),
                &self.features[steps.start * k..steps.end * k],
                other,
            )
            .expect("stored steps and θ were validated on push");
            let own = &self.own[steps.start * a..steps.end * a];
            let per_step =
                |t: usize| symmetric_kl(&own[t * a..(t + 1) * a], &other[t * a..(t + 1) * a]);
            let range = self.trajectories_of(owner);
            let count = range.len() as f64;
            let (mut total, mut t) = (0.0, 0);
            for tau in range {
                let mut sum = 0.0;
                for _ in 0..self.lengths[tau] {
                    sum += per_step(t);
                    t += 1;
                }
                total += sum;
            }
            total / count
        };
        let hi = half(i, j, &mut other);
        let hj = half(j, i, &mut other);
        0.5 * (hi + hj)
    }
}

/// `Σ_a (p_a − q_a)(log p_a − log q_a)` from log-probabilities, each term evaluated as
/// `e^max(lp, lq) · (−expm1(−|d|)) · |d|` with `d = lp − lq` (non-negative, accurate when p ≈ q).
/// A term is +∞ when exactly one of the two log-probabilities is −∞, 0 when both are.
fn symmetric_kl(lp: &[f64], lq: &[f64]) -> f64 {
    let mut total = 0.0;
    for (&p, &q) in lp.iter().zip(lq) {
        let d = p - q;
        if d.is_nan() {
            // Both −∞: the action is impossible under both policies.
            continue;
        }
        if d.is_infinite() {
            return f64::INFINITY;
        }
        let d = d.abs();
        total += libm::exp(p.max(q)) * -libm::expm1(-d) * d;
    }
    total
}

/// The importance-sampling estimate between a candidate and evaluated policy j: the mean over j's
/// trajectories τ of `importance_term(log w)`, `log w = candidate_sum(τ) − sums[j][τ]` (divided by the
/// trajectory's length for [`Estimator::PerStep`]).
#[inline]
fn importance_estimate(
    data: &BehaviorData,
    j: usize,
    per_step: bool,
    candidate_sum: impl Fn(usize) -> f64,
) -> f64 {
    let range = data.trajectories_of(j);
    let count = range.len() as f64;
    let mut total = 0.0;
    for tau in range {
        let mut log_w = candidate_sum(tau) - data.sums[j][tau];
        if per_step {
            log_w /= data.lengths[tau] as f64;
        }
        total += importance_term(log_w);
    }
    total / count
}

/// The importance-sampling term `(w − 1) · log w = expm1(log w) · log w`: ≥ 0, +∞ on overflow or for
/// `log w = ±∞`, never NaN.
#[inline]
fn importance_term(log_w: f64) -> f64 {
    libm::expm1(log_w) * log_w
}

/// Validated steps as the per-block sums read them: row-major features and actions, and (logistic
/// families) the same steps column by column; step 0 of each is the same step.
#[derive(Clone, Copy)]
struct StepsView<'a> {
    features: &'a [f64],
    actions: &'a [usize],
    columns: &'a StepColumns,
}

impl StepsView<'_> {
    /// Σ log π_θ over the steps `start..end` (θ validated): from the columns for the logistic families,
    /// by `Policy::block_log_prob_sum` for the softmax policy (`buf` is scratch of at least `end − start`).
    /// A pure function of θ and the steps' values. Inlined so that it runs with the target features of
    /// the caller's `pulp` dispatch.
    #[inline(always)]
    fn block_sum(
        &self,
        policy: Policy,
        theta: &[f64],
        start: usize,
        end: usize,
        buf: &mut [f64],
    ) -> f64 {
        let k = policy.feature_dim();
        let rows = &self.features[start * k..end * k];
        if self.columns.is_active() {
            binary_block_sum(
                policy,
                theta,
                self.columns,
                (rows, &self.actions[start..end]),
                start,
                end,
                buf,
            )
        } else {
            policy.block_log_prob_sum(
                theta,
                rows,
                &self.actions[start..end],
                &mut buf[..end - start],
            )
        }
    }
}

impl StepsView<'_> {
    /// Σ of the exact step divergences between θ and the producing policies (signed logits `owner`) over
    /// the steps `start..end`; logistic families only. Inlined like [`StepsView::block_sum`].
    #[inline(always)]
    fn block_exact_kl(
        &self,
        policy: Policy,
        theta: &[f64],
        owner: &[Vec<f64>],
        start: usize,
        end: usize,
        buf: &mut [f64],
    ) -> f64 {
        let k = policy.feature_dim();
        binary_block_kl(
            policy,
            theta,
            self.columns,
            owner,
            (
                &self.features[start * k..end * k],
                &self.actions[start..end],
            ),
            (start, end),
            buf,
        )
    }
}

/// Per-trajectory sums of log π_θ over validated steps: each trajectory in blocks of [`SUM_BLOCK`] steps
/// from its start, each block by [`StepsView::block_sum`], the block sums added in order. Every
/// per-trajectory sum of the kernel (the cache and the candidates) is computed this way, so a candidate
/// equal to an evaluated policy reproduces that policy's sums bit for bit.
fn trajectory_sums(
    policy: Policy,
    theta: &[f64],
    steps: StepsView<'_>,
    lengths: &[usize],
    out: &mut Vec<f64>,
) {
    out.clear();
    pulp::Arch::new().dispatch(TrajectorySums {
        policy,
        thetas: theta,
        steps,
        quantity: Quantity::LogProb,
        first_step: 0,
        lengths,
        buf: &mut [0.0; SUM_BLOCK],
        out: Sink::Append(out),
    });
}

/// What [`TrajectorySums`] sums over each trajectory.
#[derive(Clone, Copy)]
enum Quantity<'a> {
    /// log π_θ(a_t | s_t).
    LogProb,
    /// The exact symmetric KL divergence between the action distributions of θ and of the producing
    /// policy at s_t, from the producing policies' signed logits (logistic families only).
    ExactKl(&'a [Vec<f64>]),
}

/// Where [`TrajectorySums`] writes: appended to a vector (one θ), or `out[c·trajectories + τ]` for
/// candidate c of a chunk.
enum Sink<'a> {
    Append(&'a mut Vec<f64>),
    Strided(&'a mut [f64]),
}

/// The per-trajectory sums of up to [`CANDIDATE_CHUNK`] θ's (row-major in `thetas`), each block of
/// stored steps read by every θ while it is in L1. A `pulp` operation rather than a closure: closures are
/// not inlined into the dispatched function, this `with_simd` is, with everything it calls, so that the
/// block sums are compiled for the CPU's widest SIMD.
struct TrajectorySums<'a> {
    policy: Policy,
    thetas: &'a [f64],
    steps: StepsView<'a>,
    quantity: Quantity<'a>,
    /// The stored step where the first trajectory of `lengths` starts.
    first_step: usize,
    lengths: &'a [usize],
    buf: &'a mut [f64],
    out: Sink<'a>,
}

impl pulp::WithSimd for TrajectorySums<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            policy,
            thetas,
            steps,
            quantity,
            first_step,
            lengths,
            buf,
            mut out,
        } = self;
        let p = policy.num_parameters();
        let count = thetas.len() / p;
        debug_assert!((1..=CANDIDATE_CHUNK).contains(&count));
        let trajectories = lengths.len();
        let mut start = first_step;
        for (tau, &len) in lengths.iter().enumerate() {
            let mut totals = [0.0f64; CANDIDATE_CHUNK];
            for block in (start..start + len).step_by(SUM_BLOCK) {
                let end = (block + SUM_BLOCK).min(start + len);
                for (theta, total) in thetas.chunks_exact(p).zip(&mut totals) {
                    *total += match quantity {
                        Quantity::LogProb => steps.block_sum(policy, theta, block, end, buf),
                        Quantity::ExactKl(owner) => {
                            steps.block_exact_kl(policy, theta, owner, block, end, buf)
                        }
                    };
                }
            }
            match &mut out {
                Sink::Append(v) => v.push(totals[0]),
                Sink::Strided(v) => {
                    for (c, total) in totals[..count].iter().enumerate() {
                        v[c * trajectories + tau] = *total;
                    }
                }
            }
            start += len;
        }
    }
}

/// Candidates per parallel task: they share each block of stored steps while it is in L1.
const CANDIDATE_CHUNK: usize = 4;

/// Stored steps per parallel task of the candidates' trajectory sums (rounded up to whole trajectories).
const SEGMENT_STEPS: usize = 8192;

/// Stored steps per block of the per-trajectory sums.
const SUM_BLOCK: usize = 256;
// The column block sums keep one product of factors in [1, 2] per block (see `binary_block_sum`).
const _: () = assert!(SUM_BLOCK < 1024);

impl Dataset for BehaviorData {
    type Item<'a> = EvaluatedPolicy<'a>;

    fn len(&self) -> usize {
        BehaviorData::len(self)
    }

    /// Validates the new policy and its trajectories, then extends the caches and the divergence matrix.
    ///
    /// Errors (the data are unchanged on error): [`Error::DimensionMismatch`] for θ, features, actions or
    /// lengths that do not fit the policy or each other; [`Error::NonFinite`] for a non-finite θ or
    /// feature; [`Error::OutOfDomain`] for an action outside the action space, a zero trajectory length, or
    /// a trajectory whose log-probability under its own policy is not finite; [`Error::Empty`] for no
    /// trajectory.
    fn push(&mut self, item: EvaluatedPolicy<'_>) -> Result<()> {
        let new_steps = self.validate(&item)?;
        let n = self.len();
        let a = self.policy.num_actions();

        // The new steps alone, laid out as the store lays them out, so that every sum over them below is
        // the one a candidate computes later over the store (the same blocks, the same bits).
        let mut new_columns = StepColumns::new(self.policy);
        new_columns.extend(item.features, item.actions);
        let new_view = StepsView {
            features: item.features,
            actions: item.actions,
            columns: &new_columns,
        };
        // The new policy on its own steps, which must have a finite log-probability.
        let mut own_sums = Vec::new();
        trajectory_sums(
            self.policy,
            item.theta,
            new_view,
            item.lengths,
            &mut own_sums,
        );
        if let Some(index) = own_sums.iter().position(|s| !s.is_finite()) {
            return Err(Error::OutOfDomain {
                what: "trajectory log-probability under its own policy",
                index,
                value: own_sums[index],
                reason: "every stored trajectory must have a finite log-probability under the policy that produced it",
            });
        }
        let mut own_all = Vec::new();
        if self.estimator == Estimator::ExactKl && !self.exact_from_columns() {
            self.all_action_log_probs(item.theta, item.features, &mut own_all)?;
        }

        // Nothing below can fail: commit.
        let old_trajectories = self.lengths.len();
        self.thetas.push_validated(item.theta);
        // Every old policy on the new steps only: O(n·T_new).
        let mut segment = Vec::new();
        for j in 0..n {
            trajectory_sums(
                self.policy,
                self.thetas.row(j),
                new_view,
                item.lengths,
                &mut segment,
            );
            self.sums[j].extend_from_slice(&segment);
        }
        self.features.extend_from_slice(item.features);
        self.actions.extend_from_slice(item.actions);
        self.columns.extend(item.features, item.actions);
        if self.exact_from_columns() {
            let old_steps = self.actions.len() - new_steps;
            append_signed_logits(
                self.policy,
                item.theta,
                &self.columns,
                (item.features, item.actions),
                (old_steps, self.actions.len()),
                &mut [0.0; SUM_BLOCK],
                &mut self.owner_logits,
            );
        }
        self.lengths.extend_from_slice(item.lengths);
        self.traj_offsets.push(self.lengths.len());
        self.step_offsets.push(self.actions.len());
        // The new policy on every stored step: O(S).
        let mut new_sums = Vec::new();
        trajectory_sums(
            self.policy,
            item.theta,
            self.steps(),
            &self.lengths,
            &mut new_sums,
        );
        debug_assert_eq!(new_sums.len(), old_trajectories + item.lengths.len());
        debug_assert_eq!(new_sums[old_trajectories..], own_sums[..]);
        self.sums.push(new_sums);
        debug_assert_eq!(
            own_all.len(),
            if self.estimator == Estimator::ExactKl && !self.exact_from_columns() {
                new_steps * a
            } else {
                0
            }
        );
        self.own.extend_from_slice(&own_all);

        // The new row of the divergence matrix: O(S + n·T_new) (times A for the exact KL).
        let mut clipped = 0;
        for j in 0..n {
            let raw = self.estimate_pair(n, j);
            if raw < 0.0 {
                clipped += 1;
            }
            self.divergence.push(raw.max(0.0));
        }
        self.divergence.push(0.0);
        self.clipped.push(clipped);
        Ok(())
    }

    fn truncate(&mut self, len: usize) {
        if len >= self.len() {
            return;
        }
        let steps = self.step_offsets[len];
        let trajectories = self.traj_offsets[len];
        let k = self.policy.feature_dim();
        Dataset::truncate(&mut self.thetas, len);
        self.features.truncate(steps * k);
        self.actions.truncate(steps);
        self.lengths.truncate(trajectories);
        self.traj_offsets.truncate(len + 1);
        self.step_offsets.truncate(len + 1);
        self.columns.truncate(steps);
        self.sums.truncate(len);
        for row in &mut self.sums {
            row.truncate(trajectories);
        }
        if self.estimator == Estimator::ExactKl {
            self.own.truncate(steps * self.policy.num_actions());
        }
        for column in &mut self.owner_logits {
            column.truncate(steps);
        }
        self.divergence.truncate(len * (len + 1) / 2);
        self.clipped.truncate(len);
    }

    /// [`BehaviorData::clipped_count`] out of [`BehaviorData::pair_count`], for every estimator (the
    /// exact-KL one never clips, so its count stays 0).
    fn clipped_estimates(&self) -> Option<ClippedEstimates> {
        Some(ClippedEstimates {
            clipped: self.clipped_count(),
            pairs: self.pair_count(),
        })
    }
}

/// The behaviour-based kernel `K(θi, θj) = exp(−α · D(θi, θj))` over [`BehaviorData`], queried with
/// candidate parameter vectors ([`Points`]), D the symmetric KL divergence between the trajectory
/// distributions of the two policies, estimated from stored trajectories (the dynamics cancel in the
/// likelihood ratio).
///
/// # Estimators ([`Estimator`])
/// Write `L_ij(ξ) = log P(ξ|θi) − log P(ξ|θj)` and ξi for the trajectories of policy i.
///
/// * [`Estimator::Paper`] — between evaluated policies (plain Monte Carlo):
///   `D̂ = mean_{ξ∈ξi} L_ij(ξ) + mean_{ξ∈ξj} L_ji(ξ)`.
///   Between a candidate θ and an evaluated θj (importance sampling over ξj with
///   `w = P(ξ|θ)/P(ξ|θj)`): `D̂ = mean_{ξ∈ξj} (w − 1) · log w`, evaluated as `expm1(log w) · log w`
///   with `log w = L_θj(ξ)`.
/// * [`Estimator::PerStep`] — the same, with every trajectory's log ratio divided by its length (a
///   divergence per step, insensitive to episode length).
/// * [`Estimator::ExactKl`] — the sampled log ratio at each visited state is replaced by the exact
///   symmetric KL between the two action distributions there,
///   `k_ij(s) = Σ_a (π_i(a|s) − π_j(a|s)) (log π_i(a|s) − log π_j(a|s))`. Between evaluated policies
///   `D̂ = ½ [mean_{ξ∈ξi} Σ_t k_ij(s_t) + mean_{ξ∈ξj} Σ_t k_ij(s_t)]` (the per-trajectory sum averaged
///   over the trajectories of both policies, each policy's set weighted equally); for a candidate
///   `D̂ = mean_{ξ∈ξj} Σ_t k_θj(s_t)` (no importance weight). This variant is never negative and has no
///   sampling noise from the actions, only from the visited states.
///
/// # Numerics and clipping
/// * The paper executes the deterministic policies but evaluates the kernel with the stochastic ones, so
///   a Monte Carlo estimate between evaluated policies can be negative. It is clipped at zero and counted:
///   [`BehaviorData::clipped_count`]. The importance-sampling and exact-KL estimates are sums of
///   non-negative terms (`expm1(x)·x ≥ 0` in floating point, since `expm1` keeps the sign of x) and are
///   never clipped.
/// * Overflow: **D may be +∞, which gives K = 0; D is never NaN.** When `log w` is large (≳ 703) the
///   term `expm1(log w)·log w` overflows to +∞, and a step the other policy gives probability zero
///   (log-probability −∞, only possible beyond ±f64::MAX logits) makes a log ratio +∞. No cap is applied:
///   a cap would invent a finite similarity between policies whose behaviour the data say is unrelated.
/// * Every stored trajectory must have a finite log-probability under the policy that produced it
///   ([`Dataset::push`] checks this), so that log ratios are `finite − (finite or −∞)`, never `∞ − ∞`.
///
/// # Positive semi-definiteness
/// A Gram matrix assembled from estimates need not be positive semi-definite. A clipped estimate makes
/// K = 1 between two different policies, which with Gram rows that otherwise differ makes the matrix
/// indefinite. The GP repairs it when it factorises ([`crate::linalg::Cholesky::factor_repairing`]):
/// jitter ladder first, then eigenvalue clipping ([`repair_psd`]), and counts the repairs
/// ([`crate::gp::Gp::repair_stats`]).
///
/// # Gram and cross covariances use different estimates
/// The Gram matrix holds the two-sided estimates between evaluated policies; the cross-covariance of a
/// candidate uses the one-sided importance-sampling (or ξj-only exact-KL) estimate. So for a candidate equal
/// to evaluated θi the cross row is *not* Gram row i (only its entry i is exactly 1), and the GP's
/// posterior mean there need not reproduce the observation at θi.
#[derive(Debug, Clone)]
pub struct BehaviorKernel {
    alpha: HyperParameter,
    estimator: Estimator,
}

impl BehaviorKernel {
    /// Default search bounds of α on its natural scale.
    pub const DEFAULT_ALPHA_BOUNDS: (f64, f64) = (1e-3, 1e3);

    /// A behaviour kernel with scale `alpha` (> 0) and the given estimator; α is searched over
    /// [`DEFAULT_ALPHA_BOUNDS`](Self::DEFAULT_ALPHA_BOUNDS) widened to contain it.
    ///
    /// Errors: [`Error::InvalidParameter`] for α not finite and positive.
    pub fn new(alpha: f64, estimator: Estimator) -> Result<Self> {
        ensure_positive("alpha", alpha)?;
        let (lo, hi) = Self::DEFAULT_ALPHA_BOUNDS;
        Ok(Self {
            alpha: HyperParameter::new("alpha", alpha, lo.min(alpha), hi.max(alpha)),
            estimator,
        })
    }

    /// The scale α.
    pub fn alpha(&self) -> f64 {
        self.alpha.value()
    }

    /// The estimator.
    pub fn estimator(&self) -> Estimator {
        self.estimator
    }

    /// `exp(−α·D)`: 1 at D = 0, 0 at D = +∞.
    #[inline]
    fn correlation(&self, d: f64) -> f64 {
        libm::exp(-self.alpha() * d)
    }

    /// Fills the `m × n` matrix `out` with the divergence estimates between each candidate θ of `query`
    /// and each evaluated policy of `data` (≥ 0, possibly +∞, never NaN).
    ///
    /// Each candidate's log-probabilities are evaluated once over all stored steps (O(S) policy
    /// evaluations, O(S·A) for [`Estimator::ExactKl`]), then reused for every evaluated policy.
    ///
    /// Errors: as [`Kernel::check_query`] and [`Kernel::check_data`], plus [`Error::DimensionMismatch`]
    /// when `out` is not `m × n`.
    pub fn candidate_divergences(
        &self,
        query: &Points,
        data: &BehaviorData,
        mut out: MatMut<'_, f64>,
    ) -> Result<()> {
        self.check_data(data)?;
        self.check_query(query, data)?;
        ensure_len("divergence output rows", query.len(), out.nrows())?;
        ensure_len("divergence output columns", data.len(), out.ncols())?;
        for theta in query.rows() {
            ensure_finite("candidate θ", theta)?;
        }
        let rows = self.candidate_matrix(query, data, |d| d);
        let n = data.len();
        for c in 0..query.len() {
            for j in 0..n {
                out[(c, j)] = rows[c * n + j];
            }
        }
        Ok(())
    }

    /// `map(D)` for every candidate (rows) and evaluated policy (columns), row-major m × n.
    ///
    /// The candidates must be validated (dimension checked, finite: [`Points`] are). Work is spread over
    /// rayon tasks, but every value is computed by the same sequence of operations whatever the split and
    /// the thread count (no reduction crosses candidates or trajectories), so the result is the same bit
    /// for bit on any number of threads. Scratch buffers live per task, not per candidate.
    fn candidate_matrix(
        &self,
        query: &Points,
        data: &BehaviorData,
        map: impl Fn(f64) -> f64 + Sync,
    ) -> Vec<f64> {
        let (m, n, p) = (query.len(), data.len(), data.policy.num_parameters());
        let mut rows = vec![0.0; m * n];
        if m == 0 || n == 0 {
            return rows;
        }
        let thetas = query.as_flat();
        match self.estimator {
            Estimator::Paper | Estimator::PerStep => {
                self.tiled_matrix(thetas, data, &mut rows, &map);
            }
            Estimator::ExactKl if data.exact_from_columns() => {
                self.tiled_matrix(thetas, data, &mut rows, &map);
            }
            Estimator::ExactKl => {
                rows.par_chunks_mut(CANDIDATE_CHUNK * n)
                    .zip(thetas.par_chunks(CANDIDATE_CHUNK * p))
                    .for_each_init(CandidateScratch::default, |scratch, (out, thetas)| {
                        for (theta, row) in thetas.chunks_exact(p).zip(out.chunks_exact_mut(n)) {
                            self.candidate_row(theta, data, scratch, |j, d| row[j] = map(d))
                                .expect("candidates were validated; stored steps on push");
                        }
                    });
            }
        }
        rows
    }

    /// The importance-sampling estimators ([`Estimator::Paper`], [`Estimator::PerStep`]), and
    /// [`Estimator::ExactKl`] for the logistic families, for m candidates (`thetas` row-major m × p) into
    /// `out` (m × n).
    ///
    /// First every candidate's per-trajectory sum over every stored trajectory (of log π_θ, or of the exact
    /// step divergences to the producing policy), in tiles of
    /// [`CANDIDATE_CHUNK`] candidates × a segment of consecutive trajectories (about [`SEGMENT_STEPS`]
    /// steps): each block of [`SUM_BLOCK`] stored steps is evaluated for every candidate of the tile while
    /// it is in L1, exactly as [`trajectory_sums`] does. Tiling over trajectories as well as candidates
    /// keeps both cores busy when DIRECT asks for only a handful of points at a time (DIRECT-L often asks
    /// for fewer than eight). Then each (candidate, evaluated policy) pair's estimate from those sums.
    fn tiled_matrix(
        &self,
        thetas: &[f64],
        data: &BehaviorData,
        out: &mut [f64],
        map: &(impl Fn(f64) -> f64 + Sync),
    ) {
        let policy = data.policy;
        let (p, n) = (policy.num_parameters(), data.len());
        let m = thetas.len() / p;
        let trajectories = data.lengths.len();
        let per_step = self.estimator == Estimator::PerStep;
        let quantity = match self.estimator {
            Estimator::ExactKl => Quantity::ExactKl(&data.owner_logits),
            Estimator::Paper | Estimator::PerStep => Quantity::LogProb,
        };

        // Segments of consecutive trajectories: (first trajectory, end trajectory, first step).
        let mut segments = Vec::new();
        let (mut first, mut first_step, mut steps) = (0, 0, 0);
        for (tau, &len) in data.lengths.iter().enumerate() {
            steps += len;
            if steps >= SEGMENT_STEPS || tau + 1 == trajectories {
                segments.push((first, tau + 1, first_step));
                first = tau + 1;
                first_step += steps;
                steps = 0;
            }
        }
        // sums[(segment start)·m + c·(segment length) + τ − segment start]: segment-major, so that each
        // tile (candidate chunk × segment) owns one contiguous slice.
        let mut sums = vec![0.0; m * trajectories];
        let mut tiles = Vec::new();
        let mut rest = sums.as_mut_slice();
        for &(lo, hi, step) in &segments {
            let (segment, tail) = rest.split_at_mut(m * (hi - lo));
            rest = tail;
            for (tile, thetas) in segment
                .chunks_mut(CANDIDATE_CHUNK * (hi - lo))
                .zip(thetas.chunks(CANDIDATE_CHUNK * p))
            {
                tiles.push((tile, thetas, lo..hi, step));
            }
        }
        let steps = data.steps();
        tiles.into_par_iter().for_each_init(
            || vec![0.0; SUM_BLOCK],
            |buf, (tile, thetas, range, first_step)| {
                pulp::Arch::new().dispatch(TrajectorySums {
                    policy,
                    thetas,
                    steps,
                    quantity,
                    first_step,
                    lengths: &data.lengths[range],
                    buf,
                    out: Sink::Strided(tile),
                });
            },
        );
        // The segment of every trajectory, to find a sum.
        let mut segment_of = Vec::with_capacity(trajectories);
        for &(lo, hi, _) in &segments {
            segment_of.extend(std::iter::repeat_n((lo, hi), hi - lo));
        }
        let sum = |c: usize, tau: usize| {
            let (lo, hi) = segment_of[tau];
            sums[lo * m + c * (hi - lo) + (tau - lo)]
        };
        let exact = self.estimator == Estimator::ExactKl;
        out.par_chunks_mut(n).enumerate().for_each(|(c, row)| {
            for (j, o) in row.iter_mut().enumerate() {
                *o = map(if exact {
                    // The mean over j's trajectories of the candidate's divergence sums along them.
                    let range = data.trajectories_of(j);
                    let count = range.len() as f64;
                    range.map(|tau| sum(c, tau)).sum::<f64>() / count
                } else {
                    importance_estimate(data, j, per_step, |tau| sum(c, tau))
                });
            }
        });
    }

    /// Divergences between one candidate and every evaluated policy, handed to `sink(j, D)` (the
    /// sequential reference for the tiled estimators, used for [`Estimator::ExactKl`] with the softmax
    /// policy).
    fn candidate_row(
        &self,
        theta: &[f64],
        data: &BehaviorData,
        scratch: &mut CandidateScratch,
        mut sink: impl FnMut(usize, f64),
    ) -> Result<()> {
        let n = data.len();
        match self.estimator {
            Estimator::Paper | Estimator::PerStep => {
                let per_step = self.estimator == Estimator::PerStep;
                trajectory_sums(
                    data.policy,
                    theta,
                    data.steps(),
                    &data.lengths,
                    &mut scratch.sums,
                );
                for j in 0..n {
                    sink(
                        j,
                        importance_estimate(data, j, per_step, |tau| scratch.sums[tau]),
                    );
                }
            }
            Estimator::ExactKl if data.exact_from_columns() => {
                data.trajectory_divergences(theta, 0, 0..data.lengths.len(), &mut scratch.sums);
                for j in 0..n {
                    let range = data.trajectories_of(j);
                    let count = range.len() as f64;
                    sink(j, range.map(|tau| scratch.sums[tau]).sum::<f64>() / count);
                }
            }
            Estimator::ExactKl => {
                let a = data.policy.num_actions();
                data.all_action_log_probs(theta, &data.features, &mut scratch.logp)?;
                for j in 0..n {
                    let range = data.trajectories_of(j);
                    let count = range.len() as f64;
                    let mut t = data.step_offsets[j];
                    let mut total = 0.0;
                    for tau in range {
                        let mut sum = 0.0;
                        for _ in 0..data.lengths[tau] {
                            sum += symmetric_kl(
                                &scratch.logp[t * a..(t + 1) * a],
                                &data.own[t * a..(t + 1) * a],
                            );
                            t += 1;
                        }
                        total += sum;
                    }
                    sink(j, total / count);
                }
            }
        }
        Ok(())
    }
}

/// Buffers reused across the candidates of one batch.
#[derive(Default)]
struct CandidateScratch {
    logp: Vec<f64>,
    sums: Vec<f64>,
}

impl Kernel for BehaviorKernel {
    type Data = BehaviorData;
    type Query = Points;

    fn query_len(&self, query: &Points) -> usize {
        query.len()
    }

    /// Errors: [`Error::InvalidParameter`] (`estimator`) when the data were built with another estimator.
    fn check_data(&self, data: &BehaviorData) -> Result<()> {
        if data.estimator == self.estimator {
            Ok(())
        } else {
            Err(Error::InvalidParameter {
                name: "estimator",
                value: data.estimator as u8 as f64,
                reason: "the behaviour data were built with a different estimator than the kernel's",
            })
        }
    }

    fn check_query(&self, query: &Points, data: &BehaviorData) -> Result<()> {
        ensure_len(
            "candidate θ dimension vs the policy's number of parameters",
            data.policy.num_parameters(),
            query.dim(),
        )
    }

    fn gram(&self, data: &BehaviorData, mut out: MatMut<'_, f64>) {
        for i in 0..data.len() {
            for j in 0..=i {
                let k = self.correlation(data.divergence(i, j));
                out[(i, j)] = k;
                out[(j, i)] = k;
            }
        }
    }

    fn gram_row(&self, data: &BehaviorData, i: usize, out: &mut [f64]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.correlation(data.divergence(i, j));
        }
    }

    fn cross(&self, query: &Points, data: &BehaviorData, mut out: MatMut<'_, f64>) {
        let alpha = self.alpha();
        let rows = self.candidate_matrix(query, data, |d| libm::exp(-alpha * d));
        let n = data.len();
        for c in 0..query.len() {
            for j in 0..n {
                out[(c, j)] = rows[c * n + j];
            }
        }
    }

    fn query_diagonal(&self, _query: &Points, out: &mut [f64]) {
        out.fill(1.0);
    }

    fn label(&self) -> &'static str {
        "behavior"
    }

    fn hyperparameters(&self) -> Vec<HyperParameter> {
        vec![self.alpha.clone()]
    }

    fn set_log_hyperparameters(&mut self, log_values: &[f64]) -> Result<()> {
        ensure_len("kernel hyper-parameters", 1, log_values.len())?;
        ensure_positive("alpha", log_values[0].exp())?;
        self.alpha.log_value = log_values[0];
        Ok(())
    }

    fn set_fixed(&mut self, index: usize, fixed: bool) -> Result<()> {
        ensure_len("hyper-parameter index (must be 0)", 0, index)?;
        self.alpha.fixed = fixed;
        Ok(())
    }

    fn set_log_bounds(&mut self, index: usize, lower: f64, upper: f64) -> Result<()> {
        ensure_len("hyper-parameter index (must be 0)", 0, index)?;
        validate_log_bounds(lower, upper)?;
        self.alpha.log_bounds = (lower, upper);
        Ok(())
    }
}
