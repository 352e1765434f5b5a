#!/usr/bin/env python3
"""Benchmark: control-path latency, a target on `wbc/targets` to the first `rt/lowcmd` that reflects it.

DESIGN.md ("What the graph must hold"): within one controller tick + 1 ms (p99). The graph is the real one
below the high level: whole_body_controller (backend ik) → joint_command → g1_bridge (armed, ACTIVE) →
rt/lowcmd, with a harness peer playing the G1 (rt/lowstate at 200 Hz, following the commands; FakeG1 of
tests/bridge, imported) and the kinematic simulator's part (a reader on sim/base_pose_command, which the ik
backend requires, and localization/head_pose at 100 Hz).

Why ik and not onnx: the learned policy's goal holds the targets pushed 3, 7, ... ticks ago (fact sheet §2),
so by design a new target reaches the policy's output three ticks later; the ik tracker acts on it in the
next tick, which is what the budget is about (the transport and compute of the path).

Marker: the head target alternates between two heights (MARKER_DZ_M apart). Each sample waits until the
command has settled (consecutive LowCmds within SETTLED_RAD), publishes the other target, and takes the first
LowCmd whose body positions differ from the last one before the publish by more than CHANGED_RAD.
Latency = that LowCmd's DDS source timestamp (the bridge's write, system clock) − the target's source timestamp
(its DDS write here, read back by a reader of our own): the graph's own latency, without this Python peer's receive delay, which on a
loaded machine reaches hundreds of ms (GIL, 200 Hz LowCmd deserialisation); that view is printed too. The
joint_command in between (source timestamp and header stamp = start of the tick) splits the path.

Run in a private network namespace (release builds; HEAD_BIN_DIR may point at them):
  . .venv/head.env && PYTHONPATH=tests .venv/bin/python -m harness.netns -- \\
      .venv/bin/python tests/wbc/bench_control_path.py [--samples 200]
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "bridge"))
sys.path.insert(0, str(HERE))

from harness import dds as dds_mod, procs as procs_mod  # noqa: E402
from test_g1_bridge import FakeG1, arm  # noqa: E402
from test_whole_body_controller import targets  # noqa: E402

RATE_HZ = 30.0
BUDGET_EXTRA_S = 1e-3
#: Head height difference between the two alternating targets: a crouch the ik tracker answers at once.
MARKER_DZ_M = 0.05
#: A LowCmd reflects the new target when a body joint moved this much from the command before it.
CHANGED_RAD = 1e-3
#: The command has settled when no body joint moves more than this between the LowCmds of the settle window.
SETTLED_RAD = 1e-4
SETTLE_WINDOW_S = 0.15
SETTLE_TIMEOUT_S = 3.0
#: How long after a publish the reflecting LowCmd is looked for (many ticks); a sample with none counts as
#: slower than this in the percentiles.
LOOK_S = 0.5
#: How long to wait for this process's receive backlog before a sample is analysed.
CATCH_UP_S = 3.0
#: FakeG1 copies its kept messages every cycle: keep few (a sample needs well under a second of them).
ROBOT_KEEP = 600
#: Watchdogs wide enough for the Python peer's pauses on a loaded machine (a damped bridge ends the run).
BRIDGE_PARAMS = ["ramp_s:=0.5", "command_timeout_s:=1.0", "lowstate_timeout_s:=1.0"]
#: The fake robot's LowState rate: its CRC is pure Python (~ms each), 200 Hz would starve this process.
ROBOT_STATE_HZ = 50.0


class HeadPose:
    """localization/head_pose at 100 Hz (the head link standing where the wbc tests put it)."""

    def __init__(self, client):
        self.pub = client.publisher("localization/head_pose", "geometry_msgs/msg/PoseStamped", "sensor")
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2)

    def _run(self):
        while not self._stop.is_set():
            self.pub.publish({"header": {"frame_id": "world"},
                              "pose": {"position": {"x": 0.0, "y": 0.0, "z": 1.193}, "orientation": {"w": 1.0}}})
            time.sleep(0.01)


def realtime(proc, priority: int) -> None:
    """SCHED_FIFO at `priority` for every thread of `proc`, as a deployment runs the control path."""
    subprocess.run(["chrt", "-a", "-f", "-p", str(priority), str(proc.pid)], check=True)


def marker_target(high: bool):
    t = targets(0.0)
    if not high:
        t["head"]["position"]["z"] -= MARKER_DZ_M
    return t


def body_q(cmd):
    return [c.q for c in cmd.motor_cmd[:29]]


def max_diff(a, b) -> float:
    return max(abs(x - y) for x, y in zip(a, b))


def settled(received, now: float) -> bool:
    window = [r for r in received if r.received_at >= now - SETTLE_WINDOW_S]
    if len(window) < 5:
        return False
    first = body_q(window[0].message)
    return all(max_diff(first, body_q(r.message)) <= SETTLED_RAD for r in window[1:])


def source_s(received) -> float:
    """The sample's DDS source timestamp (writer's system clock), s."""
    return received.message.sample_info.source_timestamp * 1e-9


def percentile(v, p):
    s = sorted(v)
    return s[min(len(s) - 1, int(round((len(s) - 1) * p)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--blend-s", type=float, default=0.0,
                    help="whole_body_controller's target_blend_s (default 0: the step goes straight in; with a blend "
                         "the first tick after a target moves only a fraction of the way, a deliberate smoothing)")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="run both nodes SCHED_FIFO at this priority (chrt; 0: normal scheduling)")
    args = ap.parse_args()
    domain = procs_mod.next_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_LOCALHOST_ONLY"] = "1"
    client = dds_mod.Client(domain)
    group = procs_mod.ProcessGroup(domain)
    states = client.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    base = client.subscribe("sim/base_pose_command", "geometry_msgs/msg/PoseStamped", "reliable", keep=10)
    wbc_cmds = client.subscribe("joint_command", "head_msgs/msg/JointCommand", "reliable", keep=ROBOT_KEEP)
    tpub = client.publisher("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable")
    # Our own targets, read back: their source timestamp is when the DDS write happened (the publish call
    # itself may wait for this loaded Python process).
    echo = client.subscribe("wbc/targets", "head_msgs/msg/HandEyeTargets", "reliable", keep=10)
    diag = client.subscribe("wbc/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable", keep=5)
    total, wbc_part, to_tick, seen_here, unsettled, missed = [], [], [], [], 0, 0
    breakdown = []  # (total, tick start, joint_command written) per sample, for the slowest
    wbc_values = {}
    try:
        with FakeG1(client, rate_hz=ROBOT_STATE_HZ) as robot, HeadPose(client):
            robot.cmds.keep = ROBOT_KEEP
            bridge_args = [a for p in BRIDGE_PARAMS for a in ("-p", p)]
            bridge = group.node("g1_bridge", ros_args=bridge_args)
            bridge.wait_for_output("PASSIVE", timeout=30)
            wbc = group.node("whole_body_controller", ros_args=["-p", "backend:=ik", "-p", f"rate_hz:={RATE_HZ}",
                                                          "-p", "target_timeout_s:=60",
                                                          "-p", f"target_blend_s:={args.blend_s}"])
            wbc_cmds.wait_for(timeout=60)
            base.wait_for(timeout=10)
            deadline = time.monotonic() + 20
            while not arm(client).success:
                if time.monotonic() > deadline:
                    raise SystemExit("g1_bridge did not arm")
                time.sleep(0.2)
            states.wait_for(lambda m: m.data.startswith("ACTIVE"), timeout=10)
            if args.rt_priority:
                realtime(bridge, args.rt_priority)
                realtime(wbc, args.rt_priority)
            active_from = states.count
            high = True
            tpub.wait_for_subscribers(1, timeout=10)
            tpub.publish(marker_target(high))
            time.sleep(2.0)
            for _ in range(args.samples):
                left = [m.data for m in states.messages[active_from - states.count:]] if states.count > active_from else []
                if any(not d.startswith("ACTIVE") for d in left):
                    print(f"g1_bridge left ACTIVE ({left[-1]}): sampling stopped")
                    break
                deadline = time.monotonic() + SETTLE_TIMEOUT_S
                while not settled(robot.cmds.received, time.monotonic()):
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.02)
                before = robot.cmds.received
                if not settled(before, time.monotonic()):
                    unsettled += 1
                high = not high
                t_pub, t_pub_wall = time.monotonic(), time.time()
                n_echo = echo.count
                tpub.publish(marker_target(high))
                time.sleep(LOOK_S)
                # This process may receive with a delay: wait until the LowCmds written up to LOOK_S after the
                # publish are here.
                catch_up = time.monotonic() + CATCH_UP_S
                while time.monotonic() < catch_up and not (
                        robot.cmds.received and source_s(robot.cmds.received[-1]) > t_pub_wall + LOOK_S):
                    time.sleep(0.02)
                try:
                    written = echo.wait_for(start=n_echo, timeout=CATCH_UP_S)
                    t_pub_wall = written.sample_info.source_timestamp * 1e-9
                except TimeoutError:
                    pass  # keep the time of the publish call
                ref = body_q(before[-1].message)

                def first_change(sub, q_of):
                    after = sorted((r for r in sub.received if source_s(r) > t_pub_wall), key=source_s)
                    return next((r for r in after if max_diff(ref, q_of(r.message)) > CHANGED_RAD), None)

                lowcmd = first_change(robot.cmds, body_q)
                cmd = first_change(wbc_cmds, lambda m: list(m.position))
                if lowcmd is None:
                    missed += 1
                    total.append(math.inf)
                    continue
                total.append(source_s(lowcmd) - t_pub_wall)
                seen_here.append(lowcmd.received_at - t_pub)
                if cmd is not None:
                    wbc_part.append(source_s(cmd) - t_pub_wall)
                    # The command's stamp is the controller's clock at the start of the tick that made it.
                    stamp = cmd.message.header.stamp
                    to_tick.append(stamp.sec + 1e-9 * stamp.nanosec - t_pub_wall)
                breakdown.append((total[-1], to_tick[-1] if cmd is not None else math.nan,
                                  wbc_part[-1] if cmd is not None else math.nan))
        wbc_values = {kv.key: kv.value for st in diag.messages[-1].status for kv in st.values} if diag.messages else {}
    finally:
        group.stop_all()
        client.close()
    period_s = 1.0 / RATE_HZ
    budget_s = period_s + BUDGET_EXTRA_S
    sched = f"SCHED_FIFO {args.rt_priority}" if args.rt_priority else "normal scheduling"
    print(f"control path wbc/targets -> rt/lowcmd: whole_body_controller (ik, {RATE_HZ:.0f} Hz, target_blend_s "
          f"{args.blend_s}) + g1_bridge (ACTIVE), {sched}, load {os.getloadavg()[0]:.1f},"
          f" {len(total)} samples ({unsettled} not fully settled before the publish, {missed} with no change seen)")
    if not total:
        raise SystemExit("no sample")
    p50, p99, worst = percentile(total, 0.5), percentile(total, 0.99), max(total)

    def ms(v):
        return f"{1e3 * v:7.2f} ms" if math.isfinite(v) else f">{1e3 * LOOK_S:.0f} ms"

    print(f"  target -> first reflecting LowCmd written  p50 {ms(p50)}  p99 {ms(p99)}  max {ms(worst)}")
    if wbc_part:
        print(f"  target -> its joint_command written      p50 {ms(percentile(wbc_part, 0.5))}  "
              f"p99 {ms(percentile(wbc_part, 0.99))}")
        print(f"  target -> start of the tick              p50 {ms(percentile(to_tick, 0.5))}  "
              f"p99 {ms(percentile(to_tick, 0.99))}  (joint_command stamp; the wait for the tick)")
        after_tick = [a - b for a, b, _ in breakdown if math.isfinite(a) and math.isfinite(b)]
        print(f"  start of the tick -> LowCmd written      p50 {ms(percentile(after_tick, 0.5))}  "
              f"p99 {ms(percentile(after_tick, 0.99))}  (compute + joint_command + bridge)")
    if wbc_values:
        print(f"  whole_body_controller's own figures (last 600 ticks): compute p50 {wbc_values.get('compute_p50_ms')} ms"
              f" p99 {wbc_values.get('compute_p99_ms')} ms, tick lateness p99 {wbc_values.get('lateness_p99_ms')} ms")
    if seen_here:
        print(f"  (as received by this Python peer: p50 {ms(percentile(seen_here, 0.5))}  "
              f"p99 {ms(percentile(seen_here, 0.99))})")
    slowest = sorted(breakdown, reverse=True)[:5]
    print("  slowest samples (LowCmd / tick start / joint_command, ms): "
          + ", ".join(f"{1e3 * a:.1f}/{1e3 * b:.1f}/{1e3 * c:.1f}" for a, b, c in slowest))
    print(f"  budget: one tick ({1e3 * period_s:.2f} ms) + 1 ms = {1e3 * budget_s:.2f} ms; "
          f"p99 / budget = {p99 / budget_s:.2f} ({'met' if p99 <= budget_s else 'NOT met'})")
    print(f"  (a uniformly random publish phase alone gives p50 ~{1e3 * period_s / 2:.1f} ms, p99 ~{1e3 * 0.99 * period_s:.1f} ms)")


if __name__ == "__main__":
    main()
