#!/usr/bin/env python3
"""The 24-trial delivery benchmark: the paper's Table 1 in the simulator.

Runs every trial of ``tests/sim/scenarios`` (or those chosen) with ``delivery.run_trial`` — a fresh graph per trial,
so nothing a trial leaves behind (obstacle memory, a latched DAMPING) helps or hurts the next — and prints, per room
and furniture layout ("scene"), successes, misses and collisions, then time to reach, final hand error and the
failure reasons; writes ``bench.json`` and ``bench.png`` (the table and a top-down plot of every path) into ``--out``.

Usage (in a private network namespace)::

    PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python tests/e2e/bench_delivery.py \
        [--rooms lab kitchen] [--trials NAME ...] [--out out/bench]

Honest by construction: success, miss and collision are judged from the simulator's ground truth (delivery.py),
never from the arbiter's own result, which is reported beside it.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from delivery import PHYSICS_LAUNCH_ARGS, REPO_ROOT, run_trial, scenarios  # noqa: E402

PAPER_REAL_ROBOT = "17/24 (71%)"


def table(results) -> str:
    rows = ["| room | scene | trials | successes | misses | collisions | falls | errors |",
            "|---|---|---|---|---|---|---|---|"]
    groups = {}
    for r in results:
        groups.setdefault((r.room, r.layout), []).append(r)
    for (room, layout), rs in sorted(groups.items()):
        rows.append(f"| {room} | {layout} | {len(rs)} | {sum(r.outcome == 'success' for r in rs)} | "
                    f"{sum(r.outcome == 'miss' for r in rs)} | {sum(r.outcome == 'collision' for r in rs)} | "
                    f"{sum(r.outcome == 'fall' for r in rs)} | {sum(r.outcome == 'error' for r in rs)} |")
    n = len(results)
    ok = sum(r.success for r in results)
    rows.append(f"| **all** | | {n} | **{ok}** ({100 * ok / max(n, 1):.0f}%) | "
                f"{sum(r.outcome == 'miss' for r in results)} | {sum(r.outcome == 'collision' for r in results)} | "
                f"{sum(r.outcome == 'fall' for r in results)} | {sum(r.outcome == 'error' for r in results)} |")
    return "\n".join(rows)


def details(results) -> str:
    rows = ["| trial | outcome | time to reach (s) | final hand error (m) | reason |", "|---|---|---|---|---|"]
    for r in results:
        rows.append(f"| {r.scenario} | {r.outcome} | {r.time_to_reach_s if r.time_to_reach_s is not None else '—'} | "
                    f"{r.final_hand_error_m if r.final_hand_error_m is not None else '—'} | {r.reason} |")
    tracked = [r for r in results if r.tracking_error_m is not None]
    if tracked:
        rows.append(f"\nthree-point tracking error (head and hands, wbc/targets against the ground truth, mean over each "
                    f"trial, then over {len(tracked)} trials): {statistics.mean(r.tracking_error_m for r in tracked):.3f} m, "
                    f"{statistics.mean(r.tracking_error_rad for r in tracked):.3f} rad (the paper's WBC in MuJoCo sim2sim: "
                    f"0.153 m, 0.326 rad)")
    reached = [r.time_to_reach_s for r in results if r.time_to_reach_s is not None]
    errors = [r.final_hand_error_m for r in results if r.success and r.final_hand_error_m is not None]
    if reached:
        rows.append(f"\ntime to reach: median {statistics.median(reached):.1f} s, max {max(reached):.1f} s "
                    f"(sim time, {len(reached)} trials)")
    if errors:
        rows.append(f"final hand error of the successes: median {statistics.median(errors):.3f} m, "
                    f"max {max(errors):.3f} m")
    return "\n".join(rows)


def figure(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    from headsim import model as sim_model

    n = len(results)
    cols = min(6, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.4 * rows + 0.4), dpi=100, squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, r in zip(axes.flat, results):
        trial = scenarios.load(r.scenario)
        room = sim_model.load_room(trial.room)
        sx, sy = room.size_m
        ax.add_patch(Polygon([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]],
                             fill=False, lw=1.5, ec="0.2"))
        for item in room.layout(trial.layout)["furniture"]:
            f = sim_model.parse_furniture(item)
            ax.add_patch(Polygon(f.corners_xy, fc=sim_model.FURNITURE_RGBA[f.kind][:3], ec="0.3", lw=0.5))
        target = next(t for t in sim_model.layout_targets(room, trial.layout) if t.name == trial.target)
        ax.add_patch(Circle(target.pos[:2], target.radius_m + trial.success_radius_m, fc="gold", ec="k", lw=0.8))
        if r.path_xy:
            xy = list(zip(*r.path_xy))
            ax.plot(xy[0], xy[1], "-", color="#c8289f", lw=1.2)
        ax.plot(trial.start_pose.x, trial.start_pose.y, "o", color="#0057c8", ms=3)
        colour = {"success": "green", "miss": "darkorange", "collision": "red"}.get(r.outcome, "gray")
        ax.set_title(f"{r.scenario}\n{r.outcome}", fontsize=6, color=colour)
        ax.set_xlim(-sx / 2 - 0.1, sx / 2 + 0.1)
        ax.set_ylim(-sy / 2 - 0.1, sy / 2 + 0.1)
        ax.set_aspect("equal")
    ok = sum(r.success for r in results)
    fig.suptitle(f"HEAD delivery in simulation: {ok}/{n} successes "
                 f"(paper's real robot: {PAPER_REAL_ROBOT})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rooms", nargs="*", default=["lab", "kitchen"])
    parser.add_argument("--trials", nargs="*", help="trial names (default: every trial of the rooms)")
    parser.add_argument("--scenario-dir", type=Path,
                        help="run the trial files of this directory instead of the 24 (held-out trials: "
                             "tests/sim/scripts/make_scenarios.py --salt WORD --out DIR)")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "out" / "bench")
    parser.add_argument("--launch", type=Path, default=REPO_ROOT / "launch_configs" / "sim.yaml")
    parser.add_argument("--media", action="store_true", help="also record a bag, video and plot per trial")
    parser.add_argument("--physics", action="store_true",
                        help="MuJoCo physics with the walking policy (" + " ".join(PHYSICS_LAUNCH_ARGS) + ")")
    parser.add_argument("launch_args", nargs="*", help="extra name:=value arguments for the launch file")
    args = parser.parse_args(argv)
    if args.physics:
        args.launch_args = PHYSICS_LAUNCH_ARGS + list(args.launch_args)
    if args.scenario_dir:
        files = sorted(args.scenario_dir.glob("*.yaml"))
        if not files:
            parser.error(f"no trial files (*.yaml) in {args.scenario_dir}")
        picked = [f for f in files if scenarios.load(str(f)).room in args.rooms
                  and (not args.trials or f.stem in args.trials)]
        names = [str(f) for f in picked]
    else:
        names = args.trials or [n for n in scenarios.names() if scenarios.load(n).room in args.rooms]
        unknown = [n for n in names if n not in scenarios.names()]
        if unknown:
            parser.error(f"unknown trials {unknown}")
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    started = time.monotonic()
    for i, name in enumerate(names):
        print(f"[bench] trial {i + 1}/{len(names)}: {name}", flush=True)
        r = run_trial(name, args.out / Path(name).stem, args.launch, args.launch_args, record_bag=args.media,
                      video=args.media, plot=args.media, quiet=False)
        results.append(r)
        print(f"[bench]   {r.outcome} {r.reason}", flush=True)
    wall = time.monotonic() - started
    text = (f"# HEAD delivery benchmark ({len(results)} trials, {args.launch.name}, {wall / 60:.1f} min wall)\n\n"
            f"{table(results)}\n\n{details(results)}\n")
    print("\n" + text)
    (args.out / "bench.md").write_text(text)
    (args.out / "bench.json").write_text(json.dumps({
        "launch": str(args.launch), "launch_args": args.launch_args, "wall_s": round(wall, 1),
        "successes": sum(r.success for r in results), "trials": len(results),
        "results": [asdict(r) for r in results]}, indent=2) + "\n")
    figure(results, args.out / "bench.png")
    print(f"[bench] wrote {args.out / 'bench.md'}, bench.json, bench.png")
    return 0 if all(r.outcome != "error" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
