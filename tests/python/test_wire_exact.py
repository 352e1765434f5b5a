"""Wire exactness: the Rust `msgs` crate (through `headctl msg encode`) writes, for every message type,
the same bytes as an independent serializer, rosbags with its ROS 2 Jazzy typestore.

Values are seeded random ones (harness.values): strings of every length mod 4 (and empty, and
multi-byte UTF-8), empty and long sequences, integer extremes, float32/float64 of every magnitude.
The Rust bytes are also decoded by rosbags and must give the value back.
"""

from __future__ import annotations

import json
import re
import subprocess

import pytest

from harness import msgs
from harness.rosbags_bridge import RosbagsSerializer
from harness.values import ValueGenerator

#: Random values per type (the derived action wire types are Python-only and not counted here).
VALUES_PER_TYPE = 60
SEED = 20251


def rust_type_names(headctl) -> list[str]:
    """Every type the Rust crate knows, from `headctl interface list` (services and actions split into parts)."""
    out = subprocess.run([str(headctl), "interface", "list"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    names = []
    for line in out.stdout.splitlines():
        m = re.fullmatch(r"\s*([A-Za-z0-9_]+/(msg|srv|action)/[A-Za-z0-9_]+)\s*", line)
        if not m:
            continue
        name, kind = m.group(1), m.group(2)
        parts = {"msg": [""], "srv": ["_Request", "_Response"], "action": ["_Goal", "_Result", "_Feedback"]}[kind]
        names += [name + p for p in parts]
    assert names, f"no types in `headctl interface list`:\n{out.stdout}"
    return names


def rust_encode(headctl, requests: list[dict]) -> list[str]:
    """One `headctl msg encode` run for all requests; one hex (or `error: ...`) line each."""
    text = "".join(json.dumps(r) + "\n" for r in requests)
    out = subprocess.run([str(headctl), "msg", "encode"], input=text, capture_output=True, text=True, timeout=300)
    lines = out.stdout.splitlines()
    assert len(lines) == len(requests), f"{len(lines)} answers for {len(requests)} requests:\n{out.stderr[-2000:]}"
    return lines


def first_difference(a: bytes, b: bytes) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"first difference at byte {i}: rust {x:02x}, rosbags {y:02x}"
    return f"lengths differ: rust {len(a)}, rosbags {len(b)}"


@pytest.fixture(scope="module")
def rosbags_serializer():
    return RosbagsSerializer(msgs.definitions)


def test_rust_knows_every_type_of_the_interface_files(headctl):
    rust = set(rust_type_names(headctl))
    derived = {n for n in msgs.definitions if re.search(r"_(SendGoal_Request|SendGoal_Response|GetResult_Request|"
                                                        r"GetResult_Response|FeedbackMessage)$", n)}
    python = set(msgs.definitions) - derived
    assert rust == python, f"only in Rust: {sorted(rust - python)}; only in the .msg files: {sorted(python - rust)}"


def test_rust_bytes_equal_rosbags_bytes_for_random_values(headctl, rosbags_serializer):
    names = rust_type_names(headctl)
    gen = ValueGenerator(msgs.definitions, seed=SEED)
    cases = [(name, gen.value(name)) for name in names for _ in range(VALUES_PER_TYPE)]
    # Every alignment case of strings was exercised.
    assert all(n > 50 for n in gen.string_len_mod4), gen.string_len_mod4
    answers = rust_encode(headctl, [{"type": n, "value": v} for n, v in cases])
    failures = []
    for (name, value), answer in zip(cases, answers):
        expected = rosbags_serializer.serialize(name, value)
        if answer.startswith("error"):
            failures.append(f"{name}: headctl refused {json.dumps(value)[:300]}: {answer}")
            continue
        got = bytes.fromhex(answer)
        if got != expected:
            failures.append(f"{name}: {first_difference(got, expected)}; value {json.dumps(value)[:300]}")
            continue
        back = rosbags_serializer.deserialize(name, got)
        if back != value:
            failures.append(f"{name}: rosbags decodes the Rust bytes to a different value")
    assert not failures, f"{len(failures)}/{len(cases)} values differ:\n" + "\n".join(failures[:20])


def test_default_messages_equal_rosbags_defaults(headctl, rosbags_serializer):
    """`{}` gives the rosidl defaults (e.g. Quaternion w = 1) in Rust and in the Python classes."""
    names = rust_type_names(headctl)
    answers = rust_encode(headctl, [{"type": n, "value": {}} for n in names])
    for name, answer in zip(names, answers):
        expected = msgs.to_cdr(msgs.get(name)())
        assert bytes.fromhex(answer) == expected, f"{name}: {first_difference(bytes.fromhex(answer), expected)}"
    quat = bytes.fromhex(rust_encode(headctl, [{"type": "geometry_msgs/msg/Quaternion", "value": {}}])[0])
    assert rosbags_serializer.deserialize("geometry_msgs/msg/Quaternion", quat)["w"] == 1.0


def test_headctl_names_the_field_that_does_not_fit(headctl):
    answers = rust_encode(headctl, [
        {"type": "geometry_msgs/msg/Pose", "value": {"position": {"x": "one"}}},
        {"type": "geometry_msgs/msg/Pose", "value": {"positon": {}}},
        {"type": "unitree_hg/msg/LowCmd", "value": {"motor_cmd": [{}]}},
        {"type": "no_such_pkg/msg/Nothing", "value": {}},
        {"type": "std_msgs/msg/String", "value": {"data": "still answered"}},
    ])
    assert answers[0].startswith("error") and "position.x" in answers[0], answers[0]
    assert answers[1].startswith("error") and "positon" in answers[1], answers[1]
    assert answers[2].startswith("error") and "motor_cmd" in answers[2], answers[2]
    assert answers[3].startswith("error") and "no_such_pkg" in answers[3], answers[3]
    assert not answers[4].startswith("error")
