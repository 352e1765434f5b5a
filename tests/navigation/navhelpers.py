"""Shared helpers of the navigation tests: the head frames read from the URDF (independently of the
Rust code), rotations, and the synthetic model module."""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
URDF = REPO / "urdf" / "g1_29dof.urdf"


# REP-103: optical z = body x, optical x = -body y, optical y = -body z (columns: optical axes in the body).
OPTICAL_IN_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def joint_origin(name: str) -> np.ndarray:
    """xyz of a fixed joint of the URDF (the head frames have no rotation but the optical ones)."""
    for joint in ET.parse(URDF).getroot().iter("joint"):
        if joint.get("name") == name:
            return np.array([float(v) for v in joint.find("origin").get("xyz").split()])
    raise KeyError(name)


def nav_camera_in_head() -> np.ndarray:
    return joint_origin("nav_camera_link_joint")


def head_track_in_head() -> np.ndarray:
    # head_track and head_link both hang from torso_link.
    return joint_origin("head_track_joint") - joint_origin("head_joint")


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_xyzw_of(r: np.ndarray) -> list:
    """Quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
        w = (r[k, j] - r[j, k]) / s
        x, y, z = q
    return [x, y, z, w]


def rotation_of(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def gram_schmidt(row) -> tuple:
    """A contract row -> (R, t), the consumer's orthonormalisation."""
    row = np.asarray(row, dtype=np.float64)
    a1, a2 = row[3:6], row[6:9]
    c1 = a1 / np.linalg.norm(a1)
    c2 = a2 - c1 * (c1 @ a2)
    c2 /= np.linalg.norm(c2)
    return np.column_stack([c1, c2, np.cross(c1, c2)]), row[:3]


def compose(rows) -> list:
    """C_k = D_1 ... D_k from the identity: list of (R, t)."""
    r, t, out = np.eye(3), np.zeros(3), []
    for row in rows:
        dr, dt = gram_schmidt(row)
        t = t + r @ dt
        r = r @ dr
        out.append((r.copy(), t.copy()))
    return out


def resize_bilinear(img: np.ndarray, out_w: int, out_h: int) -> np.ndarray:
    """OpenCV INTER_LINEAR in floating point (half-pixel centres, edge clamped); OpenCV's 8-bit path
    rounds to 8 bits and uses 11-bit weights, so it differs by up to one grey level per pixel."""
    h, w = img.shape[:2]

    def taps(n_out, n_in):
        x = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
        x0 = np.floor(x)
        frac = x - x0
        x0 = x0.astype(int)
        frac[x0 < 0] = 0.0
        x0 = np.clip(x0, 0, n_in - 1)
        x1 = np.clip(x0 + 1, 0, n_in - 1)
        frac[x0 >= n_in - 1] = 0.0
        return x0, x1, frac

    y0, y1, fy = taps(out_h, h)
    x0, x1, fx = taps(out_w, w)
    f = img.astype(np.float64)
    rows = f[y0] * (1 - fy)[:, None, None] + f[y1] * fy[:, None, None]
    return rows[:, x0] * (1 - fx)[None, :, None] + rows[:, x1] * fx[None, :, None]


MEAN = np.array([0.485, 0.456, 0.406])
STD = np.array([0.229, 0.224, 0.225])


def preprocess(rgb: np.ndarray) -> np.ndarray:
    """The contract's `image` tensor from an HxWx3 uint8 RGB image (float reference)."""
    small = resize_bilinear(rgb, 224, 168) / 255.0
    return ((small - MEAN) / STD).transpose(2, 0, 1)[None].astype(np.float32)
