//! The estimates behind the behaviour kernel's divergences: the importance-sampling term and the
//! per-trajectory sums the kernel asks the policy family for.

use super::BehaviorData;
use crate::policy::{StepQuantity, StoredSteps, TrajectoryPolicy};

/// The importance-sampling estimate between a candidate and evaluated policy j: the mean over j's
/// trajectories τ of `importance_term(log w)`, `log w = candidate_sum(τ) − sums[j][τ]` (divided by the
/// trajectory's length for [`Estimator::PerStep`](super::Estimator::PerStep)).
#[inline]
pub(super) fn importance_estimate<P: TrajectoryPolicy>(
    data: &BehaviorData<P>,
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
pub(super) fn importance_term(log_w: f64) -> f64 {
    libm::expm1(log_w) * log_w
}

/// The per-trajectory sums of `quantity` for one θ over the trajectories `lengths` (the first starting at
/// stored step `first_step`), replacing the contents of `out`. Every per-trajectory sum of the kernel (the
/// cache and the candidates) goes through [`TrajectoryPolicy::trajectory_sums`], so a candidate equal to
/// an evaluated policy reproduces that policy's sums bit for bit.
pub(super) fn trajectory_sums<P: TrajectoryPolicy>(
    policy: &P,
    theta: &[f64],
    quantity: StepQuantity,
    steps: StoredSteps<'_, P>,
    (first_step, lengths): (usize, &[usize]),
    out: &mut Vec<f64>,
) {
    out.clear();
    out.resize(lengths.len(), 0.0);
    policy.trajectory_sums(theta, quantity, steps, first_step, lengths, out);
}

/// Candidates per parallel task: they share each block of stored steps while it is in L1.
pub(super) const CANDIDATE_CHUNK: usize = 16;

/// Stored steps per parallel task of the candidates' trajectory sums (rounded up to whole trajectories).
pub(super) const SEGMENT_STEPS: usize = 8192;
