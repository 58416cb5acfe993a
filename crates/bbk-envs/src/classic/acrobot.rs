//! `Acrobot-v1`, bit for bit as Gymnasium 1.4.0's `AcrobotEnv` ("book" dynamics of Sutton & Barto
//! 1998, one fourth-order Runge–Kutta step of 0.2 s per action, no torque noise).
//!
//! Source of every constant and of the order of every floating-point operation:
//! `gymnasium/envs/classic_control/acrobot.py` (gymnasium 1.4.0). Two details matter for
//! bit-exactness: Gymnasium squares with `**2`, which is the C library's `pow(x, 2.0)` (see [`pow2`]),
//! and its start state is drawn in float64 then rounded to float32.

use std::f64::consts::PI;

use crate::env::{Dynamics, Transition};
use crate::seeding::Pcg64;
use crate::spaces::{ActionSpace, BoxSpace};

/// Integration step, s (`dt = 0.2`).
pub const DT: f64 = 0.2;
/// Length of link 1, m (`LINK_LENGTH_1 = 1.0`).
pub const LINK_LENGTH_1: f64 = 1.0;
/// Length of link 2, m (`LINK_LENGTH_2 = 1.0`).
pub const LINK_LENGTH_2: f64 = 1.0;
/// Mass of link 1, kg (`LINK_MASS_1 = 1.0`).
pub const LINK_MASS_1: f64 = 1.0;
/// Mass of link 2, kg (`LINK_MASS_2 = 1.0`).
pub const LINK_MASS_2: f64 = 1.0;
/// Centre of mass of link 1, m from its joint (`LINK_COM_POS_1 = 0.5`).
pub const LINK_COM_POS_1: f64 = 0.5;
/// Centre of mass of link 2, m from its joint (`LINK_COM_POS_2 = 0.5`).
pub const LINK_COM_POS_2: f64 = 0.5;
/// Moment of inertia of both links (`LINK_MOI = 1.0`).
pub const LINK_MOI: f64 = 1.0;
/// Speed limit of joint 1, rad/s (`MAX_VEL_1 = 4 * pi`).
pub const MAX_VEL_1: f64 = 4.0 * PI;
/// Speed limit of joint 2, rad/s (`MAX_VEL_2 = 9 * pi`).
pub const MAX_VEL_2: f64 = 9.0 * PI;
/// Torques of the three actions (`AVAIL_TORQUE = [-1.0, 0.0, +1]`).
pub const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];
/// Gravity in `_dsdt` (`g = 9.8`).
pub const GRAVITY: f64 = 9.8;
/// Half-width of the uniform start distribution (`reset`: `uniform(-0.1, 0.1, size=(4,))`).
pub const START_HALF_WIDTH: f64 = 0.1;
/// `max_episode_steps=500` in Gymnasium's registration of `Acrobot-v1`.
pub const MAX_EPISODE_STEPS: usize = 500;
/// Every episode's return lies in `[−500, 0]`: the reward is −1 on every step but the one that reaches
/// the goal (0), and an episode takes at most [`MAX_EPISODE_STEPS`] steps; 0 would be the goal on the
/// first step.
pub const RETURN_RANGE: (f64, f64) = (-(MAX_EPISODE_STEPS as f64), 0.0);

/// `x**2` as Python evaluates it for a float: the C library's `pow(x, 2.0)`.
///
/// `pow(x, 2.0)` is not always `x * x`: glibc's `pow` is not correctly rounded (its source,
/// `sysdeps/ieee754/dbl-64/e_pow.c` from Arm's optimized-routines, states a worst-case error of
/// 0.54 ulp) and differs from the correctly rounded product for about 1 input in 1200 (measured here).
/// So the library call is what must be reproduced. It is also slow (~12 ns), so the product is used
/// where it provably equals `pow`: if the exact square lies within 0.45 ulp of `p = x * x`, every other
/// double is at least 0.55 ulp away from it, so `pow`, within 0.54 ulp, must return `p`.
/// The exact rounding error of the product comes from Dekker's two-product (a fused multiply-add
/// would be a library call on baseline x86_64). Only squares near a rounding midpoint (about 1 in 10)
/// take the library call, which `black_box` keeps from being rewritten into `x * x` by the compiler.
#[inline]
pub fn pow2(x: f64) -> f64 {
    let p = x * x;
    let bits = p.to_bits() & 0x7FF0_0000_0000_0000;
    // Normal products well inside the range only, so the splitting below cannot overflow or lose bits
    // to underflow; everything else goes to the library.
    if (0x0800_0000_0000_0000..0x7E00_0000_0000_0000).contains(&bits) {
        let ulp = f64::from_bits(bits) * f64::EPSILON;
        // Veltkamp split x = hi + lo with 26-bit halves; then x² − p = (hi² − p) + 2·hi·lo + lo² exactly.
        let c = 134_217_729.0 * x;
        let hi = c - (c - x);
        let lo = x - hi;
        let error = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo;
        if error.abs() < 0.45 * ulp {
            return p;
        }
    }
    library_pow2(x)
}

/// `pow(x, 2.0)` from the C library, never rewritten into a product.
#[inline]
pub fn library_pow2(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// `lc1**2`, `l1**2` and `lc2**2` of Gymnasium's `_dsdt`: squares of 0.5 and 1.0, which `pow` computes
/// exactly, so they are constants here (the squares of state variables still go through [`pow2`]).
const LC1_SQUARED: f64 = 0.25;
const L1_SQUARED: f64 = 1.0;
const LC2_SQUARED: f64 = 0.25;

/// The time derivative of `[θ1, θ2, θ̇1, θ̇2]` under hip torque `torque` (Gymnasium's `_dsdt`, "book").
///
/// The expression is Gymnasium's, operation for operation; `cos θ2` and `sin θ2`, which it evaluates
/// two and three times, are evaluated once (the same value each time).
#[inline]
pub fn acrobot_derivatives(s: &[f64; 4], torque: f64) -> [f64; 4] {
    derivatives_given_trig(s, torque, s[1].sin(), s[1].cos())
}

/// [`acrobot_derivatives`] with `sin θ2` and `cos θ2` already computed.
#[inline]
fn derivatives_given_trig(s: &[f64; 4], torque: f64, sin2: f64, cos2: f64) -> [f64; 4] {
    let (m1, m2, l1, lc1, lc2) = (
        LINK_MASS_1,
        LINK_MASS_2,
        LINK_LENGTH_1,
        LINK_COM_POS_1,
        LINK_COM_POS_2,
    );
    let (i1, i2, g) = (LINK_MOI, LINK_MOI, GRAVITY);
    debug_assert!(
        LC1_SQUARED.to_bits() == library_pow2(lc1).to_bits()
            && L1_SQUARED.to_bits() == library_pow2(l1).to_bits()
            && LC2_SQUARED.to_bits() == library_pow2(lc2).to_bits()
    );
    let [theta1, theta2, dtheta1, dtheta2] = *s;
    let d1 = m1 * LC1_SQUARED + m2 * (L1_SQUARED + LC2_SQUARED + 2.0 * l1 * lc2 * cos2) + i1 + i2;
    let d2 = m2 * (LC2_SQUARED + l1 * lc2 * cos2) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * pow2(dtheta2) * sin2
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin2
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * pow2(dtheta1) * sin2 - phi2)
        / (m2 * LC2_SQUARED + i2 - pow2(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

/// One RK4 step of `DT` seconds, as Gymnasium's `rk4` computes it (the torque rides along as a fifth
/// state variable with zero derivative, so it is simply held constant here).
#[inline]
pub fn acrobot_rk4(s: &[f64; 4], torque: f64) -> [f64; 4] {
    rk4_given_trig(s, torque, s[1].sin(), s[1].cos())
}

/// [`acrobot_rk4`] with `sin θ2` and `cos θ2` of the start state already computed.
#[inline]
pub(crate) fn rk4_given_trig(s: &[f64; 4], torque: f64, sin2: f64, cos2: f64) -> [f64; 4] {
    // `dt = t[1] - t[0]` with `t = [0, self.dt]`, and `dt2 = dt / 2.0`.
    let dt = DT - 0.0;
    let dt2 = dt / 2.0;
    let along = |k: &[f64; 4], h: f64| std::array::from_fn::<f64, 4, _>(|i| s[i] + h * k[i]);
    let k1 = derivatives_given_trig(s, torque, sin2, cos2);
    let k2 = acrobot_derivatives(&along(&k1, dt2), torque);
    let k3 = acrobot_derivatives(&along(&k2, dt2), torque);
    let k4 = acrobot_derivatives(&along(&k3, dt), torque);
    let w = dt / 6.0;
    std::array::from_fn(|i| s[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Gymnasium's `wrap(x, m, M)`: shifts `x` by whole periods `M − m` into `[m, M]`.
#[inline]
pub fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// Gymnasium's `bound(x, m, M)`: `min(max(x, m), M)`.
#[inline]
pub fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let lower = if x > m { x } else { m };
    if lower < big_m { lower } else { big_m }
}

/// One `Acrobot-v1` step of the state `[θ1, θ2, θ̇1, θ̇2]` under action 0, 1 or 2.
#[inline]
pub fn acrobot_step(s: &[f64; 4], action: usize) -> [f64; 4] {
    step_given_trig(s, action, s[1].sin(), s[1].cos())
}

#[inline]
fn step_given_trig(s: &[f64; 4], action: usize, sin2: f64, cos2: f64) -> [f64; 4] {
    let mut ns = rk4_given_trig(s, AVAIL_TORQUE[action], sin2, cos2);
    ns[0] = wrap(ns[0], -PI, PI);
    ns[1] = wrap(ns[1], -PI, PI);
    ns[2] = bound(ns[2], -MAX_VEL_1, MAX_VEL_1);
    ns[3] = bound(ns[3], -MAX_VEL_2, MAX_VEL_2);
    ns
}

/// The goal test: the tip is more than one link length above the pivot,
/// `−cos θ1 − cos(θ2 + θ1) > 1`.
#[inline]
pub fn acrobot_tip_above_line(s: &[f64]) -> bool {
    tip_above_line_given_cos(s, s[0].cos())
}

/// [`acrobot_tip_above_line`] with `cos θ1` already computed.
#[inline]
fn tip_above_line_given_cos(s: &[f64], cos_theta1: f64) -> bool {
    -cos_theta1 - (s[1] + s[0]).cos() > 1.0
}

/// Writes the new state `ns` into `next` with its `sin θ2`, `cos θ2`, writes its observation, and
/// returns the goal test: every transcendental of the new state is computed once.
#[inline]
pub(crate) fn finish_step(ns: [f64; 4], next: &mut [f64], observation: &mut [f32]) -> bool {
    next[..4].copy_from_slice(&ns);
    let (sin1, cos1) = (next[0].sin(), next[0].cos());
    let (sin2, cos2) = (next[1].sin(), next[1].cos());
    next[4] = sin2;
    next[5] = cos2;
    let values = [cos1, sin1, cos2, sin2, next[2], next[3]];
    for (o, v) in observation.iter_mut().zip(values) {
        *o = v as f32;
    }
    tip_above_line_given_cos(next, cos1)
}

/// The Acrobot state with its derived values: `[θ1, θ2, θ̇1, θ̇2, sin θ2, cos θ2]`.
pub(crate) const CACHED_STATE_DIM: usize = 6;

/// Fills the derived values `sin θ2`, `cos θ2` of a cached Acrobot state.
#[inline]
pub(crate) fn fill_trig_cache(state: &mut [f64]) {
    state[4] = state[1].sin();
    state[5] = state[1].cos();
}

/// Draws Gymnasium's start state: `uniform(-0.1, 0.1, size=(4,)).astype(np.float32)`.
pub fn acrobot_start(rng: &mut Pcg64, state: &mut [f64]) {
    rng.fill_uniform_valid(-START_HALF_WIDTH, START_HALF_WIDTH, state);
    for v in state.iter_mut() {
        *v = f64::from(*v as f32);
    }
}

/// `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]` as float32 (from `[θ1, θ2, θ̇1, θ̇2]`).
#[inline]
pub fn acrobot_observe(s: &[f64], observation: &mut [f32]) {
    let values = [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]];
    for (o, v) in observation.iter_mut().zip(values) {
        *o = v as f32;
    }
}

/// The observation space `[±1, ±1, ±1, ±1, ±4π, ±9π]`.
pub fn acrobot_observation_space() -> BoxSpace {
    BoxSpace::symmetric(&[1.0, 1.0, 1.0, 1.0, MAX_VEL_1 as f32, MAX_VEL_2 as f32])
}

/// `Acrobot-v1`: reward −1 per step and 0 on the step that reaches the goal, 500-step limit.
#[derive(Debug, Clone, Copy, Default)]
pub struct Acrobot;

impl Dynamics for Acrobot {
    type Action<'a> = usize;

    fn id(&self) -> &'static str {
        "Acrobot-v1"
    }
    fn state_dim(&self) -> usize {
        4
    }
    fn cache_dim(&self) -> usize {
        CACHED_STATE_DIM - 4
    }
    fn fill_cache(&self, state: &mut [f64]) {
        fill_trig_cache(state);
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::discrete(3)
    }
    fn observation_space(&self) -> BoxSpace {
        acrobot_observation_space()
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]) {
        acrobot_start(rng, state);
    }
    fn step(&self, state: &[f64], action: usize, next: &mut [f64]) -> Transition {
        let mut observation = [0.0; 6];
        self.step_and_observe(state, action, next, &mut observation)
    }
    fn observe(&self, state: &[f64], observation: &mut [f32]) {
        acrobot_observe(state, observation);
    }
    fn step_and_observe(
        &self,
        state: &[f64],
        action: usize,
        next: &mut [f64],
        observation: &mut [f32],
    ) -> Transition {
        let ns = step_given_trig(&super::cartpole::four(state), action, state[4], state[5]);
        let terminated = finish_step(ns, next, observation);
        Transition {
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
        }
    }
    /// After a reset Gymnasium's state is a float32 array, so `cos` and `sin` run in float32, and
    /// they are numpy's float32 functions, not the correctly rounded ones.
    fn observe_initial(&self, state: &[f64], observation: &mut [f32]) {
        use super::numpy_float32::{cos, sin};
        let s: [f32; 4] = std::array::from_fn(|i| state[i] as f32);
        let values = [cos(s[0]), sin(s[0]), cos(s[1]), sin(s[1]), s[2], s[3]];
        observation.copy_from_slice(&values);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cached path of an episode step (`step_and_observe` with `sin θ2`, `cos θ2` carried in the
    /// state) equals the plain pure functions bit for bit, for both acrobots.
    #[test]
    fn cached_step_equals_pure_functions() {
        let paper = crate::domains::PaperAcrobot;
        let mut s: u64 = 0x2545_F491_4F6C_DD1D;
        let mut uniform = move |scale: f64| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (f64::from_bits((s >> 12) | 0x3FF0_0000_0000_0000) - 1.5) * 2.0 * scale
        };
        for i in 0..20_000 {
            let state = [
                uniform(PI),
                uniform(PI),
                uniform(MAX_VEL_1),
                uniform(MAX_VEL_2),
            ];
            let mut full = [state[0], state[1], state[2], state[3], 0.0, 0.0];
            Acrobot.fill_cache(&mut full);
            let (mut next, mut obs) = ([0.0; CACHED_STATE_DIM], [0.0f32; 6]);
            let (mut want_obs, action) = ([0.0f32; 6], i % 3);
            let t = Acrobot.step_and_observe(&full, action, &mut next, &mut obs);
            let want = acrobot_step(&state, action);
            acrobot_observe(&want, &mut want_obs);
            assert_eq!(
                next[..4].iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.map(f64::to_bits)
            );
            assert_eq!(obs.map(f32::to_bits), want_obs.map(f32::to_bits));
            assert_eq!(t.terminated, acrobot_tip_above_line(&want));
            assert_eq!(
                [next[4].to_bits(), next[5].to_bits()],
                [want[1].sin().to_bits(), want[1].cos().to_bits()]
            );

            let t = paper.step_and_observe(&full, i % 2, &mut next, &mut obs);
            let want = crate::domains::acrobot::paper_acrobot_step(&state, i % 2);
            assert_eq!(
                next[..4].iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.map(f64::to_bits)
            );
            assert_eq!(t.terminated, acrobot_tip_above_line(&want));
        }
    }

    /// The fast square equals the library's `pow(x, 2.0)` bit for bit, on random doubles of many
    /// magnitudes and on inputs where `pow` and `x * x` are known to differ.
    #[test]
    fn pow2_equals_library_pow() {
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut differ = 0;
        for i in 0..2_000_000u64 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let mantissa = f64::from_bits((s >> 12) | 0x3FF0_0000_0000_0000);
            let x = (mantissa - 1.5) * 2f64.powi((i % 40) as i32 - 20);
            assert_eq!(pow2(x).to_bits(), library_pow2(x).to_bits(), "x = {x:e}");
            differ += usize::from(library_pow2(x).to_bits() != (x * x).to_bits());
        }
        // Found by search: here glibc's pow and the correctly rounded product disagree.
        for x in [
            9.646747182182573,
            13.589078201110226,
            -4.750604470640596,
            3.179497132964208,
        ] {
            assert_ne!(library_pow2(x).to_bits(), (x * x).to_bits(), "x = {x}");
            assert_eq!(pow2(x).to_bits(), library_pow2(x).to_bits());
        }
        for x in [
            0.0,
            -0.0,
            1e-200,
            f64::MIN_POSITIVE,
            1e200,
            f64::INFINITY,
            f64::NAN,
        ] {
            assert_eq!(pow2(x).to_bits(), library_pow2(x).to_bits(), "x = {x:e}");
        }
        assert!(
            differ > 100,
            "the sample should contain inputs where pow and x*x differ"
        );
    }
}
