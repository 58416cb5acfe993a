"""Golden episodes of Gymnasium's continuous-action classic-control environments, for bbk-envs'
bit-exact tests.

Run from the repository root (needs `pip install gymnasium==1.4.0`):

    python3 crates/bbk-envs/tests/data/classic/make_golden_continuous.py

It writes golden_continuous.json beside this script; crates/bbk-envs/tests/continuous_golden.rs
replays it.

As make_golden.py does for the discrete environments, it records runs of episodes: a run's first
reset is seeded, its later resets pass no seed and so continue Gymnasium's generator. Actions are
float64 arrays of shape (1,) (bbk's actions are float64), drawn from a separate numpy generator
(inside and well outside the action box, to exercise clipping), taken from fixed sequences (the
bounds, zeros of both signs, huge values), or computed by a feedback rule from Gymnasium's own
observation (swing-ups, and the car pumping to the flag or pressed against the left wall). Every
action, float64 state and float32 observation is stored as the hex of its IEEE bits, and rewards as
the hex of their float64 bits, so the comparison can be exact.
"""

import json
import pathlib

import gymnasium
import numpy as np


def f64_bits(x):
    return format(np.float64(x).view(np.uint64), "016x")


def f32_bits(x):
    return format(np.float32(x).view(np.uint32), "08x")


def record_episode(env, seed, choose, state=None):
    obs, _ = env.reset(seed=seed)
    if state is not None:
        # A start the seeded resets never give (the car at the right end, the pendulum fast), set as
        # a float64 array; bbk-envs replays it with `Episode::reset_to_state`.
        env.unwrapped.state = np.array(state, dtype=np.float64)
    episode = {
        "seed": seed,
        "set_state": state is not None,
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
        action = np.array([choose(obs, t)], dtype=np.float64)
        obs, reward, terminated, truncated, _ = env.step(action)
        episode["actions"].append([f64_bits(v) for v in action])
        episode["states"].append([f64_bits(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)])
        episode["observations"].append([f32_bits(v) for v in obs])
        episode["rewards"].append(f64_bits(float(reward)))
        episode["terminated"].append(bool(terminated))
        episode["truncated"].append(bool(truncated))
        t += 1
        if terminated or truncated:
            return episode


def random_chooser(scale, seed):
    """Normal actions of standard deviation `scale`: with scale above the bound, many are clipped."""
    rng = np.random.default_rng(seed)
    return lambda obs, t: scale * rng.standard_normal()


def sequence_chooser(values):
    return lambda obs, t: values[t % len(values)]


def record(env_id, runs, starts=()):
    env = gymnasium.make(env_id)
    out = {"id": env_id, "runs": []}
    for seed, resets, choose in runs:
        episodes = [record_episode(env, seed if k == 0 else None, choose) for k in range(resets)]
        out["runs"].append(episodes)
    for state, choose in starts:
        out["runs"].append([record_episode(env, 0, choose, state)])
    steps = sum(len(e["actions"]) for run in out["runs"] for e in run)
    ends = sum(e["terminated"][-1] for run in out["runs"] for e in run)
    print(f"{env_id}: {steps} steps, {ends} episodes terminated")
    return out


def pendulum_swing_up(obs, t):
    """Energy pumping far from the top, a PD law near it: reaches and holds the top in most starts."""
    cos_th, sin_th, thdot = (float(v) for v in obs)
    if cos_th > 0.8:
        return -10.0 * np.arctan2(sin_th, cos_th) - 2.0 * thdot
    return 2.0 if thdot * cos_th <= 0 else -2.0


# Fixed actions: the bounds, zeros of both signs, just inside and outside, huge and tiny magnitudes.
EDGE_ACTIONS = [2.0, -2.0, 0.0, -0.0, 1.9999999, 2.0000001, 1e6, -1e300, 5e-324, 0.5, -1.25]
CAR_EDGE_ACTIONS = [1.0, -1.0, 0.0, -0.0, 0.9999999, 1.0000001, 1e6, -1e150, 5e-324, 0.3, -0.7]

golden = {
    "generator": "crates/bbk-envs/tests/data/classic/make_golden_continuous.py",
    "gymnasium_version": gymnasium.__version__,
    "numpy_version": np.__version__,
    "environments": [
        record(
            "Pendulum-v1",
            [
                (0, 6, random_chooser(1.5, 400)),
                (12345, 6, random_chooser(4.0, 401)),
                (2**32 + 7, 3, sequence_chooser(EDGE_ACTIONS)),
                (7, 8, pendulum_swing_up),
            ],
            # Beyond the speed limit and far from [−π, π): the clip and the angle's normalisation.
            starts=[([25.0, 30.0], random_chooser(1.0, 402)), ([-7.5, -9.0], pendulum_swing_up)],
        ),
        record(
            "MountainCarContinuous-v0",
            [
                (0, 2, random_chooser(0.8, 500)),
                (999, 1, random_chooser(3.0, 501)),
                (31337, 12, lambda obs, t: 1.0 if obs[1] >= 0 else -1.0),
                (42, 8, lambda obs, t: 0.6 if obs[1] >= 0 else -0.9),
                (2**40 + 3, 1, sequence_chooser(CAR_EDGE_ACTIONS)),
                (5, 1, lambda obs, t: -1.0),
                # Clipped forces: with a float32 state the velocity update is then a float32 sum.
                (77, 8, lambda obs, t: 3.0 if obs[1] >= 0 else -3.0),
                (8, 1, lambda obs, t: -5.0),
            ],
            # Down from the right end with clipped forces: the speed reaches its limit, and a clamped
            # (Python float) velocity makes the position update a float32 sum.
            starts=[
                ([0.6, 0.0], lambda obs, t: -3.0),
                ([0.5, -0.02], lambda obs, t: -3.0 if obs[1] < 0 else 3.0),
            ],
        ),
    ],
}
path = pathlib.Path(__file__).with_name("golden_continuous.json")
path.write_text(json.dumps(golden, separators=(",", ":")))
print(f"wrote {path} ({path.stat().st_size} bytes)")
