#!/usr/bin/env python3
"""(Re)writes the 24 trial files tests/sim/scenarios/*.yaml: every (room, layout, target) with a seeded start pose.

For each trial a generator seeded from the trial's name draws start poses (distance to the target in the room's
`start_distance_m`, any bearing, heading towards the target ± 20°) until one is clear of walls and furniture and
the target is fully visible in the first navigation image (unoccluded silhouette, away from the image border).
Deterministic: running it again writes the same files. Usage: MUJOCO_GL=egl python tests/sim/scripts/make_scenarios.py

Held-out trials (the same rooms, layouts and targets from start poses nobody tuned on): `--salt WORD --out DIR`
draws each trial's start from a generator seeded with its name and WORD, and writes them to DIR; the benchmark
runs them with `bench_delivery.py --scenario-dir DIR`.
"""
from __future__ import annotations

import argparse
import math
import sys
import zlib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from headsim import model as M  # noqa: E402
from headsim import render as R  # noqa: E402
from headsim import scenario as S  # noqa: E402
from headsim.sim import Simulator  # noqa: E402
from headsim.views import target_view  # noqa: E402

ROOMS = ("lab", "kitchen")
WALL_CLEARANCE_M = 0.45
FURNITURE_CLEARANCE_M = 0.40
HEADING_JITTER_DEG = 20.0
IMAGE_MARGIN_PX = 40
MIN_VISIBLE_FRACTION = 0.97
MAX_ATTEMPTS = 400


def clear(scene: M.BuiltScene, xy: np.ndarray) -> bool:
    half = np.asarray(scene.room.size_m) / 2 - WALL_CLEARANCE_M
    if np.any(np.abs(xy) > half):
        return False
    return all(M.footprint_distance(f, xy) >= FURNITURE_CLEARANCE_M for f in scene.furniture)


def find_start(sim: Simulator, renderer: R.Renderer, name: str, target: M.Target,
               salt: str = "") -> tuple[int, S.StartPose]:
    seed = zlib.crc32((name + salt).encode())
    rng = np.random.default_rng(seed)
    lo, hi = sim.scene.room.start_distance_m
    for _ in range(MAX_ATTEMPTS):
        dist, bearing = rng.uniform(lo, hi), rng.uniform(-math.pi, math.pi)
        xy = target.pos[:2] + dist * np.array([math.cos(bearing), math.sin(bearing)])
        if not clear(sim.scene, xy):
            continue
        heading = math.atan2(*(target.pos[:2] - xy)[::-1]) + math.radians(rng.uniform(-1, 1) * HEADING_JITTER_DEG)
        start = S.StartPose(float(xy[0]), float(xy[1]), math.degrees(heading))
        sim.scenario = S.Scenario(name, sim.scenario.room, sim.scenario.layout, target.name, seed, start)
        sim.reset()
        view = target_view(sim, renderer, R.NAV_CAMERA, target.name)
        if (view.in_image(R.NAV_CAMERA, IMAGE_MARGIN_PX) and view.pixels >= MIN_VISIBLE_FRACTION * view.expected_pixels
                and view.error_px < 0.6):
            return seed, start
    raise RuntimeError(f"{name}: no clear start pose with the target in view after {MAX_ATTEMPTS} draws")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--salt", default="", help="held-out trials: mixed into every trial's seed")
    parser.add_argument("--out", type=Path, default=S.SCENARIO_DIR, help="where the trial files go")
    parser.add_argument("--rooms", nargs="*", default=list(ROOMS))
    args = parser.parse_args(argv)
    if args.salt and args.out.resolve() == S.SCENARIO_DIR.resolve():
        parser.error("held-out trials (--salt) go to a directory of their own (--out), not over the 24")
    args.out.mkdir(parents=True, exist_ok=True)
    written = 0
    for room_name in args.rooms:
        room = M.load_room(room_name)
        for k, layout in enumerate(sorted(room.layouts), start=1):
            sim = Simulator(S.for_layout(room_name, layout), mode="kinematic")
            renderer = R.Renderer(sim.model)
            for target in sim.scene.targets:
                name = f"{room_name}_l{k}_{target.name}"
                seed, start = find_start(sim, renderer, name, target, args.salt)
                trial = S.Scenario(name, room_name, layout, target.name, seed, start)
                (args.out / f"{name}.yaml").write_text(trial.to_yaml())
                written += 1
                print(f"{name}: start ({start.x:.2f}, {start.y:.2f}) yaw {start.yaw_deg:.1f}°")
            renderer.close()
    print(f"wrote {written} scenarios to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
