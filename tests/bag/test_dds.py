"""Recording and replay over DDS (run inside a private network namespace: `python -m harness.netns -- pytest tests/bag`).

- A recording of images (640×480 rgb8, 30 Hz), LowState (500 Hz) and HandEyeTargets (30 Hz) holds every
  message that was published, byte for byte, and keeps each topic's QoS.
- SIGKILL during a recording: `bag info` reports what is there and what was lost; after `bag reindex`
  rosbags reads every message of the complete chunks, which are exactly the first ones published.
- A bag written by rosbags, played by `bag play`, reaches a Cyclone DDS subscriber with the recorded
  inter-message timing (within 5 ms) at rate 1, and half of it at rate 2.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import re
import signal
import sys
import time
import zlib
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).parent))
from bagutil import run  # noqa: E402

pytestmark = pytest.mark.dds

#: Publishing time of the recording tests (the benchmark runs 60 s).
LOAD_S = 6.0
TIMING_TOLERANCE_S = 0.005
ARRIVAL_WORST_S = 0.020
INFINITE = QosTime(9223372036, 854775807)


def read_bag(bag: Path):
    """topic → list of raw payloads in log-time order, and the connections."""
    out = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = {c.topic: c for c in reader.connections}
        for c, _, raw in reader.messages():
            out.setdefault(c.topic, []).append(bytes(raw))
    return out, conns


def same_payloads(recorded, sent) -> list:
    """Indices where a recorded payload differs from the sent one (CRC-32 and length of each).

    DDS carries a serialized sample padded with zeros to a multiple of 4 bytes and RustDDS does not
    say how much of it was padding, so a recorded payload may end in up to 3 zero bytes more than
    were sent (as bags recorded from rmw_cyclonedds do too); CDR readers ignore them.
    """
    bad = []
    for i, (raw, crc, n) in enumerate(zip(recorded, sent["crc32"], sent["len"])):
        pad = raw[n:]
        if len(pad) > 3 or any(pad) or zlib.crc32(raw[:n]) != crc:
            bad.append(i)
    return bad


def start_recorder(procs, bag_cmd, bag: Path):
    rec = procs.start(bag_cmd + ["record", "-a", "-o", str(bag)], name="recorder")
    return rec


def start_load(procs, example, report: Path, seconds: float):
    return procs.start([example("bag_load_publisher"), "--duration-s", str(seconds), "--report", str(report)],
                       name="load")


def test_recording_holds_every_published_message(tmp_path, procs, bag_cmd, example):
    bag, report = tmp_path / "load", tmp_path / "sent.json"
    rec = start_recorder(procs, bag_cmd, bag)
    load = start_load(procs, example, report, LOAD_S)
    assert load.wait(timeout=LOAD_S + 60) == 0, load.output
    time.sleep(1.0)  # the last samples reach the recorder
    code, _ = rec.stop(timeout=10)
    assert code == 0, rec.output
    sent = json.loads(report.read_text())
    got, conns = read_bag(bag)
    for topic, s in sent.items():
        assert s["sent"] > 0
        recorded = got.get(topic, [])
        if len(recorded) != s["sent"]:
            have = {zlib.crc32(raw[:n]) for raw, n in zip(recorded, s["len"])}
            missing = [i for i, c in enumerate(s["crc32"]) if c not in have]
            raise AssertionError(f"{topic}: {len(recorded)} recorded of {s['sent']} sent; missing {missing[:20]}\n"
                                 f"recorder: {rec.output}\npublisher: {load.output}")
        assert same_payloads(recorded, s) == [], f"{topic}: payloads differ"
        assert conns[topic].msgtype == s["type"]
    assert re.search(r"dropped 0\b", rec.output), rec.output
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]["reliability"]
           for t in meta["topics_with_message_count"]}
    assert qos["/nav_camera/image_raw"] == "best_effort" and qos["/lowstate"] == "best_effort"
    assert qos["/wbc/targets"] == "reliable"


def test_sigkill_keeps_every_complete_chunk(tmp_path, procs, bag_cmd, example):
    bag, report = tmp_path / "killed", tmp_path / "sent.json"
    rec = start_recorder(procs, bag_cmd, bag)
    load = start_load(procs, example, report, LOAD_S)
    load.wait_for_output(r"publishing for", timeout=30)
    time.sleep(LOAD_S / 2)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    assert load.wait(timeout=LOAD_S + 60) == 0, load.output

    info = run(bag_cmd + ["info", bag]).stdout
    assert "WARNING" in info and "truncated" in info, info
    m = re.search(r"^Messages:\s+(\d+)$", info, re.M)
    assert m, info
    kept = int(m.group(1))
    run(bag_cmd + ["reindex", bag])
    got, _ = read_bag(bag)
    assert sum(len(v) for v in got.values()) == kept
    sent = json.loads(report.read_text())
    for topic, s in sent.items():
        recorded = got.get(topic, [])
        # What survives is the start of what was sent, message for message, in order.
        first = recorded[: s["sent"]]
        assert len(recorded) <= s["sent"] and same_payloads(first, s) == [], topic
    # About LOAD_S/2 s of 500 Hz LowState was published before the kill; a chunk is at most 0.5 s old.
    assert len(got.get("/lowstate", [])) >= 500 * (LOAD_S / 2 - 1.5), info


def rosbags_timing_bag(path: Path, gaps_ms):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    String = typestore.types["std_msgs/msg/String"]
    qos = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
              INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)
    t = 1_700_000_000_000_000_000
    stamps = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/play_test", "std_msgs/msg/String", typestore=typestore, offered_qos_profiles=[qos])
        for i, gap in enumerate([0] + list(gaps_ms)):
            t += gap * 1_000_000
            stamps.append(t)
            w.write(c, t, typestore.serialize_cdr(String(data=f"msg {i}"), "std_msgs/msg/String"))
    return stamps


#: SCHED_FIFO priority of the player and the subscriber's threads in the timing test (when root).
REALTIME_PRIORITY = 20


@contextlib.contextmanager
def realtime_threads():
    """Runs every thread of this process (Cyclone's receive and listener threads included) at SCHED_FIFO
    while the block runs, so arrival times measure the player and DDS, not the other jobs of a shared
    machine. Does nothing without the privilege."""
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    before = {}
    for tid in tids:
        try:
            before[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid))
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        except (PermissionError, ProcessLookupError, OSError):
            before.pop(tid, None)
    try:
        yield bool(before)
    finally:
        for tid, (policy, param) in before.items():
            try:
                os.sched_setscheduler(tid, policy, param)
            except (ProcessLookupError, OSError):
                pass


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_rosbags_bag_plays_with_recorded_timing(tmp_path, procs, dds, bag_cmd, rate):
    gaps_ms = [20, 50, 30, 100, 15, 40, 60, 25, 80, 35, 45, 120, 20, 70, 30]
    bag = tmp_path / "timing"
    stamps = rosbags_timing_bag(bag, gaps_ms)
    sub = dds.subscribe("/play_test", "std_msgs/msg/String", "default")
    chrt = ["chrt", "-f", str(REALTIME_PRIORITY)] if os.geteuid() == 0 and shutil.which("chrt") else []
    with realtime_threads():
        player = procs.start(chrt + bag_cmd + ["play", str(bag), "--rate", str(rate), "--wait-for-subscribers", "10", "--delay", "0.5"], name="player")
        assert player.wait(timeout=30) == 0, player.output
        try:
            sub.wait_for_count(len(stamps), timeout=5)
        except TimeoutError as e:
            raise AssertionError(f"{e}: got {[m.data for m in sub.messages]}; player: {player.output}") from None
    received = sub.received
    assert [r.message.data for r in received] == [f"msg {i}" for i in range(len(stamps))]
    want = [(b - a) / 1e9 / rate for a, b in zip(stamps, stamps[1:])]
    # When the player released each message: the DDS source timestamp it stamps at the write.
    sent = [r.message.sample_info.source_timestamp / 1e9 for r in received]
    released = [b - a for a, b in zip(sent, sent[1:])]
    worst_release = max(abs(g - w) for g, w in zip(released, want))
    assert worst_release < TIMING_TOLERANCE_S, f"release intervals {released} vs {want}; player: {player.output}"
    # When the subscriber got it: this also holds the scheduling of the test machine (Cyclone's
    # listener thread in Python stamps arrivals under the GIL, several samples of one take get one
    # stamp). The median must be within the tolerance; on a machine with spare cores also four in five
    # intervals, and none off by more than ARRIVAL_WORST_S (a 2-core runner below load 2 still showed
    # one interval 5.8 ms off); on an overloaded one (load average above the core count) the median
    # only. The figures are printed.
    arrived = [b.received_at - a.received_at for a, b in zip(received, received[1:])]
    errors = sorted(abs(g - w) for g, w in zip(arrived, want))
    within = sum(e < TIMING_TOLERANCE_S for e in errors)
    overloaded = os.getloadavg()[0] > (os.cpu_count() or 1)
    assert errors[len(errors) // 2] < TIMING_TOLERANCE_S, f"arrival intervals {arrived} vs {want}"
    if not overloaded:
        assert within >= 0.8 * len(errors) and errors[-1] < ARRIVAL_WORST_S, f"arrival intervals {arrived} vs {want}"
    print(f"rate {rate}: release error max {worst_release * 1e3:.2f} ms; arrival error median "
          f"{errors[len(errors) // 2] * 1e3:.2f} ms, max {errors[-1] * 1e3:.2f} ms, {within}/{len(errors)} within 5 ms (load average {os.getloadavg()[0]:.1f}"
          f"{', overloaded: median checked' if overloaded else ''})")


def test_unknown_type_is_played_as_raw_bytes_with_a_warning(tmp_path, procs, bag_cmd):
    bag = tmp_path / "unknown"
    typestore = get_typestore(Stores.ROS2_JAZZY)
    from rosbags.typesys import get_types_from_msg
    typestore.register(get_types_from_msg("string data\n", "foo_msgs/msg/Weird"))
    Weird = typestore.types["foo_msgs/msg/Weird"]
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/weird", "foo_msgs/msg/Weird", typestore=typestore)
        for i in range(3):
            w.write(c, 1_700_000_000_000_000_000 + i * 10_000_000, typestore.serialize_cdr(Weird(data="x"), "foo_msgs/msg/Weird"))
    player = procs.start(bag_cmd + ["play", str(bag)], name="player")
    assert player.wait(timeout=30) == 0, player.output
    assert "unknown to this player" in player.output and "published 3 message(s)" in player.output, player.output


def test_play_publishes_clock_with_the_bag_time(tmp_path, procs, dds, bag_cmd):
    gaps_ms = [100] * 10
    bag = tmp_path / "clock"
    stamps = rosbags_timing_bag(bag, gaps_ms)
    clock = dds.subscribe("/clock", "rosgraph_msgs/msg/Clock", "default")
    data = dds.subscribe("/play_test", "std_msgs/msg/String", "default")
    player = procs.start(bag_cmd + ["play", str(bag), "--clock", "50", "--wait-for-subscribers", "10"], name="player")
    assert player.wait(timeout=30) == 0, player.output
    data.wait_for_count(len(stamps), timeout=5)
    times = [m.clock.sec + m.clock.nanosec / 1e9 for m in clock.messages]
    # About 1 s of bag at 50 Hz; bag time runs from the first message on, never backwards.
    assert len(times) >= 30, times
    assert times == sorted(times)
    assert times[0] >= stamps[0] / 1e9 - 1e-3 and times[-1] <= stamps[-1] / 1e9 + 0.5
    steps = [b - a for a, b in zip(times, times[1:])]
    assert sorted(steps)[len(steps) // 2] == pytest.approx(0.02, abs=0.005)
