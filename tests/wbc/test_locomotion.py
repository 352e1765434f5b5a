"""The `locomotion` backend of whole_body_controller in MuJoCo physics: the G1 stands on the walking policy,
walks to a head target, stops, turns, and damps on estop, through g1_bridge's unchanged safety chain.

The graph: headsim (physics, no cameras) ⇄ rt/lowcmd, rt/lowstate ⇄ g1_bridge ⇄ joint_command, joint_states,
imu ⇄ whole_body_controller (backend locomotion). This test plays the high level: it publishes wbc/targets
(a head target, hands carried at their standing offsets from it) and reads the simulator's ground truth.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[2]
POLICY = REPO / ".cache" / "g1_policy" / "ppo_g1_29dof.onnx"
PARAMS = REPO / "launch_configs" / "params" / "sim.yaml"
SIM_MAIN = REPO / "tests" / "sim" / "headsim" / "__main__.py"
START_TIMEOUT_S = 120.0
TARGET_RATE_HZ = 30.0
# The open strip y = 0, x in [-3, 3] of the lab's layout_1 (furniture at |y| >= 1.8 m).
START_XY_YAW = (-2.0, 0.0, 0.0)
WALK_M = 2.0
STOP_WITHIN_M = 0.3
FALLEN_PELVIS_M = 0.55


def yaw_of(q_wxyz) -> float:
    w, x, y, z = q_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_yaw(yaw: float) -> dict:
    return {"w": math.cos(yaw / 2), "x": 0.0, "y": 0.0, "z": math.sin(yaw / 2)}


def tilt_of(q_wxyz) -> float:
    w, x, y, z = q_wxyz
    up_z = 1 - 2 * (x * x + y * y)  # world z of the body's z axis
    return math.acos(max(-1.0, min(1.0, up_z)))


class GroundTruth:
    """The simulator's link frames (latest), and the lowest pelvis and largest tilt seen since start."""

    def __init__(self, dds):
        self.lock = threading.Lock()
        self.frames = {}
        self.min_pelvis_z = math.inf
        self.max_tilt = 0.0
        self.sub = dds.subscribe("sim/ground_truth/links", "tf2_msgs/msg/TFMessage", "sensor", keep=4)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            for m in list(self.sub.messages):
                self._on(m)
            time.sleep(0.01)

    def close(self):
        self._stop.set()
        self._t.join(2)

    def _on(self, m):
        with self.lock:
            for t in m.transforms:
                r, p = t.transform.rotation, t.transform.translation
                self.frames[t.child_frame_id] = (np.array([p.x, p.y, p.z]), (r.w, r.x, r.y, r.z))
            if "pelvis" in self.frames:
                p, q = self.frames["pelvis"]
                self.min_pelvis_z = min(self.min_pelvis_z, p[2])
                self.max_tilt = max(self.max_tilt, tilt_of(q))

    def get(self, name):
        with self.lock:
            return self.frames.get(name)


class TargetPublisher:
    """wbc/targets at 30 Hz: a head target (position, heading) with the hands carried at fixed offsets."""

    def __init__(self, dds, head_xyz, yaw, hand_offsets):
        self.pub = dds.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable")
        self.head_xyz = np.asarray(head_xyz, dtype=float)
        self.yaw = yaw
        self.hand_offsets = hand_offsets  # (left, right) in the head target's heading frame
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def set(self, head_xyz=None, yaw=None):
        if head_xyz is not None:
            self.head_xyz = np.asarray(head_xyz, dtype=float)
        if yaw is not None:
            self.yaw = yaw

    def _pose(self, p, yaw):
        return {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}, "orientation": quat_yaw(yaw)}

    def _run(self):
        while not self._stop.is_set():
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            left, right = (self.head_xyz + rot @ o for o in self.hand_offsets)
            self.pub.publish({"header": {"frame_id": "world"}, "head": self._pose(self.head_xyz, self.yaw),
                              "left_hand": self._pose(left, self.yaw), "right_hand": self._pose(right, self.yaw),
                              "source": 0})
            time.sleep(1.0 / TARGET_RATE_HZ)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2)


def wait_until(pred, timeout_s, what, every_s=0.05, status=lambda: ""):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s: {what} ({status()})")


@pytest.fixture(params=[False])
def walking_robot(dds, procs, tmp_path, request):
    """The robot standing on the walking policy; ``request.param``: the controller's ``crouch.enabled``."""
    if not POLICY.is_file():
        pytest.skip(f"the walking policy is not fetched ({POLICY}): run scripts/setup")
    require_executable("g1_bridge")
    require_executable("whole_body_controller")
    x, y, yaw = START_XY_YAW
    scenario = tmp_path / "walk_strip.yaml"
    scenario.write_text(
        "name: walk_strip\nroom: lab\nlayout: layout_1\ntarget: stool_low\nseed: 1\n"
        f"start_pose: {{x: {x}, y: {y}, yaw_deg: {math.degrees(yaw)}}}\ntime_budget_s: 60.0\nsuccess_radius_m: 0.1\n")
    truth = GroundTruth(dds)
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=100)
    fallen = dds.subscribe("wbc/fallen", "std_msgs/msg/Bool", "latched", keep=100)
    commands = dds.subscribe("joint_command", "head_msgs/msg/JointCommand", "reliable", keep=5)
    diagnostics = dds.subscribe("wbc/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable", keep=2)
    truth.controller_status = lambda: controller_status(diagnostics)
    procs.start([sys.executable, str(SIM_MAIN), "--ros-args", "-p", "mode:=physics", "-p", f"scenario:={scenario}",
                 "-p", "nav_camera_rate_hz:=0", "-p", "reach_camera_rate_hz:=0", "-p", "max_real_time_factor:=1.0",
                 "-p", "gantry_release_s:=3.0"],
                name="headsim").wait_for_output(r"running trial", timeout=START_TIMEOUT_S)
    common = ["--params-file", str(PARAMS), "-p", "use_sim_time:=true"]
    procs.node("g1_bridge", ros_args=common)
    procs.node("whole_body_controller", ros_args=[*common, "-p", "backend:=locomotion", "-p", f"model_path:={POLICY}",
                                                  "-p", f"crouch.enabled:={str(request.param).lower()}"])
    wait_until(lambda: truth.get("head_track") and truth.get("left_hand_track"), 60, "ground truth")
    head_p, head_q = truth.get("head_track")
    yaw0 = yaw_of(head_q)
    c, s = math.cos(-yaw0), math.sin(-yaw0)
    inv = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    offsets = tuple(inv @ (truth.get(n)[0] - head_p) for n in ("left_hand_track", "right_hand_track"))
    with TargetPublisher(dds, head_p, yaw0, offsets) as targets:
        wait_until(lambda: commands.messages, 60, "joint_command from the controller")
        reply = dds.service_call("g1_bridge/arm", "std_srvs/srv/SetBool", {"data": True}, timeout=10)
        assert reply.success, reply.message
        wait_until(lambda: states.messages and states.messages[-1].data.startswith("ACTIVE"), 30, "bridge ACTIVE")
        yield truth, targets, states, fallen
    truth.close()


def controller_status(diagnostics) -> str:
    """The controller's own account (wbc/diagnostics): mode, command, head error, hold reason."""
    if not diagnostics.messages:
        return "no wbc/diagnostics"
    st = diagnostics.messages[-1].status[0]
    values = {kv.key: kv.value for kv in st.values}
    return (f"{st.message}; {values.get('walk_mode')}; command {values.get('walk_command')}; "
            f"head error {values.get('walk_head_error')}")


def horizontal(p):
    return np.asarray(p[:2])


def test_the_g1_stands_walks_two_metres_stops_and_turns_on_the_walking_policy(walking_robot):
    truth, targets, states, fallen = walking_robot
    # Stand 5 s (sim time ≈ wall: the simulator never runs ahead of the wall clock).
    time.sleep(5.0)
    assert truth.min_pelvis_z > FALLEN_PELVIS_M, f"sank to {truth.min_pelvis_z:.2f} m while standing"
    start_p, start_q = truth.get("head_track")
    yaw0 = yaw_of(start_q)
    goal = start_p + WALK_M * np.array([math.cos(yaw0), math.sin(yaw0), 0.0])
    targets.set(head_xyz=goal)
    t0 = time.monotonic()

    def arrived():
        p, _ = truth.get("head_track")
        return np.linalg.norm(horizontal(p) - horizontal(goal)) < STOP_WITHIN_M
    wait_until(arrived, 40, f"head within {STOP_WITHIN_M} m of a target {WALK_M} m ahead",
               status=lambda: f"head at {truth.get('head_track')[0].round(2)}, goal {goal.round(2)}; "
                              f"{truth.controller_status()}")
    walk_s = time.monotonic() - t0
    # It stops there: 3 s later the head is still within the radius.
    time.sleep(3.0)
    p, _ = truth.get("head_track")
    stop_error = float(np.linalg.norm(horizontal(p) - horizontal(goal)))
    assert stop_error < STOP_WITHIN_M, f"drifted {stop_error:.2f} m from the target after stopping"
    walked = float(np.linalg.norm(horizontal(p) - horizontal(start_p)))
    # Turn 90 degrees on the spot.
    targets.set(yaw=yaw0 + math.pi / 2)

    def turned():
        _, q = truth.get("head_track")
        return abs(math.remainder(yaw_of(q) - (yaw0 + math.pi / 2), 2 * math.pi)) < math.radians(10)
    wait_until(turned, 30, "heading within 10 degrees of a 90-degree turn", status=truth.controller_status)
    time.sleep(2.0)
    _, q = truth.get("head_track")
    turn_error = math.degrees(abs(math.remainder(yaw_of(q) - (yaw0 + math.pi / 2), 2 * math.pi)))
    p, _ = truth.get("head_track")
    print(f"walked {walked:.2f} m in {walk_s:.1f} s wall, stop error {stop_error:.3f} m, turn error "
          f"{turn_error:.1f} deg, lowest pelvis {truth.min_pelvis_z:.3f} m, max tilt "
          f"{math.degrees(truth.max_tilt):.1f} deg")
    assert turn_error < 15.0
    assert np.linalg.norm(horizontal(p) - horizontal(goal)) < STOP_WITHIN_M + 0.1, "the turn walked off"
    assert truth.min_pelvis_z > FALLEN_PELVIS_M, f"pelvis went down to {truth.min_pelvis_z:.2f} m"
    assert math.degrees(truth.max_tilt) < 30.0
    assert not any(m.data for m in fallen.messages), "the controller reported a fall"
    assert states.messages[-1].data.startswith("ACTIVE")


def test_estop_mid_walk_damps_the_bridge_at_once(walking_robot, dds):
    truth, targets, states, fallen = walking_robot
    # The publisher first, so that discovery is over before the estop matters.
    estop = dds.publisher("estop", "std_msgs/msg/Bool", "latched")
    estop.wait_for_subscribers(2, timeout=10.0)  # the bridge and the controller
    time.sleep(2.0)
    p, q = truth.get("head_track")
    yaw0 = yaw_of(q)
    targets.set(head_xyz=p + WALK_M * np.array([math.cos(yaw0), math.sin(yaw0), 0.0]))
    time.sleep(1.5)
    moved = float(np.linalg.norm(horizontal(truth.get("head_track")[0]) - horizontal(p)))
    assert moved > 0.1, f"not walking 1.5 s after the target moved ({moved:.2f} m)"
    t0 = time.monotonic()
    estop.publish({"data": True})
    wait_until(lambda: states.messages[-1].data.startswith("DAMPING"), 0.5, "bridge DAMPING within 0.5 s of estop")
    print(f"DAMPING {time.monotonic() - t0:.3f} s after estop")


CROUCH_DROP_M = 0.2


@pytest.mark.parametrize("walking_robot", [True], indirect=True)
def test_a_low_head_target_crouches_the_g1_on_its_feet_and_it_walks_again_after_rising(walking_robot):
    """A reach to a low goal: the head target comes down 0.2 m in place. The walking policy cannot squat;
    the controller crouches the body on its feet (whole-body posture, gravity feed-forward), holds it, rises
    when the target comes back up, and the policy walks again."""
    truth, targets, states, fallen = walking_robot
    # Standing on the policy, out of the gantry and settled.
    time.sleep(5.0)
    wait_until(lambda: "walking policy" in truth.controller_status(), 20, "the policy engaged",
               status=truth.controller_status)
    start_p, start_q = truth.get("head_track")
    standing_pelvis_z = truth.get("pelvis")[0][2]
    feet0 = [truth.get(f)[0] for f in ("left_ankle_roll_link", "right_ankle_roll_link")]
    targets.set(head_xyz=start_p - np.array([0.0, 0.0, CROUCH_DROP_M]))

    def crouched():
        return truth.get("pelvis")[0][2] < standing_pelvis_z - 0.5 * CROUCH_DROP_M
    wait_until(crouched, 20, f"pelvis {0.5 * CROUCH_DROP_M} m below standing",
               status=lambda: f"pelvis at {truth.get('pelvis')[0][2]:.3f} m; {truth.controller_status()}")
    assert "crouching" in truth.controller_status(), truth.controller_status()
    time.sleep(3.0)
    p, _ = truth.get("head_track")
    low_pelvis_z = truth.get("pelvis")[0][2]
    assert not any(m.data for m in fallen.messages), f"fell while crouching ({truth.controller_status()})"
    assert np.linalg.norm(horizontal(p) - horizontal(start_p)) < 0.1, "crouching, the head stays over the feet"
    for f, before in zip(("left_ankle_roll_link", "right_ankle_roll_link"), feet0):
        moved = float(np.linalg.norm(truth.get(f)[0] - before))
        assert moved < 0.03, f"{f} moved {moved:.3f} m while crouched"
    # Back up: the joints return to the policy's stance, and the policy takes the body again.
    targets.set(head_xyz=start_p)
    wait_until(lambda: truth.get("pelvis")[0][2] > standing_pelvis_z - 0.03, 20, "pelvis back at standing height",
               status=truth.controller_status)
    time.sleep(2.0)
    assert "walking policy" in truth.controller_status(), truth.controller_status()
    yaw0 = yaw_of(start_q)
    goal = start_p + np.array([math.cos(yaw0), math.sin(yaw0), 0.0])
    targets.set(head_xyz=goal)
    wait_until(lambda: np.linalg.norm(horizontal(truth.get("head_track")[0]) - horizontal(goal)) < STOP_WITHIN_M,
               30, "walked 1 m after rising", status=truth.controller_status)
    print(f"standing pelvis {standing_pelvis_z:.3f} m, crouched {low_pelvis_z:.3f} m, max tilt "
          f"{math.degrees(truth.max_tilt):.1f} deg")
    assert math.degrees(truth.max_tilt) < 30.0
    assert not any(m.data for m in fallen.messages), "the controller reported a fall"
    assert states.messages[-1].data.startswith("ACTIVE")
