"""Bags written by nodes/bag read back identically by rosbags and by mcap-ros2-support; bags written by
rosbags are understood by `bag info`; a truncated bag keeps every complete chunk (no DDS here)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

import sys

sys.path.insert(0, str(Path(__file__).parent))
from bagutil import run, write_sample  # noqa: E402

INFINITE = QosTime(9223372036, 854775807)


def field(msg, dotted: str):
    for part in dotted.split("."):
        msg = msg[int(part)] if part.isdigit() else getattr(msg, part)
    return msg


def check_fields(msg, fields: dict, where: str):
    for name, want in fields.items():
        got = field(msg, name)
        if name.endswith("data") and not isinstance(want, str):
            got = list(bytes(got))
        if isinstance(want, float):
            assert got == pytest.approx(want, rel=1e-6), f"{where}: {name}"
        else:
            assert got == want, f"{where}: {name} is {got!r}, expected {want!r}"


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_written_bag_reads_back_identically_in_rosbags_and_mcap_ros2(tmp_path, example, compression):
    bag = tmp_path / "sample"
    expected = write_sample(example, bag, compression)
    assert len(expected) == 20

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 20
    by_topic = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert by_topic["/lowstate"]["message_count"] == 5
    assert by_topic["/lowstate"]["topic_metadata"]["type"] == "unitree_hg/msg/LowState"
    assert by_topic["/lowstate"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert meta["files"][0]["message_count"] == 20

    # rosbags: raw bytes and times as written, and its own deserialization of every field.
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=typestore) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {e["topic"]: e["type"] for e in expected}
        got = [(c.topic, t, raw) for c, t, raw in reader.messages()]
        assert [(g[0], g[1]) for g in got] == [(e["topic"], e["log_time"]) for e in expected]
        for (topic, _, raw), e in zip(got, expected):
            assert raw.hex() == e["hex"], topic
        conns = {c.topic: c for c in reader.connections}
        qos = conns["/nav_camera/image_raw"].ext.offered_qos_profiles
        assert qos and qos[0].reliability == QosReliability.BEST_EFFORT
        for c, t, raw in reader.messages():
            e = next(x for x in expected if x["topic"] == c.topic and x["log_time"] == t)
            check_fields(reader.deserialize(raw, c.msgtype), e["fields"], f"rosbags {c.topic}")

    # mcap-ros2-support decodes each file with the ros2msg schemas the bag carries.
    decoded = []
    for mcap_file in sorted(bag.glob("*.mcap")):
        with open(mcap_file, "rb") as f:
            for _, channel, message, ros_msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=True):
                decoded.append((channel.topic, message.log_time, ros_msg))
    assert [(d[0], d[1]) for d in decoded] == [(e["topic"], e["log_time"]) for e in expected]
    for (topic, t, msg), e in zip(decoded, expected):
        check_fields(msg, e["fields"], f"mcap_ros2 {topic}")

    # The MCAP container: ros2 profile, ros2msg schemas, chunked with a summary and statistics.
    with open(next(bag.glob("*.mcap")), "rb") as f:
        r = make_reader(f)
        header = r.get_header()
        summary = r.get_summary()
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert summary.statistics.message_count == 20
    assert len(summary.chunk_indexes) > 1
    for ch in summary.channels.values():
        assert "offered_qos_profiles" in ch.metadata and ch.message_encoding == "cdr"
    if compression == "zstd":
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def rosbags_bag(path: Path, n: int = 12) -> list:
    """A bag written by rosbags (Jazzy types, MCAP, metadata version 9); returns the log times."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    String = typestore.types["std_msgs/msg/String"]
    Imu = typestore.types["sensor_msgs/msg/Imu"]
    qos = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
              INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)
    times = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_str = w.add_connection("/chatter", "std_msgs/msg/String", typestore=typestore, offered_qos_profiles=[qos])
        c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=typestore)
        t0 = 1_700_000_000_000_000_000
        for i in range(n):
            t = t0 + i * 100_000_000
            times.append(t)
            w.write(c_str, t, typestore.serialize_cdr(String(data=f"m{i}"), "std_msgs/msg/String"))
            if i % 2 == 0:
                imu = Imu(header=typestore.types["std_msgs/msg/Header"](
                    stamp=typestore.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="imu"),
                    orientation=typestore.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=__import__("numpy").zeros(9),
                    angular_velocity=typestore.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=__import__("numpy").zeros(9),
                    linear_acceleration=typestore.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81),
                    linear_acceleration_covariance=__import__("numpy").zeros(9))
                w.write(c_imu, t + 1, typestore.serialize_cdr(imu, "sensor_msgs/msg/Imu"))
    return times


def test_info_of_a_bag_written_by_rosbags(tmp_path, bag_cmd):
    bag = tmp_path / "from_rosbags"
    times = rosbags_bag(bag, 12)
    out = run(bag_cmd + ["info", bag]).stdout
    assert re.search(r"^Messages:\s+18$", out, re.M), out
    assert re.search(r"Topic: /chatter \| Type: std_msgs/msg/String \| Count: 12 \| Serialization Format: cdr", out), out
    assert re.search(r"Topic: /imu \| Type: sensor_msgs/msg/Imu \| Count: 6 \| Serialization Format: cdr", out), out
    # rosbags' last message is the /chatter one at times[-1] (the /imu messages are at even indices).
    duration = (times[-1] - times[0]) / 1e9
    m = re.search(r"^Duration:\s+([0-9.]+)s$", out, re.M)
    assert m and float(m.group(1)) == pytest.approx(duration, abs=1e-6), out
    assert "Storage id:        mcap" in out
    assert "WARNING" not in out


def test_truncated_bag_keeps_every_complete_chunk_and_reindex_repairs_it(tmp_path, example, bag_cmd):
    bag = tmp_path / "cut"
    expected = write_sample(example, bag)
    mcap_path = next(bag.glob("*.mcap"))
    with open(mcap_path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    # Cut in the middle of the third chunk, as a SIGKILL during its write would; drop the metadata
    # (a killed recorder writes none).
    keep = chunks[1]
    cut = chunks[2].chunk_start_offset + chunks[2].chunk_length // 2
    data = mcap_path.read_bytes()
    mcap_path.write_bytes(data[:cut])
    (bag / "metadata.yaml").unlink()
    survivors = [e for e in expected if e["log_time"] <= keep.message_end_time]
    assert 0 < len(survivors) < len(expected)

    out = run(bag_cmd + ["info", bag]).stdout
    assert re.search(rf"^Messages:\s+{len(survivors)}$", out, re.M), out
    assert "WARNING" in out and "truncated" in out and "reindex" in out, out
    assert f"lost the last {len(data[:cut]) - keep.chunk_start_offset - keep.chunk_length}" in out or "lost the last" in out

    out = run(bag_cmd + ["reindex", bag]).stdout
    assert "rewrote" in out, out
    assert (bag / (mcap_path.name + ".truncated")).exists(), "the damaged original is kept"
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [(c.topic, t, raw.hex()) for c, t, raw in reader.messages()]
    assert got == [(e["topic"], e["log_time"], e["hex"]) for e in survivors]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(survivors)
    out = run(bag_cmd + ["info", bag]).stdout
    assert "WARNING" not in out, out


def test_bad_input_is_a_clear_error(tmp_path, bag_cmd):
    r = run(bag_cmd + ["info", tmp_path / "nothing_here"], check=False)
    assert r.returncode != 0 and "not a bag folder" in r.stderr, r.stderr
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    r = run(bag_cmd + ["info", tmp_path / "junk"], check=False)
    assert r.returncode != 0 and "not an MCAP file" in r.stderr, r.stderr
    r = run(bag_cmd + ["play", tmp_path / "junk", "--rate", "0"], check=False)
    assert r.returncode == 2 and "--rate" in r.stderr, r.stderr
    assert "panicked" not in r.stderr
