"""Shared helpers of the bbk test suite."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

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
