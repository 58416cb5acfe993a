#!/usr/bin/env python3
"""The targets of issue 15 on the development domains, from the runs of docs/results.md (stdlib only).

For every paper domain and every method a default must beat (BoTorch, pycma, Optuna, SE-ARD, random
search, Q-learning, LSPI), over the 30 paired runs of the domain's `<env>-paired` part: the runs solved
and the median episodes to solve, an unsolved run counting as the budget + 1 (as bbk-cli's paired.csv
counts it). The target of a domain is the smallest of those medians; the goal is ≥ 29 of 30 runs solved
with a median no greater than it (docs/method_selection.md).

Usage: python3 benches/method_selection/targets.py [DATA]   (DATA: default docs/results/data)
"""
import csv
import statistics
import sys
from pathlib import Path

SOLVED = {"cartpole": 1000.0, "mountain-car": -100.0, "acrobot": -100.0, "arm": -10.0}
RIVALS = ["botorch", "pycma", "optuna", "se-ard", "random", "q-learning", "lspi"]
REFERENCE = ["behavior-paper"]
DATA = Path(__file__).resolve().parents[2] / "docs/results/data"


def episodes_to_solve(path, threshold):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    first = next((int(r["episode"]) for r in rows if float(r["return"]) >= threshold), None)
    return (first if first is not None else len(rows) + 1), first is not None


def outcomes(data, env, method):
    """(runs solved, median episodes to solve) of `method`'s 30 paired runs on `env`."""
    runs = sorted((data / f"{env}-paired" / "runs" / env / method).glob("*.csv"), key=lambda p: int(p.stem))
    if len(runs) != 30:
        sys.exit(f"{env}/{method}: {len(runs)} runs, expected 30")
    results = [episodes_to_solve(p, SOLVED[env]) for p in runs]
    return sum(s for _, s in results), statistics.median(e for e, _ in results)


def targets(data=DATA):
    """Per domain: (the smallest rival median, that rival)."""
    return {env: min((outcomes(data, env, m)[1], m) for m in RIVALS) for env in SOLVED}


def main():
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else DATA
    print("| domain | method | runs solved | median episodes to solve (unsolved = budget + 1) |")
    print("| --- | --- | --: | --: |")
    for env in SOLVED:
        for method in REFERENCE + RIVALS:
            solved, median = outcomes(data, env, method)
            print(f"| {env} | {method} | {solved}/30 | {median:g} |")
    print()
    print("| domain | target: the best rival's median | rival |")
    print("| --- | --: | --- |")
    for env, (median, method) in targets(data).items():
        print(f"| {env} | {median:g} | {method} |")


if __name__ == "__main__":
    main()
