#!/usr/bin/env python3
"""How independent the runs of an experiment are, from its run files alone.

For every (env, method) of `bbk-cli experiment` output directories: the number of runs, the fewest
distinct θ's asked at one episode (and the episodes where two runs asked the same θ), and the number
of distinct runs, counted as issue 14 counts them: a run is its sequence of (return, length,
terminated) up to and including its first solve (all its episodes if it never solves).

Usage: python3 benches/initial_design/distinct.py DIR [DIR...]   (standard library only)
"""
import csv
import json
import sys
from pathlib import Path

# The solved thresholds of docs/domains.md (bbk_envs::registry), by env name.
THRESHOLDS = {"cartpole": 1000.0, "mountain-car": -100.0, "acrobot": -100.0, "arm": -10.0}


def read_run(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    thetas = [tuple(v for k, v in r.items() if k.startswith("theta_")) for r in rows]
    episodes = [(r["return"], r["length"], r["terminated"]) for r in rows]
    return thetas, episodes, [float(r["return"]) for r in rows]


def summarise(directory):
    config = json.loads((directory / "experiment.json").read_text())
    for env in config["envs"]:
        threshold = THRESHOLDS.get(env)
        for method in config["methods"]:
            paths = [directory / "runs" / env / method / f"{r}.csv" for r in range(config["runs"])]
            # An experiment still running: count the runs written so far.
            runs = [read_run(p) for p in paths if p.exists()]
            if not runs:
                continue
            episodes = config["episodes"]
            has_theta = all(t and t[0] for t, _, _ in runs)
            fewest, clashes = None, []
            if has_theta:
                for e in range(episodes):
                    distinct = len({t[e] for t, _, _ in runs})
                    fewest = distinct if fewest is None else min(fewest, distinct)
                    if distinct < len(runs):
                        clashes.append(e + 1)
            sequences = set()
            for _, seq, returns in runs:
                first = next((i for i, r in enumerate(returns) if threshold is not None and r >= threshold), None)
                sequences.add(tuple(seq[: len(seq) if first is None else first + 1]))
            shown = ",".join(map(str, clashes[:12])) + ("…" if len(clashes) > 12 else "")
            print(f"{directory.name:24} {env:13} {method:22} runs {len(runs):3}  distinct runs {len(sequences):3}"
                  + (f"  fewest θ/episode {fewest:3}  clashing episodes {len(clashes):3} [{shown}]" if has_theta else "  (no θ columns)"))


if __name__ == "__main__":
    for d in sys.argv[1:]:
        summarise(Path(d))
