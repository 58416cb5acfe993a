//! The continuous-action classic-control environments against episodes recorded from Gymnasium.
//!
//! Data: `tests/data/classic/golden_continuous.json`, written by
//! `tests/data/classic/make_golden_continuous.py` with gymnasium 1.4.0 and numpy 2.4.6 (versions
//! recorded in the file) on x86_64 Linux with glibc, from float64 action arrays. Actions, states,
//! observations and rewards are stored as IEEE bit patterns.
//!
//! * `*_bit_exact` (x86_64 glibc Linux): every state, observation, reward and flag after every step is
//!   identical, through seeded and unseeded resets, clipped and unclipped actions.
//! * `*_one_step_within_tolerance` (every platform): each step starts from Gymnasium's previous state
//!   and is compared with a relative tolerance of 1e-12, as in `classic_golden.rs`.

use bbk_envs::classic::{ContinuousMountainCar, Pendulum};
use bbk_envs::spaces::{Action, ActionSpace};
use bbk_envs::{Dynamics, Env, EnvError, Episode};
use serde_json::Value;

use crate::classic_golden::{bits32, bits64, f32s, f64s};

fn golden() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/classic/golden_continuous.json"
    ))
    .expect("golden data is committed");
    serde_json::from_str(&text).expect("valid JSON")
}

fn episodes<'a>(data: &'a Value, id: &str) -> Vec<&'a Value> {
    let recorded = data["environments"]
        .as_array()
        .expect("array")
        .iter()
        .find(|e| e["id"] == id)
        .expect("recorded");
    recorded["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .flat_map(|run| run.as_array().expect("episodes"))
        .collect()
}

fn f64_of(v: &Value) -> f64 {
    f64::from_bits(u64::from_str_radix(v.as_str().expect("hex"), 16).expect("hex"))
}

/// Replays every recorded run through `Episode<D>`: seeded first reset, unseeded later ones (the
/// episodes of a run follow each other in the data, and only a run's first has a seed).
#[cfg(all(target_os = "linux", target_arch = "x86_64", target_env = "gnu"))]
fn replay_exact<D: for<'a> Dynamics<Action<'a> = &'a [f64]>>(dynamics: D) -> usize {
    let data = golden();
    let id = dynamics.id();
    let mut env = Episode::new(dynamics);
    let mut steps = 0;
    for (e, episode) in episodes(&data, id).into_iter().enumerate() {
        let here = format!("{id} episode {e}");
        let start = f64s(&episode["start_state"]);
        if episode["set_state"] == true {
            // Gymnasium's state was set to this float64 array after a reset.
            env.reset(episode["seed"].as_u64()).expect("reset");
            env.reset_to_state(&start).expect("a finite state");
        } else {
            let obs = env.reset(episode["seed"].as_u64()).expect("reset").to_vec();
            assert_eq!(bits64(env.state()), bits64(&start), "{here}: start state");
            assert_eq!(
                bits32(&obs),
                bits32(&f32s(&episode["start_observation"])),
                "{here}: start observation"
            );
        }
        for (t, action) in episode["actions"]
            .as_array()
            .expect("actions")
            .iter()
            .enumerate()
        {
            let action = f64s(action);
            let step = env.step(Action::Continuous(&action)).expect("step");
            assert_eq!(
                bits64(env.state()),
                bits64(&f64s(&episode["states"][t])),
                "{here} step {t}: state"
            );
            assert_eq!(
                bits32(env.observation()),
                bits32(&f32s(&episode["observations"][t])),
                "{here} step {t}: observation"
            );
            assert_eq!(
                step.reward.to_bits(),
                f64_of(&episode["rewards"][t]).to_bits(),
                "{here} step {t}: reward"
            );
            assert_eq!(
                step.terminated,
                episode["terminated"][t] == true,
                "{here} step {t}"
            );
            assert_eq!(
                step.truncated,
                episode["truncated"][t] == true,
                "{here} step {t}"
            );
            steps += 1;
        }
    }
    steps
}

/// Steps from each recorded state (with the derived values of this crate's own previous step, which
/// for the car is the state's precision) and compares the next state and reward with a tolerance.
fn replay_one_step<D: for<'a> Dynamics<Action<'a> = &'a [f64]>>(dynamics: D) -> usize {
    let data = golden();
    let (n, full) = (
        dynamics.state_dim(),
        dynamics.state_dim() + dynamics.cache_dim(),
    );
    let (mut state, mut next) = (vec![0.0; full], vec![0.0; full]);
    let mut steps = 0;
    for episode in episodes(&data, dynamics.id()) {
        state[..n].copy_from_slice(&f64s(&episode["start_state"]));
        dynamics.fill_cache(&mut state);
        for (t, action) in episode["actions"]
            .as_array()
            .expect("actions")
            .iter()
            .enumerate()
        {
            let transition = dynamics.step(&state, &f64s(action), &mut next);
            let want = f64s(&episode["states"][t]);
            let want_reward = f64_of(&episode["rewards"][t]);
            // 1e-12 relative (plus 1e-15 absolute near zero) is ~10⁴ ulp: far above libm
            // differences, far below the effect of any wrong constant or operation.
            for (got, want) in next[..n]
                .iter()
                .chain([&transition.reward])
                .zip(want.iter().chain([&want_reward]))
            {
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs() + 1e-15,
                    "{} step {t}: {got} vs Gymnasium {want}",
                    dynamics.id()
                );
            }
            assert_eq!(transition.terminated, episode["terminated"][t] == true);
            next[..n].copy_from_slice(&want);
            std::mem::swap(&mut state, &mut next);
            steps += 1;
        }
    }
    steps
}

#[cfg(all(target_os = "linux", target_arch = "x86_64", target_env = "gnu"))]
mod bit_exact {
    use super::*;

    #[test]
    fn pendulum_bit_exact() {
        assert!(replay_exact(Pendulum) > 4000);
    }

    #[test]
    fn continuous_mountain_car_bit_exact() {
        assert!(replay_exact(ContinuousMountainCar) > 7000);
    }
}

#[test]
fn pendulum_one_step_within_tolerance() {
    assert!(replay_one_step(Pendulum) > 4000);
}

#[test]
fn continuous_mountain_car_one_step_within_tolerance() {
    assert!(replay_one_step(ContinuousMountainCar) > 7000);
}

/// The data must exercise both endings and clipping, or the comparisons above prove little.
#[test]
fn recorded_episodes_cover_endings_and_clipping() {
    let data = golden();
    for (id, bound, can_terminate) in [
        ("Pendulum-v1", 2.0, false),
        ("MountainCarContinuous-v0", 1.0, true),
    ] {
        let recorded = episodes(&data, id);
        let any = |key: &str| {
            recorded
                .iter()
                .any(|e| e[key].as_array().expect("flags").iter().any(|f| f == true))
        };
        assert_eq!(
            any("terminated"),
            can_terminate,
            "{id}: terminated episodes"
        );
        assert!(any("truncated"), "{id}: no truncated episode recorded");
        let actions: Vec<f64> = recorded
            .iter()
            .flat_map(|e| e["actions"].as_array().expect("actions"))
            .flat_map(f64s)
            .collect();
        assert!(
            actions.iter().filter(|a| a.abs() > bound).count() > 100,
            "{id}: clipping"
        );
        assert!(
            actions.iter().filter(|a| a.abs() < bound).count() > 1000,
            "{id}: inside"
        );
        let set = recorded.iter().filter(|e| e["set_state"] == true).count();
        assert!(set >= 2, "{id}: episodes from a set state");
    }
}

/// The car's speed limit is reached (a clamped velocity is a Python float, and the position update
/// with it a float32 sum) and so is the left wall.
#[test]
fn recorded_car_episodes_reach_the_speed_limit_and_the_wall() {
    let data = golden();
    let states: Vec<Vec<f64>> = episodes(&data, "MountainCarContinuous-v0")
        .iter()
        .flat_map(|e| e["states"].as_array().expect("states"))
        .map(f64s)
        .collect();
    let limit = f64::from(0.07_f32).to_bits();
    let at_limit = states.iter().filter(|s| s[1].abs().to_bits() == limit);
    assert!(at_limit.count() >= 10);
    let wall = f64::from(-1.2_f32).to_bits();
    assert!(states.iter().filter(|s| s[0].to_bits() == wall).count() >= 10);
}

#[test]
fn box_actions_are_checked_before_the_physics_sees_them() {
    let mut env = Episode::new(Pendulum);
    assert_eq!(
        env.action_space(),
        ActionSpace::Box(bbk_envs::spaces::BoxSpace::symmetric(&[2.0]))
    );
    env.reset(Some(0)).expect("reset");
    let nan = env.step(Action::Continuous(&[f64::NAN]));
    assert!(
        matches!(nan, Err(EnvError::NonFinite { index: 0, .. })),
        "{nan:?}"
    );
    let two = env.step(Action::Continuous(&[0.0, 1.0]));
    assert!(
        matches!(
            two,
            Err(EnvError::DimensionMismatch {
                expected: 1,
                got: 2,
                ..
            })
        ),
        "{two:?}"
    );
    let index = env.step(Action::Discrete(1));
    assert!(
        matches!(
            index,
            Err(EnvError::WrongActionKind {
                expected: "continuous",
                got: "discrete",
                ..
            })
        ),
        "{index:?}"
    );
    // A refused action leaves the episode where it was.
    assert_eq!(env.elapsed_steps(), 0);
    env.step(Action::Continuous(&[1e9]))
        .expect("a finite action outside the box is clipped");
    let mut cart = bbk_envs::make("CartPole-v1").expect("registered");
    cart.reset(Some(0)).expect("reset");
    let vector = cart.step(Action::Continuous(&[1.0]));
    assert!(
        matches!(
            vector,
            Err(EnvError::WrongActionKind {
                expected: "discrete",
                got: "continuous",
                ..
            })
        ),
        "{vector:?}"
    );
}
