"""Interop over DDS with Cyclone DDS (the `cyclonedds` wheel, through harness.dds), both ways:
`headctl topic pub` → a Cyclone subscriber sees the same values; a Cyclone publisher → `headctl topic
echo --once` prints them. A node built on the runtime appears in `ros_discovery_info`.
"""

from __future__ import annotations

import io
import json
import subprocess
import time

import pytest
from ruamel.yaml import YAML

from harness import msgs
from harness.pytest_plugin import require_executable
from harness.values import ValueGenerator, round_float32

pytestmark = pytest.mark.dds

#: (type, how many random values) published each way.
TYPES = [
    ("std_msgs/msg/String", 2),
    ("head_msgs/msg/HandEyeTargets", 1),
    ("head_msgs/msg/JointCommand", 1),
    ("head_msgs/msg/DeliveryStatus", 1),
    ("sensor_msgs/msg/JointState", 1),
    ("unitree_hg/msg/LowState", 1),
]
PUBLISH_RATE_HZ = 20
WAIT_S = 15.0


def _cases(seed: int):
    gen = ValueGenerator(msgs.definitions, seed=seed)
    out = []
    for type_name, n in TYPES:
        for _ in range(n):
            out.append((type_name, gen.value(type_name)))
    # Strings of every length mod 4, empty included, one after the other.
    for s in ["", "a", "ab", "abc", "abcd", "中文 ü"]:
        out.append(("std_msgs/msg/String", {"data": s}))
    return out


def _topic_verbs(headctl) -> None:
    r = subprocess.run([str(headctl), "topic", "--help"], capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        pytest.skip("`headctl topic` is not available yet")


def _parse_yaml_documents(text: str) -> list:
    # YAML 1.2 (ruamel), as serde_yaml writes it: `1e-9` is a float there, not a string as in PyYAML.
    return [d for d in YAML(typ="safe", pure=True).load_all(io.StringIO(text)) if d is not None]


@pytest.mark.parametrize("case", range(len(_cases(11))))
def test_headctl_pub_reaches_cyclone_subscriber(headctl, procs, dds, case):
    _topic_verbs(headctl)
    type_name, value = _cases(11)[case]
    topic = f"/interop/pub{case}"
    sub = dds.subscribe(topic, type_name, "sensor")  # best effort matches any publisher
    pub = procs.start([headctl, "topic", "pub", topic, type_name,
                       json.dumps(value, ensure_ascii=False), "--rate", str(PUBLISH_RATE_HZ)], name="topic pub")
    try:
        got = sub.wait_for(timeout=WAIT_S)
    except TimeoutError:
        raise AssertionError(f"nothing from headctl topic pub:\n{pub.output}") from None
    assert msgs.to_dict(got) == value
    code, took = pub.stop()
    assert took < 2.0, f"headctl topic pub took {took:.2f} s to stop on SIGINT"


@pytest.mark.parametrize("case", range(len(_cases(12))))
def test_cyclone_publisher_reaches_headctl_echo(headctl, procs, dds, case):
    _topic_verbs(headctl)
    type_name, value = _cases(12)[case]
    topic = f"/interop/echo{case}"
    # Every other case leaves the type out: echo must learn it from discovery.
    argv = [headctl, "topic", "echo", topic] + ([type_name] if case % 2 == 0 else []) + ["--once"]
    echo = procs.start(argv, name="topic echo")
    pub = dds.publisher(topic, type_name, "reliable")
    pub.wait_for_subscribers(1, timeout=WAIT_S)
    deadline = time.monotonic() + WAIT_S
    while echo.running() and time.monotonic() < deadline:
        pub.publish(value)
        time.sleep(1.0 / PUBLISH_RATE_HZ)
    code = echo.wait(timeout=5)
    assert code == 0, echo.output
    docs = _parse_yaml_documents(echo.output)
    assert docs, f"no YAML from headctl topic echo:\n{echo.output}"
    printed = docs[0]
    assert round_float32(msgs.definitions, type_name, printed) == round_float32(msgs.definitions, type_name, value)


def _discovered_nodes(sub) -> set:
    nodes = set()
    for info in sub.messages:
        for n in info.node_entities_info_seq:
            nodes.add((n.node_namespace, n.node_name))
    return nodes


def test_runtime_node_appears_in_ros_discovery_info(procs, dds):
    talker = require_executable("talker")
    info = dds.discovery_info()
    node = procs.start([talker, "--ros-args", "-r", "__node:=interop_talker", "-r", "__ns:=/interop_ns"],
                       name="talker")
    try:
        info.wait_for(lambda m: any(n.node_name == "interop_talker" for n in m.node_entities_info_seq),
                      timeout=WAIT_S)
    except TimeoutError:
        raise AssertionError(f"interop_talker not in ros_discovery_info; seen {_discovered_nodes(info)}; "
                             f"output:\n{node.output}") from None
    assert ("/interop_ns", "interop_talker") in _discovered_nodes(info)
    code, took = node.stop()
    assert took < 1.5, f"talker took {took:.2f} s to stop on SIGINT"


def test_runtime_talker_reaches_cyclone_subscriber(procs, dds):
    talker = require_executable("talker")
    sub = dds.subscribe("/interop_ns/greetings", "std_msgs/msg/String", "sensor")
    node = procs.start([talker, "--ros-args", "-r", "__ns:=/interop_ns", "-r", "chatter:=greetings",
                        "-p", "rate_hz:=20.0"], name="talker")
    try:
        sub.wait_for_count(3, timeout=WAIT_S)
    except TimeoutError:
        raise AssertionError(f"no greetings from the talker:\n{node.output}") from None
    texts = [m.data for m in sub.messages]
    assert all(t for t in texts) and len(set(texts)) == len(texts), texts


def test_cyclone_service_client_calls_a_runtime_service(procs, dds):
    """The runtime's services use the Cyclone request/reply mapping: a Cyclone client gets its reply."""
    tracker = require_executable("point_tracker")
    node = procs.start([tracker], name="point_tracker")
    try:
        first = dds.service_call("/point_tracker/reset", "std_srvs/srv/Trigger", {}, timeout=WAIT_S)
        second = dds.service_call("/point_tracker/reset", "std_srvs/srv/Trigger", {}, timeout=WAIT_S)
    except TimeoutError:
        raise AssertionError(f"no reply from point_tracker/reset:\n{node.output}") from None
    assert first.success and second.success
    assert first.message, "the reply carries the tracker's message"
