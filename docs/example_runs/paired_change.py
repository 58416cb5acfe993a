"""Paired change in the example runs between two copies of the data (old, new), seed by seed.

    python3 docs/example_runs/paired_change.py OLD_DATA NEW_DATA CONFIG [CONFIG ...] [--episodes 10,20,50]

OLD_DATA and NEW_DATA are two `docs/example_runs/data` folders (for instance a `git worktree` of an older
commit and this one). For every configuration and episode it prints the mean over seeds 0-9 of
(new - old) best-so-far return, a bootstrap interval (20 000 resamples of the seeds, numpy seed 0) at the
Bonferroni-corrected level 1 - 0.05/m for the m comparisons printed, and the exact two-sided sign-flip
p-value of the mean (all 2^10 sign patterns), Holm-adjusted over the m comparisons; then how many seeds
changed at all (episodes.csv not byte-identical) and how many solved the task in each (`solved` in the
run's summary.json, as the tables of docs/example_runs.md count it).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import pathlib

import numpy as np



def episodes(root: pathlib.Path, config: str, seed: int) -> list[dict]:
    with open(root / config / f"seed{seed}" / "episodes.csv") as f:
        return list(csv.DictReader(f))


def solved(root: pathlib.Path, config: str, seed: int) -> bool:
    with open(root / config / f"seed{seed}" / "summary.json") as f:
        return bool(json.load(f)["solved"])


def sign_flip_p(d: np.ndarray) -> float:
    observed = abs(d.sum())
    count = 0
    for signs in itertools.product((1.0, -1.0), repeat=len(d)):
        if abs((np.array(signs) * d).sum()) >= observed - 1e-12:
            count += 1
    return count / 2 ** len(d)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=pathlib.Path)
    parser.add_argument("new", type=pathlib.Path)
    parser.add_argument("configs", nargs="+")
    parser.add_argument("--episodes", default="10,20,50")
    args = parser.parse_args()
    marks = [int(e) for e in args.episodes.split(",")]
    seeds = range(10)
    rng = np.random.default_rng(0)
    rows = []
    for config in args.configs:
        old = [episodes(args.old, config, s) for s in seeds]
        new = [episodes(args.new, config, s) for s in seeds]
        for e in marks:
            d = np.array([float(n[e - 1]["best_return"]) - float(o[e - 1]["best_return"]) for o, n in zip(old, new)])
            rows.append((config, e, d))
    m = len(rows)
    level = 1 - 0.05 / m
    ps = [sign_flip_p(d) for _, _, d in rows]
    order = sorted(range(m), key=lambda i: ps[i])
    holm = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * ps[i]))
        holm[i] = running
    print(f"| configuration | episode | mean new − old [{100 * level:.1f} % bootstrap] | Holm p |")
    print("| --- | --: | --: | --: |")
    for (config, e, d), p in zip(rows, holm):
        means = d[rng.integers(0, len(d), size=(20000, len(d)))].mean(axis=1)
        lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
        print(f"| {config} | {e} | {d.mean():+.2f} [{lo:+.2f}, {hi:+.2f}] | {p:.2f} |")
    print()
    for config in args.configs:
        changed = sum(
            (args.old / config / f"seed{s}" / "episodes.csv").read_bytes()
            != (args.new / config / f"seed{s}" / "episodes.csv").read_bytes()
            for s in seeds
        )
        so = sum(solved(args.old, config, s) for s in seeds)
        sn = sum(solved(args.new, config, s) for s in seeds)
        print(f"{config}: {changed} of 10 seeds changed; seeds solved: {so} → {sn}")


if __name__ == "__main__":
    main()
