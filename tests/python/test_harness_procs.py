"""harness.procs and harness.netns on plain Python child processes (no project binaries needed)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from harness import netns
from harness.procs import ProcessGroup, bin_dirs, find_executable, next_domain_id

TICKER = r"""
import signal, sys, time
if len(sys.argv) > 1 and sys.argv[1] == "stubborn":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
import os
print("domain", os.environ["ROS_DOMAIN_ID"], "localhost", os.environ["ROS_LOCALHOST_ONLY"], flush=True)
try:
    for i in range(1000):
        print("tick", i, flush=True)
        time.sleep(0.05)
except KeyboardInterrupt:
    print("stopping", flush=True)
    sys.exit(0)
"""


def test_output_is_collected_and_sigint_stops(tmp_path):
    group = ProcessGroup(domain_id=77)
    p = group.start([sys.executable, "-c", TICKER], name="ticker")
    assert p.wait_for_output(r"^domain 77 localhost 1$", timeout=10)
    assert p.wait_for_output(r"tick 3", timeout=10)
    code, took = p.stop(timeout=5)
    assert code == 0 and took < 2
    assert p.lines[-1] == "stopping"


def test_a_process_that_ignores_sigint_is_killed_after_the_timeout():
    group = ProcessGroup(domain_id=78)
    p = group.start([sys.executable, "-c", TICKER, "stubborn"], name="stubborn")
    p.wait_for_output("tick 1", timeout=10)
    code, took = p.stop(timeout=0.5)
    assert code == -9 and 0.5 <= took < 3


def test_waiting_for_output_of_a_dead_process_fails_fast():
    group = ProcessGroup(domain_id=79)
    p = group.start([sys.executable, "-c", "print('bye')"], name="short")
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="exited with 0"):
        p.wait_for_output("never printed", timeout=20)
    assert time.monotonic() - t0 < 5


def test_executables_are_found_in_head_bin_dir(tmp_path, monkeypatch):
    exe = tmp_path / "fake_node"
    exe.write_text("#!/bin/sh\necho fake\n")
    exe.chmod(0o755)
    monkeypatch.setenv("HEAD_BIN_DIR", str(tmp_path))
    assert bin_dirs() == [tmp_path]
    assert find_executable("fake_node") == exe
    assert find_executable("not_there") is None


def test_domain_ids_differ_and_keep_their_ports_out_of_the_ephemeral_range():
    ids = [next_domain_id() for _ in range(50)]
    assert len(set(ids)) == 50
    # Discovery ports 7400 + 250 * id (+ a few) stay below Linux's ephemeral range (32768 and up).
    assert all(0 <= i and 7400 + 250 * i + 250 < 32768 for i in ids)


def test_netns_has_only_a_multicast_loopback():
    ok, why = netns.available()
    if not ok:
        pytest.skip(f"no private network namespace here: {why}")
    out = subprocess.run(netns.wrap(["sh", "-c", "ip -o link; ip route; echo marker=$HEAD_NETNS"]),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    links = [line for line in out.stdout.splitlines() if ": " in line and "link/" in line]
    assert len(links) == 1 and " lo: " in links[0] and "MULTICAST" in links[0], out.stdout
    assert "224.0.0.0/4 dev lo" in out.stdout
    assert "marker=1" in out.stdout
