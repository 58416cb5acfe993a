//! Stored steps in the column layout that the behaviour kernel's hot loop reads, and the per-block sums of
//! log π_θ computed from it.
//!
//! The behaviour kernel evaluates every candidate θ that DIRECT asks about on every stored step, so this is
//! the loop the whole BO iteration waits on. Row-major features (step after step, k values each) make the
//! dot products θ·x strided; here, for each binary choice f of the logistic families, feature d of every
//! step is one contiguous column holding ±x (+ when the step's action sets bit f), so that the signed
//! logits of `log π = Σ_f log σ(±θ_f·x)` are straight-line multiply-adds over steps that vectorise. The loop runs
//! under [`pulp::Arch::dispatch`], which compiles it for the widest SIMD the CPU has (AVX-512, AVX2, or
//! the SSE2 baseline) and picks one at run time; no arithmetic is reordered by that choice (Rust never
//! contracts `a * b + c` into an FMA by itself), so the sums are the same bit for bit on every path.
//! The exp inside the divergence sums fuses its multiply-adds explicitly (`f64::mul_add`, rounded once
//! on every path: an FMA instruction on AVX2 and AVX-512 machines, a correctly rounded software fma on
//! the SSE2 baseline, where it is slow), and the log-σ sums' factor `1 + e^(−|z|)` is its own fused
//! function (`one_plus_exp_nonpositive_fused`: a shorter polynomial and reduction, accurate to an ulp
//! of the factor, which is all the sum needs). On a 2-core AVX2 EPYC the fused exp made the
//! `bo_iteration` bench's ask 16 % faster (n = 200: 623 → 524 ms), and the shorter factor, a plain
//! logits loop and skipping the finiteness pass where no logit can overflow another 22–25 % (medians
//! 698 → 544 ms; docs/behavior_kernel.md, "Speed"); fusing the logits' multiply-adds as well gained
//! nothing measurable (528 ms), so they stay unfused.

use super::{
    Policy, PolicyKind, dot_rescaled, exp_nonpositive_fused, log_sigmoid_fast,
    one_plus_exp_nonpositive_fused,
};

/// Independent accumulators per block: one AVX-512 register of f64, two AVX2 registers. Fixed, so that
/// the summation order (and therefore every bit of the result) does not depend on the CPU.
const LANES: usize = 8;

/// Steps of a store in the column layout (logistic families only; empty for the softmax policy, whose
/// sums use the row-major path).
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct StepColumns {
    /// Feature dimension k.
    k: usize,
    /// `signed[f·k + d][t] = ±x_t,d`, + when bit f of step t's action is set. Multiplying by ±1 is exact,
    /// so `Σ_d θ_f,d · signed[f·k + d][t]` is the signed logit `±θ_f·x_t` bit for bit.
    signed: Vec<Vec<f64>>,
    /// `max_abs[d] = max_t |x_t,d|` over the stored steps: it tells when no logit of a θ can overflow.
    max_abs: Vec<f64>,
}

impl StepColumns {
    /// An empty store for `policy`: k columns per binary choice for the logistic families, none for the
    /// softmax policy.
    pub(crate) fn new(policy: Policy) -> Self {
        match policy.binary_factors() {
            Some(factors) => Self {
                k: policy.feature_dim(),
                signed: vec![Vec::new(); factors * policy.feature_dim()],
                max_abs: vec![0.0; policy.feature_dim()],
            },
            None => Self::default(),
        }
    }

    /// Whether this store is used (the policy is a logistic family).
    pub(crate) fn is_active(&self) -> bool {
        !self.signed.is_empty()
    }

    /// Appends validated steps (row-major features, one action each).
    pub(crate) fn extend(&mut self, features: &[f64], actions: &[usize]) {
        if !self.is_active() {
            return;
        }
        let k = self.k;
        for x in features.chunks_exact(k) {
            for (m, v) in self.max_abs.iter_mut().zip(x) {
                *m = m.max(v.abs());
            }
        }
        for (c, column) in self.signed.iter_mut().enumerate() {
            let (f, d) = (c / k, c % k);
            column.extend(
                features
                    .chunks_exact(k)
                    .zip(actions)
                    .map(|(x, &a)| if (a >> f) & 1 == 1 { x[d] } else { -x[d] }),
            );
        }
    }

    /// Number of steps held (0 when inactive).
    pub(crate) fn steps(&self) -> usize {
        self.signed.first().map_or(0, Vec::len)
    }

    /// Whether some stored step may give a non-finite logit `±w·x` (the weights of one choice): false
    /// when `Σ_d |w_d|·max|x_d|`, which bounds every |w·x| up to rounding, is below f64::MAX / 2. Then the
    /// block sums skip their finiteness pass over the logits, which is most of the time.
    fn may_overflow(&self, weights: &[f64]) -> bool {
        let bound = weights
            .iter()
            .zip(&self.max_abs)
            .fold(0.0, |b, (w, m)| b + w.abs() * m);
        // NaN cannot arise (finite θ and features), and would count as an overflow.
        bound.is_nan() || bound >= f64::MAX / 2.0
    }

    /// Keeps the first `steps` steps.
    pub(crate) fn truncate(&mut self, steps: usize) {
        for column in &mut self.signed {
            column.truncate(steps);
        }
        // Rescanned (a truncation undoes a failed append, which is rare), so that the store equals one
        // built from the kept steps alone.
        for (m, column) in self.max_abs.iter_mut().zip(&self.signed) {
            *m = column.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        }
    }
}

/// Σ over the steps `start..end` of a store of log π_θ(a_t | x_t), for an active [`StepColumns`] of a
/// logistic-family policy, θ validated. `rows` and `actions` are the same steps row-major (steps × k and
/// one action each, from step `start`), read only to repair a logit whose plain dot product overflowed;
/// `buf` is scratch of at least `end − start` values.
///
/// Per choice f, in three passes over the block (all in L1): the signed logits `z = ±θ_f·x_t` (+ when
/// the step's action sets bit f) into `buf`; the rare non-finite ones repaired; then
/// `Σ_t min(z, 0) − log Π_t (1 + e^(−|z|))` in [`LANES`] interleaved accumulators, with one `log` of the lanes' product per choice instead of one
/// `log1p` per step. Each factor lies in [1, 2], so the product of all lanes stays below 2^len: finite for
/// blocks of fewer than 1024 steps (the behaviour kernel's are 256). Each factor is within an ulp (2⁻⁵²)
/// of `1 + u` and each product step rounds by at most 2⁻⁵³, so a step costs at most ≈ 3·1.1e-16 of
/// absolute error in the log and a block of b steps is within ≈ 3b·1.1e-16 of the exact sum (in practice
/// √b times that); the behaviour kernel only needs absolute accuracy ≪ 1 on these sums (an absolute error
/// δ in log w is a relative error δ in the importance weight w).
///
/// `#[inline(always)]` down to the arithmetic: it is instantiated inside the caller's
/// [`pulp::Arch::dispatch`] and must be compiled with the dispatched target features. The passes are
/// separate so that the hot loops hold no call (a call would force the accumulators out of registers).
#[inline(always)]
pub(crate) fn binary_block_sum(
    policy: Policy,
    theta: &[f64],
    columns: &StepColumns,
    (rows, actions): (&[f64], &[usize]),
    start: usize,
    end: usize,
    buf: &mut [f64],
) -> f64 {
    debug_assert!(columns.is_active() && !matches!(policy.kind, PolicyKind::Softmax { .. }));
    let k = policy.feature_dim();
    let z = &mut buf[..end - start];
    let mut total = 0.0;
    for (f, weights) in theta.chunks_exact(k).enumerate() {
        block_logits(f, weights, columns, (rows, actions), start, z);
        let value = log_sigmoid_sum(z);
        // The first choice starts the sum, so that one choice gives exactly its value.
        total = if f == 0 { value } else { total + value };
    }
    total
}

/// Σ over the steps `start..end` of the exact symmetric KL divergence between the action distributions
/// of θ and of the policy that produced each step, for an active [`StepColumns`] of a logistic-family
/// policy: `owner[f][t]` is the producing policy's signed logit of choice f at step t
/// ([`append_signed_logits`]). Arguments otherwise as [`binary_block_sum`].
///
/// The choices are independent Bernoulli variables, so the divergence of the joint action distribution is
/// the sum over choices of the Bernoulli one, `(σ(z) − σ(z')) · (z − z')` for logits z and z' (the same
/// for signed logits: flipping both signs flips both factors). That is O(c) per step instead of the
/// O(2^c) sum over joint actions, and each term is ≥ 0 and exactly 0 when z = z'. σ is evaluated from
/// `e^(−|z|)` (within a few ulp), so each term is within ≈ 4·2⁻⁵³·|z − z'| of the exact one.
///
/// With `directed` true, the divergence from the producing policy to θ only, `KL(π_owner ‖ π_θ)`: per choice
/// the Bernoulli `KL(σ(z') ‖ σ(z))` ([`bernoulli_directed_divergence`]), again invariant under flipping
/// both signs. The two directions add up to the symmetric term.
#[inline(always)]
pub(crate) fn binary_block_kl(
    policy: Policy,
    theta: &[f64],
    columns: &StepColumns,
    (owner, directed): (&[Vec<f64>], bool),
    (rows, actions): (&[f64], &[usize]),
    (start, end): (usize, usize),
    buf: &mut [f64],
) -> f64 {
    debug_assert!(columns.is_active() && !matches!(policy.kind, PolicyKind::Softmax { .. }));
    let k = policy.feature_dim();
    let z = &mut buf[..end - start];
    let mut total = 0.0;
    for (f, weights) in theta.chunks_exact(k).enumerate() {
        block_logits(f, weights, columns, (rows, actions), start, z);
        let owner = &owner[f][start..end];
        let value = if directed {
            lane_sum(z, owner, bernoulli_directed_divergence)
        } else {
            lane_sum(z, owner, bernoulli_divergence)
        };
        total = if f == 0 { value } else { total + value };
    }
    total
}

/// Appends to `out[f]` the signed logits of every choice f of θ over the steps `start..end` (computed
/// exactly as [`binary_block_kl`] computes a candidate's, so that a candidate equal to the owner gives
/// a divergence of exactly 0). `buf` is scratch of any non-zero length.
pub(crate) fn append_signed_logits(
    policy: Policy,
    theta: &[f64],
    columns: &StepColumns,
    (rows, actions): (&[f64], &[usize]),
    (start, end): (usize, usize),
    buf: &mut [f64],
    out: &mut [Vec<f64>],
) {
    let k = policy.feature_dim();
    let mut block = start;
    while block < end {
        let stop = (block + buf.len()).min(end);
        let local = (block - start, stop - start);
        let z = &mut buf[..stop - block];
        for (f, weights) in theta.chunks_exact(k).enumerate() {
            block_logits(
                f,
                weights,
                columns,
                (&rows[local.0 * k..local.1 * k], &actions[local.0..local.1]),
                block,
                z,
            );
            out[f].extend_from_slice(z);
        }
        block = stop;
    }
}

/// The signed logits `±θ_f·x_t` of choice f over a block of `z.len()` steps from `start` into `z`, the
/// rare overflowing ones repaired from the row-major steps.
#[inline(always)]
fn block_logits(
    f: usize,
    weights: &[f64],
    columns: &StepColumns,
    (rows, actions): (&[f64], &[usize]),
    start: usize,
    z: &mut [f64],
) {
    let k = weights.len();
    let signed = &columns.signed[f * k..(f + 1) * k];
    match k {
        1 => signed_logits::<1>(weights, signed, start, z),
        2 => signed_logits::<2>(weights, signed, start, z),
        3 => signed_logits::<3>(weights, signed, start, z),
        4 => signed_logits::<4>(weights, signed, start, z),
        5 => signed_logits::<5>(weights, signed, start, z),
        6 => signed_logits::<6>(weights, signed, start, z),
        7 => signed_logits::<7>(weights, signed, start, z),
        8 => signed_logits::<8>(weights, signed, start, z),
        _ => signed_logits_dyn(weights, signed, start, z),
    }
    if columns.may_overflow(weights) && !z.iter().fold(true, |ok, v| ok & v.is_finite()) {
        repair_logits(f, weights, (rows, &actions[..z.len()]), z);
    }
}

/// `z[t] = ±θ·x_t` (the signed logit) over a block from the signed columns, k = K known at compile time.
/// Each logit is summed left to right over the features, like the row-major `dot`. A plain loop over the
/// steps with every column cut to the block's length first, so that the compiler drops the bounds checks
/// and vectorises and unrolls it itself: on a 2-core AVX2 EPYC that was 35 % faster than spelling the
/// loop out in chunks of [`LANES`] steps (0.74 → 0.48 ns per step, k = 5), with the same bits.
#[inline(always)]
fn signed_logits<const K: usize>(
    weights: &[f64],
    signed: &[Vec<f64>],
    start: usize,
    z: &mut [f64],
) {
    let len = z.len();
    let w: &[f64; K] = weights.try_into().expect("θ row has k = K entries");
    let x: [&[f64]; K] = std::array::from_fn(|d| &signed[d][start..start + len]);
    for (t, out) in z.iter_mut().enumerate() {
        let mut s = w[0] * x[0][t];
        for d in 1..K {
            s += w[d] * x[d][t];
        }
        *out = s;
    }
}

/// [`signed_logits`] for k > 8.
#[inline(always)]
fn signed_logits_dyn(weights: &[f64], signed: &[Vec<f64>], start: usize, z: &mut [f64]) {
    for (t, out) in z.iter_mut().enumerate() {
        let mut s = weights[0] * signed[0][start + t];
        for (d, w) in weights.iter().enumerate().skip(1) {
            s += w * signed[d][start + t];
        }
        *out = s;
    }
}

/// Recomputes, without overflow, the logits of choice `choice` whose plain dot product was not finite
/// (θ and the features are finite, so that takes entries beyond ~1e154), from the row-major steps.
#[cold]
#[inline(never)]
fn repair_logits(
    choice: usize,
    weights: &[f64],
    (rows, actions): (&[f64], &[usize]),
    z: &mut [f64],
) {
    let k = weights.len();
    for (t, v) in z.iter_mut().enumerate() {
        if !v.is_finite() {
            let sign = if (actions[t] >> choice) & 1 == 1 {
                1.0
            } else {
                -1.0
            };
            *v = sign * dot_rescaled(weights, &rows[t * k..(t + 1) * k]);
        }
    }
}

/// A partial chunk (fewer than [`LANES`] values) in lanes `0..len`, the other lanes `pad`.
#[inline(always)]
fn padded_lanes(rest: &[f64], pad: f64) -> [f64; LANES] {
    let mut lanes = [pad; LANES];
    lanes[..rest.len()].copy_from_slice(rest);
    lanes
}

/// The lanes summed in a fixed pairwise order.
#[inline(always)]
fn pairwise(v: [f64; LANES]) -> f64 {
    ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]))
}

/// `Σ_t term(z_t, z'_t)` over a block, [`LANES`] lanes, for a term that is exactly 0 at z = z' = 0 (the
/// padding) and never NaN: [`bernoulli_divergence`] or [`bernoulli_directed_divergence`].
#[inline(always)]
fn lane_sum(z: &[f64], owner: &[f64], term: impl Fn(f64, f64) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let mut zs = z.chunks_exact(LANES);
    let mut os = owner.chunks_exact(LANES);
    for (a, b) in (&mut zs).zip(&mut os) {
        for l in 0..LANES {
            acc[l] += term(a[l], b[l]);
        }
    }
    // The last partial chunk as one more vector step, padded with z = z' = 0, whose term is exactly 0:
    // each lane gets the same operations as step by step (adding +0.0 to a lane that starts at +0.0 and
    // gains only non-negative terms changes nothing), without the scalar exp of a remainder loop.
    if !zs.remainder().is_empty() {
        let (a, b) = (
            padded_lanes(zs.remainder(), 0.0),
            padded_lanes(os.remainder(), 0.0),
        );
        for l in 0..LANES {
            acc[l] += term(a[l], b[l]);
        }
    }
    pairwise(acc)
}

/// `(σ(z) − σ(z')) · (z − z')`, the symmetric Bernoulli KL, clamped at 0, which only removes a
/// rounding-level negative when z ≈ z' (σ is monotone). Never NaN: z − z' can only overflow when z and z'
/// have opposite signs, and then the σ difference is not 0.
#[inline(always)]
fn bernoulli_divergence(z: f64, owner: f64) -> f64 {
    ((sigmoid_fast(z) - sigmoid_fast(owner)) * (z - owner)).max(0.0)
}

/// `KL(σ(z') ‖ σ(z))` for the owner's logit z' and θ's logit z: the Bregman divergence of the softplus,
/// `log σ(−z') − log σ(−z) − σ(z')·(z − z')`, clamped at 0 (rounding near z = z'; exactly 0 there).
/// Never NaN: the log-σ values are finite for finite logits, and the product is taken as 0 when σ(z') is
/// 0, the only case where it could be 0·∞; z − z' = −∞ with σ(z') > 0 gives +∞, as it should (the owner
/// takes an action θ never does).
#[inline(always)]
pub(crate) fn bernoulli_directed_divergence(z: f64, owner: f64) -> f64 {
    let p_owner = sigmoid_fast(owner);
    let linear = if p_owner == 0.0 {
        0.0
    } else {
        p_owner * (z - owner)
    };
    (log_sigmoid_fast(-owner) - log_sigmoid_fast(-z) - linear).max(0.0)
}

/// σ(z) from `e^(−|z|)`: `1/(1 + e)` for z ≥ 0, `e/(1 + e)` below, branch-free.
#[inline(always)]
fn sigmoid_fast(z: f64) -> f64 {
    let e = exp_nonpositive_fused(-z.abs());
    let r = 1.0 / (1.0 + e);
    if z >= 0.0 { r } else { e * r }
}

/// `Σ log σ(z)` over a block in product form: `Σ min(z, 0) − log Π (1 + e^(−|z|))`, [`LANES`] lanes.
#[inline(always)]
fn log_sigmoid_sum(z: &[f64]) -> f64 {
    let mut linear = [0.0f64; LANES];
    let mut product = [1.0f64; LANES];
    let mut chunks = z.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            linear[l] += c[l].min(0.0);
            product[l] *= one_plus_exp_nonpositive_fused(-c[l].abs());
        }
    }
    // The last partial chunk as one more vector step, padded with z = +∞: min(+∞, 0) adds +0.0 to a lane
    // (which starts at +0.0 and gains only non-positive terms, so is never −0.0) and 1 + e^(−∞) = 1
    // multiplies it by 1, so each lane is what the step-by-step remainder loop gave, bit for bit, without
    // its scalar exp (that loop's scalar code drew about a tenth of a mountain-car run's profile samples;
    // the run got about 4 % faster).
    if !chunks.remainder().is_empty() {
        let c = padded_lanes(chunks.remainder(), f64::INFINITY);
        for l in 0..LANES {
            linear[l] += c[l].min(0.0);
            product[l] *= one_plus_exp_nonpositive_fused(-c[l].abs());
        }
    }
    let p = product;
    // One log per block: the lanes' products multiply to at most 2^len (finite for len < 1024).
    let product = ((p[0] * p[1]) * (p[2] * p[3])) * ((p[4] * p[5]) * (p[6] * p[7]));
    pairwise(linear) - libm::log(product)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Σ log π_θ over steps by `Policy::log_prob` (libm's log1p/exp through `log_sigmoid_fast`'s own
    /// formula would share code; this goes step by step) with compensated summation: the reference.
    fn reference_sum(policy: Policy, theta: &[f64], features: &[f64], actions: &[usize]) -> f64 {
        let k = policy.feature_dim();
        let (mut sum, mut carry) = (0.0f64, 0.0f64);
        for (x, &a) in features.chunks_exact(k).zip(actions) {
            let v = policy.log_prob(theta, x, a).expect("valid step") - carry;
            let t = sum + v;
            carry = (t - sum) - v;
            sum = t;
        }
        sum
    }

    fn block_sum(policy: Policy, theta: &[f64], features: &[f64], actions: &[usize]) -> f64 {
        let mut columns = StepColumns::new(policy);
        columns.extend(features, actions);
        let mut buf = vec![0.0; actions.len()];
        binary_block_sum(
            policy,
            theta,
            &columns,
            (features, actions),
            0,
            actions.len(),
            &mut buf,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The column-layout block sum against the step-by-step reference, for blocks of 1 to 300 steps
        /// (every remainder modulo LANES) and both logistic families. Tolerance: the documented bound
        /// 3b·1.1e-16 of absolute error per block of b steps, plus the reference's own rounding of each
        /// step (≤ 4 ulp of |log π| by `log_sigmoid_fast`'s contract).
        #[test]
        fn block_sums_match_the_step_by_step_reference(
            len in 1usize..300,
            k in 1usize..10,
            choices in 1usize..4,
            seed in any::<u64>(),
            scale in prop::sample::select(vec![0.1, 1.0, 10.0, 200.0]),
        ) {
            use rand::{RngExt, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            for policy in [Policy::logistic(k), Policy::factored_logistic(choices, k)] {
                let policy = policy.expect("valid");
                let theta: Vec<f64> =
                    (0..policy.num_parameters()).map(|_| scale * rng.random_range(-1.0..1.0)).collect();
                let features: Vec<f64> = (0..len * k).map(|_| rng.random_range(-2.0..2.0)).collect();
                let actions: Vec<usize> =
                    (0..len).map(|_| rng.random_range(0..policy.num_actions())).collect();
                let got = block_sum(policy, &theta, &features, &actions);
                let want = reference_sum(policy, &theta, &features, &actions);
                let terms = (len * policy.num_actions().trailing_zeros() as usize) as f64;
                let tol = 3.0 * terms * 1.2e-16 + 4.0 * f64::EPSILON * want.abs();
                prop_assert!((got - want).abs() <= tol, "{} vs {} (tol {})", got, want, tol);
            }
        }

    /// The column-layout exact-KL block sum against the definition over joint actions,
    /// `Σ_t Σ_a (p_a − q_a)(log p_a − log q_a)` with p, q from `Policy::probabilities` (the O(2^c) sum the
    /// factorisation replaces), compensated. The owner is a second random θ whose logits go through
    /// `append_signed_logits` in blocks of 7 steps, so the block boundaries of owner and candidate differ.
    /// Tolerance: each Bernoulli term is within ≈ 4·2⁻⁵³·|z − z'| (σ by a few-ulp exp) and the joint sum
    /// in the reference carries a like error per action; 1e-13 relative to the sum of |z − z'| covers both
    /// with room (a wrong formula is off by O(1) relative).
    #[test]
    fn exact_kl_block_sums_match_the_joint_action_definition(
        len in 1usize..300,
        k in 1usize..6,
        choices in 1usize..4,
        seed in any::<u64>(),
        scale in prop::sample::select(vec![0.1, 1.0, 10.0]),
    ) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        for policy in [Policy::logistic(k), Policy::factored_logistic(choices, k)] {
            let policy = policy.expect("valid");
            let p = policy.num_parameters();
            let theta: Vec<f64> = (0..p).map(|_| scale * rng.random_range(-1.0..1.0)).collect();
            let owner: Vec<f64> = (0..p).map(|_| scale * rng.random_range(-1.0..1.0)).collect();
            let features: Vec<f64> = (0..len * k).map(|_| rng.random_range(-2.0..2.0)).collect();
            let actions: Vec<usize> =
                (0..len).map(|_| rng.random_range(0..policy.num_actions())).collect();
            let mut columns = StepColumns::new(policy);
            columns.extend(&features, &actions);
            let c = policy.num_actions().trailing_zeros() as usize;
            let mut owner_logits = vec![Vec::new(); c];
            append_signed_logits(
                policy, &owner, &columns, (&features, &actions), (0, len), &mut [0.0; 7],
                &mut owner_logits,
            );
            let mut buf = vec![0.0; len];
            let got = binary_block_kl(
                policy, &theta, &columns, (&owner_logits, false), (&features, &actions), (0, len),
                &mut buf,
            );
            let directed = binary_block_kl(
                policy, &theta, &columns, (&owner_logits, true), (&features, &actions), (0, len),
                &mut buf,
            );
            let a = policy.num_actions();
            let (mut pt, mut qt) = (vec![0.0; a], vec![0.0; a]);
            let (mut want, mut carry, mut spread) = (0.0f64, 0.0f64, 0.0f64);
            // KL(owner ‖ θ) over the joint actions, summed plainly (its terms have both signs).
            let mut want_directed = 0.0f64;
            for x in features.chunks_exact(k) {
                policy.probabilities(&theta, x, &mut pt).expect("valid");
                policy.probabilities(&owner, x, &mut qt).expect("valid");
                for (pa, qa) in pt.iter().zip(&qt) {
                    let v = (pa - qa) * (pa.ln() - qa.ln()) - carry;
                    let t = want + v;
                    carry = (t - want) - v;
                    want = t;
                    want_directed += qa * (qa.ln() - pa.ln());
                }
                for f in 0..c {
                    let w = |th: &[f64]| (0..k).map(|d| th[f * k + d] * x[d]).sum::<f64>();
                    spread += (w(&theta) - w(&owner)).abs();
                }
            }
            prop_assert!(got >= 0.0);
            let tol = 1e-13 * (1.0 + spread);
            prop_assert!((got - want).abs() <= tol, "{} vs {} (tol {})", got, want, tol);
            // The directed form: the joint sum over 2^c actions above, the per-choice Bernoulli sum in
            // the code (the KL of independent choices adds up); the plain reference sum has rounding
            // of its own, of the order of its terms' size, hence the looser scale.
            prop_assert!(directed >= 0.0);
            let tol_directed = 1e-12 * (1.0 + spread + want);
            prop_assert!(
                (directed - want_directed).abs() <= tol_directed,
                "{} vs {} (tol {})", directed, want_directed, tol_directed
            );
            // The owner's own θ is at exactly 0, in both forms.
            for directed in [false, true] {
                let same = binary_block_kl(
                    policy, &owner, &columns, (&owner_logits, directed), (&features, &actions),
                    (0, len), &mut buf,
                );
                prop_assert_eq!(same.to_bits(), 0f64.to_bits());
            }
        }
    }
    }

    /// Logits whose plain dot product overflows are repaired, as by the row-major path: θ = (1e10, 1e10)
    /// and x = (1e300, −1e300) give ∞ − ∞ = NaN in plain arithmetic but θ·x = 0 exactly, so
    /// log π = −ln 2 for either action; x = (1e300, −0.5e300) is a true +∞·… overflow (5e309), so
    /// log π is 0 for action 1 and −∞ for action 0.
    #[test]
    fn overflowing_logits_are_repaired() {
        let policy = Policy::logistic(2).expect("valid");
        let theta = [1e10, 1e10];
        for a in [0, 1] {
            let got = block_sum(policy, &theta, &[1e300, -1e300], &[a]);
            assert!(
                (got + std::f64::consts::LN_2).abs() < 1e-15,
                "action {a}: {got}"
            );
            // Inside a longer block (the vector path) as well: 9 ordinary steps around it.
            let mut features = vec![0.25; 18];
            features[8..10].copy_from_slice(&[1e300, -1e300]);
            let actions = [a; 9];
            let got = block_sum(policy, &theta, &features, &actions);
            let want = reference_sum(policy, &theta, &features, &actions);
            assert!(
                (got - want).abs() < 1e-9 * want.abs(),
                "action {a}: {got} vs {want}"
            );
        }
        let favoured = block_sum(policy, &theta, &[1e300, -0.5e300], &[1]);
        assert!(favoured.to_bits() == 0f64.to_bits() || favoured.to_bits() == (-0f64).to_bits());
        let other = block_sum(policy, &theta, &[1e300, -0.5e300], &[0]);
        assert!(other.is_infinite() && other < 0.0, "{other}");
    }

    #[test]
    fn columns_follow_extend_and_truncate() {
        let policy = Policy::factored_logistic(2, 2).expect("valid");
        let mut columns = StepColumns::new(policy);
        columns.extend(&[1.0, 2.0, 3.0, 4.0], &[0b10, 0b01]);
        // Choice 0 is bit 0 (set at step 1), choice 1 bit 1 (set at step 0).
        let want = [[-1.0, 3.0], [-2.0, 4.0], [1.0, -3.0], [2.0, -4.0]];
        assert_eq!(columns.signed, want.map(|c| c.to_vec()).to_vec());
        columns.truncate(1);
        assert_eq!(columns.signed, want.map(|c| c[..1].to_vec()).to_vec());
        assert!(!StepColumns::new(Policy::softmax(3, 2).expect("valid")).is_active());
    }
}
