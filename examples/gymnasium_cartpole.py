"""Behaviour-kernel Bayesian optimisation on Gymnasium's own CartPole-v1 (the Python implementation).

    pip install ./crates/bbk-py gymnasium
    python examples/gymnasium_cartpole.py [--episodes 30] [--seed 0] [--checkpoint run.json]

Each episode asks bbk for policy parameters θ (a logistic policy over the scaled observation and a
bias), runs the most probable action in every state until the episode ends, and tells bbk the return
and the trajectory; the behaviour kernel compares policies by the actions they take in the visited
states. The maximum return of CartPole-v1 is 500 (the time limit). With --checkpoint the run survives
being interrupted: start it again with the same file and it resumes after the last finished episode.
"""

from __future__ import annotations

import argparse
import time

import gymnasium

import bbk


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", default=None)
    args = parser.parse_args()

    env = gymnasium.make("CartPole-v1")
    start = time.perf_counter()
    print(f"bbk {bbk.__version__}, gymnasium {gymnasium.__version__}: CartPole-v1, behaviour kernel, "
          f"{args.episodes} episodes, seed {args.seed}")
    print(f"{'episode':>7} {'return':>7} {'best':>7}")

    def report(record: bbk.EpisodeRecord) -> None:
        print(f"{record.episode:>7} {record.episode_return:>7.0f} {record.best_return:>7.0f}")

    result = bbk.policy_search(
        env,
        episodes=args.episodes,
        kernel="behavior",
        seed=args.seed,
        callback=report,
        checkpoint=args.checkpoint,
    )
    seconds = time.perf_counter() - start
    print(f"best return {result.best_return:.0f} first reached at episode {result.best_episode}, "
          f"{seconds:.1f} s")
    print("best θ:", " ".join(f"{v:.4f}" for v in result.best_theta))


if __name__ == "__main__":
    main()
