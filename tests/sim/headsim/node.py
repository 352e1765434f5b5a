"""The simulator as a DDS node: the G1's rt/lowcmd / rt/lowstate protocol plus the ROS 2 topics of DESIGN.md.

Run: python -m headsim [--mode physics|kinematic] [--scenario NAME] [...] [--ros-args -p name:=value ...]
(every --flag is also a ROS parameter of the same name with underscores). See tests/sim/README.md.

High-rate messages (LowState, images, TF, poses, clock) are packed by headsim.cdr and handed to Cyclone as
prepared bytes; LowCmd is read as raw bytes and unpacked with struct (the generic Python serialiser is 100× slower).
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from . import cdr
from . import constants as C
from . import lockstep as L
from . import render as R
from . import scenario as S
from . import unitree
from .sim import MODES, MotorCommand, Simulator

log = logging.getLogger("headsim")

try:  # the harness lives in tests/harness (tests/ must be on sys.path: python -m headsim does that)
    from harness import msgs
    from harness import qos as Q
    from harness.dds import Client, _dds_qos
    from cyclonedds._clayer import ddspy_take
    from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader

    from .service import ServiceServer
except ImportError as exc:  # pragma: no cover - reported at start
    msgs = None
    _IMPORT_ERROR = exc

BAD_INPUT_LOG_PERIOD_S = 1.0
L_WAIT_SLICE_NS = 2_000_000  # lockstep: longest wait on the acknowledgement reader before rechecking
L_START_REPUBLISH_S = 0.1  # lockstep start: the outputs again this often (wall) while nodes come up
LOCKSTEP_STATUS_PERIOD_S = 1.0  # sim seconds between /sim/lockstep reports
NODE_NAME = "headsim"
# Lockstep: the simulator's own receive loops (it steps only once it has read what the graph sent for the step).
BASE_POSE_LOOP = f"/{NODE_NAME}:in/sim/base_pose_command"  # kinematic mode
LOWCMD_LOOP = f"/{NODE_NAME}:in/lowcmd"


@dataclass
class Params:
    mode: str = "physics"
    scenario: str = "lab_l1_stool_low"
    support_band: bool = False
    gantry_release_s: float = 0.0  # physics: start in the gantry, released after this long of stiff legs
    lowstate_rate_hz: float = 500.0
    clock_rate_hz: float = 500.0
    head_pose_rate_hz: float = 100.0
    ground_truth_rate_hz: float = 30.0
    nav_camera_rate_hz: float = 10.0
    reach_camera_rate_hz: float = 10.0
    max_real_time_factor: float = 0.0  # 0: as fast as possible
    duration_s: float = 0.0  # sim seconds to run, 0: until SIGINT/SIGTERM
    lockstep: bool = False  # advance only when every node's loops have answered (README, "Lockstep")
    lockstep_nodes: str = ""  # comma-separated node names the start waits for (ignored when lockstep is off)
    lockstep_timeout_s: float = 30.0  # wall seconds a loop may block before it counts as missed
    lockstep_startup_timeout_s: float = 60.0  # wall seconds the start waits for lockstep_nodes
    timestep_s: float = C.PHYSICS_TIMESTEP_S
    domain_id: int = -1  # −1: ROS_DOMAIN_ID

    def lockstep_node_names(self) -> list[str]:
        return [n.strip() for n in self.lockstep_nodes.split(",") if n.strip()]

    def validate(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES}, got {self.mode!r}")
        for name in ("lowstate_rate_hz", "clock_rate_hz", "head_pose_rate_hz", "ground_truth_rate_hz",
                     "nav_camera_rate_hz", "reach_camera_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0 / self.timestep_s):
                raise ValueError(f"{name}: must be in [0, {1.0 / self.timestep_s:g}] (0 = off), got {v}")
        if not (math.isfinite(self.timestep_s) and 1e-4 <= self.timestep_s <= 0.01):
            raise ValueError(f"timestep_s: must be in [0.0001, 0.01], got {self.timestep_s}")
        if not (self.max_real_time_factor >= 0 and math.isfinite(self.max_real_time_factor)):
            raise ValueError(f"max_real_time_factor: must be ≥ 0, got {self.max_real_time_factor}")
        if not (math.isfinite(self.gantry_release_s) and self.gantry_release_s >= 0):
            raise ValueError(f"gantry_release_s: must be ≥ 0, got {self.gantry_release_s}")
        for name in ("lockstep_timeout_s", "lockstep_startup_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0 (wall seconds), got {v}")
        bad = [n for n in self.lockstep_node_names() if not n.replace("_", "a").isalnum()]
        if bad:
            raise ValueError(f"lockstep_nodes: {bad[0]!r} is not a node name (comma-separated names)")
        if not self.duration_s >= 0:
            raise ValueError(f"duration_s: must be ≥ 0, got {self.duration_s}")
        try:
            S.load(self.scenario)
        except S.ScenarioError as exc:
            raise ValueError(f"scenario: {exc}") from exc


def _bool(text: str) -> bool:
    if text.lower() in ("true", "1", "yes"):
        return True
    if text.lower() in ("false", "0", "no"):
        return False
    raise ValueError(f"not a bool: {text!r}")


def parse_params(argv: list[str]) -> Params:
    """--flags, then ROS-style `--ros-args -p name:=value` overrides. ValueError names the bad parameter."""
    ros = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros = argv[:i], argv[i + 1:]
    defaults = Params()
    parser = argparse.ArgumentParser(prog="headsim", description="MuJoCo G1 simulator speaking the G1 DDS protocol")
    for name, value in vars(defaults).items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            parser.add_argument(flag, type=_bool, nargs="?", const=True, default=value)
        else:
            parser.add_argument(flag, type=type(value), default=value)
    ns = vars(parser.parse_args(argv))

    def assign(key: str, value) -> None:
        if key not in ns:
            raise ValueError(f"{key}: unknown parameter (known: {', '.join(sorted(ns))})")
        try:
            if isinstance(ns[key], bool):
                ns[key] = value if isinstance(value, bool) else _bool(str(value))
            else:
                ns[key] = type(ns[key])(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{key}: {exc}") from exc

    k = 0
    while k < len(ros):
        if ros[k] == "-p" and k + 1 < len(ros) and ":=" in ros[k + 1]:
            assign(*ros[k + 1].split(":=", 1))
            k += 2
        elif ros[k] == "--params-file" and k + 1 < len(ros):
            for key, value in _params_file(ros[k + 1]).items():
                assign(key, value)
            k += 2
        else:
            k += 1  # remapping and other ROS arguments are accepted and ignored
    p = Params(**ns)
    p.validate()
    return p


def _params_file(path: str) -> dict:
    """The parameters for this node in a ROS 2 params file (`/**` first, then `headsim` / `/headsim`)."""
    import yaml

    try:
        doc = yaml.safe_load(open(path, encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"params file {path}: {exc}") from exc
    out: dict = {}
    for node in ("/**", NODE_NAME, "/" + NODE_NAME):
        section = doc.get(node) if isinstance(doc, dict) else None
        if isinstance(section, dict):
            out.update(section.get("ros__parameters") or {})
    return out


class _Prepared:
    """Hands pre-serialised CDR bytes to a Cyclone DataWriter (whose write() calls sample.serialize())."""

    def __init__(self, writer, cls):
        self.writer = writer
        self.sample = msgs.from_dict(msgs.canonical_type_name(_type_name(cls)), {})
        self._payload = b""
        self.sample.serialize = lambda *a, **kw: self._payload

    def write(self, payload: bytes) -> None:
        self._payload = payload
        self.writer.write(self.sample)


def _type_name(cls) -> str:
    # "pkg::msg::dds_::Name_" → "pkg/msg/Name"
    pkg, kind, _, name = cls.__idl_typename__.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


class RateLimitedLog:
    def __init__(self, period_s: float = BAD_INPUT_LOG_PERIOD_S):
        self.period_s, self.last, self.count = period_s, -math.inf, 0

    def warn(self, text: str) -> None:
        self.count += 1
        now = time.monotonic()
        if now - self.last >= self.period_s:
            self.last = now
            log.warning("%s (%d so far)", text, self.count)


class SimNode:
    def __init__(self, p: Params):
        self.p = p
        self.sim = Simulator(S.load(p.scenario), mode=p.mode, support_band=p.support_band, timestep_s=p.timestep_s,
                             gantry_release_s=p.gantry_release_s)
        # No GL context at all when both cameras are off (headless machines without EGL can still run physics).
        self.cameras_on = p.nav_camera_rate_hz > 0 or p.reach_camera_rate_hz > 0
        self.renderer = R.Renderer(self.sim.model) if self.cameras_on else None
        self.client = Client(domain_id=None if p.domain_id < 0 else p.domain_id)
        self._any = SampleState.Any | ViewState.Any | InstanceState.Any
        self.bad_crc = RateLimitedLog()
        self.bad_lowcmd = RateLimitedLog()
        self.bad_pose = RateLimitedLog()
        self.lowcmd_accepted = 0
        self.tick = 0
        self.stop_requested = False
        # Reliable, keep last 1: serves best-effort readers (g1_bridge) and reliable ones alike.
        state_qos = Q.QosProfile("reliable", "volatile", 1)
        # In lockstep the sensor streams are reliable too, as the nodes' are (node_runtime::qos::for_lockstep): a
        # sample lost on a loaded machine would make that run differ from the next.
        sensor_qos = Q.QosProfile("reliable", "volatile", Q.SENSOR.depth) if p.lockstep else Q.SENSOR
        self._pub = {}
        for key, topic, type_name, qos in (
            ("lowstate", "rt/lowstate", "unitree_hg/msg/LowState", state_qos),
            ("clock", "rt/clock", "rosgraph_msgs/msg/Clock", state_qos),
            ("head_pose", "rt/localization/head_pose", "geometry_msgs/msg/PoseStamped", sensor_qos),
            ("gt_links", "rt/sim/ground_truth/links", "tf2_msgs/msg/TFMessage", Q.GROUND_TRUTH),
            ("gt_targets", "rt/sim/ground_truth/targets", "tf2_msgs/msg/TFMessage", Q.GROUND_TRUTH),
            ("nav_image", "rt/nav_camera/image_raw", "sensor_msgs/msg/Image", sensor_qos),
            ("reach_color", "rt/reach_camera/color/image_raw", "sensor_msgs/msg/Image", sensor_qos),
            ("reach_depth", "rt/reach_camera/depth/image_raw", "sensor_msgs/msg/Image", sensor_qos),
        ):
            cls = msgs.get(type_name)
            self._pub[key] = _Prepared(DataWriter(self.client.participant, self.client._topic(topic, cls),
                                                  qos=_dds_qos(qos)), cls)
        # Low-rate messages go through the harness publishers (generic serialisation is fine there).
        self.pub_info = {name: self.client.publisher(topic, "sensor_msgs/msg/CameraInfo", sensor_qos)
                         for name, topic in (("nav", "/nav_camera/camera_info"),
                                             ("reach", "/reach_camera/camera_info"),
                                             ("reach_color", "/reach_camera/color/camera_info"),
                                             ("reach_depth", "/reach_camera/depth/camera_info"))}
        self.pub_contacts = self.client.publisher("/sim/ground_truth/contacts", "diagnostic_msgs/msg/DiagnosticArray",
                                                  Q.GROUND_TRUTH)
        self.pub_trial = self.client.publisher("/sim/trial", "std_msgs/msg/String", Q.LATCHED)
        self.bad_ack = RateLimitedLog()
        self.readers = {
            # Reliable in lockstep: the world waits for every LowCmd the bridge numbered (below).
            "lowcmd": self._reader("rt/lowcmd", "unitree_hg/msg/LowCmd", Q.RELIABLE if p.lockstep else Q.SENSOR),
            # Reliable in lockstep: the world waits for each pose the controller sent (below), so none may be lost.
            "base_pose": self._reader("rt/sim/base_pose_command", "geometry_msgs/msg/PoseStamped",
                                      Q.RELIABLE if p.lockstep else Q.SENSOR),
            "scenario": self._reader("rt/sim/scenario", "std_msgs/msg/String", Q.RELIABLE),
        }
        self.barrier = L.Barrier(timeout_s=p.lockstep_timeout_s, expected_nodes=tuple(p.lockstep_node_names()))
        if p.lockstep and p.mode == "kinematic":
            # The simulator is itself a receive loop of the controller's base pose: a pose stamped t is applied
            # at the step after t in every run, not a step later when the sample was still in flight.
            self.barrier.add_receive_loop(BASE_POSE_LOOP, "sim/base_pose_command")
        if p.lockstep:
            # Likewise of the bridge's LowCmds, which it numbers by (sim time, index at that time) in lockstep.
            self.barrier.add_receive_loop(LOWCMD_LOOP, "lowcmd")
        self.lockstep_waits = 0
        self._lowcmd_notes = (-1.0, 0)  # lockstep: time and index of the last LowCmd the bridge noted
        self._clock_published_s = self.sim.sim_time_s
        self.lockstep_wait_wall_s = 0.0
        if p.lockstep:
            self.readers["lockstep_ack"] = self._reader("rt/lockstep/ack", "head_msgs/msg/LockstepAck",
                                                        Q.QosProfile("reliable", "transient_local", 1000))
            self._ack_cls = msgs.get("head_msgs/msg/LockstepAck")
            # The controller's joint_command, watched for its stamps only: the bridge answers each one once the
            # LowCmd carrying it is out, and the world waits for that before it steps (no command lands a step late).
            self.readers["joint_command"] = self._reader("rt/joint_command", "head_msgs/msg/JointCommand", Q.RELIABLE)
            self._command_cls = msgs.get("head_msgs/msg/JointCommand")
            # Likewise the tracker's queries (a new goal): its first track is out before the world steps.
            self.readers["tracker_query"] = self._reader("rt/point_tracker/query", "geometry_msgs/msg/PointStamped",
                                                         Q.QosProfile("reliable", "volatile", 10))
            self._query_cls = msgs.get("geometry_msgs/msg/PointStamped")
            self._ack_waitset = WaitSet(self.client.participant)
            self._ack_waitset.attach(ReadCondition(self.readers["lockstep_ack"], SampleState.NotRead
                                                   | ViewState.Any | InstanceState.Any))
            self.pub_lockstep = self.client.publisher("/sim/lockstep", "diagnostic_msgs/msg/DiagnosticArray",
                                                      Q.RELIABLE)
        self._pose_cls = msgs.get("geometry_msgs/msg/PoseStamped")
        self._string_cls = msgs.get("std_msgs/msg/String")
        self._init_reset_service()
        self._contacts: dict[tuple[str, str], np.ndarray] = {}
        self._publish_trial()
        self._announce()

    # ------------------------------------------------------------------ DDS plumbing
    def _reader(self, topic: str, type_name: str, qos):
        cls = msgs.get(type_name)
        return DataReader(self.client.participant, self.client._topic(topic, cls), qos=_dds_qos(qos))

    def _take_raw(self, reader, n: int = 64) -> list[bytes]:
        ret = ddspy_take(reader._ref, self._any, n)
        if isinstance(ret, int):
            return []
        return [data for data, info in ret if info.valid_data]

    def _take_decoded(self, key: str, cls, n: int, bad: RateLimitedLog, topic: str) -> list:
        """The samples of reader ``key`` decoded as ``cls``; an undecodable one is dropped, counted in ``bad`` and
        named (``topic``)."""
        out = []
        for raw in self._take_raw(self.readers[key], n):
            try:
                out.append(cls.deserialize(raw))
            except Exception as exc:  # malformed bytes: drop, count, say so
                bad.warn(f"{topic}: undecodable sample ({exc})")
        return out

    def _init_reset_service(self) -> None:
        self.reset_service = ServiceServer(self.client, "/sim/reset", "std_srvs/srv/Trigger")

    def _announce(self) -> None:
        """ros_discovery_info, so `ros2 node list` shows the simulator as /headsim (as rmw does for a node)."""
        def gid(entity) -> dict:
            return {"data": list(entity.guid.bytes)}

        readers = list(self.readers.values()) + [self.reset_service.reader]
        writers = ([p.writer for p in self._pub.values()] + [p.writer for p in self.pub_info.values()]
                   + [self.pub_contacts.writer, self.pub_trial.writer, self.reset_service.writer])
        if self.p.lockstep:
            writers.append(self.pub_lockstep.writer)
        info = {"gid": gid(self.client.participant), "node_entities_info_seq": [{
            "node_namespace": "/", "node_name": NODE_NAME,
            "reader_gid_seq": [gid(r) for r in readers], "writer_gid_seq": [gid(w) for w in writers]}]}
        self.discovery = self.client.publisher("ros_discovery_info", "rmw_dds_common/msg/ParticipantEntitiesInfo",
                                               Q.LATCHED, raw_dds_name=True)
        self.discovery.publish(info)

    # ------------------------------------------------------------------ inputs
    def _poll_lowcmd(self) -> None:
        latest = None
        for raw in self._take_raw(self.readers["lowcmd"]):
            if len(raw) < 4 + cdr.LOWCMD_CDR.size:
                self.bad_lowcmd.warn(f"rt/lowcmd: dropped a {len(raw)}-byte sample (expected {4 + cdr.LOWCMD_CDR.size})")
                continue
            values = cdr.LOWCMD_CDR.unpack_from(raw, 4)
            if unitree.unitree_crc(cdr.LOWCMD_C.pack(*values)) != values[-1]:
                self.bad_crc.warn("rt/lowcmd: dropped a command with a bad CRC, like the robot does")
                continue
            motors = np.asarray(values[2:2 + 7 * unitree.MOTOR_SLOTS], dtype=float).reshape(unitree.MOTOR_SLOTS, 7)
            body = motors[:C.NUM_BODY_MOTORS]
            if not np.all(np.isfinite(body[:, 1:6])):
                self.bad_lowcmd.warn("rt/lowcmd: dropped a command with non-finite values")
                continue
            latest = body
            if self.p.lockstep:
                reserve = values[2 + 7 * unitree.MOTOR_SLOTS:2 + 7 * unitree.MOTOR_SLOTS + 4]
                if reserve[0] or reserve[1] or reserve[2]:
                    key = L.numbered_key(reserve[0] + reserve[1] * 1e-9, reserve[2])
                    self.barrier.on_ack(LOWCMD_LOOP, key, 0.0, "lowcmd", 0.0)
        if latest is not None:
            # Columns: mode, q, dq, tau, kp, kd, reserve. A motor in mode 0 (disabled) produces no torque.
            enabled = latest[:, 0] != 0
            cmd = MotorCommand(q=latest[:, 1].copy(), dq=latest[:, 2].copy(), tau=latest[:, 3] * enabled,
                               kp=latest[:, 4] * enabled, kd=latest[:, 5] * enabled)
            self.sim.set_motor_command(cmd)
            self.lowcmd_accepted += 1

    def _poll_base_pose(self) -> None:
        for m in self._take_decoded("base_pose", self._pose_cls, 8, self.bad_pose, "sim/base_pose_command"):
            p, o = m.pose.position, m.pose.orientation
            pos = np.array([p.x, p.y, p.z])
            quat = np.array([o.w, o.x, o.y, o.z])
            norm = np.linalg.norm(quat)
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat)) and abs(norm - 1.0) < 1e-3):
                self.bad_pose.warn("sim/base_pose_command: dropped a non-finite pose or non-unit quaternion")
                continue
            if m.header.frame_id not in ("", "world"):
                self.bad_pose.warn(f"sim/base_pose_command: dropped a pose in frame {m.header.frame_id!r} (need world)")
                continue
            self.sim.set_base_pose(pos, quat)
            if self.p.lockstep:
                self.barrier.on_ack(BASE_POSE_LOOP, cdr.stamp_seconds(m.header.stamp), 0.0,
                                    "sim/base_pose_command", 0.0)

    def _poll_scenario(self) -> None:
        cls = self._string_cls
        for raw in self._take_raw(self.readers["scenario"], 4):
            name = cls.deserialize(raw).data
            try:
                trial = S.load(name)
            except S.ScenarioError as exc:
                log.error("sim/scenario: %s", exc)
                continue
            self._load(trial)

    def _load(self, trial: S.Scenario) -> None:
        same_scene = (trial.room, trial.layout) == (self.sim.scenario.room, self.sim.scenario.layout)
        if same_scene:
            self.sim.scenario = trial
            self.sim.reset_for_trial()
        else:
            if self.renderer:
                self.renderer.close()
            self.sim.load(trial)
            self.renderer = R.Renderer(self.sim.model) if self.cameras_on else None
        log.info("loaded trial %s", trial.name)
        self._publish_trial()
        self._next = {k: self.sim.sim_time_s for k in self._next}

    def _poll_reset(self) -> None:
        def handle(_request) -> dict:
            self._load(self.sim.scenario)
            return {"success": True, "message": f"reset to trial {self.sim.scenario.name}"}

        self.reset_service.poll(handle)

    # ------------------------------------------------------------------ lockstep
    def _poll_commands(self) -> None:
        """The graph's own messages that an event loop answers: their stamps join the barrier."""
        # An undecodable one is dropped and counted by its node too, which will not answer it.
        for key, topic, cls in (("joint_command", "joint_command", self._command_cls),
                                ("tracker_query", "point_tracker/query", self._query_cls)):
            for m in self._take_decoded(key, cls, 16, self.bad_ack, topic):
                self.barrier.on_published(topic, cdr.stamp_seconds(m.header.stamp))

    def _poll_acks(self) -> None:
        self._poll_commands()
        self._poll_lowcmd()
        if self.p.mode == "kinematic":
            self._poll_base_pose()
        for m in self._take_decoded("lockstep_ack", self._ack_cls, 256, self.bad_ack, "lockstep/ack"):
            # What the acknowledging node published since its last acknowledgement: its receive loops must
            # take those samples in before the world steps past their stamps.
            for topic, stamp in zip(m.published_topics, m.published_stamps):
                t = cdr.stamp_seconds(stamp)
                if topic == "lowcmd":
                    # The bridge numbers its LowCmds by (time, index at that time): the n-th note of one time.
                    index = self._lowcmd_notes[1] + 1 if self._lowcmd_notes[0] == t else 0
                    self._lowcmd_notes = (t, index)
                    self.barrier.on_published(topic, t, key=L.numbered_key(t, index))
                else:
                    self.barrier.on_published(topic, t)
            self.barrier.on_ack(m.loop_name, cdr.stamp_seconds(m.done_at), cdr.stamp_seconds(m.next_wake),
                                m.trigger_topic, m.deadline_s, m.answered_tick)

    def _lockstep_wait(self, now: float, kinds: tuple[str, ...]) -> None:
        """Returns when no loop of ``kinds`` blocks the step past ``now`` (or the blocking ones timed out: missed)."""
        start = time.monotonic()
        waited = False
        while not self.stop_requested:
            self._poll_acks()
            blocking = self.barrier.blocking(now, kinds)
            if not blocking:
                break
            waited = True
            if time.monotonic() - start > self.p.lockstep_timeout_s:
                log.warning("lockstep: %s did not answer within %.1f s of wall time at sim time %.3f s: "
                            "counted as missed, no longer waited for", ", ".join(blocking),
                            self.p.lockstep_timeout_s, now)
                self.barrier.miss(blocking)
                break
            self._ack_waitset.wait(L_WAIT_SLICE_NS)
        if waited:
            self.lockstep_waits += 1
            self.lockstep_wait_wall_s += time.monotonic() - start

    def _lockstep_start(self, outputs: dict) -> None:
        """Holds sim time at its start, publishing, until every node of ``lockstep_nodes`` has acknowledged."""
        start = time.monotonic()
        next_publish = start
        while not self.stop_requested:
            self._poll_acks()
            missing = self.barrier.missing_nodes()
            if not missing:
                graph = sorted(n for n, loop in self.barrier.loops.items() if loop.node != NODE_NAME)
                own = sorted(n for n, loop in self.barrier.loops.items() if loop.node == NODE_NAME)
                log.info("lockstep: %d loops answering (%s); starting (the simulator's own receive loops: %s)",
                         len(graph), ", ".join(graph), ", ".join(own) or "none")
                return
            if time.monotonic() - start > self.p.lockstep_startup_timeout_s:
                log.error("lockstep: %s never acknowledged within %.0f s; running without waiting for them",
                          ", ".join(missing), self.p.lockstep_startup_timeout_s)
                return
            self._poll_lowcmd()
            self._poll_reset()
            if time.monotonic() >= next_publish:
                next_publish += L_START_REPUBLISH_S
                for _, publish in outputs.values():
                    publish()
            self._ack_waitset.wait(L_WAIT_SLICE_NS)

    def publish_lockstep_status(self) -> None:
        b = self.barrier
        values = {"loops": len(b.loops), "steps_waited": self.lockstep_waits,
                  "wait_wall_s": f"{self.lockstep_wait_wall_s:.3f}", "misses": sum(b.misses.values()),
                  "bad_acks": b.bad_acks + self.bad_ack.count}
        values.update({f"missed {name}": n for name, n in sorted(b.misses.items())})
        status = [{"level": 1 if b.misses else 0, "name": "headsim: lockstep", "hardware_id": "headsim",
                   "message": "; ".join(sorted(b.loops)),
                   "values": [{"key": k, "value": str(v)} for k, v in values.items()]}]
        self.pub_lockstep.publish({"header": self._header(self.sim.sim_time_s, "world"), "status": status})

    # ------------------------------------------------------------------ outputs
    def _publish_trial(self) -> None:
        self.pub_trial.publish({"data": self.sim.scenario.name})

    def publish_lowstate(self) -> None:
        q, dq, tau = self.sim.joint_state()
        quat, gyro, acc = self.sim.imu()
        w, x, y, z = quat
        rpy = (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
               math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
               math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        self.tick += 1
        values = [0, 0, 0, C.MODE_MACHINE_G1_29DOF, self.tick & 0xFFFFFFFF,
                  *map(float, quat), *map(float, gyro), *map(float, acc), *rpy, 0]
        for i in range(unitree.MOTOR_SLOTS):
            if i < C.NUM_BODY_MOTORS:
                values += [1, float(q[i]), float(dq[i]), 0.0, float(tau[i]), 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0]
            else:
                values += [0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0]
        values += [0] * 40 + [0, 0, 0, 0, 0]
        values[-1] = unitree.unitree_crc(cdr.LOWSTATE_C.pack(*values))
        # Lockstep: LowState has no stamp; the bridge answers it by its tick.
        self.barrier.on_published("lowstate", self.sim.sim_time_s, tick=self.tick & 0xFFFFFFFF)
        self._pub["lowstate"].write(cdr.ENCAPSULATION_CDR_LE + cdr.LOWSTATE_CDR.pack(*values))

    def publish_clock(self) -> None:
        self._pub["clock"].write(cdr.clock(self.sim.sim_time_s))
        self._clock_published_s = self.sim.sim_time_s

    def publish_head_pose(self) -> None:
        pos, q = self.sim.site_pose("head_link")
        self._pub["head_pose"].write(cdr.pose_stamped(self.sim.sim_time_s, "world", pos, [q[1], q[2], q[3], q[0]]))
        self.barrier.on_published("localization/head_pose", self.sim.sim_time_s)

    def publish_ground_truth(self) -> None:
        t = self.sim.sim_time_s
        frames = [(n, p, [q[1], q[2], q[3], q[0]]) for n, p, q in self.sim.body_poses()]
        for site in ("head_link", "head_track", "left_hand_track", "right_hand_track"):
            p, q = self.sim.site_pose(site)
            frames.append((site, p, [q[1], q[2], q[3], q[0]]))
        for cam in (R.NAV_CAMERA, R.REACH_CAMERA):
            p, rot = R.optical_pose(self.sim.model, self.sim.data, cam)
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, rot.flatten())
            frames.append((cam.frame_id, p, [q[1], q[2], q[3], q[0]]))
        self._pub["gt_links"].write(cdr.tf_message(t, "world", frames))
        targets = [("target/" + n, p, [0.0, 0.0, 0.0, 1.0]) for n, p in self.sim.target_positions().items()]
        self._pub["gt_targets"].write(cdr.tf_message(t, "world", targets))
        # Every robot–furniture contact since the last publication (contacts are checked after every step, so a
        # brief touch between two ground-truth samples is not lost): one status per (robot link, furniture geom).
        status = [{"level": 2, "name": link, "message": f"contact with {furniture}", "hardware_id": furniture,
                   "values": [{"key": k, "value": f"{v:.4f}"} for k, v in zip("xyz", point)]}
                  for (link, furniture), point in self._contacts.items()]
        self._contacts.clear()
        self.pub_contacts.publish({"header": self._header(t, "world"), "status": status})

    @staticmethod
    def _header(t: float, frame: str) -> dict:
        sec, nanosec = cdr.split_stamp(t)
        return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}

    def _info(self, cam: R.CameraSpec, t: float) -> dict:
        info = R.camera_info(self.sim.model, cam)
        frame = info.pop("frame_id")
        return {"header": self._header(t, frame), **info}

    def publish_nav_camera(self) -> None:
        t = self.sim.sim_time_s
        rgb, _ = self.renderer.render(self.sim.data, R.NAV_CAMERA)
        cam = R.NAV_CAMERA
        self.barrier.on_published("nav_camera/image_raw", t)
        self._pub["nav_image"].write(cdr.image(t, cam.frame_id, cam.height, cam.width, "rgb8", cam.width * 3,
                                               rgb.tobytes()))
        self.pub_info["nav"].publish(self._info(cam, t))

    def publish_reach_camera(self) -> None:
        t = self.sim.sim_time_s
        cam = R.REACH_CAMERA
        rgb, depth = self.renderer.render(self.sim.data, cam)
        self.barrier.on_published("reach_camera/color/image_raw", t)
        self.barrier.on_published("reach_camera/depth/image_raw", t)
        self._pub["reach_color"].write(cdr.image(t, cam.frame_id, cam.height, cam.width, "rgb8", cam.width * 3,
                                                 rgb.tobytes()))
        self._pub["reach_depth"].write(cdr.image(t, cam.frame_id, cam.height, cam.width, "32FC1", cam.width * 4,
                                                 depth.astype("<f4").tobytes()))
        info = self._info(cam, t)
        for key in ("reach", "reach_color", "reach_depth"):
            self.pub_info[key].publish(info)

    # ------------------------------------------------------------------ main loop
    def run(self) -> None:
        p = self.p
        # /clock goes last: a node that ticks when it sees time t has the other outputs of t already. In
        # lockstep it is published every step (a loop due between two /clock samples could never tick).
        clock_rate_hz = 1.0 / self.sim.timestep_s if p.lockstep else p.clock_rate_hz
        outputs = {
            "lowstate": (p.lowstate_rate_hz, self.publish_lowstate),
            "head_pose": (p.head_pose_rate_hz, self.publish_head_pose),
            "ground_truth": (p.ground_truth_rate_hz, self.publish_ground_truth),
            "nav_camera": (p.nav_camera_rate_hz, self.publish_nav_camera),
            "reach_camera": (p.reach_camera_rate_hz, self.publish_reach_camera),
        }
        if p.lockstep:
            outputs["lockstep_status"] = (1.0 / LOCKSTEP_STATUS_PERIOD_S, self.publish_lockstep_status)
        outputs["clock"] = (clock_rate_hz, self.publish_clock)
        outputs = {k: v for k, v in outputs.items() if v[0] > 0}
        self._next = {k: self.sim.sim_time_s for k in outputs}
        wall0, sim0 = time.monotonic(), self.sim.sim_time_s
        eps = 1e-9
        log.info("running trial %s in %s mode%s", self.sim.scenario.name, p.mode,
                 ", lockstep" if p.lockstep else "")
        if p.lockstep:
            self._lockstep_start(outputs)
            wall0 = time.monotonic()
        while not self.stop_requested:
            self._poll_lowcmd()
            if p.mode == "kinematic":
                self._poll_base_pose()
            self._poll_scenario()
            self._poll_reset()
            self.sim.step()
            if len(self.sim.furniture_contact_indices()):
                for link, furniture, point in self.sim.furniture_contacts():
                    self._contacts[(link, furniture)] = point
            now = self.sim.sim_time_s
            for key, (rate, publish) in outputs.items():
                if key == "clock" and p.lockstep:
                    # Phase 1 done (what was measured at now is out): its event loops answer before time moves.
                    self._lockstep_wait(now, ("event",))
                if now + eps >= self._next[key]:
                    publish()
                    self._next[key] = max(self._next[key] + 1.0 / rate, now)
            if p.lockstep:
                self._lockstep_wait(now, ("periodic",))
                # Phase 3: what the periodic loops sent for now reaches the robot (the bridge's answers to the
                # joint_commands stamped now) before the world steps on.
                self._lockstep_wait(now, ("event",))
            if p.max_real_time_factor > 0:
                ahead = (now - sim0) / p.max_real_time_factor - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            if p.duration_s and now - sim0 >= p.duration_s:
                break
        log.info("stopped at sim time %.3f s: %d commands accepted, %d bad CRC, %d bad commands",
                 self.sim.sim_time_s, self.lowcmd_accepted, self.bad_crc.count, self.bad_lowcmd.count)
        if p.lockstep:
            log.info("lockstep: waited at %d steps, %.1f s of wall time; misses %s", self.lockstep_waits,
                     self.lockstep_wait_wall_s, self.barrier.misses or "none")

    def close(self) -> None:
        if self.renderer:
            self.renderer.close()
        self.client.close()


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="[headsim] %(levelname)s %(message)s", stream=sys.stderr)
    if msgs is None:
        print(f"headsim: cannot import the DDS harness ({_IMPORT_ERROR}); run from the repository with "
              "tests/ on PYTHONPATH", file=sys.stderr)
        return 1
    try:
        params = parse_params(list(sys.argv[1:] if argv is None else argv))
    except ValueError as exc:
        print(f"headsim: bad parameter {exc}", file=sys.stderr)
        return 2
    node = SimNode(params)

    def stop(signum, frame):
        node.stop_requested = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        node.run()
    finally:
        node.close()
    return 0
