"""Hostile input to the wheel: counts and seeds out of range, huge actions, environments that would
never end an episode, offset action spaces, and checkpoints changed after bbk wrote them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

import bbk

# The fault suite's report (conftest.py's fixture `fault_report`): part, cases held, cases.
Report = Callable[[str, int, int], None]


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda v: bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, initial_points=v), "initial_points"),
        (lambda v: bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, direct_budget=v), "direct_budget"),
        (lambda v: bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, seed=v), "seed"),
        (lambda v: bbk.Policy.logistic(v), "features"),
        (lambda v: bbk.Policy.softmax(v, 2), "actions"),
        (lambda v: bbk.Policy.factored_logistic(v, 2), "choices"),
        (lambda v: bbk.direct_minimize(lambda x: float(x[0] ** 2), [(-1, 1)], max_evaluations=v), "max_evaluations"),
        (lambda v: bbk.envs.make("CartPole-v1").reset(seed=v), "seed"),
    ],
)
def test_negative_and_huge_counts_are_value_errors_naming_the_argument(
    call: Callable[[Any], object], name: str
) -> None:
    for value in (-1, -(2**70), 2**64, 10**30):
        with pytest.raises(ValueError, match=name):
            call(value)
    # A float or a bool is a TypeError naming it, not a silent conversion.
    with pytest.raises(TypeError, match=name):
        call(2.5)


def test_a_direct_volume_tolerance_outside_the_unit_interval_is_a_value_error_naming_it() -> None:
    for value in (-0.5, 2.0, float("nan")):
        with pytest.raises(ValueError, match="direct_vol_tol"):
            bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, direct_vol_tol=value)


def test_counts_above_their_documented_maximum_are_refused_at_once() -> None:
    with pytest.raises(ValueError, match=r"direct_budget = 1000000000000 exceeds the maximum 1000000"):
        bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, direct_budget=10**12)
    with pytest.raises(ValueError, match="maximum"):
        bbk.policy_search(bbk.envs.make("CartPole-v1"), episodes=10**12)


def test_a_huge_unsigned_action_is_reported_as_itself() -> None:
    bo = bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, seed=0)
    theta = bo.ask()
    with pytest.raises(ValueError, match="18446744073709551615"):
        bo.tell(theta, 1.0, features=np.ones((1, 2)), actions=np.array([2**64 - 1], dtype=np.uint64))
    with pytest.raises(ValueError, match="negative value -1"):
        bo.tell(theta, 1.0, features=np.ones((1, 2)), actions=np.array([-1]))
    assert len(bo) == 0


class Endless:
    """An environment with no time limit whose episodes never terminate on their own."""

    def __init__(self, start: int = 0) -> None:
        gymnasium = pytest.importorskip("gymnasium")
        self.action_space = gymnasium.spaces.Discrete(2, start=start)
        self.actions: list[int] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return np.zeros(1), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        assert self.action_space.contains(action), f"action {action} outside {self.action_space}"
        self.actions.append(int(action))
        return np.zeros(1), 1.0, False, False, {}


def test_an_environment_without_a_time_limit_needs_one() -> None:
    with pytest.raises(ValueError, match="max_episode_steps"):
        bbk.policy_search(Endless(), bbk.Policy.logistic(1), episodes=2, features=lambda o: np.ones(1),
                          model_mean=False)
    result = bbk.policy_search(
        Endless(), bbk.Policy.logistic(1), episodes=2, features=lambda o: np.ones(1), max_episode_steps=7, model_mean=False)
    assert [r.length for r in result.records] == [7, 7]
    assert all(r.truncated and not r.terminated for r in result.records)
    with pytest.raises(ValueError, match="max_episode_steps"):
        result.evaluate(Endless(), episodes=1)
    assert list(result.evaluate(Endless(), episodes=1, max_episode_steps=3)) == [3.0]


def test_a_discrete_space_with_a_start_is_honoured() -> None:
    env = Endless(start=5)
    bbk.policy_search(env, bbk.Policy.logistic(1), episodes=3, features=lambda o: np.ones(1), max_episode_steps=4,
                      model_mean=False)
    # Every action sent lies in Discrete(2, start=5): 5 or 6, never 0 or 1.
    assert env.actions and set(env.actions) <= {5, 6}


def saved(tmp_path: Path) -> Path:
    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=3)
    for _ in range(3):
        theta = bo.ask()
        bo.tell(theta, float(-np.sum(np.square(theta))))
    path = tmp_path / "state.json"
    bo.save(path)
    return path


def test_a_checkpoint_changed_after_it_was_written_never_loads(tmp_path: Path, fault_report: Report) -> None:
    path = saved(tmp_path)
    assert bbk.BayesOpt.load(path).restored_exactly
    text = path.read_text()
    document = json.loads(text)
    assert document["version"] == 2 and document["checksum"].startswith("sha256:")
    # An edited value, a flipped digit in the middle of the file, a removed checksum.
    edited = json.loads(text)
    edited["observations"][0]["value"] += 1e-9
    flipped = text.replace(str(document["observations"][1]["value"]), str(document["observations"][1]["value"] * 2), 1)
    stripped = json.loads(text)
    del stripped["checksum"]
    changed = [
        ("edited", json.dumps(edited)),
        ("flipped", flipped),
        ("stripped", json.dumps(stripped)),
    ]
    for name, content in changed:
        target = tmp_path / f"{name}.json"
        target.write_text(content)
        with pytest.raises(ValueError, match="checksum"):
            bbk.BayesOpt.load(target)
    # Only the layout changed (whitespace): the content is intact, and it loads exactly.
    pretty = tmp_path / "pretty.json"
    pretty.write_text(json.dumps(document, indent=2))
    assert bbk.BayesOpt.load(pretty).restored_exactly
    cases = len(changed) + 1
    fault_report("a checkpoint changed after bbk wrote it (edited, flipped, stripped, reformatted)", cases, cases)


def test_a_version_1_checkpoint_loads_but_is_not_known_to_be_exact(tmp_path: Path, fault_report: Report) -> None:
    document = json.loads(saved(tmp_path).read_text())
    del document["checksum"]
    document["version"] = 1
    old = tmp_path / "v1.json"
    old.write_text(json.dumps(document))
    loaded = bbk.BayesOpt.load(old)
    assert len(loaded) == 3 and not loaded.restored_exactly
    fault_report("a version-1 checkpoint (no checksum)", 1, 1)


def test_a_checkpoint_beyond_a_limit_is_refused_at_once(tmp_path: Path, fault_report: Report) -> None:
    import time

    document = json.loads(saved(tmp_path).read_text())
    del document["checksum"]
    document["version"] = 1
    # A DIRECT budget of 10^12 once made load hang; a refit of 10^9 starts, likewise.
    beyond = [
        ("inner", {"variant": "direct-l", "budget": 10**12}),
        ("refit", {"every": {"every": 1, "starts": 10**9, "evaluations_per_start": 500}}),
    ]
    for field, value in beyond:
        changed = json.loads(json.dumps(document))
        changed["spec"][field] = value
        path = tmp_path / f"limit-{field}.json"
        path.write_text(json.dumps(changed))
        started = time.monotonic()
        with pytest.raises(ValueError, match="exceeds the maximum"):
            bbk.BayesOpt.load(path)
        assert time.monotonic() - started < 2.0
    fault_report("a checkpoint holding a count beyond its limit", len(beyond), len(beyond))


def interrupted_after(delay: float, call: Callable[[], object]) -> float:
    """Calls ``call`` with a SIGALRM handler that raises KeyboardInterrupt (as Ctrl-C does) armed to
    fire after ``delay`` seconds; the call must raise it. Returns the seconds from the signal to the
    exception."""
    import signal
    import time

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, delay)
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            call()
        return time.monotonic() - started - delay
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_ctrl_c_interrupts_a_long_ask_and_leaves_the_optimiser_unchanged(tmp_path: Path, fault_report: Report) -> None:
    # An ask of seconds whatever DIRECT does: 400 observations make each acquisition evaluation O(400²),
    # and the ask refits first. A large DIRECT budget alone is not enough: DIRECT-L stops when the best
    # rectangle's volume falls below 1e-16, which on 12 observations came after 0.26 s, before the signal.
    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 4, kernel="se", seed=5, initial_points=3, direct_budget=10**6)
    for _ in range(400):
        theta = bo.ask() if len(bo) < 3 else np.random.default_rng(len(bo)).uniform(-1, 1, 4)
        bo.tell(theta, float(-np.sum(np.square(theta))))
    before = tmp_path / "before.json"
    bo.save(before)
    late = interrupted_after(0.3, bo.ask)
    assert late < 2.0, f"the ask took {late:.1f} s to notice the signal"
    # Unchanged: the same checkpoint bytes (observations, model, pending set, generator).
    after = tmp_path / "after.json"
    bo.save(after)
    assert after.read_bytes() == before.read_bytes()
    assert len(bo.pending) == 0
    fault_report("Ctrl-C during ask()", 1, 1)


def test_ctrl_c_interrupts_a_long_load(tmp_path: Path, fault_report: Report) -> None:
    # A version-1 checkpoint (no checksum, so it can be written here) of 9 000 observations told after
    # one fit: restoring appends each to the factorisation, O(n²) apiece, many seconds in all.
    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=3)
    bo.tell(bo.ask(), 0.0)
    path = tmp_path / "large.json"
    bo.save(path)
    document = json.loads(path.read_text())
    del document["checksum"]
    document["version"] = 1
    rng = np.random.default_rng(4)
    document["observations"] = [
        {"theta": list(theta), "value": float(-np.sum(np.square(theta))), "trajectories": None}
        for theta in rng.uniform(-1, 1, (9000, 2))
    ]
    document["model"]["refitted_at"] = 1
    path.write_text(json.dumps(document))
    late = interrupted_after(0.5, lambda: bbk.BayesOpt.load(path))
    assert late < 2.0, f"the load took {late:.1f} s to notice the signal"
    # Nothing is left armed: the next load runs to its end.
    small = tmp_path / "small.json"
    bo.save(small)
    assert len(bbk.BayesOpt.load(small)) == 1
    fault_report("Ctrl-C during BayesOpt.load()", 1, 1)


def test_ctrl_c_interrupts_a_long_gp_fit_and_keeps_the_previous_model(fault_report: Report) -> None:
    rng = np.random.default_rng(6)
    X = rng.uniform(-1, 1, (1500, 3))
    y = np.sin(3 * X).sum(axis=1)
    gp = bbk.GaussianProcess("se", n_restarts=200, max_evaluations_per_start=1000, seed=1)
    gp.fit(X[:20], y[:20], optimize=False)
    before = gp.predict(X[:5])
    late = interrupted_after(0.5, lambda: gp.fit(X, y, optimize=True))
    assert late < 2.0, f"the fit took {late:.1f} s to notice the signal"
    np.testing.assert_array_equal(gp.predict(X[:5]), before)
    fault_report("Ctrl-C during GaussianProcess.fit()", 1, 1)


def test_ctrl_c_interrupts_policy_search_and_its_checkpoint_stays_whole(tmp_path: Path, fault_report: Report) -> None:
    checkpoint = tmp_path / "search.json"
    env = bbk.envs.make("cartpole")
    # Asks of a million DIRECT evaluations after the initial design: the signal comes during one.
    call = lambda: bbk.policy_search(env, episodes=40, seed=7, checkpoint=checkpoint, direct_budget=10**6)
    late = interrupted_after(1.0, call)
    assert late < 2.0, f"policy_search took {late:.1f} s to notice the signal"
    restored = bbk.BayesOpt.load(checkpoint)
    assert len(restored) >= 1 and restored.restored_exactly
    fault_report("Ctrl-C during policy_search()", 1, 1)


def test_arguments_that_do_not_apply_to_the_kernel_and_missing_fields_are_errors(
    tmp_path: Path, fault_report: Report
) -> None:
    with pytest.raises(ValueError, match="alpha applies to"):
        bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", alpha=2.0)
    with pytest.raises(ValueError, match="rho applies to"):
        bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, kernel="behavior", rho=[1.0, 1.0])
    # A behaviour-kernel checkpoint without its alpha: refused, not silently fitted.
    bo = bbk.BayesOpt(bbk.Policy.logistic(2), [(-1, 1)] * 2, seed=1)
    path = tmp_path / "behavior.json"
    bo.save(path)
    document = json.loads(path.read_text())
    del document["spec"]["kernel"]["alpha"]
    del document["checksum"]
    document["version"] = 1
    path.write_text(json.dumps(document))
    with pytest.raises(ValueError, match="alpha"):
        bbk.BayesOpt.load(path)
    fault_report("a checkpoint with a field missing (the behaviour kernel's alpha)", 1, 1)


KILLED_SEARCH = """
import json, sys
import bbk
result = bbk.policy_search(bbk.envs.make("arm"), episodes=40, seed=7, checkpoint=sys.argv[1])
print(json.dumps([[r.episode, r.episode_return, r.length] for r in result.records]))
"""


def test_policy_search_killed_twenty_times_resumes_to_the_uninterrupted_search(
    tmp_path: Path, fault_report: Report
) -> None:
    import os
    import random
    import subprocess
    import sys
    import time

    checkpoint = tmp_path / "search.json"
    moments = random.Random(12)
    kills = 0
    whole_after = 0
    output = None
    while output is None:
        child = subprocess.Popen(
            [sys.executable, "-c", KILLED_SEARCH, str(checkpoint)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # Kill at a random moment after this attempt saved something new (so every attempt makes
        # progress): mid-episode, mid-ask or mid-save.
        saved = checkpoint.stat().st_mtime_ns if checkpoint.exists() else None
        while child.poll() is None:
            now = checkpoint.stat().st_mtime_ns if checkpoint.exists() else None
            if now != saved:
                time.sleep(moments.uniform(0.0, 0.05))
                break
            time.sleep(0.005)
        if child.poll() is None:
            child.kill()
            child.wait()
            kills += 1
            # Each kill leaves the last checkpoint written whole: it loads, and exactly.
            try:
                whole_after += bbk.BayesOpt.load(checkpoint).restored_exactly if checkpoint.exists() else 1
            except (ValueError, OSError) as e:
                print(f"after kill {kills}: {e}")
        else:
            stdout, stderr = child.communicate()
            assert child.returncode == 0, stderr
            output = stdout
        assert kills < 200, "the search never finished"
    assert kills >= 20, f"only {kills} kills"
    whole = bbk.policy_search(bbk.envs.make("arm"), episodes=40, seed=7)
    expected = [[r.episode, r.episode_return, r.length] for r in whole.records]
    # No temporary file of a killed attempt is left beside the checkpoint.
    clean = sorted(p.name for p in tmp_path.iterdir()) == ["search.json"]
    same = json.loads(output) == expected
    fault_report("kill policy_search(checkpoint=)", whole_after + (same and clean), kills + 1)
    assert same, f"after {kills} kills"
    assert clean, os.listdir(tmp_path)
    assert whole_after == kills, f"{kills - whole_after} kills left a checkpoint that does not load exactly"


def test_save_and_load_touch_only_regular_files(tmp_path: Path, fault_report: Report) -> None:
    import os
    import time

    bo = bbk.BayesOpt(bounds=[(-1, 1)] * 2, kernel="se", seed=2)
    bo.tell(bo.ask(), 1.0)
    # A device node, a FIFO, a symbolic link, a directory: save refuses each and replaces nothing.
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    target = tmp_path / "real.json"
    target.write_text("keep me")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    for path in [Path("/dev/full"), fifo, link, tmp_path]:
        with pytest.raises(OSError, match="not a regular file"):
            bo.save(path)
    assert target.read_text() == "keep me" and fifo.exists() and link.is_symlink()
    assert Path("/dev/full").is_char_device()
    # Load refuses them too, at once: no endless read of /dev/zero, no wait on a FIFO.
    started = time.monotonic()
    for path in [Path("/dev/zero"), fifo, link]:
        with pytest.raises(OSError, match="not a regular file"):
            bbk.BayesOpt.load(path)
    assert time.monotonic() - started < 2.0
    # A regular file too large to be a checkpoint is refused by its size, before it is read.
    huge = tmp_path / "huge.json"
    with open(huge, "wb") as f:
        f.truncate(3 << 30)  # sparse: 3 GiB of nothing
    with pytest.raises(ValueError, match="more than a checkpoint may hold"):
        bbk.BayesOpt.load(huge)
    # Refused by save: a device, a FIFO, a symlink, a directory; by load: /dev/zero, a FIFO, a
    # symlink, a 3 GiB file.
    fault_report("save and load of what is not a regular checkpoint file", 8, 8)
