//! Environment steps per second, single thread, through the `Env` trait object as `make` returns it.
//!
//! Run with `cargo bench --bench envs`; `python3 benches/gymnasium_steps_per_second.py` measures
//! Gymnasium on the same machine. The figures are in `docs/domains.md`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};

const STEPS: usize = 10_000;

fn steps_per_second(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_steps");
    group.throughput(Throughput::Elements(STEPS as u64));
    for name in bbk_envs::names() {
        let mut env = bbk_envs::make(name).expect("registered");
        let n = env.action_space().num_discrete().expect("discrete");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let actions: Vec<usize> = (0..STEPS).map(|_| rng.random_range(0..n)).collect();
        group.bench_with_input(BenchmarkId::from_parameter(name), &name, |b, _| {
            b.iter(|| {
                let mut seed = 0;
                env.reset(Some(seed)).expect("reset");
                let mut total = 0.0;
                for &action in &actions {
                    let step = env.step(action.into()).expect("step");
                    total += step.reward;
                    if step.done() {
                        seed += 1;
                        env.reset(Some(seed)).expect("reset");
                    }
                }
                black_box(total)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, steps_per_second);
criterion_main!(benches);
