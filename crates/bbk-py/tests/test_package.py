"""The installed package: version, typing markers, public names."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import bbk
from conftest import WORKSPACE


def test_version_matches_the_crate_and_the_distribution() -> None:
    cargo = (WORKSPACE / "Cargo.toml").read_text()
    workspace_version = re.search(r'\[workspace\.package\][^\[]*?version\s*=\s*"([^"]+)"', cargo, re.S)
    assert workspace_version is not None
    assert bbk.__version__ == workspace_version.group(1)
    assert importlib.metadata.version("bbk") == bbk.__version__


def test_typing_markers_are_installed() -> None:
    package = Path(bbk.__file__).parent
    assert (package / "py.typed").exists()
    assert (package / "_bbk.pyi").exists()


def test_every_public_name_exists_and_is_documented() -> None:
    for name in bbk.__all__:
        value = getattr(bbk, name)
        if name != "__version__":
            assert (value.__doc__ or "").strip(), f"bbk.{name} has no docstring"
    for name in ["make", "names", "rollout"]:
        assert (getattr(bbk.envs, name).__doc__ or "").strip(), name
