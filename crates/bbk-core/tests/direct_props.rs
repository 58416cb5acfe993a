//! Property tests of `bbk_core::direct`: invariants on random boxes and objectives, and hostile
//! inputs that must give typed errors or valid results, never panics.
#![allow(clippy::unwrap_used)]

use bbk_core::Error;
use bbk_core::direct::{
    Batch, DirectOptions, DirectStop, DirectVariant, minimize, minimize_scalar,
};
use proptest::prelude::*;

fn variant() -> impl Strategy<Value = DirectVariant> {
    prop_oneof![
        Just(DirectVariant::Original),
        Just(DirectVariant::OriginalTextbook),
        Just(DirectVariant::LocallyBiased)
    ]
}

fn boxes() -> impl Strategy<Value = Vec<(f64, f64)>> {
    prop::collection::vec(
        (-1e3..1e3f64, 1e-3..1e3f64).prop_map(|(lo, w)| (lo, lo + w)),
        1..5,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn results_are_consistent(bounds in boxes(), v in variant(), budget in 1usize..400,
                              shift in prop::collection::vec(-2.0..2.0f64, 4), seed in 0u32..4) {
        let f = |x: &[f64]| -> f64 {
            x.iter().enumerate().map(|(i, &xi)| {
                let t = xi - shift[i] * 100.0;
                match seed { 0 => t * t, 1 => t.abs(), 2 => (t / 50.0).sin() + t * t * 1e-4, _ => (t * 0.01).cos() }
            }).sum()
        };
        let opts = DirectOptions::default().with_variant(v).with_max_evaluations(budget).unwrap();
        let mut calls = 0usize;
        let r = minimize_scalar(&opts, &bounds, |x| { calls += 1; f(x) }).unwrap();
        prop_assert!(r.evaluations <= budget);
        prop_assert_eq!(r.evaluations, calls);
        prop_assert!(r.best_evaluation < r.evaluations);
        prop_assert_eq!(r.x.len(), bounds.len());
        for (xi, &(lo, hi)) in r.x.iter().zip(bounds.iter()) {
            prop_assert!(lo <= *xi && *xi <= hi, "{} outside [{}, {}]", xi, lo, hi);
        }
        prop_assert_eq!(f(&r.x).to_bits(), r.fun.to_bits());
    }

    #[test]
    fn batches_are_well_formed(bounds in boxes(), v in variant(), budget in 1usize..300) {
        let opts = DirectOptions::default().with_variant(v).with_max_evaluations(budget).unwrap();
        let d = bounds.len();
        let mut total = 0;
        let r = minimize(&opts, &bounds, |b: &Batch<'_>, out: &mut [f64]| {
            assert!(!b.is_empty());
            assert_eq!(b.dim(), d);
            assert_eq!(out.len(), b.len());
            assert_eq!(b.as_flat().len(), b.len() * d);
            total += b.len();
            for (o, x) in out.iter_mut().zip(b.iter()) {
                *o = x.iter().map(|t| t * t).sum();
            }
        }).unwrap();
        prop_assert_eq!(r.evaluations, total);
        prop_assert!(total <= budget);
    }

    #[test]
    fn nan_objective_is_a_typed_error(bad in 0usize..200, v in variant()) {
        let opts = DirectOptions::default().with_variant(v).with_max_evaluations(300).unwrap();
        let mut k = 0usize;
        let r = minimize_scalar(&opts, &[(0.0, 1.0), (-1.0, 1.0)], |x| {
            k += 1;
            if k - 1 == bad { f64::NAN } else { x[0] + x[1] }
        });
        match r {
            Err(Error::BadObjectiveValue { evaluation, value, .. }) => {
                prop_assert_eq!(evaluation, bad);
                prop_assert!(value.is_nan());
            }
            other => prop_assert!(false, "expected BadObjectiveValue, got {:?}", other),
        }
    }

    #[test]
    fn infinite_values_are_infeasible_not_fatal(v in variant(), budget in 1usize..500, cut in -0.9..0.9f64) {
        // +inf on half of the box (x0 > cut): the best point must be feasible if any was.
        let opts = DirectOptions::default().with_variant(v).with_max_evaluations(budget).unwrap();
        let r = minimize_scalar(&opts, &[(-1.0, 1.0), (-1.0, 1.0)], |x| {
            if x[0] > cut { f64::INFINITY } else { (x[0] - 0.5).powi(2) + x[1] * x[1] }
        }).unwrap();
        prop_assert!(r.evaluations <= budget);
        if r.fun.is_finite() { prop_assert!(r.x[0] <= cut); }
    }

    #[test]
    fn hostile_bounds_are_typed_errors(lo in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), -10.0..10.0f64],
                                       hi in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), -10.0..10.0f64]) {
        let bounds = [(0.0, 1.0), (lo, hi)];
        let r = minimize_scalar(&DirectOptions::default(), &bounds, |x| x[0]);
        if lo.is_finite() && hi.is_finite() && lo < hi {
            prop_assert!(r.is_ok());
        } else {
            match r {
                Err(Error::InvalidBounds { dim, .. }) => prop_assert_eq!(dim, 1),
                other => prop_assert!(false, "expected InvalidBounds, got {:?}", other),
            }
        }
    }
}

#[test]
fn empty_bounds_zero_budget_and_bad_options() {
    assert!(matches!(
        minimize_scalar(&DirectOptions::default(), &[], |_| 0.0),
        Err(Error::Empty { what: "bounds" })
    ));
    assert!(matches!(
        DirectOptions::default().with_max_evaluations(0),
        Err(Error::InvalidParameter {
            name: "max_evaluations",
            ..
        })
    ));
    assert!(matches!(
        DirectOptions::default().with_epsilon(f64::NAN),
        Err(Error::InvalidParameter {
            name: "epsilon",
            ..
        })
    ));
    // Huge finite bounds whose width overflows.
    assert!(matches!(
        minimize_scalar(&DirectOptions::default(), &[(-1e308, 1e308)], |x| x[0]),
        Err(Error::InvalidBounds { dim: 0, .. })
    ));
    // Negative infinity is rejected with the evaluation index.
    let r = minimize_scalar(&DirectOptions::default(), &[(0.0, 1.0)], |_| {
        f64::NEG_INFINITY
    });
    assert!(matches!(
        r,
        Err(Error::BadObjectiveValue { evaluation: 0, .. })
    ));
    // Everything infeasible: a valid result with fun = +inf.
    let r = minimize_scalar(
        &DirectOptions::default().with_max_evaluations(50).unwrap(),
        &[(0.0, 1.0)],
        |_| f64::INFINITY,
    )
    .unwrap();
    assert!(r.fun.is_infinite() && r.evaluations <= 50);
    // One evaluation only.
    let r = minimize_scalar(
        &DirectOptions::default().with_max_evaluations(1).unwrap(),
        &[(2.0, 4.0)],
        |x| x[0],
    )
    .unwrap();
    assert_eq!(
        (r.evaluations, r.x[0].to_bits(), r.stop),
        (1, 3.0f64.to_bits(), DirectStop::MaxEvaluations)
    );
    // Iteration limit.
    let r = minimize_scalar(
        &DirectOptions::default().with_max_iterations(3).unwrap(),
        &[(0.0, 1.0)],
        |x| x[0],
    )
    .unwrap();
    assert_eq!((r.iterations, r.stop), (3, DirectStop::MaxIterations));
}
