"""End-to-end deliveries in the simulator (kinematic mode): one trial per room, the same trial with `navigation`
replaced by the Python plug-in node (launch_configs/sim_plugin_navigation.yaml), and two faults: point_tracker killed
mid-walk (the launcher respawns it; the delivery recovers or stops with the reason) and estop mid-walk (the bridge
damps at once, the action stops).

The room trials are the ones that succeeded in every run of session 4 (kitchen_l2_counter_front 6 of 6,
lab_l3_cabinet_top 9 of 9; with the plug-in navigation 2 of 3, the failure a border-pixel bug of the arbiter fixed
since). Other trials still fail some runs (README.md's 24-trial table); `tests/e2e/bench_delivery.py` measures
them all.

Each test runs the whole graph with ``headctl launch`` and judges from the simulator's ground truth (delivery.py):
about 20-40 s wall each on a 2-core machine. The simulation runs in lockstep (launch_configs/sim.yaml), so a loaded
machine gives the same run, later: no trial is retried.

Run: PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python -m pytest tests/e2e/test_delivery.py
"""
from __future__ import annotations

import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

from harness.pytest_plugin import require_executable

sys.path.insert(0, str(Path(__file__).resolve().parent))  # importlib import mode: the runner is a sibling file
import delivery  # noqa: E402

pytestmark = pytest.mark.dds

SIM_LAUNCH = delivery.REPO_ROOT / "launch_configs" / "sim.yaml"
PLUGIN_LAUNCH = delivery.REPO_ROOT / "launch_configs" / "sim_plugin_navigation.yaml"
#: One trial per room: a delivery that must succeed, furniture untouched.
ROOM_TRIALS = {"kitchen": "kitchen_l2_counter_front", "lab": "lab_l3_cabinet_top"}
#: The trial the faults are injected into (a kitchen table after a short walk: about 20 s wall each).
FAULT_TRIAL = "kitchen_l2_table_mid"
#: Sim seconds of walking before a fault is injected (the trial's NAVIGATING phase lasts about 10 s).
FAULT_AFTER_S = 3.0
#: How soon g1_bridge must report DAMPING after an estop, wall seconds (DESIGN.md: on the next LowCmd; the
#: allowance covers DDS delivery and the harness's own polling on a loaded machine).
ESTOP_TO_DAMPING_S = 0.5


@pytest.fixture(autouse=True)
def _graph_built():
    for exe in ("headctl", "g1_bridge", "whole_body_controller", "point_tracker", "reaching", "navigation",
                "arbiter"):
        require_executable(exe)


def _pid_of(lines, node: str) -> int:
    pids = [int(m.group(1)) for line in lines
            if (m := re.search(rf"\[{node}-\d+\]: process started with pid \[(\d+)\]", line))]
    assert pids, f"no {node} in the launch output"
    return pids[-1]


def _assert_delivered(r: delivery.TrialResult) -> None:
    assert r.collisions == [], f"touched {r.collisions}"
    assert r.outcome == "success", f"{r.outcome}: {r.reason}; phases {r.phases}"
    assert r.action_success, r.action_reason
    assert r.time_to_reach_s is not None and r.time_to_reach_s <= 60.0, r.time_to_reach_s
    assert [p[1] for p in r.phases][-2:] == ["REACHING", "SUCCEEDED"], r.phases


@pytest.mark.parametrize("room", sorted(ROOM_TRIALS))
def test_a_delivery_in_each_room_reaches_the_target_without_touching_furniture(room, tmp_path, ros_domain_id):
    r = delivery.run_trial(ROOM_TRIALS[room], tmp_path, SIM_LAUNCH, record_bag=False, video=False, plot=False,
                           domain_id=ros_domain_id)
    _assert_delivered(r)


def test_the_delivery_succeeds_with_navigation_replaced_by_the_python_plugin(tmp_path, ros_domain_id):
    r = delivery.run_trial(ROOM_TRIALS["lab"], tmp_path, PLUGIN_LAUNCH, record_bag=False, video=False, plot=False,
                           domain_id=ros_domain_id)
    log = (tmp_path / "launch.log").read_text()
    # The plug-in's own start line: the node named `navigation` was the Python walker, not the Rust node.
    assert "[navigation]: goal-bearing walker" in log, "the plug-in navigation did not run"
    _assert_delivered(r)


def test_point_tracker_killed_mid_walk_recovers_or_stops_with_reason(tmp_path, ros_domain_id):
    killed = {}

    def kill_tracker(ctx: delivery.TrialContext) -> None:
        if not killed and ctx.phase == "NAVIGATING" and ctx.t_s >= FAULT_AFTER_S:
            pid = _pid_of(ctx.launcher.lines, "point_tracker")
            os.kill(pid, signal.SIGKILL)
            killed["pid"], killed["t"] = pid, ctx.t_s

    r = delivery.run_trial(FAULT_TRIAL, tmp_path, SIM_LAUNCH, record_bag=False, video=False, plot=False,
                           domain_id=ros_domain_id, during=kill_tracker)
    assert killed, f"the fault was never injected: phases {r.phases}, {r.reason}"
    log = (tmp_path / "launch.log").read_text()
    assert _pid_of(log.splitlines(), "point_tracker") != killed["pid"], "the launcher did not respawn point_tracker"
    assert r.collisions == []
    if r.outcome != "success":  # stopping is allowed, but safely and saying why
        assert r.phases[-1][1] == "STOPPED", r.phases
        assert "track" in r.action_reason, r.action_reason


def test_estop_mid_walk_damps_the_bridge_at_once_and_stops_the_action(tmp_path, ros_domain_id):
    fault = {}

    def estop(ctx: delivery.TrialContext) -> None:
        if not fault and ctx.phase == "NAVIGATING" and ctx.t_s >= FAULT_AFTER_S:
            fault["state"] = ctx.client.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=50)
            pub = ctx.client.publisher("estop", "std_msgs/msg/Bool", "latched")
            pub.wait_for_subscribers(1, timeout=5.0)
            fault["sent"] = time.monotonic()
            pub.publish({"data": True})
            fault["pub"] = pub
            fault["state"].wait_for(lambda m: m.data.startswith("DAMPING"), timeout=10.0)
            fault["damping_after_s"] = time.monotonic() - fault["sent"]

    r = delivery.run_trial(FAULT_TRIAL, tmp_path, SIM_LAUNCH, record_bag=False, video=False, plot=False,
                           domain_id=ros_domain_id, during=estop)
    assert "sent" in fault, f"the estop was never sent: phases {r.phases}, {r.reason}"
    assert fault["damping_after_s"] < ESTOP_TO_DAMPING_S, fault
    assert r.phases[-1][1] == "STOPPED", r.phases
    assert "estop" in r.action_reason.lower(), r.action_reason
    assert not r.success
