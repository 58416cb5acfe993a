use super::*;
use crate::Error;
use crate::gp::{FitOptions, GpConfig};
use crate::kernel::{Dataset, Estimator, EvaluatedPolicy, Kernel, Matern52, Points};
use crate::policy::Policy;
use faer::Mat;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};

const ESTIMATORS: [Estimator; 4] = [
    Estimator::Paper,
    Estimator::PerStep,
    Estimator::ExactKl,
    Estimator::RaoBlackwellKl,
];

/// One policy of each family (the logistic families and the softmax take different paths through the
/// behaviour kernel): softmax with 3 actions (p = 4), logistic (p = 2), factored logistic with 2 choices
/// (p = 4), all over 2 features.
fn family(index: usize) -> Policy {
    match index {
        0 => Policy::softmax(3, 2),
        1 => Policy::logistic(2),
        _ => Policy::factored_logistic(2, 2),
    }
    .expect("valid")
}

/// `n` random evaluated policies, as the behaviour kernel's own tests make them: θ uniform in
/// [−1.5, 1.5]ᵖ, one to three trajectories of 1 to 12 steps with uniform features, each action sampled
/// from the policy that produced the trajectory.
fn random_data(
    policy: Policy,
    estimator: Estimator,
    n: usize,
    rng: &mut rand_pcg::Pcg64,
) -> BehaviorData {
    let (p, k) = (policy.num_parameters(), policy.feature_dim());
    let mut data = BehaviorData::new(policy, estimator);
    for _ in 0..n {
        let theta: Vec<f64> = (0..p).map(|_| rng.random_range(-1.5..1.5)).collect();
        let lengths: Vec<usize> = (0..rng.random_range(1..4))
            .map(|_| rng.random_range(1..13))
            .collect();
        let mut features = Vec::new();
        let mut actions = Vec::new();
        for _ in 0..lengths.iter().sum::<usize>() {
            let start = features.len();
            features.extend((0..k).map(|_| rng.random_range(-1.5..1.5)));
            actions.push(
                policy
                    .sample(&theta, &features[start..], rng)
                    .expect("valid"),
            );
        }
        data.push(EvaluatedPolicy {
            theta: &theta,
            features: &features,
            actions: &actions,
            lengths: &lengths,
        })
        .expect("valid policy");
    }
    data
}

/// Candidates: every other evaluated θ (at divergence exactly 0 from itself) and fresh random ones.
fn candidates(data: &BehaviorData, fresh: usize, rng: &mut rand_pcg::Pcg64) -> Points {
    let p = data.policy().num_parameters();
    let mut query = Points::new(p).expect("p ≥ 1");
    for j in (0..data.len()).step_by(2) {
        query.push(data.theta(j)).expect("finite");
    }
    for _ in 0..fresh {
        let theta: Vec<f64> = (0..p).map(|_| rng.random_range(-2.0..2.0)).collect();
        query.push(&theta).expect("finite");
    }
    query
}

// ---- The naive reference, pair by pair from the definitions. ----

/// `exp(−½ Σ_d ρ_d (x_d − y_d)²)`, the squared exponential's closed form.
fn se_reference(rho: &[f64], x: &[f64], y: &[f64]) -> f64 {
    let r2: f64 = (0..rho.len()).map(|d| rho[d] * (x[d] - y[d]).powi(2)).sum();
    (-0.5 * r2).exp()
}

/// `exp(−α·D)` between evaluated policies i and j, from the cached divergence.
fn behavior_gram_reference(alpha: f64, data: &BehaviorData, i: usize, j: usize) -> f64 {
    (-alpha * data.divergence(i, j)).exp()
}

/// `exp(−α·D)` between candidate θ and evaluated policy j, the divergence asked of the behaviour
/// kernel for that one candidate alone.
fn behavior_cross_reference(
    behavior: &BehaviorKernel,
    theta: &[f64],
    data: &BehaviorData,
    j: usize,
) -> f64 {
    let one = Points::from_rows(&[theta]).expect("finite");
    let mut d = Mat::<f64>::zeros(1, data.len());
    behavior
        .candidate_divergences(&one, data, d.as_mut())
        .expect("valid");
    (-behavior.alpha() * d[(0, j)]).exp()
}

/// Relative agreement to 1e-12. The reference and the kernels take the same divergences but round
/// the SE's weighted distance and both exponentials in their own order (`powi` against products, std's
/// exp against libm's): a few ulps on arguments below 10³ in magnitude, so under 1e-13 relative to
/// the value. A wrong formula (½ dropped, α or ρ misplaced, a swapped index, + for ×) moves values by
/// far more than that; exact zeros (D = ∞) must stay exactly zero.
fn close(actual: f64, expected: f64) -> bool {
    (actual - expected).abs() <= 1e-12 * expected.abs()
}

/// Both combinations over `data`, with α = `alpha` and precisions `rho`.
fn kernels(estimator: Estimator, alpha: f64, rho: &[f64]) -> (BehaviorTimesSe, BehaviorPlusSe) {
    let behavior = BehaviorKernel::new(alpha, estimator).expect("valid");
    let se = SquaredExponential::new(rho).expect("valid");
    (
        BehaviorTimesSe::from_parts(behavior.clone(), se.clone()),
        BehaviorPlusSe::from_parts(behavior, se),
    )
}

/// Checks `kernel`'s Gram, rows, cross-covariance and query diagonal against `combine` of the two
/// references, pair by pair.
fn check_against_reference<K>(
    kernel: &K,
    behavior: &BehaviorKernel,
    rho: &[f64],
    data: &BehaviorData,
    query: &Points,
    combine: fn(f64, f64) -> f64,
) where
    K: Kernel<Data = BehaviorData, Query = Points>,
{
    kernel.check_data(data).expect("fits");
    kernel.check_query(query, data).expect("fits");
    let (n, m) = (data.len(), query.len());
    let mut gram = Mat::<f64>::zeros(n, n);
    kernel.gram(data, gram.as_mut());
    for i in 0..n {
        for j in 0..n {
            let want = combine(
                behavior_gram_reference(behavior.alpha(), data, i, j),
                se_reference(rho, data.theta(i), data.theta(j)),
            );
            assert!(
                close(gram[(i, j)], want),
                "gram ({i}, {j}): {} vs {want}",
                gram[(i, j)]
            );
        }
        let mut row = vec![f64::NAN; i + 1];
        kernel.gram_row(data, i, &mut row);
        for (j, &v) in row.iter().enumerate() {
            assert!(close(v, gram[(i, j)]), "row {i}: {v} vs {}", gram[(i, j)]);
        }
    }
    let mut cross = Mat::<f64>::zeros(m, n);
    kernel.cross(query, data, cross.as_mut());
    for a in 0..m {
        for j in 0..n {
            let want = combine(
                behavior_cross_reference(behavior, query.row(a), data, j),
                se_reference(rho, query.row(a), data.theta(j)),
            );
            assert!(
                close(cross[(a, j)], want),
                "cross ({a}, {j}): {} vs {want}",
                cross[(a, j)]
            );
        }
    }
    let mut diagonal = vec![f64::NAN; m];
    kernel.query_diagonal(query, &mut diagonal);
    assert!(
        diagonal
            .iter()
            .all(|v| v.to_bits() == combine(1.0, 1.0).to_bits())
    );
}

#[test]
fn sum_and_product_match_the_naive_reference() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    for index in 0..3 {
        let policy = family(index);
        let p = policy.num_parameters();
        // Precisions that differ by dimension, so that a ρ applied to the wrong coordinate shows.
        let rho: Vec<f64> = (0..p).map(|d| 0.3 * (d + 1) as f64).collect();
        for estimator in ESTIMATORS {
            let data = random_data(policy, estimator, 7, &mut rng);
            let query = candidates(&data, 4, &mut rng);
            let (product, sum) = kernels(estimator, 0.7, &rho);
            let behavior = product.behavior().clone();
            check_against_reference(&product, &behavior, &rho, &data, &query, |a, b| a * b);
            check_against_reference(&sum, &behavior, &rho, &data, &query, |a, b| a + b);
        }
    }
}

#[test]
fn the_reference_is_not_trivially_satisfied() {
    // The data must exercise both factors: divergences that are neither all 0 nor all ∞, and θ's that
    // are not all equal, or the comparison above would pass for a kernel that ignored one side.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let data = random_data(family(0), Estimator::Paper, 7, &mut rng);
    let finite_positive = (0..7)
        .flat_map(|i| (0..i).map(move |j| (i, j)))
        .filter(|&(i, j)| {
            let d = data.divergence(i, j);
            d > 1e-3 && d.is_finite()
        })
        .count();
    assert!(finite_positive >= 10, "{finite_positive}");
    let (product, sum) = kernels(Estimator::Paper, 0.7, &[0.3, 0.6, 0.9, 1.2]);
    let (mut gp, mut gs) = (Mat::<f64>::zeros(7, 7), Mat::<f64>::zeros(7, 7));
    product.gram(&data, gp.as_mut());
    sum.gram(&data, gs.as_mut());
    let behavior_only = behavior_gram_reference(0.7, &data, 1, 0);
    assert!((gp[(1, 0)] - behavior_only).abs() > 1e-3);
    assert!((gs[(1, 0)] - behavior_only).abs() > 1e-3);
}

#[test]
fn on_parameters_over_points_is_the_inner_kernel() {
    let se = SquaredExponential::new(&[0.5, 2.0]).expect("valid");
    let lifted: OnParameters<_, Points> = OnParameters::new(se.clone());
    let x = Points::from_rows(&[[0.0, 1.0], [0.3, -0.2], [1.1, 0.4]]).expect("valid");
    let q = Points::from_rows(&[[0.2, 0.2], [-1.0, 3.0]]).expect("valid");
    let (mut a, mut b) = (Mat::<f64>::zeros(3, 3), Mat::<f64>::zeros(3, 3));
    se.gram(&x, a.as_mut());
    lifted.gram(&x, b.as_mut());
    assert_eq!(a, b);
    let (mut a, mut b) = (Mat::<f64>::zeros(2, 3), Mat::<f64>::zeros(2, 3));
    se.cross(&q, &x, a.as_mut());
    lifted.cross(&q, &x, b.as_mut());
    assert_eq!(a, b);
    assert_eq!(lifted.hyperparameters(), se.hyperparameters());
    assert_eq!(lifted.label(), "se");
}

fn names<K: Kernel>(kernel: &K) -> Vec<String> {
    kernel
        .hyperparameters()
        .into_iter()
        .map(|p| p.name)
        .collect()
}

#[test]
fn names_are_paths_and_unknown_names_are_typed_errors() {
    let (mut product, sum) = kernels(Estimator::Paper, 0.5, &[1.0, 2.0]);
    let expected = ["behavior.alpha", "se.rho[0]", "se.rho[1]"];
    assert_eq!(names(&product), expected);
    assert_eq!(names(&sum), expected);
    assert_eq!(product.label(), "product");
    assert_eq!(sum.label(), "sum");

    // A nested combination over behaviour data.
    let nested = Product::new(
        Sum::new(
            OnParameters::<_, BehaviorData>::new(SquaredExponential::new(&[1.0]).expect("valid")),
            OnParameters::<_, BehaviorData>::new(Matern52::new(&[1.0]).expect("valid")),
        ),
        BehaviorKernel::new(1.0, Estimator::Paper).expect("valid"),
    );
    assert_eq!(
        names(&nested),
        [
            "sum.se.rho[0]",
            "sum.matern.length_scale[0]",
            "behavior.alpha"
        ]
    );

    // By name: read, fix, bound, set.
    assert_eq!(product.hyperparameter_index("se.rho[1]"), Ok(2));
    product
        .set_fixed_by_name("behavior.alpha", true)
        .expect("known");
    assert!(
        product
            .hyperparameter("behavior.alpha")
            .expect("known")
            .fixed
    );
    assert!(!product.hyperparameter("se.rho[0]").expect("known").fixed);
    product
        .set_log_bounds_by_name("se.rho[1]", -2.0, 3.0)
        .expect("known");
    assert_eq!(
        product.hyperparameters()[2].log_bounds,
        (-2.0, 3.0),
        "the bounds went to the named parameter"
    );
    let untouched = (product.se().precisions()[1], product.behavior().alpha());
    product
        .set_log_value_by_name("se.rho[0]", 1.5)
        .expect("known");
    assert_eq!(
        product.se().precisions()[0].to_bits(),
        1.5f64.exp().to_bits()
    );
    assert_eq!(
        (
            product.se().precisions()[1].to_bits(),
            product.behavior().alpha().to_bits()
        ),
        (untouched.0.to_bits(), untouched.1.to_bits())
    );

    // Unknown names, bare leaf names included, list the known ones; nothing changes.
    let before = product.hyperparameters();
    for wrong in ["alpha", "rho[0]", "se.rho[2]", "behaviour.alpha", ""] {
        let error = product
            .set_fixed_by_name(wrong, false)
            .expect_err("unknown name");
        assert_eq!(
            error,
            Error::UnknownHyperParameter {
                name: wrong.to_owned(),
                known: expected.map(String::from).to_vec(),
            }
        );
        assert!(product.set_log_bounds_by_name(wrong, 0.0, 1.0).is_err());
        assert!(product.set_log_value_by_name(wrong, 0.0).is_err());
        assert!(product.hyperparameter(wrong).is_err());
    }
    let message = product
        .hyperparameter("alpha")
        .expect_err("unknown")
        .to_string();
    assert!(
        message.contains("`alpha`") && message.contains("behavior.alpha, se.rho[0], se.rho[1]"),
        "{message}"
    );
    // Invalid values and bounds by name are the index-based errors, and leave the kernel as it was.
    assert!(
        product
            .set_log_value_by_name("se.rho[0]", f64::INFINITY)
            .is_err()
    );
    assert!(
        product
            .set_log_bounds_by_name("se.rho[0]", 1.0, 0.0)
            .is_err()
    );
    assert_eq!(product.hyperparameters(), before);
}

#[test]
fn a_mis_sized_se_is_a_typed_error_not_a_panic() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    let data = random_data(family(1), Estimator::Paper, 3, &mut rng); // p = 2
    let (product, _) = kernels(Estimator::Paper, 1.0, &[1.0, 1.0, 1.0]);
    let y = [0.0, 1.0, 2.0];
    assert!(matches!(
        GpConfig::new(product).fit(data.clone(), &y),
        Err(Error::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    let (product, _) = kernels(Estimator::Paper, 1.0, &[1.0, 1.0]);
    let gp = GpConfig::new(product).fit(data, &y).expect("fits");
    let wrong = Points::from_rows(&[[0.0, 0.0, 0.0]]).expect("finite");
    assert!(matches!(
        gp.predict(&wrong),
        Err(Error::DimensionMismatch { .. })
    ));
}

/// A smooth return over a random data set: y depends on θ, so both the behaviour and the parameter
/// side of the kernel have something to explain.
fn returns(data: &BehaviorData) -> Vec<f64> {
    (0..data.len())
        .map(|j| {
            let t = data.theta(j);
            (1.3 * t[0]).sin() + 0.5 * t[1] * t[1]
        })
        .collect()
}

#[test]
fn ml_ii_fits_alpha_and_the_precisions_together() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
    let data = random_data(family(1), Estimator::Paper, 14, &mut rng);
    let y = returns(&data);
    let start = [1.0, 1.0, 1.0]; // α, ρ₀, ρ₁
    let (product, _) = kernels(Estimator::Paper, start[0], &start[1..]);
    let config = GpConfig::new(product)
        .with_noise_variance(1e-4)
        .expect("valid");
    let initial = config
        .fit(data.clone(), &y)
        .expect("fits")
        .log_marginal_likelihood();
    let mut fit_rng = rand_pcg::Pcg64::seed_from_u64(4);
    let fit = config
        .fit_hyperparameters(data.clone(), &y, &FitOptions::default(), &mut fit_rng)
        .expect("fits");
    let kernel = fit.gp.config().kernel();
    let moved = |name: &str, from: f64| {
        let p = kernel.hyperparameter(name).expect("known");
        assert!(
            (p.log_value - from.ln()).abs() > 1e-3,
            "{name} stayed at {}",
            p.value()
        );
    };
    moved("behavior.alpha", start[0]);
    moved("se.rho[0]", start[1]);
    moved("se.rho[1]", start[2]);
    assert!(
        fit.report.log_marginal_likelihood >= initial,
        "{} < {initial}",
        fit.report.log_marginal_likelihood
    );
    // The accessors read what the names address.
    assert_eq!(
        kernel.behavior().alpha().to_bits(),
        kernel
            .hyperparameter("behavior.alpha")
            .expect("known")
            .value()
            .to_bits()
    );

    // Fixed by name, α keeps its value while the precisions are still fitted.
    let mut fixed = config.clone();
    fixed
        .kernel_mut()
        .set_fixed_by_name("behavior.alpha", true)
        .expect("known");
    let mut fit_rng = rand_pcg::Pcg64::seed_from_u64(4);
    let fit = fixed
        .fit_hyperparameters(data, &y, &FitOptions::default(), &mut fit_rng)
        .expect("fits");
    let kernel = fit.gp.config().kernel();
    assert_eq!(kernel.behavior().alpha().to_bits(), start[0].to_bits());
    assert!((kernel.se().precisions()[0].ln()).abs() > 1e-3);
    assert!(fit.report.log_marginal_likelihood >= initial);
}

#[test]
fn append_extends_the_fit_as_a_fresh_fit_would() {
    // The GP appends through `gram_row`; for the combinations it must agree with the batch Gram.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
    let data = random_data(family(2), Estimator::ExactKl, 6, &mut rng);
    let y: Vec<f64> = (0..6).map(|j| j as f64 * 0.3 - 1.0).collect();
    let (_, sum) = kernels(Estimator::ExactKl, 0.4, &[0.5, 1.0, 1.5, 2.0]);
    let config = GpConfig::new(sum).with_noise_variance(1e-3).expect("valid");
    let mut head = data.clone();
    head.truncate(5);
    let mut grown = config.fit(head, &y[..5]).expect("fits");
    let full = config.fit(data.clone(), &y).expect("fits");
    // Re-push the sixth policy from its stored trajectories.
    let steps = data.steps_of(5);
    let k = data.policy().feature_dim();
    let lengths: Vec<usize> = data
        .trajectories_of(5)
        .map(|tau| data.lengths()[tau])
        .collect();
    grown
        .append(
            EvaluatedPolicy {
                theta: data.theta(5),
                features: &data.features()[steps.start * k..steps.end * k],
                actions: &data.actions()[steps.clone()],
                lengths: &lengths,
            },
            y[5],
        )
        .expect("appends");
    let query = candidates(&data, 3, &mut rng);
    let (a, b) = (
        grown.predict(&query).expect("predicts"),
        full.predict(&query).expect("predicts"),
    );
    for (x, z) in a.mean.iter().zip(&b.mean) {
        assert!((x - z).abs() <= 1e-9 * (1.0 + z.abs()), "{x} vs {z}");
    }
}

/// Symmetry bit for bit, entries in `[0, diagonal]` with `diagonal` on the diagonal, and `gram_row(i)`
/// equal to row i bit for bit.
fn gram_properties<K: Kernel<Data = BehaviorData>>(
    kernel: &K,
    data: &BehaviorData,
    diagonal: f64,
) -> std::result::Result<(), TestCaseError> {
    let n = data.len();
    let mut g = Mat::<f64>::from_fn(n, n, |_, _| f64::NAN);
    kernel.gram(data, g.as_mut());
    for i in 0..n {
        prop_assert_eq!(g[(i, i)].to_bits(), diagonal.to_bits());
        for j in 0..n {
            prop_assert_eq!(g[(i, j)].to_bits(), g[(j, i)].to_bits());
            prop_assert!((0.0..=diagonal).contains(&g[(i, j)]));
        }
        let mut row = vec![f64::NAN; i + 1];
        kernel.gram_row(data, i, &mut row);
        for (j, v) in row.iter().enumerate() {
            prop_assert_eq!(v.to_bits(), g[(i, j)].to_bits(), "row {} column {}", i, j);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The Gram of either combination is symmetric and has the combined unit diagonal, and `gram_row(i)`
    /// is row i of it, bit for bit (the GP's append must extend the factor with exactly the batch entries).
    #[test]
    fn combined_grams_are_symmetric_and_rows_match(
        seed in any::<u64>(),
        n in 1usize..7,
        index in 0usize..3,
        estimator in prop::sample::select(ESTIMATORS.to_vec()),
        alpha in 0.01..10.0f64,
        rho in prop::collection::vec(0.01..10.0f64, 4),
    ) {
        let policy = family(index);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let data = random_data(policy, estimator, n, &mut rng);
        let (product, sum) = kernels(estimator, alpha, &rho[..policy.num_parameters()]);
        gram_properties(&product, &data, 1.0)?;
        gram_properties(&sum, &data, 2.0)?;
    }
}
