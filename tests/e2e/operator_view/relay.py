#!/usr/bin/env python3
"""operator_view relay: turns what rviz2 and Foxglove cannot display into what they can.

Neither viewer knows head_msgs/HandEyeTargets or TrackedPoint, and neither draws a tracked point on an image. This
node (Python, over the harness's Cyclone DDS client; started by `headctl launch launch_configs/sim.yaml
operator_view:=true`, or by hand) republishes them as standard types:

| | topic | type | |
|---|---|---|---|
| sub | `wbc/targets` | head_msgs/HandEyeTargets | reliable |
| sub | `point_tracker/track` | head_msgs/TrackedPoint | best effort |
| sub | `nav_camera/image_raw` | sensor_msgs/Image (rgb8, bgr8, mono8) | best effort, read as raw CDR |
| pub | `/tf` | tf2_msgs/TFMessage: frames `wbc_target/head`, `wbc_target/left_hand`, `wbc_target/right_hand` under the targets' `header.frame_id` | reliable (as tf2_ros) |
| pub | `operator_view/targets` | geometry_msgs/PoseArray (head, left hand, right hand) | reliable |
| pub | `operator_view/nav_image` | sensor_msgs/Image rgb8: the navigation image with the tracked goal drawn (same header) | best effort |

Images are read and written as raw CDR (the generic Python serialiser needs ~100 ms per 640x480 image); a
malformed image or a non-finite target is dropped and logged at most once per second.

    .venv/bin/python tests/e2e/operator_view/relay.py --ros-args -p use_sim_time:=true
"""
from __future__ import annotations

import logging
import math
import signal
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

HERE = Path(__file__).resolve().parent
for p in (HERE.parents[1], HERE.parents[1] / "sim", HERE.parent):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

NODE_NAME = "operator_view"
TARGET_FRAME_PREFIX = "wbc_target/"
PARTS = ("head", "left_hand", "right_hand")
LOG_PERIOD_S = 1.0
POLL_PERIOD_S = 0.005
#: A track older than this (by stamp) than the image is not drawn on it.
TRACK_MAX_AGE_S = 0.5
log = logging.getLogger(NODE_NAME)


class ImageError(ValueError):
    pass


def parse_image_cdr(raw: bytes):
    """(stamp_sec, stamp_nanosec, frame_id, height, width, encoding, step, data view) of a sensor_msgs/Image in
    little-endian XCDR1 (what every ROS 2 middleware sends)."""
    if len(raw) < 4 or raw[1] != 1:
        raise ImageError("not little-endian CDR")
    body = memoryview(raw)[4:]
    off = 0

    def align(n: int) -> None:
        nonlocal off
        off = (off + n - 1) // n * n

    def take(fmt: str):
        nonlocal off
        align(struct.calcsize(fmt[-1]))
        size = struct.calcsize("<" + fmt)
        if off + size > len(body):
            raise ImageError("truncated")
        v = struct.unpack_from("<" + fmt, body, off)
        off += size
        return v

    def string() -> str:
        nonlocal off
        (n,) = take("I")
        if off + n > len(body) or n == 0:
            raise ImageError("bad string")
        s = bytes(body[off:off + n - 1]).decode("utf-8", "replace")
        off += n
        return s

    sec, nsec = take("iI")
    frame_id = string()
    height, width = take("II")
    encoding = string()
    take("B")  # is_bigendian
    (step,) = take("I")
    (n,) = take("I")
    if off + n > len(body):
        raise ImageError("data truncated")
    return sec, nsec, frame_id, height, width, encoding, step, body[off:off + n]


def image_rgb(height: int, width: int, encoding: str, step: int, data) -> np.ndarray:
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}
    if encoding not in channels:
        raise ImageError(f"encoding {encoding!r} (rgb8, bgr8, mono8 are drawn)")
    c = channels[encoding]
    if step < width * c or len(data) < step * height:
        raise ImageError(f"{width}x{height} {encoding}: step {step}, {len(data)} bytes")
    a = np.frombuffer(data, np.uint8)[: step * height].reshape(height, step)[:, : width * c].reshape(height, width, c)
    if c == 1:
        return np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[:, :, ::-1] if encoding == "bgr8" else a)


class _PreparedWriter:
    """Writes pre-serialised CDR through a Cyclone DataWriter (its write() calls sample.serialize())."""

    def __init__(self, writer, sample):
        self.writer, self.sample, self.payload = writer, sample, b""
        sample.serialize = lambda *a, **kw: self.payload

    def write(self, payload: bytes) -> None:
        self.payload = payload
        self.writer.write(self.sample)


def _finite_pose(p) -> bool:
    v = [p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z,
         p.orientation.w]
    return all(math.isfinite(x) for x in v) and abs(math.sqrt(sum(x * x for x in v[3:])) - 1.0) < 1e-3


class Relay:
    def __init__(self, client, remaps: dict):
        from cyclonedds.core import InstanceState, SampleState, ViewState
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader

        from harness import msgs
        from harness import qos as Q
        from harness.dds import _dds_qos, ros_topic_to_dds

        name = lambda t: remaps.get(t, t)  # noqa: E731
        self.client = client
        self.stop = threading.Event()
        self.sub_targets = client.subscribe(name("wbc/targets"), "head_msgs/msg/HandEyeTargets", Q.RELIABLE, keep=16)
        self.sub_track = client.subscribe(name("point_tracker/track"), "head_msgs/msg/TrackedPoint", Q.SENSOR,
                                          keep=64)
        image_cls = msgs.get("sensor_msgs/msg/Image")
        self.image_reader = DataReader(client.participant,
                                       client._topic(ros_topic_to_dds(name("nav_camera/image_raw")), image_cls),
                                       qos=_dds_qos(Q.SENSOR.with_depth(2)))
        self.image_out = _PreparedWriter(
            DataWriter(client.participant, client._topic(ros_topic_to_dds(name("operator_view/nav_image")),
                                                         image_cls), qos=_dds_qos(Q.SENSOR)),
            msgs.from_dict("sensor_msgs/msg/Image", {}))
        # Reliable, as tf2_ros broadcasters: rviz2's tf listener is reliable and would not match best effort.
        self.pub_tf = client.publisher("/tf", "tf2_msgs/msg/TFMessage", Q.RELIABLE.with_depth(100))
        self.pub_poses = client.publisher(name("operator_view/targets"), "geometry_msgs/msg/PoseArray", Q.RELIABLE)
        self._any = SampleState.Any | ViewState.Any | InstanceState.Any
        from plugin_navigation import announce_node

        self.discovery = announce_node(client, NODE_NAME,
                                       [s.reader for s in client.subscriptions] + [self.image_reader],
                                       [p.writer for p in client.publishers] + [self.image_out.writer])
        self._seen_targets = 0
        self._last_log = {}
        self.images_out = 0
        self.targets_out = 0

    def _warn(self, what: str) -> None:
        now = time.monotonic()
        if now - self._last_log.get(what, -math.inf) >= LOG_PERIOD_S:
            self._last_log[what] = now
            log.warning("dropped a message: %s", what)

    def _take_images(self) -> list:
        from cyclonedds._clayer import ddspy_take

        ret = ddspy_take(self.image_reader._ref, self._any, 4)
        return [] if isinstance(ret, int) else [data for data, info in ret if info.valid_data]

    def spin_once(self) -> bool:
        from headsim import cdr

        from operator_view.bagdata import Track
        from operator_view.draw import annotate_nav

        busy = False
        n = self.sub_targets.count - self._seen_targets
        self._seen_targets = self.sub_targets.count
        kept = self.sub_targets.messages
        for m in kept[-n:] if 0 < n < len(kept) else (kept if n > 0 else []):
            busy = True
            parts = [getattr(m, k) for k in PARTS]
            if not all(_finite_pose(p) for p in parts):
                self._warn("wbc/targets: non-finite value or non-unit quaternion")
            else:
                header = {"stamp": {"sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec},
                          "frame_id": m.header.frame_id or "world"}
                poses = [{"position": {"x": p.position.x, "y": p.position.y, "z": p.position.z},
                          "orientation": {"x": p.orientation.x, "y": p.orientation.y, "z": p.orientation.z,
                                          "w": p.orientation.w}} for p in parts]
                self.pub_tf.publish({"transforms": [
                    {"header": header, "child_frame_id": TARGET_FRAME_PREFIX + k,
                     "transform": {"translation": pose["position"], "rotation": pose["orientation"]}}
                    for k, pose in zip(PARTS, poses)]})
                self.pub_poses.publish({"header": header, "poses": poses})
                self.targets_out += 1
        raws = self._take_images()
        if raws:
            busy = True
            try:
                sec, nsec, frame_id, h, w, enc, step, data = parse_image_cdr(raws[-1])
                rgb = image_rgb(h, w, enc, step, data)
            except ImageError as exc:
                self._warn(f"nav_camera/image_raw: {exc}")
                return busy
            stamp = sec + nsec * 1e-9
            track = None
            tracks = self.sub_track.messages
            if tracks:
                # The track of this image when it has come, else the newest one not older than TRACK_MAX_AGE_S.
                best = min(tracks, key=lambda t: abs(t.header.stamp.sec + t.header.stamp.nanosec * 1e-9 - stamp))
                t_s = best.header.stamp.sec + best.header.stamp.nanosec * 1e-9
                if abs(t_s - stamp) <= TRACK_MAX_AGE_S and math.isfinite(best.x) and math.isfinite(best.y):
                    track = Track(best.x, best.y, bool(best.visible), float(best.confidence), int(best.query_id), t_s)
            out = np.asarray(annotate_nav(rgb, track))
            self.image_out.write(cdr.image(stamp, frame_id, h, w, "rgb8", w * 3, out.tobytes()))
            self.images_out += 1
        return busy

    def spin(self) -> None:
        while not self.stop.is_set():
            if not self.spin_once():
                self.stop.wait(POLL_PERIOD_S)


def parse_remaps(argv: Sequence[str]) -> dict:
    """`-r from:=to` of the ROS arguments (node name, namespace and parameters are accepted and not needed)."""
    remaps = {}
    for i, a in enumerate(argv[:-1]):
        if a in ("-r", "--remap") and ":=" in argv[i + 1]:
            src, dst = argv[i + 1].split(":=", 1)
            if not src.startswith("__"):
                remaps[src.lstrip("/")] = dst.lstrip("/")
        elif a in ("-p", "--param") and ":=" in argv[i + 1]:
            key, value = argv[i + 1].split(":=", 1)
            if key != "use_sim_time":
                raise ValueError(f"{key}: unknown parameter (known: use_sim_time)")
    return remaps


def main(argv: Optional[Sequence[str]] = None) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="[%(levelname)s] [%(name)s]: %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        remaps = parse_remaps(argv)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from harness.dds import Client

    client = Client()
    relay = Relay(client, remaps)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: relay.stop.set())
    log.info("wbc/targets -> /tf wbc_target/* and operator_view/targets; nav image + track -> operator_view/nav_image")
    try:
        relay.spin()
    finally:
        client.close()
    log.info("relayed %d targets and %d images", relay.targets_out, relay.images_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
