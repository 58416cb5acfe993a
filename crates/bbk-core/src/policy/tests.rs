#![allow(clippy::unwrap_used, clippy::float_cmp)]

use super::*;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn kinds() -> Vec<Policy> {
    vec![
        Policy::logistic(3).unwrap(),
        Policy::softmax(2, 3).unwrap(),
        Policy::softmax(4, 3).unwrap(),
        Policy::factored_logistic(1, 3).unwrap(),
        Policy::factored_logistic(3, 3).unwrap(),
    ]
}

fn uniform(rng: &mut Pcg64, n: usize, scale: f64) -> Vec<f64> {
    (0..n)
        .map(|_| scale * (2.0 * rng.random::<f64>() - 1.0))
        .collect()
}

/// Relative difference in units of f64::EPSILON.
fn rel_eps(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs().max(f64::MIN_POSITIVE) / f64::EPSILON
    }
}

fn naive_dot(w: &[f64], x: &[f64]) -> f64 {
    w.iter().zip(x).map(|(a, b)| a * b).sum()
}

/// Probabilities straight from the definitions, no stabilisation.
fn naive_probabilities(policy: &Policy, theta: &[f64], x: &[f64]) -> Vec<f64> {
    let k = policy.feature_dim();
    let rows: Vec<&[f64]> = theta.chunks(k).collect();
    match policy.kind() {
        PolicyKind::Softmax { actions } => {
            let e: Vec<f64> = (0..actions)
                .map(|a| {
                    if a == 0 {
                        1.0
                    } else {
                        naive_dot(rows[a - 1], x).exp()
                    }
                })
                .collect();
            let s: f64 = e.iter().sum();
            e.iter().map(|v| v / s).collect()
        }
        _ => (0..policy.num_actions())
            .map(|a| {
                rows.iter()
                    .enumerate()
                    .map(|(j, w)| {
                        let z = naive_dot(w, x);
                        let sign = if (a >> j) & 1 == 1 { 1.0 } else { -1.0 };
                        1.0 / (1.0 + (-sign * z).exp())
                    })
                    .product()
            })
            .collect(),
    }
}

/// Distance in units of the last place (0 for equal values, counts across subnormals exactly).
fn ulps(a: f64, b: f64) -> u64 {
    if a == b {
        return 0;
    }
    let key = |v: f64| {
        let bits = v.to_bits() as i64;
        if bits < 0 { i64::MIN - bits } else { bits }
    };
    key(a).abs_diff(key(b))
}

/// The log-σ block sums' factor 1 + e^x against libm's exp: the error `(got − 1) − e^x` (got − 1 is
/// exact, as got ∈ [1, 2]) within one ulp of a value in [1, 2], 2⁻⁵², the function's documented bound
/// (the measure includes libm's own error, under an ulp of e^x ≤ 1, i.e. half an ulp here). A wrong coefficient of the
/// polynomial (even the last, 2.5e-8, off by 1 %: 2.5e-10·(ln2/2)¹¹ = 2e-15 ≈ 9 ulp at |r| = ln2/2) or a
/// reduction off by one k fails it.
#[test]
fn one_plus_exp_matches_libm_within_an_ulp_of_the_result() {
    let ulp = f64::EPSILON; // 2⁻⁵², an ulp of [1, 2)
    let mut rng = Pcg64::seed_from_u64(12);
    let mut worst = (0.0f64, 0.0f64);
    let mut check = |x: f64| {
        let got = one_plus_exp_nonpositive_fused(x);
        let error = ((got - 1.0) - libm::exp(x)).abs() / ulp;
        assert!(error <= 1.0, "x = {x}: {got:e}, {error} ulp");
        if error > worst.0 {
            worst = (error, x);
        }
    };
    let mut x = -800.0;
    while x <= 0.0 {
        check(x);
        x += 0.00371;
    }
    for _ in 0..300_000 {
        check(-10f64.powf(rng.random_range(-20.0..3.0)));
        check(rng.random_range(-2.0..0.0));
    }
    for x in [
        0.0, -0.0, -5e-324, -0.34657, -0.34658, -37.0, -38.0, -700.0, -745.2, -1e300,
    ] {
        check(x);
    }
    assert_eq!(one_plus_exp_nonpositive_fused(0.0), 2.0);
    assert_eq!(one_plus_exp_nonpositive_fused(-38.0), 1.0);
    assert_eq!(one_plus_exp_nonpositive_fused(f64::NEG_INFINITY), 1.0);
    eprintln!(
        "one_plus_exp_nonpositive_fused: worst {} ulp at x = {}",
        worst.0, worst.1
    );
}

#[test]
fn fast_log_sigmoid_matches_libm_within_a_few_ulp() {
    let mut rng = Pcg64::seed_from_u64(11);
    let mut worst = (0u64, 0.0f64);
    let mut check = |z: f64| {
        let (fast, reference) = (log_sigmoid_fast(z), log_sigmoid(z));
        let u = ulps(fast, reference);
        // Normal results within 4 ulp; subnormal ones (−e^−z for z > 708) within 2 ulp of 2⁻¹⁰⁷⁴.
        let limit = if reference.abs() >= f64::MIN_POSITIVE {
            4
        } else {
            2
        };
        assert!(
            u <= limit,
            "z = {z}: fast {fast:e} vs libm {reference:e}, {u} ulp"
        );
        if u > worst.0 {
            worst = (u, z);
        }
    };
    // Dense grid over the whole interesting range, random points at every scale, and the tails.
    let mut z = -800.0;
    while z <= 800.0 {
        check(z);
        z += 0.0137;
    }
    for _ in 0..200_000 {
        let magnitude = 10f64.powf(rng.random_range(-20.0..3.0));
        check(if rng.random::<bool>() {
            magnitude
        } else {
            -magnitude
        });
        check(rng.random_range(-40.0..40.0));
    }
    for z in [
        0.0,
        -0.0,
        1e-300,
        -1e-300,
        5e-324,
        0.34657,
        0.34658,
        0.881373587,
        0.881373588,
        36.7,
        37.5,
        700.0,
        708.0,
        709.0,
        744.0,
        745.0,
        745.2,
        746.0,
        1e4,
        1e300,
        -708.0,
        -745.0,
        -1e4,
        -1e300,
        f64::MAX,
        f64::MIN,
    ] {
        check(z);
    }
    assert_eq!(log_sigmoid_fast(f64::INFINITY), 0.0);
    assert_eq!(log_sigmoid_fast(f64::NEG_INFINITY), f64::NEG_INFINITY);
    assert_eq!(log_sigmoid_fast(-1e300), -1e300);
    assert_eq!(log_sigmoid_fast(800.0), 0.0);
    eprintln!("log_sigmoid_fast: worst {} ulp at z = {}", worst.0, worst.1);
    assert!(worst.0 <= 4, "worst {worst:?}");
}

#[test]
fn log_sigmoid_matches_naive_in_moderate_range() {
    let mut worst = 0.0f64;
    for i in 0..=4200 {
        let z = -20.0 + i as f64 * 0.005; // [−20, 1]
        let naive = (1.0 / (1.0 + (-z).exp())).ln();
        worst = worst.max(rel_eps(log_sigmoid(z), naive));
    }
    // The naive formula itself carries a few ulp of error.
    assert!(worst < 8.0, "worst relative error {worst} eps");
}

#[test]
fn log_sigmoid_tails_are_exact_asymptotics() {
    for i in 0..2000 {
        let z = 37.0 + i as f64 * 0.35; // up to ≈ 737, where e^−z becomes subnormal
        // ln σ(z) = −e^−z + e^−2z/2 − …: the correction is below half an ulp.
        assert!(
            rel_eps(log_sigmoid(z), -(-z).exp()) <= 1.0,
            "z = {z}: {} vs {}",
            log_sigmoid(z),
            -(-z).exp()
        );
        // ln σ(−z) = −z − e^−z + …
        assert!(rel_eps(log_sigmoid(-z), -z - (-z).exp()) <= 1.0, "z = −{z}");
    }
    for z in [40.0, 1e3, 1e10, 1e300, f64::MAX] {
        assert_eq!(log_sigmoid(-z), -z);
    }
    assert_eq!(log_sigmoid(40.0), -(-40f64).exp());
    for z in [746.0, 1e3, 1e10, 1e300, f64::MAX] {
        assert_eq!(log_sigmoid(z), 0.0); // −e^−z underflows
    }
    assert_eq!(log_sigmoid(f64::INFINITY), 0.0);
    assert_eq!(log_sigmoid(f64::NEG_INFINITY), f64::NEG_INFINITY);
    assert!(log_sigmoid(f64::NAN).is_nan());
    assert_eq!(log_sigmoid(0.0), -core::f64::consts::LN_2);
    // Near zero: ln σ(z) = −ln 2 + z/2 − z²/8 + …
    let z = 1e-9;
    assert!(rel_eps(log_sigmoid(z), -core::f64::consts::LN_2 + z / 2.0) <= 1.0);
}

#[test]
fn sigmoid_is_accurate_in_both_tails() {
    for i in 0..1000 {
        let z = -700.0 + i as f64 * 0.7;
        let reference = if z < 0.0 {
            z.exp() / (1.0 + z.exp())
        } else {
            1.0 / (1.0 + (-z).exp())
        };
        assert!(rel_eps(sigmoid(z), reference) <= 2.0);
        assert!(rel_eps(sigmoid(z) + sigmoid(-z), 1.0) <= 2.0);
    }
}

#[test]
fn policies_match_naive_definitions_and_sum_to_one() {
    let mut rng = Pcg64::seed_from_u64(11);
    let mut worst_log = 0.0f64;
    for policy in kinds() {
        let (p, k, n) = (
            policy.num_parameters(),
            policy.feature_dim(),
            policy.num_actions(),
        );
        for _ in 0..300 {
            let theta = uniform(&mut rng, p, 3.0);
            let x = uniform(&mut rng, k, 2.0);
            let naive = naive_probabilities(&policy, &theta, &x);
            let mut probs = vec![0.0; n];
            policy.probabilities(&theta, &x, &mut probs).unwrap();
            let total: f64 = probs.iter().sum();
            assert!(
                (total - 1.0).abs() <= 4.0 * f64::EPSILON,
                "{policy:?}: sum {total}"
            );
            for a in 0..n {
                assert!(rel_eps(probs[a], naive[a]) < 64.0, "{policy:?} a={a}");
                let lp = policy.log_prob(&theta, &x, a).unwrap();
                worst_log =
                    worst_log.max((lp - naive[a].ln()).abs() / naive[a].ln().abs().max(1.0));
            }
        }
    }
    assert!(worst_log < 1e-13, "worst log-prob error {worst_log}");
}

#[test]
fn two_action_softmax_is_the_logistic_policy() {
    let mut rng = Pcg64::seed_from_u64(5);
    let (logistic, softmax) = (Policy::logistic(4).unwrap(), Policy::softmax(2, 4).unwrap());
    for _ in 0..1000 {
        let theta = uniform(&mut rng, 4, 20.0);
        let x = uniform(&mut rng, 4, 2.0);
        for a in 0..2 {
            let (l, s) = (
                logistic.log_prob(&theta, &x, a).unwrap(),
                softmax.log_prob(&theta, &x, a).unwrap(),
            );
            assert!(
                (l - s).abs() <= 4.0 * f64::EPSILON * l.abs().max(1.0),
                "{l} vs {s}"
            );
        }
        assert_eq!(
            logistic.act_deterministic(&theta, &x).unwrap(),
            softmax.act_deterministic(&theta, &x).unwrap()
        );
    }
}

#[test]
fn logistic_is_bitwise_the_one_choice_factored_policy() {
    let mut rng = Pcg64::seed_from_u64(6);
    let (logistic, factored) = (
        Policy::logistic(3).unwrap(),
        Policy::factored_logistic(1, 3).unwrap(),
    );
    for _ in 0..500 {
        let theta = uniform(&mut rng, 3, 50.0);
        let x = uniform(&mut rng, 3, 2.0);
        for a in 0..2 {
            assert_eq!(
                logistic.log_prob(&theta, &x, a).unwrap().to_bits(),
                factored.log_prob(&theta, &x, a).unwrap().to_bits()
            );
        }
        let (mut p, mut q) = ([0.0; 2], [0.0; 2]);
        logistic.probabilities(&theta, &x, &mut p).unwrap();
        factored.probabilities(&theta, &x, &mut q).unwrap();
        assert_eq!(p, q);
    }
}

/// Features with ordinary values and a few rows that overflow the plain dot product.
fn steps_for(policy: &Policy, rng: &mut Pcg64, steps: usize) -> (Vec<f64>, Vec<usize>) {
    let k = policy.feature_dim();
    let mut features = uniform(rng, steps * k, 3.0);
    for t in (0..steps).step_by(7) {
        features[t * k] = 1e300;
        if k > 1 {
            features[t * k + 1] = -1e300;
        }
    }
    let actions = (0..steps)
        .map(|_| (rng.random::<f64>() * policy.num_actions() as f64) as usize)
        .collect();
    (features, actions)
}

#[test]
fn batch_forms_equal_the_scalar_loop_bit_for_bit() {
    let mut rng = Pcg64::seed_from_u64(21);
    for policy in kinds() {
        let (p, k) = (policy.num_parameters(), policy.feature_dim());
        let steps = 1300; // several blocks of the many-θ loop, the last one partial
        let (features, actions) = steps_for(&policy, &mut rng, steps);
        let mut thetas = uniform(&mut rng, 5 * p, 4.0);
        thetas[p..2 * p].iter_mut().for_each(|t| *t *= 1e300); // huge θ: rescaled path
        let lengths = [0, 1, 700, 0, 599];
        let mut many = vec![0.0; 5 * steps];
        policy
            .log_prob_batch_many(&thetas, &features, &actions, &mut many)
            .unwrap();
        let mut sums_many = vec![0.0; 5 * lengths.len()];
        policy
            .log_prob_sums_many(&thetas, &features, &actions, &lengths, &mut sums_many)
            .unwrap();
        for (c, theta) in thetas.chunks(p).enumerate() {
            let mut one = vec![0.0; steps];
            policy
                .log_prob_batch(theta, &features, &actions, &mut one)
                .unwrap();
            for t in 0..steps {
                let scalar = policy
                    .log_prob(theta, &features[t * k..(t + 1) * k], actions[t])
                    .unwrap();
                assert!(!scalar.is_nan() && scalar <= 0.0);
                assert_eq!(scalar.to_bits(), one[t].to_bits(), "{policy:?} c={c} t={t}");
                assert_eq!(scalar.to_bits(), many[c * steps + t].to_bits());
            }
            let mut sums = vec![0.0; lengths.len()];
            policy
                .log_prob_sums(theta, &features, &actions, &lengths, &mut sums)
                .unwrap();
            let mut start = 0;
            for (i, &len) in lengths.iter().enumerate() {
                let expected = one[start..start + len].iter().fold(0.0, |s, v| s + v);
                assert_eq!(sums[i].to_bits(), expected.to_bits());
                assert_eq!(
                    sums_many[c * lengths.len() + i].to_bits(),
                    expected.to_bits()
                );
                start += len;
            }
        }
    }
}

#[test]
fn deterministic_action_is_the_argmax_of_the_probabilities() {
    let mut rng = Pcg64::seed_from_u64(8);
    for policy in kinds() {
        let n = policy.num_actions();
        let mut probs = vec![0.0; n];
        for i in 0..2000 {
            let mut theta = uniform(&mut rng, policy.num_parameters(), 3.0);
            if i % 10 == 0 {
                theta.iter_mut().for_each(|t| *t = t.round()); // integer weights: frequent exact ties
            }
            let x: Vec<f64> = uniform(&mut rng, policy.feature_dim(), 2.0)
                .iter()
                .map(|v| if i % 10 == 0 { v.round() } else { *v })
                .collect();
            policy.probabilities(&theta, &x, &mut probs).unwrap();
            let act = policy.act_deterministic(&theta, &x).unwrap();
            let best = probs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let first_best = probs.iter().position(|&v| v == best).unwrap();
            // Exact argmax with lowest-index ties, unless rounding made distinct logits equally probable.
            assert!(
                act == first_best || probs[act] == best,
                "{policy:?}: act {act}, probs {probs:?}"
            );
        }
        // All-zero θ: every action equally likely, the lowest index wins.
        let zero = vec![0.0; policy.num_parameters()];
        let x = vec![1.0; policy.feature_dim()];
        assert_eq!(policy.act_deterministic(&zero, &x).unwrap(), 0);
    }
}

/// 0.999 quantiles of χ² with 1, 3 and 7 degrees of freedom.
fn chi2_999(df: usize) -> f64 {
    match df {
        1 => 10.828,
        3 => 16.266,
        7 => 24.322,
        _ => unreachable!("not tabulated"),
    }
}

#[test]
fn sampling_frequencies_match_probabilities() {
    let mut rng = Pcg64::seed_from_u64(2024);
    let cases = [
        (Policy::logistic(2).unwrap(), vec![0.3, -0.8]),
        (
            Policy::softmax(4, 2).unwrap(),
            vec![0.5, 0.1, -0.4, 0.7, 1.0, -1.0],
        ),
        (
            Policy::factored_logistic(3, 2).unwrap(),
            vec![0.5, 0.2, -1.0, 0.3, 0.0, 0.0],
        ),
    ];
    let x = [1.0, 0.6];
    let draws = 200_000;
    for (policy, theta) in cases {
        let n = policy.num_actions();
        let mut probs = vec![0.0; n];
        policy.probabilities(&theta, &x, &mut probs).unwrap();
        let mut counts = vec![0usize; n];
        for _ in 0..draws {
            counts[policy.sample(&theta, &x, &mut rng).unwrap()] += 1;
        }
        let chi2: f64 = counts
            .iter()
            .zip(&probs)
            .map(|(&c, &p)| {
                let e = p * draws as f64;
                (c as f64 - e).powi(2) / e
            })
            .sum();
        assert!(
            chi2 < chi2_999(n - 1),
            "{policy:?}: χ² = {chi2}, counts {counts:?}"
        );
    }
}

#[test]
fn sampling_respects_degenerate_distributions() {
    let mut rng = Pcg64::seed_from_u64(1);
    // Logits 0, 1e4, −1e4: action 1 has probability 1 to double precision.
    let policy = Policy::softmax(3, 1).unwrap();
    for _ in 0..1000 {
        assert_eq!(policy.sample(&[1e4, -1e4], &[1.0], &mut rng).unwrap(), 1);
    }
    let factored = Policy::factored_logistic(2, 1).unwrap();
    for _ in 0..1000 {
        assert_eq!(
            factored.sample(&[1e4, -1e4], &[1.0], &mut rng).unwrap(),
            0b01
        );
    }
}

#[test]
fn overflowing_dot_products_are_rescaled() {
    // Plain θ·x is ∞ − ∞ = NaN; the true value is 3.
    let theta = [1e300, 1e300, 1.0];
    let x = [1e10, -1e10, 3.0];
    let logistic = Policy::logistic(3).unwrap();
    assert_eq!(
        logistic.log_prob(&theta, &x, 1).unwrap(),
        log_sigmoid_fast(3.0)
    );
    assert_eq!(
        logistic.log_prob(&theta, &x, 0).unwrap(),
        log_sigmoid_fast(-3.0)
    );
    assert_eq!(logistic.act_deterministic(&theta, &x).unwrap(), 1);

    let softmax = Policy::softmax(3, 3).unwrap();
    let rows = [1e300, 1e300, 1.0, 1e300, 1e300, 0.0]; // logits 0, 3, 0
    let direct = Policy::softmax(3, 1).unwrap();
    for a in 0..3 {
        let expected = direct.log_prob(&[3.0, 0.0], &[1.0], a).unwrap();
        let got = softmax.log_prob(&rows, &x, a).unwrap();
        assert!((got - expected).abs() < 1e-15, "a={a}: {got} vs {expected}");
    }
    let mut p = [0.0; 3];
    softmax.probabilities(&rows, &x, &mut p).unwrap();
    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert_eq!(softmax.act_deterministic(&rows, &x).unwrap(), 1);

    // True logit 1e600 is beyond f64: probabilities 1 and 0, log-probabilities 0 and −∞ (true value −1e600).
    let big = Policy::logistic(1).unwrap();
    assert_eq!(big.log_prob(&[1e300], &[1e300], 1).unwrap(), 0.0);
    assert_eq!(
        big.log_prob(&[1e300], &[1e300], 0).unwrap(),
        f64::NEG_INFINITY
    );
    let s2 = Policy::softmax(2, 1).unwrap();
    assert_eq!(s2.log_prob(&[1e300], &[1e300], 1).unwrap(), 0.0);
    assert_eq!(
        s2.log_prob(&[1e300], &[1e300], 0).unwrap(),
        f64::NEG_INFINITY
    );
    // Finite but huge: log-probability ≈ −1e300, still finite.
    assert_eq!(
        big.log_prob(&[1e150], &[1e150], 0).unwrap(),
        -(1e150 * 1e150)
    );
    assert_eq!(
        s2.log_prob(&[1e150], &[1e150], 0).unwrap(),
        -(1e150 * 1e150)
    );
}

#[test]
fn constructors_reject_bad_shapes() {
    assert!(matches!(Policy::logistic(0), Err(Error::Empty { .. })));
    assert!(matches!(
        Policy::softmax(1, 3),
        Err(Error::InvalidParameter {
            name: "actions",
            ..
        })
    ));
    assert!(matches!(
        Policy::factored_logistic(0, 3),
        Err(Error::InvalidParameter {
            name: "choices",
            ..
        })
    ));
    assert!(matches!(
        Policy::factored_logistic(31, 3),
        Err(Error::InvalidParameter {
            name: "choices",
            ..
        })
    ));
    // More parameters than the documented maximum (here also more than usize holds): refused by name.
    assert!(matches!(
        Policy::softmax(usize::MAX, 2),
        Err(Error::TooLarge {
            what: "policy parameters (weight rows × features)",
            ..
        })
    ));
    // 1001 × 1000 weights is one row too many; 1000 × 1000 is the limit itself.
    assert!(matches!(
        Policy::softmax(1002, 1000),
        Err(Error::TooLarge { .. })
    ));
    assert!(Policy::softmax(1001, 1000).is_ok());
    let p = Policy::factored_logistic(30, 2).unwrap();
    assert_eq!((p.num_actions(), p.num_parameters()), (1 << 30, 60));
}

#[test]
fn calls_reject_bad_inputs_with_typed_errors() {
    let policy = Policy::softmax(3, 2).unwrap();
    let theta = [0.1, 0.2, 0.3, 0.4];
    let x = [1.0, 2.0];
    assert!(matches!(
        policy.log_prob(&theta[..3], &x, 0),
        Err(Error::DimensionMismatch {
            expected: 4,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        policy.log_prob(&[0.1, f64::NAN, 0.3, 0.4], &x, 0),
        Err(Error::NonFinite { index: 1, .. })
    ));
    assert!(matches!(
        policy.log_prob(&theta, &[1.0, f64::INFINITY], 0),
        Err(Error::NonFinite { index: 1, .. })
    ));
    assert!(matches!(
        policy.log_prob(&theta, &x, 3),
        Err(Error::OutOfDomain { .. })
    ));
    assert!(matches!(
        policy.probabilities(&theta, &x, &mut [0.0; 2]),
        Err(Error::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    let features = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    let mut out = [0.0; 3];
    assert!(matches!(
        policy.log_prob_batch(&theta, &features[..5], &[0, 1, 2], &mut out),
        Err(Error::DimensionMismatch { .. })
    ));
    assert!(matches!(
        policy.log_prob_batch(&theta, &features, &[0, 1], &mut out),
        Err(Error::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        policy.log_prob_batch(&theta, &features, &[0, 1, 7], &mut out),
        Err(Error::OutOfDomain {
            index: 2,
            value: 7.0,
            ..
        })
    ));
    assert!(matches!(
        policy.log_prob_batch(&theta, &features, &[0, 1, 2], &mut out[..2]),
        Err(Error::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    let mut bad = features;
    bad[4] = f64::NEG_INFINITY;
    assert!(matches!(
        policy.log_prob_batch(&theta, &bad, &[0, 1, 2], &mut out),
        Err(Error::NonFinite { index: 4, .. })
    ));
    assert!(matches!(
        policy.log_prob_batch_many(&theta[..3], &features, &[0, 1, 2], &mut out),
        Err(Error::DimensionMismatch { .. })
    ));
    assert!(matches!(
        policy.log_prob_sums(&theta, &features, &[0, 1, 2], &[1, 1], &mut [0.0; 2]),
        Err(Error::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        policy.log_prob_sums(
            &theta,
            &features,
            &[0, 1, 2],
            &[usize::MAX, 4],
            &mut [0.0; 2]
        ),
        Err(Error::DimensionMismatch { .. })
    ));
    assert!(matches!(
        policy.log_prob_sums_many(&theta, &features, &[0, 1, 2], &[3], &mut [0.0; 2]),
        Err(Error::DimensionMismatch {
            expected: 1,
            got: 2,
            ..
        })
    ));
    // Empty batches are fine.
    policy.log_prob_batch(&theta, &[], &[], &mut []).unwrap();
    policy
        .log_prob_batch_many(&[], &features, &[0, 1, 2], &mut [])
        .unwrap();
    let mut sums = [1.0];
    policy
        .log_prob_sums(&theta, &[], &[], &[0], &mut sums)
        .unwrap();
    assert_eq!(sums, [0.0]);
}

fn hostile_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
        1 => Just(1e300),
        1 => Just(-1e200),
        1 => Just(5e-324),
        2 => -1e308..1e308f64,
    ]
}

fn policy_strategy() -> impl Strategy<Value = Policy> {
    (0..3usize, 1..4usize, 2..5usize).prop_map(|(kind, k, n)| match kind {
        0 => Policy::logistic(k).unwrap(),
        1 => Policy::softmax(n, k).unwrap(),
        _ => Policy::factored_logistic(n - 1, k).unwrap(),
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn hostile_inputs_give_typed_errors_or_valid_log_probs(
        policy in policy_strategy(),
        steps in 0..6usize,
        theta_delta in prop_oneof![8 => Just(0isize), 1 => Just(-1isize), 1 => Just(1isize)],
        feature_delta in prop_oneof![8 => Just(0isize), 1 => Just(-1isize), 1 => Just(1isize)],
        action_delta in prop_oneof![8 => Just(0isize), 1 => Just(1isize)],
        extra_action in 0..3usize,
        values in prop::collection::vec(hostile_value(), 64),
        clean in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let (p, k, n) = (policy.num_parameters(), policy.feature_dim(), policy.num_actions());
        let theta_len = (p as isize + theta_delta).max(0) as usize;
        let feature_len = (steps as isize * k as isize + feature_delta).max(0) as usize;
        let action_len = (steps as isize + action_delta).max(0) as usize;
        let pick = |i: usize| {
            let v = values[i % values.len()];
            if clean && !v.is_finite() { 1.0 } else { v }
        };
        let theta: Vec<f64> = (0..theta_len).map(pick).collect();
        let features: Vec<f64> = (0..feature_len).map(|i| pick(i + 17)).collect();
        let mut rng = Pcg64::seed_from_u64(seed);
        let actions: Vec<usize> = (0..action_len)
            .map(|_| (rng.random::<f64>() * (n + extra_action) as f64) as usize)
            .collect();

        let wrong_length = theta_len != p || feature_len != steps * k || action_len != steps;
        let non_finite = theta.iter().chain(&features).any(|v| !v.is_finite());
        let bad_action = actions.iter().any(|&a| a >= n);

        let mut out = vec![0.0; steps];
        let result = policy.log_prob_batch(&theta, &features, &actions, &mut out);
        match &result {
            Ok(()) => {
                prop_assert!(!wrong_length && !non_finite && !bad_action);
                for &v in &out {
                    prop_assert!(!v.is_nan() && v <= 0.0, "log-prob {}", v);
                }
            }
            Err(Error::DimensionMismatch { .. }) => prop_assert!(wrong_length),
            Err(Error::NonFinite { .. }) => prop_assert!(non_finite),
            Err(Error::OutOfDomain { .. }) => prop_assert!(bad_action),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }

        // The many-θ and trajectory forms agree with it on valid input and fail alike on bad input.
        let thetas = [theta.clone(), theta.clone()].concat();
        let mut many = vec![0.0; (2 * theta_len / p) * steps];
        let many_result = policy.log_prob_batch_many(&thetas, &features, &actions, &mut many);
        let lengths = [steps / 2, steps - steps / 2];
        let mut sums = [0.0; 2];
        let sums_result = policy.log_prob_sums(&theta, &features, &actions, &lengths, &mut sums);
        prop_assert_eq!(sums_result.is_ok(), result.is_ok());
        if result.is_ok() {
            prop_assert!(many_result.is_ok());
            prop_assert!(many[..steps].iter().zip(&out).all(|(a, b)| a.to_bits() == b.to_bits()));
            prop_assert!(sums.iter().all(|s| !s.is_nan() && *s <= 0.0));
        }
        // Two copies of a θ of wrong length can still be a whole number of candidates (0 when θ is empty).
        // The batch forms only see the buffers: features and actions can describe a consistent number of
        // steps other than `steps` (e.g. 1 feature and 1 action for k = 1 when steps = 0).
        let steps_consistent = feature_len.is_multiple_of(k) && feature_len / k == action_len;
        let candidates = 2 * theta_len / p;
        let many_wrong = !(2 * theta_len).is_multiple_of(p)
            || !steps_consistent
            || (candidates > 0 && feature_len / k != steps); // `many` holds candidates × steps
        prop_assert_eq!(many_result.is_ok(), !many_wrong && !non_finite && !bad_action);

        // Single-step calls on the first row.
        if theta_len == p && k <= features.len() {
            let x = &features[..k];
            let ok = !non_finite || theta.iter().chain(x).all(|v| v.is_finite());
            let mut probs = vec![0.0; n];
            match policy.probabilities(&theta, x, &mut probs) {
                Ok(()) => {
                    prop_assert!(ok);
                    prop_assert!(probs.iter().all(|q| (0.0..=1.0).contains(q)));
                    let total: f64 = probs.iter().sum();
                    prop_assert!((total - 1.0).abs() < 1e-12, "sum {}", total);
                    let act = policy.act_deterministic(&theta, x).unwrap();
                    prop_assert!(act < n);
                    let s = policy.sample(&theta, x, &mut rng).unwrap();
                    prop_assert!(s < n && probs[s] > 0.0);
                    for a in 0..n {
                        let lp = policy.log_prob(&theta, x, a).unwrap();
                        prop_assert!(!lp.is_nan() && lp <= 0.0);
                    }
                }
                Err(Error::NonFinite { .. }) => {
                    prop_assert!(policy.act_deterministic(&theta, x).is_err());
                    prop_assert!(policy.sample(&theta, x, &mut rng).is_err());
                    prop_assert!(policy.log_prob(&theta, x, 0).is_err());
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }
    }
}

#[test]
fn block_sums_match_the_per_step_values() {
    // The behaviour kernel's per-block sums (product form for the logistic policy) against Σ of the
    // per-step log-probabilities: within 1e-15 per step absolute, bit for bit for the other kinds' lanes.
    let mut rng = Pcg64::seed_from_u64(21);
    for policy in kinds() {
        let (p, k) = (policy.num_parameters(), policy.feature_dim());
        for &(len, scale) in &[
            (1usize, 1.0),
            (3, 2.0),
            (256, 1.0),
            (255, 30.0),
            (100, 400.0),
        ] {
            let theta = uniform(&mut rng, p, scale);
            let features = uniform(&mut rng, len * k, 1.0);
            let actions: Vec<usize> = (0..len)
                .map(|_| (rng.random::<f64>() * policy.num_actions() as f64) as usize)
                .collect();
            let mut values = vec![0.0; len];
            policy
                .log_prob_batch(&theta, &features, &actions, &mut values)
                .unwrap();
            let reference: f64 = values.iter().sum();
            let mut buf = vec![0.0; len];
            let block = policy.block_log_prob_sum(&theta, &features, &actions, &mut buf);
            assert!(
                (block - reference).abs()
                    <= 1e-15 * len as f64 * (1.0 + reference.abs() / len as f64),
                "{policy:?} len {len} scale {scale}: {block} vs {reference}"
            );
        }
    }
}

/// `KL(Bernoulli(σ(owner)) ‖ Bernoulli(σ(z)))` the textbook way, `p log(p/q) + (1 − p) log((1 − p)/(1 − q))`,
/// with the logs of the probabilities from libm's log σ (`1 − q` itself would lose digits to cancellation
/// once q is near 1).
fn naive_bernoulli_kl(owner: f64, z: f64) -> f64 {
    let (p, not_p) = (sigmoid(owner), sigmoid(-owner));
    p * (log_sigmoid(owner) - log_sigmoid(z)) + not_p * (log_sigmoid(-owner) - log_sigmoid(-z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The directed Bernoulli divergence matches the textbook formula to 1e-12 (its rounding is that of
    /// log σ at O(|z|), against a result that is O((z − z')²) near z = z'), and its two directions add
    /// up to the symmetric one.
    #[test]
    fn directed_bernoulli_divergence_is_the_kl_and_its_directions_add_up(
        owner in -30.0f64..30.0,
        z in -30.0f64..30.0,
    ) {
        let forward = columns::bernoulli_directed_divergence(z, owner);
        let backward = columns::bernoulli_directed_divergence(owner, z);
        let naive = naive_bernoulli_kl(owner, z);
        prop_assert!(forward >= 0.0 && backward >= 0.0);
        prop_assert!((forward - naive).abs() <= 1e-12 * (1.0 + naive), "{forward} vs {naive}");
        let (p, q) = (sigmoid(z), sigmoid(owner));
        let symmetric = (p - q) * (z - owner);
        prop_assert!((forward + backward - symmetric).abs() <= 1e-12 * (1.0 + symmetric));
    }

    /// Any logits, huge ones included: never NaN, never negative, exactly 0 on the diagonal.
    #[test]
    fn directed_bernoulli_divergence_is_never_nan(owner in hostile_value(), z in hostile_value()) {
        prop_assume!(owner.is_finite() && z.is_finite());
        let d = columns::bernoulli_directed_divergence(z, owner);
        prop_assert!(d >= 0.0, "{d} at z = {z}, owner = {owner}");
        prop_assert_eq!(columns::bernoulli_directed_divergence(owner, owner), 0.0);
    }

    /// The directed KL of two softmax distributions matches Σ p log(p/q), and the two directions add
    /// up to the symmetric divergence the exact-KL estimator uses.
    #[test]
    fn directed_softmax_kl_matches_its_definition(
        a in prop::collection::vec(-20.0f64..20.0, 2..6),
        shift in prop::collection::vec(-5.0f64..5.0, 6),
    ) {
        let log_softmax = |logits: &[f64]| {
            let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let log_total = logits.iter().map(|l| (l - m).exp()).sum::<f64>().ln() + m;
            logits.iter().map(|l| l - log_total).collect::<Vec<_>>()
        };
        let b: Vec<f64> = a.iter().zip(&shift).map(|(x, s)| x + s).collect();
        let (lp, lq) = (log_softmax(&a), log_softmax(&b));
        let naive: f64 = lp.iter().zip(&lq).map(|(p, q)| p.exp() * (p - q)).sum();
        let forward = trajectory::directed_kl(&lp, &lq);
        let backward = trajectory::directed_kl(&lq, &lp);
        prop_assert!(forward >= 0.0 && (forward - naive.max(0.0)).abs() <= 1e-12 * (1.0 + naive.abs()));
        let symmetric = trajectory::symmetric_kl(&lp, &lq);
        prop_assert!((forward + backward - symmetric).abs() <= 1e-11 * (1.0 + symmetric));
        prop_assert_eq!(trajectory::directed_kl(&lp, &lp), 0.0);
    }
}

#[test]
fn directed_softmax_kl_keeps_the_mass_of_actions_the_owner_never_takes() {
    // The owner takes action 0 (action 1 underflowed to probability 0); θ takes each half the time:
    // KL(owner ‖ θ) = log 2, which a term-by-term non-negative form that skips the owner's impossible
    // actions would get wrong (Σ p (e^d − 1 − d) gives 1/2 − 1 + log 2, 0.5 short).
    let owner = [0.0, f64::NEG_INFINITY];
    let theta = [-std::f64::consts::LN_2, -std::f64::consts::LN_2];
    let d = trajectory::directed_kl(&owner, &theta);
    assert!((d - std::f64::consts::LN_2).abs() < 1e-15, "{d}");
    // θ never takes the owner's action: +∞; the other way round it is finite.
    assert_eq!(trajectory::directed_kl(&theta, &owner), f64::INFINITY);
    assert!(trajectory::directed_kl(&owner, &[0.0, f64::NEG_INFINITY]) == 0.0);
}
