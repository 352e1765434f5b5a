"""Scenario tests of the `arbiter` node over DDS. The harness plays every other box of the graph
with canned data: the navigation camera (a textured 320x240 image), the point tracker (answers the
query with a visible track on that image), navigation (head walking forward), the reach RGB-D
camera (the navigation image zoomed 1.6x about the goal: a known correspondence; a constant-depth
32FC1 image whose depth falls as the robot "approaches"), localization/head_pose, and reaching
(after reaching/goal: a head target 0.25 m away from navigation's and the left hand moving to the
goal point, computed here from the pixel, the depth and the camera pose of urdf/ - not from the
node). It checks the deliver action's feedback and result, arbiter/status and wbc/targets.

Run: PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python -m pytest tests/arbiter
"""
from __future__ import annotations

import math
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image as PILImage

from harness import procs as procs_mod
from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

# Small images: the harness serialises an image in Python (~30 ms at 240x180).
W, H = 240, 180
FX = FY = 615.0 * W / 640       # the simulator's D435-like colour camera, scaled
CX, CY = (W - 1) / 2, (H - 1) / 2
NAV_F = 320.0 * W / 640         # the navigation camera: 90 degrees horizontal, square pixels
NAV_C = ((W - 1) / 2, (H - 1) / 2)
GOAL_NAV = (110.0, 100.0)       # the goal pixel in the navigation image
ZOOM = 1.6                      # reach image = navigation image zoomed about the goal ...
GOAL_REACH = (130.0, 80.0)      # ... placed here
HEAD_LINK = np.array([0.0, 0.0, 0.9])
MAX_HEAD_STEP_M = 0.02
SOURCE = {0: "navigation", 1: "reaching", 2: "teleop", 3: "hold"}
PHASE = {0: "IDLE", 1: "NAVIGATING", 2: "TRANSITION", 3: "REACHING", 4: "SUCCEEDED", 5: "FAILED", 6: "STOPPED"}
STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED = 4, 5, 6


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def in_torso(link):
    """The pose of a frame fixed to torso_link, composed from urdf/'s fixed joints."""
    root = ET.parse(procs_mod.REPO_ROOT / "urdf" / "g1_29dof.urdf").getroot()
    parent = {j.find("child").get("link"): j for j in root.findall("joint")}
    t = np.eye(4)
    while link != "torso_link":
        j = parent[link]
        assert j.get("type") == "fixed"
        o = j.find("origin")
        m = np.eye(4)
        m[:3, :3] = rpy_matrix(*map(float, o.get("rpy", "0 0 0").split()))
        m[:3, 3] = list(map(float, o.get("xyz", "0 0 0").split()))
        t = m @ t
        link = j.find("parent").get("link")
    return t


def camera_in_head():
    """The reach camera's optical frame in head_link."""
    return np.linalg.inv(in_torso("head_link")) @ in_torso("reach_camera_color_optical_frame")


def ray_hit_pixel(goal_nav, depth_m):
    """Where the navigation pixel's ray meets the plane z = depth_m of the reach optical frame."""
    nav_in_reach = np.linalg.inv(in_torso("reach_camera_color_optical_frame")) @ in_torso("nav_camera_optical_frame")
    d = nav_in_reach[:3, :3] @ np.array([(goal_nav[0] - NAV_C[0]) / NAV_F, (goal_nav[1] - NAV_C[1]) / NAV_F, 1.0])
    o = nav_in_reach[:3, 3]
    p = o + d * (depth_m - o[2]) / d[2]
    return FX * p[0] / p[2] + CX, FY * p[1] / p[2] + CY


def goal_world(u, v, depth_m):
    t = camera_in_head()
    p = np.array([(u - CX) / FX * depth_m, (v - CY) / FY * depth_m, depth_m, 1.0])
    return HEAD_LINK + (t @ p)[:3]  # head_link has the identity orientation here


def canned_images():
    rng = np.random.default_rng(3)
    img = np.full((H, W), 90, np.uint8)
    for _ in range(110):
        x, y = rng.integers(0, W), rng.integers(0, H)
        w, h = rng.integers(4, 20, 2)
        img[y:y + h, x:x + w] = rng.integers(0, 255)
    nav = PILImage.fromarray(img).convert("RGB")
    # Output pixel (x', y') shows navigation pixel g + (x' - c) / zoom.
    a = 1.0 / ZOOM
    reach = nav.transform((W, H), PILImage.AFFINE,
                          (a, 0, GOAL_NAV[0] - a * GOAL_REACH[0], 0, a, GOAL_NAV[1] - a * GOAL_REACH[1]),
                          resample=PILImage.BILINEAR)
    return np.asarray(nav).tobytes(), np.asarray(reach).tobytes()


def pose(p, q=(0.0, 0.0, 0.0, 1.0)):
    return {"position": dict(zip("xyz", map(float, p))), "orientation": dict(zip("xyzw", map(float, q)))}


def stamp_of(t):
    sec = math.floor(t)
    return {"sec": int(sec), "nanosec": int((t - sec) * 1e9)}


def secs(s):
    return s.sec + s.nanosec * 1e-9


class World:
    """Every peer of the arbiter: state, track and targets at 20 Hz in one thread, the cameras
    at 5 Hz in another (so slow image serialisation does not stall the targets)."""

    def __init__(self, dds, goal_nav=GOAL_NAV):
        self.goal_nav = goal_nav
        self.nav_img_pub = dds.publisher("nav_camera/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.color_pub = dds.publisher("reach_camera/color/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.depth_pub = dds.publisher("reach_camera/depth/image_raw", "sensor_msgs/msg/Image", "sensor")
        self.info_pub = dds.publisher("reach_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
        self.nav_info_pub = dds.publisher("nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
        self.head_pub = dds.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
        self.track_pub = dds.publisher("point_tracker/track", "head_msgs/msg/TrackedPoint", "sensor")
        self.nav_pub = dds.publisher("navigation/targets", "head_msgs/msg/HandEyeTargets", "reliable")
        self.reach_pub = dds.publisher("reaching/targets", "head_msgs/msg/HandEyeTargets", "reliable")
        self.queries = dds.subscribe("point_tracker/query", "geometry_msgs/msg/PointStamped", "reliable", keep=100)
        self.reach_goals = dds.subscribe("reaching/goal", "geometry_msgs/msg/PointStamped", "reliable", keep=100)
        self.nav_bytes, self.reach_bytes = canned_images()
        # A reach view without the goal (another texture): no transfer can place it.
        self.unrelated_bytes = np.random.default_rng(11).integers(0, 255, (H, W, 3), dtype=np.uint8).tobytes()
        self.reach_shows_goal = True
        self.nav_stamp = None        # the one navigation image's stamp (a still camera)
        self.reach_stamps = []
        self.track_visible = True
        self.navigation_on = True
        self.depth_m = 1.5
        self.depth_rate_m_s = 0.0
        self.reach_goal_world = None
        self.reach_start = None
        self.nav_head = None
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._run, daemon=True),
                         threading.Thread(target=self._cameras, daemon=True)]

    def __enter__(self):
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for t in self._threads:
            t.join(timeout=3)

    def _cameras(self):
        nav_frame, cam = "nav_camera_optical_frame", "reach_camera_color_optical_frame"
        i = 0
        while not self._stop.is_set():
            stamp = stamp_of(time.time())
            if i % 5 == 0:  # a still navigation camera: the same image (and stamp) once a second
                if self.nav_stamp is None:
                    self.nav_stamp = stamp
                self.nav_img_pub.publish(self._image(self.nav_bytes, self.nav_stamp, "rgb8", nav_frame))
            self.depth_m = max(0.45, self.depth_m - self.depth_rate_m_s * 0.2)
            depth = np.full((H, W), self.depth_m, dtype="<f4").tobytes()
            with self.lock:
                self.reach_stamps.append((secs_dict(stamp), self.depth_m))
            color = self.reach_bytes if self.reach_shows_goal else self.unrelated_bytes
            self.color_pub.publish(self._image(color, stamp, "rgb8", cam))
            self.depth_pub.publish(self._image(depth, stamp, "32FC1", cam))
            self.info_pub.publish({"header": {"stamp": stamp, "frame_id": cam}, "width": W, "height": H,
                                   "k": [FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0]})
            self.nav_info_pub.publish({"header": {"stamp": stamp, "frame_id": nav_frame}, "width": W, "height": H,
                                       "k": [NAV_F, 0.0, NAV_C[0], 0.0, NAV_F, NAV_C[1], 0.0, 0.0, 1.0]})
            i += 1
            time.sleep(0.2)

    def _image(self, data, stamp, encoding, frame):
        step = W * (4 if encoding == "32FC1" else 3)
        return {"header": {"stamp": stamp, "frame_id": frame}, "width": W, "height": H,
                "encoding": encoding, "step": step, "data": data}

    def _run(self):
        t0 = time.time()
        i = 0
        while not self._stop.is_set():
            now = time.time()
            stamp = stamp_of(now)
            self.head_pub.publish({"header": {"stamp": stamp, "frame_id": "world"}, "pose": pose(HEAD_LINK)})
            if self.navigation_on:
                # Walking forward at 0.1 m/s, hands carried with the head.
                x = 0.05 + 0.1 * (now - t0)
                self.nav_head = np.array([x, 0.0, 1.35])
                self.nav_pub.publish({"header": {"stamp": stamp, "frame_id": "world"}, "source": 0,
                                      "head": pose(self.nav_head),
                                      "left_hand": pose(self.nav_head + [0.22, 0.15, -0.56]),
                                      "right_hand": pose(self.nav_head + [0.22, -0.15, -0.56])})
            if i % 2 == 0 and self.nav_stamp is not None:
                self.track_pub.publish({"header": {"stamp": self.nav_stamp, "frame_id": "nav_camera_optical_frame"},
                                        "x": self.goal_nav[0], "y": self.goal_nav[1], "visible": self.track_visible,
                                        "confidence": 0.9 if self.track_visible else 0.0,
                                        "query_id": len(self.queries.messages)})
            # Reaching answers goals on its reach images; a goal of another frame or image gets no
            # targets (and must not stop this thread: it also publishes the track).
            goals = [g for g in self.reach_goals.messages if g.header.frame_id == "reach_camera_color_optical_frame"]
            if goals:
                if self.reach_start is None:
                    g = goals[-1]
                    with self.lock:
                        depth = dict(self.reach_stamps)[secs(g.header.stamp)]
                    self.reach_goal_world = goal_world(g.point.x, g.point.y, depth)
                    self.reach_start = now
                    self.reach_hand0 = self.nav_head + [0.22, 0.15, -0.56]
                s = min(1.0, (now - self.reach_start) / 1.0)
                hand = self.reach_hand0 + s * (self.reach_goal_world - self.reach_hand0)
                head = self.nav_head + [0.0, 0.25, -0.05]
                self.reach_pub.publish({"header": {"stamp": stamp, "frame_id": "world"}, "source": 1,
                                        "head": pose(head), "left_hand": pose(hand),
                                        "right_hand": pose(head + [0.22, -0.15, -0.56])})
            i += 1
            time.sleep(0.05)


def secs_dict(s):
    return s["sec"] + s["nanosec"] * 1e-9


def start_arbiter(procs, *extra, matcher="orb"):
    exe = require_executable("arbiter")
    # The canned head pose stands still while navigation "walks", as a robot that stalled would; the
    # standing-still rule (stalled_reach_distance_m) counts from the goal on, for stalled_s (6 s), longer
    # than a scenario navigates, so it stays on (machine.rs tests it).
    args = ["-p", f"transfer.matcher:={matcher}", "-p", "success_check:=commanded", "-p", f"max_head_step_m:={MAX_HEAD_STEP_M}",
            "-p", "transfer_period_s:=0.3", "-p", "lost_timeout_s:=1.0", "-p", "state_timeout_s:=2.0",
            "-p", "source_timeout_s:=0.4", *extra]
    proc = procs.node(exe.name, ros_args=args)
    proc.wait_for_output("waiting for a goal", timeout=30)
    return proc


def action_client(dds):
    """The deliver action's client, made once the arbiter runs. Made before, its endpoints are
    announced to the arbiter's participant in one burst on discovery, and about one run in eight
    the arbiter's get_result reply never reached the client although the arbiter had sent it
    (6 of 50 runs; 0 of 40 with the client made after). A ROS 2 user's client (`ros2 action send_goal`)
    joins a running server the same way. On a loaded machine a get_result request written before the
    arbiter had matched the client's writer was still lost (1 of 5 runs beside two benchmarks), so the
    client sends it again until the result comes (harness.dds.RESULT_RESEND_S)."""
    return dds.action_client("deliver", "head_msgs/action/Deliver")


def get_result(client, goal_id, status, node, timeout):
    """The goal's result; when none comes, fails with the last arbiter/status and the node's output."""
    try:
        return client.get_result(goal_id, timeout=timeout)
    except TimeoutError as e:
        last = status.messages[-1] if status.messages else None
        raise AssertionError(f"no result: {PHASE[last.phase] + ' ' + last.detail if last else 'no status'}\n"
                             f"{node.output[-3000:]}") from e


def phase_of(statuses, stamp_s):
    """The phase arbiter/status reported last at or before ``stamp_s``."""
    phase = "IDLE"
    for s in statuses:
        if secs(s.header.stamp) <= stamp_s + 1e-9:
            phase = PHASE[s.phase]
    return phase


def send_goal(client, world, timeout_s=0.0):
    client.send_goal_service.wait_for_service(timeout=20)
    client.get_result_service.wait_for_service(timeout=20)
    goal = {"pixel": {"header": {"stamp": world.nav_stamp, "frame_id": "nav_camera_optical_frame"},
                      "point": {"x": world.goal_nav[0], "y": world.goal_nav[1], "z": 0.0}}, "timeout_s": timeout_s}
    accepted, goal_id = client.send_goal(goal)
    assert accepted
    return goal_id


def subscriptions(dds):
    wbc = dds.subscribe("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=5000)
    status = dds.subscribe("arbiter/status", "head_msgs/msg/DeliveryStatus", "reliable", keep=5000)
    return wbc, status


def wait_until(cond, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


# orb: the canned reach image is a zoom of the navigation image, a known correspondence;
# depth_ray: the navigation ray meets the constant-depth plane the reach depth shows (a goal low in
# the navigation image: the reach camera looks ~50 degrees further down).
@pytest.mark.parametrize("matcher,goal_nav", [("orb", GOAL_NAV), ("depth_ray", (110.0, 172.0))])
def test_a_delivery_runs_navigating_transition_reaching_succeeded_with_one_source_per_phase(dds, procs, matcher,
                                                                                            goal_nav):
    wbc, status = subscriptions(dds)
    diagnostics = dds.subscribe("arbiter/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable", keep=100)
    with World(dds, goal_nav) as world:
        node = start_arbiter(procs, matcher=matcher)
        client = action_client(dds)
        wait_until(lambda: world.nav_stamp is not None, 10, "the first navigation image")
        time.sleep(1.0)  # images, camera_info and head pose arrive
        goal_id = send_goal(client, world)
        query = world.queries.wait_for(lambda m: True, timeout=10)
        assert (query.point.x, query.point.y) == goal_nav and secs(query.header.stamp) == secs_dict(world.nav_stamp)
        time.sleep(1.5)  # navigating with the goal out of reach (depth 1.5 m)
        assert PHASE[status.messages[-1].phase] == "NAVIGATING", status.messages[-1]
        world.depth_rate_m_s = 0.4  # approaching: the goal comes within reach
        result = get_result(client, goal_id, status, node, timeout=40)
        assert result.status == STATUS_SUCCEEDED, (result.status, result.result.reason, node.output[-2000:])
        assert result.result.success and 0.0 <= result.result.hand_error_m <= 0.10, result.result
        # reaching/goal: the transferred pixel, stamped with the reach image it refers to.
        g = world.reach_goals.messages[0]
        assert g.header.frame_id == "reach_camera_color_optical_frame"
        assert secs(g.header.stamp) in dict(world.reach_stamps)
        with world.lock:
            depth_then = dict(world.reach_stamps)[secs(g.header.stamp)]
        truth = GOAL_REACH if matcher == "orb" else ray_hit_pixel(goal_nav, depth_then)
        error_px = math.hypot(g.point.x - truth[0], g.point.y - truth[1])
        assert error_px < (3.0 if matcher == "orb" else 0.5), (g.point, truth, error_px)
        time.sleep(0.5)  # held after success
        feedback = client.feedback_of(goal_id)
        phases = [PHASE[f.phase] for f in feedback]
        dedup = [p for k, p in enumerate(phases) if k == 0 or p != phases[k - 1]]
        assert dedup[:3] == ["NAVIGATING", "TRANSITION", "REACHING"], dedup
        distances = [f.distance_m for f in feedback if PHASE[f.phase] == "REACHING"]
        assert distances and distances[-1] < distances[0], distances
        statuses = status.messages
        assert PHASE[statuses[-1].phase] == "SUCCEEDED" and statuses[-1].detail.startswith("hand within")
        # One source per phase, and the head target continuous throughout.
        messages = wbc.messages
        by_phase = {}
        for m in messages:
            by_phase.setdefault(phase_of(statuses, secs(m.header.stamp)), set()).add(SOURCE[m.source])
        assert by_phase["NAVIGATING"] == {"navigation"}, by_phase
        # TRANSITION may end before the next tick (reaching answers fast): holds only, if any.
        assert by_phase.get("TRANSITION", set()) <= {"hold"}, by_phase
        assert by_phase["REACHING"] == {"reaching"}, by_phase
        assert by_phase["SUCCEEDED"] == {"hold"}, by_phase
        heads = np.array([[m.head.position.x, m.head.position.y, m.head.position.z] for m in messages])
        steps = np.linalg.norm(np.diff(heads, axis=0), axis=1)
        assert steps.max() <= MAX_HEAD_STEP_M + 1e-9, steps.max()
        # The hand-over moved the head 0.25 m (reaching's head is elsewhere) without the guard.
        assert np.linalg.norm(heads[-1] - heads[0]) > 0.2
        last = diagnostics.wait_for(lambda d: any(v.key == "head_steps_clamped" for s in d.status for v in s.values), 5)
        values = {v.key: v.value for s in last.status for v in s.values}
        assert values["head_steps_clamped"] == "0", values
        code, _ = node.stop(timeout=5)
        assert code == 0


def test_cancel_mid_way_holds_the_pose_and_a_stale_source_is_never_forwarded(dds, procs):
    wbc, status = subscriptions(dds)
    with World(dds) as world:
        start_arbiter(procs)
        client = action_client(dds)
        wait_until(lambda: world.nav_stamp is not None, 10, "the first navigation image")
        time.sleep(1.0)
        goal_id = send_goal(client, world)
        wbc.wait_for(lambda m: m.source == 0, timeout=10)
        # Navigation stops publishing: after source_timeout_s only holds, at the last pose.
        world.navigation_on = False
        stopped_at = time.time()
        time.sleep(1.0)
        late = [m for m in wbc.messages if secs(m.header.stamp) > stopped_at + 0.4 + 0.1]
        assert late and all(SOURCE[m.source] == "hold" for m in late), [m.source for m in late]
        assert len({(m.head.position.x, m.head.position.y) for m in late}) == 1
        world.navigation_on = True
        wbc.wait_for(lambda m: m.source == 0 and secs(m.header.stamp) > stopped_at + 1.0, timeout=10)
        # Cancel: STOPPED, and the pose is held although navigation keeps moving.
        response = client.cancel(goal_id)
        assert len(response.goals_canceling) == 1
        result = client.get_result(goal_id, timeout=10)
        assert result.status == STATUS_CANCELED and not result.result.success
        status.wait_for(lambda s: PHASE[s.phase] == "STOPPED", timeout=5)
        canceled_at = time.time()
        time.sleep(1.0)
        after = [m for m in wbc.messages if secs(m.header.stamp) > canceled_at + 0.1]
        assert len(after) > 20 and all(SOURCE[m.source] == "hold" for m in after)
        assert len({(m.head.position.x, m.left_hand.position.x) for m in after}) == 1
        heads = np.array([[m.head.position.x, m.head.position.y, m.head.position.z] for m in wbc.messages])
        assert np.linalg.norm(np.diff(heads, axis=0), axis=1).max() <= MAX_HEAD_STEP_M + 1e-9


def test_losing_the_track_stops_with_the_reason(dds, procs):
    wbc, status = subscriptions(dds)
    with World(dds) as world:
        world.reach_shows_goal = False  # only the navigation view had the goal
        node = start_arbiter(procs)
        client = action_client(dds)
        wait_until(lambda: world.nav_stamp is not None, 10, "the first navigation image")
        time.sleep(1.0)
        goal_id = send_goal(client, world)
        wbc.wait_for(lambda m: m.source == 0, timeout=10)
        world.track_visible = False
        lost_at = time.monotonic()
        result = get_result(client, goal_id, status, node, timeout=10)
        took = time.monotonic() - lost_at
        assert result.status == STATUS_ABORTED and not result.result.success
        assert result.result.reason.startswith("track lost for"), result.result.reason
        assert 0.9 < took < 3.0, took  # lost_timeout_s 1.0
        final = status.wait_for(lambda s: PHASE[s.phase] == "STOPPED", timeout=5)
        assert final.detail.startswith("track lost for")
        time.sleep(0.5)
        assert SOURCE[wbc.messages[-1].source] == "hold"


def test_bad_goals_are_rejected_and_bad_parameters_exit_2(dds, procs):
    exe = require_executable("arbiter")
    bad = procs.node(exe.name, ros_args=["-p", "depth_window_px:=4"])
    assert bad.wait(timeout=20) == 2
    assert "parameter 'depth_window_px'" in bad.output
    runtime = sorted((procs_mod.REPO_ROOT / ".venv").glob("lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1*"))
    if runtime:
        no_model = procs.node(exe.name, ros_args=["-p", "transfer.matcher:=onnx", "-p", "transfer.onnx.model_path:=/nonexistent.onnx",
                                                  "-p", f"transfer.onnx.runtime_library:={runtime[0]}"])
        assert no_model.wait(timeout=20) == 2
        assert "parameter 'transfer.onnx.model_path'" in no_model.output and "does not exist" in no_model.output
    with World(dds) as world:
        node = start_arbiter(procs)
        client = action_client(dds)
        wait_until(lambda: world.nav_stamp is not None, 10, "the first navigation image")
        time.sleep(1.0)
        client.send_goal_service.wait_for_service(timeout=20)
        accepted, _ = client.send_goal({"pixel": {"header": {"stamp": world.nav_stamp},
                                                  "point": {"x": 5000.0, "y": 10.0, "z": 0.0}}})
        assert not accepted
        node.wait_for_output("goal rejected: goal pixel .* outside the 240x180 navigation image", timeout=5)
