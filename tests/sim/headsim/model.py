"""Builds the MuJoCo model of one trial: the fetched G1 29-DoF MJCF, the project's additions to it (tracking
sites, cameras, motors, joint dynamics), a room from tests/sim/scenes/<room>.yaml with one furniture layout,
and the target spheres.

The G1 file itself is never edited: it is loaded as an MjSpec and extended in memory, so the fetched cache
stays byte-identical to the wheel. `build_spec(...).to_xml()` writes the composed scene for inspection.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import yaml

from . import constants as C

SIM_DIR = Path(__file__).resolve().parents[1]
REPO_ROOT = SIM_DIR.parents[1]
SCENES_DIR = SIM_DIR / "scenes"
MODEL_DIR_ENV = "HEADSIM_MODEL_DIR"
DEFAULT_MODEL_DIR = REPO_ROOT / ".cache" / "g1_model"

# Geom groups: 0 room, 1 furniture, 2 robot visuals (as in the G1 file), 3 robot collision (hidden),
# 4 targets, 5 robot visuals the cameras never see. Cameras render 0, 1, 2, 4. Both cameras sit inside the head
# shell (the D435 looks through a window in it), so the shell is left out of their images; so are the legs, pelvis,
# waist and torso, which lie outside both fields of view in any posture the controllers use (the camera looks
# forward/down from above them) but cost half of the CPU render time. Only the arms stay in group 2.
GROUP_ROOM, GROUP_FURNITURE, GROUP_ROBOT_VISUAL, GROUP_ROBOT_COLLISION, GROUP_TARGET, GROUP_ROBOT_UNSEEN = range(6)
CAMERA_VISIBLE_LINKS = ("shoulder", "elbow", "wrist")
RENDERED_GROUPS = (GROUP_ROOM, GROUP_FURNITURE, GROUP_ROBOT_VISUAL, GROUP_TARGET)

FURNITURE_PREFIX = "furniture/"
TARGET_PREFIX = "target/"
BOARD_THICKNESS_M = 0.03
LEG_SIZE_M = 0.04
WALL_THICKNESS_M = 0.1


class ModelError(RuntimeError):
    """A model, room or layout that cannot be built (missing cache, unknown name, bad value)."""


def model_dir() -> Path:
    path = Path(os.environ.get(MODEL_DIR_ENV, DEFAULT_MODEL_DIR))
    if not (path / "g1.xml").is_file():
        raise ModelError(f"G1 model not found in {path}: run `python tests/sim/fetch_model.py` "
                         f"(or set {MODEL_DIR_ENV})")
    return path


@dataclass
class Target:
    name: str
    pos: np.ndarray  # centre in world, metres
    radius_m: float
    rgba: list
    support: str  # furniture item it rests on


@dataclass
class Furniture:
    name: str
    kind: str
    pos: np.ndarray  # footprint centre (x, y)
    yaw_rad: float
    size: np.ndarray  # local (sx, sy, h)
    # Axis-aligned footprint in the item frame, for start-pose sampling and top-down plots.
    corners_xy: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))


@dataclass
class Room:
    name: str
    size_m: tuple
    wall_height_m: float
    floor: dict
    wall_rgba: list
    start_distance_m: tuple
    layouts: dict

    def layout(self, name: str) -> dict:
        if name not in self.layouts:
            raise ModelError(f"room {self.name} has no layout {name!r} (has {sorted(self.layouts)})")
        return self.layouts[name]


def load_room(name: str) -> Room:
    path = SCENES_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ModelError(f"unknown room {name!r}: no {path}")
    raw = yaml.safe_load(path.read_text())
    return Room(name=raw["name"], size_m=tuple(raw["size_m"]), wall_height_m=float(raw["wall_height_m"]),
                floor=raw["floor"], wall_rgba=raw["wall_rgba"], start_distance_m=tuple(raw["start_distance_m"]),
                layouts=raw["layouts"])


def yaw_quat(yaw: float) -> list:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def parse_furniture(item: dict) -> Furniture:
    size = np.asarray(item["size"], dtype=float)
    f = Furniture(name=item["name"], kind=item["type"], pos=np.asarray(item["pos"], dtype=float),
                  yaw_rad=math.radians(item.get("yaw_deg", 0.0)), size=size)
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    f.corners_xy = local @ _rot_z(f.yaw_rad).T + f.pos
    return f


def footprint_distance(f: Furniture, xy) -> float:
    """Distance on the floor from a point to a furniture footprint (0 inside it)."""
    c, s = math.cos(f.yaw_rad), math.sin(f.yaw_rad)
    d = np.asarray(xy, dtype=float) - f.pos
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    gap = np.maximum(np.abs(local) - f.size[:2] / 2, 0.0)
    return float(np.hypot(*gap))


def support_height(item: dict, level: int | None) -> float:
    """Height of the surface a target rests on."""
    kind = item["type"]
    if kind == "shelf":
        levels = item["levels"]
        if level is None or not 0 <= level < len(levels):
            raise ModelError(f"target on shelf {item['name']} needs level in 0..{len(levels) - 1}")
        return float(levels[level]) + BOARD_THICKNESS_M / 2
    return float(item["size"][2])


def layout_targets(room: Room, layout_name: str) -> list[Target]:
    layout = room.layout(layout_name)
    items = {f["name"]: f for f in layout["furniture"]}
    targets = []
    for t in layout["targets"]:
        if t["support"] not in items:
            raise ModelError(f"target {t['name']} rests on unknown item {t['on']!r}")
        item = items[t["support"]]
        yaw = math.radians(item.get("yaw_deg", 0.0))
        offset = np.asarray(t.get("offset", [0.0, 0.0]), dtype=float)
        xy = np.asarray(item["pos"], dtype=float) + _rot_z(yaw) @ offset
        z = support_height(item, t.get("level")) + float(t["radius_m"])
        targets.append(Target(name=t["name"], pos=np.array([xy[0], xy[1], z]), radius_m=float(t["radius_m"]),
                              rgba=list(t["rgba"]), support=t["support"]))
    return targets


def _box(body, name, center, half, rgba, group=GROUP_FURNITURE, material=None):
    g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(center), size=list(half),
                      rgba=list(rgba), group=group, contype=1, conaffinity=1)
    if material:
        g.material = material
    return g


def _legs(body, name, sx, sy, top_z, rgba):
    hx, hy, leg = sx / 2 - LEG_SIZE_M / 2, sy / 2 - LEG_SIZE_M / 2, LEG_SIZE_M / 2
    for i, (lx, ly) in enumerate([(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]):
        _box(body, f"{name}/leg{i}", (lx, ly, top_z / 2), (leg, leg, top_z / 2), rgba)


FURNITURE_RGBA = {
    "table": [0.55, 0.38, 0.22, 1], "stool": [0.25, 0.25, 0.3, 1], "chair": [0.3, 0.45, 0.6, 1],
    "shelf": [0.7, 0.6, 0.45, 1], "cabinet": [0.85, 0.85, 0.88, 1], "counter": [0.62, 0.62, 0.66, 1],
    "wall": [0.75, 0.72, 0.66, 1],
}


def add_furniture(spec: mujoco.MjSpec, item: dict) -> Furniture:
    """One furniture item as a static body of boxes (collidable: contacts with the robot are `collisions`)."""
    f = parse_furniture(item)
    name = FURNITURE_PREFIX + f.name
    body = spec.worldbody.add_body(name=name, pos=[f.pos[0], f.pos[1], 0.0], quat=yaw_quat(f.yaw_rad))
    sx, sy, h = f.size
    rgba = FURNITURE_RGBA.get(f.kind)
    if rgba is None:
        raise ModelError(f"furniture {f.name}: unknown type {f.kind!r} (known: {sorted(FURNITURE_RGBA)})")
    t = BOARD_THICKNESS_M / 2
    if f.kind in ("table", "stool"):
        _box(body, f"{name}/top", (0, 0, h - t), (sx / 2, sy / 2, t), rgba)
        _legs(body, name, sx, sy, h - 2 * t, rgba)
    elif f.kind == "chair":
        _box(body, f"{name}/seat", (0, 0, h - t), (sx / 2, sy / 2, t), rgba)
        _legs(body, name, sx, sy, h - 2 * t, rgba)
        back = float(item.get("back_m", 0.45))
        _box(body, f"{name}/back", (-sx / 2 + t, 0, h + back / 2), (t, sy / 2, back / 2), rgba)
    elif f.kind == "shelf":
        for side, y in (("left", sy / 2 - t), ("right", -sy / 2 + t)):
            _box(body, f"{name}/{side}", (0, y, h / 2), (sx / 2, t, h / 2), rgba)
        _box(body, f"{name}/back", (-sx / 2 + t, 0, h / 2), (t, sy / 2, h / 2), rgba)
        for i, z in enumerate(list(item["levels"]) + [h - t]):
            _box(body, f"{name}/board{i}", (0, 0, z), (sx / 2, sy / 2 - 2 * t, t), rgba)
    elif f.kind in ("cabinet", "wall"):
        _box(body, f"{name}/body", (0, 0, h / 2), (sx / 2, sy / 2, h / 2), rgba)
    elif f.kind == "counter":
        # Cabinet body plus a top; a `polished: true` top mirrors the room (the kitchen's reflective surfaces).
        # MuJoCo renders mirror reflections on planes only, each one an extra pass of the whole scene (CPU time),
        # so a visual plane a hair above the top gives the shine, on one counter per layout.
        _box(body, f"{name}/body", (0, 0, (h - 2 * t) / 2), (sx / 2, sy / 2, (h - 2 * t) / 2), [0.35, 0.3, 0.28, 1])
        _box(body, f"{name}/top", (0, 0, h - t), (sx / 2 + 0.01, sy / 2 + 0.01, t), rgba)
        if item.get("polished", False):
            body.add_geom(name=f"{name}/polish", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[0, 0, h + 0.0005],
                          size=[sx / 2 + 0.01, sy / 2 + 0.01, 0.01], material="polished", group=GROUP_FURNITURE,
                          contype=0, conaffinity=0)
    return f


def add_room(spec: mujoco.MjSpec, room: Room) -> None:
    fl = room.floor
    spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=fl["rgb1"], rgb2=fl["rgb2"], width=256, height=256)
    spec.add_material(name="floor_mat", textures=["", "floor_tex"], texrepeat=[1.0 / fl["checker_m"] / 2] * 2,
                      texuniform=True)
    spec.add_material(name="wall_mat", rgba=room.wall_rgba)  # flat walls: texture sampling is CPU render time
    spec.add_material(name="polished", rgba=[0.62, 0.62, 0.66, 1], reflectance=0.3, shininess=0.6, specular=0.5)
    sx, sy = room.size_m
    spec.worldbody.add_geom(name="room/floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[sx / 2, sy / 2, 0.05],
                            material="floor_mat", group=GROUP_ROOM, friction=[1.5, 0.005, 0.0001], condim=3)
    h, w = room.wall_height_m, WALL_THICKNESS_M / 2
    walls = {"room/wall_east": ((sx / 2 + w, 0, h / 2), (w, sy / 2 + 2 * w, h / 2)),
             "room/wall_west": ((-sx / 2 - w, 0, h / 2), (w, sy / 2 + 2 * w, h / 2)),
             "room/wall_north": ((0, sy / 2 + w, h / 2), (sx / 2, w, h / 2)),
             "room/wall_south": ((0, -sy / 2 - w, h / 2), (sx / 2, w, h / 2))}
    walls["room/ceiling"] = ((0, 0, h + w), (sx / 2 + 2 * w, sy / 2 + 2 * w, w))
    for name, (center, half) in walls.items():
        _box(spec.worldbody, name, center, half, room.wall_rgba, group=GROUP_ROOM, material="wall_mat")
    # One fixed light plus the headlight (no shadows: shadow maps and each extra light cost CPU render time).
    spec.worldbody.add_light(name="room/sun", pos=[0, 0, h - 0.1], dir=[0.3, 0.2, -1],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False,
                             diffuse=[0.6, 0.6, 0.6], specular=[0.2, 0.2, 0.2])



def _camera_quat(pitch_down: float) -> list:
    """MuJoCo camera quaternion (camera looks along −z, y up) for a body-frame camera that looks along +x,
    pitched down by `pitch_down` about +y (REP-103 body frame, URDF rpy (0, pitch, 0))."""
    # Base: camera x = body −y, camera y = body z, camera z = body −x.
    base = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], dtype=float)  # columns: cam axes in body frame
    c, s = math.cos(pitch_down), math.sin(pitch_down)
    ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (ry @ base).flatten())
    return q.tolist()


def fovy_deg(fy: float, height: int) -> float:
    return math.degrees(2 * math.atan(height / 2 / fy))


# Visual meshes of the arms (the only robot parts the cameras draw) are simplified by vertex clustering on a grid of
# this size before rendering: the rubber hands alone carry 46k triangles each, and llvmpipe spends about half of
# every frame on the arms. At 3 mm the silhouettes move by less than a pixel at the reach camera's working range.
VISUAL_MESH_CELL_M = 0.003
_STL_RECORD = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
_decimated_cache: dict[tuple[str, float], bytes] = {}


def _read_binary_stl(data: bytes) -> np.ndarray:
    count = int(np.frombuffer(data, np.uint32, 1, 80)[0])
    if len(data) != 84 + count * _STL_RECORD.itemsize:
        raise ModelError("not a binary STL file")
    return np.frombuffer(data, _STL_RECORD, count, 84)["vertices"]


def decimate_triangles(triangles: np.ndarray, cell_m: float) -> np.ndarray:
    """Vertex clustering: vertices in one grid cell merge into their mean; collapsed and repeated faces go."""
    v = triangles.reshape(-1, 3).astype(np.float64)
    cells = np.floor(v / cell_m).astype(np.int64)
    cells -= cells.min(axis=0)
    key = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]  # < 2^21 cells per axis: ample for a link
    _, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    count = np.bincount(inverse)
    means = np.stack([np.bincount(inverse, weights=v[:, k]) for k in range(3)], axis=1) / count[:, None]
    faces = inverse.reshape(-1, 3)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    ordered = np.sort(faces, axis=1)
    fkey = (ordered[:, 0] << 42) | (ordered[:, 1] << 21) | ordered[:, 2]
    _, first = np.unique(fkey, return_index=True)
    return means[faces[np.sort(first)]].astype(np.float32)


def _decimated_stl(path: Path, cell_m: float) -> bytes:
    key = (str(path), cell_m)
    if key not in _decimated_cache:
        tri = decimate_triangles(_read_binary_stl(path.read_bytes()), cell_m)
        rec = np.zeros(len(tri), _STL_RECORD)
        rec["vertices"] = tri  # normals stay zero: MuJoCo computes its own
        _decimated_cache[key] = b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes()
    return _decimated_cache[key]


def simplify_visual_meshes(spec: mujoco.MjSpec, cell_m: float = VISUAL_MESH_CELL_M) -> None:
    """Points the camera-visible robot meshes at simplified copies held in the spec's in-memory assets."""
    names = {g.meshname for b in spec.bodies for g in b.geoms if g.group == GROUP_ROBOT_VISUAL and g.meshname}
    assets = dict(spec.assets)
    for name in sorted(names):
        mesh = spec.mesh(name)
        source = model_dir() / "assets" / mesh.file
        virtual = f"simplified_{cell_m * 1000:g}mm_{mesh.file}"
        assets[virtual] = _decimated_stl(source, cell_m)
        mesh.file = virtual
    spec.assets = assets


def set_robot_contacts(spec: mujoco.MjSpec) -> None:
    """Contact parameters of the robot's collision geoms as in mjlab's G1 training model (constants.py): foot
    capsules condim 3, friction 0.6, priority 1 (their friction wins against the floor's); the rest condim 1."""
    foot = re.compile(C.FOOT_GEOM_PATTERN)
    for body in spec.bodies:
        for geom in body.geoms:
            if not geom.name.endswith("_collision"):
                continue
            if foot.match(geom.name):
                geom.condim, geom.priority = C.FOOT_CONDIM, C.FOOT_PRIORITY
                geom.friction = [C.FOOT_FRICTION, geom.friction[1], geom.friction[2]]
            else:
                geom.condim = C.ROBOT_OTHER_CONDIM


def add_robot_extras(spec: mujoco.MjSpec) -> None:
    """Tracking sites, head_link frame, cameras, one torque motor per joint, and the joint dynamics and contacts of
    the locomotion policy's training model (mjlab's G1, constants.py)."""
    torso = spec.body("torso_link")
    for body in spec.bodies:
        if not any(k in body.name for k in CAMERA_VISIBLE_LINKS):
            for geom in body.geoms:
                if geom.group == GROUP_ROBOT_VISUAL:
                    geom.group = GROUP_ROBOT_UNSEEN
    torso.add_site(name="head_track", pos=list(C.HEAD_TRACK_IN_TORSO), size=[0.01, 0, 0], group=5)
    torso.add_site(name="head_link", pos=list(C.HEAD_LINK_IN_TORSO), size=[0.01, 0, 0], group=5)
    spec.body("left_wrist_yaw_link").add_site(name="left_hand_track", pos=list(C.LEFT_HAND_TRACK_IN_WRIST_YAW),
                                              size=[0.01, 0, 0], group=5)
    spec.body("right_wrist_yaw_link").add_site(name="right_hand_track", pos=list(C.RIGHT_HAND_TRACK_IN_WRIST_YAW),
                                               size=[0.01, 0, 0], group=5)
    torso.add_camera(name="nav_camera", pos=list(C.NAV_CAMERA_IN_TORSO),
                     quat=_camera_quat(C.NAV_CAMERA_PITCH_DOWN_RAD), fovy=fovy_deg(C.NAV_FY, C.NAV_HEIGHT))
    torso.add_camera(name="reach_camera", pos=list(C.REACH_CAMERA_IN_TORSO),
                     quat=_camera_quat(C.REACH_CAMERA_PITCH_DOWN_RAD), fovy=fovy_deg(C.REACH_FY, C.REACH_HEIGHT))
    for name, limit, armature in zip(C.JOINT_NAMES, C.TORQUE_LIMIT_NM, C.JOINT_ARMATURE):
        j = spec.joint(name)
        j.damping = [C.JOINT_DAMPING, 0.0, 0.0]  # MuJoCo 4: linear term first
        j.armature, j.frictionloss = armature, C.JOINT_FRICTIONLOSS
        j.actfrcrange = [-limit, limit]
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        # The motor PD law as an affine actuator: force = ctrl + b1·q + b2·q̇ with ctrl = kp q* + kd q̇* + τff,
        # b1 = −kp, b2 = −kd (set by the simulator from each LowCmd). Written this way the damping term is
        # integrated implicitly (implicitfast), which keeps kd stable on the light wrist links at 2 ms steps;
        # forcerange clamps the sum to the torque limit like the motor driver.
        spec.add_actuator(name=name.removesuffix("_joint"), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[1.0] + [0.0] * 9,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0.0] * 10,
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                          forcerange=[-limit, limit], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    set_robot_contacts(spec)
    simplify_visual_meshes(spec)
    # The wheel's model carries a light bound to the pelvis (and a follow camera, kept); the rooms bring their own.
    for light in spec.lights:
        if not light.name.startswith("room/"):
            light.active = 0


def add_targets(spec: mujoco.MjSpec, targets: list[Target]) -> None:
    """Targets are mocap spheres without contacts: a hand reaching one does not push it away."""
    for t in targets:
        body = spec.worldbody.add_body(name=TARGET_PREFIX + t.name, pos=list(t.pos), mocap=True)
        body.add_geom(name=TARGET_PREFIX + t.name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[t.radius_m, 0, 0],
                      rgba=t.rgba, group=GROUP_TARGET, contype=0, conaffinity=0)


@dataclass
class BuiltScene:
    model: mujoco.MjModel
    room: Room
    layout: str
    furniture: list[Furniture]
    targets: list[Target]


def build_spec(room_name: str, layout_name: str, timestep_s: float = C.PHYSICS_TIMESTEP_S):
    room = load_room(room_name)
    layout = room.layout(layout_name)
    spec = mujoco.MjSpec.from_file(str(model_dir() / "g1.xml"))
    spec.meshdir = str(model_dir() / "assets")
    spec.modelname = f"g1_head_{room_name}_{layout_name}"
    spec.option.timestep = timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    vis = spec.visual
    vis.global_.offwidth = max(C.NAV_WIDTH, C.REACH_WIDTH)
    vis.global_.offheight = max(C.NAV_HEIGHT, C.REACH_HEIGHT)
    vis.quality.offsamples = 0  # no multisampling: a CPU renderer pays for every sample
    vis.quality.shadowsize = 0
    vis.map.znear = 0.002  # × extent (≈ 10 m): near plane at a few cm, for hands close to the reach camera
    vis.headlight.ambient = [0.35, 0.35, 0.35]
    vis.headlight.diffuse = [0.3, 0.3, 0.3]
    add_room(spec, room)
    add_robot_extras(spec)
    furniture = [add_furniture(spec, item) for item in layout["furniture"]]
    targets = layout_targets(room, layout_name)
    add_targets(spec, targets)
    return spec, room, furniture, targets


def build(room_name: str, layout_name: str, timestep_s: float = C.PHYSICS_TIMESTEP_S) -> BuiltScene:
    spec, room, furniture, targets = build_spec(room_name, layout_name, timestep_s)
    model = spec.compile()
    return BuiltScene(model=model, room=room, layout=layout_name, furniture=furniture, targets=targets)
