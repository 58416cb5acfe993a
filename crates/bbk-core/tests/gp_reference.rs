//! The Gaussian process against scikit-learn.
//!
//! Reference data: `tests/data/gp/reference.json`, written by `tests/data/gp/make_reference.py` with
//! scikit-learn 1.9.1 and numpy 2.x (the versions are recorded in the file). Run the script from the
//! repository root to regenerate it.

use bbk_core::gp::{FitMethod, FitOptions, GpConfig};
use bbk_core::kernel::{Kernel, Matern52, Points, SquaredExponential};
use rand::SeedableRng;
use serde_json::Value;

fn reference() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/gp/reference.json"
    ))
    .expect("reference data is committed");
    serde_json::from_str(&text).expect("valid JSON")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn points(v: &Value) -> Points {
    let rows: Vec<Vec<f64>> = v.as_array().expect("array").iter().map(floats).collect();
    Points::from_rows(&rows).expect("valid points")
}

fn std_of(y: &[f64]) -> f64 {
    let m = y.iter().sum::<f64>() / y.len() as f64;
    (y.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / y.len() as f64).sqrt()
}

/// Compares predictions with sklearn's. Both compute the same formulas in double precision through
/// different Cholesky routines, so they differ by rounding amplified by the condition number of the
/// covariance: with noise ≥ 1e-8 (κ ≲ 1e9·n) that leaves well over six significant digits relative to the
/// targets' spread, which is the tolerance used.
fn assert_predictions_match<K: Kernel<Query = Points>>(
    name: &str,
    gp: &bbk_core::gp::Gp<K>,
    case: &Value,
    tolerance: f64,
) {
    let query = points(&case["query"]);
    let p = gp.predict(&query).expect("predict");
    let spread = std_of(gp.targets());
    for (a, (mean, std)) in floats(&case["mean"])
        .iter()
        .zip(floats(&case["std"]))
        .enumerate()
    {
        let (our_mean, our_std) = (p.mean[a], p.variance[a].sqrt());
        assert!(
            (our_mean - mean).abs() <= tolerance * spread,
            "{name}: mean[{a}] {our_mean} vs sklearn {mean}"
        );
        assert!(
            (our_std - std).abs() <= tolerance * spread,
            "{name}: std[{a}] {our_std} vs sklearn {std}"
        );
    }
}

/// `kernel` with sklearn's `ConstantKernel(signal)` and noise `noise`.
fn config_with<K: Kernel>(kernel: K, signal: f64, noise: f64) -> GpConfig<K> {
    GpConfig::new(kernel)
        .with_signal_variance(signal)
        .and_then(|c| c.with_noise_variance(noise))
        .expect("valid")
}

fn check_fixed_case<K: Kernel<Data = Points, Query = Points>>(
    name: &str,
    kernel: K,
    signal: f64,
    noise: f64,
    x: Points,
    y: &[f64],
    case: &Value,
) {
    let gp = config_with(kernel, signal, noise).fit(x, y).expect("fit");
    let lml = gp.log_marginal_likelihood();
    let lml_ref = case["log_marginal_likelihood"].as_f64().expect("number");
    // The likelihood is a sum of O(n) terms of size O(1..κ·ε); 1e-6 relative is far above rounding.
    assert!(
        (lml - lml_ref).abs() < 1e-6 * (1.0 + lml_ref.abs()),
        "{name}: lml {lml} vs sklearn {lml_ref}"
    );
    assert_predictions_match(name, &gp, case, 1e-6);
}

#[test]
fn fixed_hyperparameters_match_sklearn() {
    let data = reference();
    for case in data["fixed"].as_array().expect("cases") {
        let name = case["name"].as_str().expect("name");
        let x = points(&case["x"]);
        let y = floats(&case["y"]);
        let scales = floats(&case["scales"]);
        let signal = case["signal_variance"].as_f64().expect("number");
        let noise = case["noise_variance"].as_f64().expect("number");
        match case["kernel"].as_str().expect("kernel") {
            "se" => check_fixed_case(
                name,
                SquaredExponential::new(&scales).expect("valid"),
                signal,
                noise,
                x,
                &y,
                case,
            ),
            "matern52" => check_fixed_case(
                name,
                Matern52::new(&scales).expect("valid"),
                signal,
                noise,
                x,
                &y,
                case,
            ),
            other => panic!("unknown kernel {other}"),
        }
    }
}

#[test]
fn incremental_append_matches_sklearn_too() {
    let data = reference();
    let case = &data["fixed"][1];
    let x = points(&case["x"]);
    let y = floats(&case["y"]);
    let config = GpConfig::new(SquaredExponential::new(&floats(&case["scales"])).expect("valid"))
        .with_signal_variance(case["signal_variance"].as_f64().expect("number"))
        .and_then(|c| c.with_noise_variance(case["noise_variance"].as_f64().expect("number")))
        .expect("valid");
    let mut gp = config
        .fit(Points::from_rows(&[x.row(0)]).expect("valid"), &y[..1])
        .expect("fit");
    for i in 1..x.len() {
        gp.append(x.row(i), y[i]).expect("append");
    }
    assert_predictions_match("append", &gp, case, 1e-6);
}

#[test]
fn maximum_likelihood_fit_is_at_least_as_good_as_sklearn() {
    for method in [FitMethod::NelderMead, FitMethod::Gradient] {
        fit_as_good_as_sklearn(method);
    }
}

fn fit_as_good_as_sklearn(method: FitMethod) {
    let data = reference();
    let case = &data["fitted"][0];
    let x = points(&case["x"]);
    let y = floats(&case["y"]);
    let config = GpConfig::new(SquaredExponential::new(&[1.0, 1.0]).expect("valid"));
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let options = FitOptions::default()
        .with_starts(10)
        .expect("valid")
        .with_method(method);
    let fit = config
        .fit_hyperparameters(x.clone(), &y, &options, &mut rng)
        .expect("fit");
    let ours = fit.report.log_marginal_likelihood;
    let theirs = case["log_marginal_likelihood"].as_f64().expect("number");
    // Both search the same bounded log-space box; sklearn uses L-BFGS-B with 21 starts, we use the
    // simplex or our L-BFGS. Ours must reach the same optimum to within the searches' convergence
    // tolerance (a relative 1e-8 of |log p| ≈ 1e-6 here; 1e-4 leaves room for sklearn's own stop).
    assert!(
        ours >= theirs - 1e-4,
        "{method:?}: our optimum {ours} below sklearn's {theirs}"
    );
    if method == FitMethod::Gradient {
        // A warm refit from that optimum and its curvature (one start) stays at it.
        let warm = fit
            .gp
            .config()
            .fit_hyperparameters_warm(
                x,
                &y,
                &options.clone().with_starts(1).expect("valid"),
                fit.curvature.as_ref(),
                &mut rng,
            )
            .expect("fit");
        assert!(
            warm.report.log_marginal_likelihood >= theirs - 1e-4,
            "warm refit {} below sklearn's {theirs}",
            warm.report.log_marginal_likelihood
        );
    }
    let rho = fit.gp.config().kernel().precisions();
    for (r, t) in rho.iter().zip(floats(&case["fitted_scales"])) {
        assert!((r / t - 1.0).abs() < 0.02, "rho {r} vs sklearn {t}");
    }
    let s = fit.gp.config().signal_variance();
    let s_ref = case["fitted_signal_variance"].as_f64().expect("number");
    assert!(
        (s / s_ref - 1.0).abs() < 0.02,
        "signal variance {s} vs sklearn {s_ref}"
    );
    // Same hyper-parameters to 2 % give the same latent predictions to a few 1e-3 of the spread.
    assert_predictions_match("fitted", &fit.gp, case, 5e-3);
}

/// The log marginal likelihood and its gradient at the given variances.
fn evaluate<K: Kernel<Data = Points>>(
    kernel: bbk_core::Result<K>,
    signal: f64,
    noise: f64,
    x: &Points,
    y: &[f64],
) -> (f64, Vec<f64>) {
    let (value, gradient) = config_with(kernel.expect("valid"), signal, noise)
        .log_marginal_likelihood_with_gradient(x, y)
        .expect("evaluates");
    (value, gradient.expect("the kernel has a gradient"))
}

/// The log marginal likelihood's gradient against scikit-learn's `log_marginal_likelihood(theta,
/// eval_gradient=True)` for C·RBF + White and C·Matérn + White. sklearn's theta is (log C, log ℓ_d, log
/// noise); bbk's SE is parameterised by precisions ρ_d = ℓ_d⁻², so ∂/∂log ρ_d = −½ ∂/∂log ℓ_d. Both
/// are analytic in double precision through different routines (sklearn scales the points and calls
/// scipy's `cdist`, then LAPACK's Cholesky), so they agree to rounding amplified by the covariance's
/// condition number: 1e-7 relative (1e-9 absolute), which a wrong term (off by far more) cannot meet.
#[test]
fn likelihood_gradient_matches_sklearn() {
    let data = reference();
    let cases = data["gradients"].as_array().expect("gradient cases");
    assert_eq!(cases.len(), 3);
    for case in cases {
        let name = case["name"].as_str().expect("name");
        let x = points(&case["x"]);
        let y = floats(&case["y"]);
        let scales = floats(&case["scales"]);
        let signal = case["signal_variance"].as_f64().expect("number");
        let noise = case["noise_variance"].as_f64().expect("number");
        let want_value = case["log_marginal_likelihood"].as_f64().expect("number");
        let theirs = floats(&case["gradient"]);
        let d = scales.len();
        // ∂/∂log ρ_d = −½ ∂/∂log ℓ_d for the SE; the Matérn's scales are sklearn's.
        let ((value, gradient), kernel_factor) = match case["kernel"].as_str() {
            Some("se") => (
                evaluate(SquaredExponential::new(&scales), signal, noise, &x, &y),
                -0.5,
            ),
            _ => (evaluate(Matern52::new(&scales), signal, noise, &x, &y), 1.0),
        };
        assert!(
            (value - want_value).abs() <= 1e-7 * want_value.abs().max(1.0),
            "{name}: log likelihood {value} vs sklearn {want_value}"
        );
        // Ours in sklearn's order and parameterisation: signal, kernel scales, noise.
        let mut ours = vec![gradient[d]];
        ours.extend(gradient[..d].iter().map(|g| g / kernel_factor));
        ours.push(gradient[d + 1]);
        assert_eq!(ours.len(), theirs.len(), "{name}");
        for (k, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert!(
                (a - b).abs() <= 1e-7 * b.abs() + 1e-9,
                "{name}: gradient[{k}] {a} vs sklearn {b}"
            );
        }
    }
}
