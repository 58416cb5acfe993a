//! DIRECT's own bookkeeping cost: `minimize` with 2000 evaluations in d = 5 on a trivial objective
//! (sum of squares), for both variants. Divide the reported time by the evaluation count (printed
//! once per variant) for ns per evaluation.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use bbk_core::direct::{Batch, DirectOptions, DirectVariant, minimize};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn run(options: &DirectOptions, bounds: &[(f64, f64)]) -> usize {
    minimize(options, bounds, |b: &Batch<'_>, out: &mut [f64]| {
        for (o, x) in out.iter_mut().zip(b.iter()) {
            *o = x.iter().map(|t| (t - 0.3) * (t - 0.3)).sum();
        }
    })
    .unwrap()
    .evaluations
}

fn bench(c: &mut Criterion) {
    let bounds = [(-1.0, 2.0); 5];
    let mut group = c.benchmark_group("direct_d5_2000_evals");
    for variant in [DirectVariant::Original, DirectVariant::LocallyBiased] {
        let options = DirectOptions::default()
            .with_variant(variant)
            .with_max_evaluations(2000)
            .unwrap()
            .with_volume_tolerance(0.0)
            .unwrap()
            .with_length_tolerance(0.0)
            .unwrap();
        let evaluations = run(&options, &bounds);
        println!("{variant:?}: {evaluations} evaluations per run");
        group.bench_with_input(
            BenchmarkId::new("minimize", format!("{variant:?}")),
            &options,
            |b, o| {
                b.iter(|| run(black_box(o), black_box(&bounds)));
            },
        );
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
