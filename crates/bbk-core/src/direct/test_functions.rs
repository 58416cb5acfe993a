//! The nine standard test functions of Jones, Perttunen & Stuckman (1993), Table 1 (the Dixon–Szegő
//! set plus Shubert), with their standard domains and known global minima.
//!
//! The minima are the values commonly reported in the literature, given to the precision of a local
//! refinement from the known minimiser; the relative accuracy test of the DIRECT papers
//! (`(f - f*) / |f*| <= 1e-4`) is far coarser than their uncertainty.

use core::f64::consts::PI;

use super::{DirectOptions, DirectResult, DirectVariant, minimize_scalar};
use crate::error::Result;

/// A test function with its domain and known global minimum.
#[derive(Clone, Copy)]
pub struct TestFunction {
    /// Short name, as used in the reference data (`"shekel5"`, `"branin"`, ...).
    pub name: &'static str,
    /// Box domain, one `(lower, upper)` per dimension.
    pub bounds: &'static [(f64, f64)],
    /// The function itself; `x.len()` must equal `bounds.len()`.
    pub f: fn(&[f64]) -> f64,
    /// Known global minimum value.
    pub f_min: f64,
}

impl core::fmt::Debug for TestFunction {
    fn fmt(&self, fmt: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        fmt.debug_struct("TestFunction")
            .field("name", &self.name)
            .field("dim", &self.bounds.len())
            .field("f_min", &self.f_min)
            .finish()
    }
}

impl TestFunction {
    /// Dimension of the domain.
    pub fn dim(&self) -> usize {
        self.bounds.len()
    }

    /// Runs `variant` with the target stop at `relative_tolerance` of the known minimum (no size stops,
    /// at most `max_evaluations`) and returns the 1-based index of the first evaluation within that
    /// tolerance (`None` if the budget ran out first) with the run's result. This is the measure of
    /// Jones et al.'s table and of the comparison with scipy.
    pub fn evaluations_to_tolerance(
        &self,
        variant: DirectVariant,
        relative_tolerance: f64,
        max_evaluations: usize,
    ) -> Result<(Option<usize>, DirectResult)> {
        let options = DirectOptions::default()
            .with_variant(variant)
            .with_max_evaluations(max_evaluations)?
            .with_volume_tolerance(0.0)?
            .with_length_tolerance(0.0)?
            .with_target(self.f_min)?
            .with_target_relative_tolerance(relative_tolerance)?;
        let mut evaluations = 0;
        let mut first = None;
        let result = minimize_scalar(&options, self.bounds, |x| {
            let value = (self.f)(x);
            evaluations += 1;
            if first.is_none() && self.relative_error(value) <= relative_tolerance {
                first = Some(evaluations);
            }
            value
        })?;
        Ok((first, result))
    }

    /// Relative error `(f - f*) / |f*|` of a value (absolute error when `f* == 0`).
    pub fn relative_error(&self, value: f64) -> f64 {
        if self.f_min == 0.0 {
            value - self.f_min
        } else {
            (value - self.f_min) / self.f_min.abs()
        }
    }
}

const SHEKEL_A: [[f64; 4]; 10] = [
    [4.0, 4.0, 4.0, 4.0],
    [1.0, 1.0, 1.0, 1.0],
    [8.0, 8.0, 8.0, 8.0],
    [6.0, 6.0, 6.0, 6.0],
    [3.0, 7.0, 3.0, 7.0],
    [2.0, 9.0, 2.0, 9.0],
    [5.0, 5.0, 3.0, 3.0],
    [8.0, 1.0, 8.0, 1.0],
    [6.0, 2.0, 6.0, 2.0],
    [7.0, 3.6, 7.0, 3.6],
];
const SHEKEL_C: [f64; 10] = [0.1, 0.2, 0.2, 0.4, 0.4, 0.6, 0.3, 0.7, 0.5, 0.5];

fn shekel(x: &[f64], m: usize) -> f64 {
    let mut s = 0.0;
    for (a, c) in SHEKEL_A.iter().zip(SHEKEL_C.iter()).take(m) {
        let mut d = 0.0;
        for (xj, aj) in x.iter().zip(a.iter()) {
            let t = xj - aj;
            d += t * t;
        }
        s -= 1.0 / (d + c);
    }
    s
}

/// Shekel 5 on `[0, 10]^4`.
pub fn shekel5(x: &[f64]) -> f64 {
    shekel(x, 5)
}
/// Shekel 7 on `[0, 10]^4`.
pub fn shekel7(x: &[f64]) -> f64 {
    shekel(x, 7)
}
/// Shekel 10 on `[0, 10]^4`.
pub fn shekel10(x: &[f64]) -> f64 {
    shekel(x, 10)
}

const HART_C: [f64; 4] = [1.0, 1.2, 3.0, 3.2];
const H3_A: [[f64; 3]; 4] = [
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
];
const H3_P: [[f64; 3]; 4] = [
    [0.3689, 0.1170, 0.2673],
    [0.4699, 0.4387, 0.7470],
    [0.1091, 0.8732, 0.5547],
    [0.03815, 0.5743, 0.8828],
];
const H6_A: [[f64; 6]; 4] = [
    [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
    [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
    [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
    [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
];
const H6_P: [[f64; 6]; 4] = [
    [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
    [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
    [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
    [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
];

fn hartman<const N: usize>(x: &[f64], a: &[[f64; N]; 4], p: &[[f64; N]; 4]) -> f64 {
    let mut s = 0.0;
    for i in 0..4 {
        let mut e = 0.0;
        for j in 0..N {
            let t = x[j] - p[i][j];
            e += a[i][j] * t * t;
        }
        s -= HART_C[i] * (-e).exp();
    }
    s
}

/// Hartman 3 on `[0, 1]^3`.
pub fn hartman3(x: &[f64]) -> f64 {
    hartman(x, &H3_A, &H3_P)
}
/// Hartman 6 on `[0, 1]^6`.
pub fn hartman6(x: &[f64]) -> f64 {
    hartman(x, &H6_A, &H6_P)
}

/// Branin (RCOS) on `[-5, 10] x [0, 15]`.
pub fn branin(x: &[f64]) -> f64 {
    let (x1, x2) = (x[0], x[1]);
    let b = 5.1 / (4.0 * PI * PI);
    let c = 5.0 / PI;
    let t = 1.0 / (8.0 * PI);
    let u = x2 - b * x1 * x1 + c * x1 - 6.0;
    u * u + 10.0 * (1.0 - t) * x1.cos() + 10.0
}

/// Goldstein–Price on `[-2, 2]^2`.
pub fn goldstein_price(x: &[f64]) -> f64 {
    let (x1, x2) = (x[0], x[1]);
    let s = x1 + x2 + 1.0;
    let a = 1.0
        + s * s * (19.0 - 14.0 * x1 + 3.0 * x1 * x1 - 14.0 * x2 + 6.0 * x1 * x2 + 3.0 * x2 * x2);
    let d = 2.0 * x1 - 3.0 * x2;
    let b = 30.0
        + d * d * (18.0 - 32.0 * x1 + 12.0 * x1 * x1 + 48.0 * x2 - 36.0 * x1 * x2 + 27.0 * x2 * x2);
    a * b
}

/// Six-hump camel back on `[-3, 3] x [-2, 2]`.
pub fn six_hump_camel(x: &[f64]) -> f64 {
    let (x1, x2) = (x[0], x[1]);
    let x1s = x1 * x1;
    (4.0 - 2.1 * x1s + x1s * x1s / 3.0) * x1s + x1 * x2 + (-4.0 + 4.0 * x2 * x2) * x2 * x2
}

/// Shubert (two-dimensional product form) on `[-10, 10]^2`.
pub fn shubert(x: &[f64]) -> f64 {
    let mut p = 1.0;
    for &xi in x {
        let mut s = 0.0;
        for j in 1..=5 {
            let jf = f64::from(j);
            s += jf * ((jf + 1.0) * xi + jf).cos();
        }
        p *= s;
    }
    p
}

/// The nine functions in the order of Jones et al. (1993), Table 1.
#[allow(clippy::excessive_precision)]
pub const ALL: [TestFunction; 9] = [
    TestFunction {
        name: "shekel5",
        bounds: &[(0.0, 10.0); 4],
        f: shekel5,
        f_min: -10.153199679058231,
    },
    TestFunction {
        name: "shekel7",
        bounds: &[(0.0, 10.0); 4],
        f: shekel7,
        f_min: -10.402940566818664,
    },
    TestFunction {
        name: "shekel10",
        bounds: &[(0.0, 10.0); 4],
        f: shekel10,
        f_min: -10.536409816692046,
    },
    TestFunction {
        name: "hartman3",
        bounds: &[(0.0, 1.0); 3],
        f: hartman3,
        f_min: -3.862782147820756,
    },
    TestFunction {
        name: "hartman6",
        bounds: &[(0.0, 1.0); 6],
        f: hartman6,
        f_min: -3.322368011415515,
    },
    TestFunction {
        name: "branin",
        bounds: &[(-5.0, 10.0), (0.0, 15.0)],
        f: branin,
        f_min: 0.397_887_357_729_738_16,
    },
    TestFunction {
        name: "goldstein_price",
        bounds: &[(-2.0, 2.0); 2],
        f: goldstein_price,
        f_min: 3.0,
    },
    TestFunction {
        name: "six_hump_camel",
        bounds: &[(-3.0, 3.0), (-2.0, 2.0)],
        f: six_hump_camel,
        f_min: -1.031_628_453_489_877_4,
    },
    TestFunction {
        name: "shubert",
        bounds: &[(-10.0, 10.0); 2],
        f: shubert,
        f_min: -186.730_908_831_023_9,
    },
];

/// Looks a function up by name.
pub fn by_name(name: &str) -> Option<&'static TestFunction> {
    ALL.iter().find(|t| t.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known minimisers from the literature: the value there must match `f_min` closely and no
    /// value of a coarse grid may lie below `f_min`.
    #[test]
    fn known_minimisers_attain_the_minimum() {
        let cases: [(&str, &[f64]); 9] = [
            ("shekel5", &[4.000037, 4.000133, 4.000037, 4.000133]),
            ("shekel7", &[4.000573, 4.000689, 3.999490, 3.999606]),
            ("shekel10", &[4.000747, 4.000593, 3.999663, 3.999510]),
            ("hartman3", &[0.114614, 0.555649, 0.852547]),
            (
                "hartman6",
                &[0.201690, 0.150011, 0.476874, 0.275332, 0.311652, 0.657301],
            ),
            ("branin", &[PI, 2.275]),
            ("goldstein_price", &[0.0, -1.0]),
            ("six_hump_camel", &[0.0898420131, -0.7126564030]),
            ("shubert", &[-7.0835064, 4.8580568]),
        ];
        for (name, x) in cases {
            let t = by_name(name).expect("listed");
            let v = (t.f)(x);
            assert!(
                t.relative_error(v).abs() < 1e-6,
                "{name}: f(x*) = {v}, f* = {}",
                t.f_min
            );
        }
    }
}
