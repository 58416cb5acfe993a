#!/usr/bin/env python3
"""The initial-design study of docs/method.md §4a, from the runs of run.sh: `python3 analyse.py OUT/runs`.

Per domain and design size: runs, runs solved, median and mean episodes to the first solve (an
unsolved run counts as the budget + 1), distinct runs (sequences of (return, length) up to the first
solve), total seconds; then the paired difference of each size against the 1-point design (mean, 95 %
bootstrap interval over the seeds, 10 000 resamples; two-sided sign-flip p from 20 000 random sign
patterns; Holm over the comparisons); then the pre-registered rule's scores and the size it picks.
Standard library only, seeded, so the output is the same on every run.
"""
import collections
import csv
import json
import os
import random
import sys

runs_dir = sys.argv[1]
results = collections.defaultdict(dict)  # (env) -> {(size, seed): (first, seconds, sequence, budget)}
for name in sorted(os.listdir(runs_dir)):
    path = os.path.join(runs_dir, name)
    if not os.path.exists(os.path.join(path, "summary.json")):
        continue
    env, _kernel, design, seed = name.split(".")
    size = int(design.removeprefix("lhs"))
    summary = json.load(open(os.path.join(path, "summary.json")))
    first, sequence, budget = None, [], 0
    with open(os.path.join(path, "episodes.csv")) as f:
        for row in csv.DictReader(f):
            budget += 1
            if first is None:
                sequence.append((row["return"], row["length"]))
                if float(row["return"]) >= summary["solved_threshold"]:
                    first = int(row["episode"])
    results[env][(size, int(seed))] = (first, summary["seconds"], tuple(sequence), budget)


def median(values):
    values = sorted(values)
    m = len(values) // 2
    return values[m] if len(values) % 2 else (values[m - 1] + values[m]) / 2


def sign_flip_p(diff, rng, patterns=20000):
    observed = abs(sum(diff))
    if observed == 0:
        return 1.0
    hits = sum(abs(sum(d if rng.random() < 0.5 else -d for d in diff)) >= observed - 1e-12 for _ in range(patterns))
    return (hits + 1) / (patterns + 1)


envs = [e for e in ("cartpole", "mountain-car", "acrobot", "arm") if e in results]
sizes = sorted({size for env in envs for size, _ in results[env]})
seeds = sorted(set.intersection(*[{s for _, s in results[env]} for env in envs]))
# Only seeds every size finished on every domain: the comparison stays paired.
seeds = [s for s in seeds if all((size, s) in results[env] for env in envs for size in sizes)]
print(f"{len(seeds)} paired seeds: {seeds[0]}–{seeds[-1]}" if seeds else "no complete seed")

episodes = {}
print("\n| domain | design points | solved | median | mean | distinct runs | seconds |")
print("| --- | --: | --: | --: | --: | --: | --: |")
for env in envs:
    for size in sizes:
        runs = [results[env][(size, s)] for s in seeds]
        e = [r[0] if r[0] is not None else r[3] + 1 for r in runs]
        episodes[(env, size)] = e
        print(f"| {env} | {size} | {sum(r[0] is not None for r in runs)}/{len(runs)} | {median(e):g} | "
              f"{sum(e) / len(e):.1f} | {len({r[2] for r in runs})}/{len(runs)} | {sum(r[1] for r in runs):.0f} |")

rng = random.Random(0)
rows = []
for env in envs:
    for size in sizes[1:]:
        a, b = episodes[(env, sizes[0])], episodes[(env, size)]
        diff = [y - x for x, y in zip(a, b)]
        boots = sorted(sum(rng.choice(diff) for _ in diff) / len(diff) for _ in range(10000))
        rows.append([env, size, sum(diff) / len(diff), boots[249], boots[9749], sign_flip_p(diff, rng)])
order = sorted(range(len(rows)), key=lambda i: rows[i][5])
running = 0.0
for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(rows) - rank) * rows[i][5]))
    rows[i].append(running)
print(f"\nPaired difference in episodes to solve, size − {sizes[0]} point (negative: fewer episodes)")
print("\n| domain | design points | mean difference | 95 % interval | p | p (Holm) |")
print("| --- | --: | --: | --- | --: | --: |")
for env, size, mean, low, high, p, holm in rows:
    print(f"| {env} | {size} | {mean:+.1f} | [{low:+.1f}, {high:+.1f}] | {p:.4f} | {holm:.4f} |")

# The rule, as written in docs/method.md before the runs.
distinct_needed = 27 * len(seeds) / 30
eligible = [size for size in sizes
            if all(len({results[env][(size, s)][2] for s in seeds}) >= distinct_needed for env in envs)]
scores = {}
for size in eligible:
    ratios = []
    for env in envs:
        lowest = min(sum(episodes[(env, z)]) / len(seeds) for z in eligible)
        ratios.append(sum(episodes[(env, size)]) / len(seeds) / lowest)
    scores[size] = sum(ratios) / len(ratios)
print("\nRule: eligible sizes (≥ 27 of 30 runs distinct on every domain):", eligible)
print("Average over the domains of mean episodes ÷ the lowest eligible mean:",
      ", ".join(f"{size}: {score:.3f}" for size, score in scores.items()))
if scores:
    lowest = min(scores.values())
    chosen = min(size for size, score in scores.items() if score <= lowest + 0.02)
    print(f"Chosen: {chosen} points")
