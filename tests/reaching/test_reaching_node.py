"""Scenario tests of the `reaching` node over DDS: the harness plays the reach camera (camera_info,
color and 32FC1 depth), the robot state (joint_states, localization/head_pose) and the arbiter
(reaching/goal), and checks reaching/targets. The expected goal is computed here with numpy from the
frame poses that `head-kinematics fk` gives for the same state (the node's own FK is not consulted).

Run: PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python -m pytest tests/reaching
"""
from __future__ import annotations

import json
import math
import subprocess
import time

import numpy as np
import pytest

from harness import procs as procs_mod
from harness.periodic import Periodic
from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

URDF = str(procs_mod.REPO_ROOT / "urdf" / "g1_29dof.urdf")
CAMERA_FRAME = "reach_camera_color_optical_frame"
WIDTH, HEIGHT = 160, 120
FX = FY = 96.0
CX, CY = 79.5, 59.5
GOAL_TOLERANCE_M = 0.01
PELVIS = [0.3, -0.2, 0.79]
LEG = [-0.612, 0.0, 0.0, 0.669, -0.363, 0.0]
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
# The IK keyframe `stand` of the deployment (fact sheet §1.3), motor order.
STAND = LEG + LEG + [0.0, 0.0, 0.073] + [0.2, 0.2, 0.0, 1.28, 0.0, 0.0, 0.0] + [0.2, -0.2, 0.0, 1.28, 0.0, 0.0, 0.0]


def rotation(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@pytest.fixture(scope="module")
def frames():
    exe = require_executable("head-kinematics")
    state = {"base": {"position": PELVIS}, "joints": dict(zip(JOINTS, STAND))}
    out = subprocess.run([str(exe), "fk", "--urdf", URDF], input=json.dumps(state) + "\n",
                         capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout)["frames"]


class RobotAndCamera(Periodic):
    """Publishes the robot state and the reach camera at 10 Hz in a thread."""

    def __init__(self, dds, head_pose, depth_m: float):
        super().__init__(period_s=0.1)
        self.joints = dds.publisher("joint_states", "sensor_msgs/msg/JointState", "sensor")
        self.head = dds.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
        self.info = dds.publisher("reach_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
        self.depth = dds.publisher("reach_camera/depth/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.color = dds.publisher("reach_camera/color/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.head_pose = head_pose
        self.depth_m = depth_m
        self._color = bytes(WIDTH * HEIGHT * 3)

    def tick(self):
        header = {"frame_id": CAMERA_FRAME}
        self.joints.publish({"name": JOINTS, "position": STAND})
        position, orientation = self.head_pose["position"], self.head_pose["orientation"]
        self.head.publish({"header": {"frame_id": "world"}, "pose": {
            "position": dict(zip("xyz", position)), "orientation": dict(zip("xyzw", orientation))}})
        self.info.publish({"header": header, "width": WIDTH, "height": HEIGHT,
                           "k": [FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0]})
        depth = np.full((HEIGHT, WIDTH), self.depth_m, dtype="<f4").tobytes()
        self.depth.publish({"header": header, "width": WIDTH, "height": HEIGHT, "encoding": "32FC1",
                            "step": WIDTH * 4, "data": depth})
        self.color.publish({"header": header, "width": WIDTH, "height": HEIGHT, "encoding": "rgb8",
                            "step": WIDTH * 3, "data": self._color})


def camera(frames):
    pose = frames[CAMERA_FRAME]
    return np.array(pose["position"]), rotation(pose["orientation"])


def goal_pixel(frames, world_point):
    """The integer pixel and depth of a world point in the reach camera."""
    t, r = camera(frames)
    p = r.T @ (np.asarray(world_point) - t)
    assert p[2] > 0
    u, v = round(FX * p[0] / p[2] + CX), round(FY * p[1] / p[2] + CY)
    assert 0 <= u < WIDTH and 0 <= v < HEIGHT, (u, v)
    return u, v, float(np.float32(p[2]))


def deproject(frames, u, v, z):
    t, r = camera(frames)
    return t + r @ np.array([(u - CX) / FX * z, (v - CY) / FY * z, z])


#: The hand aims this far above the goal point (the node's touch_offset_z_m, set explicitly here).
TOUCH_OFFSET_Z_M = 0.05


def start_reaching(procs):
    exe = require_executable("reaching")
    # A Python peer on a loaded machine: a generous state timeout; a short approach for the test.
    proc = procs.node(exe.name, ros_args=["-p", "approach_s:=1.0", "-p", "rate_hz:=20.0",
                                          "-p", "state_timeout_s:=5.0",
                                          "-p", f"touch_offset_z_m:={TOUCH_OFFSET_Z_M}"])
    proc.wait_for_output("waiting for camera", timeout=30)
    return proc


def left_goal_world():
    # In front of the left shoulder, within reach and in the reach camera's view (pelvis not turned).
    return np.array(PELVIS) + np.array([0.35, 0.15, 0.2])


def pixel_goal(u, v):
    return {"header": {"frame_id": CAMERA_FRAME}, "point": {"x": float(u), "y": float(v), "z": 0.0}}


def world_goal(p):
    return {"header": {"frame_id": "world"}, "point": dict(zip("xyz", map(float, p)))}


def test_a_goal_pixel_is_approached_and_the_hand_target_ends_on_it(dds, procs, frames):
    u, v, z = goal_pixel(frames, left_goal_world())
    expected = deproject(frames, u, v, z) + np.array([0.0, 0.0, TOUCH_OFFSET_Z_M])
    targets = dds.subscribe("reaching/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=1000)
    goals = dds.publisher("reaching/goal", "geometry_msgs/msg/PointStamped", "reliable")
    with RobotAndCamera(dds, frames["head_link"], depth_m=z):
        node = start_reaching(procs)
        goals.wait_for_subscribers(1, timeout=20)
        time.sleep(1.0)  # camera and state messages arrive
        goals.publish(pixel_goal(u, v))
        node.wait_for_output("left hand, IK residual .* approaching", timeout=20)

        def hand_error(m):
            p = m.left_hand.position
            return float(np.linalg.norm(np.array([p.x, p.y, p.z]) - expected))

        final = targets.wait_for(lambda m: hand_error(m) <= GOAL_TOLERANCE_M, timeout=15)
        assert final.header.frame_id == "world" and final.source == 1  # SOURCE_REACHING
        received = targets.messages
        first = received[0]
        measured = np.array(frames["left_hand_track"]["position"])
        p = first.left_hand.position
        # The approach starts at the measured hand (a tick of a min-jerk profile later: a few mm at
        # 20 Hz over 1 s, more if the machine stalls the node), not with a jump to the goal.
        path_m = np.linalg.norm(expected - measured)
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - measured) < 0.1 * path_m
        errors = [hand_error(m) for m in received]
        assert errors[0] > 0.2, errors
        # Up, over, down (README): small steps between messages, and the hand never comes
        # below the goal's height once it has risen above it.
        positions = np.array([[m.left_hand.position.x, m.left_hand.position.y,
                               m.left_hand.position.z] for m in received])
        steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        assert steps.max() < 0.2 * path_m, steps
        risen = np.flatnonzero(positions[:, 2] > expected[2] + 0.05)
        assert risen.size > 0, positions[:, 2]
        assert positions[risen[0]:, 2].min() >= expected[2] - 1e-3, positions[:, 2]
        assert len(received) >= 10  # ~20 Hz over 1 s, not a jump
        # Held afterwards.
        time.sleep(0.5)
        assert hand_error(targets.messages[-1]) <= GOAL_TOLERANCE_M
        code, took_s = node.stop(timeout=5)
        assert code == 0 and took_s < 1.0, (code, took_s)
        assert "stopped: 1 goals (1 planned" in node.output


def test_unusable_and_unreachable_goals_give_a_logged_reason_and_no_target(dds, procs, frames):
    u, v, _ = goal_pixel(frames, left_goal_world())
    targets = dds.subscribe("reaching/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=1000)
    diagnostics = dds.subscribe("reaching/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    goals = dds.publisher("reaching/goal", "geometry_msgs/msg/PointStamped", "reliable")
    with RobotAndCamera(dds, frames["head_link"], depth_m=0.0):  # no valid depth anywhere
        node = start_reaching(procs)
        goals.wait_for_subscribers(1, timeout=20)
        time.sleep(1.0)
        goals.publish(pixel_goal(u, v))
        node.wait_for_output(r"dropped a message on /reaching/goal: other: no valid depth", timeout=10)
        goals.publish(pixel_goal(math.nan, v))
        node.wait_for_output(r"dropped a message on /reaching/goal: non_finite", timeout=10)
        time.sleep(1.1)  # the same reason is logged at most once per second
        t, r = camera(frames)
        goals.publish(world_goal(t + r @ np.array([0.0, 0.1, -0.5])))
        node.wait_for_output(r"dropped a message on /reaching/goal: other: goal behind the camera", timeout=10)
        goals.publish(world_goal(np.array(PELVIS) + np.array([3.0, 0.2, 0.2])))
        line = node.wait_for_output(r"unreachable, residual (\d+\.\d+) m", timeout=20)
        assert float(line.group(1)) > 1.0
        time.sleep(0.5)
        assert targets.messages == []

        def counts(array):
            return {kv.key: kv.value for status in array.status for kv in status.values}

        # The drops are counted in the node's diagnostics (one per second).
        last = diagnostics.wait_for(lambda a: counts(a).get("unreachable") == "1", timeout=5)
        c = counts(last)
        assert c["/reaching/goal/dropped/other"] == "2" and c["/reaching/goal/dropped/non_finite"] == "1", c
        assert c["planned"] == "0", c


def test_a_bad_parameter_stops_the_node_with_one_line_and_exit_code_2(procs):
    exe = require_executable("reaching")
    proc = procs.node(exe.name, ros_args=["-p", "depth_window_px:=4"])
    assert proc.popen.wait(timeout=30) == 2
    proc.wait_for_output(r"parameter 'depth_window_px'.*odd", timeout=5)
