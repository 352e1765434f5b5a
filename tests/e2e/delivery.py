#!/usr/bin/env python3
"""One HEAD delivery in the simulator, end to end, as an operator would run it.

Starts the whole graph with ``headctl launch`` (default ``launch_configs/sim.yaml``: the MuJoCo simulator in kinematic
mode, g1_bridge, the ``ik`` whole-body controller, point_tracker, navigation, reaching, arbiter), arms the bridge, plays
the operator: picks the target's pixel in the current navigation image (the simulator's ground truth projected through
``nav_camera/camera_info``: the pixel a person would click), sends the ``deliver`` action, prints every phase as it
happens and the result, and writes into ``--out``:

- ``result.json``: the trial's outcome as the benchmark counts it, judged from the simulator's ground truth and not
  from what the arbiter claims (a hand within ``success_radius_m`` of the target's surface before the time budget,
  and no robot link touching furniture), next to the action's own result;
- ``bag/``: a rosbag2 MCAP bag of the run (``headctl bag record -a``), which ``ros2 bag play`` and Foxglove read;
- ``video.mp4``: the egocentric navigation video with the tracked goal and the phase drawn on it;
- ``topdown.png``: a top-down plot of the room, the path of the head, the hands and the planned eye poses.

Usage (inside a private network namespace, as ``scripts/demo`` does)::

    PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python tests/e2e/delivery.py \
        --scenario kitchen_l1_counter_back --out out/delivery

Everything it measures comes from DDS topics, so the same runner drives any graph that implements the topics of
DESIGN.md (see ``--launch``: the plug-in navigation of ``launch_configs/sim_plugin_navigation.yaml``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np

TESTS_DIR = Path(__file__).resolve().parents[1]
REPO_ROOT = TESTS_DIR.parent
for p in (TESTS_DIR, TESTS_DIR / "sim", TESTS_DIR / "e2e"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from harness import procs  # noqa: E402
from harness.dds import Client  # noqa: E402

from headsim import scenario as scenarios  # noqa: E402
from headsim import model as sim_model  # noqa: E402

#: DeliveryStatus.phase / Deliver feedback phase values (msgs/head_msgs/msg/DeliveryStatus.msg).
PHASES = ["IDLE", "NAVIGATING", "TRANSITION", "REACHING", "SUCCEEDED", "FAILED", "STOPPED"]
#: The phases that end a delivery, and how long (wall) the runner waits for that status after the action result.
TERMINAL_PHASES = ("SUCCEEDED", "FAILED", "STOPPED")
FINAL_STATUS_TIMEOUT_S = 3.0
#: The frames the simulator's ground truth names (tests/sim/README.md).
NAV_OPTICAL = "nav_camera_optical_frame"
HAND_FRAMES = ("left_hand_track", "right_hand_track")
HEAD_FRAME = "head_track"
PELVIS_FRAME = "pelvis"
#: A pelvis lower than this (ground truth, metres) is a fall: standing it is at 0.72-0.79 m.
FALLEN_PELVIS_HEIGHT_M = 0.5
#: Launch arguments of a delivery in MuJoCo physics on the walking policy (`--physics`).
PHYSICS_LAUNCH_ARGS = ["mode:=physics", "controller_backend:=locomotion", "reach_body:=standing"]
#: Wall-clock allowance on top of the trial's sim-time budget: the simulator may run slower than real time.
DEFAULT_WALL_FACTOR = 4.0
#: Lockstep (tests/sim/README.md): the runner is one loop of the graph, so what it does happens at the same sim time in
#: every run: it calls g1_bridge/arm at ARM_AT_S and sends the goal at the trial's goal time (simulated seconds).
ARM_AT_S = 1.0
GOAL_AT_S = {"kinematic": 4.0, "physics": 8.0}  # physics: after the gantry release (3 s after the ramp) and settling
OPERATOR_LOOP = "/delivery:operator"
#: Seconds to wait for the graph to come up (discovery, first images, the bridge reaching ACTIVE).
STARTUP_TIMEOUT_S = 60.0
#: How often the runner samples the ground truth while the trial runs, seconds (wall clock).
POLL_S = 0.05


@dataclass
class TrialResult:
    scenario: str
    room: str
    layout: str
    target: str
    success: bool = False
    outcome: str = "not run"  # success | miss | collision | fall | error
    reason: str = ""
    time_to_reach_s: Optional[float] = None  # sim time from the goal to the first ground-truth touch
    duration_s: float = 0.0  # sim time from the goal to the action's end
    final_hand_error_m: Optional[float] = None  # closest hand to the target's surface at the end, metres
    min_hand_error_m: Optional[float] = None
    collisions: List[str] = field(default_factory=list)  # "link/furniture geom" pairs that touched
    first_contact_s: Dict[str, float] = field(default_factory=dict)  # pair -> sim time since the goal of its first touch
    min_pelvis_height_m: Optional[float] = None  # lowest pelvis (ground truth) from the goal to the end
    # How well the low level tracks its three points (head, both hands): mean over the trial's samples of the mean
    # position (m) and orientation (rad) distance between wbc/targets and the ground truth of those frames.
    tracking_error_m: Optional[float] = None
    tracking_error_rad: Optional[float] = None
    fell: bool = False  # the pelvis went below FALLEN_PELVIS_HEIGHT_M
    action_success: Optional[bool] = None
    action_reason: str = ""
    action_hand_error_m: Optional[float] = None
    phases: List[List] = field(default_factory=list)  # [sim time since the goal, phase name, detail]
    goal_pixel: List[float] = field(default_factory=list)
    path_xy: List[List[float]] = field(default_factory=list)  # head_track in world, sampled
    wall_s: float = 0.0
    # What makes the run repeatable: the trial's seed (its layout; nothing else in the graph draws random numbers)
    # and, in lockstep, the simulator's report (/sim/lockstep: loops waited for, steps waited, misses).
    seed: int = 0
    lockstep: Dict[str, str] = field(default_factory=dict)


@dataclass
class TrialContext:
    """What a ``during`` hook of :func:`run_trial` sees: sim time since the goal, the phase, the DDS client,
    the processes (``launcher.lines`` holds every node's output) and the result being filled in."""

    t_s: float
    phase: str
    client: Client
    group: procs.ProcessGroup
    launcher: procs.Process
    result: TrialResult


def quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def frames_of(tf_message) -> Dict[str, tuple]:
    """child_frame_id → (position (3,), rotation (3, 3)) of a tf2_msgs/TFMessage."""
    out = {}
    for t in tf_message.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        out[t.child_frame_id] = (np.array([tr.x, tr.y, tr.z]), quat_to_matrix(q.x, q.y, q.z, q.w))
    return out


TRACKED_FRAMES = (("head", HEAD_FRAME), ("left_hand", "left_hand_track"), ("right_hand", "right_hand_track"))


def tracking_errors(targets_msg, frames: Dict[str, tuple]) -> Optional[tuple]:
    """(mean position error m, mean orientation error rad) of the three tracked points, or None."""
    pos, rot = [], []
    for field_name, frame in TRACKED_FRAMES:
        if frame not in frames:
            return None
        pose = getattr(targets_msg, field_name)
        p, o = pose.position, pose.orientation
        actual_p, actual_r = frames[frame]
        pos.append(float(np.linalg.norm(np.array([p.x, p.y, p.z]) - actual_p)))
        relative = quat_to_matrix(o.x, o.y, o.z, o.w).T @ actual_r
        rot.append(float(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0))))
    return float(np.mean(pos)), float(np.mean(rot))


def stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def project(k: np.ndarray, cam_pos: np.ndarray, cam_rot: np.ndarray, point: np.ndarray):
    """Pixel (u, v) and depth of a world point in an optical frame (z forward, x right, y down)."""
    p = cam_rot.T @ (point - cam_pos)
    if p[2] <= 1e-6:
        return None, p[2]
    return np.array([k[0, 0] * p[0] / p[2] + k[0, 2], k[1, 1] * p[1] / p[2] + k[1, 2]]), p[2]


class LockstepOperator:
    """The runner as a periodic loop of a lockstep simulation (head_msgs/LockstepAck, like the nodes' Rates): the world
    holds at each time the runner named until it has acted there. In a free-running simulation the acknowledgements
    are ignored and :meth:`wait_until` only waits for the time to pass."""

    NEVER_S = 1.0e9  # a next wake the world never reaches: the runner no longer holds it

    def __init__(self, client: Client):
        from harness.qos import QosProfile

        self.acks = client.publisher("/lockstep/ack", "head_msgs/msg/LockstepAck",
                                     QosProfile("reliable", "transient_local", 100))
        self.clock = client.subscribe("/clock", "rosgraph_msgs/msg/Clock", "sensor", keep=4)

    def now(self) -> float:
        m = self.clock.messages
        return clock_s(m[-1]) if m else 0.0

    def hold_at(self, t_s: float) -> None:
        """Everything before ``t_s`` is done; the world waits there for the next :meth:`hold_at` or :meth:`release`."""
        def stamp(t):
            sec = math.floor(t)
            return {"sec": sec, "nanosec": min(int(round((t - sec) * 1e9)), 999_999_999)}

        self.acks.publish({"loop_name": OPERATOR_LOOP, "done_at": stamp(self.now()), "next_wake": stamp(t_s),
                           "trigger_topic": "", "deadline_s": 0.0})

    def release(self) -> None:
        self.hold_at(self.NEVER_S)

    def wait_until(self, t_s: float, timeout_s: float) -> None:
        self.clock.wait_for(lambda m: clock_s(m) >= t_s - 1e-6, timeout=timeout_s)


def clock_s(m) -> float:
    """A rosgraph_msgs/Clock sample in seconds."""
    return m.clock.sec + m.clock.nanosec * 1e-9


class GroundTruth:
    """The simulator's ground truth, sampled in a background of the DDS listener threads."""

    def __init__(self, client: Client, target_name: str, target_radius_m: float):
        # Every sample is looked at (not only the newest at each poll), so what the trial measures does not depend
        # on how often this process got the CPU.
        self.links = client.subscribe("sim/ground_truth/links", "tf2_msgs/msg/TFMessage", "ground_truth", keep=2000)
        self.targets = client.subscribe("sim/ground_truth/targets", "tf2_msgs/msg/TFMessage", "ground_truth", keep=4)
        self.contacts = client.subscribe("sim/ground_truth/contacts", "diagnostic_msgs/msg/DiagnosticArray",
                                         "ground_truth", keep=10000)
        self.target_frame = f"target/{target_name}"
        self.target_radius_m = target_radius_m

    def latest(self):
        links = self.links.messages
        targets = self.targets.messages
        if not links or not targets:
            return None
        tf = frames_of(targets[-1])
        if self.target_frame not in tf:
            return None
        if not links[-1].transforms:
            return None
        # tf2_msgs/TFMessage has no header of its own: every transform carries the sim time.
        return stamp_s(links[-1].transforms[0].header), frames_of(links[-1]), tf[self.target_frame][0]

    def at_or_after(self, t_s: float, timeout_s: float):
        """The first link sample at or after sim time ``t_s`` (sim time, frames, target), waiting for it (the world
        runs on); the newest one when none comes within ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        while True:
            targets = self.targets.messages
            tf = frames_of(targets[-1]) if targets else {}
            if self.target_frame in tf:
                # Only the stamps are read until the sample is found: frames are built for that one alone.
                for r in self.links.received:
                    if r.message.transforms and stamp_s(r.message.transforms[0].header) >= t_s - 1e-9:
                        return (stamp_s(r.message.transforms[0].header), frames_of(r.message),
                                tf[self.target_frame][0])
            if time.monotonic() > deadline:
                return self.latest()
            time.sleep(POLL_S)

    def since(self, count: int):
        """(number of link samples so far, [(sim time, frames, target) for each sample after number ``count``])."""
        targets = self.targets.messages
        tf = frames_of(targets[-1]) if targets else {}
        received = self.links.received
        total = self.links.count
        first_kept = total - len(received)
        if self.target_frame not in tf:
            return count, []
        out = [(stamp_s(r.message.transforms[0].header), frames_of(r.message), tf[self.target_frame][0])
               for r in received[max(0, count - first_kept):] if r.message.transforms]
        return total, out

    def hand_error_m(self, frames: Dict[str, tuple], target: np.ndarray) -> float:
        """Distance from the closer hand's tracking site to the target's surface (0 when inside)."""
        d = min(float(np.linalg.norm(frames[h][0] - target)) for h in HAND_FRAMES if h in frames)
        return max(0.0, d - self.target_radius_m)

    def collisions_since(self, start: int, until_s: float = math.inf) -> List[str]:
        return sorted(self.first_contacts_since(start, until_s))

    def first_contacts_since(self, start: int, until_s: float = math.inf) -> Dict[str, float]:
        """Each "link/furniture geom" pair that touched since contact report number ``start`` and up to sim time
        ``until_s``, with the sim time of its first report."""
        first: Dict[str, float] = {}
        for r in self.contacts.received[max(0, start - (self.contacts.count - len(self.contacts.received))):]:
            t = stamp_s(r.message.header)
            if t > until_s + 1e-9:
                continue
            for s in r.message.status:
                first.setdefault(f"{s.name}/{s.hardware_id}", t)
        return first


def pick_goal_pixel(info_sub, gt: GroundTruth, timeout_s: float):
    """What the operator clicks: the target's centre in the newest navigation image, with that image's stamp
    (``info_sub``: a subscription to nav_camera/camera_info made early, so it holds the newest one already)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        infos = info_sub.messages
        now = gt.latest()
        if infos and now is not None:
            info = infos[-1]
            _, frames, target = now
            if NAV_OPTICAL in frames:
                k = np.array(info.k, dtype=float).reshape(3, 3)
                pixel, depth = project(k, *frames[NAV_OPTICAL], target)
                if pixel is None or not (0 <= pixel[0] < info.width and 0 <= pixel[1] < info.height):
                    raise RuntimeError(f"the target {gt.target_frame} is not in the navigation image at the start "
                                       f"(pixel {pixel}, depth {depth:.2f} m): the scenario's start pose does not "
                                       "face it")
                return pixel, info.header
        time.sleep(0.05)
    raise TimeoutError("no nav_camera/camera_info and ground truth from the simulator within "
                       f"{timeout_s:.0f} s: is the simulator running?")


def arm_bridge(client: Client, timeout_s: float, before_ramp: Callable[[], None] = lambda: None) -> None:
    """Arms g1_bridge and waits for ACTIVE; ``before_ramp`` runs once the arm call succeeded (or the bridge was
    armed already), before the wait for the ramp to end."""
    state = client.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=50)
    # The state is the phase name, optionally followed by ": detail" (e.g. "ACTIVE: not following: ...").
    state.wait_for(lambda m: m.data.split(":")[0] in ("PASSIVE", "ACTIVE", "RAMP", "DAMPING"), timeout=timeout_s)
    if not state.messages[-1].data.startswith("ACTIVE"):
        deadline = time.monotonic() + timeout_s
        # The first call may race discovery, and the bridge refuses to arm before the first valid
        # rt/lowstate and joint_command: retry until it accepts or the deadline passes.
        while True:
            try:
                reply = client.service_call("g1_bridge/arm", "std_srvs/srv/SetBool", {"data": True}, timeout=5.0)
                if reply.success:
                    break
                refusal = reply.message
            except TimeoutError:
                refusal = "no reply from g1_bridge/arm"
            if time.monotonic() > deadline:
                raise RuntimeError(f"g1_bridge did not arm within {timeout_s:.0f} s: {refusal}")
            time.sleep(0.5)
    before_ramp()
    state.wait_for(lambda m: m.data.startswith("ACTIVE"), timeout=timeout_s)


def run_trial(name: str, out_dir: Path, launch_file: Path, launch_args: List[str] = (), record_bag: bool = True,
              video: bool = True, plot: bool = True, domain_id: Optional[int] = None, quiet: bool = False,
              wall_factor: float = DEFAULT_WALL_FACTOR,
              during: Optional[Callable[["TrialContext"], None]] = None) -> TrialResult:
    """Runs one trial; ``during`` is called at every poll while the action runs (fault injection in tests)."""
    trial = scenarios.load(name)
    room = sim_model.load_room(trial.room)
    target_spec = next(t for t in sim_model.layout_targets(room, trial.layout) if t.name == trial.target)
    result = TrialResult(scenario=trial.name, room=trial.room, layout=trial.layout, target=trial.target,
                         seed=trial.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    domain_id = domain_id if domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))

    def say(text: str) -> None:
        if not quiet:
            print(f"[delivery] {text}", flush=True)

    wall_start = time.monotonic()
    group = procs.ProcessGroup(domain_id)
    client = Client(domain_id)
    recorder = launcher = None
    mode = "physics" if "mode:=physics" in launch_args else "kinematic"
    goal_at_s = GOAL_AT_S[mode]
    operator = LockstepOperator(client)
    operator.hold_at(ARM_AT_S)
    try:
        say(f"{trial.name}: {trial.room} {trial.layout}, target {trial.target} "
            f"(centre z {target_spec.pos[2]:.2f} m), budget {trial.time_budget_s:.0f} s sim time")
        launcher = group.launch(launch_file, f"scenario:={name}", *launch_args)
        gt = GroundTruth(client, trial.target, target_spec.radius_m)
        info_sub = client.subscribe("nav_camera/camera_info", "sensor_msgs/msg/CameraInfo", "sensor", keep=2)
        lockstep_status = client.subscribe("sim/lockstep", "diagnostic_msgs/msg/DiagnosticArray", "reliable", keep=2)
        status = client.subscribe("arbiter/status", "head_msgs/msg/DeliveryStatus", "reliable", keep=1000)
        wbc_targets = client.subscribe("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=500)
        tracking = []
        operator.wait_until(ARM_AT_S, STARTUP_TIMEOUT_S)
        arm_bridge(client, STARTUP_TIMEOUT_S, before_ramp=lambda: operator.hold_at(goal_at_s))
        say("g1_bridge ACTIVE")
        if record_bag:
            bag_dir = out_dir / "bag"
            if bag_dir.exists():
                shutil.rmtree(bag_dir)
            recorder = group.start([group.executable("headctl"), "bag", "record", "-a", "-o", str(bag_dir),
                                    "--exclude", "reach_camera/depth"], name="bag")
            recorder.wait_for_output(r"(?i)recording|subscribed", timeout=STARTUP_TIMEOUT_S)
        # Everything discovery needs is made before the world holds at the goal time: held, it publishes nothing new.
        action = client.action_client("deliver", "head_msgs/action/Deliver")
        action.send_goal_service.wait_for_service(STARTUP_TIMEOUT_S)
        action.get_result_service.wait_for_service(STARTUP_TIMEOUT_S)
        operator.wait_until(goal_at_s, STARTUP_TIMEOUT_S)
        pixel, image_header = pick_goal_pixel(info_sub, gt, STARTUP_TIMEOUT_S)
        result.goal_pixel = [float(pixel[0]), float(pixel[1])]
        contacts_start = gt.contacts.count
        goal = {"pixel": {"header": {"stamp": {"sec": image_header.stamp.sec,
                                               "nanosec": image_header.stamp.nanosec},
                                     "frame_id": image_header.frame_id or NAV_OPTICAL},
                          "point": {"x": float(pixel[0]), "y": float(pixel[1]), "z": 0.0}},
                "timeout_s": float(trial.time_budget_s)}
        accepted, goal_id = action.send_goal(goal, timeout=10.0)
        if not accepted:
            raise RuntimeError("the arbiter rejected the deliver goal")
        t_goal = gt.latest()[0]
        operator.release()
        say(f"goal sent: pixel ({pixel[0]:.1f}, {pixel[1]:.1f}) in the image of t={stamp_s(image_header):.2f} s")

        reply: Dict[str, object] = {}

        def wait_result() -> None:
            try:
                reply["response"] = action.get_result(goal_id, timeout=trial.time_budget_s * wall_factor + 30)
            except Exception as e:  # noqa: BLE001 - reported as the trial's error below
                reply["error"] = e

        def record_phases(seen: int) -> int:
            """Appends and prints each new phase among the statuses after number ``seen``; returns the new count."""
            for r in status.received[max(0, seen - (status.count - len(status.received))):]:
                m = r.message
                phase = PHASES[m.phase] if m.phase < len(PHASES) else str(m.phase)
                t_rel = stamp_s(m.header) - t_goal
                if not result.phases or result.phases[-1][1] != phase:
                    result.phases.append([round(t_rel, 2), phase, m.detail])
                    say(f"t={t_rel:6.1f} s  {phase:<10} {m.detail}  (distance {m.distance_m:.2f} m)")
            return status.count

        waiter = threading.Thread(target=wait_result, daemon=True)
        waiter.start()
        seen_status = status.count
        wall_deadline = time.monotonic() + trial.time_budget_s * wall_factor + 30
        last_path_t = -1.0
        hand_errors: List[tuple] = []  # (sim time, hand error) of every ground-truth sample
        min_pelvis = math.inf
        seen_links = gt.links.count
        while waiter.is_alive() and time.monotonic() < wall_deadline:
            seen_status = record_phases(seen_status)
            now = gt.latest()
            seen_links, samples = gt.since(seen_links)
            for t, frames, target in samples:
                hand_errors.append((t, gt.hand_error_m(frames, target)))
                if PELVIS_FRAME in frames:
                    min_pelvis = min(min_pelvis, float(frames[PELVIS_FRAME][0][2]))
                # The target the controller had at the sample's sim time (not the newest one this process has read).
                sent = [m for m in wbc_targets.messages if stamp_s(m.header) <= t + 1e-9]
                errors = tracking_errors(sent[-1], frames) if sent else None
                if errors is not None:
                    tracking.append(errors)
                if HEAD_FRAME in frames and t - last_path_t >= 0.2:
                    result.path_xy.append([round(float(v), 4) for v in frames[HEAD_FRAME][0][:2]])
                    last_path_t = t
            if during is not None:
                phase_now = result.phases[-1][1] if result.phases else "IDLE"
                t_now = (now[0] - t_goal) if now is not None else 0.0
                during(TrialContext(t_now, phase_now, client, group, launcher, result))
            if not launcher.running():
                raise RuntimeError(f"the launch ended (exit code {launcher.returncode}):\n{launcher._tail(30)}")
            time.sleep(POLL_S)
        waiter.join(timeout=1.0)
        if "error" in reply:
            raise reply["error"]
        if "response" not in reply:
            raise TimeoutError(f"no action result within {trial.time_budget_s * wall_factor + 30:.0f} s wall clock")
        response = reply["response"]
        # The arbiter's final status and the action result travel on different topics: the result may come
        # first. Wait (briefly) for the status that ends the delivery before the phases are recorded.
        try:
            final_status = status.wait_for(
                lambda m: PHASES[m.phase] in TERMINAL_PHASES if m.phase < len(PHASES) else False,
                timeout=FINAL_STATUS_TIMEOUT_S, start=seen_status)
        except TimeoutError:
            final_status = None  # judged without it: the phases list then ends where the status stream did
        record_phases(seen_status)  # the phases published while the result was on its way
        # The end is when the arbiter ended the delivery (its status's sim time), not when this process read the
        # result: the world runs on meanwhile, by as much as the machine is loaded.
        now = (gt.at_or_after(stamp_s(final_status.header), FINAL_STATUS_TIMEOUT_S) if final_status is not None
               else gt.latest())
        end_s = now[0]  # what happens after the delivery ended is not the delivery's
        result.duration_s = round(end_s - t_goal, 2)
        result.final_hand_error_m = round(gt.hand_error_m(now[1], now[2]), 4)
        _, samples = gt.since(seen_links)
        hand_errors += [(t, gt.hand_error_m(frames, target)) for t, frames, target in samples]
        during_delivery = [(t, e) for t, e in hand_errors if t <= end_s + 1e-9]
        result.min_hand_error_m = round(min([e for _, e in during_delivery] + [result.final_hand_error_m]), 4)
        reached = [t for t, e in during_delivery if e <= trial.success_radius_m]
        if reached:
            result.time_to_reach_s = round(reached[0] - t_goal, 2)
        elif result.final_hand_error_m <= trial.success_radius_m:
            result.time_to_reach_s = result.duration_s
        time.sleep(0.2)  # the last contact report
        result.collisions = gt.collisions_since(contacts_start, end_s)
        if lockstep_status.messages and lockstep_status.messages[-1].status:
            report = lockstep_status.messages[-1].status[0]
            result.lockstep = {"loops": report.message, **{kv.key: kv.value for kv in report.values}}
        result.first_contact_s = {pair: round(t - t_goal, 2) for pair, t in gt.first_contacts_since(contacts_start, end_s).items()}
        if tracking:
            result.tracking_error_m = round(float(np.mean([e[0] for e in tracking])), 4)
            result.tracking_error_rad = round(float(np.mean([e[1] for e in tracking])), 4)
        if math.isfinite(min_pelvis):
            result.min_pelvis_height_m = round(min_pelvis, 3)
            result.fell = min_pelvis < FALLEN_PELVIS_HEIGHT_M
        result.action_success = bool(response.result.success)
        result.action_reason = response.result.reason
        result.action_hand_error_m = round(float(response.result.hand_error_m), 4)
        reached = result.time_to_reach_s is not None and result.time_to_reach_s <= trial.time_budget_s
        if result.fell:
            result.outcome = "fall"
            result.reason = f"pelvis down to {min_pelvis:.2f} m ({result.action_reason or 'no action reason'})"
        elif result.collisions:
            result.outcome, result.reason = "collision", "touched " + ", ".join(result.collisions)
        elif reached:
            result.outcome, result.reason = "success", ""
        else:
            result.outcome = "miss"
            result.reason = result.action_reason or f"closest hand {result.min_hand_error_m:.2f} m from the target"
        result.success = result.outcome == "success"
    except Exception as e:  # noqa: BLE001 - a trial that cannot run is reported, the benchmark goes on
        result.outcome, result.reason = "error", f"{type(e).__name__}: {e}"
        say(f"error: {result.reason}")
    finally:
        if recorder is not None:
            recorder.stop(timeout=10.0)
        client.close()
        group.stop_all(timeout=5.0)
        for proc, log_name in ((launcher, "launch.log"), (recorder, "bag_record.log")):
            if proc is not None:  # every node's output, prefixed by its name: what to read when a trial fails
                (out_dir / log_name).write_text(proc.output)
        result.wall_s = round(time.monotonic() - wall_start, 1)
    (out_dir / "result.json").write_text(json.dumps(asdict(result), indent=2) + "\n")
    verdict = "SUCCESS" if result.success else result.outcome.upper()
    say(f"result: {verdict}  time to reach {result.time_to_reach_s} s, final hand error "
        f"{result.final_hand_error_m} m, collisions {len(result.collisions)}; arbiter: "
        f"success={result.action_success} {result.action_reason!r}  ({result.wall_s:.0f} s wall)")
    if record_bag and (out_dir / "bag").is_dir() and (video or plot):
        from media import write_media  # noqa: PLC0415 - matplotlib/imageio only when media are asked for

        for path in write_media(out_dir / "bag", out_dir, trial, result, video=video, plot=plot):
            say(f"wrote {path}")
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="kitchen_l1_counter_back", help="trial name (tests/sim/scenarios)")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "out" / "delivery")
    parser.add_argument("--launch", type=Path, default=REPO_ROOT / "launch_configs" / "sim.yaml")
    parser.add_argument("--no-bag", action="store_true", help="no bag, hence no video and no plot")
    parser.add_argument("--no-video", action="store_true")
    parser.add_argument("--physics", action="store_true",
                        help="MuJoCo physics with the walking policy (" + " ".join(PHYSICS_LAUNCH_ARGS) + ")")
    parser.add_argument("launch_args", nargs="*", help="extra name:=value arguments for the launch file")
    args = parser.parse_args(argv)
    if args.scenario not in scenarios.names():
        parser.error(f"unknown scenario {args.scenario!r}; one of: {', '.join(scenarios.names())}")
    launch_args = (PHYSICS_LAUNCH_ARGS if args.physics else []) + list(args.launch_args)
    result = run_trial(args.scenario, args.out, args.launch, launch_args, record_bag=not args.no_bag,
                       video=not args.no_video)
    return 0 if result.success else 1


if __name__ == "__main__":
    sys.exit(main())
