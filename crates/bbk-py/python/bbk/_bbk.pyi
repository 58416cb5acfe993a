"""Type stubs of the native module ``bbk._bbk`` (checked by ``python -m mypy.stubtest bbk._bbk``)."""

from typing import Any, final

import numpy as np
import numpy.typing as npt

__version__: str

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

class NumericalError(RuntimeError): ...

# ---- policies -------------------------------------------------------------------------------------

@final
class Policy:
    @staticmethod
    def logistic(features: int) -> Policy: ...
    @staticmethod
    def softmax(actions: int, features: int) -> Policy: ...
    @staticmethod
    def factored_logistic(choices: int, features: int) -> Policy: ...
    @property
    def kind(self) -> str: ...
    @property
    def num_features(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def num_parameters(self) -> int: ...
    def probabilities(self, theta: ArrayLike, x: ArrayLike) -> FloatArray: ...
    def act(self, theta: ArrayLike, x: ArrayLike, rng: Any | None = None) -> int: ...
    def log_prob(self, theta: ArrayLike, features: ArrayLike, actions: ArrayLike) -> FloatArray: ...
    def __eq__(self, other: object) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

# ---- environments (part 1) ------------------------------------------------------------------------

# ---- Gaussian process and DIRECT (part 2) ---------------------------------------------------------

from collections.abc import Callable
from typing import Literal, overload

@final
class GaussianProcess:
    def __new__(
        cls,
        kernel: str = "se",
        *,
        length_scale: float | ArrayLike | None = None,
        rho: float | ArrayLike | None = None,
        signal_variance: float = 1.0,
        noise_variance: float = 1e-6,
        optimize: bool = False,
        optimize_noise: bool = True,
        signal_variance_bounds: tuple[float, float] | None = None,
        noise_variance_bounds: tuple[float, float] | None = None,
        n_restarts: int = 4,
        max_evaluations_per_start: int = 500,
        seed: int = 0,
    ) -> GaussianProcess: ...
    def fit(self, X: ArrayLike, y: ArrayLike, optimize: bool | None = None) -> GaussianProcess: ...
    @overload
    def predict(
        self, X: ArrayLike, return_std: Literal[False] = False, return_var: Literal[False] = False
    ) -> FloatArray: ...
    @overload
    def predict(
        self, X: ArrayLike, return_std: Literal[True], return_var: Literal[False] = False
    ) -> tuple[FloatArray, FloatArray]: ...
    @overload
    def predict(
        self, X: ArrayLike, return_std: bool = False, *, return_var: Literal[True]
    ) -> tuple[FloatArray, FloatArray]: ...
    def log_marginal_likelihood(self) -> float: ...
    @property
    def kernel(self) -> str: ...
    @property
    def is_fitted(self) -> bool: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def length_scale(self) -> FloatArray | float: ...
    @property
    def rho(self) -> FloatArray | float: ...
    @property
    def signal_variance(self) -> float: ...
    @property
    def noise_variance(self) -> float: ...

@final
class DirectResult:
    @property
    def x(self) -> FloatArray: ...
    @property
    def fun(self) -> float: ...
    @property
    def nfev(self) -> int: ...
    @property
    def nit(self) -> int: ...
    @property
    def status(self) -> int: ...
    @property
    def success(self) -> bool: ...
    @property
    def message(self) -> str: ...
    @property
    def best_evaluation(self) -> int: ...

def direct_minimize(
    f: Callable[..., float],
    bounds: ArrayLike | Any,  # or a scipy.optimize.Bounds
    *,
    args: tuple[Any, ...] | None = None,
    max_evaluations: int = 2000,
    max_iterations: int | None = None,
    locally_biased: bool = False,
    variant: str | None = None,
    eps: float = 1e-4,
    f_min: float | None = None,
    f_min_rtol: float = 1e-4,
    vol_tol: float = 1e-16,
    len_tol: float = 1e-6,
) -> DirectResult: ...

# ---- Bayesian optimisation (part 3) ---------------------------------------------------------------
