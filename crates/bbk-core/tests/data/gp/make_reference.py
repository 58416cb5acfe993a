"""Reference values for bbk-core's Gaussian process, computed with scikit-learn.

Run from the repository root:

    python3 crates/bbk-core/tests/data/gp/make_reference.py

It writes reference.json beside this script. The test crates/bbk-core/tests/gp_reference.rs replays it.

Mapping between the two parameterisations:
- bbk's SquaredExponential precision rho_d = 1 / length_scale_d**2 of sklearn's RBF;
- bbk's Matern52 length scales are sklearn's Matern(nu=2.5) length scales;
- bbk's signal_variance is sklearn's ConstantKernel constant_value;
- bbk's noise_variance (on the standardised scale) is sklearn's `alpha` for fixed-noise cases and its
  WhiteKernel noise_level for fitted cases (WhiteKernel would add noise to predictions too, so the
  fitted case compares hyper-parameters and likelihood, and predictions of the latent function are
  made with alpha = the fitted noise);
- bbk standardises targets with the population standard deviation, as sklearn's normalize_y=True does.
"""

import json
import pathlib

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel

rng = np.random.default_rng(20261213)


def returns_like(x):
    # Targets on the scale of episode returns (-500 .. +1100), so standardisation matters.
    return 800.0 * np.sin(1.3 * x[:, 0]) * np.cos(0.7 * x[:, -1]) + 300.0 + 50.0 * x[:, 0]


def base_kernel(kernel_name, scales):
    """sklearn's counterpart of bbk's SE with precisions `scales`, or of its Matern52."""
    if kernel_name == "se":
        return RBF(length_scale=1.0 / np.sqrt(np.asarray(scales)))
    return Matern(length_scale=np.asarray(scales), nu=2.5)


def fixed_case(name, kernel_name, scales, signal, noise, n, m, dim):
    x = rng.uniform(-2.0, 2.0, size=(n, dim))
    y = returns_like(x)
    q = rng.uniform(-3.0, 3.0, size=(m, dim))
    base = base_kernel(kernel_name, scales)
    gp = GaussianProcessRegressor(ConstantKernel(signal) * base, alpha=noise, normalize_y=True, optimizer=None)
    gp.fit(x, y)
    mean, std = gp.predict(q, return_std=True)
    return {
        "name": name,
        "kernel": kernel_name,
        "scales": list(scales),
        "signal_variance": signal,
        "noise_variance": noise,
        "x": x.tolist(),
        "y": y.tolist(),
        "query": q.tolist(),
        "mean": mean.tolist(),
        "std": std.tolist(),
        "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
    }


def fitted_case(name, n, m, dim, restarts):
    x = rng.uniform(-2.0, 2.0, size=(n, dim))
    y = returns_like(x) + rng.normal(0.0, 20.0, size=n)
    q = rng.uniform(-2.0, 2.0, size=(m, dim))
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(dim), (1e-5, 1e5)) + WhiteKernel(1e-6, (1e-8, 1.0))
    gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=restarts, random_state=0)
    gp.fit(x, y)
    k = gp.kernel_
    signal = float(k.k1.k1.constant_value)
    length = np.atleast_1d(k.k1.k2.length_scale)
    noise = float(k.k2.noise_level)
    # Latent predictions at the fitted hyper-parameters (noise as alpha, so it is not added to the variance).
    latent = GaussianProcessRegressor(
        ConstantKernel(signal) * RBF(length), alpha=noise, normalize_y=True, optimizer=None
    ).fit(x, y)
    mean, std = latent.predict(q, return_std=True)
    return {
        "name": name,
        "kernel": "se",
        "restarts": restarts,
        "x": x.tolist(),
        "y": y.tolist(),
        "query": q.tolist(),
        "fitted_scales": (1.0 / length**2).tolist(),
        "fitted_signal_variance": signal,
        "fitted_noise_variance": noise,
        "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
        "mean": mean.tolist(),
        "std": std.tolist(),
    }


def gradient_case(name, kernel_name, scales, signal, noise, n, dim, seed):
    """sklearn's log marginal likelihood and its gradient in log space (eval_gradient=True) for
    C * base + White, at given hyper-parameters, on normalised targets. sklearn's theta is
    log(constant), log(length scales), log(noise level); bbk's SE uses precisions rho = 1/length**2,
    so d/dlog(rho) = -1/2 d/dlog(length)."""
    local = np.random.default_rng(seed)
    x = local.uniform(-2.0, 2.0, size=(n, dim))
    y = returns_like(x) + local.normal(0.0, 30.0, size=n)
    kernel = ConstantKernel(signal) * base_kernel(kernel_name, scales) + WhiteKernel(noise)
    gp = GaussianProcessRegressor(kernel, normalize_y=True, optimizer=None).fit(x, y)
    value, gradient = gp.log_marginal_likelihood(gp.kernel_.theta, eval_gradient=True)
    return {
        "name": name,
        "kernel": kernel_name,
        "scales": list(scales),
        "signal_variance": signal,
        "noise_variance": noise,
        "x": x.tolist(),
        "y": y.tolist(),
        "theta_names": [h.name for h in gp.kernel_.hyperparameters],
        "log_marginal_likelihood": float(value),
        "gradient": gradient.tolist(),
    }


cases = {
    "generator": "crates/bbk-core/tests/data/gp/make_reference.py",
    "sklearn_version": sklearn.__version__,
    "numpy_version": np.__version__,
    "fixed": [
        fixed_case("se_2d", "se", [2.0, 0.5], 1.7, 1e-3, 15, 10, 2),
        fixed_case("se_4d_tiny_noise", "se", [0.8, 1.5, 0.3, 2.5], 0.9, 1e-8, 40, 25, 4),
        fixed_case("matern52_3d", "matern52", [0.6, 1.2, 2.0], 2.3, 1e-4, 25, 12, 3),
    ],
    "fitted": [fitted_case("se_2d_fitted", 30, 10, 2, 20)],
    # Each with its own generator, so that adding them left the cases above unchanged.
    "gradients": [
        gradient_case("se_3d_gradient", "se", [2.0, 0.5, 0.1], 1.7, 1e-2, 25, 3, 1),
        gradient_case("matern52_2d_gradient", "matern52", [0.6, 1.5], 0.8, 3e-3, 30, 2, 2),
        gradient_case("se_5d_small_noise", "se", [0.3, 1.0, 3.0, 0.2, 1.2], 2.5, 1e-5, 60, 5, 3),
    ],
}
out = pathlib.Path(__file__).with_name("reference.json")
out.write_text(json.dumps(cases, indent=1))
print(f"wrote {out}")
