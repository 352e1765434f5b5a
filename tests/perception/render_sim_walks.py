#!/usr/bin/env python3
"""Renders navigation-camera sequences along robot walks in the simulator's scenes, with exact point-track
ground truth, for `tracking_bench --sim-dir DIR`.

The G1 (kinematic mode, standing pose) walks from its trial start towards the target at 0.5 m/s with a
walking-like head motion (vertical bob and lateral sway at the step frequency, slow yaw oscillation),
rendered at 30 Hz by the nav camera (640x480, fx = fy from the model). Query points: random pixels of
frame 0 with a rendered depth; each is back-projected to the world and projected into every later frame
through the camera's true pose. A point is visible when it lies in the image, in front of the camera,
and the rendered depth there agrees with its own depth (so furniture and the robot's own hands occlude).

Two query sets per walk: `truth.json` with uniformly random pixels (as TAP-Vid samples them; in these flat-shaded
scenes many land on untextured walls, which no appearance-based tracker can follow) and `truth_textured.json`
with pixels whose 15x15 neighbourhood has a grey-level standard deviation of at least 8 (what an operator clicks:
objects, edges, furniture).
Writes DIR/<trial>/NNNN.png and DIR/<trial>/truth[_textured].json:
  {"name": ..., "fx": ..., "points": [[[x, y, visible], ... per frame], ... per point]}
Usage: MUJOCO_GL=egl .venv/bin/python tests/perception/render_sim_walks.py [--out DIR] [--frames N]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sim"))

from PIL import Image  # noqa: E402

from headsim import render as R  # noqa: E402
from headsim import scenario as S  # noqa: E402
from headsim.sim import Simulator, yaw_to_quat_wxyz  # noqa: E402

TRIALS = ["lab_l1_table_mid", "kitchen_l2_counter_front", "lab_l3_shelf_high", "kitchen_l3_island_mid"]
FPS = 30.0
WALK_SPEED_M_S = 0.5
STEP_HZ = 1.8
BOB_M = 0.015
SWAY_M = 0.02
YAW_AMPLITUDE_RAD = 0.12
POINTS = 10
MARGIN_PX = 24
# Depth agreement for "not occluded": 3 cm + 2 % of the distance (rendering depth precision is millimetres).
DEPTH_TOL_M = 0.03
DEPTH_TOL_REL = 0.02
STOP_SHORT_M = 1.0
TEXTURE_WINDOW_PX = 7  # half-size
MIN_TEXTURE_STD = 8.0


def walk(sim: Simulator, frames: int):
    """Yields (frame index) after setting the pelvis pose of each frame."""
    start = sim.scenario.start_pose
    targets = sim.target_positions()
    goal = np.asarray(targets[sim.scenario.target])[:2]
    origin = np.array([start.x, start.y])
    heading = math.atan2(*(goal - origin)[::-1])
    distance = max(0.0, float(np.linalg.norm(goal - origin)) - STOP_SHORT_M)
    z0 = sim.data.qpos[2]
    for k in range(frames):
        t = k / FPS
        s = min(WALK_SPEED_M_S * t, distance)
        phase = 2 * math.pi * STEP_HZ * t
        forward = np.array([math.cos(heading), math.sin(heading)])
        left = np.array([-forward[1], forward[0]])
        xy = origin + forward * s + left * SWAY_M * math.sin(phase / 2)
        z = z0 + BOB_M * math.sin(phase)
        yaw = heading + YAW_AMPLITUDE_RAD * math.sin(2 * math.pi * 0.4 * t)
        sim.set_base_pose(np.array([xy[0], xy[1], z]), yaw_to_quat_wxyz(yaw))
        sim.step()
        yield k


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    for name in TRIALS:
        trial = S.load(name)
        sim = Simulator(trial, mode="kinematic")
        renderer = R.Renderer(sim.model)
        cam = R.CameraSpec("nav_camera", "nav_camera_optical_frame", 640, 480, depth=True)
        fx, fy, cx, cy = R.intrinsics(sim.model, cam)
        out = args.out / name
        out.mkdir(parents=True, exist_ok=True)
        sets = {"truth.json": None, "truth_textured.json": None}
        truths = {}
        for k in walk(sim, args.frames):
            rgb, depth = renderer.render(sim.data, cam)
            Image.fromarray(rgb).save(out / f"{k:04d}.png")
            pos, rot = R.optical_pose(sim.model, sim.data, cam)
            if k == 0:
                gray = rgb.astype(float).mean(axis=2)
                for key in sets:
                    pts = []
                    for _ in range(20000):
                        if len(pts) == POINTS:
                            break
                        u = int(rng.integers(MARGIN_PX, 640 - MARGIN_PX))
                        v = int(rng.integers(MARGIN_PX, 480 - MARGIN_PX))
                        z = float(depth[v, u])
                        if not np.isfinite(z) or z <= 0.1:
                            continue
                        w = TEXTURE_WINDOW_PX
                        if key == "truth_textured.json" and gray[v - w:v + w + 1, u - w:u + w + 1].std() < MIN_TEXTURE_STD:
                            continue
                        p_cam = np.array([(u - cx) / fx * z, (v - cy) / fy * z, z])
                        pts.append(pos + rot @ p_cam)
                    sets[key] = pts
                    truths[key] = [[] for _ in pts]
            for key, world_points in sets.items():
                for i, x_w in enumerate(world_points):
                    p = rot.T @ (x_w - pos)
                    if p[2] <= 0.05:
                        truths[key][i].append([None, None, False])
                        continue
                    u, v = fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy
                    visible = False
                    if 0 <= u <= 639 and 0 <= v <= 479:
                        d = float(depth[int(round(v)), int(round(u))])
                        visible = bool(np.isfinite(d) and abs(d - p[2]) < DEPTH_TOL_M + DEPTH_TOL_REL * p[2])
                    truths[key][i].append([float(u), float(v), visible])
        renderer.close()
        for key, truth in truths.items():
            (out / key).write_text(json.dumps({"name": name, "fx": fx, "points": truth}))
            vis = np.mean([[f[2] for f in pt] for pt in truth])
            print(f"{name} {key}: {args.frames} frames, {len(truth)} points, {100 * vis:.0f}% visible")
    return 0


if __name__ == "__main__":
    sys.exit(main())
