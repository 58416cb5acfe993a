//! [`BehaviorData`]: the evaluated policies, their trajectories, and the caches (per-trajectory
//! log-probability sums, owner logits, the packed divergence triangle) that make appends cheap.

use std::ops::Range;

use super::estimates::*;
use super::{Estimator, EvaluatedPolicy};
use crate::error::{Error, Result, ensure_finite, ensure_len};
use crate::kernel::{ClippedEstimates, Dataset, Points};
use crate::policy::Policy;
use crate::policy::columns::*;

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
    pub(super) policy: Policy,
    pub(super) estimator: Estimator,
    /// Evaluated θ's, one row each (n × p): kept as [`Points`] so that a kernel on θ can read them
    /// without a copy ([`super::ParameterRows`]).
    pub(super) thetas: Points,
    /// Stored steps, row-major S × k.
    pub(super) features: Vec<f64>,
    pub(super) actions: Vec<usize>,
    /// Length of every stored trajectory.
    pub(super) lengths: Vec<usize>,
    /// `traj_offsets[j]..traj_offsets[j + 1]` are the trajectories of policy j (n + 1 entries).
    pub(super) traj_offsets: Vec<usize>,
    /// `step_offsets[j]..step_offsets[j + 1]` are the steps of policy j (n + 1 entries).
    pub(super) step_offsets: Vec<usize>,
    /// The stored steps again, column by column, for the hot loop (logistic families only).
    pub(super) columns: StepColumns,
    /// `sums[j][τ]` = Σ over trajectory τ of log π_θj, by `trajectory_sums`.
    pub(super) sums: Vec<Vec<f64>>,
    /// [`Estimator::ExactKl`] with the softmax policy only: `own[t·A + a] = log π_owner(a | s_t)` under
    /// the policy that produced step t (S × A); empty otherwise.
    pub(super) own: Vec<f64>,
    /// [`Estimator::ExactKl`] with a logistic family only: `owner_logits[f][t]` = the signed logit of
    /// choice f at step t under the policy that produced step t (one column per choice); empty otherwise.
    pub(super) owner_logits: Vec<Vec<f64>>,
    /// Clipped divergence estimates, packed lower triangle: row i holds `D(i, 0..=i)`.
    pub(super) divergence: Vec<f64>,
    /// Number of clipped estimates in each row.
    pub(super) clipped: Vec<usize>,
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
    pub(super) fn exact_from_columns(&self) -> bool {
        !self.owner_logits.is_empty()
    }

    /// The stored steps, for the per-block sums.
    pub(super) fn steps(&self) -> StepsView<'_> {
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
    pub(super) fn validate(&self, item: &EvaluatedPolicy<'_>) -> Result<usize> {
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
    pub(super) fn all_action_log_probs(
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
    pub(super) fn trajectory_divergences(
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
    pub(super) fn monte_carlo_pair(&self, i: usize, j: usize, per_step: bool) -> f64 {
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
    pub(super) fn exact_pair(&self, i: usize, j: usize) -> f64 {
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
