"""Media of a delivery, made from its bag: the egocentric video and the top-down plot.

Reading the bag (with ``rosbags``, independent of the project's own reader) rather than subscribing live keeps the
runner light: decoding 640×480 images in Python while the simulator renders would slow the trial it records.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from PIL import Image, ImageDraw

from headsim import model as sim_model

VIDEO_FPS = 10
PHASES = ["IDLE", "NAVIGATING", "TRANSITION", "REACHING", "SUCCEEDED", "FAILED", "STOPPED"]
PHASE_COLOURS = {"NAVIGATING": (40, 120, 255), "TRANSITION": (255, 170, 0), "REACHING": (160, 60, 220),
                 "SUCCEEDED": (20, 170, 60), "FAILED": (220, 30, 30), "STOPPED": (220, 30, 30)}
TRACK_RADIUS_PX = 9


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read_bag(bag_dir: Path, topics: List[str]) -> Dict[str, list]:
    """topic → [(header stamp s, message)] for the topics asked, in log order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: Dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            header = getattr(msg, "header", None)
            out[conn.topic].append((_stamp(header) if header is not None else _t * 1e-9, msg))
    return out


def _latest_before(series: list, t: float, start: int) -> tuple:
    """Index of the last (stamp, msg) with stamp <= t, scanning from ``start``; -1 when none."""
    i = start
    while i + 1 < len(series) and series[i + 1][0] <= t:
        i += 1
    return i if i >= 0 and i < len(series) and series[i][0] <= t else -1, max(i, start)


def write_video(bag: Dict[str, list], path: Path, t_goal: Optional[float]) -> Path:
    import imageio.v2 as imageio

    images = bag["/nav_camera/image_raw"]
    tracks = bag["/point_tracker/track"]
    status = bag["/arbiter/status"]
    ti = si = -1
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        writer = imageio.get_writer(str(path), fps=VIDEO_FPS, codec="libx264", quality=7, macro_block_size=16)
    except Exception:  # noqa: BLE001 - no ffmpeg: an animated GIF is still a video a browser shows
        path = path.with_suffix(".gif")
        writer = imageio.get_writer(str(path), mode="I", duration=1.0 / VIDEO_FPS)
    with writer:
        for t, msg in images:
            frame = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.width, 3)
            img = Image.fromarray(frame.copy())
            g = ImageDraw.Draw(img)
            idx, ti = _latest_before(tracks, t, ti)
            if idx >= 0 and t - tracks[idx][0] < 0.5:
                tr = tracks[idx][1]
                colour = (0, 255, 0) if tr.visible else (255, 60, 60)
                r = TRACK_RADIUS_PX
                g.ellipse([tr.x - r, tr.y - r, tr.x + r, tr.y + r], outline=colour, width=3)
                g.line([tr.x - 2 * r, tr.y, tr.x + 2 * r, tr.y], fill=colour, width=1)
                g.line([tr.x, tr.y - 2 * r, tr.x, tr.y + 2 * r], fill=colour, width=1)
            idx, si = _latest_before(status, t, si)
            phase = PHASES[status[idx][1].phase] if idx >= 0 and status[idx][1].phase < len(PHASES) else "IDLE"
            clock = f"t={t - t_goal:5.1f} s" if t_goal is not None else f"t={t:.1f} s"
            g.rectangle([0, 0, msg.width, 22], fill=(0, 0, 0))
            g.text((6, 5), f"{clock}  {phase}", fill=PHASE_COLOURS.get(phase, (255, 255, 255)))
            writer.append_data(np.asarray(img))
    return path


def write_topdown(bag: Dict[str, list], path: Path, trial, result) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    room = sim_model.load_room(trial.room)
    layout = room.layout(trial.layout)
    furniture = [sim_model.parse_furniture(item) for item in layout["furniture"]]
    targets = sim_model.layout_targets(room, trial.layout)
    fig, ax = plt.subplots(figsize=(7, 7 * room.size_m[1] / room.size_m[0] + 0.6), dpi=110)
    sx, sy = room.size_m
    ax.add_patch(Polygon([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]],
                         closed=True, fill=False, lw=2.5, ec="0.2"))
    for f in furniture:
        rgba = sim_model.FURNITURE_RGBA[f.kind]
        ax.add_patch(Polygon(f.corners_xy, closed=True, fc=rgba[:3], ec="0.2", alpha=0.8))
        ax.text(*f.pos, f"{f.name}\n{f.size[2]:.2f} m", ha="center", va="center", fontsize=6)
    for t in targets:
        chosen = t.name == trial.target
        ax.add_patch(Circle(t.pos[:2], max(t.radius_m, 0.04), fc=t.rgba[:3], ec="k", lw=2 if chosen else 0.5))
        if chosen:
            ax.add_patch(Circle(t.pos[:2], t.radius_m + trial.success_radius_m, fill=False, ec="k", ls=":"))
    head = np.array([[m.transforms[i].transform.translation.x, m.transforms[i].transform.translation.y]
                     for _, m in bag["/sim/ground_truth/links"]
                     for i in range(len(m.transforms)) if m.transforms[i].child_frame_id == "head_track"])
    if len(head) == 0 and result.path_xy:
        head = np.array(result.path_xy)
    if len(head):
        ax.plot(head[:, 0], head[:, 1], "-", color="#c8289f", lw=2, label="head (ground truth)")
    targets_msgs = bag["/wbc/targets"]
    if targets_msgs:
        step = max(1, len(targets_msgs) // 60)
        for name, colour in (("head", "#1f77b4"), ("left_hand", "#2ca02c"), ("right_hand", "#ff7f0e")):
            xy = np.array([[getattr(m, name).position.x, getattr(m, name).position.y]
                           for _, m in targets_msgs[::step]])
            ax.plot(xy[:, 0], xy[:, 1], ".", ms=3, color=colour, label=f"wbc/targets {name}")
    plans = bag["/navigation/plan"]
    for _, plan in plans[:: max(1, len(plans) // 8)]:
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in plan.poses])
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "-", color="0.45", lw=0.8)
    if plans:
        ax.plot([], [], "-", color="0.45", lw=0.8, label="navigation/plan (eye poses)")
    sp = trial.start_pose
    ax.annotate("", xy=(sp.x + 0.4 * math.cos(sp.yaw_rad), sp.y + 0.4 * math.sin(sp.yaw_rad)), xytext=(sp.x, sp.y),
                arrowprops=dict(arrowstyle="->", lw=2, color="#0057c8"))
    verdict = "success" if result.success else result.outcome
    ax.set_title(f"{trial.name}: {verdict}, final hand error {result.final_hand_error_m} m", fontsize=9)
    ax.set_xlim(-sx / 2 - 0.2, sx / 2 + 0.2)
    ax.set_ylim(-sy / 2 - 0.2, sy / 2 + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.legend(loc="upper right", fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_media(bag_dir: Path, out_dir: Path, trial, result, video: bool = True, plot: bool = True) -> List[Path]:
    topics = ["/nav_camera/image_raw", "/point_tracker/track", "/arbiter/status", "/wbc/targets",
              "/navigation/plan", "/sim/ground_truth/links"]
    if not video:
        topics.remove("/nav_camera/image_raw")
    bag = read_bag(bag_dir, topics)
    for t in topics:
        bag.setdefault(t, [])
    t_goal = None
    if bag["/arbiter/status"]:
        moving = [t for t, m in bag["/arbiter/status"] if m.phase != 0]
        t_goal = moving[0] if moving else None
    written = []
    if video and bag["/nav_camera/image_raw"]:
        written.append(write_video(bag, out_dir / "video.mp4", t_goal))
    if plot:
        written.append(write_topdown(bag, out_dir / "topdown.png", trial, result))
    return written
