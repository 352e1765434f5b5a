"""Synthetic rosbag2 (MCAP) bag of this system with exactly known head poses, camera mount and goals.

Written with rosbags' writer (an independent implementation of the format), Jazzy types plus
head_msgs/TrackedPoint. Topics, as the simulator and the point tracker publish them:
  /localization/head_pose     geometry_msgs/PoseStamped   head_link in world, 100 Hz
  /nav_camera/image_raw       sensor_msgs/Image rgb8      small frames, 10 Hz (red disk at the target)
  /nav_camera/camera_info     sensor_msgs/CameraInfo      plumb_bob, zero distortion
  /sim/ground_truth/targets   tf2_msgs/TFMessage          target/cup (the goal), target/box (a decoy)
  /point_tracker/track        head_msgs/TrackedPoint      the cup's pixel per image; every 7th not visible
The camera mount is a URDF written beside the bag (pitched down, unlike the G1's, to exercise rotations).
truth.json holds, per image, the camera pose and the cup's pixel, computed here from the analytic poses.

Run: python synthetic_bag.py OUT_DIR
"""
import argparse
import json
from pathlib import Path

import numpy as np

T0_S = 1000          # sim time of the first message (s)
POSE_RATE_HZ = 100
IMAGE_RATE_HZ = 10
TARGETS_RATE_HZ = 30
STAND_S = 2.0        # standing still, then walking, then standing again (the automatic split finds the walk)
WALK_S = 12.0
DURATION_S = STAND_S + WALK_S + 2.0
SPEED_MPS = 0.3      # the robot walks about 7x slower than a person
TURN_START_S = 3.5   # of walking: then the robot turns left, and the cup leaves the view
TURN_RAD = np.radians(100.0)
TURN_S = 2.0
WIDTH, HEIGHT, FOCAL_PX = 160, 120, 80.0   # 90 degrees horizontally, square pixels
CUP = np.array([5.0, 0.9, 0.8])
BOX = np.array([0.5, -3.0, 0.4])
HEAD_TO_CAMERA_XYZ = (0.06, 0.0, 0.444)
HEAD_TO_CAMERA_RPY = (0.0, 0.2, 0.0)       # pitched 0.2 rad down
OPTICAL_RPY = (-np.pi / 2, 0.0, -np.pi / 2)
CAMERA_FRAME = "nav_camera_optical_frame"
TRACK_HIDDEN_EVERY = 7

TRACKED_POINT_MSG = """std_msgs/Header header
float64 x
float64 y
bool visible
float32 confidence
uint32 query_id
"""


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy(r, p, y):
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def pose(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def matrix_to_quat_xyzw(r):
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def head_pose(t_s):
    """head_link in world at t_s seconds after the start."""
    w = np.clip(t_s - STAND_S, 0.0, WALK_S)
    turn = TURN_RAD * np.clip((w - TURN_START_S) / TURN_S, 0.0, 1.0)
    yaw = 0.15 * np.sin(0.4 * w) + turn
    pitch = 0.03 * np.sin(2 * np.pi * 0.5 * w)
    position = np.array([SPEED_MPS * w, 0.2 * np.sin(0.3 * w), 1.25 + 0.01 * np.sin(2 * np.pi * 1.5 * w)])
    return pose(rot_z(yaw) @ rot_y(pitch), position)


T_HEAD_CAMERA = pose(rpy(*HEAD_TO_CAMERA_RPY), HEAD_TO_CAMERA_XYZ) @ pose(rpy(*OPTICAL_RPY), (0, 0, 0))
K = np.array([[FOCAL_PX, 0, (WIDTH - 1) / 2], [0, FOCAL_PX, (HEIGHT - 1) / 2], [0, 0, 1]])


def camera_pose(t_s):
    return head_pose(t_s) @ T_HEAD_CAMERA


def project(t_world_camera, point):
    """Pixel of a world point, or None behind the camera."""
    p = np.linalg.inv(t_world_camera) @ np.append(point, 1.0)
    if p[2] <= 1e-9:
        return None
    uvw = K @ p[:3]
    return uvw[:2] / uvw[2]


def inside(px):
    return px is not None and -0.5 <= px[0] < WIDTH - 0.5 and -0.5 <= px[1] < HEIGHT - 0.5


def render(px):
    """Background gradient with a red disk at the cup's pixel (when in view)."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    img = np.stack([40 + u * 100 // WIDTH, 60 + v * 100 // HEIGHT, np.full_like(u, 120)], axis=-1).astype(np.uint8)
    if inside(px):
        img[(u - px[0]) ** 2 + (v - px[1]) ** 2 <= 4.0 ** 2] = (230, 20, 20)
    return img


def write_urdf(path):
    xyz = " ".join(repr(float(v)) for v in HEAD_TO_CAMERA_XYZ)
    r = " ".join(repr(float(v)) for v in HEAD_TO_CAMERA_RPY)
    o = " ".join(repr(float(v)) for v in OPTICAL_RPY)
    Path(path).write_text(f"""<robot name="synthetic">
  <link name="pelvis"/><link name="head_link"/><link name="nav_camera_link"/><link name="{CAMERA_FRAME}"/>
  <joint name="neck" type="fixed"><parent link="pelvis"/><child link="head_link"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/></joint>
  <joint name="nav_camera_link_joint" type="fixed"><parent link="head_link"/><child link="nav_camera_link"/>
    <origin xyz="{xyz}" rpy="{r}"/></joint>
  <joint name="nav_camera_optical_frame_joint" type="fixed"><parent link="nav_camera_link"/>
    <child link="{CAMERA_FRAME}"/><origin xyz="0 0 0" rpy="{o}"/></joint>
</robot>
""")


def stamp_ns(t_s):
    return int(round((T0_S + t_s) * 1e9))


def write_bag(out: Path, with_tracks=True):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(TRACKED_POINT_MSG, "head_msgs/msg/TrackedPoint"))
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]

    def header(ns, frame):
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)

    def geometry_pose(m):
        q = matrix_to_quat_xyzw(m[:3, :3])
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))

    bag = out / "bag"
    events = []   # (log time ns, connection key, message, type)
    for i in range(int(DURATION_S * POSE_RATE_HZ) + 1):
        t = i / POSE_RATE_HZ
        ns = stamp_ns(t)
        events.append((ns, "pose", T["geometry_msgs/msg/PoseStamped"](header=header(ns, "world"),
                                                                       pose=geometry_pose(head_pose(t)))))
    for i in range(int(DURATION_S * TARGETS_RATE_HZ) + 1):
        ns = stamp_ns(i / TARGETS_RATE_HZ)
        tfs = [T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, "world"), child_frame_id="target/" + name,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
            for name, p in (("cup", CUP), ("box", BOX))]
        events.append((ns, "targets", T["tf2_msgs/msg/TFMessage"](transforms=tfs)))
    truth_images = []
    for i in range(int(DURATION_S * IMAGE_RATE_HZ) + 1):
        t = i / IMAGE_RATE_HZ
        ns = stamp_ns(t)
        cam = camera_pose(t)
        px = project(cam, CUP)
        truth_images.append({"stamp_ns": ns, "t_s": t, "camera_pose": cam.tolist(),
                             "cup_px": None if px is None else px.tolist()})
        img = render(px)
        # log times a little after the stamps, as a recorder receives them
        events.append((ns + 3_000_000, "image", T["sensor_msgs/msg/Image"](
            header=header(ns, CAMERA_FRAME), height=HEIGHT, width=WIDTH, encoding="rgb8", is_bigendian=0,
            step=WIDTH * 3, data=img.reshape(-1))))
        if i % 5 == 0:
            events.append((ns + 1_000_000, "info", T["sensor_msgs/msg/CameraInfo"](
                header=header(ns, CAMERA_FRAME), height=HEIGHT, width=WIDTH, distortion_model="plumb_bob",
                d=np.zeros(5), k=K.reshape(-1), r=np.eye(3).reshape(-1),
                p=np.hstack([K, np.zeros((3, 1))]).reshape(-1), binning_x=0, binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                          do_rectify=False))))
        if with_tracks:
            visible = px is not None and i % TRACK_HIDDEN_EVERY != 0
            xy = px if px is not None else np.array([-1.0, -1.0])
            events.append((ns + 20_000_000, "track", T["head_msgs/msg/TrackedPoint"](
                header=header(ns, CAMERA_FRAME), x=float(xy[0]), y=float(xy[1]), visible=visible,
                confidence=np.float32(0.9), query_id=1)))
    topics = {"pose": ("/localization/head_pose", "geometry_msgs/msg/PoseStamped"),
              "targets": ("/sim/ground_truth/targets", "tf2_msgs/msg/TFMessage"),
              "image": ("/nav_camera/image_raw", "sensor_msgs/msg/Image"),
              "info": ("/nav_camera/camera_info", "sensor_msgs/msg/CameraInfo"),
              "track": ("/point_tracker/track", "head_msgs/msg/TrackedPoint")}
    events.sort(key=lambda e: e[0])
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {k: w.add_connection(topic, ty, typestore=ts) for k, (topic, ty) in topics.items()
                 if with_tracks or k != "track"}
        for ns, key, msg in events:
            w.write(conns[key], ns, ts.serialize_cdr(msg, topics[key][1]))
    write_urdf(out / "robot.urdf")
    truth = {"images": truth_images, "cup_world": CUP.tolist(), "box_world": BOX.tolist(),
             "t_head_camera": T_HEAD_CAMERA.tolist(), "k": K.tolist(), "width": WIDTH, "height": HEIGHT,
             "stand_s": STAND_S, "walk_s": WALK_S, "track_hidden_every": TRACK_HIDDEN_EVERY}
    (out / "truth.json").write_text(json.dumps(truth))
    return bag


def expected_samples(truth, clip_start_s, clip_end_s, horizon, step_s, goal="target"):
    """Per image in the clip whose horizon fits: status and, for kept ones, goal pixel and relative futures."""
    out = []
    for i, im in enumerate(truth["images"]):
        t = im["t_s"]
        if t < clip_start_s - 1e-9 or t + horizon * step_s > clip_end_s + 1e-9:
            continue
        entry = {"frame": i, "t_s": t}
        px = im["cup_px"]
        if goal == "track" and (px is None or i % truth["track_hidden_every"] == 0):
            entry["status"] = "track_not_visible"
        elif px is None:
            entry["status"] = "behind_camera"
        elif not inside(np.array(px)):
            entry["status"] = "outside_image"
        else:
            entry["status"] = "ok"
            entry["goal_px"] = px
            prev = camera_pose(t)
            future = []
            for k in range(1, horizon + 1):
                cur = camera_pose(t + k * step_s)
                rel = np.linalg.inv(prev) @ cur
                future.append(rel.tolist())
                prev = cur
            entry["future"] = future
        out.append(entry)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--no-tracks", action="store_true")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    print(write_bag(a.out, with_tracks=not a.no_tracks))


if __name__ == "__main__":
    main()
