#!/usr/bin/env python3
"""Benchmark: lateness of the whole_body_controller's 30 Hz loop with the full-size onnx policy.

Starts the node (release build) with a seeded policy of the paper's architecture and a harness peer
publishing the robot state at 100 Hz, lets it run for DURATION_S (default 60 s), then prints the loop's
lateness (p50, p99, max; goal p99 < 1 ms) and compute time per tick from `wbc/diagnostics`.

Run in a private network namespace:
  . .venv/head.env && PYTHONPATH=tests .venv/bin/python -m harness.netns -- .venv/bin/python tests/wbc/bench_loop_jitter.py [DURATION_S] [RT_PRIORITY]

RT_PRIORITY (default 0: normal scheduling) runs the node SCHED_FIFO at that priority (chrt), as a deployment
runs its control loop; on a loaded machine the two differ by orders of magnitude.
"""
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from harness import dds as dds_mod, procs as procs_mod  # noqa: E402
from test_whole_body_controller import RobotState, targets  # noqa: E402


def main() -> None:
    duration_s = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    rt_priority = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    domain = procs_mod.next_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_LOCALHOST_ONLY"] = "1"
    tmp = Path(tempfile.mkdtemp())
    subprocess.run([sys.executable, str(HERE / "export_policy.py"), str(tmp / "p.onnx"), "--normalizer",
                    str(tmp / "n.yaml")], check=True)
    client = dds_mod.Client(domain)
    group = procs_mod.ProcessGroup(domain)
    diag = client.subscribe("wbc/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    tpub = client.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable")
    try:
        with RobotState(client):
            proc = group.node("whole_body_controller", ros_args=["-p", "backend:=onnx", "-p",
                                                                 f"model_path:={tmp / 'p.onnx'}",
                                                                 "-p", f"normalizer_path:={tmp / 'n.yaml'}"])
            diag.wait_for(timeout=60)
            if rt_priority:
                subprocess.run(["chrt", "-a", "-f", "-p", str(rt_priority), str(proc.pid)], check=True)
            t0 = time.monotonic()
            while time.monotonic() - t0 < duration_s:
                tpub.publish(targets(0.1 * ((time.monotonic() - t0) % 2.0)))
                time.sleep(0.1)
            last = diag.messages[-1]
    finally:
        group.stop_all()
        client.close()
    values = {kv.key: kv.value for s in last.status for kv in s.values}
    sched = f"SCHED_FIFO {rt_priority}" if rt_priority else "normal scheduling"
    print(f"whole_body_controller, onnx backend, full-size policy, 30 Hz, {duration_s:.0f} s, {sched}, "
          f"load {os.getloadavg()[0]:.1f} (last {values.get('ticks')} ticks, window of the last 600)")
    for k in ["lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "compute_p50_ms", "compute_p99_ms"]:
        print(f"  {k:18s} {values.get(k)}")
    print("  goal: lateness p99 < 1 ms")


if __name__ == "__main__":
    main()
