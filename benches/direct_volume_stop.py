#!/usr/bin/env python3
"""How many evaluations DIRECT-L spends of a budget of 2000 under scipy's default volume tolerance
(vol_tol = 1e-16 of the box's volume), by dimension: the evidence behind docs/method.md's note on the
acquisition maximiser's stopping rule. Needs the wheel (`pip install ./crates/bbk-py`) and numpy.

    python3 benches/direct_volume_stop.py

Each line: the dimension, then (evaluations, why it stopped) for 5 random objectives, negated sums of
6 Gaussian bumps of width² 0.3 on [-1, 1]^d (an acquisition-like multimodal surface), seed 0; then the
same with vol_tol = 0, where only the budget (or the length tolerance) ends it.
"""
import numpy as np

import bbk


def main() -> None:
    for vol_tol in (1e-16, 0.0):
        print(f"vol_tol = {vol_tol:g}")
        rng = np.random.default_rng(0)
        for d in (4, 5, 6, 8, 14, 21):
            outcomes = []
            for _ in range(5):
                centres = rng.uniform(-1, 1, (6, d))
                weights = rng.uniform(0.5, 1, 6)

                def f(x: np.ndarray) -> float:
                    return -float(np.sum(weights * np.exp(-np.sum((x - centres) ** 2, axis=1) / 0.3)))

                r = bbk.direct_minimize(f, [(-1, 1)] * d, max_evaluations=2000, variant="direct-l",
                                        vol_tol=vol_tol)
                outcomes.append((int(r.nfev), "volume" if "volume" in r.message else r.message.split()[0].lower()))
            print(f"  d = {d:2}: {outcomes}")


if __name__ == "__main__":
    main()
