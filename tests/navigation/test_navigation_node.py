"""Scenario tests of the `navigation` node over DDS. The harness plays the navigation camera
(camera_info, images), the tracker (point_tracker/track) and localization (localization/head_pose)
and checks navigation/plan, navigation/targets and navigation/diagnostics. The expected bearing is
computed here from the URDF's joint origins and the pinhole model (not from the node's code).

Run: PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python -m pytest tests/navigation
"""
from __future__ import annotations

import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_synthetic_nav_model as synth  # noqa: E402
import navhelpers as nh  # noqa: E402
from harness.periodic import Periodic  # noqa: E402
from harness.pytest_plugin import require_executable  # noqa: E402

pytestmark = pytest.mark.dds

WIDTH, HEIGHT, F = 640, 480, 320.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2
HEAD_XYZ = np.array([1.0, 2.0, 0.8])
HEAD_YAW = 0.3
GOAL_PX = (CX + 160.0, CY)  # 160 px right of the centre
SOURCE_NAVIGATION, SOURCE_HOLD = 0, 3
MAX_SPEED, STEP_S, MAX_LEAD_M = 0.3, 0.5, 0.3
# Generous timeouts: the Python peer publishes from a thread on a loaded machine.
NODE_ARGS = ["-p", "track_timeout_s:=2.0", "-p", "head_pose_timeout_s:=2.0", "-p", "image_timeout_s:=2.0"]


def head_msg(xyz=HEAD_XYZ, yaw=HEAD_YAW):
    q = nh.quat_xyzw_of(nh.rot_z(yaw))
    return {"header": {"frame_id": "world"}, "pose": {"position": dict(zip("xyz", map(float, xyz))),
                                                      "orientation": dict(zip("xyzw", q))}}


class Inputs(Periodic):
    """Publishes camera_info, track, head pose (and optionally images) at 20 Hz in a thread."""

    def __init__(self, dds, image_rgb=None):
        super().__init__(period_s=0.05)
        self.info = dds.publisher("nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
        self.track = dds.publisher("point_tracker/track", "head_msgs/msg/TrackedPoint", "sensor")
        self.head = dds.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
        self.image = dds.publisher("nav_camera/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.image_rgb = image_rgb
        self.visible = True
        self.nan_head_poses = 0

    def tick(self):
        header = {"frame_id": "nav_camera_optical_frame"}
        self.info.publish({"header": header, "width": WIDTH, "height": HEIGHT,
                           "k": [F, 0.0, CX, 0.0, F, CY, 0.0, 0.0, 1.0]})
        if self.nan_head_poses > 0:
            self.nan_head_poses -= 1
            self.head.publish(head_msg(xyz=[math.nan, 2.0, 0.8]))
        else:
            self.head.publish(head_msg())
        if self.image_rgb is not None:
            self.image.publish({"header": header, "width": WIDTH, "height": HEIGHT, "encoding": "rgb8",
                                "step": WIDTH * 3, "data": self.image_rgb.tobytes()})
        self.track.publish({"header": header, "x": GOAL_PX[0], "y": GOAL_PX[1], "visible": self.visible,
                            "confidence": 0.9 if self.visible else 0.0, "query_id": 1})


def eye_world():
    return HEAD_XYZ + nh.rot_z(HEAD_YAW) @ nh.nav_camera_in_head()


def head_track_world():
    return HEAD_XYZ + nh.rot_z(HEAD_YAW) @ nh.head_track_in_head()


def expected_bearing():
    d_optical = np.array([(GOAL_PX[0] - CX) / F, (GOAL_PX[1] - CY) / F, 1.0])
    d = nh.rot_z(HEAD_YAW) @ nh.OPTICAL_IN_BODY @ d_optical
    return math.atan2(d[1], d[0])


def xyz(p):
    return np.array([p.x, p.y, p.z])


def diagnostics_values(array):
    return {kv.key: kv.value for status in array.status for kv in status.values}


def test_walks_towards_the_goal_holds_when_the_track_is_lost_and_counts_a_nan_head_pose(dds, procs):
    exe = require_executable("navigation")
    plans = dds.subscribe("navigation/plan", "nav_msgs/msg/Path", "reliable", keep=1000)
    targets = dds.subscribe("navigation/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=5000)
    diagnostics = dds.subscribe("navigation/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    with Inputs(dds) as inputs:
        node = procs.node(exe.name, ros_args=NODE_ARGS)
        node.wait_for_output("navigation with the geometric backend", timeout=30)
        plan = plans.wait_for(lambda m: len(m.poses) == 10, timeout=20)
        node.wait_for_output("navigating", timeout=10)

        # The plan: world frame, 10 eye poses step_s apart, walking along the goal's bearing at the
        # speed limit (no depth: the distance is unknown), eye height kept, turning towards the goal.
        assert plan.header.frame_id == "world"
        stamps = [p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in plan.poses]
        assert np.allclose(np.diff(stamps), STEP_S, atol=1e-6)
        walked = xyz(plan.poses[-1].pose.position) - eye_world()
        bearing = expected_bearing()
        assert abs(math.atan2(walked[1], walked[0]) - bearing) < 0.02, (walked, bearing)
        assert abs(np.linalg.norm(walked[:2]) - MAX_SPEED * STEP_S * 10) < 0.02
        assert abs(walked[2]) < 1e-6
        last_yaw = math.atan2(*reversed(nh.rotation_of([getattr(plan.poses[-1].pose.orientation, a)
                                                        for a in "xyzw"])[:2, 0]))
        assert abs(last_yaw - bearing) < 0.05

        # Targets at ~rate_hz, from navigation, moving from the measured head_track towards the goal
        # without jumps; the robot (head pose) does not move, so they wait max_lead_m ahead of it.
        time.sleep(1.5)
        recent = [r for r in targets.received if r.received_at > time.monotonic() - 1.0]
        assert len(recent) >= 15, len(recent)
        msgs_ = [r.message for r in recent]
        assert all(m.source == SOURCE_NAVIGATION and m.header.frame_id == "world" for m in msgs_)
        first = targets.messages[0]
        assert np.linalg.norm(xyz(first.head.position) - head_track_world()) < 0.05
        lead = xyz(msgs_[-1].head.position) - head_track_world()
        assert 0.2 < np.linalg.norm(lead[:2]) < MAX_LEAD_M + 0.05, lead
        assert abs(math.atan2(lead[1], lead[0]) - bearing) < 0.3
        steps = np.linalg.norm(np.diff([xyz(m.head.position) for m in targets.messages], axis=0), axis=1)
        assert steps.max() < 0.05, steps.max()
        hand = xyz(msgs_[-1].left_hand.position)
        assert abs(xyz(msgs_[-1].head.position)[2] - hand[2] - 0.56) < 1e-6  # carried, level

        # A NaN head pose is dropped, logged and counted; navigation goes on.
        inputs.nan_head_poses = 1
        node.wait_for_output(r"dropped a message on /localization/head_pose: non_finite", timeout=10)
        d = diagnostics.wait_for(
            lambda a: diagnostics_values(a).get("/localization/head_pose/dropped/non_finite") == "1", timeout=5)
        assert diagnostics_values(d)["mode"] == "navigating"

        # Track lost: the targets freeze and come as SOURCE_HOLD, the diagnostics say holding.
        inputs.visible = False
        node.wait_for_output(r"holding the targets: track lost", timeout=10)
        start = targets.count
        held = targets.wait_for(lambda m: m.source == SOURCE_HOLD, timeout=5, start=start)
        time.sleep(0.5)
        after = [m for m in targets.messages[-10:]]
        assert all(m.source == SOURCE_HOLD for m in after)
        assert all(np.array_equal(xyz(m.head.position), xyz(held.head.position)) for m in after), "frozen"
        diagnostics.wait_for(lambda a: diagnostics_values(a).get("mode") == "holding", timeout=5)

        # Visible again: navigation resumes from the held pose (no jump).
        inputs.visible = True
        resumed = targets.wait_for(lambda m: m.source == SOURCE_NAVIGATION, timeout=5, start=targets.count)
        assert np.linalg.norm(xyz(resumed.head.position) - xyz(held.head.position)) < 0.05

        code, took_s = node.stop(timeout=5)
        assert code == 0 and took_s < 1.0, (code, took_s)
        line = node.wait_for_output(r"stopped: (\d+) plans, (\d+) holds.*tick mean ([\d.]+) us max ([\d.]+) us",
                                    timeout=5)
        assert int(line.group(2)) >= 1
        print(f"\nnode tick: mean {line.group(3)} us, max {line.group(4)} us; {line.group(1)} plans")


def test_bad_parameters_stop_the_node_with_one_line_and_exit_code_2(procs):
    exe = require_executable("navigation")
    for args, name in [(["-p", "max_speed_m_s:=-1.0"], "max_speed_m_s"),
                       (["-p", "backend:=onnx"], "model_path"),
                       (["-p", "obstacles.min_height_m:=2.5"], "obstacles.min_height_m")]:
        proc = procs.node(exe.name, ros_args=args)
        assert proc.popen.wait(timeout=30) == 2, args
        proc.wait_for_output(rf"parameter '{re.escape(name)}'", timeout=5)


def test_the_onnx_backend_plans_the_models_poses_from_the_camera_pose(dds, procs):
    if not os.environ.get("ORT_DYLIB_PATH"):
        pytest.skip("ORT_DYLIB_PATH not set (source .venv/head.env)")
    exe = require_executable("navigation")
    model = Path(__file__).resolve().parent / "synthetic_nav.onnx"
    rgb = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    rgb[:] = [180, 90, 30]  # uniform: the model's input is exact whatever the resize
    plans = dds.subscribe("navigation/plan", "nav_msgs/msg/Path", "reliable", keep=100)
    with Inputs(dds, image_rgb=rgb):
        # Speed limit above the model's steps, so the plan is the prediction itself.
        node = procs.node(exe.name, ros_args=NODE_ARGS + ["-p", f"model_path:={model}", "-p", "max_speed_m_s:=2.0"])
        node.wait_for_output("navigation with the onnx backend", timeout=30)
        plan = plans.wait_for(lambda m: len(m.poses) == 10, timeout=20)
    goal = np.array([[2 * GOAL_PX[0] / WIDTH - 1, 2 * GOAL_PX[1] / HEIGHT - 1]], dtype=np.float32)
    raw = synth.expected_output(nh.preprocess(rgb), goal)[0]
    r_cam = nh.rot_z(HEAD_YAW)
    for (r, t), pose in zip(nh.compose(raw), plan.poses):
        assert np.linalg.norm(xyz(pose.pose.position) - (eye_world() + r_cam @ t)) < 1e-4
        q = [getattr(pose.pose.orientation, a) for a in "xyzw"]
        assert np.abs(nh.rotation_of(q) - r_cam @ r).max() < 1e-4


def test_use_sim_time_runs_the_node_on_the_simulators_clock(dds, procs):
    """/clock at half real time from 1000 s: the targets and the plan are stamped in simulated time, and
    the targets come at rate_hz of simulated time (half as many per wall second)."""
    exe = require_executable("navigation")
    clock = dds.publisher("/clock", "rosgraph_msgs/msg/Clock", "reliable")
    targets = dds.subscribe("navigation/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=5000)
    plans = dds.subscribe("navigation/plan", "nav_msgs/msg/Path", "reliable", keep=100)
    sim_start = 1000.0
    with Inputs(dds):
        node = procs.node(exe.name, ros_args=NODE_ARGS + ["-p", "use_sim_time:=true"])
        node.wait_for_output("navigation with the geometric backend", timeout=30)
        wall0 = time.monotonic()
        sim_t = sim_start
        while time.monotonic() - wall0 < 4.0:
            sim_t = sim_start + 0.5 * (time.monotonic() - wall0)
            clock.publish({"clock": {"sec": int(sim_t), "nanosec": int((sim_t % 1) * 1e9)}})
            time.sleep(0.005)
        node.stop(timeout=5)
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in targets.messages])
    assert len(stamps) > 10
    assert stamps.min() >= sim_start and stamps.max() <= sim_t + 1e-3, (stamps.min(), stamps.max())
    # 30 Hz of simulated time: ~1/30 s apart in sim time (a loaded machine may skip ticks, never bunch them).
    assert np.median(np.diff(stamps)) == pytest.approx(1 / 30, rel=0.2)
    plan = plans.messages[-1]
    t0 = plan.header.stamp.sec + 1e-9 * plan.header.stamp.nanosec
    assert sim_start <= t0 <= sim_t + 1e-3
