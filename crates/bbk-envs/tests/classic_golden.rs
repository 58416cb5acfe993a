//! The classic-control environments against episodes recorded from Gymnasium itself.
//!
//! Data: `tests/data/classic/golden.json`, written by `tests/data/classic/make_golden.py` with
//! gymnasium 1.4.0 and numpy 2.4.6 (versions recorded in the file) on x86_64 Linux with glibc. States
//! and observations are stored as IEEE bit patterns.
//!
//! * `*_bit_exact` (x86_64 glibc Linux, where the data was made): every float64 state after every step,
//!   every float32 observation, reward and flag is identical, including seeded and unseeded resets.
//! * `*_one_step_within_tolerance` (every platform): each step is taken from Gymnasium's own previous
//!   state and compared with a relative tolerance of 1e-12, so a libm that differs from glibc by an
//!   ulp in `sin`, `cos` or `pow` still passes while a wrong formula (which is off by far more) fails.
//!   Stepping from the recorded state keeps chaotic growth of ulp differences out of the comparison.

use bbk_envs::classic::{Acrobot, CartPole, MountainCar};
use bbk_envs::{Dynamics, Env, Episode};
use serde_json::Value;

fn golden() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/classic/golden.json"
    ))
    .expect("golden data is committed");
    serde_json::from_str(&text).expect("valid JSON")
}

fn environment<'a>(data: &'a Value, id: &str) -> &'a Value {
    data["environments"]
        .as_array()
        .expect("array")
        .iter()
        .find(|e| e["id"] == id)
        .expect("recorded")
}

pub(crate) fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|h| f64::from_bits(u64::from_str_radix(h.as_str().expect("hex"), 16).expect("hex")))
        .collect()
}

pub(crate) fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|h| f32::from_bits(u32::from_str_radix(h.as_str().expect("hex"), 16).expect("hex")))
        .collect()
}

pub(crate) fn bits64(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

pub(crate) fn bits32(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Replays every recorded run through `Episode<D>`: seeded first reset, unseeded later ones.
#[cfg(all(target_os = "linux", target_arch = "x86_64", target_env = "gnu"))]
fn replay_exact<D: Dynamics>(dynamics: D) -> usize {
    let data = golden();
    let recorded = environment(&data, dynamics.id());
    let mut steps = 0;
    let mut env = Episode::new(dynamics);
    for (r, run) in recorded["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .enumerate()
    {
        for (e, episode) in run.as_array().expect("episodes").iter().enumerate() {
            let here = format!("{} run {r} episode {e}", env.id());
            let seed = episode["seed"].as_u64();
            let obs = env.reset(seed).expect("reset").to_vec();
            assert_eq!(
                bits64(env.state()),
                bits64(&f64s(&episode["start_state"])),
                "{here}: start state"
            );
            assert_eq!(
                bits32(&obs),
                bits32(&f32s(&episode["start_observation"])),
                "{here}: start observation"
            );
            let actions = episode["actions"].as_array().expect("actions");
            for (t, action) in actions.iter().enumerate() {
                let step = env
                    .step((action.as_u64().expect("action") as usize).into())
                    .expect("step");
                let want_state = f64s(&episode["states"][t]);
                assert_eq!(
                    bits64(env.state()),
                    bits64(&want_state),
                    "{here} step {t}: state"
                );
                assert_eq!(
                    bits32(env.observation()),
                    bits32(&f32s(&episode["observations"][t])),
                    "{here} step {t}: observation"
                );
                assert_eq!(
                    step.reward.to_bits(),
                    episode["rewards"][t].as_f64().expect("reward").to_bits()
                );
                assert_eq!(
                    step.terminated,
                    episode["terminated"][t].as_bool().expect("flag"),
                    "{here} step {t}"
                );
                assert_eq!(
                    step.truncated,
                    episode["truncated"][t].as_bool().expect("flag"),
                    "{here} step {t}"
                );
                steps += 1;
            }
        }
    }
    steps
}

/// Steps from each recorded state and compares the next one with a relative tolerance.
fn replay_one_step<D: for<'a> Dynamics<Action<'a> = usize>>(dynamics: D) -> usize {
    let data = golden();
    let recorded = environment(&data, dynamics.id());
    let (n, full) = (
        dynamics.state_dim(),
        dynamics.state_dim() + dynamics.cache_dim(),
    );
    let mut next = vec![0.0; full];
    let mut state = vec![0.0; full];
    let mut steps = 0;
    for run in recorded["runs"].as_array().expect("runs") {
        for episode in run.as_array().expect("episodes") {
            state[..n].copy_from_slice(&f64s(&episode["start_state"]));
            dynamics.fill_cache(&mut state);
            for (t, action) in episode["actions"]
                .as_array()
                .expect("actions")
                .iter()
                .enumerate()
            {
                let transition =
                    dynamics.step(&state, action.as_u64().expect("action") as usize, &mut next);
                let want = f64s(&episode["states"][t]);
                for (i, (got, want)) in next[..n].iter().zip(&want).enumerate() {
                    // 1e-12 relative (plus 1e-15 absolute near zero) is ~10⁴ ulp: far above libm
                    // differences, far below the effect of any wrong constant or operation.
                    assert!(
                        (got - want).abs() <= 1e-12 * want.abs() + 1e-15,
                        "{} step {t} component {i}: {got} vs Gymnasium {want}",
                        dynamics.id()
                    );
                }
                assert_eq!(
                    transition.terminated,
                    episode["terminated"][t].as_bool().expect("flag")
                );
                state[..n].copy_from_slice(&want);
                dynamics.fill_cache(&mut state);
                steps += 1;
            }
        }
    }
    steps
}

#[cfg(all(target_os = "linux", target_arch = "x86_64", target_env = "gnu"))]
mod bit_exact {
    use super::*;

    #[test]
    fn cartpole_bit_exact() {
        assert!(replay_exact(CartPole) > 3000);
    }

    #[test]
    fn mountain_car_bit_exact() {
        assert!(replay_exact(MountainCar) > 2000);
    }

    #[test]
    fn acrobot_bit_exact() {
        assert!(replay_exact(Acrobot) > 2000);
    }

    /// Seeded resets whose first observation is numpy's float32 cos and sin, one ulp from the correctly
    /// rounded values (`acrobot_uncommon_resets` in the data): the ordinary episodes above miss this.
    #[test]
    fn acrobot_first_observation_is_numpys_float32_trigonometry() {
        let data = golden();
        let resets = data["acrobot_uncommon_resets"].as_array().expect("resets");
        assert!(resets.len() >= 40, "the data holds the uncommon resets");
        let mut env = Episode::new(Acrobot);
        for reset in resets {
            let seed = reset["seed"].as_u64().expect("seed");
            let obs = env.reset(Some(seed)).expect("reset").to_vec();
            let want = f32s(&reset["start_observation"]);
            assert_eq!(
                bits64(env.state()),
                bits64(&f64s(&reset["start_state"])),
                "seed {seed}: start state"
            );
            assert_eq!(
                bits32(&obs),
                bits32(&want),
                "seed {seed}: start observation"
            );
            // The case has teeth: the correctly rounded observation is not Gymnasium's.
            let s = env.state();
            let rounded =
                [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]].map(|v| v as f32);
            assert_ne!(
                bits32(&rounded),
                bits32(&want),
                "seed {seed} is an ordinary reset"
            );
        }
    }
}

#[test]
fn cartpole_one_step_within_tolerance() {
    assert!(replay_one_step(CartPole) > 3000);
}

#[test]
fn mountain_car_one_step_within_tolerance() {
    assert!(replay_one_step(MountainCar) > 2000);
}

#[test]
fn acrobot_one_step_within_tolerance() {
    assert!(replay_one_step(Acrobot) > 2000);
}

#[test]
fn recorded_episodes_cover_termination_and_truncation() {
    // The data must exercise both endings, or the flag comparisons above prove little.
    let data = golden();
    for id in ["CartPole-v1", "MountainCar-v0", "Acrobot-v1"] {
        let runs = environment(&data, id)["runs"].as_array().expect("runs");
        let flags = |key: &str| {
            runs.iter()
                .flat_map(|r| r.as_array().expect("episodes"))
                .any(|e| {
                    e[key]
                        .as_array()
                        .expect("flags")
                        .iter()
                        .any(|f| f.as_bool() == Some(true))
                })
        };
        assert!(flags("terminated"), "{id}: no terminated episode recorded");
        assert!(flags("truncated"), "{id}: no truncated episode recorded");
    }
}
