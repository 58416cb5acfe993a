//! One Bayesian-optimisation step (tell + ask) with fitted SE-ARD and Matérn-ARD hyper-parameters under
//! the warm gradient schedule (`--refit fresh-every=10,method=gradient`): the bbk side of
//! `benches/peers/botorch_step.py` in Rust, with what the Python side cannot show, the evaluations of
//! each refit and where one likelihood evaluation's time goes.
//!
//! The problem is the script's: d = 5, the unit cube, n uniform points of a sum of sines, told as
//! unasked evaluations; then one untimed ask (the first refit runs every start), then
//! `BBK_BENCH_STEPS` (default 10) timed steps, the tenth of which refits from all five starts
//! (`BBK_BENCH_FRESH`, default 10, sets `fresh-every`). Sizes from `BBK_BENCH_N` (default `500`). Run with `cargo bench --bench ard_step`; figures in docs/gp.md
//! ("One BO step against BoTorch's").
#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::Instant;

use bbk_core::bo::{BayesOpt, BayesOptConfig, Event, HyperPolicy};
use bbk_core::gp::{FitMethod, FitOptions, GpConfig};
use bbk_core::kernel::{Kernel, Matern52, Points, SquaredExponential};
use bbk_core::linalg::{Cholesky, JitterLadder};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

const D: usize = 5;

/// The script's objective: one broad optimum in the unit cube.
fn objective(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(d, v)| (3.0 * v + d as f64).sin() * (1.0 + 0.1 * d as f64))
        .sum()
}

fn uniform_points(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Pcg64::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..D).map(|_| rng.random_range(0.0..1.0)).collect())
        .collect()
}

fn steps<K: Kernel<Data = Points, Query = Points> + 'static>(
    label: &str,
    kernel: K,
    n: usize,
    (steps, fresh_every): (usize, usize),
) {
    let options = FitOptions::default().with_method(FitMethod::Gradient);
    let policy = HyperPolicy::refit_schedule(1, fresh_every, 2.0, options).unwrap();
    let config = BayesOptConfig::new(vec![(0.0, 1.0); D])
        .and_then(|c| c.with_hyperparameters(policy))
        .unwrap()
        .with_foreign_points(true);
    let mut bo = BayesOpt::for_points(config, GpConfig::new(kernel)).unwrap();
    let refits = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&refits);
    bo.add_observer(move |e: &Event<'_>| {
        if let Event::Refit {
            evaluations,
            seconds,
            starts,
            ..
        } = e
        {
            sink.lock().unwrap().push((*evaluations, *seconds, *starts));
        }
    });
    for x in uniform_points(n, 1) {
        bo.tell_point(&x, objective(&x)).unwrap();
    }
    let mut rng = Pcg64::seed_from_u64(0);
    let start = Instant::now();
    let mut theta = bo.ask(&mut rng).unwrap();
    println!(
        "| {label} | {n} | first ask | {:.3} | | |",
        start.elapsed().as_secs_f64()
    );
    let mut total = 0.0;
    for step in 1..=steps {
        let start = Instant::now();
        bo.tell_point(&theta, objective(&theta)).unwrap();
        theta = bo.ask(&mut rng).unwrap();
        let seconds = start.elapsed().as_secs_f64();
        total += seconds;
        let (evaluations, fit, starts) = *refits.lock().unwrap().last().unwrap();
        println!("| {label} | {n} | {step} | {seconds:.4} | {fit:.4} | {evaluations} ({starts}) |");
    }
    println!(
        "| {label} | {n} | mean of {steps} | {:.4} | | |",
        total / steps as f64
    );
}

/// The parts of one likelihood evaluation with its gradient at n points (SE, ρ = 3), the mean of 20.
fn evaluation_parts(n: usize) {
    let x = Points::from_flat(D, uniform_points(n, 1).concat()).unwrap();
    // Precisions of 3 give a Gram matrix that is far from both the identity and all ones.
    let kernel = SquaredExponential::new(&[3.0; D]).unwrap();
    let repeats = 20;
    let time = |f: &mut dyn FnMut()| {
        let start = Instant::now();
        for _ in 0..repeats {
            f();
        }
        start.elapsed().as_secs_f64() * 1e3 / repeats as f64
    };
    let mut gram = faer::Mat::<f64>::zeros(n, n);
    let gram_ms = time(&mut || kernel.gram(&x, gram.as_mut()));
    for i in 0..n {
        gram[(i, i)] += 1e-2;
    }
    let mut factor = None;
    let factor_ms = time(&mut || {
        factor = Some(Cholesky::factor(gram.as_ref(), &JitterLadder::default()).unwrap())
    });
    let factor = factor.unwrap();
    let mut inverse = faer::Mat::<f64>::zeros(n, n);
    let inverse_ms = time(&mut || inverse = factor.inverse());
    let mut out = vec![0.0; D];
    let contractions_ms =
        time(&mut || _ = kernel.gram_gradient_contractions(&x, inverse.as_ref(), &mut out));
    println!(
        "n = {n}, one evaluation's parts (ms): Gram {gram_ms:.2}, Cholesky {factor_ms:.2}, \
         inverse {inverse_ms:.2}, gradient contractions {contractions_ms:.2}"
    );
}

fn main() {
    let sizes: Vec<usize> = std::env::var("BBK_BENCH_N")
        .unwrap_or_else(|_| "500".into())
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let setting = |name: &str| -> usize {
        std::env::var(name)
            .ok()
            .map(|v| v.parse().unwrap())
            .unwrap_or(10)
    };
    let count = (setting("BBK_BENCH_STEPS"), setting("BBK_BENCH_FRESH"));
    println!("| kernel | n | step | s | of it fit, s | evaluations (starts) |");
    println!("| --- | --: | --- | --: | --: | --- |");
    for &n in &sizes {
        steps(
            "SE-ARD",
            SquaredExponential::new(&[1.0; D]).unwrap(),
            n,
            count,
        );
        steps("Matérn-ARD", Matern52::new(&[1.0; D]).unwrap(), n, count);
    }
    for &n in &sizes {
        evaluation_parts(n);
    }
}
