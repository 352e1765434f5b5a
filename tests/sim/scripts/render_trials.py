#!/usr/bin/env python3
"""Writes, for each of the 24 trials, its first navigation image and a top-down plan as PNGs.

Usage: MUJOCO_GL=egl python tests/sim/scripts/render_trials.py [--out DIR] [--only NAME ...]
Default DIR: <repo>/out/sim_trials. Files: <trial>_nav.png (640×480, what nav_camera/image_raw shows at the start),
<trial>_reach.png (the reach camera's colour image), <trial>_top.png (plan with start pose and target).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from PIL import Image  # noqa: E402

from headsim import render as R  # noqa: E402
from headsim import scenario as S  # noqa: E402
from headsim import topdown  # noqa: E402
from headsim.model import REPO_ROOT  # noqa: E402
from headsim.sim import Simulator  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "out" / "sim_trials")
    parser.add_argument("--only", nargs="*", help="trial names (default: all)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    trials = [S.load(n) for n in (args.only or S.names())]
    sim, renderer, loaded = None, None, None
    for trial in trials:
        if (trial.room, trial.layout) != loaded:  # rebuild only when the furniture changes
            if renderer:
                renderer.close()
            sim = Simulator(trial, mode="kinematic")
            renderer = R.Renderer(sim.model)
            loaded = (trial.room, trial.layout)
        else:
            sim.scenario = trial
            sim.reset()
        rgb, _ = renderer.render(sim.data, R.NAV_CAMERA)
        Image.fromarray(rgb).save(args.out / f"{trial.name}_nav.png")
        rgb, _ = renderer.render(sim.data, R.REACH_CAMERA)
        Image.fromarray(rgb).save(args.out / f"{trial.name}_reach.png")
        sp = trial.start_pose
        plan = topdown.draw(sim.scene, (sp.x, sp.y, sp.yaw_rad), trial.target, title=trial.name)
        plan.save(args.out / f"{trial.name}_top.png")
        print(f"{trial.name}: {args.out / trial.name}_{{nav,reach,top}}.png")
    if renderer:
        renderer.close()
    print(f"wrote {3 * len(trials)} PNGs to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
