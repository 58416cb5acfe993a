"""Shared helpers of the bbk test suite."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Callable

import pytest

WORKSPACE = Path(__file__).resolve().parents[3]


def bbk_cli() -> list[str]:
    """The command that runs the workspace's bbk-cli: the release binary CI has already built, or
    ``cargo run --release`` (which builds it) when it is missing."""
    binary = WORKSPACE / "target" / "release" / "bbk-cli"
    if binary.exists():
        return [str(binary)]
    if shutil.which("cargo") is None:
        pytest.skip("neither target/release/bbk-cli nor cargo is available")
    return ["cargo", "run", "--quiet", "--release", "-p", "bbk-cli", "--"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        bbk_cli() + list(args),
        cwd=WORKSPACE,
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "RAYON_NUM_THREADS": "2"},
    )


@pytest.fixture
def fault_report() -> Callable[[str, int, int], None]:
    """Adds one part to the fault suite's report: of ``cases`` faults of this kind, ``held`` left
    bbk's promises intact. The report is the file named by ``BBK_FAULT_REPORT`` (one JSON line per
    part, shared with the Rust fault tests); CI sets it and ``.ci/fault_report.py`` prints the total.
    Without it nothing is written, and the tests still assert that every case held."""

    def report(part: str, held: int, cases: int) -> None:
        path = os.environ.get("BBK_FAULT_REPORT")
        if path:
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps({"part": part, "held": held, "cases": cases}) + "\n")

    return report
