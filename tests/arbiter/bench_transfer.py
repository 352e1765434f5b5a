#!/usr/bin/env python3
"""Goal-transfer accuracy benchmark on simulator renderings with known ground truth.

For each trial of tests/sim/scenarios, the robot (kinematic simulator, standing pose) is put in front of
its target, facing it, at horizontal head-target distances from 0.35 m to 1.0 m, turned by 0 or ±8°; a pose counts when the
target is fully visible in both the navigation and the reach camera (segmentation). Both cameras are
rendered; the true pixels are the target centre projected through each camera's camera_info and true
pose. The pairs (PNG + pairs.json) go to out/arbiter_pairs/, then the Rust bench
(`arbiter_transfer_bench`, built from nodes/arbiter) transfers every nav pixel into the reach image with
each matcher (ORB and SIFT features + RANSAC homography; depth_ray: the nav pixel's ray searched in
the reach depth image) and prints the pixel-error table and run times.

Usage: MUJOCO_GL=egl .venv/bin/python tests/arbiter/bench_transfer.py [--out DIR] [--per-trial N]
       [--matchers orb,sift] [--bench PATH]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "sim"))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from headsim import constants as C  # noqa: E402
from headsim import render as R  # noqa: E402
from headsim import scenario as S  # noqa: E402
from headsim.sim import Simulator, yaw_to_quat_wxyz  # noqa: E402
from headsim.views import target_view  # noqa: E402

DISTANCES_M = [0.35, 0.45, 0.55, 0.65, 0.8, 1.0, 1.2, 1.4]
YAW_OFFSETS_DEG = [8.0, -8.0, 0.0]
MIN_VISIBLE_FRACTION = 0.9
MARGIN_PX = 30


def head_xy(sim) -> np.ndarray:
    pos, _ = sim.site_pose("head_link")
    return pos[:2]


def place(sim, target_xy, distance_m, yaw_offset_deg):
    """Pelvis pose with the head `distance_m` (horizontally) from the target on the line from the start
    pose, the body turned `yaw_offset_deg` away from facing it."""
    start = sim.data.qpos[0:2].copy()
    d = target_xy - start
    approach = math.atan2(d[1], d[0])
    towards = np.array([math.cos(approach), math.sin(approach)])
    yaw = approach + math.radians(yaw_offset_deg)
    # The head sits a few cm from the pelvis: correct for it after a first placement.
    pelvis = target_xy - distance_m * towards
    for _ in range(2):
        sim.set_base_pose(np.array([pelvis[0], pelvis[1], C.STANDING_PELVIS_HEIGHT_M]), yaw_to_quat_wxyz(yaw))
        sim.step()
        pelvis = pelvis + (target_xy - distance_m * towards) - head_xy(sim)
    sim.set_base_pose(np.array([pelvis[0], pelvis[1], C.STANDING_PELVIS_HEIGHT_M]), yaw_to_quat_wxyz(yaw))
    sim.step()


def visible(sim, renderer, cam, target):
    v = target_view(sim, renderer, cam, target)
    ok = v.pixels >= MIN_VISIBLE_FRACTION * v.expected_pixels and v.in_image(cam, MARGIN_PX)
    return ok, v


def render_pairs(out: Path, per_trial: int) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    pairs = []
    sim, renderer, loaded = None, None, None
    for trial in (S.load(n) for n in S.names()):
        if (trial.room, trial.layout) != loaded:
            if renderer:
                renderer.close()
            sim = Simulator(trial, mode="kinematic")
            renderer = R.Renderer(sim.model)
            loaded = (trial.room, trial.layout)
        else:
            sim.scenario = trial
            sim.reset()
        target_xy = sim.target_positions()[trial.target][:2]
        found = 0
        for distance in DISTANCES_M:
            for yaw_offset in YAW_OFFSETS_DEG:
                if found >= per_trial:
                    break
                sim.reset()
                place(sim, target_xy, distance, yaw_offset)
                ok_nav, nav_view = visible(sim, renderer, R.NAV_CAMERA, trial.target)
                ok_reach, reach_view = visible(sim, renderer, R.REACH_CAMERA, trial.target)
                if not (ok_nav and ok_reach):
                    continue
                name = f"{trial.name}_d{distance:.2f}_y{yaw_offset:+.0f}"
                nav_rgb, _ = renderer.render(sim.data, R.NAV_CAMERA)
                reach_rgb, reach_depth = renderer.render(sim.data, R.REACH_CAMERA)
                Image.fromarray(nav_rgb).save(out / f"{name}_nav.png")
                Image.fromarray(reach_rgb).save(out / f"{name}_reach.png")
                np.asarray(reach_depth, dtype="<f4").tofile(out / f"{name}_reach_depth.f32")
                # The true nav optical frame in the reach optical frame (the node takes it from urdf/).
                np_, nr = R.optical_pose(sim.model, sim.data, R.NAV_CAMERA)
                rp, rr = R.optical_pose(sim.model, sim.data, R.REACH_CAMERA)
                nav_in_reach = np.eye(4)
                nav_in_reach[:3, :3] = rr.T @ nr
                nav_in_reach[:3, 3] = rr.T @ (np_ - rp)
                pairs.append({"name": name, "nav": f"{name}_nav.png", "reach": f"{name}_reach.png",
                              "nav_px": [float(x) for x in nav_view.projected],
                              "reach_px": [float(x) for x in reach_view.projected],
                              "distance_m": distance, "yaw_offset_deg": yaw_offset,
                              "reach_depth": f"{name}_reach_depth.f32",
                              "nav_k": list(R.intrinsics(sim.model, R.NAV_CAMERA)),
                              "reach_k": list(R.intrinsics(sim.model, R.REACH_CAMERA)),
                              "nav_in_reach": nav_in_reach.tolist()})
                found += 1
        print(f"{trial.name}: {found} pairs", file=sys.stderr)
    if renderer:
        renderer.close()
    (out / "pairs.json").write_text(json.dumps(pairs, indent=1))
    return pairs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "arbiter_pairs")
    parser.add_argument("--per-trial", type=int, default=3)
    parser.add_argument("--matchers", default="orb,sift,depth_ray")
    parser.add_argument("--bench", type=Path, default=None, help="arbiter_transfer_bench executable")
    parser.add_argument("--reuse", action="store_true", help="use the pairs already in --out")
    args = parser.parse_args(argv)
    if not (args.reuse and (args.out / "pairs.json").is_file()):
        pairs = render_pairs(args.out, args.per_trial)
        print(f"rendered {len(pairs)} pairs to {args.out}", file=sys.stderr)
    bench = args.bench
    if bench is None:
        from harness.procs import find_executable
        bench = find_executable("arbiter_transfer_bench")
        if bench is None:
            print("arbiter_transfer_bench not built: cargo build --release -p arbiter", file=sys.stderr)
            return 1
    return subprocess.call([str(bench), "--pairs", str(args.out / "pairs.json"), "--matchers", args.matchers])


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.exit(main())
