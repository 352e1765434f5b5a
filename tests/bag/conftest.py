"""Fixtures of the bag tests: the `bag` command (``headctl bag`` when headctl has the verb, else the
stand-alone ``head-bag`` of the same library) and the example programs of nodes/bag."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import List

import pytest

from harness import procs as procs_mod

BUILD_HINT = "cargo build --release -p bag --bins --examples (and -p headctl)"


def _find(name: str, sub: str = "") -> Path | None:
    for d in procs_mod.bin_dirs():
        p = d / sub / name if sub else d / name
        if p.is_file() and os.access(p, os.X_OK):
            return p
    return None


@pytest.fixture(scope="session")
def bag_cmd() -> List[str]:
    """argv prefix of the bag verbs: ``[headctl, bag]`` or ``[head-bag]``."""
    headctl = _find("headctl")
    if headctl is not None:
        r = subprocess.run([str(headctl), "bag", "--help"], capture_output=True, text=True, timeout=30)
        if r.returncode == 0 and "record" in r.stdout:
            return [str(headctl), "bag"]
    head_bag = _find("head-bag")
    if head_bag is None:
        pytest.skip(f"neither `headctl bag` nor `head-bag` is built ({BUILD_HINT})")
    return [str(head_bag)]


@pytest.fixture(scope="session")
def example():
    """Path of a built example of nodes/bag."""

    def get(name: str) -> Path:
        p = _find(name, "examples")
        if p is None:
            pytest.skip(f"example `{name}` is not built ({BUILD_HINT})")
        return p

    return get
