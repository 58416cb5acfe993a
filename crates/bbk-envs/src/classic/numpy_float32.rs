//! numpy's float32 `cos` and `sin`, bit for bit.
//!
//! Gymnasium's Acrobot computes its first observation from a float32 state, so `np.cos` and `np.sin`
//! run in float32. On a CPU with FMA3 (every x86-64-v3 machine, which this project's machines are),
//! numpy 2 does not call the C library there: it evaluates its own SIMD approximation (Cody–Waite range
//! reduction and minimax polynomials, at most 1.49 ulp from the true value), and for about one
//! argument in 1 400 near zero the result is one float32 ulp away from the correctly rounded one that
//! `f32::cos` gives. This module is that algorithm, transcribed operation for operation from
//! `numpy/_core/src/umath/loops_trigonometric.dispatch.cpp` (`simd_sincos_f32`, numpy 2.4). Every
//! `hn::MulAdd` is a fused multiply–add, so it is [`f32::mul_add`] here, which is exactly rounded
//! whether or not the CPU has FMA.
//!
//! Beyond Cody–Waite's range (|x| > 71476.0625 for cos, > 117435.992 for sin) numpy calls the C
//! library's `cosf`/`sinf`, as `f32::cos`/`f32::sin` do on Linux. On a CPU without FMA3 numpy calls
//! the C library for every argument, and these functions do not match it there.
//!
//! The test `crates/bbk-envs/tests/numpy_float32.rs` compares both functions with numpy on 7 274
//! arguments, among them a thousand each where numpy is not correctly rounded.

/// Which of the two functions `sincos` computes.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Trig {
    Sin,
    Cos,
}

/// numpy's `np.cos` of a float32.
pub fn cos(x: f32) -> f32 {
    sincos(x, Trig::Cos)
}

/// numpy's `np.sin` of a float32.
pub fn sin(x: f32) -> f32 {
    sincos(x, Trig::Sin)
}

fn sincos(x: f32, op: Trig) -> f32 {
    if x.is_nan() {
        return f32::NAN;
    }
    // numpy's `117435.992f` (117 435.992 187 5) and `71476.0625f`, by their bits.
    let max_cody = match op {
        Trig::Sin => f32::from_bits(0x47e5_5dff),
        Trig::Cos => f32::from_bits(0x478b_9a08),
    };
    if x.abs() > max_cody {
        return match op {
            Trig::Sin => x.sin(),
            Trig::Cos => x.cos(),
        };
    }
    const TWO_OVER_PI: f32 = f32::from_bits(0x3f22_f983); // 0x1.45f306p-1
    const PIO2_HIGH: f32 = f32::from_bits(0xbfc9_0fd8); // -0x1.921fb0p+00
    const PIO2_MED: f32 = f32::from_bits(0xb4a8_885a); // -0x1.5110b4p-22
    const PIO2_LOW: f32 = f32::from_bits(0xa7c2_34c4); // -0x1.846988p-48
    const RINT_MAGIC: f32 = f32::from_bits(0x4b40_0000); // 0x1.800000p+23

    // Round to nearest by the magic constant, as numpy does (|x·2/π| ≤ 2^22 here). numpy writes a
    // product and a sum, but GCC, which builds numpy's wheels, contracts them into one fused
    // multiply–add (`-ffp-contract=fast`, its default): `x·2/π` is not rounded before the sum. The
    // difference shows when x·2/π lies within half a float32 ulp of a half-integer (x = −76473.44).
    let quadrant = x.mul_add(TWO_OVER_PI, RINT_MAGIC) - RINT_MAGIC;
    let mut reduced = quadrant.mul_add(PIO2_HIGH, x);
    reduced = quadrant.mul_add(PIO2_MED, reduced);
    reduced = quadrant.mul_add(PIO2_LOW, reduced);
    let reduced2 = reduced * reduced;

    let cos_poly = cosine_poly(reduced2);
    let sin_poly = sine_poly(reduced, reduced2);

    // `quadrant` is an integer-valued float32 of magnitude below 2^17: the cast is exact.
    let mut k = quadrant as i32;
    if op == Trig::Cos {
        k += 1;
    }
    let value = if k & 1 == 0 { sin_poly } else { cos_poly };
    if k & 2 == 2 { 0.0 - value } else { value }
}

/// numpy's polynomial for cos on [−π/4, π/4], in x².
fn cosine_poly(x2: f32) -> f32 {
    let invf8 = f32::from_bits(0x37cc_730b); // 0x1.98e616p-16
    let invf6 = f32::from_bits(0xbab6_036e); // -0x1.6c06dcp-10
    let invf4 = f32::from_bits(0x3d2a_aa9e); // 0x1.55553cp-05
    let invf2 = -0.5_f32;
    let mut r = invf8.mul_add(x2, invf6);
    r = r.mul_add(x2, invf4);
    r = r.mul_add(x2, invf2);
    r.mul_add(x2, 1.0)
}

/// numpy's polynomial for sin on [−π/4, π/4].
fn sine_poly(x: f32, x2: f32) -> f32 {
    let invf9 = f32::from_bits(0x363e_9dde); // 0x1.7d3bbcp-19
    let invf7 = f32::from_bits(0xb950_35dd); // -0x1.a06bbap-13
    let invf5 = f32::from_bits(0x3c08_88cd); // 0x1.11119ap-07
    let invf3 = f32::from_bits(0xbe2a_aaab); // -0x1.555556p-03
    let mut r = invf9.mul_add(x2, invf7);
    r = r.mul_add(x2, invf5);
    r = r.mul_add(x2, invf3);
    r = r.mul_add(x2, 0.0);
    r.mul_add(x, x)
}
