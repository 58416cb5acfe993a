"""bbk.BayesOpt and bbk.policy_search: against bbk-cli's Rust loop, on a function with a known optimum,
save/load, checkpoints, the GIL, and hostile input."""

from __future__ import annotations

import csv
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import bbk
from conftest import run_cli

gymnasium = pytest.importorskip("gymnasium")


def cli_episodes(tmp_path: Path, env: str, kernel: str, episodes: int, seed: int) -> tuple[list[float], np.ndarray]:
    out = tmp_path / "cli"
    done = run_cli("run", "--env", env, "--kernel", kernel, "--episodes", str(episodes),
                   "--seed", str(seed), "--out", str(out))
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    p = sum(1 for key in rows[0] if key.startswith("theta_"))
    thetas = np.array([[float(r[f"theta_{i}"]) for i in range(p)] for r in rows])
    return [float(r["return"]) for r in rows], thetas


@pytest.mark.parametrize("kernel", ["behavior", "se"])
def test_python_loop_over_gymnasium_cartpole_is_the_rust_search(tmp_path: Path, kernel: str) -> None:
    # Two independent paths: bbk-cli runs the whole search in Rust on bbk's own CartPole-v1; here
    # Python steps Gymnasium's CartPole-v1, builds the features in numpy and drives bbk.BayesOpt. They
    # agree bit for bit only if the binding, the feature map, the episode seeds and the environment
    # all do (episodes.csv prints θ in shortest round-trip form, so parsing it back is exact).
    returns, thetas = cli_episodes(tmp_path, "CartPole-v1", kernel, 10, 3)
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=10, kernel=kernel, seed=3)
    assert list(result.returns) == returns
    assert np.array_equal(np.stack([r.theta for r in result.records]), thetas)


def test_acquisition_trust_region_and_median_alpha_are_the_clis(tmp_path: Path) -> None:
    # The same three settings through bbk-cli's flags and through policy_search's options on
    # Gymnasium's CartPole-v1 give the same search, episode for episode; without them it differs.
    out = tmp_path / "cli"
    done = run_cli("run", "--env", "CartPole-v1", "--episodes", "8", "--seed", "2", "--out", str(out),
                   "--acquisition", "ucb=4", "--trust-region", "--median-alpha", "--estimator", "per-step")
    assert done.returncode == 0, done.stderr
    returns = [float(r["return"]) for r in csv.DictReader(open(out / "episodes.csv"))]
    options = dict(acquisition="ucb=4", trust_region=True, alpha="median", estimator="per-step")
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=8, seed=2, **options)
    assert list(result.returns) == returns
    plain = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=8, seed=2, estimator="per-step")
    assert [r.theta.tolist() for r in plain.records][3:] != [r.theta.tolist() for r in result.records][3:]


def test_the_rao_blackwellised_estimator_is_the_clis_and_its_own_search(tmp_path: Path) -> None:
    # `--estimator rao-blackwell-kl` and `estimator="rao-blackwell-kl"` give the same search on
    # Gymnasium's CartPole-v1, and it is not the default's exact-KL one (the Gram matrix differs). The
    # model-free preset, so that the estimator is all that differs (and the test stays quick).
    out = tmp_path / "cli"
    done = run_cli("run", "--env", "CartPole-v1", "--episodes", "10", "--seed", "6", "--out", str(out),
                   "--estimator", "rao-blackwell-kl", "--preset", "model-free")
    assert done.returncode == 0, done.stderr
    returns = [float(r["return"]) for r in csv.DictReader(open(out / "episodes.csv"))]
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=10, seed=6, estimator="rao-blackwell-kl",
                               preset="model-free")
    assert list(result.returns) == returns
    exact = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=10, seed=6, estimator="exact-kl",
                              preset="model-free")
    assert [r.theta.tolist() for r in exact.records][3:] != [r.theta.tolist() for r in result.records][3:]


@pytest.mark.parametrize("preset", ["default", "model-free", "paper"])
def test_presets_are_the_clis(tmp_path: Path, preset: str) -> None:
    # bbk-cli run --preset P and policy_search(preset=P) run the same search on Gymnasium's CartPole-v1,
    # and the presets are different searches.
    out = tmp_path / "cli"
    done = run_cli("run", "--env", "CartPole-v1", "--episodes", "8", "--seed", "4", "--out", str(out),
                   "--preset", preset)
    assert done.returncode == 0, done.stderr
    returns = [float(r["return"]) for r in csv.DictReader(open(out / "episodes.csv"))]
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=8, seed=4, preset=preset)
    assert list(result.returns) == returns
    other = {"default": "model-free", "model-free": "paper", "paper": "default"}[preset]
    changed = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=8, seed=4, preset=other)
    assert [r.theta.tolist() for r in changed.records] != [r.theta.tolist() for r in result.records]
    config = json.load(open(out / "config.json"))
    median = "inverse-median-divergence"
    expected = {"default": median, "model-free": median, "paper": {"fixed": 1.0}}[preset]
    assert config["spec"]["kernel"]["alpha"] == expected
    # DIRECT's volume tolerance: 0 under the default and the model-free preset (stage E of
    # docs/method_selection.md), scipy's 1e-16 under the paper's, which the file leaves out.
    tolerance = {"default": 0.0, "model-free": 0.0, "paper": None}[preset]
    assert config["spec"]["inner"].get("volume-tolerance") == tolerance
    # The model-based prior mean (stage F) under the default only, with Gymnasium CartPole's feature map
    # (the observation's 4 components and a bias) in both front ends.
    model = config["spec"].get("model-mean")
    assert (model is not None) == (preset == "default")
    if model is not None:
        assert model["features"]["observation-dim"] == 4
        assert len(model["features"]["sources"]) == 5


def test_the_direct_volume_tolerance_overrides_the_preset_as_the_clis_does(tmp_path: Path) -> None:
    # direct_vol_tol=1e-16 under the default preset is bbk-cli's --direct-vol-tol 1e-16 on Gymnasium's
    # CartPole-v1, episode for episode: the explicit setting overrides the preset's 0 in both front
    # ends.
    out = tmp_path / "cli"
    done = run_cli("run", "--env", "CartPole-v1", "--episodes", "6", "--seed", "1", "--out", str(out),
                   "--direct-vol-tol", "1e-16")
    assert done.returncode == 0, done.stderr
    returns = [float(r["return"]) for r in csv.DictReader(open(out / "episodes.csv"))]
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=6, seed=1, direct_vol_tol=1e-16)
    assert list(result.returns) == returns
    assert "volume-tolerance" not in json.load(open(out / "config.json"))["spec"]["inner"]


def test_short_gymnasium_cartpole_example_reaches_500() -> None:
    # The short version of examples/gymnasium_cartpole.py: seed 0 reaches the maximum return at
    # episode 11 with bbk's default (docs/python.md); 20 episodes leave room.
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=20, seed=0)
    assert result.best_return == 500.0
    assert result.best_episode <= 20


def test_se_kernel_finds_the_maximum_of_a_quadratic() -> None:
    # Maximise -(|θ - c|²) on [-1, 1]²; 30 uniform draws land within 0.1 of c with probability ≈ 21 %,
    # so a broken model or acquisition fails this with high probability.
    c = np.array([0.3, -0.55])
    bo = bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1), (-1, 1)], kernel="se", seed=1)
    for _ in range(30):
        theta = bo.ask()
        assert np.all(theta >= -1) and np.all(theta <= 1)
        bo.tell(theta, -float(np.sum((theta - c) ** 2)))
    best = bo.best()
    assert best is not None
    assert np.linalg.norm(best[0] - c) < 0.1, best
    assert len(bo) == 30 and bo.values.shape == (30,) and bo.thetas.shape == (30, 2)
    assert best[1] == bo.values.max()
    names = [name for name, _ in bo.hyperparameters or []]
    assert "signal_variance" in names and "noise_variance" in names


def run_domain(bo: bbk.BayesOpt, start: int, stop: int, seed: int) -> None:
    env = bbk.envs.make("cartpole") if hasattr(bbk.envs, "make") else None
    if env is None:
        pytest.skip("bbk.envs.make is not available")
    featurize = env.features
    for i in range(start, stop):
        theta = bo.ask()
        obs, _ = env.reset(seed=int(bbk.episode_seed(seed, i)))
        xs, acts, total = [], [], 0.0
        while True:
            x = np.asarray(featurize(obs), dtype=np.float64)
            a = bo.policy.act(theta, x)
            xs.append(x)
            acts.append(a)
            obs, r, term, trunc, _ = env.step(a)
            total += r
            if term or trunc:
                break
        bo.tell(theta, total, features=np.stack(xs), actions=np.array(acts))


def quadratic_run(bo: bbk.BayesOpt, count: int) -> None:
    c = np.linspace(-0.5, 0.5, bo.policy.num_parameters)
    for _ in range(count):
        theta = bo.ask()
        # A synthetic trajectory that depends on θ, so the behaviour kernel has something to compare.
        x = np.column_stack([np.sin(np.arange(20) + k) for k in range(bo.policy.num_features)])
        a = (x @ theta > 0).astype(np.int64)
        bo.tell(theta, -float(np.sum((theta - c) ** 2)), features=x, actions=a)


@pytest.mark.parametrize("kernel", ["behavior", "se"])
def test_save_and_load_continue_exactly(tmp_path: Path, kernel: str) -> None:
    policy = bbk.Policy.logistic(3)
    box = [(-2, 2)] * 3
    whole = bbk.BayesOpt(policy, box, kernel=kernel, seed=7)
    quadratic_run(whole, 9)

    first = bbk.BayesOpt(policy, box, kernel=kernel, seed=7)
    quadratic_run(first, 5)
    pending = first.ask()  # asked, not told: a robot was running it when the machine went down
    path = tmp_path / "state.json"
    first.save(path)
    assert not list(tmp_path.glob(".*tmp*")), "the temporary file of the atomic write is left behind"
    restored = bbk.BayesOpt.load(path)
    assert restored.restored_exactly
    assert len(restored) == 5
    assert len(restored.pending) == 1 and np.array_equal(restored.pending[0], pending)
    assert np.array_equal(restored.thetas, first.thetas)
    # Tell the pending θ, then continue: the θ's are those of the uninterrupted run, bit for bit.
    x = np.column_stack([np.sin(np.arange(20) + k) for k in range(3)])
    c = np.linspace(-0.5, 0.5, 3)
    restored.tell(pending, -float(np.sum((pending - c) ** 2)), features=x,
                  actions=(x @ pending > 0).astype(np.int64))
    quadratic_run(restored, 3)
    assert np.array_equal(restored.thetas, whole.thetas)
    assert np.array_equal(restored.values, whole.values)
    # The file is the session's checkpoint (bbk-cli run's format), plain JSON with every observation.
    state = json.loads(path.read_text())
    assert state["format"] == "bbk.session" and len(state["observations"]) == 5


def test_load_rejects_damaged_files(tmp_path: Path) -> None:
    with pytest.raises(OSError, match="missing.json"):
        bbk.BayesOpt.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a bbk checkpoint"):
        bbk.BayesOpt.load(bad)
    bad.write_text(json.dumps({"format": "other", "version": 1}))
    with pytest.raises(ValueError, match="format"):
        bbk.BayesOpt.load(bad)
    # A checkpoint whose θ was moved outside the box, or whose version is unknown, is refused by name.
    bo = fresh("se")
    for _ in range(3):
        theta = bo.ask()
        bo.tell(theta, float(theta.sum()))
    good = tmp_path / "good.json"
    bo.save(good)
    state = json.loads(good.read_text())
    state["observations"][1]["theta"][0] = 7.5
    bad.write_text(json.dumps(state))
    # Version 2: the checksum sees the change first.
    with pytest.raises(ValueError, match="checksum"):
        bbk.BayesOpt.load(bad)
    # Without a checksum (version 1) the content checks name the problem.
    del state["checksum"]
    state["version"] = 1
    bad.write_text(json.dumps(state))
    with pytest.raises(ValueError, match="theta"):
        bbk.BayesOpt.load(bad)
    state = json.loads(good.read_text())
    state["version"] = 99
    bad.write_text(json.dumps(state))
    with pytest.raises(ValueError, match="version 99"):
        bbk.BayesOpt.load(bad)
    with pytest.raises(OSError):
        bbk.BayesOpt.load(tmp_path)  # a directory


def test_checkpoint_resumes_an_interrupted_search(tmp_path: Path) -> None:
    env = gymnasium.make("CartPole-v1")
    whole = bbk.policy_search(env, episodes=8, seed=2)
    path = tmp_path / "run.json"
    interrupted = bbk.policy_search(env, episodes=8, seed=2, checkpoint=path,
                                    callback=lambda record: record.episode >= 3)
    assert len(interrupted.returns) == 3 and interrupted.stopped
    resumed = bbk.policy_search(env, episodes=8, seed=2, checkpoint=path)
    assert resumed.resumed_episodes == 3 and not resumed.stopped
    assert list(resumed.returns) == list(whole.returns)
    assert np.array_equal(np.stack([r.theta for r in resumed.records]),
                          np.stack([r.theta for r in whole.records]))
    assert [r.episode for r in resumed.records] == list(range(1, 9))
    # The checkpoint is the session's: BayesOpt loads it with every evaluation.
    restored = bbk.BayesOpt.load(path)
    assert len(restored) == 8 and list(restored.values) == list(whole.returns)
    with pytest.raises(ValueError, match="seed"):
        bbk.policy_search(env, episodes=9, seed=5, checkpoint=path)


def test_callback_sees_every_episode_in_order() -> None:
    seen: list[bbk.EpisodeRecord] = []
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=4, seed=0, callback=seen.append)
    assert [r.episode for r in seen] == [1, 2, 3, 4]
    assert [r.episode_return for r in seen] == list(result.returns)
    assert all(r.length == r.episode_return for r in seen)  # CartPole pays 1 per step
    assert [r.best_return for r in seen] == list(np.maximum.accumulate(result.returns))


class PythonChain:
    """A user's environment written in Python: walk right along a chain of 8 cells; action 1 moves
    right, 0 left; reward 1 on reaching the end, episodes of at most 20 steps."""

    #: Its time limit, stated as bbk.envs environments state theirs.
    max_episode_steps = 20

    def __init__(self) -> None:
        self.position = 0
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        rng = np.random.default_rng(seed)
        self.position = int(rng.integers(0, 3))
        self.steps = 0
        return np.array([self.position / 7.0]), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.position = max(0, self.position + (1 if action == 1 else -1))
        self.steps += 1
        done = self.position >= 7
        return np.array([self.position / 7.0]), float(done), done, self.steps >= 20 and not done, {}


def test_policy_search_over_a_python_environment() -> None:
    # Features: the position and a bias; the policy "always right" (θ with a positive bias) solves it.
    result = bbk.policy_search(
        PythonChain(),
        bbk.Policy.logistic(2),
        episodes=12,
        seed=0,
        features=lambda obs: np.array([obs[0], 1.0]),
        model_mean=False,
    )
    assert result.best_return == 1.0


def test_ask_releases_the_gil() -> None:
    # A behaviour-kernel ask over 40 stored 200-step trajectories takes well over 50 ms; a Python
    # thread counting meanwhile only advances if the ask released the GIL.
    # initial_points=40: the set-up asks are uniform draws, only the timed one runs DIRECT.
    bo = bbk.BayesOpt(bbk.Policy.logistic(5), [(-5, 5)] * 5, seed=0, direct_budget=20000,
                      initial_points=40)
    rng = np.random.default_rng(0)
    for _ in range(40):
        theta = bo.ask()
        x = rng.normal(size=(200, 5))
        bo.tell(theta, float(rng.normal()), features=x, actions=(x @ theta > 0).astype(np.int64))
    done = threading.Event()
    counter = 0

    def ask() -> None:
        bo.ask()
        done.set()

    thread = threading.Thread(target=ask)
    start = time.perf_counter()
    thread.start()
    while not done.is_set():
        counter += 1
    thread.join()
    elapsed = time.perf_counter() - start
    assert elapsed > 0.05, f"the ask took only {elapsed:.3f} s; the test needs a longer one"
    assert counter > 10_000, counter


# ---- hostile input ---------------------------------------------------------------------------------


def fresh(kernel: str = "behavior") -> bbk.BayesOpt:
    return bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1), (-1, 1)], kernel=kernel, seed=0)


GOOD_X = np.ones((3, 2))
GOOD_A = np.array([0, 1, 1])


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(bounds=[(1, 0), (0, 1)]), ValueError, "lo"),
        (dict(bounds=[(0, 1)]), ValueError, "bounds"),
        (dict(bounds=[(0, np.nan), (0, 1)]), ValueError, "non-finite"),
        (dict(bounds=[]), ValueError, "bounds"),
        (dict(bounds="abc"), TypeError, "bounds"),
        (dict(kernel="linear"), ValueError, "known"),
        (dict(alpha=0.0), ValueError, "alpha"),
        (dict(alpha=float("nan")), ValueError, "alpha"),
        (dict(estimator="mystery"), ValueError, "estimator"),
        (dict(alpha="fitted"), ValueError, "alpha"),
        (dict(alpha=[1.0, 2.0]), TypeError, "alpha"),
        (dict(rho=1.0), ValueError, "rho"),
        (dict(length_scale=1.0), ValueError, "length_scale"),
        (dict(kernel="se", alpha=1.0), ValueError, "alpha"),
        (dict(kernel="se", estimator="paper"), ValueError, "estimator"),
        (dict(kernel="matern", rho="fit"), ValueError, "rho"),
        (dict(kernel="se", rho=[1.0, -1.0]), ValueError, "rho"),
        (dict(kernel="se", rho=[1.0, 1.0, 1.0]), ValueError, "rho"),
        (dict(kernel="se", length_scale=1.0), ValueError, "length_scale"),
        (dict(direct="nelder-mead"), ValueError, "direct"),
        (dict(direct_budget=0), ValueError, "budget"),
        (dict(initial_points=0), ValueError, "initial"),
        (dict(max_jitter=-1.0), ValueError, "max_jitter"),
        (dict(refit="sometimes"), ValueError, "refit"),
        (dict(refit="every=0"), ValueError, "refit"),
        (dict(refit="method=newton"), ValueError, "refit"),
        (dict(acquisition="ucb"), ValueError, "acquisition"),
        (dict(acquisition="thompson"), ValueError, "acquisition"),
        (dict(acquisition="ucb=-1"), ValueError, "beta"),
        (dict(alpha="median", refit="never"), ValueError, "alpha"),
        (dict(kernel="se", alpha="median"), ValueError, "alpha"),
        (dict(preset="fast"), ValueError, "preset"),
    ],
)
def test_bad_settings_raise(kwargs: dict, error: type, message: str) -> None:
    args = dict(bounds=[(-1, 1), (-1, 1)])
    args.update(kwargs)
    bounds = args.pop("bounds")
    with pytest.raises(error, match=message):
        bbk.BayesOpt(bbk.Policy.logistic(2), bounds, **args)


def test_bad_tells_raise_and_change_nothing() -> None:
    bo = fresh()
    theta = bo.ask()
    cases = [
        (dict(theta=np.array([1.5, 0.0])), ValueError, "theta"),  # outside the box
        (dict(theta=theta[:1]), ValueError, "length"),
        (dict(theta=np.array([theta[0], np.nan])), ValueError, "non-finite"),
        (dict(theta=np.array(["a", "b"])), TypeError, "theta"),
        (dict(episode_return=float("nan")), ValueError, "episode_return"),
        (dict(episode_return=float("inf")), ValueError, "episode_return"),
        (dict(episode_return="high"), TypeError, "episode_return"),
        (dict(features=None, actions=None), ValueError, "trajectories"),
        (dict(actions=None), ValueError, "both"),
        (dict(features=np.ones((3, 3))), ValueError, "columns"),
        (dict(features=np.ones(6)), ValueError, "2-D"),
        (dict(features=np.ones((0, 2)), actions=np.array([], dtype=np.int64)), ValueError, "empty"),
        (dict(features=np.array([[1.0, np.inf]] * 3)), ValueError, "non-finite"),
        (dict(actions=np.array([0.0, 1.0, 1.0])), TypeError, "integers"),
        (dict(actions=np.array([0, 1])), ValueError, "one per row"),
        (dict(actions=np.array([0, 2, 1])), ValueError, "action"),
        (dict(actions=np.array([0, -1, 1])), ValueError, "negative"),
        (dict(lengths=[2, 2]), ValueError, "lengths"),
        (dict(lengths=[3, 0]), ValueError, "lengths"),
    ]
    for change, error, message in cases:
        args = dict(theta=theta, episode_return=1.0, features=GOOD_X, actions=GOOD_A)
        args.update(change)
        with pytest.raises(error, match=message):
            bo.tell(**args)
        assert len(bo) == 0 and len(bo.pending) == 1 and np.array_equal(bo.pending[0], theta), change
    # Non-contiguous and integer-typed arrays are read, not refused.
    wide = np.ones((3, 4))[:, ::2]
    assert not wide.flags.c_contiguous
    bo.tell(list(theta), 1, features=wide, actions=GOOD_A.astype(np.int32))
    assert len(bo) == 1 and bo.pending == []


def test_vector_kernels_do_not_need_trajectories() -> None:
    bo = fresh("matern")
    theta = bo.ask()
    bo.tell(theta, 0.5)
    assert bo.best() is not None and bo.best()[1] == 0.5


def test_policy_search_rejects_bad_arguments() -> None:
    env = gymnasium.make("CartPole-v1")
    with pytest.raises(ValueError, match="episodes"):
        bbk.policy_search(env, episodes=0)
    with pytest.raises(TypeError, match="callback"):
        bbk.policy_search(env, episodes=1, callback=3)
    with pytest.raises(TypeError, match="features"):
        bbk.policy_search(env, episodes=1, features=[1, 2])
    with pytest.raises(ValueError, match="Box"):
        bbk.policy_search(object(), episodes=1)
    with pytest.raises(ValueError, match="features"):
        bbk.policy_search(env, bbk.Policy.logistic(3), episodes=1)  # 5 features from the env


# ---- the session underneath: kernels by name, optional policy, unasked tells, failures, checkpoints --


@pytest.mark.parametrize(
    "name, canonical",
    [("behavior", "behavior"), ("behaviour", "behavior"), ("Behaviour", "behavior"),
     ("se", "se"), ("rbf", "se"), ("squared-exponential", "se"), ("squared_exponential", "se"),
     ("matern", "matern"), ("matern52", "matern"), ("matern-5/2", "matern")],
)
def test_kernel_names_are_the_clis(name: str, canonical: str) -> None:
    # bbk-cli run --kernel accepts the same spellings (bbk_core::session::KernelKind::from_name).
    bo = bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, kernel=name)
    assert bo.kernel == canonical


def test_policy_is_needed_by_the_behaviour_kernel_only() -> None:
    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 3, kernel="se")
    assert bo.policy is None
    theta = bo.ask()
    bo.tell(theta, 1.0)
    assert len(bo) == 1
    with pytest.raises(ValueError, match="policy"):
        bbk.BayesOpt(bounds=[(-1, 1)] * 3)
    with pytest.raises(TypeError, match="bounds"):
        bbk.BayesOpt(bbk.Policy.logistic(3), kernel="se")


def test_scales_take_a_number_an_array_or_fit() -> None:
    box = [(-1, 1)] * 2
    per_dimension = bbk.BayesOpt(bounds=box, kernel="se", rho=[0.5, 4.0])
    values = [v for name, v in per_dimension.hyperparameters if name not in ("signal_variance", "noise_variance")]
    assert np.allclose(values, [0.5, 4.0], rtol=1e-14, atol=0)
    matern = bbk.BayesOpt(bounds=box, kernel="matern", length_scale=0.25)
    values = [v for name, v in matern.hyperparameters if name not in ("signal_variance", "noise_variance")]
    assert np.allclose(values, [0.25, 0.25], rtol=1e-14, atol=0)
    # "fit": ML-II moves the precisions away from 1 on a function that varies along one axis only.
    fitted = bbk.BayesOpt(bounds=box, kernel="se", rho="fit", seed=3)
    for _ in range(12):
        theta = fitted.ask()
        fitted.tell(theta, float(np.sin(3 * theta[0])))
    values = [v for name, v in fitted.hyperparameters if name not in ("signal_variance", "noise_variance")]
    assert len(values) == 2 and not np.allclose(values, [1.0, 1.0], rtol=1e-3)
    fixed = bbk.BayesOpt(bounds=box, kernel="se", seed=3)
    for _ in range(12):
        theta = fixed.ask()
        fixed.tell(theta, float(np.sin(3 * theta[0])))
    values = [v for name, v in fixed.hyperparameters if name not in ("signal_variance", "noise_variance")]
    assert values == [1.0, 1.0]


def test_unasked_evaluations_seed_the_search() -> None:
    # Existing evaluations (not asked) are told first, as with skopt's and Optuna's ask/tell; the best
    # of them is the optimum of the quadratic, so the search's best is it.
    c = np.array([0.3, -0.55])
    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=1)
    rng = np.random.default_rng(0)
    for theta in [rng.uniform(-1, 1, 2) for _ in range(4)] + [c]:
        bo.tell(theta, -float(np.sum((theta - c) ** 2)))
    assert len(bo) == 5 and bo.pending == []
    for _ in range(3):
        theta = bo.ask()
        bo.tell(theta, -float(np.sum((theta - c) ** 2)))
    best = bo.best()
    assert best is not None and np.array_equal(best[0], c) and best[1] == 0.0
    # The behaviour kernel takes unasked θ's too, with their trajectories.
    behaviour = fresh()
    behaviour.tell([0.5, -0.5], 2.0, features=GOOD_X, actions=GOOD_A)
    with pytest.raises(ValueError, match="trajectories"):
        behaviour.tell([0.1, 0.1], 1.0)
    assert len(behaviour) == 1


def test_pending_holds_every_ask_and_failures_leave_it() -> None:
    bo = fresh("se")
    first, second = bo.ask(), bo.ask()
    assert len(bo.pending) == 2 and not np.array_equal(first, second)
    assert np.array_equal(bo.pending[0], first) and np.array_equal(bo.pending[1], second)
    bo.tell_failure(first)  # the robot faulted on the first
    assert len(bo.pending) == 1 and np.array_equal(bo.pending[0], second)
    assert len(bo.failures) == 1 and np.array_equal(bo.failures[0], first) and len(bo) == 0
    bo.tell(second, 1.0)
    assert bo.pending == [] and len(bo) == 1
    with pytest.raises(ValueError, match="theta"):
        bo.tell_failure([3.0, 0.0])


def test_seed_none_draws_a_seed_and_records_it() -> None:
    a = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=None)
    b = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=None)
    assert a.seed != b.seed  # 64 random bits each
    again = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=a.seed)
    assert np.array_equal(a.ask(), again.ask())


def test_load_restores_directly_without_replaying_the_asks(tmp_path: Path) -> None:
    # 30 model-based asks with a large DIRECT budget take seconds; a replay would repeat them, a direct
    # restore costs one factorisation.
    bo = bbk.BayesOpt(bbk.Policy.logistic(3), [(-2, 2)] * 3, seed=4, direct_budget=5000)
    start = time.perf_counter()
    quadratic_run(bo, 30)
    asking = time.perf_counter() - start
    path = tmp_path / "state.json"
    bo.save(path)
    start = time.perf_counter()
    restored = bbk.BayesOpt.load(path)
    loading = time.perf_counter() - start
    assert loading < asking / 10, (loading, asking)
    assert np.array_equal(restored.ask(), bo.ask())
    assert restored.hyperparameters == bo.hyperparameters


def test_restored_exactly_is_false_for_another_versions_checkpoint(tmp_path: Path) -> None:
    bo = fresh("se")
    quadratic_run(bo, 3)
    path = tmp_path / "state.json"
    bo.save(path)
    assert bbk.BayesOpt.load(path).restored_exactly
    state = json.loads(path.read_text())
    state["bbk_version"] = "0.0.1"
    # A file of another version carries that version's own checksum; Python cannot write serde_json's
    # exact bytes, so this one is a version-1 file (no checksum) of another bbk version.
    del state["checksum"]
    state["version"] = 1
    path.write_text(json.dumps(state))
    other = bbk.BayesOpt.load(path)
    assert not other.restored_exactly and len(other) == 3


def test_the_refit_policy_is_a_setting_and_changes_the_search() -> None:
    def run(refit: str | None) -> tuple[bbk.BayesOpt, list[float]]:
        bo = bbk.BayesOpt(None, [(-2, 2)] * 2, kernel="se", rho="fit", seed=3, refit=refit)
        for _ in range(8):
            theta = bo.ask()
            bo.tell(theta, -float(np.sum((theta - 0.5) ** 2)))
        return bo, [value for _, value in bo.hyperparameters]

    default, fitted = run(None)
    assert default.refit.startswith("every=1,starts=5,")
    never, kept = run("never")
    assert never.refit == "never"
    # Without refits the precisions stay at their start (1), the variances at theirs.
    assert kept[:2] == [1.0, 1.0]
    assert fitted != kept
    warm, _ = run("fresh-every=4,method=gradient")
    assert "fresh-every=4" in warm.refit and "method=gradient" in warm.refit
