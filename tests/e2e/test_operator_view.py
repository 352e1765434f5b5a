"""The operator view rendered from a bag (tests/e2e/render_operator_view.py), on a small synthetic rosbag2 (MCAP)
written here with rosbags, and the viewer layouts of launch_configs/views/.

Run: .venv/bin/python -m pytest tests/e2e/test_operator_view.py   (no DDS)
"""
from __future__ import annotations

import json
import math
import subprocess
import time
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for p in (REPO / "tests", REPO / "tests" / "sim", HERE):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from operator_view import bagdata, draw  # noqa: E402

RENDER = HERE / "render_operator_view.py"
VIEWS = REPO / "launch_configs" / "views"
W, H = 160, 120
IMAGE_PERIOD_S = 0.5
GOAL_RADIUS_PX = 4
TRIAL = "kitchen_l2_table_mid"


def goal_pixel(t: float):
    """Where the synthetic goal is in the navigation image stamped t: it drifts right and down."""
    return 40.0 + 10.0 * t, 30.0 + 5.0 * t


def stamp(t: float) -> dict:
    return {"sec": int(math.floor(t)), "nanosec": int(round((t - math.floor(t)) * 1e9))}


def yaw_q(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def nav_image(t: float) -> np.ndarray:
    img = np.full((H, W, 3), 60, np.uint8)
    u, v = goal_pixel(t)
    yy, xx = np.mgrid[0:H, 0:W]
    img[(xx - u) ** 2 + (yy - v) ** 2 <= GOAL_RADIUS_PX ** 2] = 255
    return img


def write_bag(path: Path, with_tf: bool = True) -> None:
    """4 s of a delivery: images, tracks, tf, head pose, plan, targets, bridge state and arbiter status."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from harness import msgs

    store = bagdata._typestore()
    messages = []  # (t, topic, type, dict)

    def add(t, topic, type_name, value):
        messages.append((t, topic, type_name, value))

    T0 = 1000.0  # header stamps: sim time; log times: T0 + t
    add(0.0, "/tf_static", "tf2_msgs/msg/TFMessage", {"transforms": [
        {"header": {"stamp": stamp(T0), "frame_id": "pelvis"}, "child_frame_id": "torso_link",
         "transform": {"translation": {"z": 0.3}, "rotation": {"w": 1.0}}},
        {"header": {"stamp": stamp(T0), "frame_id": "torso_link"}, "child_frame_id": "head_link",
         "transform": {"translation": {"x": 0.1, "z": 0.2}, "rotation": {"w": 1.0}}},
        {"header": {"stamp": stamp(T0), "frame_id": "elsewhere"}, "child_frame_id": "orphan",
         "transform": {"rotation": {"w": 1.0}}}]})
    add(0.1, "/g1_bridge/state", "std_msgs/msg/String", {"data": "PASSIVE"})
    add(0.2, "/arbiter/status", "head_msgs/msg/DeliveryStatus", {"header": {"stamp": stamp(T0 + 0.2)}, "phase": 0,
                                                                 "detail": "waiting for a goal"})
    add(0.2, "/sim/trial", "std_msgs/msg/String", {"data": TRIAL})
    add(0.6, "/g1_bridge/state", "std_msgs/msg/String", {"data": "ACTIVE"})
    for i in range(1, 9):
        t = i * IMAGE_PERIOD_S
        img = nav_image(t)
        add(t, "/nav_camera/image_raw", "sensor_msgs/msg/Image", {
            "header": {"stamp": stamp(T0 + t), "frame_id": "nav_camera_optical_frame"}, "height": H, "width": W,
            "encoding": "rgb8", "step": W * 3, "data": img.tobytes()})
        u, v = goal_pixel(t)
        add(t + 0.01, "/point_tracker/track", "head_msgs/msg/TrackedPoint", {
            "header": {"stamp": stamp(T0 + t), "frame_id": "nav_camera_optical_frame"}, "x": u, "y": v,
            "visible": True, "confidence": 0.9, "query_id": 3})
        reach = np.zeros((H, W, 3), np.uint8)
        reach[:, :, 2] = 25 * i
        add(t, "/reach_camera/color/image_raw", "sensor_msgs/msg/Image", {
            "header": {"stamp": stamp(T0 + t), "frame_id": "reach_camera_color_optical_frame"}, "height": H,
            "width": W, "encoding": "bgr8", "step": W * 3, "data": reach.tobytes()})
    for i in range(0, 40):
        t = 0.1 * i
        x = 0.5 * t  # walks along x
        if with_tf:
            add(t, "/tf", "tf2_msgs/msg/TFMessage", {"transforms": [
                {"header": {"stamp": stamp(T0 + t), "frame_id": "world"}, "child_frame_id": "pelvis",
                 "transform": {"translation": {"x": x, "y": 2.0, "z": 0.8}, "rotation": yaw_q(math.pi / 2)}}]})
        else:
            add(t, "/sim/ground_truth/links", "tf2_msgs/msg/TFMessage", {"transforms": [
                {"header": {"stamp": stamp(T0 + t), "frame_id": "world"}, "child_frame_id": name,
                 "transform": {"translation": {"x": x, "y": 2.0, "z": z}, "rotation": {"w": 1.0}}}
                for name, z in (("pelvis", 0.8), ("torso_link", 1.1), ("head_link", 1.3))]})
        add(t, "/localization/head_pose", "geometry_msgs/msg/PoseStamped", {
            "header": {"stamp": stamp(T0 + t), "frame_id": "world"},
            "pose": {"position": {"x": x, "y": 2.0, "z": 1.3}, "orientation": yaw_q(math.pi / 2)}})
    for i in range(2, 7):  # navigating from 1.0 s to 3.0 s
        t = i * 0.5
        add(t, "/arbiter/status", "head_msgs/msg/DeliveryStatus", {
            "header": {"stamp": stamp(T0 + t)}, "phase": 1, "detail": "walking", "distance_m": 3.0 - 0.5 * t})
        add(t, "/navigation/plan", "nav_msgs/msg/Path", {"header": {"stamp": stamp(T0 + t), "frame_id": "world"},
                                                          "poses": [{"header": {"frame_id": "world"}, "pose": {
                                                              "position": {"x": 0.5 * t + 0.1 * k, "y": 2.0,
                                                                           "z": 1.3},
                                                              "orientation": {"w": 1.0}}} for k in range(1, 11)]})
        add(t, "/wbc/targets", "head_msgs/msg/HandEyeTargets", {
            "header": {"stamp": stamp(T0 + t), "frame_id": "world"}, "source": 0,
            "head": {"position": {"x": 0.5 * t, "y": 2.0, "z": 1.24}, "orientation": {"w": 1.0}},
            "left_hand": {"position": {"x": 0.5 * t + 0.22, "y": 2.15, "z": 0.68}, "orientation": {"w": 1.0}},
            "right_hand": {"position": {"x": 0.5 * t + 0.22, "y": 1.85, "z": 0.68}, "orientation": {"w": 1.0}}})
    add(3.2, "/arbiter/status", "head_msgs/msg/DeliveryStatus", {"header": {"stamp": stamp(T0 + 3.2)}, "phase": 2,
                                                                 "distance_m": 0.9})
    add(3.5, "/arbiter/status", "head_msgs/msg/DeliveryStatus", {"header": {"stamp": stamp(T0 + 3.5)}, "phase": 3,
                                                                 "distance_m": 0.4})
    add(3.9, "/reaching/goal", "geometry_msgs/msg/PointStamped", {"header": {"stamp": stamp(T0 + 3.9)},
                                                                   "point": {"x": 80.0, "y": 60.0}})
    messages.sort(key=lambda m: m[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for t, topic, type_name, value in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, type_name, typestore=store)
            writer.write(conns[topic], int((T0 + t) * 1e9), msgs.to_cdr(msgs.from_dict(type_name, value)))


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("view") / "bag"
    write_bag(p)
    return p


def test_default_moment_is_the_end_of_navigation(bag):
    s = bagdata.load(bag)
    assert s.t_s == pytest.approx(3.0 - 0.0, abs=1e-6)  # the last NAVIGATING status
    assert (s.phase, s.detail, s.bridge_state) == ("NAVIGATING", "walking", "ACTIVE")
    assert s.distance_m == pytest.approx(1.5)
    assert s.trial == TRIAL
    assert [p for _, p, _ in s.status_history] == ["IDLE"] + ["NAVIGATING"] * 5 + ["TRANSITION", "REACHING"]
    # The newest image at 3.0 s and the track of that image (the one for 3.0 s arrives 10 ms later).
    assert s.nav_image.shape == (H, W, 3) and s.nav_stamp_s == pytest.approx(1002.5)
    assert (s.track.x, s.track.y) == pytest.approx(goal_pixel(2.5))
    u, v = goal_pixel(2.5)
    assert (s.nav_image[int(round(v)), int(round(u))] == 255).all()
    # bgr8 shown as RGB: the third byte of a bgr8 pixel is its red.
    assert tuple(s.reach_image[0, 0]) == (150, 0, 0)  # the image of 3.0 s
    assert len(s.plan) == 10 and s.plan[0].position[0] == pytest.approx(1.6)
    assert s.targets_source == "navigation"
    np.testing.assert_allclose(s.targets["left_hand"].position, [1.72, 2.15, 0.68])
    assert s.reaching_goal_px is None


def test_robot_frames_composed_from_tf(bag):
    s = bagdata.load(bag)
    assert s.frames_source == "tf"
    assert "orphan" not in s.frames  # its parent never reaches world
    # world -> pelvis at (1.5, 2, 0.8) yawed 90 degrees (the newest tf at 3.0 s), then the static chain.
    np.testing.assert_allclose(s.frames["pelvis"], [1.5, 2.0, 0.8], atol=1e-9)
    np.testing.assert_allclose(s.frames["torso_link"], [1.5, 2.0, 1.1], atol=1e-9)
    np.testing.assert_allclose(s.frames["head_link"], [1.5, 2.1, 1.3], atol=1e-9)  # +x of torso is world +y
    assert ("torso_link", "head_link") in s.frame_edges and ("world", "pelvis") in s.frame_edges
    assert len(s.head_path) == 31 and s.head_path[-1][0] == pytest.approx(1.5)


def test_other_moments(bag):
    early = bagdata.load(bag, 0.3)
    assert (early.phase, early.bridge_state) == ("IDLE", "PASSIVE")
    assert early.nav_image is None and early.track is None and early.plan == [] and early.targets == {}
    end = bagdata.load(bag, -0.0001)
    assert end.phase == "REACHING" and end.reaching_goal_px == (80.0, 60.0)
    assert end.t_s == pytest.approx(end.duration_s - 0.0001)


def test_ground_truth_links_when_the_bag_has_no_tf(tmp_path):
    p = tmp_path / "gt"
    write_bag(p, with_tf=False)
    s = bagdata.load(p)
    assert s.frames_source == "sim/ground_truth/links"
    np.testing.assert_allclose(s.frames["head_link"], [1.5, 2.0, 1.3])
    # Links joined through the URDF (pelvis -> waist joints -> torso_link -> head_link).
    assert set(s.frame_edges) == {("pelvis", "torso_link"), ("torso_link", "head_link")}


def test_tracked_goal_is_drawn_on_the_navigation_image():
    img = np.zeros((H, W, 3), np.uint8)
    track = bagdata.Track(80.0, 60.0, True, 0.9, 1, 0.0)
    out = np.asarray(draw.annotate_nav(img, track))
    r = draw.TRACK_RADIUS_PX
    ring = [out[60 + int(round(r * math.sin(a))), 80 + int(round(r * math.cos(a)))]
            for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    assert all(tuple(px) == draw.TRACK_VISIBLE_RGB for px in ring)
    assert tuple(out[60, 80]) == (0, 0, 0)  # the goal itself stays visible inside the ring
    lost = np.asarray(draw.annotate_nav(img, bagdata.Track(80.0, 60.0, False, 0.0, 1, 0.0)))
    assert tuple(lost[60, 80]) == draw.TRACK_LOST_RGB
    assert not (lost == np.array(draw.TRACK_VISIBLE_RGB)).all(axis=2).any()


def test_command_line_renders_a_png(bag, tmp_path):
    out = tmp_path / "view.png"
    r = subprocess.run([sys.executable, str(RENDER), str(bag), "-o", str(out), "--dpi", "50"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["phase"] == "NAVIGATING" and summary["plan_poses"] == 10 and summary["frames_source"] == "tf"
    assert summary["track"]["visible"] and summary["trial"] == TRIAL
    png = Image.open(out)
    assert png.size == (800, 450)
    pixels = np.asarray(png.convert("RGB")).reshape(-1, 3)
    # The plan's orange and the track ring's green are in the picture.
    for colour in ((255, 140, 0), draw.TRACK_VISIBLE_RGB):
        assert (np.abs(pixels.astype(int) - colour).sum(axis=1) < 60).sum() > 5, colour


def test_command_line_refuses_a_missing_bag(tmp_path):
    r = subprocess.run([sys.executable, str(RENDER), str(tmp_path / "none"), "-o", str(tmp_path / "x.png")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "no such bag" in r.stderr
    assert not (tmp_path / "x.png").exists()


# --------------------------------------------------------------------------------------------------------
# The relay that feeds rviz2 / Foxglove what they cannot display themselves

RELAY = HERE / "operator_view" / "relay.py"


def test_image_cdr_parser_reads_what_the_harness_writes():
    from harness import msgs

    from operator_view import relay

    img = nav_image(1.0)
    raw = msgs.to_cdr(msgs.from_dict("sensor_msgs/msg/Image", {
        "header": {"stamp": {"sec": 5, "nanosec": 7}, "frame_id": "nav_camera_optical_frame"}, "height": H,
        "width": W, "encoding": "bgr8", "step": W * 3, "data": img[:, :, ::-1].tobytes()}))
    sec, nsec, frame, h, w, enc, step, data = relay.parse_image_cdr(raw)
    assert (sec, nsec, frame, h, w, enc, step) == (5, 7, "nav_camera_optical_frame", H, W, "bgr8", W * 3)
    np.testing.assert_array_equal(relay.image_rgb(h, w, enc, step, data), img)
    with pytest.raises(relay.ImageError):
        relay.parse_image_cdr(raw[:100])


@pytest.mark.dds
def test_relay_turns_targets_into_tf_and_draws_the_track(dds, procs):
    from harness import qos as Q

    node = procs.start([sys.executable, str(RELAY)], name="operator_view_relay")
    targets = dds.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", Q.RELIABLE)
    track = dds.publisher("point_tracker/track", "head_msgs/msg/TrackedPoint", Q.SENSOR)
    image = dds.publisher("nav_camera/image_raw", "sensor_msgs/msg/Image", Q.SENSOR)
    tf = dds.subscribe("/tf", "tf2_msgs/msg/TFMessage", Q.RELIABLE.with_depth(100))
    poses = dds.subscribe("operator_view/targets", "geometry_msgs/msg/PoseArray", Q.RELIABLE)
    out = dds.subscribe("operator_view/nav_image", "sensor_msgs/msg/Image", Q.SENSOR)
    tf.wait_for_publishers(1, timeout=30)
    out.wait_for_publishers(1, timeout=30)
    targets.wait_for_subscribers(1, timeout=30)
    head = {"position": {"x": 1.0, "y": 2.0, "z": 1.24}, "orientation": yaw_q(0.5)}
    left = {"position": {"x": 1.2, "y": 2.2, "z": 0.7}, "orientation": {"w": 1.0}}
    right = {"position": {"x": 1.2, "y": 1.8, "z": 0.7}, "orientation": {"w": 1.0}}
    bad = {"position": {"x": math.nan}, "orientation": {"w": 1.0}}
    t = 42.5
    u, v = goal_pixel(1.0)
    deadline = time.monotonic() + 20
    while (not tf.messages or not out.messages) and time.monotonic() < deadline:
        targets.publish({"header": {"stamp": stamp(t), "frame_id": "world"}, "head": bad, "left_hand": left,
                         "right_hand": right, "source": 1})
        targets.publish({"header": {"stamp": stamp(t), "frame_id": "world"}, "head": head, "left_hand": left,
                         "right_hand": right, "source": 1})
        track.publish({"header": {"stamp": stamp(t), "frame_id": "nav_camera_optical_frame"}, "x": u, "y": v,
                       "visible": True, "confidence": 0.8, "query_id": 2})
        time.sleep(0.05)
        image.publish({"header": {"stamp": stamp(t), "frame_id": "nav_camera_optical_frame"}, "height": H,
                       "width": W, "encoding": "rgb8", "step": W * 3, "data": nav_image(1.0).tobytes()})
        time.sleep(0.2)
    assert tf.messages and out.messages, node.output
    m = tf.messages[-1]
    frames = {x.child_frame_id: x for x in m.transforms}
    assert set(frames) == {"wbc_target/head", "wbc_target/left_hand", "wbc_target/right_hand"}
    h = frames["wbc_target/head"]
    assert h.header.frame_id == "world"
    assert (h.transform.translation.x, h.transform.translation.y, h.transform.translation.z) == (1.0, 2.0, 1.24)
    assert h.transform.rotation.z == pytest.approx(math.sin(0.25))
    for msg in tf.messages:  # the NaN target never made it out
        assert all(math.isfinite(x.transform.translation.x) for x in msg.transforms)
    node.wait_for_output("dropped a message: wbc/targets: non-finite", timeout=5)
    pa = poses.wait_for(lambda p: len(p.poses) == 3, timeout=5)
    assert pa.poses[1].position.y == 2.2
    img = out.messages[-1]
    assert (img.height, img.width, img.encoding, img.header.stamp.sec) == (H, W, "rgb8", 42)
    rgb = np.array(img.data, np.uint8).reshape(H, W, 3)
    r = draw.TRACK_RADIUS_PX
    assert tuple(rgb[int(round(v)), int(round(u + r))]) == draw.TRACK_VISIBLE_RGB
    assert (rgb[int(round(v)), int(round(u))] == 255).all()  # the goal itself under the ring
    from harness.dds import node_names

    dds.discovery_info().wait_for(lambda i: ("/", "operator_view") in node_names([i]), timeout=10)
    code, _ = node.stop(timeout=3)
    assert code == 0, node.output


# --------------------------------------------------------------------------------------------------------
# The viewer layouts (neither viewer runs here: structure and topic names)

#: Topics the graph publishes (DESIGN.md's node table, the bridge's README) and the relay's outputs.
GRAPH_TOPICS = {"/robot_description", "/tf", "/tf_static", "/navigation/plan", "/navigation/route",
                "/navigation/obstacles", "/nav_camera/image_raw",
                "/nav_camera/camera_info", "/reach_camera/color/image_raw", "/reach_camera/camera_info",
                "/g1_bridge/state", "/arbiter/status", "/wbc/targets", "/point_tracker/track",
                "/localization/head_pose", "/operator_view/targets", "/operator_view/nav_image"}
#: Topics the 3D panel's publish tool defaults name (Foxglove's own; nothing in the graph reads them).
FOXGLOVE_TOOL_TOPICS = {"/move_base_simple/goal", "/clicked_point", "/initialpose"}


def test_rviz_layout_shows_the_operator_view():
    import yaml

    doc = yaml.safe_load((VIEWS / "head.rviz").read_text(encoding="utf-8"))
    vm = doc["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "world"
    displays = {d["Class"].split("/")[-1]: [] for d in vm["Displays"]}
    for d in vm["Displays"]:
        displays[d["Class"].split("/")[-1]].append(d)
    robot = displays["RobotModel"][0]
    assert robot["Description Source"] == "Topic"
    assert robot["Description Topic"]["Value"] == "/robot_description"
    assert robot["Description Topic"]["Durability Policy"] == "Transient Local"  # else it never gets the URDF
    assert displays["TF"][0]["Enabled"]
    assert "wbc_target/" in displays["TF"][0]["Filter (whitelist)"]
    assert displays["Path"][0]["Topic"]["Value"] == "/navigation/plan"
    assert displays["PoseArray"][0]["Topic"]["Value"] == "/operator_view/targets"
    images = {d["Topic"]["Value"]: d for d in displays["Image"]}
    assert set(images) == {"/operator_view/nav_image", "/nav_camera/image_raw", "/reach_camera/color/image_raw"}
    for d in images.values():  # the cameras publish best effort: a reliable subscription would get nothing
        assert d["Topic"]["Reliability Policy"] == "Best Effort"
    topics = {d["Topic"]["Value"] for d in vm["Displays"] if isinstance(d.get("Topic"), dict)}
    topics.add(robot["Description Topic"]["Value"])
    assert topics <= GRAPH_TOPICS, topics - GRAPH_TOPICS


def _panel_ids(node) -> list:
    if isinstance(node, str):
        return [node]
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def _topics_in(value) -> set:
    out = set()
    if isinstance(value, dict):
        for k, v in value.items():
            if isinstance(k, str) and k.startswith("/"):
                out.add(k)
            out |= _topics_in(v)
    elif isinstance(value, list):
        for v in value:
            out |= _topics_in(v)
    elif isinstance(value, str) and value.startswith("/"):
        out.add(value.split(".")[0])
    return out


def test_foxglove_layout_shows_the_operator_view():
    doc = json.loads((VIEWS / "head.foxglove.json").read_text(encoding="utf-8"))
    cfg = doc["configById"]
    ids = _panel_ids(doc["layout"])
    assert sorted(ids) == sorted(cfg), "every panel of the layout has a config and every config a place"
    kinds = {i.split("!")[0] for i in ids}
    assert {"3D", "Image", "StateTransitions", "Plot", "RawMessages"} <= kinds
    three_d = cfg["3D!head"]
    urdf = [layer for layer in three_d["layers"].values() if layer["layerId"] == "foxglove.Urdf"]
    assert urdf and urdf[0]["sourceType"] == "topic" and urdf[0]["topic"] == "/robot_description"
    assert {"/navigation/plan", "/operator_view/targets"} <= set(three_d["topics"])
    assert {cfg[i]["imageMode"]["imageTopic"] for i in ids if i.startswith("Image!")} == {
        "/operator_view/nav_image", "/reach_camera/color/image_raw"}
    paths = {p["value"] for p in cfg["StateTransitions!state"]["paths"]}
    assert {"/g1_bridge/state.data", "/arbiter/status.phase"} <= paths
    assert {p["value"] for p in cfg["Plot!distance"]["paths"]} >= {"/arbiter/status.distance_m"}
    topics = _topics_in(cfg) - FOXGLOVE_TOOL_TOPICS
    assert topics <= GRAPH_TOPICS, topics - GRAPH_TOPICS
