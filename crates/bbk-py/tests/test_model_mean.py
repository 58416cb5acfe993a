"""The model-based prior mean in the wheel (docs/method.md §4, stage F of docs/method_selection.md):
``bbk.FeatureMap``, ``BayesOpt(model_mean=...)`` with ``tell(observations=, rewards=, terminated=)``,
and ``policy_search(model_mean=True)``, against ``bbk-cli run --model-mean``."""

from __future__ import annotations

import csv
import pickle
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import bbk
from conftest import run_cli

gymnasium = pytest.importorskip("gymnasium")


def cli_run(out: Path, env: str, episodes: int, seed: int, *flags: str) -> tuple[list[float], np.ndarray]:
    done = run_cli("run", "--env", env, "--episodes", str(episodes), "--seed", str(seed), "--out", str(out),
                   *flags)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    p = sum(1 for key in rows[0] if key.startswith("theta_"))
    return [float(r["return"]) for r in rows], np.array([[float(r[f"theta_{i}"]) for i in range(p)] for r in rows])


def thetas_of(result: bbk.SearchResult) -> np.ndarray:
    return np.stack([r.theta for r in result.records])


def run_and_tell(optimizer: bbk.BayesOpt, env: Any, theta: np.ndarray, reset_seed: int) -> float:
    """One episode of a bbk domain's deterministic policy, told with every step the model learns
    from; returns the episode's return."""
    domain = env.unwrapped
    policy = domain.policy()
    observation, _ = env.reset(seed=reset_seed)
    observations, features, actions, rewards = [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        x = domain.features(observation)
        action = policy.act(theta, x)
        observations.append(np.asarray(observation, dtype=np.float64))
        features.append(x)
        actions.append(action)
        observation, reward, terminated, truncated, _ = env.step(action)
        rewards.append(reward)
    optimizer.tell(theta, sum(rewards), features=np.array(features), actions=actions,
                   observations=np.array(observations), rewards=rewards, terminated=terminated)
    return sum(rewards)


# ---- FeatureMap ---------------------------------------------------------------------------------------


def test_the_observation_features_as_data_are_the_same_values_bit_for_bit() -> None:
    # ObservationFeatures computes in numpy; its FeatureMap in Rust. CartPole-v1's space mixes bounded
    # coordinates (scaled) and unbounded ones (left as they are).
    space = gymnasium.make("CartPole-v1").observation_space
    features = bbk.ObservationFeatures(space)
    feature_map = features.feature_map()
    assert (feature_map.observation_dim, feature_map.feature_dim) == (4, 5)
    rng = np.random.default_rng(7)
    for _ in range(200):
        observation = rng.normal(scale=3.0, size=4).astype(np.float32)
        assert np.array_equal(feature_map(observation), features(observation))


@pytest.mark.parametrize("name", ["cartpole", "mountain-car", "acrobot", "arm"])
def test_a_domains_feature_map_is_its_features_at_visited_observations(name: str) -> None:
    env = bbk.envs.make(name)
    domain = env.unwrapped
    feature_map = domain.feature_map()
    assert feature_map == bbk.DomainFeatures(name).feature_map()
    assert feature_map.feature_dim == domain.feature_dim
    rng = np.random.default_rng(3)
    observation, _ = env.reset(seed=11)
    for _ in range(100):
        assert np.array_equal(feature_map(observation), domain.features(observation))
        observation, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            observation, _ = env.reset(seed=int(rng.integers(1 << 32)))


def test_a_feature_map_round_trips_and_refuses_bad_sources() -> None:
    feature_map = bbk.FeatureMap(2, [(0, -0.25, 0.5), (1, 0.0, 0.0625), "bias"])
    assert feature_map([0.25, 0.0625]).tolist() == [1.0, 1.0, 1.0]
    assert feature_map.sources == [(0, -0.25, 0.5), (1, 0.0, 0.0625), "bias"]
    assert pickle.loads(pickle.dumps(feature_map)) == feature_map
    assert bbk.FeatureMap(2, feature_map.sources) == feature_map
    assert feature_map != bbk.FeatureMap(2, [(0, -0.25, 0.5), "bias"])
    bad = [
        ((2, [(2, 0.0, 1.0)]), ValueError, "observation indices"),
        ((2, [(0, 0.0, 0.0)]), ValueError, "scale"),
        ((2, [(0, float("nan"), 1.0)]), ValueError, "centres and scales"),
        ((2, []), ValueError, "features of the feature map"),
        ((0, ["bias"]), ValueError, "observation of the feature map"),
        ((2, ["constant"]), ValueError, "unknown source"),
        ((2, [(0, 1.0)]), TypeError, "sources[0]"),
        ((2, "bias"), TypeError, "a string"),
    ]
    for args, error, text in bad:
        with pytest.raises(error, match=text.replace("[", r"\[").replace("]", r"\]")):
            bbk.FeatureMap(*args)
    with pytest.raises(ValueError, match="observation"):
        feature_map([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="non-finite"):
        feature_map([1.0, float("inf")])


# ---- policy_search and BayesOpt against bbk-cli ---------------------------------------------------------


def test_policy_search_with_the_model_mean_is_the_clis_on_gymnasium_cartpole(tmp_path: Path) -> None:
    # bbk-cli steps bbk's own CartPole-v1 with the Rust feature map; here Gymnasium's CartPole-v1 is
    # stepped from Python, the observations logged by the Python evaluator and the map derived from
    # ObservationFeatures. They agree only if the logged steps, the map and the model all do; and the
    # prior must change the search (else the equality says nothing about it; with seed 1 it does not
    # within 8 episodes: the model's few steps predict about the same short episode for every
    # candidate, a constant prior, which the GP's standardised targets absorb).
    returns, thetas = cli_run(tmp_path / "cli", "CartPole-v1", 7, 2, "--model-mean")
    result = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=7, seed=2, model_mean=True)
    assert list(result.returns) == returns
    assert np.array_equal(thetas_of(result), thetas)
    plain = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=7, seed=2, model_mean=False)
    assert not np.array_equal(thetas_of(plain)[3:], thetas[3:])
    # The default (no model_mean given) is this search: the default preset adds the model.
    default = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=7, seed=2)
    assert list(default.returns) == returns


def test_ask_and_tell_with_the_steps_is_the_clis_on_a_paper_domain(tmp_path: Path) -> None:
    # A hand-written loop over bbk.envs' mountain car: every tell carries the observations, rewards
    # and termination flag the model learns from. The CLI's search on the same domain is the same,
    # episode for episode.
    episodes, seed = 6, 2
    returns, thetas = cli_run(tmp_path / "cli", "mountain-car", episodes, seed, "--model-mean")
    env = bbk.envs.make("mountain-car")
    domain = env.unwrapped
    optimizer = bbk.BayesOpt(domain.policy(), domain.parameter_box, seed=seed, model_mean=domain.feature_map())
    assert optimizer.model_mean == domain.feature_map()
    for episode in range(episodes):
        theta = optimizer.ask()
        assert np.array_equal(theta, thetas[episode])
        assert run_and_tell(optimizer, env, theta, int(bbk.episode_seed(seed, episode))) == returns[episode]


def test_a_cli_checkpoint_with_the_model_mean_resumes_in_policy_search(tmp_path: Path) -> None:
    # Four episodes by bbk-cli on its CartPole-v1, then three more by policy_search on Gymnasium's from
    # that checkpoint, are the CLI's seven-episode search: the stored steps come back into the model,
    # the tells go on, and the feature map derived in Python is the CLI's (the checkpoint holds it, and
    # a search with another map would be refused as one with other settings).
    cli_run(tmp_path / "four", "CartPole-v1", 4, 2, "--model-mean")
    _, thetas = cli_run(tmp_path / "seven", "CartPole-v1", 7, 2, "--model-mean")
    path = tmp_path / "resumed.json"
    shutil.copy(tmp_path / "four" / "checkpoint.json", path)
    resumed = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=7, seed=2, model_mean=True,
                                checkpoint=path)
    assert resumed.resumed_episodes == 4
    assert np.array_equal(thetas_of(resumed), thetas)
    # The same file without the model mean is another search, refused naming the setting.
    with pytest.raises(ValueError, match="model_mean"):
        bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=9, seed=2, checkpoint=path,
                          model_mean=False)
    # policy_search's default has the model (the default preset), so it resumes the CLI's default.
    cli_run(tmp_path / "default-four", "CartPole-v1", 4, 2)
    shutil.copy(tmp_path / "default-four" / "checkpoint.json", tmp_path / "default.json")
    by_default = bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=7, seed=2,
                                   checkpoint=tmp_path / "default.json")
    assert by_default.resumed_episodes == 4 and np.array_equal(thetas_of(by_default), thetas)


def test_save_and_load_with_the_model_mean_continue_bit_for_bit(tmp_path: Path) -> None:
    env = bbk.envs.make("cartpole")
    domain = env.unwrapped
    optimizer = bbk.BayesOpt(domain.policy(), domain.parameter_box, seed=9, model_mean=domain.feature_map())
    for i in range(4):
        run_and_tell(optimizer, env, optimizer.ask(), int(bbk.episode_seed(9, i)))
    optimizer.save(tmp_path / "opt.json")
    loaded = bbk.BayesOpt.load(tmp_path / "opt.json")
    assert loaded.restored_exactly and loaded.model_mean == domain.feature_map()
    assert np.array_equal(loaded.ask(), optimizer.ask())


# ---- bad input --------------------------------------------------------------------------------------------


def test_the_steps_are_required_checked_and_refused_without_the_model_mean() -> None:
    domain = bbk.envs.make("cartpole").unwrapped
    policy, box, feature_map = domain.policy(), domain.parameter_box, domain.feature_map()
    optimizer = bbk.BayesOpt(policy, box, model_mean=feature_map)
    theta = optimizer.ask()
    features = np.array([domain.features(np.zeros(4, dtype=np.float32))] * 3)
    good = dict(features=features, actions=[0, 1, 0], observations=np.zeros((3, 4)),
                rewards=[1.0, 1.0, 1.0], terminated=True)
    cases = [
        ({"observations": None}, ValueError, "model steps"),
        ({"rewards": None}, ValueError, "model steps"),
        ({"terminated": None}, ValueError, "model steps"),
        ({"observations": np.zeros((2, 4))}, ValueError, "one row per step"),
        ({"observations": np.zeros((3, 5))}, ValueError, "observations"),
        ({"rewards": [1.0, 1.0]}, ValueError, "rewards"),
        ({"rewards": [1.0, float("nan"), 1.0]}, ValueError, "non-finite"),
        ({"terminated": [True, False]}, ValueError, "one flag per episode"),
        ({"terminated": "yes"}, TypeError, "terminated"),
    ]
    for change, error, text in cases:
        arguments = {**good, **change}
        with pytest.raises(error, match=text):
            optimizer.tell(theta, 3.0, **arguments)
        assert len(optimizer) == 0, change
    optimizer.tell(theta, 3.0, **good)
    assert len(optimizer) == 1
    plain = bbk.BayesOpt(policy, box)
    with pytest.raises(ValueError, match="model_mean"):
        plain.tell(plain.ask(), 3.0, **good)
    assert len(plain) == 0


def test_a_model_mean_that_cannot_work_is_refused_naming_it() -> None:
    domain = bbk.envs.make("cartpole").unwrapped
    policy, box = domain.policy(), domain.parameter_box
    with pytest.raises(TypeError, match="FeatureMap"):
        bbk.BayesOpt(policy, box, model_mean=True)
    with pytest.raises(TypeError, match="FeatureMap"):
        bbk.BayesOpt(policy, box, model_mean="knn")
    with pytest.raises(ValueError, match="feature map"):
        bbk.BayesOpt(policy, box, model_mean=bbk.FeatureMap(4, ["bias"]))
    with pytest.raises(ValueError, match="policy"):
        bbk.BayesOpt(bounds=[(-1.0, 1.0)] * 3, kernel="se", model_mean=bbk.FeatureMap(2, ["bias"]))
    assert bbk.BayesOpt(policy, box, model_mean=False).model_mean is None
    # The default preset adds the model (stage F): an ask/tell optimiser without a map is told how to
    # give one or leave the model out, and the same search without it is the model-free preset.
    assert bbk.BayesOpt(policy, box).model_mean is None, "BayesOpt starts from preset='model-free'"
    with pytest.raises(ValueError, match=r'preset="default".*model_mean=bbk.FeatureMap.*model-free'):
        bbk.BayesOpt(policy, box, preset="default")
    with_map = bbk.BayesOpt(policy, box, preset="default", model_mean=domain.feature_map())
    assert with_map.model_mean == domain.feature_map()
    assert bbk.BayesOpt(policy, box, preset="default", model_mean=False).model_mean is None
    # policy_search starts from the default, so an arbitrary features callable is refused, naming the
    # way out, and model_mean=False runs.
    callable_features = lambda o: np.append(np.asarray(o, dtype=np.float64), 1.0)  # noqa: E731
    with pytest.raises(ValueError, match="preset='default'.*model_mean=False"):
        bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, features=callable_features)
    assert len(bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, features=callable_features,
                                 model_mean=False).returns) == 3
    # The SE kernel is not the preset's to give a model: policy_search(kernel="se") has none.
    assert bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, kernel="se",
                             features=callable_features).returns.size == 3
    with pytest.raises(ValueError, match="features as data"):
        bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, model_mean=True,
                          features=lambda o: np.append(np.asarray(o, dtype=np.float64), 1.0))
    # A map given beside features= must be the features' map: checked at every visited observation.
    other = bbk.FeatureMap(4, [(0, 0.0, 2.0), (1, 0.0, 1.0), (2, 0.0, 1.0), (3, 0.0, 1.0), "bias"])
    with pytest.raises(ValueError, match="disagree at step 0"):
        bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, model_mean=other)
    short = bbk.FeatureMap(3, [(0, 0.0, 1.0), (1, 0.0, 1.0), (2, 0.0, 1.0), "bias", "bias"])
    with pytest.raises(ValueError, match="observations of 3 values"):
        bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, model_mean=short)
    # The same map as the default features, given explicitly, runs.
    same = bbk.ObservationFeatures(gymnasium.make("CartPole-v1").observation_space).feature_map()
    assert len(bbk.policy_search(gymnasium.make("CartPole-v1"), episodes=3, model_mean=same).returns) == 3
