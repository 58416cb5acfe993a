"""Seconds per Bayesian-optimisation step, BoTorch's standard loop and bbk side by side, in one process.

    pip install -r benches/peers/requirements.txt     # BoTorch (and torch) pinned
    pip install ./crates/bbk-py                       # the wheel
    python3 benches/peers/botorch_step.py [--n 50,200,500] [--steps 3] [--threads 2]

The problem: d = 5, θ in the unit cube, n points drawn uniformly (numpy seed 0) of a smooth function
(a sum of sines, the same for both). One *step* is what a loop does per episode: tell the last point,
then ask for the next one.

- BoTorch 0.18.1, as its tutorials write the loop: a fresh `SingleTaskGP` on the n points (its default
  kernel, which in 0.18.1 is an RBF ARD kernel with dimension-scaled log-normal length-scale priors, not
  Matérn 5/2; `Standardize` outcome transform), `fit_gpytorch_mll`, `LogExpectedImprovement`,
  `optimize_acqf(q=1, num_restarts=10, raw_samples=512)`.
- bbk: `bbk.BayesOpt(kernel="se", rho="fit")` (SE-ARD) and `kernel="matern", length_scale="fit"`
  (Matérn 5/2 ARD), every hyper-parameter fitted by ML-II, log-EI maximised by DIRECT-L with 2000
  evaluations, under each refit policy given by --refit (the default's text first). The n points are
  told as unasked evaluations, then one step is taken untimed (the first refit of a search runs every
  start whatever the policy), then --steps steps are timed.
- bbk's behaviour kernel (`bbk.BayesOpt(Policy.logistic(5), [(-2, 2)] * 5)`, its defaults, which have
  changed with bbk's default: on 2026-12-22 the paper's estimator and α = 1, since 2026-12-24
  `preset="model-free"`, the exact-KL estimator with α = 1 / median divergence, the trust region and
  DIRECT spending its budget; the variances refitted before every ask; no model, as an ask/tell
  optimiser is given no feature map), with `--behavior-steps` T (default 500,
  the time limit of mountain car and acrobot) stored steps per evaluated θ, the problem of
  `benches/bo_iteration.rs`: features a bias and four uniform in [−1, 1], actions drawn from π_θ, the
  value the sum of sines at (θ + 2) / 4. The kernel's cost grows with n·T stored steps, which BoTorch's
  does not have; its step is timed as the others.

Prints one table row per n and method: the median seconds per step and BoTorch's median divided by it
(the speed-up). A ratio is measured in one run on one machine; run nothing else meanwhile.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np

D = 5


def objective(x: np.ndarray) -> np.ndarray:
    """A smooth function on the unit cube with one broad optimum (rows of x are points)."""
    x = np.atleast_2d(x)
    return np.sum(np.sin(3.0 * x + np.arange(D)) * (1.0 + 0.1 * np.arange(D)), axis=1)


def botorch_steps(x: np.ndarray, y: np.ndarray, steps: int) -> list[float]:
    import torch
    from botorch.acquisition import LogExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood

    train_x = torch.tensor(x, dtype=torch.float64)
    train_y = torch.tensor(y, dtype=torch.float64).unsqueeze(-1)
    bounds = torch.stack([torch.zeros(D), torch.ones(D)]).to(torch.float64)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        model = SingleTaskGP(train_x, train_y, outcome_transform=Standardize(m=1))
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        acquisition = LogExpectedImprovement(model, best_f=train_y.max())
        candidate, _ = optimize_acqf(acquisition, bounds=bounds, q=1, num_restarts=10, raw_samples=512)
        value = torch.tensor(objective(candidate.numpy()), dtype=torch.float64).unsqueeze(-1)
        train_x = torch.cat([train_x, candidate])
        train_y = torch.cat([train_y, value])
        times.append(time.perf_counter() - start)
    return times


def bbk_steps(x: np.ndarray, y: np.ndarray, steps: int, kernel: str, refit: str | None) -> list[float]:
    import bbk

    scales = {"rho": "fit"} if kernel == "se" else {"length_scale": "fit"}
    bo = bbk.BayesOpt(None, [(0.0, 1.0)] * D, kernel=kernel, seed=0, refit=refit, **scales)
    for theta, value in zip(x, y):
        bo.tell(theta, float(value))
    theta = bo.ask()  # the search's first refit, untimed
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        bo.tell(theta, float(objective(theta)[0]))
        theta = bo.ask()
        times.append(time.perf_counter() - start)
    return times


def behavior_episode(theta: np.ndarray, steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One synthetic episode of the logistic policy θ: features (steps × D) and actions drawn from π_θ."""
    features = np.hstack([np.ones((steps, 1)), rng.uniform(-1.0, 1.0, size=(steps, D - 1))])
    probability = 1.0 / (1.0 + np.exp(-features @ theta))
    actions = (rng.uniform(size=steps) < probability).astype(np.int64)
    return features, actions


def behavior_steps(n: int, steps: int, episode_steps: int) -> list[float]:
    import bbk

    rng = np.random.default_rng(1)
    bo = bbk.BayesOpt(bbk.Policy.logistic(D), [(-2.0, 2.0)] * D, seed=0)

    def tell(theta: np.ndarray) -> None:
        features, actions = behavior_episode(theta, episode_steps, rng)
        bo.tell(theta, float(objective((theta + 2.0) / 4.0)[0]), features=features, actions=actions)

    for theta in rng.uniform(-2.0, 2.0, size=(n, D)):
        tell(theta)
    theta = bo.ask()  # untimed, as for the other kernels
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        tell(theta)
        theta = bo.ask()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="50,200,500")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (bbk uses rayon's default)")
    parser.add_argument(
        "--refit",
        action="append",
        help="bbk refit policies to time (bbk-cli run --refit syntax); default: the default and "
        "'fresh-every=10,method=gradient'",
    )
    parser.add_argument("--skip-botorch", action="store_true")
    parser.add_argument(
        "--behavior-steps",
        type=int,
        default=500,
        help="stored steps per θ for the behaviour kernel's step (0: skip it)",
    )
    args = parser.parse_args()
    refits = args.refit or [None, "fresh-every=10,method=gradient"]
    warnings.filterwarnings("ignore")
    if not args.skip_botorch:
        import torch

        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print("| n | method | s per step (median) | BoTorch ÷ this |")
    print("| --: | --- | --: | --: |")
    for n in (int(v) for v in args.n.split(",")):
        x = rng.uniform(size=(n, D))
        y = objective(x)
        reference = None
        if not args.skip_botorch:
            reference = statistics.median(botorch_steps(x, y, args.steps))
            print(f"| {n} | BoTorch (SingleTaskGP, RBF ARD, its default) | {reference:.3f} | 1 |", flush=True)
        for kernel in ("se", "matern"):
            for refit in refits:
                seconds = statistics.median(bbk_steps(x, y, args.steps, kernel, refit))
                ratio = f"{reference / seconds:.1f}" if reference else "–"
                label = f"bbk {kernel}-ARD fitted, refit {refit or 'default'}"
                print(f"| {n} | {label} | {seconds:.3f} | {ratio} |", flush=True)
        if args.behavior_steps > 0:
            seconds = statistics.median(behavior_steps(n, args.steps, args.behavior_steps))
            ratio = f"{reference / seconds:.1f}" if reference else "–"
            label = f"bbk behaviour kernel (α = 1, T = {args.behavior_steps}), default refit"
            print(f"| {n} | {label} | {seconds:.3f} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
