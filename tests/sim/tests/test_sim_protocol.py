"""Protocol tests with the harness as the controller: the simulator node is started as its own process and driven
over DDS exactly like the G1 (rt/lowcmd in, rt/lowstate out), in a private network namespace (marker `dds`)."""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest

from harness import msgs
from harness.dds import Client
from harness.periodic import Periodic
from headsim import constants as C
from headsim import scenario as S
from headsim import unitree
from headsim.model import SIM_DIR

pytestmark = pytest.mark.dds

START_TIMEOUT_S = 60.0
STAND_S = 10.0
STANDING_MIN_PELVIS_M = 0.6
COLLAPSED_MAX_PELVIS_M = 0.4
KINEMATIC_TOLERANCE = 1e-6
TRIAL = "lab_l1_stool_low"
STREAM_PERIOD_S = 0.01  # the harness streams LowCmd at 100 Hz (the robot's controller: 500 Hz)


def start_sim(procs, *args: str):
    """The node with cameras off (these tests do not need images) and its first lowstate awaited."""
    argv = [sys.executable, str(SIM_DIR / "headsim" / "__main__.py"), "--scenario", TRIAL,
            "--nav-camera-rate-hz", "0", "--reach-camera-rate-hz", "0", *args]
    proc = procs.start(argv, name="headsim")
    proc.wait_for_output(r"running trial", timeout=START_TIMEOUT_S)
    return proc


def lowcmd(q, kp, kd, mode_machine=5, corrupt_crc=False):
    cmd = msgs.from_dict("unitree_hg/msg/LowCmd", {"mode_machine": mode_machine, "motor_cmd": [
        {"mode": 1, "q": float(q[i]), "kp": float(kp[i]), "kd": float(kd[i])} if i < 29 else {"mode": 1}
        for i in range(35)]})
    unitree.seal_lowcmd(cmd)
    if corrupt_crc:
        cmd.crc ^= 0x1
    return cmd


class LowCmdStream(Periodic):
    """The latest command, published every STREAM_PERIOD_S, as the robot's own controller streams LowCmd.

    A few copies once would not do: after the simulator is restarted the dead process's reader stays matched
    until its lease runs out, so "one subscriber matched" can be the old one and single copies are lost."""

    def __init__(self, publisher):
        super().__init__(period_s=STREAM_PERIOD_S)
        self.publisher = publisher
        self.cmd = None

    def tick(self):
        cmd = self.cmd  # one reference read: the test thread may replace it meanwhile
        if cmd is not None:
            self.publisher.publish(cmd)


class Controller:
    """The harness side: publishes LowCmd, reads LowState and the ground truth of the pelvis."""

    def __init__(self, domain_id: int):
        self.client = Client(domain_id=domain_id, localhost_only=True)
        self.cmd = self.client.publisher("/lowcmd", "unitree_hg/msg/LowCmd", "sensor")
        self.base = self.client.publisher("/sim/base_pose_command", "geometry_msgs/msg/PoseStamped", "sensor")
        self.state = self.client.subscribe("/lowstate", "unitree_hg/msg/LowState", "sensor")
        self.links = self.client.subscribe("/sim/ground_truth/links", "tf2_msgs/msg/TFMessage", "sensor")
        self._stream = LowCmdStream(self.cmd).__enter__()

    def send(self, cmd) -> None:
        """Streams `cmd` from now on (`LowCmdStream`)."""
        self._stream.cmd = cmd

    def pelvis(self, msg) -> tuple[float, np.ndarray, np.ndarray]:
        for tf in msg.transforms:
            if tf.child_frame_id == "pelvis":
                t, r = tf.transform.translation, tf.transform.rotation
                stamp = tf.header.stamp.sec + 1e-9 * tf.header.stamp.nanosec
                return stamp, np.array([t.x, t.y, t.z]), np.array([r.x, r.y, r.z, r.w])
        raise AssertionError("no pelvis in sim/ground_truth/links")

    def pelvis_heights(self, duration_s: float, timeout_s: float) -> list[tuple[float, float]]:
        """(sim time, pelvis z) from now on for `duration_s` of sim time."""
        start = len(self.links.messages)
        first = self.pelvis(self.links.wait_for(timeout=timeout_s, start=start))[0]
        self.links.wait_for(lambda m: self.pelvis(m)[0] >= first + duration_s, timeout=timeout_s, start=start)
        return [(s, p[2]) for s, p, _ in map(self.pelvis, self.links.messages[start:])]

    def close(self):
        self._stream.__exit__(None, None, None)
        self.client.close()


@pytest.fixture
def controller(ros_domain_id):
    c = Controller(ros_domain_id)
    yield c
    c.close()


def real_gains_standing_cmd():
    return lowcmd(C.STANDING_Q, C.REAL_KP, C.REAL_KD)


def test_physics_real_gains_hold_the_standing_pose_or_the_band_does(procs, controller):
    start_sim(procs, "--mode", "physics")
    controller.send(real_gains_standing_cmd())
    heights = controller.pelvis_heights(STAND_S, timeout_s=120)
    lowest = min(z for _, z in heights)
    if lowest > STANDING_MIN_PELVIS_M:
        return  # stands on the real gains alone
    # It cannot: with the real ankle gains (2 × 40 N·m/rad) the ankles are far softer than the gravity torque of
    # a 35 kg body with its centre of mass 0.7 m up (≈ 240 N·m/rad), so pure PD on the startup pose tips over;
    # on the robot the learned policy balances it. The maker's simulator hangs the robot in an elastic band for
    # such tests; so does this one.
    print(f"physics mode cannot hold the startup pose on the real gains alone (pelvis fell to {lowest:.2f} m "
          f"within {STAND_S} s); repeating with the support band")
    procs.stop_all()
    controller.state.clear()
    controller.links.clear()
    start_sim(procs, "--mode", "physics", "--support-band", "true")
    controller.send(real_gains_standing_cmd())
    heights = controller.pelvis_heights(STAND_S, timeout_s=120)
    assert min(z for _, z in heights) > STANDING_MIN_PELVIS_M
    # The band carries the body, the PD law holds the joints: they stay near the commanded pose.
    state = controller.state.wait_for(timeout=5, start=len(controller.state.messages))
    q = np.array([state.motor_state[i].q for i in range(29)])
    assert np.max(np.abs(q - np.array(C.STANDING_Q))) < 0.1


def test_physics_zero_gains_collapse(procs, controller):
    start_sim(procs, "--mode", "physics")
    controller.send(lowcmd(C.STANDING_Q, [0.0] * 29, [0.0] * 29))
    heights = controller.pelvis_heights(3.0, timeout_s=120)
    assert heights[-1][1] < COLLAPSED_MAX_PELVIS_M, f"pelvis still at {heights[-1][1]:.2f} m after 3 s"


def test_bad_crc_is_ignored_and_kinematic_mode_reaches_the_command(procs, controller):
    start_sim(procs, "--mode", "kinematic")
    target = np.array(C.STANDING_Q)
    target[[0, 3, 4, 12, 15, 18, 22, 25]] = [-0.4, 0.8, -0.35, 0.3, -0.5, 1.0, 0.2, 0.7]
    # A bad CRC first: the robot drops such commands silently, so must the simulator.
    controller.send(lowcmd(target, C.REAL_KP, C.REAL_KD, corrupt_crc=True))
    time.sleep(0.5)
    n = len(controller.state.messages)
    s = controller.state.wait_for(timeout=10, start=n)
    q = np.array([s.motor_state[i].q for i in range(29)])
    np.testing.assert_allclose(q, np.float32(C.STANDING_Q), atol=KINEMATIC_TOLERANCE)
    # The same command sealed correctly is applied.
    controller.send(lowcmd(target, C.REAL_KP, C.REAL_KD))
    yaw = 0.7
    pos = np.array([-3.2, 1.5, 0.70])
    quat_xyzw = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    controller.base.wait_for_subscribers(1, timeout=20)
    for _ in range(5):
        controller.base.publish({"header": {"frame_id": "world"}, "pose": {
            "position": dict(zip("xyz", pos)), "orientation": dict(zip("xyzw", quat_xyzw))}})
        time.sleep(0.01)
    f32 = np.float32(target).astype(float)  # LowCmd carries float32

    imu_wxyz = np.array([quat_xyzw[3], 0.0, 0.0, quat_xyzw[2]])

    def reached(m) -> bool:
        q_ok = np.max(np.abs(np.array([m.motor_state[i].q for i in range(29)]) - f32)) <= KINEMATIC_TOLERANCE
        return q_ok and np.max(np.abs(np.array(m.imu_state.quaternion) - imu_wxyz)) <= KINEMATIC_TOLERANCE

    s = controller.state.wait_for(reached, timeout=20, start=n)
    assert s.mode_machine == C.MODE_MACHINE_G1_29DOF
    assert unitree.unitree_crc(unitree.pack_lowstate(s)) == s.crc
    links = controller.links.wait_for(
        lambda m: np.max(np.abs(controller.pelvis(m)[1] - pos)) <= KINEMATIC_TOLERANCE, timeout=20)
    _, p, q = controller.pelvis(links)
    assert min(np.max(np.abs(q - quat_xyzw)), np.max(np.abs(q + quat_xyzw))) <= KINEMATIC_TOLERANCE
    # Walking the pelvis into a table shows up as contacts in the ground truth.
    contacts = controller.client.subscribe("/sim/ground_truth/contacts", "diagnostic_msgs/msg/DiagnosticArray",
                                           "sensor")
    for _ in range(5):
        controller.base.publish({"header": {"frame_id": "world"}, "pose": {
            "position": {"x": 1.5, "y": -1.9, "z": 0.793}, "orientation": {"w": 1.0}}})
        time.sleep(0.01)
    hit = contacts.wait_for(lambda m: len(m.status) > 0, timeout=20)
    assert all(s.hardware_id.startswith("furniture/table_a/") for s in hit.status)
    # sim/reset puts the trial's start pose back.
    reply = controller.client.service_call("/sim/reset", "std_srvs/srv/Trigger", timeout=20)
    assert reply.success and TRIAL in reply.message


def test_cameras_clock_head_pose_and_trial_switch(procs, controller):
    """Both cameras arrive with matching camera_info; /clock runs; head_pose is URDF head_link; sim/scenario loads
    another trial."""
    c = controller.client
    nav = c.subscribe("/nav_camera/image_raw", "sensor_msgs/msg/Image", "sensor")
    nav_info = c.subscribe("/nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
    color = c.subscribe("/reach_camera/color/image_raw", "sensor_msgs/msg/Image", "sensor")
    depth = c.subscribe("/reach_camera/depth/image_raw", "sensor_msgs/msg/Image", "sensor")
    reach_info = c.subscribe("/reach_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor")
    clock = c.subscribe("/clock", "rosgraph_msgs/msg/Clock", "sensor")
    head = c.subscribe("/localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
    trial = c.subscribe("/sim/trial", "std_msgs/msg/String", "latched")
    argv = [sys.executable, str(SIM_DIR / "headsim" / "__main__.py"), "--scenario", TRIAL, "--mode", "kinematic",
            "--nav-camera-rate-hz", "2", "--reach-camera-rate-hz", "2", "--max-real-time-factor", "1"]
    procs.start(argv, name="headsim").wait_for_output(r"running trial", timeout=START_TIMEOUT_S)

    img = nav.wait_for(timeout=60)
    assert (img.width, img.height, img.encoding, img.step) == (640, 480, "rgb8", 1920)
    assert img.header.frame_id == "nav_camera_optical_frame" and len(img.data) == 640 * 480 * 3
    info = nav_info.wait_for(timeout=10)
    assert list(info.k) == pytest.approx([320.0, 0, 319.5, 0, 320.0, 239.5, 0, 0, 1])
    img = color.wait_for(timeout=30)
    assert (img.encoding, img.header.frame_id) == ("rgb8", "reach_camera_color_optical_frame")
    d = depth.wait_for(timeout=30)
    assert (d.encoding, d.step, d.header.frame_id) == ("32FC1", 640 * 4, "reach_camera_color_optical_frame")
    z = np.frombuffer(bytes(d.data), dtype="<f4")
    assert np.nanmin(z) > 0.3 and np.nanmax(z) < 10.0  # the floor ahead, in metres
    assert reach_info.wait_for(timeout=10).k[0] == pytest.approx(C.REACH_FX)

    stamps = [m.clock.sec + 1e-9 * m.clock.nanosec for m in clock.wait_for_count(20, timeout=20)]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    pose = head.wait_for(timeout=10).pose
    # head_link = torso_link + (0.0039635, 0, −0.044): at the standing start pose that is the pelvis origin.
    start = S.load(TRIAL).start_pose
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z],
                               [start.x + 0.0, start.y, C.STANDING_PELVIS_HEIGHT_M], atol=1e-6)
    assert trial.wait_for(timeout=30).data == TRIAL

    other = "kitchen_l2_shelf_high"
    switch = c.publisher("/sim/scenario", "std_msgs/msg/String", "reliable")
    switch.wait_for_subscribers(1, timeout=20)
    switch.publish({"data": other})
    assert trial.wait_for(lambda m: m.data == other, timeout=60).data == other
    target = S.load(other).start_pose
    n = len(head.messages)
    pose = head.wait_for(lambda m: abs(m.pose.position.x - target.x) < 1e-6, timeout=60, start=n).pose
    assert pose.position.y == pytest.approx(target.y, abs=1e-6)


def test_the_simulator_is_listed_as_a_ros_node(procs, controller):
    from harness.dds import node_names

    info = controller.client.discovery_info()
    proc = start_sim(procs, "--mode", "kinematic")
    info.wait_for(lambda m: any(n.node_name == "headsim" for n in m.node_entities_info_seq), timeout=30)
    assert ("/", "headsim") in node_names(info.messages)
    rc, seconds = proc.stop()  # SIGINT: a clean stop within a second, as every node of the graph
    assert rc == 0 and seconds < 1.5, (rc, seconds)
