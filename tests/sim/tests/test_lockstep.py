"""Lockstep (tests/sim/README.md, "Lockstep"): the barrier's rules on their own, then the simulator as a process
with a deliberately slow loop acknowledging over DDS: simulated time never runs past an unanswered deadline, the
start waits for the named nodes, and a loop that stops answering is counted as missed instead of freezing the world."""
from __future__ import annotations

import math
import sys
import threading
import time

import pytest

from harness.dds import Client
from harness.qos import QosProfile
from headsim import lockstep as L
from headsim.model import SIM_DIR
from headsim.node import Params

START_TIMEOUT_S = 60.0
TIMESTEP_S = 0.002
ACK_QOS = QosProfile("reliable", "transient_local", 100)


# ---------------------------------------------------------------- the rules


def test_a_periodic_loop_blocks_once_due_until_it_reports_the_next_deadline():
    b = L.Barrier()
    b.on_ack("/wbc:control", 0.0, 0.02, "", 0.0)
    assert b.blocking(0.018) == []
    assert b.blocking(0.02) == ["/wbc:control"]
    b.on_ack("/wbc:control", 0.02, 0.04, "", 0.0)
    assert b.blocking(0.02) == []


def test_a_deadline_lets_the_world_run_ahead_of_a_loop_by_that_much():
    b = L.Barrier()
    b.on_ack("/nav:plan", 0.0, 0.1, "", 0.05)
    assert b.blocking(0.148) == []
    assert b.blocking(0.15) == ["/nav:plan"]


def test_an_event_loop_blocks_only_on_samples_it_has_not_answered():
    b = L.Barrier()
    b.on_published("nav_camera/image_raw", 0.0)  # before the loop registered: not waited for
    b.on_ack("/point_tracker:images", 0.0, 0.0, "/nav_camera/image_raw", 0.0)
    assert b.blocking(0.05) == []
    b.on_published("nav_camera/image_raw", 0.1)
    b.on_published("reach_camera/color/image_raw", 0.1)  # nobody answers that topic
    assert b.blocking(0.1) == ["/point_tracker:images"]
    b.on_ack("/point_tracker:images", 0.1, 0.0, "nav_camera/image_raw", 0.0)
    assert b.blocking(0.1) == []
    assert b.published["nav_camera/image_raw"] == [], "answered stamps are forgotten"


def test_every_lowcmd_of_an_instant_is_waited_for_not_only_the_first():
    # g1_bridge sent two LowCmds at 4.240 s (its tick, then its answer to the controller's command): the
    # simulator, a receive loop of rt/lowcmd, steps only once it has read the second, which carries the command.
    b = L.Barrier()
    b.add_receive_loop("/headsim:in/lowcmd", "lowcmd")
    for index in (0, 1):
        b.on_published("lowcmd", 4.240, key=L.numbered_key(4.240, index))
    b.on_ack("/headsim:in/lowcmd", L.numbered_key(4.240, 0), 0.0, "lowcmd", 0.0)
    assert b.blocking(4.240) == ["/headsim:in/lowcmd"]
    b.on_ack("/headsim:in/lowcmd", L.numbered_key(4.240, 1), 0.0, "lowcmd", 0.0)
    assert b.blocking(4.240) == []
    # The next instant's first LowCmd is a new sample, not one already answered.
    b.on_published("lowcmd", 4.242, key=L.numbered_key(4.242, 0))
    assert b.blocking(4.242) == ["/headsim:in/lowcmd"]


def test_a_receive_loop_holds_the_step_until_it_has_taken_in_what_a_tick_published():
    # The arbiter's tick at 4.104 s published wbc/targets stamped 4.104 (its acknowledgement says so); the
    # controller's receive loop must have it before the world steps on, whichever acknowledgement comes first.
    b = L.Barrier()
    b.on_ack("/whole_body_controller:in/wbc/targets", 4.084, 0.0, "wbc/targets", 0.0)
    b.on_published("wbc/targets", 4.104)
    assert b.blocking(4.104, ("event",)) == ["/whole_body_controller:in/wbc/targets"]
    assert b.blocking(4.104, ("periodic",)) == []
    b.on_ack("/whole_body_controller:in/wbc/targets", 4.104, 0.0, "wbc/targets", 0.0)
    assert b.blocking(4.104) == []
    # Taken in before the producer's acknowledgement reached the simulator: nothing left to wait for.
    b.on_ack("/whole_body_controller:in/wbc/targets", 4.124, 0.0, "wbc/targets", 0.0)
    b.on_published("wbc/targets", 4.124)
    assert b.blocking(4.124) == []
    # A topic nobody receives in lockstep is not kept.
    b.on_published("navigation/plan", 4.124)
    assert "navigation/plan" not in b.published


def test_a_topic_without_stamps_is_answered_by_its_counter():
    b = L.Barrier()
    b.on_ack("/g1_bridge:lowstate", 0.0, 0.0, "lowstate", 0.0, answered_tick=1)
    b.on_published("lowstate", 0.002, tick=2)
    assert b.blocking(0.002, ("event",)) == ["/g1_bridge:lowstate"]
    b.on_ack("/g1_bridge:lowstate", 0.0, 0.0, "lowstate", 0.0, answered_tick=2)  # its clock may lag: the tick counts
    assert b.blocking(0.002, ("event",)) == []


def test_a_missed_loop_is_counted_and_dropped_until_it_answers_again():
    b = L.Barrier(expected_nodes=("whole_body_controller", "arbiter"))
    assert b.missing_nodes() == ["whole_body_controller", "arbiter"]
    b.on_ack("/whole_body_controller:control", 0.0, 0.02, "", 0.0)
    assert b.missing_nodes() == ["arbiter"]
    b.miss(b.blocking(0.02))
    assert b.misses == {"/whole_body_controller:control": 1}
    assert b.blocking(10.0) == []
    b.on_ack("/whole_body_controller:control", 10.0, 10.02, "", 0.0)
    assert b.blocking(10.02) == ["/whole_body_controller:control"]


def test_malformed_acknowledgements_are_counted_and_ignored():
    b = L.Barrier()
    b.on_ack("", 0.0, 1.0, "", 0.0)
    b.on_ack("/x:y", math.nan, 1.0, "", 0.0)
    b.on_ack("/x:y", 0.0, 1.0, "", -1.0)
    assert b.bad_acks == 3 and b.loops == {}


def test_lockstep_parameters_are_checked():
    with pytest.raises(ValueError, match="lockstep_timeout_s"):
        Params(lockstep=True, lockstep_timeout_s=0.0).validate()
    Params(lockstep_nodes="arbiter").validate()  # ignored when lockstep is off (a launch file passes it always)
    with pytest.raises(ValueError, match="lockstep_nodes"):
        Params(lockstep=True, lockstep_nodes="arbiter;rm -rf").validate()
    Params(lockstep=True, lockstep_nodes="g1_bridge, arbiter").validate()


# ---------------------------------------------------------------- the simulator over DDS


class SlowLoop:
    """A node's periodic loop as the runtime reports it, taking ``work_s`` of wall time per tick."""

    def __init__(self, client: Client, name: str, period_s: float, work_s: float):
        self.name, self.period_s, self.work_s = name, period_s, work_s
        self.acks = client.publisher("/lockstep/ack", "head_msgs/msg/LockstepAck", ACK_QOS)
        self.clock = client.subscribe("/clock", "rosgraph_msgs/msg/Clock", "sensor", keep=10)
        self.next_wake_s = period_s
        self.ticks = 0
        self.overrun = []  # (deadline, /clock seen past it before the tick was acknowledged)
        self.answering = threading.Event()
        self.answering.set()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def now(self) -> float:
        m = self.clock.messages
        return m[-1].clock.sec + m[-1].clock.nanosec * 1e-9 if m else 0.0

    def ack(self, done_at_s: float) -> None:
        def stamp(t):
            sec = math.floor(t + 1e-12)
            return {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}

        self.acks.publish({"loop_name": self.name, "done_at": stamp(done_at_s), "next_wake": stamp(self.next_wake_s),
                           "trigger_topic": "", "deadline_s": 0.0})

    def _run(self) -> None:
        self.ack(0.0)
        while not self.stop.is_set():
            if not self.answering.is_set() or self.now() < self.next_wake_s - 1e-9:
                time.sleep(0.001)
                continue
            deadline = self.next_wake_s
            time.sleep(self.work_s)  # the tick's work; the world must wait
            seen = self.now()
            if seen > deadline + 1e-6:
                self.overrun.append((deadline, seen))
            self.ticks += 1
            self.next_wake_s = deadline + self.period_s
            self.ack(seen)


def start_lockstep_sim(procs, *args: str):
    argv = [sys.executable, str(SIM_DIR / "headsim" / "__main__.py"), "--mode", "kinematic",
            "--nav-camera-rate-hz", "0", "--reach-camera-rate-hz", "0", "--max-real-time-factor", "0",
            "--lockstep", "true", "--timestep-s", str(TIMESTEP_S), *args]
    proc = procs.start(argv, name="headsim")
    proc.wait_for_output(r"running trial", timeout=START_TIMEOUT_S)
    return proc


@pytest.mark.dds
def test_sim_time_waits_for_a_slow_loop_and_a_dead_one_is_counted_as_missed(procs, ros_domain_id):
    client = Client(domain_id=ros_domain_id, localhost_only=True)
    try:
        loop = SlowLoop(client, "/slow_node:control", period_s=0.02, work_s=0.05)
        status = client.subscribe("/sim/lockstep", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
        sim = start_lockstep_sim(procs, "--lockstep-nodes", "slow_node", "--lockstep-timeout-s", "1.0")
        # The start holds simulated time at zero until the named node has acknowledged.
        time.sleep(1.0)
        assert loop.now() == 0.0, "time advanced before slow_node answered"
        loop.thread.start()
        sim.wait_for_output(r"lockstep: 1 loops answering", timeout=START_TIMEOUT_S)
        wall0, sim0 = time.monotonic(), loop.now()
        while loop.ticks < 20:
            time.sleep(0.05)
        wall, advanced = time.monotonic() - wall0, loop.now() - sim0
        assert loop.overrun == [], "the world ran past a deadline the loop had not answered"
        # 50 ms of work per 20 ms of sim time: the world runs at most 0.4x real time, whatever the machine.
        assert advanced <= wall * 0.02 / 0.05 + 0.02 + 1e-6, (advanced, wall)
        # A loop that stops answering: one miss after lockstep_timeout_s, then the world runs on without it.
        loop.answering.clear()
        sim.wait_for_output(r"/slow_node:control did not answer within 1.0 s", timeout=10)
        t_missed = loop.now()
        time.sleep(1.0)
        assert loop.now() > t_missed + 0.5, "the world froze on a dead loop"

        def misses(m) -> int:
            values = {kv.key: kv.value for kv in m.status[0].values}
            return int(values.get("missed /slow_node:control", 0))

        status.wait_for(lambda m: misses(m) == 1, timeout=10)
        loop.stop.set()
    finally:
        client.close()


def test_event_loops_and_periodic_loops_are_waited_for_in_their_phase():
    b = L.Barrier()
    b.on_ack("/point_tracker:images", 0.0, 0.0, "nav_camera/image_raw", 0.0)
    b.on_ack("/navigation:plan", 0.0, 0.1, "", 0.0)
    b.on_published("nav_camera/image_raw", 0.1)
    assert b.blocking(0.1, ("event",)) == ["/point_tracker:images"]
    assert b.blocking(0.1, ("periodic",)) == ["/navigation:plan"]
