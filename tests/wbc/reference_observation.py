#!/usr/bin/env python3
"""Independent reference of the policy observation (fact sheet §2.3-2.4), on MuJoCo's own kinematics.

Reads a JSON list of ticks {imu_wxyz, gyro, q, dq, head_pos, head_quat_xyzw, targets: 3x7 (pos, quat xyzw)}
and prints a JSON list of {state: 6x231, valid_frames, goal: 134}. Loads the reference MJCF of the
original deployment (g1_29dof_rev_1_0.xml, whose tracking "sites" are massless bodies) with its meshes
stripped: meshes do not change kinematics.
Usage: reference_observation.py MJCF < ticks.json
"""
import json
import sys
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

BODIES = ["pelvis"] + [f"left_{n}_link" for n in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")] \
    + [f"right_{n}_link" for n in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")] \
    + ["waist_yaw_link", "waist_roll_link", "torso_link", "head_track_site"] \
    + [f"left_{n}_link" for n in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")] \
    + ["left_hand_track_site"] \
    + [f"right_{n}_link" for n in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")] \
    + ["right_hand_track_site"]
H, S, K = 5, 4, 6


def load_model(path):
    root = ET.parse(path).getroot()
    for parent in root.iter():
        for child in list(parent):
            if child.tag == "mesh" or (child.tag == "geom" and child.get("type") == "mesh"):
                parent.remove(child)
    for compiler in root.iter("compiler"):
        compiler.attrib.pop("meshdir", None)
    return mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))


def qmul(a, b):  # xyzw Hamilton product, normalised, w >= 0
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    q = np.array([aw * bx + ax * bw + ay * bz - az * by,
                  aw * by - ax * bz + ay * bw + az * bx,
                  aw * bz + ax * by - ay * bx + az * bw,
                  aw * bw - ax * bx - ay * by - az * bz])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotate(q, v):  # xyzw
    x, y, z, w = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return r @ v


def heading(q):
    x = rotate(q, np.array([1.0, 0, 0]))
    return np.arctan2(x[1], x[0])


def yaw_quat(angle):
    return np.array([0, 0, np.sin(angle / 2), np.cos(angle / 2)])


def tilt(imu_wxyz):
    w, x, y, z = imu_wxyz
    g = np.array([2 * (w * y - z * x), -2 * (z * y + w * x), 1 - 2 * (w * w + z * z)])
    g /= np.linalg.norm(g)
    a = np.array([-g[1], g[0], 0.0])
    if np.linalg.norm(a) < 1e-6:
        return np.array([0, 0, 0, 1.0]) if g[2] < 0 else np.array([1.0, 0, 0, 0])
    a /= np.linalg.norm(a)
    th = np.arccos(np.clip(-g[2], -1, 1))
    return np.array([*(a * np.sin(th / 2)), np.cos(th / 2)])


def main():
    model = load_model(sys.argv[1])
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in BODIES]
    assert min(ids) >= 0, "a body is missing"
    ticks = json.load(sys.stdin)
    frames, queue, out = [], [], []
    for n, t in enumerate(ticks):
        qt = tilt(t["imu_wxyz"])
        data.qpos[:] = 0
        data.qpos[3:7] = [qt[3], qt[0], qt[1], qt[2]]
        data.qpos[7:36] = t["q"]
        mujoco.mj_kinematics(model, data)
        pos = [data.xpos[i].copy() for i in ids]
        quat = [np.array([*data.xquat[i][1:], data.xquat[i][0]]) for i in ids]
        h = heading(quat[0])
        inv = yaw_quat(-h)
        feat = []
        for p, q in zip(pos, quat):
            feat += list(rotate(inv, p - pos[0])) + list(qmul(inv, q))
        frames.append(feat)
        targets = np.array(t["targets"], dtype=np.float64)
        queue = [targets] * (H * S) if not queue else queue[1:] + [targets]
        L = min(n + 1, K)
        window = np.zeros((K, 231))
        window[:L] = np.array(frames[-L:])
        hq = np.array(t["head_quat_xyzw"])
        hp = np.array(t["head_pos"]) + rotate(hq, np.array([0, 0, 0.444]))
        inv_h = yaw_quat(-heading(hq))
        ps, qs = [], []
        for i in range(H):
            for j in range(3):
                p = rotate(inv_h, queue[i * S][j, :3] - hp)
                if np.linalg.norm(p) > 5.0:
                    p *= 5.0 / np.linalg.norm(p)
                ps += list(p)
                qs += list(qmul(inv_h, queue[i * S][j, 3:7]))
        goal = ps + qs + list(0.05 * np.array(t["dq"]))
        out.append({"state": window.tolist(), "valid_frames": L, "goal": goal})
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
