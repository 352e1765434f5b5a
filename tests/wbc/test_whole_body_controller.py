"""Scenario tests of `whole_body_controller` over DDS with harness peers playing the robot state.

Both backends: `onnx` (a seeded policy of the paper's architecture built by export_policy.py) and `ik`
(which must refuse to start when no kinematic simulator listens on sim/base_pose_command).
"""
from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

HERE = Path(__file__).resolve().parent
JOINTS = [
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint", "right_hip_pitch_joint", "right_hip_roll_joint",
    "right_hip_yaw_joint", "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint", "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint", "left_wrist_roll_joint",
    "left_wrist_pitch_joint", "left_wrist_yaw_joint", "right_shoulder_pitch_joint", "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint", "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
]


class RobotState:
    """Publishes joint_states, imu and localization/head_pose at 100 Hz."""

    def __init__(self, dds):
        self.js = dds.publisher("joint_states", "sensor_msgs/msg/JointState", "sensor")
        self.imu = dds.publisher("imu", "sensor_msgs/msg/Imu", "sensor")
        self.head = dds.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
        self.q = [0.0] * 29
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2)

    def _run(self):
        while not self._stop.is_set():
            self.js.publish({"name": JOINTS, "position": self.q, "velocity": [0.0] * 29, "effort": []})
            self.imu.publish({"orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
            self.head.publish({"header": {"frame_id": "world"},
                               "pose": {"position": {"x": 0.0, "y": 0.0, "z": 1.193}, "orientation": {"w": 1.0}}})
            time.sleep(0.01)


def targets(x: float = 0.0):
    def pose(px, py, pz):
        return {"position": {"x": px, "y": py, "z": pz}, "orientation": {"w": 1.0}}
    return {"header": {"frame_id": "world"}, "head": pose(0.004 + x, 0.0, 1.637),
            "left_hand": pose(0.3 + x, 0.15, 0.9), "right_hand": pose(0.3 + x, -0.15, 0.9), "source": 0}


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    d = tmp_path_factory.mktemp("policy")
    subprocess.run([sys.executable, str(HERE / "export_policy.py"), str(d / "p.onnx"), "--normalizer",
                    str(d / "n.yaml"), "--small"], check=True)
    return d / "p.onnx", d / "n.yaml"


def test_onnx_backend_tracks_targets_and_stops_on_estop_and_disable(dds, procs, policy):
    require_executable("whole_body_controller")
    model, norm = policy
    cmds = dds.subscribe("joint_command", "head_msgs/msg/JointCommand", "reliable", keep=2000)
    diag = dds.subscribe("wbc/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    tpub = dds.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable")
    estop = dds.publisher("estop", "std_msgs/msg/Bool", "latched")
    with RobotState(dds):
        proc = procs.node("whole_body_controller", ros_args=["-p", "backend:=onnx", "-p", f"model_path:={model}",
                                                             "-p", f"normalizer_path:={norm}"])
        try:
            first = cmds.wait_for(timeout=60)
        except TimeoutError as e:
            raise AssertionError(proc.output) from e
        assert list(first.name) == JOINTS
        assert len(first.position) == 29 and all(math.isfinite(p) for p in first.position)
        assert list(first.kp)[3] == 150.0 and list(first.kd)[15] == 12.0  # deployed gains by default
        tpub.publish(targets(0.2))
        # The ~30 Hz stream goes on.
        n = cmds.count
        time.sleep(1.0)
        assert 15 <= cmds.count - n <= 45, cmds.count - n
        # A NaN target is dropped and counted, the stream goes on.
        bad = targets()
        bad["head"]["position"]["x"] = float("nan")
        tpub.publish(bad)

        def dropped(a):
            return any(kv.key.endswith("non_finite") and int(kv.value) >= 1 for s in a.status for kv in s.values)

        diag.wait_for(dropped, timeout=5)
        estop.publish({"data": True})
        time.sleep(0.3)
        n = cmds.count
        time.sleep(0.5)
        assert cmds.count == n, "no joint_command while estop is set"
        estop.publish({"data": False})
        cmds.wait_for(start=cmds.count, timeout=5)
        r = dds.service_call("wbc/enable", "std_srvs/srv/SetBool", {"data": False}, timeout=10)
        assert r.success
        time.sleep(0.3)
        n = cmds.count
        time.sleep(0.5)
        assert cmds.count == n, "no joint_command while disabled"
        code, took = proc.stop(timeout=5)
        assert code == 0 and took < 1.0, (code, took, proc.output)


def test_onnx_backend_stops_publishing_on_stale_state(dds, procs, policy):
    require_executable("whole_body_controller")
    model, norm = policy
    cmds = dds.subscribe("joint_command", "head_msgs/msg/JointCommand", "reliable", keep=2000)
    with RobotState(dds) as state:
        procs.node("whole_body_controller", ros_args=["-p", "backend:=onnx", "-p", f"model_path:={model}",
                                                      "-p", f"normalizer_path:={norm}"])
        cmds.wait_for(timeout=60)
        state._stop.set()
        time.sleep(0.8)
        n = cmds.count
        time.sleep(0.5)
        assert cmds.count == n, "stale robot state: the bridge's watchdog must see silence"


def test_ik_backend_refuses_without_the_kinematic_simulator(procs):
    require_executable("whole_body_controller")
    proc = procs.node("whole_body_controller", ros_args=["-p", "backend:=ik", "-p", "sim_check_timeout_s:=0.5"])
    code = proc.wait(timeout=20)
    assert code != 0
    assert "refusing to start" in proc.output


def test_ik_backend_drives_base_and_joints_towards_targets(dds, procs):
    require_executable("whole_body_controller")
    base = dds.subscribe("sim/base_pose_command", "geometry_msgs/msg/PoseStamped", "reliable", keep=2000)
    cmds = dds.subscribe("joint_command", "head_msgs/msg/JointCommand", "reliable", keep=2000)
    tpub = dds.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable")
    # From the all-zero joint state (knees straight) the robot state arrives far faster than the control
    # period: the first tick must still come (it once never did, see control_ticks in main.rs).
    with RobotState(dds):
        proc = procs.node("whole_body_controller", ros_args=["-p", "backend:=ik", "-p", "sim_check_timeout_s:=30"])
        try:
            base.wait_for(timeout=60)
        except TimeoutError as e:
            raise AssertionError(proc.output) from e
        cmds.wait_for(timeout=10)
        for _ in range(20):
            tpub.publish(targets(0.3))
            time.sleep(0.05)
        # The base moves forward towards the head target.
        base.wait_for(lambda m: m.pose.position.x > 0.1, timeout=10)


def test_ik_backend_says_once_which_inputs_it_waits_for(dds, procs):
    require_executable("whole_body_controller")
    base = dds.subscribe("sim/base_pose_command", "geometry_msgs/msg/PoseStamped", "reliable", keep=2000)
    proc = procs.node("whole_body_controller", ros_args=["-p", "backend:=ik", "-p", "sim_check_timeout_s:=30"])
    waiting = r"waiting for joint_states \(nothing received yet\), localization/head_pose \(nothing received yet\)"
    proc.wait_for_output(waiting, timeout=30)
    time.sleep(1.5)  # many ticks, one line
    assert proc.count_output(waiting) == 1, proc.output
    assert base.count == 0, "nothing published without robot state"
    with RobotState(dds):
        proc.wait_for_output("robot state complete", timeout=10)
        base.wait_for(timeout=10)
        proc.wait_for_output("no wbc/targets yet: holding the measured pose", timeout=5)
