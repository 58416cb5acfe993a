#!/usr/bin/env python3
"""Scores candidates by the rule of docs/method_selection.md on the development domains (stdlib only).

    python3 benches/method_selection/score.py [--part PATTERN METHOD...]...

Each `--part` names an experiment directory with `{env}` in place of the domain (for example
`docs/results/data/{env}-paired`), and the methods after it are read from it: their 30 runs per domain
from `PATTERN/runs/<env>/<method>/`, and their wall times from `PATTERN/timings/`. The targets are those
of `targets.py`, from the rivals' runs in docs/results/data. Prints, for each candidate, the runs solved
and the median episodes to solve on every domain (an unsolved run counts as the budget + 1), whether it
meets the goal there (≥ 29 solved and a median ≤ the target), the score S (mean of median ÷ target), the
runs solved in total and the summed median wall time; ranked by the rule.
"""
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import targets as t  # noqa: E402

def candidate(pattern, method):
    """Per domain: (runs solved, median episodes to solve, median wall seconds)."""
    rows = {}
    for env, threshold in t.SOLVED.items():
        part = Path(pattern.format(env=env))
        runs = sorted((part / "runs" / env / method).glob("*.csv"), key=lambda p: int(p.stem))
        if len(runs) != 30:
            sys.exit(f"{part}/runs/{env}/{method}: {len(runs)} runs, expected 30")
        outcomes = [t.episodes_to_solve(p, threshold) for p in runs]
        times = [float(s.read_text()) for s in (part / "timings" / env / method).glob("*.seconds")]
        rows[env] = (sum(s for _, s in outcomes), statistics.median(e for e, _ in outcomes),
                     statistics.median(times) if times else float("nan"))
    return rows


def main(argv):
    candidates, pattern = [], None
    it = iter(argv)
    for arg in it:
        if arg == "--part":
            pattern = next(it, None)
        elif pattern is None:
            sys.exit(__doc__)
        else:
            candidates.append((method_label(arg), candidate(pattern, arg)))
    if not candidates:
        sys.exit(__doc__)
    target = {env: median for env, (median, _) in t.targets().items()}
    scored = []
    for name, rows in candidates:
        meets = sum(rows[e][0] >= 29 and rows[e][1] <= target[e] for e in t.SOLVED)
        score = statistics.fmean(rows[e][1] / target[e] for e in t.SOLVED)
        solved = sum(rows[e][0] for e in t.SOLVED)
        wall = sum(rows[e][2] for e in t.SOLVED)
        scored.append(((-meets, score, -solved, wall), name, rows, meets, score, solved, wall))
    scored.sort(key=lambda x: x[0])
    envs = list(t.SOLVED)
    print("| rank | candidate | " + " | ".join(f"{e} (target {target[e]:g})" for e in envs) +
          " | goal met on | S | runs solved | median s / run, summed |")
    print("| --: | --- | " + " | ".join("--:" for _ in envs) + " | --: | --: | --: | --: |")
    for rank, (_, name, rows, meets, score, solved, wall) in enumerate(scored, 1):
        cells = []
        for e in envs:
            s, m, _ = rows[e]
            mark = " ✓" if s >= 29 and m <= target[e] else ""
            cells.append(f"{s}/30, {m:g}{mark}")
        print(f"| {rank} | {name} | " + " | ".join(cells) + f" | {meets} | {score:.3f} | {solved} | {wall:.3g} |")


def method_label(method):
    return f"`{method}`"


if __name__ == "__main__":
    main(sys.argv[1:])
