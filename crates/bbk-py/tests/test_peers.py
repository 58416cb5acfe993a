"""The peers end to end: ``bbk-cli experiment --external botorch,pycma,optuna`` waits for them,
``benches/peers/experiment.py`` writes them through the wheel, and the rerun aggregates, pairs and
plots them with bbk's methods. Skipped without the peers' packages (``benches/peers/requirements.txt``);
CI installs them and fails if this file skips."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

import bbk.experiment as ex

from conftest import WORKSPACE, run_cli

for package in ("botorch", "cma", "optuna"):
    pytest.importorskip(package, reason=f"{package} is not installed (benches/peers/requirements.txt)")

PEERS = ["botorch", "pycma", "optuna"]
ENVS = ["cartpole", "arm"]
RUNS, EPISODES, SEED = 2, 12, 4
ARGS = [
    "experiment", "--quiet", "--env", ",".join(ENVS), "--methods", "random,se",
    "--external", ",".join(PEERS), "--runs", str(RUNS), "--episodes", str(EPISODES),
    "--seed", str(SEED),
]  # fmt: skip
SCRIPT = WORKSPACE / "benches" / "peers" / "experiment.py"


def peers(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), str(out), *args],
        cwd=WORKSPACE,
        capture_output=True,
        text=True,
        check=False,
    )


def run_files(out: Path, method: str) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted((out / "runs").glob(f"*/{method}/*.csv"))}


def test_the_peers_run_through_the_wheel_and_join_the_summary_the_pairs_and_the_figures(
    tmp_path: Path,
) -> None:
    out = tmp_path / "quick"
    waiting = run_cli(*ARGS, "--out", str(out))
    assert waiting.returncode == 3, waiting.stderr
    for method in PEERS:
        for env in ENVS:
            assert f"{method} on {env} (runs 0-{RUNS - 1})" in waiting.stderr
    assert "benches/peers/experiment.py" in waiting.stderr
    assert not (out / "summary.csv").exists()

    # bbk's lock: while another process holds it, the script refuses (exit 2, naming it).
    with open(out / ".bbk-lock", "a+") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        refused = peers(out)
    assert refused.returncode == 2 and "is writing there" in refused.stderr, refused.stderr
    assert not run_files(out, "botorch")
    # A method the experiment does not list is bad input.
    assert peers(out, "--methods", "hyperopt").returncode == 2

    # A temporary file of a killed writer is removed, as bbk removes its own.
    stale = out / "runs" / "arm" / "botorch" / ".0.csv.bbk-tmp-999999999"
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_text("half a run")
    written = peers(out, "--jobs", "2")
    assert written.returncode == 0, written.stderr
    assert not stale.exists()
    assert f"{len(ENVS) * len(PEERS) * RUNS} run(s) to do" in written.stdout

    # Common random numbers and bbk's execution: every θ a peer chose, run again through a ThetaRun
    # with run r's seed, gives the file byte for byte; every θ is inside the box.
    for method in PEERS:
        files = run_files(out, method)
        assert len(files) == len(ENVS) * RUNS, method
        for path, text in files.items():
            env, run = path.parts[-3], int(path.stem)
            replay = ex.ThetaRun(env, ex.run_seed(SEED, env, run))
            lines = text.decode().splitlines()
            assert len(lines) == EPISODES + 1
            for line in lines[1:]:
                replay.episode([float(v) for v in line.split(",")[5:]])
            assert replay.csv().encode() == text, path
            assert (out / "timings" / env / method / f"{run}.seconds").exists()
        # Not the same θ's every run: the peers' own randomness comes from the run seed.
        thetas = {f.decode().splitlines()[1] for f in files.values()}
        assert len(thetas) > 1, method

    # Resumable and deterministic: nothing to do on a rerun; a deleted run comes back byte for byte.
    before = run_files(out, "botorch") | run_files(out, "pycma") | run_files(out, "optuna")
    again = peers(out)
    assert again.returncode == 0 and "0 run(s) to do" in again.stdout, again.stdout
    for method in PEERS:
        (out / "runs" / "arm" / method / "1.csv").unlink()
    redone = peers(out)
    assert redone.returncode == 0 and f"{len(PEERS)} run(s) to do" in redone.stdout
    assert run_files(out, "botorch") | run_files(out, "pycma") | run_files(out, "optuna") == before

    # The rerun of bbk-cli aggregates, pairs and plots the peers with bbk's methods.
    done = run_cli(*ARGS, "--out", str(out))
    assert done.returncode == 0, done.stderr
    methods = ["random", "se", *PEERS]
    summary = (out / "summary.csv").read_text().splitlines()
    for env in ENVS:
        for method in methods:
            rows = [r for r in summary if r.startswith(f"{env},{method},")]
            assert len(rows) == EPISODES, (env, method)
            assert rows[0].split(",")[3] == str(RUNS)
    paired = [r.split(",") for r in (out / "paired.csv").read_text().splitlines()[1:]]
    pairs = {(r[0], r[2], r[3]) for r in paired}
    for env in ENVS:
        for i, a in enumerate(methods):
            for b in methods[i + 1 :]:
                assert (env, a, b) in pairs, (env, a, b)
    for env in ENVS:
        svg = (out / f"{env}.svg").read_text()
        for method in methods:
            assert f">{method}</text>" in svg or f">\n{method}\n</text>" in svg, (env, method)
    assert os.path.exists(out / "experiment.json")
