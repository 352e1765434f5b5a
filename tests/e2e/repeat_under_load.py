"""Runs the end-to-end scenario tests again and again beside CPU hogs, and stops at the first failure.

The graph runs in lockstep (launch_configs/sim.yaml), so a loaded machine must give the same results, later: this
is the check that it does (issue #24: 20 of 20 runs in a row under load, no retry, no rule switched off).

    PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python tests/e2e/repeat_under_load.py \\
        --runs 20 --hogs 4

Each hog is a process spinning on one core at normal priority (what ``stress --cpu N`` does), started before the
first run and stopped after the last. Prints one line per run (outcome, wall time, load average) and a summary;
exits 1 at the first failing run, with its pytest output.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TESTS = REPO / "tests" / "e2e" / "test_delivery.py"


def spin() -> None:
    while True:
        pass


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs in a row (default 20)")
    ap.add_argument("--hogs", type=int, default=4, help="CPU-spinning processes beside the tests (default 4)")
    ap.add_argument("-k", default="", help="pytest -k expression: run only some of the scenario tests")
    args = ap.parse_args()
    if args.runs < 1 or args.hogs < 0:
        ap.error("--runs must be at least 1 and --hogs at least 0")
    hogs = [multiprocessing.Process(target=spin, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    argv = [sys.executable, "-m", "pytest", str(TESTS), "-q", "-p", "no:cacheprovider"]
    if args.k:
        argv += ["-k", args.k]
    walls = []
    try:
        for run in range(1, args.runs + 1):
            t0 = time.monotonic()
            r = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
            wall = time.monotonic() - t0
            walls.append(wall)
            summary = (r.stdout.strip().splitlines() or ["(no output)"])[-1]
            print(f"run {run}/{args.runs}: {'PASSED' if r.returncode == 0 else 'FAILED'} in {wall:.0f} s "
                  f"(load average {os.getloadavg()[0]:.1f}): {summary}", flush=True)
            if r.returncode != 0:
                print(r.stdout[-20000:], r.stderr[-5000:], sep="\n")
                print(f"{run - 1} of {args.runs} runs passed in a row before a failure, {args.hogs} hogs")
                return 1
    finally:
        for h in hogs:
            h.terminate()
    print(f"{args.runs} of {args.runs} runs passed in a row beside {args.hogs} CPU hogs; wall per run "
          f"median {sorted(walls)[len(walls) // 2]:.0f} s, max {max(walls):.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
