//! `CartPole-v1`, bit for bit as Gymnasium 1.4.0's `CartPoleEnv` (Euler integrator).
//!
//! Source of every constant and of the order of every floating-point operation:
//! `gymnasium/envs/classic_control/cartpole.py` (gymnasium 1.4.0), which follows Barto, Sutton &
//! Anderson (1983) and Florian (2005), "Correct equations for the dynamics of the cart-pole system".

use crate::env::{Dynamics, Transition};
use crate::seeding::Pcg64;
use crate::spaces::{ActionSpace, BoxSpace};

/// Gravitational acceleration, m/s² (`self.gravity = 9.8`).
pub const GRAVITY: f64 = 9.8;
/// Mass of the cart, kg (`self.masscart = 1.0`).
pub const MASS_CART: f64 = 1.0;
/// Mass of the pole, kg (`self.masspole = 0.1`).
pub const MASS_POLE: f64 = 0.1;
/// `self.total_mass = self.masspole + self.masscart`.
pub const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
/// Half the pole's length, m (`self.length = 0.5`, "actually half the pole's length").
pub const HALF_POLE_LENGTH: f64 = 0.5;
/// `self.polemass_length = self.masspole * self.length`.
pub const POLE_MASS_LENGTH: f64 = MASS_POLE * HALF_POLE_LENGTH;
/// Magnitude of the force pushing the cart, N (`self.force_mag = 10.0`).
pub const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates (`self.tau = 0.02`).
pub const TAU: f64 = 0.02;
/// Pole angle at which the episode terminates, rad (`12 * 2 * math.pi / 360`).
pub const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// Cart position at which the episode terminates, m (`self.x_threshold = 2.4`).
pub const X_THRESHOLD: f64 = 2.4;
/// Half-width of the uniform start distribution of every state variable (`reset`: `(-0.05, 0.05)`).
pub const START_HALF_WIDTH: f64 = 0.05;
/// `max_episode_steps=500` in Gymnasium's registration of `CartPole-v1`.
pub const MAX_EPISODE_STEPS: usize = 500;
/// Every episode's return lies in `[1, 500]`: the reward is 1 on every step, the terminating one
/// included, an episode takes at least one step and at most [`MAX_EPISODE_STEPS`].
pub const RETURN_RANGE: (f64, f64) = (1.0, MAX_EPISODE_STEPS as f64);

/// One Euler step of the cart-pole: `state = [x, ẋ, θ, θ̇]`, action 0 pushes left, 1 right.
/// Returns the new state and whether it is outside the thresholds.
#[inline]
pub fn cartpole_step(state: &[f64; 4], action: usize) -> ([f64; 4], bool) {
    let [x, x_dot, theta, theta_dot] = *state;
    let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
    let costheta = theta.cos();
    let sintheta = theta.sin();
    let temp = (force + POLE_MASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
    let thetaacc = (GRAVITY * sintheta - costheta * temp)
        / (HALF_POLE_LENGTH * (4.0 / 3.0 - MASS_POLE * (costheta * costheta) / TOTAL_MASS));
    let xacc = temp - POLE_MASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
    let next = [
        x + TAU * x_dot,
        x_dot + TAU * xacc,
        theta + TAU * theta_dot,
        theta_dot + TAU * thetaacc,
    ];
    (next, cartpole_failed(&next))
}

/// The termination test of `CartPole-v1`: the cart left ±2.4 m or the pole passed ±12°.
#[inline]
#[allow(
    clippy::manual_range_contains,
    reason = "Gymnasium's four comparisons, kept verbatim"
)]
pub fn cartpole_failed(state: &[f64; 4]) -> bool {
    let (x, theta) = (state[0], state[2]);
    x < -X_THRESHOLD || x > X_THRESHOLD || theta < -THETA_THRESHOLD || theta > THETA_THRESHOLD
}

/// Draws Gymnasium's start state: `np_random.uniform(-0.05, 0.05, size=(4,))`.
pub fn cartpole_start(rng: &mut Pcg64, state: &mut [f64]) {
    rng.fill_uniform_valid(-START_HALF_WIDTH, START_HALF_WIDTH, state);
}

/// The observation space: `[±4.8, ±∞, ±24°, ±∞]`, as Gymnasium 1.x gives it (old gym used
/// `±np.finfo(np.float32).max` for the velocities).
pub fn cartpole_observation_space() -> BoxSpace {
    BoxSpace::symmetric(&[
        (X_THRESHOLD * 2.0) as f32,
        f32::INFINITY,
        (THETA_THRESHOLD * 2.0) as f32,
        f32::INFINITY,
    ])
}

/// `CartPole-v1`: reward 1 for every step including the one that terminates, 500-step limit.
#[derive(Debug, Clone, Copy, Default)]
pub struct CartPole;

impl Dynamics for CartPole {
    type Action<'a> = usize;

    fn id(&self) -> &'static str {
        "CartPole-v1"
    }
    fn state_dim(&self) -> usize {
        4
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::discrete(2)
    }
    fn observation_space(&self) -> BoxSpace {
        cartpole_observation_space()
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]) {
        cartpole_start(rng, state);
    }
    fn step(&self, state: &[f64], action: usize, next: &mut [f64]) -> Transition {
        let (new, terminated) = cartpole_step(&four(state), action);
        next.copy_from_slice(&new);
        Transition {
            reward: 1.0,
            terminated,
        }
    }
    fn observe(&self, state: &[f64], observation: &mut [f32]) {
        cast_observation(state, observation);
    }
}

/// Copies a 4-state slice into an array (the slice always has length 4 here).
#[inline]
pub(crate) fn four(state: &[f64]) -> [f64; 4] {
    [state[0], state[1], state[2], state[3]]
}

/// `np.array(self.state, dtype=np.float32)`.
#[inline]
pub(crate) fn cast_observation(state: &[f64], observation: &mut [f32]) {
    for (o, s) in observation.iter_mut().zip(state) {
        *o = *s as f32;
    }
}
