//! numpy's float32 `cos` and `sin` (what Gymnasium's Acrobot uses for its first observation), bit for
//! bit, against numpy itself.
//!
//! The reference is `tests/data/numpy_float32/reference.txt`, written by `make_reference.py` beside it
//! with numpy 2.4.6 on an x86-64 CPU with AVX-512 and FMA3 (its header line names the features). It
//! holds 7 274 arguments: Acrobot's start range, a thousand each where numpy's cos or sin is not the
//! correctly rounded value (the case `f32::cos` gets wrong), every quadrant up to 10^5, arguments
//! beyond Cody–Waite's range, and special values.

use bbk_envs::classic::numpy_float32::{cos, sin};

const REFERENCE: &str = include_str!("data/numpy_float32/reference.txt");

fn parse(hex: &str) -> f32 {
    f32::from_bits(u32::from_str_radix(hex, 16).expect("reference.txt holds hex float32 bits"))
}

/// Equal bits, or both NaN (a NaN's payload carries no meaning here).
fn same(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn cos_and_sin_are_numpys_bit_for_bit() {
    let mut checked = 0;
    let mut not_correctly_rounded = 0;
    let mut wrong = Vec::new();
    for line in REFERENCE.lines().filter(|l| !l.starts_with('#')) {
        let fields: Vec<f32> = line.split(' ').map(parse).collect();
        let [x, want_cos, want_sin] = fields[..] else {
            panic!("a reference line has three fields: {line}");
        };
        if !same(want_cos, x.cos()) || !same(want_sin, x.sin()) {
            not_correctly_rounded += 1;
        }
        for (name, want, got) in [("cos", want_cos, cos(x)), ("sin", want_sin, sin(x))] {
            if !same(want, got) {
                wrong.push(format!(
                    "{name}({x:e} = {:#010x}): numpy {want:e}, ours {got:e}",
                    x.to_bits()
                ));
            }
        }
        checked += 1;
    }
    assert_eq!(checked, 7274, "reference.txt is complete");
    // The test has teeth: on these arguments the C library's float32 functions differ from numpy's.
    assert!(
        not_correctly_rounded >= 2000,
        "only {not_correctly_rounded} arguments tell the two apart"
    );
    assert!(
        wrong.is_empty(),
        "{} of {checked} differ:\n{}",
        wrong.len(),
        wrong.join("\n")
    );
}
