//! Gaussian-process speed: fit + predict of 1000 candidates, incremental append against refitting, and
//! hyper-parameter fitting by marginal likelihood.
//!
//! Run with `cargo bench --bench gp`. Figures and the machine they were measured on are in
//! `docs/core.md`.

use std::hint::black_box;

use bbk_core::gp::{FitMethod, FitOptions, GpConfig};
use bbk_core::kernel::{Kernel, Points, SquaredExponential};
use bbk_core::linalg::{Cholesky, JitterLadder};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::Mat;
use rand::{RngExt, SeedableRng};

const DIM: usize = 5;

fn random_points(n: usize, seed: u64) -> Points {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let flat = (0..n * DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
    Points::from_flat(DIM, flat).expect("finite")
}

fn targets(x: &Points) -> Vec<f64> {
    x.rows()
        .map(|r| 600.0 * (2.0 * r[0]).sin() + 300.0 * r[1] * r[2] - 100.0 * r[3] + r[4])
        .collect()
}

fn config() -> GpConfig<SquaredExponential> {
    GpConfig::new(SquaredExponential::new(&[2.0; DIM]).expect("valid"))
        .with_noise_variance(1e-4)
        .expect("valid")
}

fn fit_and_predict(c: &mut Criterion) {
    let mut group = c.benchmark_group("gp_fit_predict_1000");
    group.sample_size(20);
    let candidates = random_points(1000, 2);
    for n in [50, 100, 200, 500] {
        let x = random_points(n, 1);
        let y = targets(&x);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                let gp = config().fit(x.clone(), &y).expect("fit");
                black_box(gp.predict(&candidates).expect("predict"))
            })
        });
    }
    group.finish();
}

fn append_versus_refit(c: &mut Criterion) {
    let n = 500;
    let x = random_points(n, 3);
    let y = targets(&x);
    let head = Points::from_flat(DIM, x.as_flat()[..(n - 2) * DIM].to_vec()).expect("finite");
    let gp = config().fit(head, &y[..n - 2]).expect("fit");
    let mut group = c.benchmark_group("gp_add_500th_observation");
    group.sample_size(30);
    // A clone holds its factor without spare room, so this append also copies it into a larger buffer.
    let with_499 = {
        let mut g = gp.clone();
        g.append(x.row(n - 2), y[n - 2]).expect("append");
        g
    };
    group.bench_function("append_reallocating", |b| {
        b.iter_batched(
            || with_499.clone(),
            |mut g| {
                g.append(x.row(n - 1), y[n - 1]).expect("append");
                black_box(g)
            },
            BatchSize::LargeInput,
        )
    });
    // The usual case in a loop: the previous append reserved room, so this one only solves.
    group.bench_function("append", |b| {
        b.iter_batched(
            || {
                let mut g = gp.clone();
                g.append(x.row(n - 2), y[n - 2]).expect("append");
                g
            },
            |mut g| {
                g.append(x.row(n - 1), y[n - 1]).expect("append");
                black_box(g)
            },
            BatchSize::LargeInput,
        )
    });
    group.bench_function("refit", |b| {
        b.iter(|| black_box(config().fit(x.clone(), &y).expect("fit")))
    });
    group.finish();
}

/// ML-II with 5 starts by each search: the simplex (the default) at n = 50 and 200, L-BFGS with the
/// analytic gradient at n = 50, 200 and 500 (the simplex at 500 takes about 10 s a fit).
fn marginal_likelihood_fit(c: &mut Criterion) {
    let mut group = c.benchmark_group("gp_ml2_fit_5_starts");
    group.sample_size(10);
    for (method, name, sizes) in [
        (FitMethod::NelderMead, "nelder_mead", &[50, 200][..]),
        (FitMethod::Gradient, "lbfgs", &[50, 200, 500][..]),
    ] {
        for &n in sizes {
            let x = random_points(n, 4);
            let y = targets(&x);
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
                    let options = FitOptions::default().with_method(method);
                    black_box(
                        config()
                            .fit_hyperparameters(x.clone(), &y, &options, &mut rng)
                            .expect("fit"),
                    )
                })
            });
        }
    }
    group.finish();
}

/// One likelihood evaluation with its gradient at n = 500 against a plain fit (the factorisation and
/// weights), and two ways of forming `C⁻¹`: faer's triangular inverse (what `Cholesky::inverse` does)
/// and two triangular solves against the identity.
fn gradient_evaluation(c: &mut Criterion) {
    let mut group = c.benchmark_group("gp_gradient_evaluation");
    group.sample_size(20);
    let x = random_points(500, 4);
    let y = targets(&x);
    group.bench_function("likelihood_with_gradient/500", |b| {
        b.iter(|| {
            black_box(
                config()
                    .log_marginal_likelihood_with_gradient(&x, &y)
                    .expect("evaluates"),
            )
        })
    });
    group.bench_function("fit/500", |b| {
        b.iter(|| black_box(config().fit(x.clone(), &y).expect("fit")))
    });
    for n in [50, 200, 500] {
        let x = random_points(n, 4);
        let mut covariance = Mat::<f64>::zeros(n, n);
        config().kernel().gram(&x, covariance.as_mut());
        for i in 0..n {
            covariance[(i, i)] += 1e-4;
        }
        let factor =
            Cholesky::factor(covariance.as_ref(), &JitterLadder::default()).expect("positive");
        // faer's triangular inverse and product, as `Cholesky::inverse`.
        group.bench_with_input(BenchmarkId::new("triangular_inverse", n), &n, |b, _| {
            let mut buffer = faer::dyn_stack::MemBuffer::new(
                faer::linalg::cholesky::llt::inverse::inverse_scratch::<f64>(n, faer::Par::Seq),
            );
            b.iter(|| {
                let mut out = Mat::<f64>::zeros(n, n);
                faer::linalg::cholesky::llt::inverse::inverse(
                    out.as_mut(),
                    factor.lower(),
                    faer::Par::Seq,
                    faer::dyn_stack::MemStack::new(&mut buffer),
                );
                black_box(out)
            })
        });
        group.bench_with_input(BenchmarkId::new("solve_identity", n), &n, |b, _| {
            b.iter(|| {
                let mut out = Mat::<f64>::identity(n, n);
                factor.solve_in_place(out.as_mut());
                black_box(out)
            })
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    fit_and_predict,
    append_versus_refit,
    marginal_likelihood_fit,
    gradient_evaluation
);
criterion_main!(benches);
