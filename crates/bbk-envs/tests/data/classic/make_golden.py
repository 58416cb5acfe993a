"""Golden episodes of Gymnasium's classic-control environments, for bbk-envs' bit-exact tests.

Run from the repository root (needs `pip install gymnasium==1.4.0`):

    python3 crates/bbk-envs/tests/data/classic/make_golden.py

It writes golden.json beside this script; crates/bbk-envs/tests/classic_golden.rs replays it.

For every environment it records runs of episodes. A run's first reset is seeded; the later resets
of the same run pass no seed, so they continue Gymnasium's generator. Actions come from a separate
numpy generator (random runs), from fixed sequences, or from a simple feedback rule applied to
Gymnasium's own observation (long episodes); the actions taken are recorded, so the test replays
them without re-implementing any rule. float64 states and float32 observations are stored as the hex
of their IEEE bits, so the comparison can be exact.
"""

import json
import pathlib

import gymnasium
import numpy as np


def f64_bits(x):
    return format(np.float64(x).view(np.uint64), "016x")


def f32_bits(x):
    return format(np.float32(x).view(np.uint32), "08x")


def record_episode(env, seed, choose):
    obs, _ = env.reset(seed=seed)
    episode = {
        "seed": seed,
        "start_state": [f64_bits(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)],
        "start_observation": [f32_bits(v) for v in obs],
        "actions": [],
        "states": [],
        "observations": [],
        "rewards": [],
        "terminated": [],
        "truncated": [],
    }
    t = 0
    while True:
        action = int(choose(obs, t))
        obs, reward, terminated, truncated, _ = env.step(action)
        episode["actions"].append(action)
        episode["states"].append([f64_bits(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)])
        episode["observations"].append([f32_bits(v) for v in obs])
        episode["rewards"].append(float(reward))
        episode["terminated"].append(bool(terminated))
        episode["truncated"].append(bool(truncated))
        t += 1
        if terminated or truncated:
            return episode


def random_chooser(n_actions, seed):
    rng = np.random.default_rng(seed)
    return lambda obs, t: rng.integers(n_actions)


def record(env_id, runs):
    env = gymnasium.make(env_id)
    out = {"id": env_id, "runs": []}
    for seed, resets, choose in runs:
        episodes = [record_episode(env, seed if k == 0 else None, choose) for k in range(resets)]
        out["runs"].append(episodes)
    steps = sum(len(e["actions"]) for run in out["runs"] for e in run)
    print(f"{env_id}: {steps} steps")
    return out


cartpole_balance = lambda obs, t: 1 if obs[2] + 0.5 * obs[3] > 0 else 0
mountain_pump = lambda obs, t: 2 if obs[1] >= 0 else 0
acrobot_pump = lambda obs, t: 2 if obs[5] > 0 else 0

def acrobot_uncommon_resets(seeds, count):
    """Seeded Acrobot resets whose first observation is not the correctly rounded one.

    After a reset Gymnasium's state is float32, so its first observation is numpy's float32 cos and sin,
    which for about one start state in 500 differ by an ulp from the float64 functions rounded to
    float32. These resets are recorded so that an implementation with the correctly rounded functions
    fails the test.
    """
    env = gymnasium.make("Acrobot-v1")
    found = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        s = env.unwrapped.state
        assert s.dtype == np.float32
        wide = s.astype(np.float64)
        rounded = np.array(
            [np.cos(wide[0]), np.sin(wide[0]), np.cos(wide[1]), np.sin(wide[1]), wide[2], wide[3]],
            dtype=np.float32,
        )
        if not np.array_equal(rounded.view(np.uint32), obs.view(np.uint32)):
            found.append(
                {
                    "seed": seed,
                    "start_state": [f64_bits(v) for v in wide],
                    "start_observation": [f32_bits(v) for v in obs],
                }
            )
            if len(found) == count:
                break
    print(f"Acrobot-v1: {len(found)} uncommon resets among seeds up to {seed}")
    return found


golden = {
    "generator": "crates/bbk-envs/tests/data/classic/make_golden.py",
    "gymnasium_version": gymnasium.__version__,
    "numpy_version": np.__version__,
    "environments": [
        record(
            "CartPole-v1",
            [
                (0, 40, random_chooser(2, 100)),
                (12345, 40, random_chooser(2, 101)),
                (2**32 + 7, 3, cartpole_balance),
                (7, 5, lambda obs, t: t % 2),
                (8, 3, lambda obs, t: 1),
            ],
        ),
        record(
            "MountainCar-v0",
            [
                (0, 6, random_chooser(3, 200)),
                (999, 3, lambda obs, t: (t // 7) % 3),
                (31337, 6, mountain_pump),
            ],
        ),
        record(
            "Acrobot-v1",
            [
                (0, 2, random_chooser(3, 300)),
                (42, 8, acrobot_pump),
                (2**40 + 3, 2, lambda obs, t: 2 * ((t // 5) % 2)),
            ],
        ),
    ],
    "acrobot_uncommon_resets": acrobot_uncommon_resets(range(100_000), 40),
}
path = pathlib.Path(__file__).with_name("golden.json")
path.write_text(json.dumps(golden, separators=(",", ":")))
print(f"wrote {path} ({path.stat().st_size} bytes)")
