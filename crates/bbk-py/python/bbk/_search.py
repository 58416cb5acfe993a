"""``bbk.policy_search``: Algorithm 1 of Wilson, Fern & Tadepalli (2011) over any Gymnasium-style
environment, including one written in Python."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np
import numpy.typing as npt

from ._bbk import BayesOpt, Policy, episode_seed

#: Observation bounds at or beyond this magnitude count as unbounded (Gymnasium writes ``inf`` or the
#: float32 maximum) and leave the coordinate unscaled; the value of ``bbk_envs::search::UNBOUNDED``.
UNBOUNDED = 1e6

#: Half-width of the default parameter box, ``[-5, 5]`` per weight (``bbk_envs::domains``).
DEFAULT_PARAMETER_BOUND = 5.0


class GymEnv(Protocol):
    """What ``policy_search`` needs of an environment: Gymnasium's ``reset`` and ``step``."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]: ...

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]: ...


class ObservationFeatures:
    """The default policy features of a Box observation space, as ``bbk-cli run`` uses for the
    Gymnasium environments: each coordinate mapped from its interval to [-1, 1] when the interval is
    bounded (below ``UNBOUNDED``), used as it is otherwise, then a constant 1 (the bias).

    ``ObservationFeatures(env.observation_space)(obs)`` is a float64 array of length ``dim + 1``.
    """

    def __init__(self, observation_space: Any) -> None:
        low = np.asarray(getattr(observation_space, "low", None), dtype=np.float64)
        high = np.asarray(getattr(observation_space, "high", None), dtype=np.float64)
        if low.ndim != 1 or high.shape != low.shape or low.size == 0:
            raise ValueError(
                "observation_space: expected a Box with 1-D low and high of equal length; "
                "pass features=callable for other observation spaces"
            )
        bounded = (np.abs(low) < UNBOUNDED) & (np.abs(high) < UNBOUNDED) & (high > low)
        # Unbounded coordinates (±inf) make NaNs here that np.where discards.
        with np.errstate(invalid="ignore", over="ignore"):
            self.centre = np.where(bounded, 0.5 * (low + high), 0.0)
            self.half_width = np.where(bounded, 0.5 * (high - low), 1.0)
        self.dim = low.size + 1

    def __call__(self, observation: npt.ArrayLike) -> npt.NDArray[np.float64]:
        x = np.asarray(observation, dtype=np.float64).reshape(-1)
        if x.size != self.dim - 1:
            raise ValueError(f"observation: expected {self.dim - 1} values, got {x.size}")
        out = np.empty(self.dim)
        out[:-1] = (x - self.centre) / self.half_width
        out[-1] = 1.0
        return out


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode of ``policy_search``, handed to the callback."""

    #: 1-based episode number.
    episode: int
    theta: npt.NDArray[np.float64]
    episode_return: float
    length: int
    terminated: bool
    truncated: bool
    #: The best return so far, this episode included.
    best_return: float


@dataclass
class SearchResult:
    """What ``policy_search`` found."""

    best_theta: npt.NDArray[np.float64]
    best_return: float
    #: 1-based episode at which ``best_return`` was first reached.
    best_episode: int
    #: The return of every episode, in order (resumed ones included).
    returns: npt.NDArray[np.float64]
    optimizer: BayesOpt
    records: list[EpisodeRecord] = field(default_factory=list)


_KERNEL_ALIASES = {"behaviour": "behavior", "squared_exponential": "se", "matern52": "matern"}


def _discrete_actions(env: Any) -> int:
    n = getattr(getattr(env, "action_space", None), "n", None)
    if n is None:
        raise ValueError(
            "env.action_space: expected a Discrete space (with .n); pass policy= explicitly"
        )
    return int(n)


def policy_search(
    env: GymEnv,
    policy: Policy | None = None,
    *,
    episodes: int = 30,
    kernel: str = "behavior",
    seed: int = 0,
    features: Callable[[Any], npt.ArrayLike] | None = None,
    bounds: npt.ArrayLike | None = None,
    callback: Callable[[EpisodeRecord], bool | None] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    **options: Any,
) -> SearchResult:
    """Searches policy parameters θ by Bayesian optimisation, one episode per θ.

    Each episode: ask the optimiser for θ, reset ``env`` with ``seed=bbk.episode_seed(seed, i)`` (i from
    0), run the deterministic policy (the most probable action in every state, as in the paper) until
    ``terminated`` or ``truncated``, and tell the optimiser the return and the trajectory.

    Args:
        env: any environment with Gymnasium's ``reset(seed=...)`` and ``step(action)`` (Gymnasium's own,
            ``bbk.envs.make(...)``, or a Python class of yours). Its time limit ends the episodes.
        policy: the policy family; default logistic for two actions, softmax for more, over
            ``features``.
        episodes: number of episodes (= evaluated policies).
        kernel: "behavior" (default), "se" or "matern"; further ``BayesOpt`` settings (``alpha``,
            ``estimator``, ``rho``, ``length_scale``, ``initial_points``, ``direct``,
            ``direct_budget``, ``max_jitter``) go in ``options``.
        seed: all randomness flows from it (the optimiser and the episode resets).
        features: observation -> 1-D policy features; default ``ObservationFeatures`` of
            ``env.observation_space``.
        bounds: the parameter box, shape (num_parameters, 2); default [-5, 5] per parameter.
        callback: called with an ``EpisodeRecord`` after every episode; returning ``False`` stops the
            search after that episode.
        checkpoint: a file path. The optimiser is saved there (atomically) after every episode, and a
            search started with an existing checkpoint resumes from it, so an interrupted experiment
            loses no evaluated episode.

    Returns:
        a ``SearchResult`` with the best θ and return, every episode's return and the optimiser.

    With a bbk environment's Gymnasium twin (``gymnasium.make("CartPole-v1")``) and the default
    settings this is the search ``bbk-cli run --env CartPole-v1`` does, episode for episode.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if callback is not None and not callable(callback):
        raise TypeError("callback must be callable")
    featurize: Callable[[Any], npt.ArrayLike]
    if features is None:
        featurize = ObservationFeatures(getattr(env, "observation_space", None))
    elif callable(features):
        featurize = features
    else:
        raise TypeError("features must be a callable observation -> feature vector")

    if checkpoint is not None and os.path.exists(checkpoint):
        optimizer = BayesOpt.load(checkpoint)
        if policy is not None and optimizer.policy != policy:
            raise ValueError(
                f"checkpoint {os.fspath(checkpoint)!r} holds a search over {optimizer.policy!r}, not {policy!r}"
            )
        if optimizer.kernel != _KERNEL_ALIASES.get(kernel, kernel) or optimizer.seed != seed:
            raise ValueError(
                f"checkpoint {os.fspath(checkpoint)!r} holds a search with kernel={optimizer.kernel!r}, "
                f"seed={optimizer.seed}; asked for kernel={kernel!r}, seed={seed}"
            )
        policy = optimizer.policy
    else:
        if policy is None:
            if isinstance(featurize, ObservationFeatures):
                k = featurize.dim
            else:
                observation, _ = env.reset(seed=int(episode_seed(seed, 0)))
                k = np.asarray(featurize(observation)).size
            actions = _discrete_actions(env)
            policy = Policy.logistic(k) if actions == 2 else Policy.softmax(actions, k)
        if bounds is None:
            bounds = [(-DEFAULT_PARAMETER_BOUND, DEFAULT_PARAMETER_BOUND)] * policy.num_parameters
        optimizer = BayesOpt(policy, bounds, kernel=kernel, seed=seed, **options)

    returns = [float(v) for v in optimizer.values]
    records: list[EpisodeRecord] = []
    best = optimizer.best()
    best_return = best[1] if best is not None else -np.inf
    best_episode = int(np.argmax(returns)) + 1 if returns else 0
    for index in range(len(returns), episodes):
        theta = optimizer.ask()
        observation, _ = env.reset(seed=int(episode_seed(seed, index)))
        steps: list[npt.NDArray[np.float64]] = []
        taken: list[int] = []
        total = 0.0
        while True:
            x = np.asarray(featurize(observation), dtype=np.float64)
            if x.shape != (policy.num_features,):
                raise ValueError(
                    f"features: the feature map gave shape {x.shape} for an observation, but the "
                    f"policy takes {policy.num_features} features"
                )
            action = policy.act(theta, x)
            steps.append(x)
            taken.append(action)
            observation, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        optimizer.tell(theta, total, features=np.stack(steps), actions=np.asarray(taken))
        if checkpoint is not None:
            optimizer.save(checkpoint)
        returns.append(total)
        if total > best_return:
            best_return, best_episode = total, index + 1
        record = EpisodeRecord(
            episode=index + 1,
            theta=theta,
            episode_return=total,
            length=len(taken),
            terminated=bool(terminated),
            truncated=bool(truncated),
            best_return=best_return,
        )
        records.append(record)
        if callback is not None and callback(record) is False:
            break
    best = optimizer.best()
    assert best is not None  # at least one episode ran or was resumed
    return SearchResult(
        best_theta=best[0],
        best_return=best[1],
        best_episode=best_episode,
        returns=np.asarray(returns),
        optimizer=optimizer,
        records=records,
    )


__all__: Sequence[str] = ["policy_search", "ObservationFeatures", "EpisodeRecord", "SearchResult"]
