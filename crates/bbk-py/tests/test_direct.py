"""bbk.direct_minimize against scipy.optimize.direct (scipy is a test-only dependency)."""

import math

import numpy as np
import pytest

import bbk

scipy_optimize = pytest.importorskip("scipy.optimize")


def branin(x):
    b, c, t = 5.1 / (4 * np.pi**2), 5 / np.pi, 1 / (8 * np.pi)
    return float((x[1] - b * x[0] ** 2 + c * x[0] - 6) ** 2 + 10 * (1 - t) * np.cos(x[0]) + 10)


def rosenbrock(x):
    return float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))


SHIFT = np.array([0.3, -0.7, 1.1])


def shifted_sphere(x):
    return float(np.sum((x - SHIFT) ** 2))


# (function, bounds, global minimum)
CASES = {
    "branin": (branin, [(-5.0, 10.0), (0.0, 15.0)], 0.397887357729738),
    "rosenbrock": (rosenbrock, [(-2.0, 2.0), (-1.0, 3.0)], 0.0),
    "shifted_sphere": (shifted_sphere, [(-2.0, 2.0)] * 3, 0.0),
}


class Recorder:
    """Wraps an objective and records every point and value it is called with."""

    def __init__(self, f):
        self.f, self.points, self.values = f, [], []

    def __call__(self, x):
        self.points.append(np.array(x, copy=True))
        value = self.f(x)
        self.values.append(value)
        return value


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("budget", [100, 500, 2000])
def test_direct_evaluates_scipys_points_in_scipys_order(name, budget):
    f, bounds, _ = CASES[name]
    ours, theirs = Recorder(f), Recorder(f)
    result = bbk.direct_minimize(ours, bounds, max_evaluations=budget, locally_biased=False)
    scipy_optimize.direct(theirs, bounds, maxfun=budget, maxiter=10**6, locally_biased=False)
    # Every evaluation is one Python call, and the budget is a hard cap (scipy's maxfun is not: it
    # finishes the iteration, so scipy may have evaluated more points).
    assert result.nfev == len(ours.points) <= budget
    assert len(theirs.points) >= result.nfev
    # The same points in the same order. The tolerance allows only rounding in the map from the unit
    # cube to the box (lo + c * (hi - lo) is computed in a different order): a few ulps of |x| <= 15.
    np.testing.assert_allclose(
        np.array(ours.points), np.array(theirs.points[: result.nfev]), rtol=0, atol=1e-13
    )
    # Hence the best value is the minimum of scipy's values over the same prefix, up to the rounding
    # of the points (relative 1e-12 on values of order 1).
    assert result.fun == pytest.approx(min(theirs.values[: result.nfev]), rel=1e-12, abs=1e-12)
    assert result.fun == pytest.approx(f(result.x), rel=1e-12, abs=1e-15)
    assert result.fun == ours.values[result.best_evaluation]


def test_direct_same_stop_as_scipy_when_a_tolerance_stops_both():
    # Rosenbrock with 2000 evaluations: both runs stop on len_tol before the budget.
    f, bounds, _ = CASES["rosenbrock"]
    ours = bbk.direct_minimize(f, bounds, max_evaluations=2000, locally_biased=False)
    theirs = scipy_optimize.direct(f, bounds, maxfun=2000, maxiter=10**6, locally_biased=False)
    assert theirs.status == 5
    assert (ours.nfev, ours.nit, ours.status, ours.success) == (
        theirs.nfev,
        theirs.nit,
        theirs.status,
        theirs.success,
    )
    assert ours.message == theirs.message
    assert ours.fun == pytest.approx(theirs.fun, rel=1e-12)
    np.testing.assert_allclose(ours.x, theirs.x, rtol=0, atol=1e-13)


def first_within(values, f_star, rtol=1e-4):
    for i, v in enumerate(values):
        error = (v - f_star) / abs(f_star) if f_star != 0 else v - f_star
        if error <= rtol:
            return i + 1
    return None


@pytest.mark.parametrize("name", sorted(CASES))
def test_direct_l_needs_at_most_scipys_evaluations(name):
    # The Rust DIRECT-L uses the textbook potentially-optimal test where scipy's has a quirk (see
    # bbk_core::direct), so the sequences differ; the crate claims it needs at most scipy's evaluations
    # to reach 0.01 % of the minimum. Both runs stop at that target.
    f, bounds, f_star = CASES[name]
    ours, theirs = Recorder(f), Recorder(f)
    result = bbk.direct_minimize(
        ours, bounds, max_evaluations=20000, locally_biased=True, f_min=f_star, len_tol=0.0,
        vol_tol=0.0,
    )
    scipy_optimize.direct(
        theirs, bounds, maxfun=20000, maxiter=10**6, locally_biased=True, f_min=f_star, len_tol=0.0,
        vol_tol=0.0,
    )
    n_ours, n_theirs = first_within(ours.values, f_star), first_within(theirs.values, f_star)
    assert n_theirs is not None and n_ours is not None
    if name == "branin":
        # One of the crate's nine test functions, where it claims (and its Rust test checks) <=.
        assert n_ours <= n_theirs
    else:
        # Not among them: on Rosenbrock ours needs 304 against scipy's 290 (measured with scipy
        # 1.17.1), so the claim does not extend; allow 10 % more than scipy.
        assert n_ours <= 1.1 * n_theirs
    assert result.status == 3 and result.success
    assert result.nfev == len(ours.values)


def test_variant_names():
    f, bounds, _ = CASES["branin"]
    a = bbk.direct_minimize(f, bounds, max_evaluations=300, variant="direct-l")
    b = bbk.direct_minimize(f, bounds, max_evaluations=300, locally_biased=True)
    c = bbk.direct_minimize(f, bounds, max_evaluations=300, variant="direct")
    d = bbk.direct_minimize(f, bounds, max_evaluations=300, variant="direct-textbook")
    default = bbk.direct_minimize(f, bounds, max_evaluations=300)  # DIRECT-L, as scipy's default
    assert (a.nfev, a.nit, a.fun) == (b.nfev, b.nit, b.fun) == (default.nfev, default.nit, default.fun)
    assert (a.nit, a.fun) != (c.nit, c.fun)
    assert d.fun <= 0.41
    with pytest.raises(ValueError, match="known variants"):
        bbk.direct_minimize(f, bounds, variant="nelder-mead")
    with pytest.raises(ValueError, match="contradicts"):
        bbk.direct_minimize(f, bounds, variant="direct", locally_biased=True)
    with pytest.raises(ValueError, match="contradicts"):
        bbk.direct_minimize(f, bounds, variant="direct-l", locally_biased=False)
    e = bbk.direct_minimize(f, bounds, max_evaluations=300, variant="direct", locally_biased=False)
    assert (e.nfev, e.nit, e.fun) == (c.nfev, c.nit, c.fun)


def test_max_iterations_and_args():
    calls = []

    def f(x, a, b):
        calls.append((a, b))
        return float(np.sum((x - a) ** 2)) + b

    result = bbk.direct_minimize(f, [(-1, 1)] * 2, args=(0.25, 3.0), max_iterations=3)
    assert result.nit == 3 and result.status == 2 and not result.success
    assert result.message == "Number of iterations is larger than maxiter=3"
    assert set(calls) == {(0.25, 3.0)} and len(calls) == result.nfev
    assert result.fun >= 3.0


class Boom(Exception):
    pass


def test_exception_from_f_propagates_unchanged_and_stops_calls():
    calls = []
    sentinel = Boom("from f")

    def f(x):
        calls.append(1)
        if len(calls) == 7:
            raise sentinel
        return float(np.sum(x**2))

    with pytest.raises(Boom) as info:
        bbk.direct_minimize(f, [(-1, 1)] * 3, max_evaluations=500)
    assert info.value is sentinel
    assert len(calls) == 7  # f is not called again after the exception


def test_keyboard_interrupt_propagates():
    def f(x):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        bbk.direct_minimize(f, [(-1, 1)])


@pytest.mark.parametrize("bad", [math.nan, -math.inf])
def test_nan_or_minus_inf_is_a_value_error_naming_the_evaluation(bad):
    calls = []

    def f(x):
        calls.append(1)
        return bad if len(calls) == 4 else float(np.sum(x**2))

    with pytest.raises(ValueError, match="at evaluation 3"):
        bbk.direct_minimize(f, [(-1, 1)] * 2)
    assert len(calls) == 4


@pytest.mark.parametrize("bad", ["1.0", None, [1.0, 2.0], 1j])
def test_non_number_is_a_type_error_naming_the_evaluation(bad):
    with pytest.raises(TypeError, match="at evaluation 0"):
        bbk.direct_minimize(lambda x: bad, [(-1, 1)])


def test_numpy_scalars_and_ints_are_accepted_and_inf_is_infeasible():
    r = bbk.direct_minimize(lambda x: np.float32(np.sum(x**2)), [(-1, 2)], max_evaluations=50)
    assert abs(r.x[0]) < 0.1
    r = bbk.direct_minimize(lambda x: int(round(10 * abs(x[0] - 0.5))), [(0, 1)], max_evaluations=50)
    assert r.fun == 0
    # +inf marks an infeasible point: never the result while a feasible one exists.
    r = bbk.direct_minimize(
        lambda x: math.inf if x[0] < 0.6 else float(x[0]), [(0, 1)], max_evaluations=100
    )
    assert 0.6 <= r.x[0] < 0.7 and math.isfinite(r.fun)


@pytest.mark.parametrize(
    "bounds, error, match",
    [
        ([(1.0, 1.0)], ValueError, "lo = 1 ≥ hi = 1"),
        ([(0.0, 1.0), (2.0, -1.0)], ValueError, "row 1"),
        ([(0.0, math.nan)], ValueError, "non-finite"),
        ([(0.0, math.inf)], ValueError, "non-finite"),
        ([0.0, 1.0], ValueError, "2-D"),
        ([(0.0, 1.0, 2.0)], ValueError, "2 columns"),
        (np.zeros((0, 2)), ValueError, "empty"),
        ([("a", "b")], TypeError, "bounds"),
        ("nonsense", TypeError, "bounds"),
    ],
)
def test_bad_bounds(bounds, error, match):
    with pytest.raises(error, match=match):
        bbk.direct_minimize(lambda x: 0.0, bounds)


def test_non_contiguous_bounds_work():
    b = np.asfortranarray(np.array([[-5.0, 10.0], [0.0, 15.0]]))
    wide = np.array([[-5.0, 99.0, 10.0], [0.0, 99.0, 15.0]])[:, ::2]
    assert not wide.flags.c_contiguous
    r1 = bbk.direct_minimize(branin, b, max_evaluations=200)
    r2 = bbk.direct_minimize(branin, wide, max_evaluations=200)
    r3 = bbk.direct_minimize(branin, [(-5, 10), (0, 15)], max_evaluations=200)
    assert r1.fun == r2.fun == r3.fun
    np.testing.assert_array_equal(r1.x, r3.x)


def test_bad_options():
    f = lambda x: 0.0  # noqa: E731
    with pytest.raises(TypeError, match="callable"):
        bbk.direct_minimize(3, [(0, 1)])
    with pytest.raises(ValueError, match="max_evaluations"):
        bbk.direct_minimize(f, [(0, 1)], max_evaluations=0)
    with pytest.raises(ValueError, match="max_iterations"):
        bbk.direct_minimize(f, [(0, 1)], max_iterations=0)
    # A negative count is a ValueError naming it (not an OverflowError).
    with pytest.raises(ValueError, match="max_evaluations"):
        bbk.direct_minimize(f, [(0, 1)], max_evaluations=-1)
    with pytest.raises(ValueError, match="eps"):
        bbk.direct_minimize(f, [(0, 1)], eps=math.nan)
    with pytest.raises(ValueError, match="eps"):
        bbk.direct_minimize(f, [(0, 1)], eps=-1.0)
    with pytest.raises(ValueError, match="f_min"):
        bbk.direct_minimize(f, [(0, 1)], f_min=math.inf)
    with pytest.raises(ValueError, match="vol_tol"):
        bbk.direct_minimize(f, [(0, 1)], vol_tol=2.0)
    with pytest.raises(ValueError, match="len_tol"):
        bbk.direct_minimize(f, [(0, 1)], len_tol=-0.1)
    with pytest.raises(ValueError, match="f_min_rtol"):
        bbk.direct_minimize(f, [(0, 1)], f_min_rtol=math.nan)


def test_result_object():
    r = bbk.direct_minimize(shifted_sphere, [(-2, 2)] * 3, max_evaluations=100)
    assert isinstance(r, bbk.DirectResult)
    assert r.x.shape == (3,) and r.x.dtype == np.float64
    r.x[0] = 1e9  # a fresh array on each access: the result is not changed
    assert r.x[0] != 1e9
    assert r.status == 1 and not r.success and "maxfun=100" in r.message
    assert "DirectResult(" in repr(r)
    with pytest.raises(AttributeError):
        r.fun = 0.0
    assert bbk.direct_minimize.__doc__ and "DIRECT-L" in bbk.direct_minimize.__doc__


def test_exception_on_the_first_evaluation():
    def f(x):
        raise ZeroDivisionError("first")

    with pytest.raises(ZeroDivisionError, match="first"):
        bbk.direct_minimize(f, [(-1, 1)] * 2, locally_biased=True)


def test_tiny_budgets_are_hard_caps():
    for budget in (1, 2, 3, 4, 7):
        calls = Recorder(shifted_sphere)
        r = bbk.direct_minimize(calls, [(-2, 2)] * 3, max_evaluations=budget)
        assert r.nfev == len(calls.values) <= budget and r.status == 1
        assert r.fun == min(calls.values)


def test_scipy_bounds_object_is_accepted():
    f, bounds, _ = CASES["branin"]
    lo, hi = np.array(bounds).T
    a = bbk.direct_minimize(f, scipy_optimize.Bounds(lo, hi), max_evaluations=300)
    b = bbk.direct_minimize(f, bounds, max_evaluations=300)
    assert (a.nfev, a.fun) == (b.nfev, b.fun)
    with pytest.raises(ValueError, match="bounds"):
        bbk.direct_minimize(f, scipy_optimize.Bounds([0.0, 1.0], [1.0, 0.5]))
