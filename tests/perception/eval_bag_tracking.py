#!/usr/bin/env python3
"""Offline evaluation of the point tracker on recorded deliveries (rosbag2 with simulator ground truth).

For each bag: the navigation images are written as PNGs; the goal's true pixel in every image is the target
centre (/sim/ground_truth/targets, frame target/<name> from result.json next to the bag) projected through the
true pose of nav_camera_optical_frame (/sim/ground_truth/links, nearest stamp) and K from camera_info. The query
is the true pixel at the image the recorded run's query referred to (the first image when the bag has no query).
`track_frames` (crate tracking) replays the images through the lk backend; reported per bag: median / p90 / max
error while the target is in the image, the share of those images within 10 px, the visible ratio, and the
longest stretch of in-image frames reported lost (seconds). The recorded track (/point_tracker/track) is scored
the same way for comparison.

Usage: .venv/bin/python tests/perception/eval_bag_tracking.py /tmp/out_d1 /tmp/out_d2 [--bin PATH] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

IMAGE = "/nav_camera/image_raw"
INFO = "/nav_camera/camera_info"
TRACK = "/point_tracker/track"
QUERY = "/point_tracker/query"
LINKS = "/sim/ground_truth/links"
TARGETS = "/sim/ground_truth/targets"
CAMERA_FRAME = "nav_camera_optical_frame"
# A pixel counts as "in the image" with this margin from the border (the template must fit).
IN_IMAGE_MARGIN_PX = 4
GOOD_PX = 10.0


def stamp(h) -> float:
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def read(bag_dir: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = {t: [] for t in (IMAGE, INFO, TRACK, QUERY, LINKS, TARGETS)}
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in (LINKS, TARGETS):
                st = stamp(msg.transforms[0].header) if msg.transforms else t_ns * 1e-9
            else:
                st = stamp(msg.header)
            out[conn.topic].append((st, msg))
    return out


def tf_of(msg, child: str):
    for tf in msg.transforms:
        if tf.child_frame_id == child:
            t, q = tf.transform.translation, tf.transform.rotation
            return np.array([t.x, t.y, t.z]), quat_to_rot(q.w, q.x, q.y, q.z)
    return None


def quat_to_rot(w, x, y, z):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def nearest(series, t):
    stamps = np.array([s for s, _ in series])
    return series[int(np.argmin(np.abs(stamps - t)))][1]


def truth_pixels(bag, target: str):
    """[(x, y, in_image)] per image."""
    out = []
    for st, img in bag[IMAGE]:
        k = np.array(nearest(bag[INFO], st).k).reshape(3, 3)
        cam = tf_of(nearest(bag[LINKS], st), CAMERA_FRAME)
        tgt = tf_of(nearest(bag[TARGETS], st), f"target/{target}")
        if cam is None or tgt is None:
            out.append((np.nan, np.nan, False))
            continue
        p_cam = cam[1].T @ (tgt[0] - cam[0])
        if p_cam[2] <= 0.05:
            out.append((np.nan, np.nan, False))
            continue
        u = k[0, 0] * p_cam[0] / p_cam[2] + k[0, 2]
        v = k[1, 1] * p_cam[1] / p_cam[2] + k[1, 2]
        inside = IN_IMAGE_MARGIN_PX <= u < img.width - IN_IMAGE_MARGIN_PX and \
            IN_IMAGE_MARGIN_PX <= v < img.height - IN_IMAGE_MARGIN_PX
        out.append((u, v, inside))
    return out


def score(truth, pred, period_s: float, first: int):
    """pred: {frame: (x, y, visible)} for frames after the query."""
    errs, vis, lost_run, longest = [], [], 0, 0
    for i in range(first + 1, len(truth)):
        x, y, inside = truth[i]
        if not inside or i not in pred:
            lost_run = 0
            continue
        px, py, v = pred[i]
        vis.append(v)
        if v:
            errs.append(float(np.hypot(px - x, py - y)))
            lost_run = 0
        else:
            lost_run += 1
            longest = max(longest, lost_run)
    e = np.array(errs) if errs else np.array([np.nan])
    n = len(vis)
    good = sum(1 for i in range(first + 1, len(truth)) if truth[i][2] and i in pred and pred[i][2]
               and np.hypot(pred[i][0] - truth[i][0], pred[i][1] - truth[i][1]) <= GOOD_PX)
    return {
        "frames_in_image": n,
        "visible_ratio": round(sum(vis) / n, 3) if n else None,
        "within_10px_ratio": round(good / n, 3) if n else None,
        "err_median_px": round(float(np.nanmedian(e)), 2),
        "err_p90_px": round(float(np.nanpercentile(e, 90)), 2),
        "err_max_px": round(float(np.nanmax(e)), 2),
        "longest_lost_s": round(longest * period_s, 2),
    }


def evaluate(run_dir: Path, binary: Path, lk: list[str] = ()):
    result = json.loads((run_dir / "result.json").read_text())
    bag = read(run_dir / "bag")
    images = bag[IMAGE]
    if len(images) < 2:
        raise SystemExit(f"{run_dir}: fewer than two navigation images")
    truth = truth_pixels(bag, result["target"])
    stamps = np.array([s for s, _ in images])
    period_s = float(np.median(np.diff(stamps)))
    first = 0
    if bag[QUERY]:
        first = int(np.argmin(np.abs(stamps - bag[QUERY][0][0])))
    while first < len(truth) and not truth[first][2]:
        first += 1
    if first >= len(truth) - 1:
        raise SystemExit(f"{run_dir}: the target is never in the image")
    with tempfile.TemporaryDirectory() as d:
        for i, (_, img) in enumerate(images):
            arr = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.step)[:, :img.width * 3]
            Image.fromarray(arr.reshape(img.height, img.width, 3)).save(Path(d) / f"{i:05d}.png")
        proc = subprocess.run([str(binary), "--frames-dir", d, "--query-frame", str(first),
                               "--x", str(truth[first][0]), "--y", str(truth[first][1]),
                               *[a for kv in lk for a in ("--lk", kv)]],
                              capture_output=True, text=True, check=True)
    pred = {}
    for line in proc.stdout.splitlines():
        r = json.loads(line)
        pred[r["frame"]] = (r["x"], r["y"], r["visible"])
    recorded = {}
    for st, m in bag[TRACK]:
        i = int(np.argmin(np.abs(stamps - st)))
        if abs(stamps[i] - st) < 1e-3:
            recorded[i] = (m.x, m.y, m.visible) if hasattr(m, "x") else (m.point.x, m.point.y, m.visible)
    per_frame = [{"frame": i, "truth": truth[i][:2] if truth[i][2] else None, "pred": pred.get(i)}
                 for i in range(len(truth))]
    return {
        "run": str(run_dir), "target": result["target"], "images": len(images), "query_frame": first,
        "replay": score(truth, pred, period_s, first),
        "recorded": score(truth, recorded, period_s, first) if recorded else None,
    }, per_frame


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="delivery output dirs (bag/ and result.json)")
    ap.add_argument("--bin", type=Path, default=Path(os.environ.get(
        "CARGO_TARGET_DIR", "target")) / "release" / "track_frames")
    ap.add_argument("--json", type=Path, help="write per-frame results here")
    ap.add_argument("--lk", action="append", default=[], metavar="NAME=VALUE",
                    help="an lk tunable for the replay (track_frames --lk), repeatable")
    args = ap.parse_args()
    all_frames = {}
    for run in args.runs:
        summary, frames = evaluate(run, args.bin, args.lk)
        all_frames[str(run)] = {"summary": summary, "frames": frames}
        print(json.dumps(summary))
    if args.json:
        args.json.write_text(json.dumps(all_frames, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
