"""The peer on the other host of the link-cut tests (test_link_cut.py): a controller streaming joint_command at
50 Hz and/or an operator's estop heartbeat at 5 Hz, on the LAN (not localhost-only). It prints each
g1_bridge/state it receives ("state: ..."), so the test sees when the link carries the bridge's traffic again.

Run on the second host: python tests/bridge/workstation.py [--joint-command] [--estop-heartbeat]
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from harness.dds import Client  # noqa: E402

#: The commanded joint position and stiffness (the test checks the robot got them).
COMMAND_Q_RAD = 0.1
COMMAND_KP = 40.0
COMMAND_KD = 2.0
COMMAND_PERIOD_S = 0.02
ESTOP_PERIOD_S = 0.2
JOINT_COUNT = 29


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--joint-command", action="store_true", help="stream joint_command at 50 Hz")
    ap.add_argument("--estop-heartbeat", action="store_true", help="publish estop false at 5 Hz")
    ap.add_argument("--joint-names", default="", help="comma-separated joint names, in motor order")
    args = ap.parse_args()
    names = [n for n in args.joint_names.split(",") if n]
    if args.joint_command and len(names) != JOINT_COUNT:
        ap.error(f"--joint-names needs {JOINT_COUNT} names, got {len(names)}")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    client = Client(localhost_only=False)
    state = client.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=100)
    commands = client.publisher("joint_command", "head_msgs/msg/JointCommand", "reliable") if args.joint_command else None
    estop = client.publisher("estop", "std_msgs/msg/Bool", "latched") if args.estop_heartbeat else None
    print("workstation: publishing", flush=True)
    next_command = next_estop = time.monotonic()
    printed = 0
    while not stop.is_set():
        now = time.monotonic()
        if commands is not None and now >= next_command:
            commands.publish({"name": names, "position": [COMMAND_Q_RAD] * JOINT_COUNT, "velocity": [], "effort": [],
                              "kp": [COMMAND_KP] * JOINT_COUNT, "kd": [COMMAND_KD] * JOINT_COUNT})
            next_command += COMMAND_PERIOD_S
        if estop is not None and now >= next_estop:
            estop.publish({"data": False})
            next_estop += ESTOP_PERIOD_S
        while state.count > printed:
            printed = state.count
            print(f"state: {state.messages[-1].data}", flush=True)
        time.sleep(0.005)
    return 0


if __name__ == "__main__":
    sys.exit(main())
