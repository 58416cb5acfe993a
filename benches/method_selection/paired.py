#!/usr/bin/env python3
"""Paired comparison of two selection candidates on the development domains (stdlib only):

    python3 benches/method_selection/paired.py A B

A and B are candidate names with runs in `docs/method_selection/data/<env>-<name>/runs/<env>/<name>/`
(the stage-D and stage-E entries of docs/method_selection.md). Per domain, over the 30 runs paired by
index (same seeds, same start states): the mean of B − A in episodes to solve (an unsolved run counts
as the budget + 1) with a 95 % bootstrap interval and the two-sided sign-flip p (10 000 draws each,
`random.Random(0)`, no multiple-comparison correction), the runs each solves, the runs whose files are
identical byte for byte, and the distinct runs of each (distinct sequences of (return, length) up to the
first solving episode, as docs/results/aggregate.py counts them).
"""
import csv
import random
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import targets as t  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "docs" / "method_selection" / "data"
DRAWS = 10_000


def run_files(env, name):
    files = sorted((DATA / f"{env}-{name}" / "runs" / env / name).glob("*.csv"), key=lambda p: int(p.stem))
    if len(files) != 30:
        sys.exit(f"{env}-{name}: {len(files)} runs, expected 30")
    return files


def distinct(files, threshold):
    sequences = set()
    for path in files:
        with open(path, newline="") as f:
            rows = [(float(r["return"]), float(r["length"])) for r in csv.DictReader(f)]
        end = next((i + 1 for i, (ret, _) in enumerate(rows) if ret >= threshold), len(rows))
        sequences.add(tuple(rows[:end]))
    return len(sequences)


def main(a, b):
    for env, threshold in t.SOLVED.items():
        fa, fb = run_files(env, a), run_files(env, b)
        ea = [t.episodes_to_solve(p, threshold) for p in fa]
        eb = [t.episodes_to_solve(p, threshold) for p in fb]
        diff = [y - x for (x, _), (y, _) in zip(ea, eb)]
        rng = random.Random(0)
        boots = sorted(statistics.fmean(rng.choice(diff) for _ in diff) for _ in range(DRAWS))
        observed = abs(statistics.fmean(diff))
        flips = sum(abs(statistics.fmean(d * rng.choice((-1, 1)) for d in diff)) >= observed - 1e-12
                    for _ in range(DRAWS))
        same = sum(x.read_bytes() == y.read_bytes() for x, y in zip(fa, fb))
        print(f"{env:13} B − A {statistics.fmean(diff):+.1f} [{boots[DRAWS // 40]:+.1f}, "
              f"{boots[DRAWS - DRAWS // 40 - 1]:+.1f}], sign-flip p {flips / DRAWS:.3f}, "
              f"solved {sum(s for _, s in ea)} vs {sum(s for _, s in eb)}, identical files {same}, "
              f"distinct {distinct(fa, threshold)} vs {distinct(fb, threshold)}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
