"""Shared helpers of the simulator tests. The G1 model must be fetched first (tests/sim/fetch_model.py)."""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (headsim does the same)

from headsim import model as M


def pytest_collection_modifyitems(config, items):
    try:
        M.model_dir()
    except M.ModelError as exc:
        skip = pytest.mark.skip(reason=str(exc))
        for item in items:
            if "tests/sim/" in str(item.fspath):
                item.add_marker(skip)
