//! `Pendulum-v1`, bit for bit as Gymnasium 1.4.0's `PendulumEnv` (the swing-up: torque on a pendulum
//! that starts at a random angle, reward minus a cost on angle, speed and torque, 200 steps).
//!
//! Source of every constant and of the order of every floating-point operation:
//! `gymnasium/envs/classic_control/pendulum.py` (gymnasium 1.4.0), default `g = 10.0`. Actions are
//! taken as float64 (what Gymnasium computes for a float64 action array; a float32 array squares and
//! scales the torque in float32, which differs in the last bits). Squares are the C library's
//! `pow(x, 2.0)`, as Python's `**2` on a numpy float64 is ([`pow2`]).

use std::f64::consts::PI;

use super::acrobot::pow2;
use crate::env::{Dynamics, Transition};
use crate::seeding::Pcg64;
use crate::spaces::{ActionSpace, BoxSpace};

/// Gravity (`g=10.0`, the default of `PendulumEnv.__init__`).
pub const GRAVITY: f64 = 10.0;
/// Mass of the pendulum (`self.m = 1.0`).
pub const MASS: f64 = 1.0;
/// Length of the pendulum (`self.l = 1.0`).
pub const LENGTH: f64 = 1.0;
/// Time step, s (`self.dt = 0.05`).
pub const DT: f64 = 0.05;
/// Speed limit, rad/s (`self.max_speed = 8`).
pub const MAX_SPEED: f64 = 8.0;
/// Torque limit (`self.max_torque = 2.0`): the action box is `[−2, 2]`, and the torque is clipped to
/// it.
pub const MAX_TORQUE: f64 = 2.0;
/// Half-widths of the uniform start distribution of `[θ, θ̇]` (`DEFAULT_X = np.pi`,
/// `DEFAULT_Y = 1.0`).
pub const START_HIGH: [f64; 2] = [PI, 1.0];
/// `max_episode_steps=200` in Gymnasium's registration of `Pendulum-v1`.
pub const MAX_EPISODE_STEPS: usize = 200;
/// The largest cost of one step, `π² + 0.1·8² + 0.001·2²` (Gymnasium's docstring: −16.2736044 is the
/// lowest reward): the angle is normalised into `[−π, π)`, the speed clipped to ±8 before it is
/// costed (except at the start, where it lies in ±1) and the torque clipped to ±2.
pub const MAX_STEP_COST: f64 =
    PI * PI + 0.1 * MAX_SPEED * MAX_SPEED + 0.001 * MAX_TORQUE * MAX_TORQUE;
/// Every episode's return lies in `[−200 · 16.2736044…, 0]`: every step's reward is minus a sum of
/// squares at most [`MAX_STEP_COST`] (the bound is rounded outwards by one part in 10¹² to cover the
/// rounding of the sums), and an episode always runs [`MAX_EPISODE_STEPS`] steps.
pub const RETURN_RANGE: (f64, f64) = (
    -(MAX_EPISODE_STEPS as f64) * MAX_STEP_COST * (1.0 + 1e-12),
    0.0,
);

/// `angle_normalize(x) = ((x + np.pi) % (2 * np.pi)) - np.pi`, with numpy's floating-point `%`: the C
/// library's exact `fmod`, moved into the divisor's sign (numpy's `npy_divmod`), so the result lies in
/// `[−π, π)`.
#[inline]
pub fn angle_normalize(x: f64) -> f64 {
    let divisor = 2.0 * PI;
    let mut remainder = (x + PI) % divisor;
    if remainder != 0.0 {
        if (divisor < 0.0) != (remainder < 0.0) {
            remainder += divisor;
        }
    } else {
        remainder = 0.0_f64.copysign(divisor);
    }
    remainder - PI
}

/// One step of the pendulum from `state = [θ, θ̇]` under torque `torque` (unclipped): the new state and
/// the step's cost (the reward is its negative).
#[inline]
pub fn pendulum_step(state: &[f64; 2], torque: f64) -> ([f64; 2], f64) {
    let [th, thdot] = *state;
    // `np.clip(u, -self.max_torque, self.max_torque)`; NaN never arrives (`Episode` refuses it).
    let u = torque.clamp(-MAX_TORQUE, MAX_TORQUE);
    let costs = pow2(angle_normalize(th)) + 0.1 * pow2(thdot) + 0.001 * pow2(u);
    // `3 * g / (2 * l)` and `3.0 / (m * l**2)` are Python floats, folded before they meet the state.
    let gravity_term = 3.0 * GRAVITY / (2.0 * LENGTH);
    let torque_term = 3.0 / (MASS * (LENGTH * LENGTH));
    let newthdot = thdot + (gravity_term * th.sin() + torque_term * u) * DT;
    let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
    let newth = th + newthdot * DT;
    ([newth, newthdot], costs)
}

/// The observation space `[−1, 1] × [−1, 1] × [−8, 8]` (`cos θ`, `sin θ`, `θ̇`).
pub fn pendulum_observation_space() -> BoxSpace {
    BoxSpace::symmetric(&[1.0, 1.0, MAX_SPEED as f32])
}

/// The action space `Box(−2, 2, (1,), float32)`.
pub fn pendulum_action_space() -> ActionSpace {
    ActionSpace::Box(BoxSpace::symmetric(&[MAX_TORQUE as f32]))
}

/// `Pendulum-v1`: the swing-up, no termination, 200-step limit.
#[derive(Debug, Clone, Copy, Default)]
pub struct Pendulum;

impl Dynamics for Pendulum {
    type Action<'a> = &'a [f64];

    fn id(&self) -> &'static str {
        "Pendulum-v1"
    }
    fn state_dim(&self) -> usize {
        2
    }
    fn action_space(&self) -> ActionSpace {
        pendulum_action_space()
    }
    fn observation_space(&self) -> BoxSpace {
        pendulum_observation_space()
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }
    /// `self.np_random.uniform(low=-high, high=high)` with `high = [π, 1]`: numpy draws the two
    /// components in order, each as `low + (high − low) · u`.
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]) {
        for (s, &high) in state.iter_mut().zip(&START_HIGH) {
            *s = rng.uniform_valid(-high, high);
        }
    }
    fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) -> Transition {
        let (new, costs) = pendulum_step(&[state[0], state[1]], action[0]);
        next.copy_from_slice(&new);
        Transition {
            reward: -costs,
            terminated: false,
        }
    }
    /// `np.array([np.cos(theta), np.sin(theta), thetadot], dtype=np.float32)`.
    fn observe(&self, state: &[f64], observation: &mut [f32]) {
        let [th, thdot] = [state[0], state[1]];
        observation[0] = th.cos() as f32;
        observation[1] = th.sin() as f32;
        observation[2] = thdot as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy's `%` takes the divisor's sign; Rust's `%` (C's `fmod`) the dividend's.
    #[test]
    fn angle_normalize_lands_in_minus_pi_to_pi() {
        for x in [-10.0, -PI, -1.0, 0.0, 1.0, PI, 3.5 * PI, 100.0] {
            let a = angle_normalize(x);
            assert!((-PI..PI).contains(&a), "{x} → {a}");
            let turns = (x - a) / (2.0 * PI);
            assert!((turns - turns.round()).abs() < 1e-12, "{x} → {a}");
        }
        // Values from numpy 2.4.6: `((x + np.pi) % (2 * np.pi)) - np.pi`.
        assert_eq!(
            angle_normalize(-4.0).to_bits(),
            2.283_185_307_179_586_2_f64.to_bits()
        );
        assert_eq!(angle_normalize(PI).to_bits(), (-PI).to_bits());
    }

    #[test]
    fn torque_is_clipped_and_costed_after_clipping() {
        let (at_limit, cost_limit) = pendulum_step(&[0.0, 0.0], 2.0);
        let (beyond, cost_beyond) = pendulum_step(&[0.0, 0.0], 50.0);
        assert_eq!(at_limit.map(f64::to_bits), beyond.map(f64::to_bits));
        assert_eq!(cost_limit.to_bits(), cost_beyond.to_bits());
        assert_eq!(cost_limit.to_bits(), (0.001_f64 * 4.0).to_bits());
    }
}
