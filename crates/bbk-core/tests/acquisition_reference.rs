//! Acquisition functions and Gaussian special functions against independent references.
//!
//! The reference is `tests/data/acquisition/reference.json`, made by `make_reference.py` beside it
//! with mpmath at 80+ digits (the exact answer for the exact double inputs, correctly rounded to 25
//! digits); scipy.special values are recorded beside it for comparison. Run
//!
//! ```text
//! cargo test -p bbk-core --test integration acquisition_reference:: -- --nocapture
//! ```
//!
//! to print the table of measured errors that `docs/acquisition.md` quotes.
//!
//! # Tolerances
//!
//! Errors are relative to the reference, `|ours − ref| / |ref|`, except where the reference is below
//! the smallest normal double (2.2e-308), where they are absolute (the result is subnormal and has
//! fewer bits; a subnormal ulp is 4.9e-324). Each tolerance is `C·ε·κ` with ε = 2⁻⁵² and κ the
//! condition number of the problem *for double inputs*, computed by the script:
//!
//! * EI: κ = 1 + |zΦ(z)/h(z)|·(2 + kd) where kd = (|μ|+|best|+ξ)/|μ−best−ξ| is the amplification of
//!   the rounding of d = μ−best−ξ, and |zΦ/h| = ∂ln EI/∂ln d ≈ z² in the lower tail: no double
//!   implementation can beat ε·κ there, because d and z = d/σ are themselves rounded. C = 8 covers
//!   the ~4 roundings of evaluating h (exp, erfc/erfcx, products; each libm call < 1 ulp), with a
//!   factor 2 margin; in −15 < z < −1 the 1 − r cancellation amplifies those by ≈ z², the same order as
//!   κ, so the bound is unchanged.
//! * log-EI: the absolute error of ln EI is the relative error of EI, so the bound is
//!   C·ε·(κ + |ln EI|), the second term for the rounding of the result itself (C = 8 as above).
//! * PI, log-PI: the same with κ = 1 + |zφ(z)/Φ(z)|·(2 + kd) (∂ln Φ/∂ln d).
//! * UCB: three roundings (√β, product, sum) on a sum with condition (|μ| + √βσ)/|UCB|: C = 2, i.e.
//!   a small margin over the 1.5 ulp worst case.
//! * Special functions (exact double input, no input rounding to amplify): 4 ulp for φ, Φ, ln Φ,
//!   erfcx and log1mexp, as documented in `special.rs` ("a few ulp"); the measured maxima are
//!   printed and are ≤ 2 ulp.

use bbk_core::acquisition::{
    expected_improvement, log_expected_improvement, log_probability_of_improvement,
    probability_of_improvement, upper_confidence_bound,
};
use bbk_core::special::{erfcx, log_ndtr, log_norm_pdf, log1mexp, norm_cdf, norm_pdf};
use serde_json::Value;
use std::collections::BTreeMap;

const EPS: f64 = f64::EPSILON;
/// One subnormal ulp.
const TINY: f64 = 5e-324;

fn reference() -> Value {
    serde_json::from_str(include_str!("data/acquisition/reference.json"))
        .expect("reference.json parses")
}

/// A number stored as a decimal string ("inf", "-inf" included); Rust's parse is correctly rounded.
fn num(row: &Value, key: &str) -> f64 {
    let s = row[key]
        .as_str()
        .unwrap_or_else(|| panic!("{key} missing in {row}"));
    s.parse().unwrap_or_else(|e| panic!("{key} = {s}: {e}"))
}

/// Error of `got` against `want`: relative, or absolute below the normal range; 0 when both are the
/// same infinity or both zero.
fn error(got: f64, want: f64) -> f64 {
    if got.to_bits() == want.to_bits() || (got == 0.0 && want == 0.0) {
        return 0.0;
    }
    if want.is_infinite() || got.is_nan() {
        return f64::INFINITY;
    }
    (got - want).abs() / want.abs().max(f64::MIN_POSITIVE)
}

/// Error of a logarithm: relative to max(|want|, 1), i.e. absolute where |ln x| < 1 (x ∈ (1/e, e)),
/// where a relative error would be meaningless (ln x crosses 0).
fn error_log(got: f64, want: f64) -> f64 {
    if got.to_bits() == want.to_bits() || (got == 0.0 && want == 0.0) {
        return 0.0;
    }
    if want.is_infinite() || got.is_nan() {
        return f64::INFINITY;
    }
    (got - want).abs() / want.abs().max(1.0)
}

/// Collects per-(function, regime) maxima and the failures.
#[derive(Default)]
struct Report {
    /// (function, regime) → (max error, max error/tolerance, count).
    max: BTreeMap<(String, String), (f64, f64, usize)>,
    failures: Vec<String>,
}

impl Report {
    /// Records one comparison: `err` must be ≤ `tol` (both already in the units of [`error`]).
    fn check(
        &mut self,
        function: &str,
        regime: &str,
        err: f64,
        tol: f64,
        what: impl FnOnce() -> String,
    ) {
        let e = self
            .max
            .entry((function.to_owned(), regime.to_owned()))
            .or_insert((0.0, 0.0, 0));
        e.0 = e.0.max(err);
        e.1 = e.1.max(err / tol);
        e.2 += 1;
        if err.is_nan() || tol.is_nan() || err > tol {
            self.failures.push(format!(
                "{function} [{regime}] error {err:.3e} > tolerance {tol:.3e}: {}",
                what()
            ));
        }
    }

    fn finish(self, title: &str) {
        use std::fmt::Write as _;
        // One print, so that tests running in parallel do not interleave their tables.
        let mut t = format!(
            "\n{title}\n{:<28} {:<22} {:>6} {:>12} {:>14}\n",
            "function", "regime", "n", "max error", "max err/tol"
        );
        for ((f, r), (m, q, n)) in &self.max {
            let _ = writeln!(t, "{f:<28} {r:<22} {n:>6} {m:>12.3e} {q:>14.3}");
        }
        print!("{t}");
        assert!(
            self.failures.is_empty(),
            "{} failures:\n{}",
            self.failures.len(),
            self.failures.join("\n")
        );
    }
}

/// The regime of the implementation a z falls in.
fn regime(z: Option<f64>) -> &'static str {
    match z {
        None => "std = 0",
        Some(z) if z >= -1.0 => "z >= -1",
        Some(z) if z > -15.0 => "-15 < z < -1",
        Some(z) if z > -1e6 => "-1e6 < z <= -15",
        Some(_) => "z <= -1e6",
    }
}

/// Tolerance of a result whose reference may be subnormal: relative `rel` of |want|, and at least a
/// few subnormal ulps, all in the units of [`error`].
fn tol_of(rel: f64, want: f64) -> f64 {
    // `rel` may be +∞ (κ ≈ z² overflows for |z| > 1e154) while `want` is 0; 0·∞ would be NaN.
    let abs = if want == 0.0 { 0.0 } else { rel * want.abs() } + 4.0 * TINY;
    abs / want.abs().max(f64::MIN_POSITIVE)
}

#[test]
fn acquisition_matches_mpmath() {
    let data = reference();
    let rows = data["acquisition"].as_array().expect("acquisition rows");
    assert!(rows.len() > 400, "reference has {} rows", rows.len());
    let mut rep = Report::default();
    for row in rows {
        let (mean, std, best, xi, beta) = (
            num(row, "mean"),
            num(row, "std"),
            num(row, "best"),
            num(row, "xi"),
            num(row, "beta"),
        );
        let z = if row["z"].is_null() {
            None
        } else {
            Some(num(row, "z"))
        };
        // Rows with std = 1, best = 0, xi = 0 have exact d and z, so their error is the
        // implementation's own, without the input-rounding amplification κ: reported separately
        // (marked "exact z") under the same tolerance.
        let exact = std.to_bits() == 1f64.to_bits() && best == 0.0 && xi == 0.0;
        let reg = &if exact {
            format!("{} exact z", regime(z))
        } else {
            regime(z).to_owned()
        };
        let (cond_ei, cond_pi) = (num(row, "cond_ei"), num(row, "cond_pi"));
        let case = || format!("mean={mean:e} std={std:e} best={best:e} xi={xi:e} z={z:?}");

        let want = num(row, "ei");
        let got = expected_improvement(mean, std, best, xi);
        rep.check(
            "expected_improvement",
            reg,
            error(got, want),
            tol_of(8.0 * EPS * cond_ei, want),
            || format!("{} got {got:e} want {want:e}", case()),
        );

        let want = num(row, "log_ei");
        let got = log_expected_improvement(mean, std, best, xi);
        let tol = if want.is_infinite() {
            0.0
        } else {
            8.0 * EPS * (cond_ei + want.abs()) / want.abs().max(1.0)
        };
        rep.check(
            "log_expected_improvement",
            reg,
            error_log(got, want),
            tol,
            || format!("{} got {got:e} want {want:e}", case()),
        );
        if std > 0.0 && want.abs() < 1e300 {
            assert!(got.is_finite(), "log-EI not finite: {}", case());
        }

        let want = num(row, "pi");
        let got = probability_of_improvement(mean, std, best, xi);
        rep.check(
            "probability_of_improvement",
            reg,
            error(got, want),
            tol_of(8.0 * EPS * cond_pi, want),
            || format!("{} got {got:e} want {want:e}", case()),
        );

        let want = num(row, "log_pi");
        let got = log_probability_of_improvement(mean, std, best, xi);
        let tol = if want.is_infinite() {
            0.0
        } else {
            8.0 * EPS * (cond_pi + want.abs()) / want.abs().max(1.0)
        };
        rep.check(
            "log_probability_of_impr.",
            reg,
            error_log(got, want),
            tol,
            || format!("{} got {got:e} want {want:e}", case()),
        );

        let want = num(row, "ucb");
        let got = upper_confidence_bound(mean, std, beta);
        let cond = (mean.abs() + beta.sqrt() * std) / want.abs();
        rep.check(
            "upper_confidence_bound",
            "all",
            error(got, want),
            2.0 * EPS * cond.max(1.0),
            || format!("{} beta={beta} got {got:e} want {want:e}", case()),
        );
    }
    rep.finish("acquisition vs mpmath (error: relative; tolerance C·ε·κ, see the file header)");
}

#[test]
fn special_functions_match_mpmath() {
    let data = reference();
    let sp = &data["special"];
    let mut ours = Report::default();
    // scipy's errors against mpmath, for comparison only (not asserted: scipy's ndtr and log_ndtr
    // carry the ε·z² error of rounding −z/√2, and ndtr does not use erfcx in the tail).
    let mut scipy = BTreeMap::<(String, &str), f64>::new();
    let ulp = |n: f64| n * EPS;
    let zreg = |z: f64| {
        if z < -37.5 {
            "z < -37.5"
        } else if z < -1.0 {
            "-37.5 <= z < -1"
        } else if z <= 0.0 {
            "-1 <= z <= 0"
        } else {
            "z > 0"
        }
    };
    // (Φ and φ are subnormal for 37.5 < |z| < 38.6 and 0 beyond; their errors there are absolute.)
    let mut n_norm = 0;
    for row in sp["norm"].as_array().expect("norm rows") {
        n_norm += 1;
        let z = num(row, "z");
        let reg = zreg(z);
        for (name, got, want) in [
            ("norm_pdf", norm_pdf(z), num(row, "pdf")),
            ("norm_cdf", norm_cdf(z), num(row, "cdf")),
        ] {
            ours.check(name, reg, error(got, want), tol_of(ulp(4.0), want), || {
                format!("z={z:e} got {got:e} want {want:e}")
            });
        }
        for (name, got, want) in [
            ("log_ndtr", log_ndtr(z), num(row, "log_cdf")),
            ("log_norm_pdf", log_norm_pdf(z), num(row, "log_pdf")),
        ] {
            // log_ndtr(z > 0) ≈ −φ(z)/z is tiny: relative error there is what log1p buys; below the
            // normal range the reference is 0 and so must ours be (to a few subnormal ulps).
            let (err, tol) = if want.abs() < 1.0 {
                (error(got, want), tol_of(ulp(4.0), want))
            } else {
                (error_log(got, want), ulp(4.0))
            };
            ours.check(name, reg, err, tol, || {
                format!("z={z:e} got {got:e} want {want:e}")
            });
        }
        for (name, got, want) in [
            ("scipy ndtr", num(row, "scipy_ndtr"), num(row, "cdf")),
            (
                "scipy log_ndtr",
                num(row, "scipy_log_ndtr"),
                num(row, "log_cdf"),
            ),
        ] {
            let e = scipy.entry((name.to_owned(), reg)).or_insert(0.0);
            *e = e.max(error(got, want));
        }
    }
    assert!(n_norm > 100);
    for row in sp["erfcx"].as_array().expect("erfcx rows") {
        let x = num(row, "x");
        let reg = if x < 0.0 {
            "x < 0"
        } else if x < 25.0 {
            "0 <= x < 25"
        } else {
            "x >= 25 (asymptotic)"
        };
        let (got, want) = (erfcx(x), num(row, "erfcx"));
        ours.check(
            "erfcx",
            reg,
            error(got, want),
            tol_of(ulp(4.0), want),
            || format!("x={x:e} got {got:e} want {want:e}"),
        );
        let e = scipy.entry(("scipy erfcx".to_owned(), reg)).or_insert(0.0);
        *e = e.max(error(num(row, "scipy_erfcx"), want));
    }
    for row in sp["log1mexp"].as_array().expect("log1mexp rows") {
        let x = num(row, "x");
        let (got, want) = (log1mexp(x), num(row, "log1mexp"));
        ours.check("log1mexp", "x < 0", error(got, want), ulp(4.0), || {
            format!("x={x:e} got {got:e} want {want:e}")
        });
    }
    let mut t = String::from("\nscipy.special vs mpmath (for comparison; error as for ours)\n");
    for ((f, r), m) in &scipy {
        t += &format!("{f:<28} {r:<22} {m:>12.3e}\n");
    }
    print!("{t}");
    ours.finish(
        "bbk_core::special vs mpmath (error: relative, absolute below 2.2e-308; tolerance 4 ulp)",
    );
}

/// The tests can fail: a deliberately perturbed implementation is caught.
#[test]
fn tolerances_catch_a_one_part_in_1e13_error() {
    let data = reference();
    // The best-conditioned ordinary row: there the tolerance is tightest (8ε·κ with κ ≈ 3).
    let row = data["acquisition"]
        .as_array()
        .expect("rows")
        .iter()
        .filter(|r| r["regime"] == "ordinary")
        .min_by(|a, b| num(a, "cond_ei").total_cmp(&num(b, "cond_ei")))
        .expect("an ordinary row");
    let (mean, std, best, xi) = (
        num(row, "mean"),
        num(row, "std"),
        num(row, "best"),
        num(row, "xi"),
    );
    let want = num(row, "ei");
    let got = expected_improvement(mean, std, best, xi) * (1.0 + 1e-13);
    assert!(error(got, want) > tol_of(8.0 * EPS * num(row, "cond_ei"), want));
}
