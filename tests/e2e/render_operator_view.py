#!/usr/bin/env python3
"""Renders the operator view of a recorded HEAD run into a PNG: the project's stand-in for the rviz2 and Foxglove
layouts of launch_configs/views/ where neither viewer can run.

    .venv/bin/python tests/e2e/render_operator_view.py out/delivery/bag -o out/delivery/operator_view.png
    .venv/bin/python tests/e2e/render_operator_view.py BAG -o view.png --at 12.5     # 12.5 s after the start
    .venv/bin/python tests/e2e/render_operator_view.py BAG -o view.png --at -1       # 1 s before the end

Without --at it shows the last moment of the NAVIGATING phase (goal, plan and targets all in view), or the end
of the bag when it has no arbiter/status. Prints a JSON summary of what it found. Exit 2 on a bad argument or a
bag it cannot read, with one line saying why.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (HERE.parent, HERE.parent / "sim", HERE):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from operator_view import BagError, load, render  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder (MCAP or sqlite3), e.g. out/delivery/bag")
    parser.add_argument("-o", "--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--at", type=float, default=None,
                        help="seconds from the bag's start (negative: from its end)")
    parser.add_argument("--dpi", type=int, default=100)
    args = parser.parse_args(argv)
    try:
        snap = load(args.bag, args.at)
    except (BagError, OSError, ValueError, KeyError) as exc:
        print(f"error: {args.bag}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # rosbags' own reader errors
        if type(exc).__module__.startswith("rosbags"):
            print(f"error: {args.bag}: {exc}", file=sys.stderr)
            return 2
        raise
    render(snap, args.out, dpi=args.dpi)
    print(json.dumps({"png": str(args.out), **snap.summary()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
