//! Cross-module integration: the ask/tell optimiser of `bbk::bo` (Gaussian process, a kernel, log-EI and
//! DIRECT's batch interface) driven through the umbrella crate, as in the loop of Wilson, Fern &
//! Tadepalli (with vector kernels; the behaviour kernel plugs into the same optimiser).

use bbk::bo::{BayesOpt, BayesOptConfig, HyperPolicy, InitialDesign};
use bbk::direct::test_functions;
use bbk::gp::{FitOptions, GpConfig};
use bbk::kernel::{Kernel, Matern52, Points, SquaredExponential};
use rand::SeedableRng;

/// Maximises `f` over `bounds`: a Latin hypercube of `initial` points, then `iterations` points chosen by
/// maximising log-EI with DIRECT-L (300·d evaluations), refitting the hyper-parameters (3 starts) before
/// each. Returns every evaluated point and value, in order.
fn maximise<K: Kernel<Data = Points, Query = Points>>(
    kernel: K,
    f: impl Fn(&[f64]) -> f64,
    bounds: &[(f64, f64)],
    initial: usize,
    iterations: usize,
    seed: u64,
) -> (Vec<f64>, Vec<f64>) {
    let config = BayesOptConfig::new(bounds.to_vec())
        .and_then(|c| c.with_initial_design(InitialDesign::LatinHypercube { points: initial }))
        .and_then(|c| c.with_inner_budget(300 * bounds.len()))
        .and_then(|c| {
            c.with_hyperparameters(HyperPolicy::refit_every(
                1,
                FitOptions::default().with_starts(3)?,
            )?)
        })
        .expect("valid");
    let mut optimiser = BayesOpt::for_points(config, GpConfig::new(kernel)).expect("valid");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    for _ in 0..initial + iterations {
        let theta = optimiser.ask(&mut rng).expect("ask");
        optimiser.tell_point(&theta, f(&theta)).expect("tell");
    }
    let x = optimiser.history().flat_map(|(t, _)| t.to_vec()).collect();
    (x, optimiser.values().to_vec())
}

fn best(y: &[f64]) -> f64 {
    y.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn matern_bo_finds_hartman3_optimum_in_few_evaluations() {
    let h3 = test_functions::by_name("hartman3").expect("known");
    // 3.86278 is the global maximum of −Hartman3. 30 evaluations of GP-EI typically come within 1 %;
    // DIRECT alone needs ~110 evaluations for 0.01 % (docs/direct.md) and random search hundreds for 1 %.
    // Measured relative errors, seeds 1–10: 0.0021 0.0434 0.0021 0.0013 0.0061 0.0018 0.0042 0.0021
    // 0.0021 0.0016 (seed 2 ends at 3.695).
    let errors: Vec<f64> = (1..=10)
        .map(|seed| {
            let kernel = Matern52::new(&[0.3; 3]).expect("valid");
            let (_, y) = maximise(kernel, |x| -(h3.f)(x), h3.bounds, 5, 25, seed);
            1.0 - best(&y) / -h3.f_min
        })
        .collect();
    let within = errors.iter().filter(|&&e| e <= 0.01).count();
    assert!(within >= 8, "{within} of 10 seeds within 1 %: {errors:?}");
    assert!(errors.iter().all(|&e| e < 0.05), "{errors:?}");
}

#[test]
fn the_loop_is_deterministic_under_a_seed() {
    let branin = test_functions::by_name("branin").expect("known");
    let run = || {
        maximise(
            SquaredExponential::new(&[0.1, 0.1]).expect("valid"),
            |x| -(branin.f)(x),
            branin.bounds,
            3,
            6,
            5,
        )
    };
    let ((xa, ya), (xb, yb)) = (run(), run());
    let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<u64>>();
    assert_eq!(bits(&xa), bits(&xb));
    assert_eq!(bits(&ya), bits(&yb));
}
