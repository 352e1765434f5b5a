#!/usr/bin/env python3
"""plugin_navigation — a drop-in replacement for the Rust `navigation` node, in Python.

It shows DESIGN.md's promise that any box of the graph can be replaced by a node in another language that
speaks the same topics. It runs over the test harness's DDS client (tests/harness/dds.py, Cyclone DDS), no
ROS 2 install needed:

    .venv/bin/python tests/e2e/plugin_navigation.py --ros-args -p use_sim_time:=true
    headctl launch launch_configs/sim_plugin_navigation.yaml          # the whole graph with it

| | topic | type | QoS |
|---|---|---|---|
| sub | `point_tracker/track` | head_msgs/TrackedPoint | best effort |
| sub | `localization/head_pose` | geometry_msgs/PoseStamped (URDF `head_link` in `world`) | best effort |
| sub | `nav_camera/camera_info` | sensor_msgs/CameraInfo (K) | best effort |
| sub | `/clock` (with `use_sim_time`) | rosgraph_msgs/Clock | best effort |
| pub | `navigation/targets` | head_msgs/HandEyeTargets, `source = SOURCE_NAVIGATION`, frame `world` | reliable, keep last 1 |
| pub | `navigation/plan` | nav_msgs/Path: future `nav_camera_link` poses (x forward) in `world` | reliable, keep last 1 |

The planner is deliberately simple (a goal-bearing walker, no obstacle avoidance, unlike the Rust node):
- each visible track becomes a world ray through the tracked pixel (K of camera_info, the head pose at the
  image's stamp, the URDF's fixed head_link -> nav_camera_optical_frame transform);
- the goal is the least-squares meeting point of those rays once the camera moved `min_baseline_m` and the
  rays differ by `min_parallax_rad`; until then only its bearing is known and it walks at
  `unknown_distance_speed_m_s`, `parallax_offset_rad` off the bearing (walking straight at a goal near the
  camera's height would give the rays no parallax), for at most `max_unknown_walk_m`;
- a commanded head (`head_track`) pose walks towards the goal at up to `max_speed_m_s`, slowing over
  `slow_down_distance_m` to a stop `stop_distance_m` (horizontal) before it, its yaw turning towards the
  goal at most `max_yaw_rate_rad_s` (it turns in place while the goal is more than `turn_in_place_rad` off
  its heading, so the goal stays in view); it never leads the measured head by more than `max_lead_m`;
- both hands are carried at fixed poses in the head's yaw frame (`carry_*`), so they stay level;
- the plan is the same walker rolled `horizon` steps of `step_s` ahead.
A new `query_id` forgets the rays and starts again. No targets are published before the first visible
track (the arbiter holds meanwhile). Unusable messages (non-finite values, a non-unit quaternion, a pixel
outside the image, a track without a head pose near its stamp) are dropped, counted and logged at most once
per second. A bad parameter stops the node with one line naming it and exit code 2.
"""
from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

_TESTS = Path(__file__).resolve().parents[1]
REPO_ROOT = _TESTS.parent
if str(_TESTS) not in sys.path:  # the harness lives in tests/harness
    sys.path.insert(0, str(_TESTS))

NODE_NAME = "navigation"
log = logging.getLogger(NODE_NAME)

#: HandEyeTargets.SOURCE_NAVIGATION (msgs/head_msgs/msg/HandEyeTargets.msg).
SOURCE_NAVIGATION = 0
#: How often a repeated warning may be logged.
LOG_PERIOD_S = 1.0
#: A quaternion whose norm is further than this from 1 is not a rotation (as the Rust nodes' check).
QUATERNION_NORM_TOLERANCE = 1e-3
#: Wall-clock sleep of the main loop between looks at the clock.
POLL_PERIOD_S = 0.002
#: Rays are kept about min_baseline_m / this apart along the walk.
RAY_SPACING_DIVISOR = 4
#: The slow-down towards the stop distance never goes below this fraction of max_speed_m_s.
MIN_SPEED_FRACTION = 0.1
#: Within this of the stop distance the walker counts as arrived.
ARRIVED_TOLERANCE_M = 0.01


# ----------------------------------------------------------------------------------------------------------
# Parameters

@dataclass
class Params:
    # Speeds, distances and the plan's shape default to the Rust node's (nodes/navigation/src/planner.rs), so
    # the replacement behaves alike towards the arbiter (which hands over to reaching within its
    # reach_distance_m, 0.6 m, of the goal).
    rate_hz: float = 30.0
    use_sim_time: bool = False
    world_frame: str = "world"
    urdf_path: str = ""
    max_speed_m_s: float = 0.3
    unknown_distance_speed_m_s: float = 0.2
    # While the goal's distance is unknown, walk this far off its bearing (the head still turns to it): walking
    # straight at a goal near the camera's height gives the rays through it no parallax to meet with.
    parallax_offset_rad: float = 0.35
    # ... and stop (hold) after walking this far without learning the distance.
    max_unknown_walk_m: float = 1.5
    stop_distance_m: float = 0.45
    slow_down_distance_m: float = 0.8
    max_yaw_rate_rad_s: float = 0.6
    turn_in_place_rad: float = 0.6
    max_lead_m: float = 0.3
    min_baseline_m: float = 0.1
    min_parallax_rad: float = 0.02
    max_residual_m: float = 0.15
    max_rays: int = 60
    pose_history_s: float = 3.0
    max_pose_gap_s: float = 0.1
    horizon: int = 10
    step_s: float = 0.3
    carry_left_xyz: List[float] = field(default_factory=lambda: [0.22, 0.15, -0.56])
    carry_right_xyz: List[float] = field(default_factory=lambda: [0.22, -0.15, -0.56])
    # Hand orientation in the head's yaw frame (x, y, z, w): the deployment's reset stance, pitched ~45°.
    carry_quat_xyzw: List[float] = field(default_factory=lambda: [0.0, 0.38, 0.0, 0.92])

    def validate(self) -> None:
        def positive(name: str, upper: float = math.inf) -> None:
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= upper):
                raise ValueError(f"{name}: must be in (0, {upper:g}], got {v}")

        positive("rate_hz", 1000.0)
        for name in ("max_speed_m_s", "unknown_distance_speed_m_s", "max_yaw_rate_rad_s", "max_lead_m",
                     "min_baseline_m", "min_parallax_rad", "max_residual_m", "pose_history_s",
                     "max_pose_gap_s", "step_s", "slow_down_distance_m", "turn_in_place_rad",
                     "max_unknown_walk_m"):
            positive(name)
        if not (math.isfinite(self.parallax_offset_rad) and 0 <= self.parallax_offset_rad < math.pi / 2):
            raise ValueError(f"parallax_offset_rad: must be in [0, pi/2), got {self.parallax_offset_rad}")
        if not (math.isfinite(self.stop_distance_m) and self.stop_distance_m >= 0):
            raise ValueError(f"stop_distance_m: must be >= 0, got {self.stop_distance_m}")
        if not 1 <= self.horizon <= 1000:
            raise ValueError(f"horizon: must be in [1, 1000], got {self.horizon}")
        if not 2 <= self.max_rays <= 10000:
            raise ValueError(f"max_rays: must be in [2, 10000], got {self.max_rays}")
        for name in ("carry_left_xyz", "carry_right_xyz"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name}: must be 3 finite numbers, got {v}")
        q = self.carry_quat_xyzw
        if len(q) != 4 or not all(math.isfinite(x) for x in q) or abs(np.linalg.norm(q) - 1) > 0.01:
            raise ValueError(f"carry_quat_xyzw: must be a unit quaternion (x, y, z, w), got {q}")
        if not self.world_frame:
            raise ValueError("world_frame: must not be empty")


def _convert(name: str, default, value):
    """``value`` (a YAML scalar or list, or the text of ``-p name:=value``) as the type of ``default``."""
    import yaml

    if isinstance(value, str):
        try:
            value = yaml.safe_load(value) if value != "" else ""
        except yaml.YAMLError as exc:
            raise ValueError(f"{name}: {exc}") from exc
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected a bool, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  for x in value):
            raise ValueError(f"{name}: expected a list of numbers, got {value!r}")
        return [float(x) for x in value]
    if value is None:
        return ""
    return str(value)


def _flatten(d: dict, prefix: str = "") -> dict:
    """Nested parameter mappings as dotted names (`goal: {max_rays: 5}` is `goal.max_rays`), as rcl reads them."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@dataclass
class Args:
    params: Params
    node_name: str
    remaps: Dict[str, str]


def parse_args(argv: Sequence[str]) -> Args:
    """ROS 2 arguments: ``--ros-args -p name:=value --params-file FILE -r from:=to -r __node:=NAME``.

    Raises ValueError naming the bad parameter or argument.
    """
    import yaml

    argv = list(argv)
    ros: List[str] = []
    while "--ros-args" in argv:
        i = argv.index("--ros-args")
        end = argv.index("--", i) if "--" in argv[i:] else len(argv)
        ros += argv[i + 1:end]
        argv = argv[:i] + argv[end + 1:]
    if argv:
        raise ValueError(f"unexpected arguments {argv} (everything goes after --ros-args)")
    known = {f.name: f for f in fields(Params)}
    defaults = Params()
    values: Dict[str, object] = {}
    node_name = NODE_NAME
    remaps: Dict[str, str] = {}
    files: List[str] = []
    cli: List[Tuple[str, str]] = []
    k = 0
    while k < len(ros):
        flag = ros[k]
        arg = ros[k + 1] if k + 1 < len(ros) else None
        if flag in ("-p", "--param") and arg is not None and ":=" in arg:
            cli.append(tuple(arg.split(":=", 1)))
        elif flag in ("-r", "--remap") and arg is not None and ":=" in arg:
            src, dst = arg.split(":=", 1)
            if src in ("__node", "__name"):
                node_name = dst
            elif src != "__ns":
                remaps[src.lstrip("/")] = dst.lstrip("/")
        elif flag == "--params-file" and arg is not None:
            files.append(arg)
        elif flag in ("--log-level", "-e", "--enclave"):
            pass
        else:
            raise ValueError(f"unknown ROS argument {flag!r}")
        k += 2

    def assign(name: str, value, source: str) -> None:
        if name not in known:
            if source == "wildcard":
                return  # as rcl: a wildcard section may hold parameters other nodes declare
            if source == "file":
                # A section shared with the Rust node (launch_configs/params/sim.yaml) names parameters this
                # simpler planner does not have: warned about, as the project's nodes do.
                log.warning("parameter '%s' of the params file is not a parameter of this node: ignored", name)
                return
            raise ValueError(f"{name}: unknown parameter (known: {', '.join(sorted(known))})")
        values[name] = _convert(name, getattr(defaults, name), value)

    for path in files:
        try:
            doc = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"params file {path}: {exc}") from exc
        for section in ("/**", node_name, "/" + node_name):
            body = doc.get(section) if isinstance(doc, dict) else None
            if isinstance(body, dict):
                for name, value in _flatten(body.get("ros__parameters") or {}).items():
                    assign(name, value, "wildcard" if section == "/**" else "file")
    for name, value in cli:
        assign(name, value, "cli")
    p = Params(**{**{f: getattr(defaults, f) for f in known}, **values})
    p.validate()
    return Args(p, node_name, remaps)


# ----------------------------------------------------------------------------------------------------------
# Geometry (rotation matrices; quaternions on the wire are ROS order x, y, z, w)

def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(x, y, z, w), w ≥ 0."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def yaw_matrix(yaw: float) -> np.ndarray:
    return rpy_to_matrix(0.0, 0.0, yaw)


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Transform:
    """A rigid transform: x_parent = R x_child + t."""

    rotation: np.ndarray
    translation: np.ndarray

    @staticmethod
    def identity() -> "Transform":
        return Transform(np.eye(3), np.zeros(3))

    def __mul__(self, other: "Transform") -> "Transform":
        return Transform(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def inverse(self) -> "Transform":
        rt = self.rotation.T
        return Transform(rt, -rt @ self.translation)


class UrdfFrames:
    """Fixed transforms between frames of a URDF (only chains of `fixed` joints are followed)."""

    def __init__(self, path: Path):
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise ValueError(f"urdf_path: cannot read {path}: {exc}") from exc
        self._parent: Dict[str, Tuple[str, Transform]] = {}
        for joint in root.iter("joint"):
            if joint.get("type") != "fixed":
                continue
            origin = joint.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
            child, parent = joint.find("child").get("link"), joint.find("parent").get("link")
            self._parent[child] = (parent, Transform(rpy_to_matrix(*rpy), np.array(xyz)))

    def _chain(self, frame: str) -> Tuple[str, Transform]:
        """The first ancestor reached through fixed joints only, and ``frame`` in it."""
        t = Transform.identity()
        while frame in self._parent:
            parent, joint = self._parent[frame]
            t = joint * t
            frame = parent
        return frame, t

    def transform(self, parent: str, child: str) -> Transform:
        """``child`` expressed in ``parent`` (both must hang off the same link through fixed joints)."""
        root_p, t_p = self._chain(parent)
        root_c, t_c = self._chain(child)
        if root_p != root_c:
            raise ValueError(f"urdf_path: {child} and {parent} are not joined by fixed joints")
        return t_p.inverse() * t_c


def triangulate(origins: np.ndarray, directions: np.ndarray) -> Tuple[np.ndarray, float]:
    """The point nearest (least squares) to every ray, and the RMS distance of the rays from it."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for o, d in zip(origins, directions):
        m = np.eye(3) - np.outer(d, d)
        a += m
        b += m @ o
    point = np.linalg.solve(a, b)
    dist = [np.linalg.norm((np.eye(3) - np.outer(d, d)) @ (point - o)) for o, d in zip(origins, directions)]
    return point, float(np.sqrt(np.mean(np.square(dist))))


# ----------------------------------------------------------------------------------------------------------
# The planner, without DDS (unit-tested in tests/e2e/test_plugin_navigation.py)

@dataclass
class PoseSample:
    t: float
    pose: Transform  # head_link in world


class GoalEstimator:
    """Rays through the tracked pixel from successive camera poses; their meeting point when it is reliable."""

    def __init__(self, p: Params):
        self.p = p
        self.origins: List[np.ndarray] = []
        self.directions: List[np.ndarray] = []
        self.goal: Optional[np.ndarray] = None

    def add(self, origin: np.ndarray, direction: np.ndarray) -> None:
        spacing = self.p.min_baseline_m / RAY_SPACING_DIVISOR
        if len(self.origins) >= 2 and np.linalg.norm(origin - self.origins[-2]) < spacing:
            # Not far enough from the ray before: the newest ray replaces the last one (the freshest pixel)
            # instead of piling up near-duplicates that would outweigh the rays with baseline.
            self.origins[-1], self.directions[-1] = origin, direction
        else:
            self.origins.append(origin)
            self.directions.append(direction)
            del self.origins[:-self.p.max_rays], self.directions[:-self.p.max_rays]
        self._estimate()

    def _estimate(self) -> None:
        if len(self.origins) < 2:
            return
        o, d = np.array(self.origins), np.array(self.directions)
        baseline = np.linalg.norm(o.max(axis=0) - o.min(axis=0))
        parallax = math.acos(float(np.clip(np.min(d @ d[-1]), -1.0, 1.0)))
        if baseline < self.p.min_baseline_m or parallax < self.p.min_parallax_rad:
            return
        point, residual = triangulate(o, d)
        in_front = all(float((point - oi) @ di) > 0 for oi, di in zip(o, d))
        if residual <= self.p.max_residual_m and in_front:
            self.goal = point

    def bearing_from(self, xy: np.ndarray) -> Optional[float]:
        """The goal's direction seen from ``xy`` (the newest ray's when the goal is not known yet)."""
        if self.goal is not None:
            delta = self.goal[:2] - xy
            return math.atan2(delta[1], delta[0]) if np.linalg.norm(delta) > 1e-6 else None
        if self.directions:
            d = self.directions[-1]
            return math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-6 else None
        return None


@dataclass
class WalkerState:
    xy: np.ndarray   # commanded head_track position on the floor plane
    z: float         # commanded head_track height (the height at the start of the query)
    yaw: float
    walked_unknown_m: float = 0.0  # walked while the goal's distance was unknown


class Walker:
    """The commanded head pose walking towards the goal (see the module docstring)."""

    def __init__(self, p: Params):
        self.p = p

    def step(self, s: WalkerState, goals: GoalEstimator, dt: float,
             measured_xy: Optional[np.ndarray] = None) -> WalkerState:
        p = self.p
        bearing = goals.bearing_from(s.xy)
        if bearing is None:
            return s
        err = wrap_angle(bearing - s.yaw)
        turn = max(-p.max_yaw_rate_rad_s * dt, min(p.max_yaw_rate_rad_s * dt, err))
        yaw = wrap_angle(s.yaw + turn)
        speed = self.speed(s, goals)
        if abs(err) > p.turn_in_place_rad:
            speed = 0.0
        step = speed * dt
        heading = yaw
        walked_unknown = s.walked_unknown_m
        if goals.goal is not None:  # never past the stop distance
            step = min(step, max(0.0, self.distance_left(s, goals)))
        else:
            heading = yaw + p.parallax_offset_rad
            step = min(step, max(0.0, p.max_unknown_walk_m - walked_unknown))
        xy = s.xy + step * np.array([math.cos(heading), math.sin(heading)])
        if measured_xy is not None and np.linalg.norm(xy - measured_xy) > p.max_lead_m:
            # The robot lags (physics, or a slow controller): wait for it rather than run away from it.
            xy = s.xy if np.linalg.norm(s.xy - measured_xy) <= np.linalg.norm(xy - measured_xy) else xy
        if goals.goal is None:
            walked_unknown += float(np.linalg.norm(xy - s.xy))
        return WalkerState(xy, s.z, yaw, walked_unknown)

    def distance_left(self, s: WalkerState, goals: GoalEstimator) -> float:
        """Horizontal distance still to walk before the stop distance (negative: closer than it)."""
        return float(np.linalg.norm(goals.goal[:2] - s.xy)) - self.p.stop_distance_m

    def speed(self, s: WalkerState, goals: GoalEstimator) -> float:
        p = self.p
        if goals.goal is None:
            return p.unknown_distance_speed_m_s
        left = self.distance_left(s, goals)
        if left <= 0:
            return 0.0
        # Linear slow-down, floored so that the last centimetres do not take forever.
        return max(MIN_SPEED_FRACTION * p.max_speed_m_s,
                   p.max_speed_m_s * min(1.0, left / p.slow_down_distance_m))

    def arrived(self, s: WalkerState, goals: GoalEstimator) -> bool:
        return goals.goal is not None and self.distance_left(s, goals) <= ARRIVED_TOLERANCE_M


class Navigator:
    """Everything the node does between messages in and messages out, on plain numbers."""

    def __init__(self, p: Params, frames: UrdfFrames):
        self.p = p
        self.head_link_to_camera = frames.transform("head_link", "nav_camera_optical_frame")
        self.head_link_to_head_track = frames.transform("head_link", "head_track")
        self.head_track_to_camera_link = frames.transform("head_track", "nav_camera_link")
        self.poses: List[PoseSample] = []
        self.k: Optional[np.ndarray] = None
        self.image_size: Optional[Tuple[int, int]] = None
        self.query_id: Optional[int] = None
        self.goals = GoalEstimator(p)
        self.walker = Walker(p)
        self.state: Optional[WalkerState] = None
        self.last_t: Optional[float] = None
        q = np.asarray(p.carry_quat_xyzw, dtype=float)
        self.carry_rotation = quat_to_matrix(q / np.linalg.norm(q))  # given to 2 digits: normalised

    # --- inputs; each returns None when used or the reason it was dropped
    def on_camera_info(self, k: Sequence[float], width: int, height: int) -> Optional[str]:
        k = np.asarray(k, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 or width <= 0 or height <= 0:
            return "camera_info: K not a calibrated pinhole matrix"
        self.k, self.image_size = k, (int(width), int(height))
        return None

    def on_head_pose(self, t: float, position: Sequence[float], q_xyzw: Sequence[float]) -> Optional[str]:
        if not (all(math.isfinite(v) for v in position) and all(math.isfinite(v) for v in q_xyzw)):
            return "head_pose: non-finite value"
        if abs(math.sqrt(sum(v * v for v in q_xyzw)) - 1.0) > QUATERNION_NORM_TOLERANCE:
            return "head_pose: non-unit quaternion"
        if self.poses and t < self.poses[-1].t:
            self.poses.clear()  # the clock went back (simulator reset): the history is meaningless
        self.poses.append(PoseSample(t, Transform(quat_to_matrix(q_xyzw), np.array(position, dtype=float))))
        while self.poses and self.poses[0].t < t - self.p.pose_history_s:
            self.poses.pop(0)
        return None

    def pose_at(self, t: float) -> Optional[Transform]:
        """The head pose at ``t``: the nearest sample within ``max_pose_gap_s`` (poses come at 100 Hz)."""
        if not self.poses:
            return None
        best = min(self.poses, key=lambda s: abs(s.t - t))
        return best.pose if abs(best.t - t) <= self.p.max_pose_gap_s else None

    def on_track(self, t: float, x: float, y: float, visible: bool, query_id: int) -> Optional[str]:
        if not (math.isfinite(x) and math.isfinite(y)):
            return "track: non-finite pixel"
        if query_id != self.query_id:
            self.query_id = query_id
            self.goals = GoalEstimator(self.p)
            self.state = None
        if not visible:
            return None  # lost: keep walking to what is known
        if self.k is None:
            return "track: no camera_info yet"
        w, h = self.image_size
        if not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5):
            return "track: pixel outside the image"
        head = self.pose_at(t)
        if head is None:
            return "track: no head pose near the image's stamp"
        camera = head * self.head_link_to_camera
        ray = np.linalg.solve(self.k, np.array([x, y, 1.0]))
        direction = camera.rotation @ (ray / np.linalg.norm(ray))
        self.goals.add(camera.translation, direction)
        if self.state is None:
            track = head * self.head_link_to_head_track
            fwd = track.rotation[:, 0]
            self.state = WalkerState(track.translation[:2].copy(), float(track.translation[2]),
                                     math.atan2(fwd[1], fwd[0]))
        return None

    # --- outputs
    def tick(self, t: float) -> Optional[WalkerState]:
        """Advances the walker to ``t``; the commanded head_track pose, or None before the first track."""
        if self.state is None:
            self.last_t = t
            return None
        dt = 0.0 if self.last_t is None else max(0.0, min(t - self.last_t, 1.0))
        self.last_t = t
        measured = None
        if self.poses:
            measured = (self.poses[-1].pose * self.head_link_to_head_track).translation[:2]
        self.state = self.walker.step(self.state, self.goals, dt, measured)
        return self.state

    def head_track_pose(self, s: WalkerState) -> Transform:
        return Transform(yaw_matrix(s.yaw), np.array([s.xy[0], s.xy[1], s.z]))

    def targets(self, s: WalkerState) -> Dict[str, Transform]:
        head = self.head_track_pose(s)
        yaw_frame = Transform(yaw_matrix(s.yaw), head.translation)
        left = yaw_frame * Transform(self.carry_rotation, np.array(self.p.carry_left_xyz))
        right = yaw_frame * Transform(self.carry_rotation, np.array(self.p.carry_right_xyz))
        return {"head": head, "left_hand": left, "right_hand": right}

    def plan(self, s: WalkerState) -> List[Transform]:
        """``horizon`` future eye (nav_camera_link) poses, ``step_s`` apart, from the walker rolled out."""
        out = []
        state = s
        for _ in range(self.p.horizon):
            state = self.walker.step(state, self.goals, self.p.step_s)
            out.append(self.head_track_pose(state) * self.head_track_to_camera_link)
        return out


# ----------------------------------------------------------------------------------------------------------
# The node

def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _stamp(t: float) -> dict:
    sec = math.floor(t)
    return {"sec": int(sec), "nanosec": min(int(round((t - sec) * 1e9)), 999_999_999)}


def _pose_dict(t: Transform) -> dict:
    q = matrix_to_quat(t.rotation)
    return {"position": dict(zip("xyz", map(float, t.translation))),
            "orientation": dict(zip("xyzw", map(float, q)))}


class Throttled:
    """A warning at most once per LOG_PERIOD_S per reason, with the count of those suppressed."""

    def __init__(self):
        self.last: Dict[str, float] = {}
        self.suppressed: Dict[str, int] = {}
        self.dropped: Dict[str, int] = {}

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        now = time.monotonic()
        if now - self.last.get(reason, -math.inf) >= LOG_PERIOD_S:
            extra = f" ({self.suppressed.get(reason, 0)} more since the last report)" if self.suppressed.get(reason) else ""
            log.warning("dropped a message: %s%s", reason, extra)
            self.last[reason] = now
            self.suppressed[reason] = 0
        else:
            self.suppressed[reason] = self.suppressed.get(reason, 0) + 1


def announce_node(client, node_name: str, readers: Sequence, writers: Sequence):
    """Publishes ros_discovery_info (reliable, transient local) naming this node and its endpoints, as rmw does,
    so that `ros2 node list` shows it. Returns the publisher (keep it: the announcement lives with it)."""
    from harness import qos as Q

    def gid(entity) -> dict:
        return {"data": list(entity.guid.bytes)}

    pub = client.publisher("ros_discovery_info", "rmw_dds_common/msg/ParticipantEntitiesInfo", Q.LATCHED,
                           raw_dds_name=True)
    pub.publish({"gid": gid(client.participant), "node_entities_info_seq": [{
        "node_namespace": "/", "node_name": node_name,
        "reader_gid_seq": [gid(r) for r in readers], "writer_gid_seq": [gid(w) for w in writers]}]})
    return pub


class NavigationNode:
    def __init__(self, args: Args, client):
        from harness import qos as Q

        self.p = args.params
        urdf = Path(self.p.urdf_path) if self.p.urdf_path else REPO_ROOT / "urdf" / "g1_29dof.urdf"
        self.nav = Navigator(self.p, UrdfFrames(urdf))
        self.client = client
        self.stop = threading.Event()
        self.drops = Throttled()
        name = lambda topic: args.remaps.get(topic, topic)  # noqa: E731
        self.sub_track = client.subscribe(name("point_tracker/track"), "head_msgs/msg/TrackedPoint", Q.SENSOR,
                                          keep=64)
        self.sub_pose = client.subscribe(name("localization/head_pose"), "geometry_msgs/msg/PoseStamped",
                                         Q.SENSOR, keep=512)
        self.sub_info = client.subscribe(name("nav_camera/camera_info"), "sensor_msgs/msg/CameraInfo",
                                         Q.SENSOR, keep=2)
        self.sub_clock = (client.subscribe("/clock", "rosgraph_msgs/msg/Clock", Q.SENSOR.with_depth(1), keep=2)
                          if self.p.use_sim_time else None)
        self.pub_targets = client.publisher(name("navigation/targets"), "head_msgs/msg/HandEyeTargets", Q.RELIABLE)
        self.pub_plan = client.publisher(name("navigation/plan"), "nav_msgs/msg/Path", Q.RELIABLE)
        self._seen = {id(s): 0 for s in (self.sub_track, self.sub_pose, self.sub_info)}
        self.discovery = announce_node(client, args.node_name, [s.reader for s in client.subscriptions],
                                       [p.writer for p in client.publishers])
        self.published = 0

    def now(self) -> float:
        if self.sub_clock is None:
            return time.time()
        msgs = self.sub_clock.messages
        return _stamp_s(msgs[-1].clock) if msgs else 0.0

    def _new(self, sub) -> list:
        n = sub.count - self._seen[id(sub)]
        self._seen[id(sub)] = sub.count
        if n <= 0:
            return []
        msgs = sub.messages
        return msgs[-n:] if n < len(msgs) else msgs

    def _take_inputs(self) -> None:
        for m in self._new(self.sub_info):
            why = self.nav.on_camera_info(list(m.k), m.width, m.height)
            if why:
                self.drops.drop(why)
        for m in self._new(self.sub_pose):
            if m.header.frame_id not in ("", self.p.world_frame):
                self.drops.drop(f"head_pose: frame {m.header.frame_id!r} is not {self.p.world_frame!r}")
                continue
            pos, q = m.pose.position, m.pose.orientation
            why = self.nav.on_head_pose(_stamp_s(m.header.stamp), (pos.x, pos.y, pos.z), (q.x, q.y, q.z, q.w))
            if why:
                self.drops.drop(why)
        for m in self._new(self.sub_track):
            why = self.nav.on_track(_stamp_s(m.header.stamp), m.x, m.y, bool(m.visible), int(m.query_id))
            if why:
                self.drops.drop(why)

    def tick(self) -> None:
        self._take_inputs()
        t = self.now()
        state = self.nav.tick(t)
        if state is None:
            return
        header = {"stamp": _stamp(t), "frame_id": self.p.world_frame}
        targets = self.nav.targets(state)
        self.pub_targets.publish({"header": header, "source": SOURCE_NAVIGATION,
                                  **{k: _pose_dict(v) for k, v in targets.items()}})
        poses = self.nav.plan(state)
        self.pub_plan.publish({"header": header, "poses": [
            {"header": {"stamp": _stamp(t + (i + 1) * self.p.step_s), "frame_id": self.p.world_frame},
             "pose": _pose_dict(pose)} for i, pose in enumerate(poses)]})
        self.published += 1
        if self.published == 1:
            log.info("first targets published (query %s)", self.nav.query_id)

    def spin(self) -> None:
        period = 1.0 / self.p.rate_hz
        next_t: Optional[float] = None
        while not self.stop.is_set():
            t = self.now()
            if self.p.use_sim_time and t == 0.0:
                self.stop.wait(POLL_PERIOD_S * 10)  # no /clock yet
                continue
            if next_t is None or t < next_t - 10 * period:  # first tick, or the clock jumped back
                next_t = t
            if t >= next_t:
                self.tick()
                next_t += period
                if next_t < t:  # fell behind (loaded machine): do not burst to catch up
                    next_t = t + period
            else:
                self.stop.wait(POLL_PERIOD_S)


def main(argv: Optional[Sequence[str]] = None) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="[%(levelname)s] [%(name)s]: %(message)s")
    try:
        args = parse_args(sys.argv[1:] if argv is None else argv)
        urdf = Path(args.params.urdf_path) if args.params.urdf_path else REPO_ROOT / "urdf" / "g1_29dof.urdf"
        UrdfFrames(urdf).transform("head_link", "nav_camera_optical_frame")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    log.name = args.node_name
    from harness.dds import Client

    client = Client()
    node = NavigationNode(args, client)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop.set())
    log.info("goal-bearing walker at %g Hz (%s time)", args.params.rate_hz,
             "sim" if args.params.use_sim_time else "system")
    try:
        node.spin()
    finally:
        client.close()
    if node.drops.dropped:
        log.info("dropped messages: %s", node.drops.dropped)
    return 0


if __name__ == "__main__":
    sys.exit(main())
