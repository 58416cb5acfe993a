"""The time `bbk.BayesOpt.load` takes at n stored policies (behaviour kernel, cart-pole trajectories).

    python3 benches/bayesopt_load.py [--n 200] [--repeats 5]

Builds the state of a behaviour-kernel search over n = 200 policies of the paper's cart-pole whose
trajectories have cart-pole's lengths (θ drawn uniformly in the domain's box, each run for one episode
with `bbk.envs.rollout`), told to a `BayesOpt` as unasked evaluations (so that building the state costs
no DIRECT searches), with one refit by an ask at the end. Then it saves the checkpoint and times `load`
(best of --repeats), which restores the fitted state with one factorisation and replays nothing.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

import bbk


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    env = bbk.envs.make("cartpole")
    policy = env.policy()
    box = env.parameter_box
    bo = bbk.BayesOpt(policy, box, seed=0, direct_budget=200)
    rng = np.random.default_rng(0)
    steps = 0
    for i in range(args.n):
        theta = rng.uniform(box[:, 0], box[:, 1])
        trajectory = bbk.envs.rollout(env, policy, theta, seed=int(bbk.episode_seed(0, i)))
        steps += trajectory.length
        bo.tell(theta, trajectory.episode_return, features=trajectory.features, actions=trajectory.actions)
    start = time.perf_counter()
    bo.ask()  # refits the hyper-parameters: the state a real search has after its n-th tell
    ask = time.perf_counter() - start

    with tempfile.TemporaryDirectory() as directory:
        path = os.path.join(directory, "state.json")
        start = time.perf_counter()
        bo.save(path)
        save = time.perf_counter() - start
        size = os.path.getsize(path)
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            restored = bbk.BayesOpt.load(path)
            times.append(time.perf_counter() - start)
        assert len(restored) == args.n and restored.hyperparameters == bo.hyperparameters
        assert np.array_equal(restored.ask(), bo.ask())
    print(f"bbk {bbk.__version__}: n = {args.n} policies, {steps} stored steps "
          f"(mean episode length {steps / args.n:.0f}), checkpoint {size / 1e6:.1f} MB")
    print(f"save {save:.3f} s; load best of {args.repeats}: {min(times):.3f} s "
          f"(median {sorted(times)[len(times) // 2]:.3f} s); one ask with its refit: {ask:.3f} s")


if __name__ == "__main__":
    main()
