"""pytest fixtures of the harness (loaded by ``tests/conftest.py``).

- ``ros_domain_id``: a ROS_DOMAIN_ID of its own for each test (also set in ``os.environ`` for the test).
- ``dds``: a :class:`harness.dds.Client` (or the rclpy backend, see :func:`harness.backend.client`) on it.
- ``procs``: a :class:`harness.procs.ProcessGroup` on it; everything it started is stopped after the test.
- ``headctl``: the built ``headctl`` executable (the test is skipped when it is not built).
- marker ``dds``: the test sends DDS traffic; it is skipped outside a private network namespace
  (``scripts/test`` makes one) unless ``HEAD_ALLOW_HOST_NETWORK=1``.
"""

from __future__ import annotations

import os

import pytest

from . import netns, procs as procs_mod


def pytest_configure(config):
    config.addinivalue_line("markers", "dds: sends DDS traffic; needs a private network namespace (scripts/test)")


def _network_ok() -> tuple[bool, str]:
    if netns.inside() or os.environ.get("HEAD_ALLOW_HOST_NETWORK") == "1":
        return True, ""
    return False, (
        "DDS test outside a private network namespace: run `bash scripts/test`, or "
        "`python -m harness.netns -- pytest tests/` (HEAD_ALLOW_HOST_NETWORK=1 to use the host network)"
    )


def pytest_collection_modifyitems(config, items):
    ok, why = _network_ok()
    if ok:
        return
    skip = pytest.mark.skip(reason=why)
    for item in items:
        if "dds" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def ros_domain_id(monkeypatch) -> int:
    d = procs_mod.next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "1")
    return d


@pytest.fixture
def dds(ros_domain_id):
    from .backend import client

    c = client(ros_domain_id)
    yield c
    c.close()


@pytest.fixture
def procs(ros_domain_id):
    group = procs_mod.ProcessGroup(ros_domain_id)
    yield group
    group.stop_all()


def require_executable(name: str):
    """The built executable ``name``; skips the test (naming what to build) when it is missing."""
    exe = procs_mod.find_executable(name)
    if exe is None:
        pytest.skip(f"`{name}` is not built (cargo build --release --workspace; looked in "
                    f"{', '.join(map(str, procs_mod.bin_dirs()))})")
    return exe


@pytest.fixture
def headctl():
    return require_executable("headctl")
