#!/usr/bin/env python3
"""Simulator speed: simulated seconds per wall second and render time per frame of each camera.

Runs the DDS node in this process (inside a private network namespace; it re-executes itself in one when needed)
for --sim-s simulated seconds: kinematic mode with both cameras at 10 Hz, lowstate at 500 Hz, ground truth at
30 Hz (the pipeline's configuration, goal ≥ 1.0 s/s), then physics mode without cameras for reference, and physics
with both cameras at 10 Hz (the `--physics` delivery).
Nothing subscribes, so the figures are the simulator's own cost. Usage:
  python tests/sim/scripts/bench_speed.py [--sim-s 5] [--scenario NAME]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

SIM = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(SIM), str(SIM.parent)]

from harness import netns  # noqa: E402


def timed(fn, bucket: list):
    def wrapper(*a, **kw):
        t = time.perf_counter()
        out = fn(*a, **kw)
        bucket.append(time.perf_counter() - t)
        return out
    return wrapper


def run(mode: str, sim_s: float, scenario: str, cameras_hz: float) -> dict:
    from headsim import render as R
    from headsim.node import SimNode, parse_params

    params = parse_params(["--mode", mode, "--scenario", scenario, "--duration-s", str(sim_s),
                           "--nav-camera-rate-hz", str(cameras_hz), "--reach-camera-rate-hz", str(cameras_hz),
                           "--domain-id", str(100 + os.getpid() % 100)])
    node = SimNode(params)
    render_s = {R.NAV_CAMERA.name: [], R.REACH_CAMERA.name: []}
    publish_s = {"nav": [], "reach": []}
    if node.renderer is not None:  # None when both cameras are off
        original_render = node.renderer.render

        def render(data, cam):
            t = time.perf_counter()
            out = original_render(data, cam)
            render_s[cam.name].append(time.perf_counter() - t)
            return out

        node.renderer.render = render
    node.publish_nav_camera = timed(node.publish_nav_camera, publish_s["nav"])
    node.publish_reach_camera = timed(node.publish_reach_camera, publish_s["reach"])
    t0, c0, s0 = time.perf_counter(), time.process_time(), node.sim.sim_time_s
    node.run()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    simulated = node.sim.sim_time_s - s0
    node.close()
    return {"mode": mode, "sim_s": simulated, "wall_s": wall, "ratio": simulated / wall, "cpu_per_sim_s": cpu / simulated,
            "render_ms": {k: 1e3 * sum(v) / len(v) for k, v in render_s.items() if v},
            "frames": {k: len(v) for k, v in render_s.items()},
            "publish_ms": {k: 1e3 * sum(v) / len(v) for k, v in publish_s.items() if v}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-s", type=float, default=5.0)
    parser.add_argument("--scenario", default="kitchen_l1_counter_back")
    args = parser.parse_args()
    if not netns.inside():
        os.execvp("unshare", netns.wrap([sys.executable, *sys.argv]))
    os.environ.setdefault("MUJOCO_GL", "egl")
    import logging
    logging.basicConfig(level=logging.WARNING)
    load = os.getloadavg()[0]
    kin = run("kinematic", args.sim_s, args.scenario, 10.0)
    phys = run("physics", args.sim_s, args.scenario, 0.0)
    phys_cameras = run("physics", args.sim_s, args.scenario, 10.0)
    print(f"headsim speed ({args.scenario}, {os.cpu_count()} CPUs, load average {load:.1f} at start, "
          f"MUJOCO_GL={os.environ['MUJOCO_GL']})")
    print(f"  kinematic, both cameras at 10 Hz, lowstate 500 Hz: {kin['ratio']:.2f} simulated s per wall s "
          f"({kin['sim_s']:.1f} s in {kin['wall_s']:.1f} s; goal >= 1.0: {'met' if kin['ratio'] >= 1.0 else 'NOT met'})")
    print(f"  process CPU time (all threads, llvmpipe's included): {kin['cpu_per_sim_s']:.2f} s per simulated s "
          "(a load-independent figure: the wall-clock ratio above depends on what else runs on the 2 cores)")
    for name, ms in kin["render_ms"].items():
        print(f"  render {name}: {ms:.1f} ms per frame ({kin['frames'][name]} frames"
              f"{', colour + depth in one pass' if name == 'reach_camera' else ''})")
    for name, ms in kin["publish_ms"].items():
        print(f"  {name} camera render + CDR + publish: {ms:.1f} ms per frame")
    print(f"  physics, no cameras, lowstate 500 Hz: {phys['ratio']:.2f} simulated s per wall s "
          f"(CPU {phys['cpu_per_sim_s']:.2f} s per simulated s)")
    print(f"  physics, both cameras at 10 Hz, lowstate 500 Hz (the --physics delivery): {phys_cameras['ratio']:.2f} "
          f"simulated s per wall s (CPU {phys_cameras['cpu_per_sim_s']:.2f} s per simulated s; goal >= 1.0: "
          f"{'met' if phys_cameras['ratio'] >= 1.0 else 'NOT met: the nodes follow /clock'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
