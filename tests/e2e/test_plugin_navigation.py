"""The Python replacement of `navigation` (tests/e2e/plugin_navigation.py): its planner on canned inputs, and the
node over DDS against the harness playing the rest of the graph.

Run: PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python -m pytest tests/e2e/test_plugin_navigation.py
(the DDS tests skip outside a private network namespace). The full delivery with it is the delivery runner's.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import plugin_navigation as N  # noqa: E402

PLUGIN = HERE / "plugin_navigation.py"
URDF = N.REPO_ROOT / "urdf" / "g1_29dof.urdf"
# The simulator's navigation camera (tests/sim/README.md): 640x480, fx = fy = 320, centre (319.5, 239.5).
K = [320.0, 0.0, 319.5, 0.0, 320.0, 239.5, 0.0, 0.0, 1.0]
WIDTH, HEIGHT = 640, 480
HEAD_LINK_Z_M = 0.8  # the standing G1's head_link height, roughly (head_track 1.24 m)
TRACK_EVERY = 3      # a track every 3rd tick: 10 Hz images, 30 Hz control


def project(nav: N.Navigator, head: N.Transform, point: np.ndarray):
    cam = head * nav.head_link_to_camera
    pc = cam.rotation.T @ (point - cam.translation)
    return K[0] * pc[0] / pc[2] + K[2], K[4] * pc[1] / pc[2] + K[5], pc[2]


def head_pose(x: float, y: float, yaw: float) -> N.Transform:
    return N.Transform(N.yaw_matrix(yaw), np.array([x, y, HEAD_LINK_Z_M]))


def walk(goal, start=(0.0, 0.0, 0.0), seconds=40.0, p=None, follow=True):
    """Closed loop on numbers: the robot's head follows the commanded head_track exactly (kinematic mode)."""
    p = p or N.Params()
    nav = N.Navigator(p, N.UrdfFrames(URDF))
    assert nav.on_camera_info(K, WIDTH, HEIGHT) is None
    head = head_pose(*start)
    rate = p.rate_hz
    history = []
    for i in range(int(seconds * rate)):
        t = i / rate
        assert nav.on_head_pose(t, head.translation, N.matrix_to_quat(head.rotation)) is None
        if i % TRACK_EVERY == 0:
            u, v, depth = project(nav, head, goal)
            visible = depth > 0 and 0 <= u < WIDTH and 0 <= v < HEIGHT
            nav.on_track(t, u if visible else 0.0, v if visible else 0.0, visible, 7)
        s = nav.tick(t)
        if s is not None:
            history.append((t, s))
            if follow:
                head = nav.head_track_pose(s) * nav.head_link_to_head_track.inverse()
    return nav, history


def yaw_of(r: np.ndarray) -> float:
    return math.atan2(r[1, 0], r[0, 0])


def test_urdf_frames_are_the_design_mount():
    f = N.UrdfFrames(URDF)
    # urdf/README.md: head_track = head_link + (0, 0, 0.444); nav_camera_link = head_track + (0.06, 0, 0).
    np.testing.assert_allclose(f.transform("head_link", "head_track").translation, [0, 0, 0.444], atol=1e-9)
    cam = f.transform("head_track", "nav_camera_optical_frame")
    np.testing.assert_allclose(cam.translation, [0.06, 0, 0], atol=1e-9)
    # REP-103 optical frame: z forward (= x of the head), x right (= -y), y down (= -z).
    np.testing.assert_allclose(cam.rotation, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-9)


def test_triangulation_of_exact_rays():
    goal = np.array([2.0, -1.0, 0.7])
    origins = np.array([[0, 0, 1.2], [0.5, 0.1, 1.2], [1.0, -0.2, 1.25]])
    dirs = np.array([(goal - o) / np.linalg.norm(goal - o) for o in origins])
    point, residual = N.triangulate(origins, dirs)
    np.testing.assert_allclose(point, goal, atol=1e-9)
    assert residual < 1e-9


@pytest.mark.parametrize("goal, start", [
    (np.array([3.0, 1.0, 0.9]), (0.0, 0.0, 0.0)),        # ahead and to the left, table height
    (np.array([-1.0, 2.5, 1.4]), (0.5, 0.0, 1.5)),       # 35 degrees off the heading, high shelf
    (np.array([2.5, -0.5, 0.5]), (0.0, 0.0, -0.1)),      # a stool seat, below the camera
])
def test_walks_to_the_stop_distance_facing_the_goal(goal, start):
    p = N.Params()
    nav, history = walk(goal, start)
    assert nav.goals.goal is not None, "the goal was never triangulated"
    np.testing.assert_allclose(nav.goals.goal, goal, atol=0.02)
    t, s = history[-1]
    assert nav.walker.arrived(s, nav.goals)
    assert np.linalg.norm(goal[:2] - s.xy) == pytest.approx(p.stop_distance_m, abs=0.02)
    bearing = math.atan2(goal[1] - s.xy[1], goal[0] - s.xy[0])
    assert abs(N.wrap_angle(bearing - s.yaw)) < 0.02
    # Speed and turn rate limits hold on every tick.
    dt = 1.0 / p.rate_hz
    for (_, a), (_, b) in zip(history, history[1:]):
        assert np.linalg.norm(b.xy - a.xy) <= p.max_speed_m_s * dt + 1e-9
        assert abs(N.wrap_angle(b.yaw - a.yaw)) <= p.max_yaw_rate_rad_s * dt + 1e-9
    # The head stays at the height it started at (walking does not bob the camera).
    assert {round(s.z, 9) for _, s in history} == {round(history[0][1].z, 9)}


def test_turns_in_place_before_walking_to_a_goal_far_off_the_heading():
    p = N.Params()
    goal = np.array([2.0, 1.68, 1.0])  # 40 degrees to the left (the view's edge is at 45)
    nav, history = walk(goal, (0.0, 0.0, 0.0), seconds=3.0)
    first = history[0][1]
    turning = 0
    for _, s in history:
        bearing = math.atan2(goal[1] - s.xy[1], goal[0] - s.xy[0])
        if abs(N.wrap_angle(bearing - s.yaw)) > p.turn_in_place_rad + p.max_yaw_rate_rad_s / p.rate_hz:
            turning += 1
            assert np.linalg.norm(s.xy - first.xy) < 1e-9, "walked while the goal was far off the heading"
    assert turning >= 2
    assert np.linalg.norm(history[-1][1].xy - first.xy) > 0.1, "never started walking"


def test_hands_are_carried_level_in_the_head_yaw_frame():
    p = N.Params()
    nav, history = walk(np.array([3.0, 1.0, 0.9]), seconds=5.0)
    for _, s in history[::15]:
        tg = nav.targets(s)
        head = tg["head"]
        assert abs(yaw_of(head.rotation) - s.yaw) < 1e-9
        np.testing.assert_allclose(head.rotation[:, 2], [0, 0, 1], atol=1e-9)  # level head
        for side, xyz in (("left_hand", p.carry_left_xyz), ("right_hand", p.carry_right_xyz)):
            rel = N.Transform(N.yaw_matrix(s.yaw), head.translation).inverse() * tg[side]
            np.testing.assert_allclose(rel.translation, xyz, atol=1e-9)
            q = np.array(p.carry_quat_xyzw)
            np.testing.assert_allclose(N.matrix_to_quat(rel.rotation), q / np.linalg.norm(q), atol=1e-9)
        assert tg["left_hand"].translation[2] == pytest.approx(head.translation[2] - 0.56)


def test_plan_is_the_walker_rolled_ahead():
    p = N.Params()
    goal = np.array([4.0, 0.0, 1.0])
    nav, history = walk(goal, seconds=4.0)
    s = history[-1][1]
    plan = nav.plan(s)
    assert len(plan) == p.horizon
    d = [np.linalg.norm(goal[:2] - pose.translation[:2]) for pose in plan]
    assert all(b <= a + 1e-9 for a, b in zip(d, d[1:])), "plan poses do not approach the goal"
    # Eye poses: 6 cm in front of head_track, at its height, looking along the head's heading.
    first = plan[0]
    assert first.translation[2] == pytest.approx(s.z)
    assert np.linalg.norm(plan[-1].translation[:2] - s.xy) <= p.max_speed_m_s * p.horizon * p.step_s + 0.06 + 1e-9


def test_robot_that_does_not_follow_is_not_outrun():
    p = N.Params()
    nav, history = walk(np.array([4.0, 0.0, 1.0]), seconds=5.0, follow=False)
    start = history[0][1].xy
    assert max(np.linalg.norm(s.xy - start) for _, s in history) <= p.max_lead_m + 1e-9


def test_new_query_forgets_the_old_goal():
    nav, _ = walk(np.array([3.0, 0.0, 1.0]), seconds=10.0)
    assert nav.goals.goal is not None
    head = nav.poses[-1]
    assert nav.on_track(head.t, 320.0, 240.0, True, query_id=8) is None
    assert nav.goals.goal is None and nav.query_id == 8


@pytest.mark.parametrize("inputs, reason", [
    (("track", 0.0, math.nan, 10.0, True, 7), "non-finite"),
    (("track", 0.0, 700.0, 10.0, True, 7), "outside the image"),
    (("track", 50.0, 320.0, 240.0, True, 7), "no head pose"),
    (("pose", 0.0, (0.0, 0.0, math.inf), (0, 0, 0, 1)), "non-finite"),
    (("pose", 0.0, (0.0, 0.0, 1.0), (0, 0, 0, 2.0)), "non-unit"),
])
def test_unusable_messages_are_dropped_with_a_reason(inputs, reason):
    nav = N.Navigator(N.Params(), N.UrdfFrames(URDF))
    nav.on_camera_info(K, WIDTH, HEIGHT)
    nav.on_head_pose(0.0, (0.0, 0.0, HEAD_LINK_Z_M), (0, 0, 0, 1))
    kind, *args = inputs
    why = nav.on_track(*args) if kind == "track" else nav.on_head_pose(*args)
    assert why is not None and reason in why
    assert nav.goals.origins == [] or kind == "pose"


def test_bad_parameter_exits_2_naming_it():
    r = subprocess.run([sys.executable, str(PLUGIN), "--ros-args", "-p", "max_speed_m_s:=-1.0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["error: max_speed_m_s: must be in (0, inf], got -1.0"]
    r = subprocess.run([sys.executable, str(PLUGIN), "--ros-args", "-p", "speed:=1.0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "speed: unknown parameter" in r.stderr


def test_params_file_and_remaps(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**: {ros__parameters: {use_sim_time: true, other_nodes_parameter: 3}}\n"
                 "nav2: {ros__parameters: {max_speed_m_s: 0.25, horizon: 5, use_depth: true,"
                 " goal: {max_rays: 9}}}\n")
    a = N.parse_args(["--ros-args", "-r", "__node:=nav2", "--params-file", str(f), "-p", "horizon:=7",
                      "-r", "point_tracker/track:=/tracker/track"])
    # use_depth and goal.max_rays belong to the Rust node: warned about and ignored, not an error.
    assert (a.node_name, a.params.use_sim_time, a.params.max_speed_m_s, a.params.horizon) == ("nav2", True, 0.25, 7)
    assert a.remaps == {"point_tracker/track": "tracker/track"}


# --------------------------------------------------------------------------------------------------------
# Over DDS: the node as a process, the harness publishing what the graph would

def _stamp(t: float) -> dict:
    return {"sec": int(math.floor(t)), "nanosec": int((t - math.floor(t)) * 1e9)}


@pytest.mark.dds
def test_node_publishes_targets_and_plan_from_canned_inputs(dds, procs):
    from harness import qos as Q

    node = procs.start([sys.executable, str(PLUGIN), "--ros-args", "-p", "use_sim_time:=true"],
                       name="plugin_navigation")
    clock = dds.publisher("/clock", "rosgraph_msgs/msg/Clock", Q.RELIABLE)
    info = dds.publisher("nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", Q.SENSOR)
    pose = dds.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", Q.SENSOR)
    track = dds.publisher("point_tracker/track", "head_msgs/msg/TrackedPoint", Q.SENSOR)
    targets = dds.subscribe("navigation/targets", "head_msgs/msg/HandEyeTargets", Q.RELIABLE, keep=10000)
    plans = dds.subscribe("navigation/plan", "nav_msgs/msg/Path", Q.RELIABLE, keep=10)
    targets.wait_for_publishers(1, timeout=30)
    track.wait_for_subscribers(1, timeout=30)

    nav = N.Navigator(N.Params(), N.UrdfFrames(URDF))
    head = head_pose(0.0, 0.0, 0.0)
    goal = np.array([3.0, 1.5, 1.0])
    q = N.matrix_to_quat(head.rotation)
    sim_t = 100.0
    sent_bad = False
    deadline = time.monotonic() + 20.0
    while targets.count < 60 and time.monotonic() < deadline:
        # 10 ms of sim time per 10 ms of wall time; the robot stands still (the node must not outrun it).
        sim_t += 0.01
        clock.publish({"clock": _stamp(sim_t)})
        pose.publish({"header": {"stamp": _stamp(sim_t), "frame_id": "world"},
                      "pose": {"position": dict(zip("xyz", head.translation)), "orientation": dict(zip("xyzw", q))}})
        if round(sim_t * 100) % 10 == 0:
            info.publish({"header": {"stamp": _stamp(sim_t), "frame_id": "nav_camera_optical_frame"},
                          "width": WIDTH, "height": HEIGHT, "k": K})
            u, v, _ = project(nav, head, goal)
            if not sent_bad:  # one unusable track first: dropped, counted, logged
                track.publish({"header": {"stamp": _stamp(sim_t)}, "x": math.nan, "y": v, "visible": True,
                               "query_id": 1})
                sent_bad = True
            track.publish({"header": {"stamp": _stamp(sim_t), "frame_id": "nav_camera_optical_frame"},
                           "x": u, "y": v, "visible": True, "confidence": 0.9, "query_id": 1})
        time.sleep(0.01)
    msgs = targets.messages
    assert len(msgs) >= 60, f"{len(msgs)} targets in 20 s\n{node.output}"
    node.wait_for_output(r"dropped a message: track: non-finite pixel", timeout=5)

    head_track0 = head * nav.head_link_to_head_track
    bearing = math.atan2(goal[1], goal[0])
    for m in msgs:
        assert m.source == N.SOURCE_NAVIGATION and m.header.frame_id == "world"
        for part in (m.head, m.left_hand, m.right_hand):
            vals = [part.position.x, part.position.y, part.position.z, part.orientation.x, part.orientation.y,
                    part.orientation.z, part.orientation.w]
            assert all(math.isfinite(v) for v in vals)
            assert math.sqrt(sum(v * v for v in vals[3:])) == pytest.approx(1.0, abs=1e-9)
        # Never more than max_lead_m ahead of the (standing) robot.
        assert math.hypot(m.head.position.x - head_track0.translation[0],
                          m.head.position.y - head_track0.translation[1]) <= N.Params().max_lead_m + 1e-6
        assert m.head.position.z == pytest.approx(head_track0.translation[2])
        assert m.left_hand.position.z == pytest.approx(m.head.position.z - 0.56)
    # The head target turns towards the goal's bearing, at most max_yaw_rate_rad_s (sim time).
    def yaw(m):
        o = m.head.orientation
        return math.atan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z))
    yaws = [yaw(m) for m in msgs]
    assert yaws[-1] > yaws[0] and abs(N.wrap_angle(bearing - yaws[-1])) < abs(N.wrap_angle(bearing - yaws[0]))
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]
    assert all(100.0 < s <= sim_t + 1e-6 for s in stamps), "targets not stamped with the sim clock"
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 20.0 <= rate <= 31.0, f"{rate:.1f} targets per simulated second (30 expected)"
    for a, b in zip(msgs, msgs[1:]):
        dt = (b.header.stamp.sec + b.header.stamp.nanosec * 1e-9) - (a.header.stamp.sec + a.header.stamp.nanosec * 1e-9)
        assert abs(N.wrap_angle(yaw(b) - yaw(a))) <= N.Params().max_yaw_rate_rad_s * dt + 1e-6
    from harness.dds import node_names

    infos = dds.discovery_info()
    infos.wait_for(lambda i: ("/", "navigation") in node_names([i]), timeout=10)  # `ros2 node list` shows it
    plan = plans.wait_for(lambda m: len(m.poses) == N.Params().horizon, timeout=5)
    assert plan.header.frame_id == "world"
    assert all(p.header.frame_id == "world" for p in plan.poses)

    code, _ = node.stop(timeout=3)
    assert code == 0, node.output


# --------------------------------------------------------------------------------------------------------
# Against the simulator: its camera, frames and head pose, with an ideal tracker and controller played here

SIM_MAIN = N.REPO_ROOT / "tests" / "sim" / "headsim" / "__main__.py"
SIM_TRIAL = "lab_l1_table_mid"
SIM_WALL_TIMEOUT_S = 150.0


def _tf(tr) -> N.Transform:
    v, q = tr.transform.translation, tr.transform.rotation
    return N.Transform(N.quat_to_matrix([q.x, q.y, q.z, q.w]), np.array([v.x, v.y, v.z]))


@pytest.mark.dds
def test_walks_the_simulated_robot_to_the_target(dds, procs):
    """The plug-in in the loop with headsim (kinematic): tracks are the true target projected through the
    simulator's camera_info and camera pose (an ideal point_tracker), and the pelvis is moved so that head_track
    sits where navigation/targets puts it (an ideal whole-body controller). The plug-in must bring the head to the
    stop distance in front of the true target, facing it: its frame conventions agree with the simulator's."""
    from harness import qos as Q

    try:
        import mujoco  # noqa: F401
        from headsim import model as sim_model
        sim_model.model_dir()
    except Exception as exc:  # the robot model is fetched by scripts/setup
        pytest.skip(f"simulator not available: {exc}")
    sim = procs.start([sys.executable, str(SIM_MAIN), "--ros-args", "-p", "mode:=kinematic",
                       "-p", f"scenario:={SIM_TRIAL}", "-p", "nav_camera_rate_hz:=2.0",
                       "-p", "reach_camera_rate_hz:=0.0", "-p", "max_real_time_factor:=1.0"], name="headsim")
    nav = procs.start([sys.executable, str(PLUGIN), "--ros-args", "-p", "use_sim_time:=true"], name="plugin")
    links = dds.subscribe("sim/ground_truth/links", "tf2_msgs/msg/TFMessage", Q.SENSOR, keep=4)
    truth = dds.subscribe("sim/ground_truth/targets", "tf2_msgs/msg/TFMessage", Q.SENSOR, keep=2)
    info = dds.subscribe("nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", Q.SENSOR, keep=2)
    targets = dds.subscribe("navigation/targets", "head_msgs/msg/HandEyeTargets", Q.RELIABLE, keep=4)
    track = dds.publisher("point_tracker/track", "head_msgs/msg/TrackedPoint", Q.SENSOR)
    base = dds.publisher("sim/base_pose_command", "geometry_msgs/msg/PoseStamped", Q.SENSOR)
    links.wait_for_count(1, timeout=120)
    info.wait_for_count(1, timeout=60)
    truth.wait_for_count(1, timeout=30)
    target_name = SIM_TRIAL.split("_", 2)[2]
    goal = next(_tf(t).translation for t in truth.messages[-1].transforms if t.child_frame_id.endswith(target_name))
    k = np.array(info.messages[-1].k).reshape(3, 3)
    first = {t.child_frame_id: _tf(t) for t in links.messages[-1].transforms}
    head_track_in_pelvis = first["pelvis"].inverse() * first["head_track"]
    p = N.Params()
    deadline = time.monotonic() + SIM_WALL_TIMEOUT_S
    last_track = 0.0
    frames = first
    settled = 0
    while time.monotonic() < deadline and settled < 30:
        m = links.messages[-1]
        frames = {t.child_frame_id: _tf(t) for t in m.transforms}
        if time.monotonic() - last_track > 0.1:  # 10 Hz tracks of the true target
            cam = frames["nav_camera_optical_frame"]
            pc = cam.rotation.T @ (goal - cam.translation)
            u, v = k[0, 0] * pc[0] / pc[2] + k[0, 2], k[1, 1] * pc[1] / pc[2] + k[1, 2]
            visible = bool(pc[2] > 0 and 0 <= u < WIDTH and 0 <= v < HEIGHT)
            track.publish({"header": {"stamp": {"sec": m.transforms[0].header.stamp.sec,
                                                "nanosec": m.transforms[0].header.stamp.nanosec},
                                      "frame_id": "nav_camera_optical_frame"},
                           "x": float(u) if visible else 0.0, "y": float(v) if visible else 0.0,
                           "visible": visible, "confidence": 1.0, "query_id": 1})
            last_track = time.monotonic()
        if targets.messages:
            h = targets.messages[-1].head
            head = N.Transform(N.quat_to_matrix([h.orientation.x, h.orientation.y, h.orientation.z, h.orientation.w]),
                               np.array([h.position.x, h.position.y, h.position.z]))
            pelvis = head * head_track_in_pelvis.inverse()
            base.publish({"header": {"stamp": targets.messages[-1].header.stamp, "frame_id": "world"},
                          "pose": {"position": dict(zip("xyz", map(float, pelvis.translation))),
                                   "orientation": dict(zip("xyzw", map(float, N.matrix_to_quat(pelvis.rotation))))}})
        ht = frames["head_track"].translation
        settled = settled + 1 if abs(np.linalg.norm(goal[:2] - ht[:2]) - p.stop_distance_m) < 0.03 else 0
        time.sleep(0.02)
    ht = frames["head_track"]
    d = goal[:2] - ht.translation[:2]
    fwd = ht.rotation[:, 0]
    assert np.linalg.norm(d) == pytest.approx(p.stop_distance_m, abs=0.03), \
        f"head_track at {ht.translation}, target at {goal}\n{nav.output[-2000:]}"
    assert abs(N.wrap_angle(math.atan2(d[1], d[0]) - math.atan2(fwd[1], fwd[0]))) < 0.05
    assert ht.translation[2] == pytest.approx(first["head_track"].translation[2], abs=0.01)
    assert nav.running and sim.running


def test_goal_at_camera_height_straight_ahead_is_triangulated_by_walking_off_its_bearing():
    # Straight at a goal at the camera's height: without the sideways offset no ray would differ from the first.
    p = N.Params()
    frames = N.UrdfFrames(URDF)
    cam_z = HEAD_LINK_Z_M + frames.transform("head_link", "nav_camera_optical_frame").translation[2]
    goal = np.array([4.0, 0.0, cam_z])
    nav, history = walk(goal, seconds=40.0)
    assert nav.goals.goal is not None
    np.testing.assert_allclose(nav.goals.goal, goal, atol=0.03)
    walked_blind = max(s.walked_unknown_m for _, s in history)
    assert 0.0 < walked_blind < p.max_unknown_walk_m
    assert np.linalg.norm(goal[:2] - history[-1][1].xy) == pytest.approx(p.stop_distance_m, abs=0.02)


def test_holds_after_max_unknown_walk_when_the_rays_never_meet():
    # A goal at infinity (the pixel never changes while the robot moves): no distance ever, so it stops.
    p = N.Params()
    nav = N.Navigator(p, N.UrdfFrames(URDF))
    nav.on_camera_info(K, WIDTH, HEIGHT)
    head = head_pose(0.0, 0.0, 0.0)
    s = None
    for i in range(30 * 30):
        t = i / 30
        nav.on_head_pose(t, head.translation, N.matrix_to_quat(head.rotation))
        if i % TRACK_EVERY == 0:
            nav.on_track(t, 319.5, 239.5, True, 1)
        s = nav.tick(t)
        head = nav.head_track_pose(s) * nav.head_link_to_head_track.inverse()
    assert nav.goals.goal is None
    assert s.walked_unknown_m == pytest.approx(p.max_unknown_walk_m)
    assert np.linalg.norm(s.xy) == pytest.approx(p.max_unknown_walk_m, abs=1e-6)
