"""What the operator view shows at one moment of a recorded run, read from a rosbag2 bag with ``rosbags``.

Only the messages at or before the chosen moment count (by the bag's log time, the time the recorder received
them), as a viewer that replays the bag up to there would show: the newest image of each camera, the track of
that navigation image, the newest plan, targets, bridge state and arbiter status, the robot's frames composed
from ``/tf`` + ``/tf_static`` (or, when the bag has no tf, the simulator's ``sim/ground_truth/links``), and the
head's path so far. Images are decoded only for the moment shown, so long bags stay cheap.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

#: DeliveryStatus.PHASE_* by value (msgs/head_msgs/msg/DeliveryStatus.msg).
PHASES = ["IDLE", "NAVIGATING", "TRANSITION", "REACHING", "SUCCEEDED", "FAILED", "STOPPED"]
#: HandEyeTargets.SOURCE_* by value.
SOURCES = ["navigation", "reaching", "teleop", "hold"]
NAV_IMAGE = "nav_camera/image_raw"
REACH_IMAGE = "reach_camera/color/image_raw"
WORLD = "world"
#: Navigation images kept (undecoded) to find the newest one whose track has arrived.
RECENT_NAV_IMAGES = 5


class BagError(RuntimeError):
    pass


@dataclass
class Pose:
    position: np.ndarray           # x, y, z
    orientation: np.ndarray        # x, y, z, w

    @property
    def yaw(self) -> float:
        x, y, z, w = self.orientation
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass
class Track:
    x: float
    y: float
    visible: bool
    confidence: float
    query_id: int
    stamp_s: float


@dataclass
class Snapshot:
    bag: Path
    t_s: float                     # the moment shown, seconds from the bag's start
    duration_s: float
    nav_image: Optional[np.ndarray] = None     # H x W x 3 uint8 RGB
    nav_stamp_s: Optional[float] = None
    track: Optional[Track] = None
    reach_image: Optional[np.ndarray] = None
    reaching_goal_px: Optional[Tuple[float, float]] = None
    frames: Dict[str, np.ndarray] = field(default_factory=dict)   # frame -> world position
    frame_edges: List[Tuple[str, str]] = field(default_factory=list)  # (parent, child) both in frames
    frames_source: str = ""
    head_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    plan: List[Pose] = field(default_factory=list)
    targets: Dict[str, Pose] = field(default_factory=dict)        # head, left_hand, right_hand
    targets_source: str = ""
    bridge_state: str = ""
    phase: str = ""
    detail: str = ""
    distance_m: Optional[float] = None
    status_history: List[Tuple[float, str, float]] = field(default_factory=list)  # (t_s, phase, distance_m)
    trial: str = ""
    true_targets: Dict[str, np.ndarray] = field(default_factory=dict)

    def summary(self) -> dict:
        """What was found, for the command line's JSON and for tests."""
        return {
            "bag": str(self.bag), "t_s": round(self.t_s, 3), "duration_s": round(self.duration_s, 3),
            "nav_image": None if self.nav_image is None else list(self.nav_image.shape),
            "reach_image": None if self.reach_image is None else list(self.reach_image.shape),
            "track": None if self.track is None else {"x": self.track.x, "y": self.track.y,
                                                      "visible": self.track.visible,
                                                      "query_id": self.track.query_id},
            "frames": len(self.frames), "frames_source": self.frames_source,
            "head_path_points": len(self.head_path), "plan_poses": len(self.plan),
            "targets": {k: [round(float(v), 4) for v in p.position] for k, p in self.targets.items()},
            "targets_source": self.targets_source, "bridge_state": self.bridge_state, "phase": self.phase,
            "detail": self.detail, "distance_m": self.distance_m, "trial": self.trial,
        }


def _typestore():
    """rosbags' ROS 2 Jazzy types plus the project's own (head_msgs, unitree_hg), from its interface files."""
    from harness import interfaces
    from harness.rosbags_bridge import RosbagsSerializer

    return RosbagsSerializer(interfaces.load()).store


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _pose(p) -> Pose:
    return Pose(np.array([p.position.x, p.position.y, p.position.z]),
                np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]))


def image_array(msg) -> np.ndarray:
    """An RGB uint8 array of a sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8); BagError otherwise."""
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
    if msg.encoding not in channels:
        raise BagError(f"image encoding {msg.encoding!r} is not shown (rgb8, bgr8, rgba8, bgra8, mono8)")
    c = channels[msg.encoding]
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if msg.step < msg.width * c or len(data) < msg.step * msg.height:
        raise BagError(f"image {msg.width}x{msg.height} {msg.encoding}: step {msg.step}, {len(data)} bytes")
    img = data[: msg.step * msg.height].reshape(msg.height, msg.step)[:, : msg.width * c]
    img = img.reshape(msg.height, msg.width, c)
    if c == 1:
        return np.repeat(img, 3, axis=2)
    if msg.encoding.startswith("bgr"):
        img = img[:, :, 2::-1]
    return np.ascontiguousarray(img[:, :, :3])


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def compose_tf(edges: Dict[str, Tuple[str, np.ndarray, np.ndarray]], root: str = WORLD) -> Dict[str, np.ndarray]:
    """World positions of every frame that reaches ``root`` through ``edges`` (child -> (parent, t, q))."""
    poses: Dict[str, Tuple[np.ndarray, np.ndarray]] = {root: (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))}

    def resolve(frame: str, depth: int = 0):
        if frame in poses:
            return poses[frame]
        if frame not in edges or depth > 256:
            return None
        parent, t, q = edges[frame]
        up = resolve(parent, depth + 1)
        if up is None:
            return None
        pt, pq = up
        poses[frame] = (pt + _rotate(pq, t), _qmul(pq, q))
        return poses[frame]

    for f in list(edges):
        resolve(f)
    return {f: p[0] for f, p in poses.items()}


def urdf_edges(present: set, urdf: Optional[Path] = None) -> List[Tuple[str, str]]:
    """(parent, child) pairs among ``present``: each frame joined to its nearest URDF ancestor that is present."""
    import xml.etree.ElementTree as ET

    urdf = urdf or Path(__file__).resolve().parents[3] / "urdf" / "g1_29dof.urdf"
    parent = {j.find("child").get("link"): j.find("parent").get("link") for j in ET.parse(urdf).getroot().iter("joint")}
    edges = []
    for child in sorted(present):
        up = parent.get(child)
        while up is not None and up not in present:
            up = parent.get(up)
        if up is not None:
            edges.append((up, child))
    return edges


def _name(topic: str) -> str:
    return topic.lstrip("/")


def load(bag: Path, at_s: Optional[float] = None) -> Snapshot:
    """The view at ``at_s`` seconds from the bag's start (negative: from its end). Default: the last moment of
    the NAVIGATING phase when the bag has arbiter/status (goal, plan and targets all in view), else the end."""
    from rosbags.highlevel import AnyReader

    bag = Path(bag)
    if not bag.exists():
        raise BagError(f"{bag}: no such bag")
    with AnyReader([bag], default_typestore=_typestore()) as reader:
        start_ns, end_ns = reader.start_time, reader.end_time
        by_topic = {}
        for c in reader.connections:
            by_topic.setdefault(_name(c.topic), []).append(c)
        duration_s = max(0.0, (end_ns - start_ns) * 1e-9)

        def messages(*topics: str):
            conns = [c for t in topics for c in by_topic.get(t, [])]
            if not conns:
                return
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield _name(conn.topic), (t_ns - start_ns) * 1e-9, conn, raw

        # Pass 1: the status history (small) picks the default moment.
        history: List[Tuple[float, str, float]] = []
        for _topic, t, conn, raw in messages("arbiter/status"):
            m = reader.deserialize(raw, conn.msgtype)
            phase = PHASES[m.phase] if m.phase < len(PHASES) else f"phase {m.phase}"
            history.append((t, phase, float(m.distance_m)))
        if at_s is None:
            nav = [t for t, phase, _ in history if phase == "NAVIGATING"]
            at_s = nav[-1] if nav else duration_s
        elif at_s < 0:
            at_s = max(0.0, duration_s + at_s)
        snap = Snapshot(bag=bag, t_s=float(at_s), duration_s=duration_s,
                        status_history=history)

        latest_raw: Dict[str, Tuple[float, object, bytes]] = {}
        recent_nav: deque = deque(maxlen=RECENT_NAV_IMAGES)
        tracks: List[Track] = []
        tf_edges: Dict[str, Tuple[str, np.ndarray, np.ndarray]] = {}
        gt_links: Dict[str, np.ndarray] = {}
        head_path: List[np.ndarray] = []
        small = ["point_tracker/track", "navigation/plan", "wbc/targets", "g1_bridge/state", "arbiter/status",
                 "localization/head_pose", "tf", "tf_static", "sim/ground_truth/links", "sim/ground_truth/targets",
                 "sim/trial", "reaching/goal"]
        for topic, t, conn, raw in messages(NAV_IMAGE, REACH_IMAGE, *small):
            if t > at_s + 1e-9 and topic != "tf_static":
                continue
            if topic == NAV_IMAGE:
                recent_nav.append((t, conn, raw))  # decoded at the end, only the one shown
                continue
            if topic == REACH_IMAGE:
                if topic not in latest_raw or t >= latest_raw[topic][0]:
                    latest_raw[topic] = (t, conn, raw)
                continue
            m = reader.deserialize(raw, conn.msgtype)
            if topic == "point_tracker/track":
                tracks.append(Track(float(m.x), float(m.y), bool(m.visible), float(m.confidence), int(m.query_id),
                                    _stamp_s(m.header)))
            elif topic == "navigation/plan":
                snap.plan = [_pose(p.pose) for p in m.poses]
            elif topic == "wbc/targets":
                snap.targets = {k: _pose(getattr(m, k)) for k in ("head", "left_hand", "right_hand")}
                snap.targets_source = SOURCES[m.source] if m.source < len(SOURCES) else str(m.source)
            elif topic == "g1_bridge/state":
                snap.bridge_state = m.data
            elif topic == "arbiter/status":
                snap.phase = PHASES[m.phase] if m.phase < len(PHASES) else f"phase {m.phase}"
                snap.detail, snap.distance_m = m.detail, float(m.distance_m)
            elif topic == "localization/head_pose":
                p = m.pose.position
                head_path.append(np.array([p.x, p.y, p.z]))
            elif topic in ("tf", "tf_static"):
                for tr in m.transforms:
                    v, q = tr.transform.translation, tr.transform.rotation
                    tf_edges[tr.child_frame_id.lstrip("/")] = (
                        tr.header.frame_id.lstrip("/"), np.array([v.x, v.y, v.z]), np.array([q.x, q.y, q.z, q.w]))
            elif topic == "sim/ground_truth/links":
                for tr in m.transforms:
                    v = tr.transform.translation
                    gt_links[tr.child_frame_id] = np.array([v.x, v.y, v.z])
            elif topic == "sim/ground_truth/targets":
                for tr in m.transforms:
                    v = tr.transform.translation
                    snap.true_targets[tr.child_frame_id.removeprefix("target/")] = np.array([v.x, v.y, v.z])
            elif topic == "sim/trial":
                snap.trial = m.data
            elif topic == "reaching/goal":
                if m.header.frame_id in ("", "reach_camera_color_optical_frame"):
                    snap.reaching_goal_px = (float(m.point.x), float(m.point.y))
                else:
                    snap.reaching_goal_px = None

        if REACH_IMAGE in latest_raw:
            _, conn, raw = latest_raw[REACH_IMAGE]
            snap.reach_image = image_array(reader.deserialize(raw, conn.msgtype))
        # The newest navigation image whose track has arrived (the tracker answers an image a few ms after it),
        # so the goal is drawn where the tracker put it in that very image; else the newest image and track.
        track_stamps = {round(tr.stamp_s, 6): tr for tr in tracks}
        shown = None
        for t, conn, raw in reversed(recent_nav):
            msg = reader.deserialize(raw, conn.msgtype)
            if shown is None:
                shown = (msg, tracks[-1] if tracks else None)
            match = track_stamps.get(round(_stamp_s(msg.header), 6))
            if match is not None:
                shown = (msg, match)
                break
        if shown is not None:
            msg, snap.track = shown
            snap.nav_image, snap.nav_stamp_s = image_array(msg), _stamp_s(msg.header)
        elif tracks:
            snap.track = tracks[-1]
    frames = compose_tf(tf_edges) if tf_edges else {}
    if len(frames) > 1:
        snap.frames, snap.frames_source = frames, "tf"
        snap.frame_edges = [(p, c) for c, (p, _, _) in tf_edges.items() if c in frames and p in frames]
    elif gt_links:
        snap.frames, snap.frames_source = gt_links, "sim/ground_truth/links"
        snap.frame_edges = urdf_edges(set(gt_links))
    snap.head_path = np.array(head_path) if head_path else np.zeros((0, 3))
    return snap
