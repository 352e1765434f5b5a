"""Synthetic Aria recording with exactly known camera poses, points and gaze, plus its ground truth.

Writes, in the layout `aria-data aria` reads:
  calibration.json              device calibration (camera-rgb, factory 2880 px) plus "T_Device_CPF"
  mps/closed_loop_trajectory.csv  1 kHz device poses (published columns)
  mps/semidense_points.csv.gz   points on the room walls and the target, a few low-confidence decoys
  mps/general_eye_gaze.csv      gaze at the target (old `yaw_rads_cpf` or newer left/right form)
  frames/frames.csv, frames/*.png  RGB frames (rendered fisheye views of a textured room)
  clips.yaml                    the manual clip marks
  truth.json                    per sample: goal pixel in the augmented view and the future trajectory

The truth is computed here, independently of the Rust code, from the analytic poses.
Run: python synthetic_recording.py OUT_DIR [--frames-size 704] [--gaze-format old|new]
"""
import argparse
import gzip
import json
from pathlib import Path

import numpy as np

from aria_helpers import RGB_QUAT_WXYZ, RGB_TRANSLATION, binned_params, factory_params, write_device_calibration

FRAME_RATE_HZ = 20          # exact 50 ms steps, so frame times fall on trajectory samples
TRAJECTORY_RATE_HZ = 1000   # MPS closed-loop rate
GAZE_RATE_HZ = 10
DURATION_S = 5.0
ROOM_M = np.array([8.0, 6.0, 3.0])
TARGET_WORLD = np.array([6.2, 3.4, 0.9])   # the object the person walks to and looks at
# Central pupil frame in the device frame: a little behind and below the RGB camera, level.
T_DEVICE_CPF_TRANSLATION = np.array([-0.005, -0.015, -0.01])
CLIPS = [("walk_a", 0.0, 3.0), ("walk_b", 2.0, 4.9)]


# ---------------------------------------------------------------------------------------------- geometry
def quat_to_matrix(w, x, y, z):
    """Rotation of a quaternion, normalised first (as the readers do with Aria's rounded quaternions)."""
    w, x, y, z = np.array([w, x, y, z]) / np.linalg.norm([w, x, y, z])
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(r):
    """(w, x, y, z), w >= 0."""
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


T_DEVICE_CAMERA = pose(quat_to_matrix(RGB_QUAT_WXYZ[0], *RGB_QUAT_WXYZ[1]), np.array(RGB_TRANSLATION))
T_DEVICE_CPF = pose(np.eye(3), T_DEVICE_CPF_TRANSLATION)
# Upright camera (image turned 90 degrees clockwise, as Aria shows RGB) in the camera frame.
R_CAMERA_UPRIGHT = rot_z(np.pi / 2).T


def device_pose(t):
    """T_world_device at time t (s): a walk across the room with head bob, a yaw sweep and a nod.

    The device frame is oriented so the RGB camera looks roughly forward along the walking direction.
    """
    position = np.array([1.0 + 0.9 * t, 1.0 + 0.45 * t + 0.1 * np.sin(1.3 * t), 1.6 + 0.02 * np.sin(2 * np.pi * 1.8 * t)])
    heading = np.arctan2(0.45, 0.9) + 0.25 * np.sin(0.9 * t)
    nod = -0.25 + 0.15 * np.sin(1.7 * t)     # camera elevation, looking down ~15 degrees on average
    roll = 0.03 * np.sin(2.1 * t)
    # world-from-upright: columns are the upright camera axes (x right, y down, z forward) in world.
    forward = np.array([np.cos(heading) * np.cos(nod), np.sin(heading) * np.cos(nod), np.sin(nod)])
    right = np.array([np.sin(heading), -np.cos(heading), 0.0])
    down = np.cross(forward, right)
    r_world_upright = np.stack([right, down, forward], axis=1) @ rot_z(roll)
    r_world_camera = r_world_upright @ R_CAMERA_UPRIGHT.T
    t_world_camera = pose(r_world_camera, position)
    return t_world_camera @ np.linalg.inv(T_DEVICE_CAMERA)


# ---------------------------------------------------------------------------------------------- camera
class Fisheye624:
    """Independent numpy Fisheye624 (vectorised), for rendering and for the truth."""

    def __init__(self, params):
        p = np.asarray(params, dtype=float)
        self.f, self.cx, self.cy = p[0], p[1], p[2]
        self.k, self.p, self.s = p[3:9], p[9:11], p[11:15]

    def distort_tangential(self, x, y):
        r2 = x * x + y * y
        p0, p1 = self.p
        s0, s1, s2, s3 = self.s
        return (x + (2 * x * x + r2) * p0 + 2 * x * y * p1 + s0 * r2 + s1 * r2 * r2,
                y + (2 * y * y + r2) * p1 + 2 * x * y * p0 + s2 * r2 + s3 * r2 * r2)

    def project(self, pts):
        a, b = pts[..., 0] / pts[..., 2], pts[..., 1] / pts[..., 2]
        r = np.hypot(a, b)
        th = np.arctan(r)
        th_d = th * (1 + sum(k * th ** (2 * i + 2) for i, k in enumerate(self.k)))
        scale = np.where(r > 1e-12, th_d / np.maximum(r, 1e-300), 1.0)
        x, y = self.distort_tangential(a * scale, b * scale)
        return np.stack([self.f * x + self.cx, self.f * y + self.cy], axis=-1)

    def unproject(self, px):
        tx, ty = (px[..., 0] - self.cx) / self.f, (px[..., 1] - self.cy) / self.f
        x, y = tx.copy(), ty.copy()
        eps = 1e-7
        for _ in range(12):   # Newton with a numerical Jacobian (independent of the Rust analytic one)
            dx, dy = self.distort_tangential(x, y)
            ex, ey = tx - dx, ty - dy
            ax, ay = self.distort_tangential(x + eps, y)
            bx, by = self.distort_tangential(x, y + eps)
            j00, j10 = (ax - dx) / eps, (ay - dy) / eps
            j01, j11 = (bx - dx) / eps, (by - dy) / eps
            det = j00 * j11 - j01 * j10
            x, y = x + (j11 * ex - j01 * ey) / det, y + (-j10 * ex + j00 * ey) / det
        th_d = np.hypot(x, y)
        th = th_d.copy()
        for _ in range(12):
            val = th * (1 + sum(k * th ** (2 * i + 2) for i, k in enumerate(self.k)))
            der = 1 + sum((2 * i + 3) * k * th ** (2 * i + 2) for i, k in enumerate(self.k))
            th = th + (th_d - val) / der
        scale = np.where(th_d > 1e-12, np.tan(th) / np.maximum(th_d, 1e-300), 1.0)
        return np.stack([x * scale, y * scale, np.ones_like(x)], axis=-1)


def scaled_params(size):
    return binned_params(factory_params(), size)


# ---------------------------------------------------------------------------------------------- scene
def texture(points, normal_axis):
    """Smooth 'real-looking' albedo: low-frequency shading, tiles with soft grout, fine grain."""
    u, v = [points[..., i] for i in range(3) if i != normal_axis]
    base = 0.55 + 0.2 * np.sin(0.7 * u + 0.3 * normal_axis) * np.cos(0.5 * v)
    tiles = 0.12 * np.tanh(6 * np.sin(np.pi * u / 0.5)) * np.tanh(6 * np.sin(np.pi * v / 0.5))
    grain = 0.04 * np.sin(23 * u + 7 * v) * np.sin(17 * v - 3 * u)
    colour = np.stack([base + tiles + grain, base * 0.9 + tiles, base * 0.75 + grain + 0.1 * normal_axis / 2], axis=-1)
    return np.clip(colour, 0, 1)


_RAY_CACHE = {}


def camera_rays(cam, size):
    """Per-pixel rays of the camera (computed once per camera and size: the model is fixed)."""
    key = (id(cam), size)
    if key not in _RAY_CACHE:
        v, u = np.mgrid[0:size, 0:size].astype(float)
        _RAY_CACHE[key] = cam.unproject(np.stack([u, v], axis=-1))
    return _RAY_CACHE[key]


def render(cam, t_world_camera, size):
    """Ray-casts the room (inside of a box) and the target (a 0.2 m cube) into a fisheye image."""
    rays = camera_rays(cam, size)
    dirs = rays @ t_world_camera[:3, :3].T
    origin = t_world_camera[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_far = np.where(dirs > 0, (ROOM_M - origin) / dirs, -origin / dirs)
    axis = np.argmin(t_far, axis=-1)
    t_hit = np.take_along_axis(t_far, axis[..., None], -1)[..., 0]
    hit = origin + dirs * t_hit[..., None]
    image = np.zeros((size, size, 3))
    for a in range(3):
        m = axis == a
        image[m] = texture(hit[m], a)
    # target cube
    lo, hi = TARGET_WORLD - 0.1, TARGET_WORLD + 0.1
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - origin) / dirs, (hi - origin) / dirs
    t_enter = np.max(np.minimum(t0, t1), axis=-1)
    t_exit = np.min(np.maximum(t0, t1), axis=-1)
    cube = (t_enter < t_exit) & (t_enter > 0) & (t_enter < t_hit)
    image[cube] = [0.85, 0.2, 0.15]
    image *= 0.8 + 0.2 * np.clip(rays[..., 2] / np.linalg.norm(rays, axis=-1), 0, 1)[..., None]  # vignetting
    return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)


def semidense_points(rng):
    pts = [rng.uniform([0, 0, 0], ROOM_M, (3000, 3))]
    for i in range(3000):
        axis, side = rng.integers(3), rng.integers(2)
        pts[0][i, axis] = ROOM_M[axis] * side
    cube = TARGET_WORLD + rng.uniform(-0.1, 0.1, (200, 3))
    cube[np.arange(200), rng.integers(3, size=200)] = TARGET_WORLD[rng.integers(3)] + 0.1 * rng.choice([-1, 1], 200)
    good = np.concatenate([pts[0], cube, TARGET_WORLD[None]])
    return good


# ---------------------------------------------------------------------------------------------- truth
def virtual_pose(t_world_device, robot_elevation_rad):
    t_world_camera = t_world_device @ T_DEVICE_CAMERA
    r_world_upright = t_world_camera[:3, :3] @ R_CAMERA_UPRIGHT
    theta = np.arcsin(np.clip(r_world_upright[2, 2], -1, 1))   # elevation of the optical axis (z up)
    r_virtual_upright = rot_x(robot_elevation_rad).T @ rot_x(theta)
    return pose(r_world_upright @ r_virtual_upright.T, t_world_camera[:3, 3])


def to_xyz_qxyzw(m):
    w, x, y, z = matrix_to_quat(m[:3, :3])
    return [*m[:3, 3], x, y, z, w]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames-size", type=int, default=704)
    ap.add_argument("--gaze-format", choices=["old", "new"], default="old")
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--future-step-s", type=float, default=0.1)
    ap.add_argument("--robot-elevation-deg", type=float, default=0.0)
    ap.add_argument("--robot-width", type=int, default=640)
    ap.add_argument("--robot-height", type=int, default=480)
    ap.add_argument("--robot-focal", type=float, default=320.0)
    ap.add_argument("--no-images", action="store_true")
    ap.add_argument("--image-stride", type=int, default=1, help="render only every n-th frame")
    a = ap.parse_args()
    out = a.out
    (out / "mps").mkdir(parents=True, exist_ok=True)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(3)

    write_device_calibration(out / "calibration.json")
    doc = json.loads((out / "calibration.json").read_text())
    doc["T_Device_CPF"] = {"Translation": list(T_DEVICE_CPF_TRANSLATION), "UnitQuaternion": [1.0, [0.0, 0.0, 0.0]]}
    (out / "calibration.json").write_text(json.dumps(doc))

    # trajectory, 1 kHz
    n = int(DURATION_S * TRAJECTORY_RATE_HZ) + 1
    rows = ["graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,tz_world_device,"
            "qx_world_device,qy_world_device,qz_world_device,qw_world_device,device_linear_velocity_x_device,"
            "device_linear_velocity_y_device,device_linear_velocity_z_device,angular_velocity_x_device,"
            "angular_velocity_y_device,angular_velocity_z_device,gravity_x_world,gravity_y_world,gravity_z_world,"
            "quality_score"]
    for i in range(n):
        t_us = i * 1_000_000 // TRAJECTORY_RATE_HZ
        m = device_pose(t_us * 1e-6)
        w, x, y, z = matrix_to_quat(m[:3, :3])
        rows.append(f"g0,{t_us},{t_us * 1000},{float(m[0, 3])!r},{float(m[1, 3])!r},{float(m[2, 3])!r},{float(x)!r},{float(y)!r},{float(z)!r},{float(w)!r},"
                    "0,0,0,0,0,0,0,0,-9.81,1")
    (out / "mps" / "closed_loop_trajectory.csv").write_text("\n".join(rows) + "\n")

    # semi-dense points, plus decoys with large uncertainty right on the final gaze ray
    good = semidense_points(rng)
    cpf_end = device_pose(CLIPS[0][2]) @ T_DEVICE_CPF
    decoys = cpf_end[:3, 3] + (TARGET_WORLD - cpf_end[:3, 3]) * np.array([[0.3], [0.6]])
    with gzip.open(out / "mps" / "semidense_points.csv.gz", "wt") as f:
        f.write("uid,graph_uid,px_world,py_world,pz_world,inv_dist_std,dist_std\n")
        for i, p in enumerate(good):
            f.write(f"{i},g0,{float(p[0])!r},{float(p[1])!r},{float(p[2])!r},0.0001,0.001\n")
        for j, p in enumerate(decoys):
            f.write(f"{len(good) + j},g0,{float(p[0])!r},{float(p[1])!r},{float(p[2])!r},0.05,0.2\n")

    # gaze at the target
    gaze_rows = []
    for i in range(int(DURATION_S * GAZE_RATE_HZ) + 1):
        t_us = i * 1_000_000 // GAZE_RATE_HZ
        cpf = device_pose(t_us * 1e-6) @ T_DEVICE_CPF
        d = cpf[:3, :3].T @ (TARGET_WORLD - cpf[:3, 3])
        yaw, pitch, depth = np.arctan(d[0] / d[2]), np.arctan(d[1] / d[2]), np.linalg.norm(d)
        if a.gaze_format == "old":
            gaze_rows.append(f"{t_us},{float(yaw)!r},{float(pitch)!r},{float(depth)!r},{float(yaw)!r},{float(pitch)!r},{float(yaw)!r},{float(pitch)!r}")
        else:
            gaze_rows.append(f"{t_us},{float(yaw)!r},{float(yaw)!r},{float(pitch)!r},{float(depth)!r},{float(yaw)!r},{float(yaw)!r},{float(pitch)!r},{float(yaw)!r},{float(yaw)!r},"
                             f"{float(pitch)!r},0.0315,0,0,-0.0315,0,0,synthetic")
    header = ("tracking_timestamp_us,yaw_rads_cpf,pitch_rads_cpf,depth_m,yaw_low_rads_cpf,pitch_low_rads_cpf,"
              "yaw_high_rads_cpf,pitch_high_rads_cpf" if a.gaze_format == "old" else
              "tracking_timestamp_us,left_yaw_rads_cpf,right_yaw_rads_cpf,pitch_rads_cpf,depth_m,left_yaw_low_rads_cpf,"
              "right_yaw_low_rads_cpf,pitch_low_rads_cpf,left_yaw_high_rads_cpf,right_yaw_high_rads_cpf,"
              "pitch_high_rads_cpf,tx_left_eye_cpf,ty_left_eye_cpf,tz_left_eye_cpf,tx_right_eye_cpf,"
              "ty_right_eye_cpf,tz_right_eye_cpf,session_uid")
    (out / "mps" / "general_eye_gaze.csv").write_text(header + "\n" + "\n".join(gaze_rows) + "\n")

    # frames
    cam = Fisheye624(scaled_params(a.frames_size))
    frame_rows = ["timestamp_ns,file"]
    frame_times_us = [i * 1_000_000 // FRAME_RATE_HZ for i in range(int(DURATION_S * FRAME_RATE_HZ) + 1)]
    for i, t_us in enumerate(frame_times_us):
        name = f"{i:06d}.png"
        frame_rows.append(f"{t_us * 1000},{name}")
        if (not a.no_images and i % a.image_stride == 0) or i == 0:   # with --no-images only frame 0 (the converter reads the frame size)
            from PIL import Image
            Image.fromarray(render(cam, device_pose(t_us * 1e-6) @ T_DEVICE_CAMERA, a.frames_size)).save(out / "frames" / name)
    (out / "frames" / "frames.csv").write_text("\n".join(frame_rows) + "\n")
    (out / "clips.yaml").write_text("clips:\n" + "".join(
        f"  - {{name: {name}, start_s: {s}, end_s: {e}}}\n" for name, s, e in CLIPS))

    # truth: for each clip, each frame whose future horizon lies inside the clip
    robot_elevation = np.deg2rad(a.robot_elevation_deg)
    k_r = np.array([[a.robot_focal, 0, (a.robot_width - 1) / 2], [0, a.robot_focal, (a.robot_height - 1) / 2], [0, 0, 1]])
    step_us = int(round(a.future_step_s * 1e6))
    truth = []
    for name, start_s, end_s in CLIPS:
        start_us, end_us = int(round(start_s * 1e6)), int(round(end_s * 1e6))
        for i, t_us in enumerate(frame_times_us):
            if t_us < start_us or t_us + a.horizon * step_us > end_us:
                continue
            current = virtual_pose(device_pose(t_us * 1e-6), robot_elevation)
            p = np.linalg.inv(current) @ np.append(TARGET_WORLD, 1.0)
            goal = None
            status = "behind_camera" if p[2] <= 0 else None
            if status is None:
                q = k_r @ p[:3]
                g = q[:2] / q[2]
                inside = -0.5 <= g[0] < a.robot_width - 0.5 and -0.5 <= g[1] < a.robot_height - 0.5
                status = "ok" if inside else "outside_image"
                goal = list(g)
            future, previous = [], current
            for k in range(1, a.horizon + 1):
                nxt = virtual_pose(device_pose((t_us + k * step_us) * 1e-6), robot_elevation)
                future.append(to_xyz_qxyzw(np.linalg.inv(previous) @ nxt))
                previous = nxt
            truth.append({"clip": name, "frame": i, "timestamp_ns": t_us * 1000, "status": status,
                          "goal_px": goal, "future": future})
    (out / "truth.json").write_text(json.dumps({"target_world": list(TARGET_WORLD), "samples": truth}, indent=1))


if __name__ == "__main__":
    main()
