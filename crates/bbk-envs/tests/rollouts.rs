//! Rollouts of the paper's domains: reproducible from the seed, consistent with the policy, and safe on
//! bad input.

use bbk_core::policy::Policy;
use bbk_envs::{ActionMode, EnvError, Trajectory, make_domain, registry, rollout, rollout_into};
use proptest::prelude::*;

fn theta_for(name: &str, scale: f64) -> Vec<f64> {
    let p = make_domain(name)
        .expect("registered")
        .policy()
        .num_parameters();
    (0..p)
        .map(|i| scale * ((i as f64 * 1.7).sin() + 0.3))
        .collect()
}

#[test]
fn deterministic_rollouts_are_reproducible_and_follow_the_policy() {
    for name in registry::domain_names() {
        let mut env = make_domain(name).expect("registered");
        let policy = env.policy();
        let theta = theta_for(name, 2.0);
        let (mut a, mut b) = (Trajectory::default(), Trajectory::default());
        rollout_into(
            env.as_mut(),
            &policy,
            &theta,
            ActionMode::Deterministic,
            7,
            &mut a,
        )
        .expect("rollout");
        rollout_into(
            env.as_mut(),
            &policy,
            &theta,
            ActionMode::Deterministic,
            7,
            &mut b,
        )
        .expect("rollout");
        assert_eq!(a, b, "{name}: same seed, same trajectory");
        assert!(!a.is_empty() && a.len() <= env.max_episode_steps());
        assert_eq!(a.features().len(), a.len() * env.feature_dim());
        assert!(
            a.terminated() || a.truncated(),
            "{name}: episode must have ended"
        );
        assert_eq!(a.truncated(), a.len() == env.max_episode_steps(), "{name}");
        // Each recorded action is the policy's most probable action on the recorded features.
        for (t, x) in a.features().chunks_exact(env.feature_dim()).enumerate() {
            assert_eq!(
                a.actions()[t],
                policy.act_deterministic(&theta, x).expect("valid"),
                "{name} step {t}"
            );
        }
        let total: f64 = a.rewards().iter().sum();
        assert!((a.episode_return() - total).abs() <= 0.0);
    }
}

#[test]
fn stochastic_rollouts_depend_on_the_seed_only() {
    let mut env = make_domain("cartpole").expect("registered");
    let policy = env.policy();
    let theta = theta_for("cartpole", 0.5);
    let run = |env: &mut dyn bbk_envs::DomainEnv, seed| {
        rollout(env, &policy, &theta, ActionMode::Stochastic, seed).expect("rollout")
    };
    let (a, b, c) = (
        run(env.as_mut(), 1),
        run(env.as_mut(), 1),
        run(env.as_mut(), 2),
    );
    assert_eq!(a, b);
    assert_ne!(a.actions(), c.actions());
    // The recorded log-probabilities are those of a genuinely stochastic policy: not all near 0.
    let mut logp = vec![0.0; a.len()];
    policy
        .log_prob_batch(&theta, a.features(), a.actions(), &mut logp)
        .expect("valid");
    assert!(logp.iter().any(|l| *l < -0.1));
}

#[test]
fn a_reused_trajectory_does_not_grow_its_buffers() {
    let mut env = make_domain("arm").expect("registered");
    let policy = env.policy();
    let theta = theta_for("arm", 1.0);
    let mut t = Trajectory::with_capacity(env.feature_dim(), env.max_episode_steps());
    rollout_into(
        env.as_mut(),
        &policy,
        &theta,
        ActionMode::Deterministic,
        0,
        &mut t,
    )
    .expect("rollout");
    let first = t.features().as_ptr();
    rollout_into(
        env.as_mut(),
        &policy,
        &theta,
        ActionMode::Stochastic,
        3,
        &mut t,
    )
    .expect("rollout");
    assert_eq!(first, t.features().as_ptr(), "second rollout reallocated");
}

#[test]
fn mismatched_policy_is_a_typed_error() {
    let mut env = make_domain("acrobot").expect("registered");
    let wrong = Policy::logistic(3).expect("valid");
    let mut t = Trajectory::default();
    let error = rollout_into(
        env.as_mut(),
        &wrong,
        &[0.0; 3],
        ActionMode::Deterministic,
        0,
        &mut t,
    )
    .expect_err("mismatch");
    assert!(
        matches!(error, EnvError::DimensionMismatch { .. }),
        "{error}"
    );
    let softmax = Policy::softmax(3, 5).expect("valid");
    let error = rollout_into(
        env.as_mut(),
        &softmax,
        &[0.0; 10],
        ActionMode::Deterministic,
        0,
        &mut t,
    )
    .expect_err("mismatch");
    assert!(
        matches!(error, EnvError::DimensionMismatch { .. }),
        "{error}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Any θ: a typed error (wrong length, non-finite) or a complete episode, never a panic.
    #[test]
    fn hostile_parameters_never_panic(
        domain in 0usize..registry::domain_names().len(),
        theta in prop::collection::vec(prop_oneof![-1e300..1e300f64, Just(f64::NAN), Just(f64::INFINITY), -10.0..10.0f64], 0..8),
        stochastic in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let name = registry::domain_names()[domain];
        let mut env = make_domain(name).expect("registered");
        let policy = env.policy();
        let mode = if stochastic { ActionMode::Stochastic } else { ActionMode::Deterministic };
        let mut t = Trajectory::default();
        match rollout_into(env.as_mut(), &policy, &theta, mode, seed, &mut t) {
            Ok(()) => {
                prop_assert_eq!(theta.len(), policy.num_parameters());
                prop_assert!(theta.iter().all(|v| v.is_finite()));
                prop_assert!(t.episode_return().is_finite());
            }
            Err(e) => prop_assert!(matches!(e, EnvError::Core(_)), "unexpected {e:?}"),
        }
    }

    /// Stepping any environment with any action: invalid actions are typed errors, states stay finite.
    #[test]
    fn hostile_actions_are_typed_errors(name_index in 0usize..7, actions in prop::collection::vec(0usize..12, 1..300), seed in any::<u64>()) {
        let names = bbk_envs::names();
        let mut env = bbk_envs::make(names[name_index]).expect("registered");
        let not_reset = matches!(env.step(0.into()), Err(EnvError::NotReset { .. }));
        prop_assert!(not_reset, "step before reset must be refused");
        env.reset(Some(seed)).expect("reset");
        for &a in &actions {
            match env.step(a.into()) {
                Ok(step) => {
                    prop_assert!(a < env.action_space().num_discrete().expect("discrete"));
                    prop_assert!(env.state().iter().all(|v| v.is_finite()));
                    prop_assert!(step.reward.is_finite());
                    if step.done() {
                        prop_assert!(matches!(env.step(0.into()), Err(EnvError::EpisodeOver { .. })), "stepped past the end");
                        break;
                    }
                }
                Err(e) => {
                    let invalid = matches!(e, EnvError::InvalidAction { .. });
                    prop_assert!(invalid && a >= env.action_space().num_discrete().expect("discrete"), "unexpected {:?}", e);
                }
            }
        }
    }
}

#[test]
fn first_reset_needs_a_seed() {
    let mut env = bbk_envs::make("Acrobot-v1").expect("registered");
    assert!(matches!(env.reset(None), Err(EnvError::MissingSeed { .. })));
    assert!(env.reset(Some(1)).is_ok() && env.reset(None).is_ok());
}

#[test]
fn rollout_returns_what_rollout_into_records() {
    let mut env = make_domain("mountain-car").expect("registered");
    let policy = env.policy();
    let theta = [0.0, 5.0, 0.0];
    let returned =
        rollout(env.as_mut(), &policy, &theta, ActionMode::Stochastic, 11).expect("rollout");
    let mut recorded = Trajectory::default();
    rollout_into(
        env.as_mut(),
        &policy,
        &theta,
        ActionMode::Stochastic,
        11,
        &mut recorded,
    )
    .expect("rollout");
    assert_eq!(returned, recorded);
}
