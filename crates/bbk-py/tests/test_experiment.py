"""``bbk.experiment``: the run seeds, start states, episodes and run files of ``bbk-cli experiment``,
for methods run outside bbk. The references are independent: numpy's ``SeedSequence`` for the seeds,
and the run files ``bbk-cli experiment`` itself writes for the episodes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import bbk
import bbk.experiment as ex

from conftest import run_cli

DOMAINS = ["cartpole", "mountain-car", "acrobot", "arm"]


def numpy_run_seed(seed: int, env: str, run: int) -> int:
    """docs/experiments.md's formula, written out with numpy."""
    data = env.encode()
    words = [seed & 0xFFFFFFFF, seed >> 32, run & 0xFFFFFFFF, run >> 32, 0xE79E75, len(data)]
    for i in range(0, len(data), 4):
        words.append(int.from_bytes(data[i : i + 4].ljust(4, b"\0"), "little"))
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0])


def words(x: int) -> list[int]:
    """numpy's coercion of an integer to 32-bit entropy words: as few as hold it, low word first."""
    out = [x & 0xFFFFFFFF]
    while x >> 32:
        x >>= 32
        out.append(x & 0xFFFFFFFF)
    return out


def numpy_episode_seed(seed: int, index: int) -> int:
    """``bbk_core::random::episode_seed``: SeedSequence([seed words, index words, 0x5EA4C4])."""
    words_ = words(seed) + words(index) + [0x5EA4C4]
    return int(np.random.SeedSequence(words_).generate_state(1, np.uint64)[0])


def test_run_seeds_are_the_pinned_numpy_values() -> None:
    # The values bbk-cli's unit test pins (computed with numpy 2.4.6).
    assert ex.run_seed(0, "acrobot", 0) == 9034545445646190858
    assert ex.run_seed(7, "mountain-car", 29) == 7073575245832720664
    assert ex.run_seed((1 << 40) + 3, "arm", 5) == 9353250216831462326
    for seed, env, run in [(0, "cartpole", 0), (2**64 - 1, "arm", 2**33 + 1), (5, "mountain-car", 7)]:
        assert ex.run_seed(seed, env, run) == numpy_run_seed(seed, env, run)


def test_reset_seeds_are_numpys_episode_stream() -> None:
    for seed, index in [(0, 0), (9034545445646190858, 3), (2**64 - 1, 2**40)]:
        assert ex.reset_seed(seed, index) == numpy_episode_seed(seed, index)
        assert ex.reset_seed(seed, index) == bbk.episode_seed(seed, index)


def test_bad_seeds_and_names_are_value_errors_naming_them() -> None:
    with pytest.raises(ValueError, match="seed"):
        ex.run_seed(-1, "arm", 0)
    with pytest.raises(ValueError, match="run"):
        ex.run_seed(0, "arm", 2**64)
    with pytest.raises(ValueError, match="pendulum"):
        ex.run_seed(0, "pendulum", 0)
    with pytest.raises(ValueError, match="cartpole"):
        ex.ThetaRun("pendulum", 0)
    with pytest.raises(ValueError, match="episode"):
        ex.reset_seed(0, -1)


def read_run(path: Path) -> tuple[list[str], list[list[str]]]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), [line.split(",") for line in lines[1:]]


def test_a_theta_run_replays_bbk_clis_random_runs_byte_for_byte(tmp_path: Path) -> None:
    """The θ's of bbk-cli's own `random` runs, run again through the wheel with the run's seed: every
    return, length and termination, and the whole file, are bbk's."""
    out = tmp_path / "random"
    result = run_cli(
        "experiment", "--quiet", "--env", "all", "--methods", "random", "--runs", "2",
        "--episodes", "6", "--seed", "11", "--out", str(out),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    for env in DOMAINS:
        for r in range(2):
            path = out / "runs" / env / "random" / f"{r}.csv"
            header, rows = read_run(path)
            d = len(header) - 5
            assert header == ex.RUN_HEADER.split(",") + [f"theta_{k}" for k in range(d)]
            run = ex.ThetaRun(env, ex.run_seed(11, env, r))
            assert run.parameter_box.shape == (d, 2)
            for i, row in enumerate(rows):
                assert run.next_reset_seed == numpy_episode_seed(run.run_seed, i)
                episode_return, length, terminated, _ = run.episode([float(v) for v in row[5:]])
                assert (episode_return, length, terminated) == (
                    float(row[1]),
                    int(row[2]),
                    row[3] == "true",
                ), f"{env} run {r} episode {i + 1}"
            assert run.csv() == path.read_text(), f"{env} run {r}"


def test_a_theta_run_refuses_a_theta_bbk_would_not_run() -> None:
    run = ex.ThetaRun("mountain-car", 3)
    box = run.parameter_box
    d = len(box)
    inside = box.mean(axis=1)
    outside = inside.copy()
    outside[1] = box[1, 1] + 1e-9
    for theta, match in [
        (np.zeros(d + 1), "length"),
        (np.full(d, np.nan), "non-finite"),
        (outside, "coordinate 1"),
    ]:
        with pytest.raises(ValueError, match=match):
            run.episode(theta)
    assert run.episodes == 0 and run.csv() == ex.RUN_HEADER + "\n"
    run.episode(box[:, 1])  # the box is closed
    assert run.episodes == 1


def test_format_float_prints_as_rust_and_reads_back() -> None:
    assert [ex.format_float(x) for x in (1.0, -0.0, 1e-5, 1e20, 0.1 + 0.2, math.inf)] == [
        "1", "-0", "0.00001", "100000000000000000000", "0.30000000000000004", "inf",
    ]  # fmt: skip
    rng = np.random.default_rng(0)
    for x in rng.standard_normal(200) * 10.0 ** rng.integers(-30, 30, 200):
        assert float(ex.format_float(float(x))) == x
