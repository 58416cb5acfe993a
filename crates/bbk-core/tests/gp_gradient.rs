//! The log marginal likelihood's analytic gradient against central finite differences, for every
//! kernel and combination: squared exponential and Matérn 5/2 (per-dimension scales), a scaled kernel,
//! sums and products, the behaviour kernel (α, from its stored divergences) and behaviour ⊗ SE, with the
//! signal and noise variances. scikit-learn's gradient is the other reference (`gp_reference.rs`).
//!
//! Tolerance: central differences with step h = 1e-5 in log space have truncation error O(h²·f''') ≈
//! 1e-10 relative and rounding error O(ε·|f|/h) ≈ 1e-10 absolute here, so agreement to 1e-6 relative
//! (plus 1e-7 absolute) leaves a wide margin and still catches a wrong factor or a missing term.

use bbk_core::gp::GpConfig;
use bbk_core::kernel::{
    BehaviorData, BehaviorKernel, BehaviorPlusSe, BehaviorTimesSe, Dataset, Estimator,
    EvaluatedPolicy, Kernel, Matern52, Points, Product, Scaled, SquaredExponential, Sum,
};
use bbk_core::policy::Policy;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};

fn check<K: Kernel>(name: &str, config: &GpConfig<K>, data: &K::Data, y: &[f64]) {
    check_with(name, config, data, y, (1e-5, 1e-5), 1e-6);
}

/// [`check`] with central-difference steps `h` (for α, then for every other hyper-parameter) and
/// relative tolerance `tolerance`.
fn check_with<K: Kernel>(
    name: &str,
    config: &GpConfig<K>,
    data: &K::Data,
    y: &[f64],
    (h_alpha, h_other): (f64, f64),
    tolerance: f64,
) {
    let (_, gradient) = config
        .log_marginal_likelihood_with_gradient(data, y)
        .expect("evaluates");
    let gradient = gradient.unwrap_or_else(|| panic!("{name}: no gradient"));
    let logs: Vec<f64> = config
        .hyperparameters()
        .iter()
        .map(|p| p.log_value)
        .collect();
    assert_eq!(gradient.len(), logs.len(), "{name}");
    for (p, g) in gradient.iter().enumerate() {
        let h = if config.hyperparameters()[p].name == "alpha" {
            h_alpha
        } else {
            h_other
        };
        let at = |delta: f64| {
            let mut shifted = config.clone();
            let mut l = logs.clone();
            l[p] += delta;
            shifted.set_log_hyperparameters(&l).expect("valid");
            shifted
                .log_marginal_likelihood_with_gradient(data, y)
                .expect("evaluates")
                .0
        };
        let numeric = (at(h) - at(-h)) / (2.0 * h);
        assert!(
            (g - numeric).abs() <= tolerance * numeric.abs() + 1e-7,
            "{name}: ∂/∂log {} analytic {g} vs numeric {numeric}",
            config.hyperparameters()[p].name
        );
    }
}

fn with_variances<K: Kernel>(config: GpConfig<K>, signal: f64, noise: f64) -> GpConfig<K> {
    config
        .with_signal_variance(signal)
        .and_then(|c| c.with_noise_variance(noise))
        .expect("valid")
}

fn random_points(rng: &mut rand_pcg::Pcg64, n: usize, d: usize) -> (Points, Vec<f64>) {
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random_range(-2.0..2.0)).collect())
        .collect();
    let y = rows
        .iter()
        .map(|r| {
            (1.3 * r[0]).sin() * 40.0 + r.iter().sum::<f64>() * 5.0 + rng.random_range(-1.0..1.0)
        })
        .collect();
    (Points::from_rows(&rows).expect("valid"), y)
}

/// Evaluated logistic policies over random two-feature states: 10 policies, 3 trajectories of 6 steps
/// each, their actions drawn from the policy.
fn behaviour_data(rng: &mut rand_pcg::Pcg64, estimator: Estimator) -> (BehaviorData, Vec<f64>) {
    let mut data = BehaviorData::new(Policy::logistic(2).expect("valid"), estimator);
    let mut y = Vec::new();
    for _ in 0..10 {
        let theta: Vec<f64> = (0..2).map(|_| rng.random_range(-2.0..2.0)).collect();
        let features: Vec<f64> = (0..36).map(|_| rng.random_range(-1.0..1.0)).collect();
        // Actions drawn from the policy itself (logistic: P(a = 1 | x) = σ(θ·x)), as an episode would.
        let actions: Vec<usize> = features
            .chunks(2)
            .map(|x| {
                let p = 1.0 / (1.0 + (-(theta[0] * x[0] + theta[1] * x[1])).exp());
                usize::from(rng.random_range(0.0..1.0) < p)
            })
            .collect();
        data.push(EvaluatedPolicy {
            theta: &theta,
            features: &features,
            actions: &actions,
            lengths: &[6, 6, 6],
        })
        .expect("valid");
        y.push(theta[0] * 3.0 - theta[1] * theta[1] + rng.random_range(-0.5..0.5));
    }
    (data, y)
}

#[test]
fn every_vector_kernel_and_combination() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let (x, y) = random_points(&mut rng, 18, 3);
    let se = SquaredExponential::new(&[0.7, 2.0, 0.3]).expect("valid");
    let matern = Matern52::new(&[1.1, 0.4, 2.5]).expect("valid");
    check(
        "se",
        &with_variances(GpConfig::new(se.clone()), 1.7, 0.05),
        &x,
        &y,
    );
    check(
        "matern",
        &with_variances(GpConfig::new(matern.clone()), 1.7, 0.05),
        &x,
        &y,
    );
    check(
        "scaled se",
        &with_variances(
            GpConfig::new(Scaled::new(se.clone(), 0.6).expect("valid")),
            1.7,
            0.05,
        ),
        &x,
        &y,
    );
    check(
        "se + matern",
        &with_variances(
            GpConfig::new(Sum::new(se.clone(), matern.clone())),
            1.7,
            0.05,
        ),
        &x,
        &y,
    );
    check(
        "se × scaled matern",
        &with_variances(
            GpConfig::new(Product::new(
                se.clone(),
                Scaled::new(matern.clone(), 2.0).expect("valid"),
            )),
            1.7,
            0.05,
        ),
        &x,
        &y,
    );
}

/// The behaviour kernel's Gram matrix is indefinite in general (its divergences are estimates): at
/// α = 0.05 the noise still makes the covariance positive definite, at α = 0.8 it needs eigenvalue
/// clipping, and the gradient goes through the clip (Daleckii–Krein). A clipped covariance has
/// eigenvalues at the floor (1e-8 of the diagonal), which makes the likelihood ill-conditioned: central
/// differences wander by 2 % at h = 1e-5 and settle near h = 1e-3, where their truncation error is
/// about 1e-4, so that case is checked at h = 1e-3 to 1e-3.
#[test]
fn the_behaviour_kernel_and_its_combinations() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(12);
    for estimator in [Estimator::Paper, Estimator::ExactKl] {
        let (data, y) = behaviour_data(&mut rng, estimator);
        // At α = 0.8 the Gram matrix is far from positive definite and its eigenvalues are clipped:
        // the likelihood (≈ −4.5e7 for the paper's estimator) is evaluated with an absolute noise of
        // about 1 (its forward and backward differences at h = 1e-5 disagree by 1e5), so a small step
        // measures the noise (δ/h = 1e3 at h = 1e-3, 0.1 % of the derivative). At h = 1e-2 the noise
        // gives 1e2 and the truncation about 5e2 (the central differences at 1e-2 and 3e-3 differ by
        // that): 4e-4 relative, inside 1e-3, which still catches a wrong factor or a missing term. The
        // other hyper-parameters do not move the eigenvectors and keep h = 1e-3.
        for (alpha, h, tolerance) in [(0.05, (1e-5, 1e-5), 1e-6), (0.8, (1e-2, 1e-3), 1e-3)] {
            let behaviour = BehaviorKernel::new(alpha, estimator).expect("valid");
            let se = SquaredExponential::new(&[0.5, 1.5]).expect("valid");
            let name = |what: &str| format!("{what} ({estimator:?}, α = {alpha})");
            let plain = with_variances(GpConfig::new(behaviour.clone()), 1.0, 0.1);
            check_with(&name("behaviour"), &plain, &data, &y, h, tolerance);
            let product = with_variances(
                GpConfig::new(BehaviorTimesSe::from_parts(behaviour.clone(), se.clone())),
                1.0,
                0.1,
            );
            check_with(&name("behaviour × se"), &product, &data, &y, h, tolerance);
            let sum = with_variances(
                GpConfig::new(BehaviorPlusSe::from_parts(behaviour, se)),
                1.0,
                0.1,
            );
            check_with(&name("behaviour + se"), &sum, &data, &y, h, tolerance);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// Random points, scales and variances: the SE and Matérn gradients match finite differences.
    #[test]
    fn stationary_gradients_match_finite_differences(
        seed in 0u64..1000,
        log_scales in proptest::collection::vec(-1.5f64..1.5, 2),
        log_signal in -1.0f64..1.0,
        log_noise in -5.0f64..-1.0,
    ) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let (x, y) = random_points(&mut rng, 12, 2);
        let scales: Vec<f64> = log_scales.iter().map(|l: &f64| l.exp()).collect();
        let se = GpConfig::new(SquaredExponential::new(&scales).expect("valid"))
            .with_signal_variance(log_signal.exp())
            .and_then(|c| c.with_noise_variance(log_noise.exp()))
            .expect("valid");
        check("se", &se, &x, &y);
        let matern = GpConfig::new(Matern52::new(&scales).expect("valid"))
            .with_signal_variance(log_signal.exp())
            .and_then(|c| c.with_noise_variance(log_noise.exp()))
            .expect("valid");
        check("matern", &matern, &x, &y);
    }
}

/// With the kernel's hyper-parameters fixed, the search over the signal and noise variances evaluates
/// the likelihood from one eigendecomposition of the Gram matrix, applying the repair ladder (jitter,
/// eigenvalue clipping) to the eigenvalues. Pinning both variances to one value (bounds [v, v]) makes
/// the search's only value that spectral likelihood, and the fit that follows is the ordinary
/// factorisation at v: the two must agree, on positive-definite covariances (singular Gram matrices
/// among them) and on clipped ones (α = 0.8). 1e-6 relative: both evaluate `rᵀC⁻¹r` and `log det C`
/// of covariances whose condition numbers reach 1e8 (the clip floor, or σ_n² = 1e-6 on a singular
/// Gram), where either's rounding is about ε times the condition number, 1e-8 of the largest term.
/// (At σ_n² = 1e-10 on the singular Gram, condition 3e11, they differ by 2e-6.)
#[test]
fn the_variance_only_search_sees_the_likelihood_of_the_ordinary_fit() {
    /// The number of pinned fits that needed jitter and that needed clipping.
    fn agree<K: Kernel>(
        name: &str,
        config: &GpConfig<K>,
        data: &K::Data,
        y: &[f64],
        noises: &[f64],
    ) -> [usize; 2] {
        let mut repaired = [0, 0];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        for signal in [0.3, 1.0, 3.0] {
            for &noise in noises {
                let pinned = config
                    .clone()
                    .with_signal_variance(signal)
                    .and_then(|c| c.with_noise_variance(noise))
                    .and_then(|c| c.with_signal_variance_bounds(signal, signal))
                    .and_then(|c| c.with_noise_variance_bounds(noise, noise))
                    .expect("valid");
                let options = bbk_core::gp::FitOptions::default()
                    .with_starts(1)
                    .expect("valid");
                let fit = pinned
                    .fit_hyperparameters(data.clone(), y, &options, &mut rng)
                    .expect("fits");
                let searched = fit.report.start_values[0];
                let gp = pinned.fit(data.clone(), y).expect("fits");
                let ordinary = gp.log_marginal_likelihood();
                repaired[0] += gp.repair_stats().jitter;
                repaired[1] += gp.repair_stats().eigenvalue_clip;
                assert!(
                    (searched - ordinary).abs() <= 1e-6 * ordinary.abs().max(1.0),
                    "{name}, σ_f² = {signal}, σ_n² = {noise}: search {searched} vs fit {ordinary}"
                );
            }
        }
        repaired
    }
    let mut repaired = [0, 0];
    let mut rng = rand_pcg::Pcg64::seed_from_u64(12);
    for estimator in [Estimator::Paper, Estimator::ExactKl] {
        let (data, y) = behaviour_data(&mut rng, estimator);
        for alpha in [0.05, 0.8] {
            let mut kernel = BehaviorKernel::new(alpha, estimator).expect("valid");
            kernel.set_fixed(0, true).expect("α exists");
            let [jitter, clip] = agree(
                &format!("behaviour α = {alpha}"),
                &GpConfig::new(kernel),
                &data,
                &y,
                &[1e-8, 1e-6, 1e-3, 0.1],
            );
            repaired = [repaired[0] + jitter, repaired[1] + clip];
        }
    }
    // Repeated points make the SE Gram singular.
    let (mut x, y) = random_points(&mut rng, 30, 2);
    let first: Vec<f64> = x.row(0).to_vec();
    let rows: Vec<Vec<f64>> = (0..30)
        .map(|i| {
            if i % 3 == 0 {
                first.clone()
            } else {
                x.row(i).to_vec()
            }
        })
        .collect();
    x = Points::from_rows(&rows).expect("valid");
    let mut se = SquaredExponential::new(&[0.5, 2.0]).expect("valid");
    for i in 0..2 {
        se.set_fixed(i, true).expect("exists");
    }
    let [jitter, clip] = agree("se", &GpConfig::new(se), &x, &y, &[1e-6, 1e-3, 0.1]);
    repaired = [repaired[0] + jitter, repaired[1] + clip];
    // The clipping rung was exercised. (The jitter rung is reached only where eigenvalues sit at the
    // rounding level of the Gram matrix; there both likelihoods are dominated by rounding, around
    // −1e13 and differing by 1e-4 relative, and they are not compared.)
    assert!(repaired[1] > 0, "clipped fits: {repaired:?}");
}

/// With one free hyper-parameter of the kernel's own (the behaviour kernel's α, or a single free SE
/// or Matérn length scale) the fit searches its profile likelihood: a grid, then golden-section search, with the
/// free variances fitted at each point. Reference: the best of 241 fits with that hyper-parameter
/// fixed at the points of an even log grid over its bounds, each fitting the free variances by the
/// variance-only search from 5 starts (another path: no profile, no golden section), each likelihood
/// the ordinary factorisation's. The profile search must be no worse than the best of them, to 1e-9
/// relative (both report the ordinary fit's likelihood; the grid's spacing, 0.06 in log space, is six
/// times the profile's final resolution), with the variances free and with them fixed, on the
/// indefinite Gram matrices of both behaviour estimators.
#[test]
fn a_single_kernel_hyperparameter_is_fitted_at_least_as_well_as_a_fine_grid_of_fixed_fits() {
    fn reference_and_profile<K: Kernel>(
        name: &str,
        config: &GpConfig<K>,
        data: &K::Data,
        y: &[f64],
    ) {
        let options = bbk_core::gp::FitOptions::default();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let profiled = config
            .fit_hyperparameters(data.clone(), y, &options, &mut rng)
            .expect("fits");
        let (lo, hi) = config.hyperparameters()[0].log_bounds;
        let mut best = f64::NEG_INFINITY;
        for i in 0..=240 {
            let t = lo + (hi - lo) * f64::from(i) / 240.0;
            let mut pinned = config.clone();
            let mut logs: Vec<f64> = config
                .hyperparameters()
                .iter()
                .map(|p| p.log_value)
                .collect();
            logs[0] = t;
            pinned.set_log_hyperparameters(&logs).expect("valid");
            pinned.kernel_mut().set_fixed(0, true).expect("valid");
            if let Ok(fit) = pinned.fit_hyperparameters(data.clone(), y, &options, &mut rng) {
                best = best.max(fit.report.log_marginal_likelihood);
            }
        }
        let found = profiled.report.log_marginal_likelihood;
        assert!(best.is_finite(), "{name}: no reference fit");
        assert!(
            found >= best - 1e-9 * best.abs(),
            "{name}: profile {found} < best fixed fit {best}"
        );
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
    for estimator in [Estimator::Paper, Estimator::ExactKl] {
        let (data, y) = behaviour_data(&mut rng, estimator);
        let mut kernel = BehaviorKernel::new(1.0, estimator).expect("valid");
        if estimator == Estimator::ExactKl {
            // Below α ≈ 0.05 these ten policies' exact-KL Gram matrix is within rounding of rank one
            // (all entries near 1), and the variance search returns erratic values there, for the
            // reference as for the profile: neighbouring points of the fine grid differ by 1e4.
            kernel
                .set_log_bounds(0, 0.1f64.ln(), 1e3f64.ln())
                .expect("valid");
        }
        let free = GpConfig::new(kernel);
        reference_and_profile(&format!("behaviour {estimator:?}"), &free, &data, &y);
        let fixed_variances = with_variances(free, 1.0, 0.1)
            .with_fixed_signal_variance(true)
            .with_fixed_noise(true);
        reference_and_profile(
            &format!("behaviour {estimator:?}, variances fixed"),
            &fixed_variances,
            &data,
            &y,
        );
    }
    // Three dimensions with two of the three scales fixed: one free kernel hyper-parameter again.
    for d in [1, 3] {
        let (x, y) = random_points(&mut rng, 25, d);
        let mut se = SquaredExponential::new(&vec![0.5; d]).expect("valid");
        for fixed in 1..d {
            se.set_fixed(fixed, true).expect("valid");
        }
        let se = GpConfig::new(se);
        reference_and_profile(&format!("se, one free length scale, d = {d}"), &se, &x, &y);
        if d == 1 {
            let matern = GpConfig::new(Matern52::new(&[0.5]).expect("valid"));
            reference_and_profile("matern, d = 1", &matern, &x, &y);
        }
    }
}
