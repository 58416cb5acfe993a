"""bbk.GaussianProcess against scikit-learn's GaussianProcessRegressor (a test-only dependency).

Parameterisation: bbk standardises the targets (population std, as sklearn's ``normalize_y=True``)
and models ỹ = f + ε with f ~ GP(0, σ_f² k), ε ~ N(0, σ_n²) on that scale. In sklearn that is
``ConstantKernel(σ_f²) * RBF(ℓ)`` (or ``Matern(ℓ, nu=2.5)``) with ``alpha=σ_n²`` (alpha is added to
the training diagonal only, so sklearn's predictive std is that of f, as bbk's) and
``normalize_y=True``. bbk's squared exponential is parameterised by ρ = 1/ℓ².
"""

import math

import numpy as np
import pytest

import bbk

sklearn_gp = pytest.importorskip("sklearn.gaussian_process")
kernels = pytest.importorskip("sklearn.gaussian_process.kernels")


def data(n=30, d=2, seed=0, noise=0.1):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, size=(n, d))
    y = 40.0 * np.sin(1.5 * X[:, 0]) + 25.0 * np.cos(X[:, -1]) - 300.0
    return X, y + noise * 40.0 * rng.standard_normal(n)


def sk_kernel(name, length_scale, signal_variance, fixed=True):
    bounds = "fixed" if fixed else (1e-3, 1e3)
    ls_bounds = "fixed" if fixed else (1e-5, 1e5)
    if name == "se":
        base = kernels.RBF(length_scale, ls_bounds)
    else:
        base = kernels.Matern(length_scale, ls_bounds, nu=2.5)
    return kernels.ConstantKernel(signal_variance, bounds) * base


def sk_fixed(name, X, y, length_scale, signal_variance, noise_variance):
    gp = sklearn_gp.GaussianProcessRegressor(
        sk_kernel(name, length_scale, signal_variance),
        alpha=noise_variance,
        normalize_y=True,
        optimizer=None,
    )
    return gp.fit(X, y)


CASES = [
    # (kernel, length_scale, signal_variance, noise_variance)
    ("se", np.array([0.8, 1.7]), 1.3, 1e-2),
    ("se", 0.6, 0.7, 1e-6),
    ("matern52", np.array([1.2, 0.4]), 2.0, 1e-3),
    ("matern52", 1.0, 1.0, 1e-6),
]


@pytest.mark.parametrize("name, length_scale, signal_variance, noise_variance", CASES)
def test_matches_sklearn_with_fixed_hyperparameters(
    name, length_scale, signal_variance, noise_variance
):
    X, y = data()
    Xq = np.vstack([X[:5] + 1e-3, np.random.default_rng(1).uniform(-3, 3, size=(40, 2))])
    ours = bbk.GaussianProcess(
        name,
        length_scale=length_scale,
        signal_variance=signal_variance,
        noise_variance=noise_variance,
    ).fit(X, y)
    theirs = sk_fixed(name, X, y, length_scale, signal_variance, noise_variance)
    mean, var = ours.predict(Xq, return_var=True)
    sk_mean, sk_std = theirs.predict(Xq, return_std=True)
    # Both solve the same linear systems with Cholesky factors of C = σ_f²K + σ_n²I; the results
    # differ by rounding amplified by cond(C) <= 1 + n σ_f² / σ_n². Relative to the targets' scale
    # (std(y) ~ 30) the error bound is ~ cond(C) · 1e-16 (measured: at most 1.4e-12 for the mean,
    # 5e-14 for the variance, 5e-13 relative for the LML, against bounds of 1e-10 to 1e-7).
    cond = 1 + len(X) * signal_variance / noise_variance
    tol = max(1e-10, 50 * cond * 1e-16)
    scale = y.std()
    np.testing.assert_allclose(mean, sk_mean, rtol=0, atol=tol * scale)
    # Variances: same bound on scale² (compare variances, not std, whose sqrt magnifies rounding
    # near the training points where the variance is ~0).
    np.testing.assert_allclose(var, sk_std**2, rtol=0, atol=tol * scale**2)
    _, std = ours.predict(Xq, return_std=True)
    np.testing.assert_allclose(std, np.sqrt(var), rtol=1e-15)
    # The log marginal likelihood: an O(n) sum of terms each with the error above; ~1e-8 relative.
    assert ours.log_marginal_likelihood() == pytest.approx(
        theirs.log_marginal_likelihood_value_, rel=max(1e-10, tol), abs=1e-9
    )


def test_rho_is_inverse_squared_length_scale():
    X, y = data()
    by_rho = bbk.GaussianProcess("se", rho=np.array([4.0, 0.25])).fit(X, y)
    theirs = sk_fixed("se", X, y, np.array([0.5, 2.0]), 1.0, 1e-6)
    mean = by_rho.predict(X[:7] + 0.1)
    np.testing.assert_allclose(mean, theirs.predict(X[:7] + 0.1), rtol=0, atol=1e-6 * y.std())
    np.testing.assert_allclose(by_rho.length_scale, [0.5, 2.0], rtol=1e-14)
    np.testing.assert_allclose(by_rho.rho, [4.0, 0.25], rtol=1e-14)


def test_scalar_length_scale_is_shared_by_every_dimension():
    X, y = data(d=3)
    a = bbk.GaussianProcess("matern52", length_scale=0.9).fit(X, y)
    b = bbk.GaussianProcess("matern52", length_scale=[0.9, 0.9, 0.9]).fit(X, y)
    np.testing.assert_array_equal(a.predict(X + 0.05), b.predict(X + 0.05))
    assert a.length_scale.shape == (3,)


@pytest.mark.parametrize("name", ["se", "matern52"])
def test_ml2_improves_and_matches_sklearns_optimum(name):
    X, y = data(n=40, seed=3, noise=0.2)
    initial = bbk.GaussianProcess(name, length_scale=[3.0, 3.0], noise_variance=1e-4)
    lml0 = initial.fit(X, y).log_marginal_likelihood()
    ours = bbk.GaussianProcess(
        name, length_scale=[3.0, 3.0], noise_variance=1e-4, optimize=True, seed=5
    ).fit(X, y)
    lml = ours.log_marginal_likelihood()
    assert lml >= lml0
    # sklearn with the same search box: σ_f² in [1e-3, 1e3], ℓ in [1e-5, 1e5], σ_n² in [1e-8, 1]
    # (a WhiteKernel adds σ_n² to the training diagonal exactly as bbk's noise does).
    kernel = sk_kernel(name, [3.0, 3.0], 1.0, fixed=False) + kernels.WhiteKernel(1e-4, (1e-8, 1.0))
    theirs = sklearn_gp.GaussianProcessRegressor(
        kernel, normalize_y=True, n_restarts_optimizer=10, random_state=0
    ).fit(X, y)
    best = theirs.log_marginal_likelihood_value_
    # Nelder–Mead (bbk, stopping when the simplex values agree to 1e-8 relative) and L-BFGS-B
    # (sklearn) stop at slightly different points of the same optimum: measured 1.2e-7 and 1.4e-7
    # nats apart (|LML| ~ 20). 1e-5 nats is far below any difference between distinct local optima.
    assert lml == pytest.approx(best, abs=1e-5)
    # and bbk's reported likelihood is that of its own hyper-parameters:
    check = sk_fixed(name, X, y, ours.length_scale, ours.signal_variance, ours.noise_variance)
    assert lml == pytest.approx(check.log_marginal_likelihood_value_, rel=1e-9)
    # the hyper-parameters agree to the flatness of the optimum (a few per cent)
    k = theirs.kernel_
    np.testing.assert_allclose(ours.length_scale, k.k1.k2.length_scale, rtol=0.05)
    assert ours.signal_variance == pytest.approx(k.k1.k1.constant_value, rel=0.05)
    assert ours.noise_variance == pytest.approx(k.k2.noise_level, rel=0.05)


def test_ml2_is_reproducible_from_the_seed_and_fit_argument_overrides():
    X, y = data(n=25, seed=4)
    a = bbk.GaussianProcess("se", seed=11).fit(X, y, optimize=True)
    b = bbk.GaussianProcess("se", seed=11, optimize=True).fit(X, y)
    assert a.log_marginal_likelihood() == b.log_marginal_likelihood()
    np.testing.assert_array_equal(a.length_scale, b.length_scale)
    c = bbk.GaussianProcess("se", seed=11, optimize=True).fit(X, y, optimize=False)
    np.testing.assert_array_equal(c.length_scale, [1.0, 1.0])
    # Each fit starts again from the constructor's values.
    a.fit(X, y, optimize=False)
    np.testing.assert_array_equal(a.length_scale, [1.0, 1.0])


def test_optimize_noise_false_keeps_the_noise():
    X, y = data(n=25, seed=4)
    gp = bbk.GaussianProcess("se", noise_variance=0.05, optimize_noise=False, optimize=True)
    gp.fit(X, y)
    assert gp.noise_variance == pytest.approx(0.05, rel=1e-12)
    assert gp.length_scale[0] != 1.0


def test_properties_repr_and_docs():
    gp = bbk.GaussianProcess("squared_exponential", length_scale=0.5)
    assert gp.kernel == "se" and not gp.is_fitted and gp.n_samples == 0
    assert gp.length_scale == 0.5 and gp.rho == pytest.approx(4.0)
    assert gp.signal_variance == 1.0 and gp.noise_variance == 1e-6
    assert repr(gp).startswith("GaussianProcess(kernel='se', length_scale=0.5")
    X, y = data()
    assert gp.fit(X, y) is gp
    assert gp.is_fitted and gp.n_samples == 30 and "fitted on 30 points" in repr(gp)
    with pytest.raises(AttributeError):
        gp.signal_variance = 2.0
    assert "ML-II" in bbk.GaussianProcess.__doc__
    for method in ("fit", "predict", "log_marginal_likelihood"):
        assert getattr(bbk.GaussianProcess, method).__doc__


def test_constant_targets_and_one_point():
    X = np.array([[0.0], [1.0], [2.0]])
    gp = bbk.GaussianProcess().fit(X, [5.0, 5.0, 5.0])
    np.testing.assert_allclose(gp.predict([[0.5], [10.0]]), [5.0, 5.0], atol=1e-12)
    one = bbk.GaussianProcess().fit([[1.0, 2.0]], [3.0])
    mean, std = one.predict([[1.0, 2.0]], return_std=True)
    assert mean[0] == pytest.approx(3.0) and std[0] < 1e-2


def test_non_contiguous_and_other_dtypes_work():
    X, y = data()
    ref = bbk.GaussianProcess().fit(X, y).predict(X[:4])
    Xf = np.asfortranarray(X)
    wide = np.repeat(X, 2, axis=1)[:, ::2]
    assert not wide.flags.c_contiguous
    for Xa, ya in [(Xf, y), (wide, y[::-1][::-1]), (X.astype(np.float32).astype(np.float64), y)]:
        np.testing.assert_allclose(bbk.GaussianProcess().fit(Xa, ya).predict(X[:4]), ref)
    Xi = np.array([[0, 1], [1, 0], [2, 2]], dtype=np.int32)
    bbk.GaussianProcess().fit(Xi, np.array([1, 2, 3], dtype=np.int64)).predict(Xi.tolist())


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(kernel="linear"), ValueError, "known kernels are 'se'"),
        (dict(length_scale=-1.0), ValueError, "length_scale must be > 0"),
        (dict(length_scale=[1.0, 0.0]), ValueError, "length_scale must be > 0"),
        (dict(length_scale=math.nan), ValueError, "length_scale must be finite"),
        (dict(length_scale=[1.0, math.inf]), ValueError, "length_scale has a non-finite"),
        (dict(length_scale="big"), TypeError, "length_scale"),
        (dict(length_scale=[]), ValueError, "length_scale is empty"),
        (dict(rho=-2.0), ValueError, "rho must be > 0"),
        (dict(rho=1.0, length_scale=1.0), ValueError, "not both"),
        (dict(signal_variance=0.0), ValueError, "signal_variance must be > 0"),
        (dict(noise_variance=-1e-6), ValueError, "noise_variance must be > 0"),
        (dict(noise_variance=math.inf), ValueError, "noise_variance must be finite"),
        (dict(noise_variance_bounds=(1.0, 0.1)), ValueError, "noise_variance_bounds"),
        (dict(signal_variance_bounds=(0.0, 1.0)), ValueError, "signal_variance_bounds"),
        (dict(max_evaluations_per_start=0), ValueError, "max_evaluations_per_start"),
        (dict(n_restarts=-1), ValueError, "n_restarts"),
    ],
)
def test_bad_constructor_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        bbk.GaussianProcess(**kwargs)


def test_predict_and_likelihood_before_fit_raise():
    gp = bbk.GaussianProcess()
    with pytest.raises(RuntimeError, match="call fit"):
        gp.predict([[0.0]])
    with pytest.raises(RuntimeError, match="call fit"):
        gp.log_marginal_likelihood()


@pytest.mark.parametrize(
    "X, y, error, match",
    [
        (np.zeros((3,)), np.zeros(3), ValueError, "X: expected a 2-D array"),
        (np.zeros((0, 2)), np.zeros(0), ValueError, "X is empty"),
        (np.zeros((3, 0)), np.zeros(3), ValueError, "X is empty"),
        (np.zeros((3, 2)), np.zeros(4), ValueError, "one target per row"),
        (np.zeros((3, 2)), np.zeros((3, 1)), ValueError, "y: expected a 1-D array"),
        (np.zeros((3, 2)), np.array([0, math.nan, 0]), ValueError, "y has a non-finite"),
        (np.array([[0, 1], [math.inf, 0]]), np.zeros(2), ValueError, "X has a non-finite"),
        (np.array([["a", "b"]]), np.zeros(1), TypeError, "X"),
        (np.zeros((2, 2), dtype=complex), np.zeros(2), TypeError, "X"),
        (np.zeros((2, 2)), ["a", "b"], TypeError, "y"),
        (np.zeros((2, 2)), np.array([1e200, 0.0]), ValueError, "1e100"),
    ],
)
def test_bad_training_data(X, y, error, match):
    with pytest.raises(error, match=match):
        bbk.GaussianProcess().fit(X, y)


def test_length_scale_dimension_mismatch_and_bad_queries():
    X, y = data()
    with pytest.raises(ValueError, match="length_scale has 3 values but X has 2 columns"):
        bbk.GaussianProcess(length_scale=[1.0, 1.0, 1.0]).fit(X, y)
    gp = bbk.GaussianProcess().fit(X, y)
    with pytest.raises(ValueError, match="expected 2 columns"):
        gp.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="X: expected a 2-D array"):
        gp.predict(np.zeros(2))
    with pytest.raises(ValueError, match="X has a non-finite"):
        gp.predict([[0.0, math.nan]])
    with pytest.raises(ValueError, match="X is empty"):
        gp.predict(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="cannot both"):
        gp.predict(X, return_std=True, return_var=True)
    # A failed fit keeps the earlier model.
    with pytest.raises(ValueError):
        gp.fit(X, y[:-1])
    assert gp.n_samples == 30


def test_duplicate_inputs_with_tiny_noise_are_repaired_not_crashing():
    X = np.array([[0.0], [0.0], [1.0]])
    gp = bbk.GaussianProcess(noise_variance=1e-300).fit(X, [1.0, 1.0, 2.0])
    assert math.isfinite(gp.log_marginal_likelihood())


def test_fit_and_predict_release_the_gil():
    import threading
    import time

    X, y = data(n=300, seed=6)
    gp = bbk.GaussianProcess("se", optimize=True, n_restarts=0, max_evaluations_per_start=300)
    start = time.perf_counter()
    gp.fit(X, y)
    duration = time.perf_counter() - start
    assert duration > 0.1, "fit too fast to measure on this machine"

    worker = threading.Thread(target=lambda: (gp.fit(X, y), gp.predict(np.tile(X, (20, 1)))))
    # The first tick before start: a fit holding the GIL may run entirely inside `start()`.
    ticks = [time.perf_counter()]
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
    worker.join()
    ticks.append(time.perf_counter())
    # With the GIL held for the whole fit, this thread could not tick during it: one gap would be as
    # long as the fit. Released, the gaps are scheduling delays, far below half of it.
    gaps = np.diff(ticks)
    assert len(ticks) > 10 and gaps.max() < 0.5 * duration
