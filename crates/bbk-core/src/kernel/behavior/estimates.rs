//! The estimates behind the behaviour kernel's divergences: the symmetric KL of two action
//! distributions, the importance-sampling term, and the SIMD per-trajectory log-probability sums over
//! the stored steps.

use super::BehaviorData;
use crate::policy::Policy;
use crate::policy::columns::*;

/// `Σ_a (p_a − q_a)(log p_a − log q_a)` from log-probabilities, each term evaluated as
/// `e^max(lp, lq) · (−expm1(−|d|)) · |d|` with `d = lp − lq` (non-negative, accurate when p ≈ q).
/// A term is +∞ when exactly one of the two log-probabilities is −∞, 0 when both are.
pub(super) fn symmetric_kl(lp: &[f64], lq: &[f64]) -> f64 {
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
pub(super) fn importance_estimate(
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
pub(super) fn importance_term(log_w: f64) -> f64 {
    libm::expm1(log_w) * log_w
}

/// Validated steps as the per-block sums read them: row-major features and actions, and (logistic
/// families) the same steps column by column; step 0 of each is the same step.
#[derive(Clone, Copy)]
pub(super) struct StepsView<'a> {
    pub(super) features: &'a [f64],
    pub(super) actions: &'a [usize],
    pub(super) columns: &'a StepColumns,
}

impl StepsView<'_> {
    /// Σ log π_θ over the steps `start..end` (θ validated): from the columns for the logistic families,
    /// by `Policy::block_log_prob_sum` for the softmax policy (`buf` is scratch of at least `end − start`).
    /// A pure function of θ and the steps' values. Inlined so that it runs with the target features of
    /// the caller's `pulp` dispatch.
    #[inline(always)]
    pub(super) fn block_sum(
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
    pub(super) fn block_exact_kl(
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
pub(super) fn trajectory_sums(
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
pub(super) enum Quantity<'a> {
    /// log π_θ(a_t | s_t).
    LogProb,
    /// The exact symmetric KL divergence between the action distributions of θ and of the producing
    /// policy at s_t, from the producing policies' signed logits (logistic families only).
    ExactKl(&'a [Vec<f64>]),
}

/// Where [`TrajectorySums`] writes: appended to a vector (one θ), or `out[c·trajectories + τ]` for
/// candidate c of a chunk.
pub(super) enum Sink<'a> {
    Append(&'a mut Vec<f64>),
    Strided(&'a mut [f64]),
}

/// The per-trajectory sums of up to [`CANDIDATE_CHUNK`] θ's (row-major in `thetas`), each block of
/// stored steps read by every θ while it is in L1. A `pulp` operation rather than a closure: closures are
/// not inlined into the dispatched function, this `with_simd` is, with everything it calls, so that the
/// block sums are compiled for the CPU's widest SIMD.
pub(super) struct TrajectorySums<'a> {
    pub(super) policy: Policy,
    pub(super) thetas: &'a [f64],
    pub(super) steps: StepsView<'a>,
    pub(super) quantity: Quantity<'a>,
    /// The stored step where the first trajectory of `lengths` starts.
    pub(super) first_step: usize,
    pub(super) lengths: &'a [usize],
    pub(super) buf: &'a mut [f64],
    pub(super) out: Sink<'a>,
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
pub(super) const CANDIDATE_CHUNK: usize = 4;

/// Stored steps per parallel task of the candidates' trajectory sums (rounded up to whole trajectories).
pub(super) const SEGMENT_STEPS: usize = 8192;

/// Stored steps per block of the per-trajectory sums.
pub(super) const SUM_BLOCK: usize = 256;
// The column block sums keep one product of factors in [1, 2] per block (see `binary_block_sum`).
const _: () = assert!(SUM_BLOCK < 1024);
