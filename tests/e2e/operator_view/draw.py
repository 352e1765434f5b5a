"""The operator view drawn from a :class:`Snapshot`: the project's stand-in for the rviz2 / Foxglove layouts of
``launch_configs/views/`` where neither viewer can run.

Panels (same content as the viewer layouts):
- navigation image with the tracked goal (a ring when visible, a cross at the predicted pixel when lost);
- reach camera colour image (with the reaching goal pixel when the arbiter sent one);
- top-down view in ``world``: furniture of the simulated trial (when the bag names it on ``sim/trial``), the
  robot's frames and links, the head's path, ``navigation/plan`` (eye poses with their heading), the three
  ``wbc/targets`` (head, left hand, right hand) and the true target of the simulation;
- state: ``g1_bridge/state``, ``arbiter/status`` (phase, detail, distance) and distance-to-goal over time with
  the phases shaded.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import numpy as np
from PIL import Image, ImageDraw

from .bagdata import PHASES, Snapshot, Track

TRACK_RADIUS_PX = 10
TRACK_VISIBLE_RGB = (0, 255, 90)
TRACK_LOST_RGB = (255, 40, 40)
REACH_GOAL_RGB = (255, 200, 0)
TARGET_COLOURS = {"head": "#1f77b4", "left_hand": "#2ca02c", "right_hand": "#d62728"}
PHASE_COLOURS = {"IDLE": "#dddddd", "NAVIGATING": "#9ec5ff", "TRANSITION": "#ffd58a", "REACHING": "#d3b3f0",
                 "SUCCEEDED": "#9be3a9", "FAILED": "#f3a0a0", "STOPPED": "#f3a0a0"}
HEADING_ARROW_M = 0.25
VIEW_MARGIN_M = 0.8
#: Edge of the zoomed top-down view around the robot.
ZOOM_M = 2.5


def annotate_nav(image: np.ndarray, track: Optional[Track]) -> Image.Image:
    """The navigation image with the tracked goal drawn on it."""
    img = Image.fromarray(image)
    if track is None:
        return img
    g = ImageDraw.Draw(img)
    x, y, r = track.x, track.y, TRACK_RADIUS_PX
    if track.visible:
        g.ellipse([x - r, y - r, x + r, y + r], outline=TRACK_VISIBLE_RGB, width=3)
        g.line([x - 2 * r, y, x - r, y], fill=TRACK_VISIBLE_RGB, width=2)
        g.line([x + r, y, x + 2 * r, y], fill=TRACK_VISIBLE_RGB, width=2)
        g.line([x, y - 2 * r, x, y - r], fill=TRACK_VISIBLE_RGB, width=2)
        g.line([x, y + r, x, y + 2 * r], fill=TRACK_VISIBLE_RGB, width=2)
    else:
        g.line([x - r, y - r, x + r, y + r], fill=TRACK_LOST_RGB, width=3)
        g.line([x - r, y + r, x + r, y - r], fill=TRACK_LOST_RGB, width=3)
    label = f"query {track.query_id} {'visible' if track.visible else 'lost'} c={track.confidence:.2f}"
    g.text((x + r + 4, y - r - 12), label, fill=TRACK_VISIBLE_RGB if track.visible else TRACK_LOST_RGB)
    return img


def annotate_reach(image: np.ndarray, goal_px) -> Image.Image:
    img = Image.fromarray(image)
    if goal_px is not None:
        g = ImageDraw.Draw(img)
        x, y, r = goal_px[0], goal_px[1], TRACK_RADIUS_PX
        g.rectangle([x - r, y - r, x + r, y + r], outline=REACH_GOAL_RGB, width=3)
    return img


def _furniture(ax, trial: str) -> Optional[tuple]:
    """Draws the simulated trial's room and furniture; the room's half extents, or None when unknown."""
    if not trial:
        return None
    try:
        from matplotlib.patches import Polygon
        from headsim import model as sim_model
        from headsim import scenario as scenarios

        tr = scenarios.load(trial)
        room = sim_model.load_room(tr.room)
        items = room.layout(tr.layout)["furniture"]
    except Exception:  # a bag from another simulator or the robot: no plan of the room
        return None
    sx, sy = room.size_m
    ax.add_patch(Polygon([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]],
                         closed=True, fill=False, lw=2, ec="0.3"))
    for item in items:
        f = sim_model.parse_furniture(item)
        rgba = sim_model.FURNITURE_RGBA[f.kind]
        ax.add_patch(Polygon(f.corners_xy, closed=True, fc=rgba[:3], ec="0.3", alpha=0.6))
        ax.text(*f.pos[:2], f"{f.name}\n{f.size[2]:.2f} m", ha="center", va="center", fontsize=5, clip_on=True)
    return sx / 2, sy / 2


def _arrow(ax, x, y, yaw, colour, length=HEADING_ARROW_M, lw=1.5):
    ax.annotate("", xy=(x + length * math.cos(yaw), y + length * math.sin(yaw)), xytext=(x, y),
                arrowprops=dict(arrowstyle="->", lw=lw, color=colour))


def topdown(ax, s: Snapshot, zoom_m: Optional[float] = None) -> None:
    """The world from above; ``zoom_m``: a square of that size around the robot instead of the whole room."""
    room = _furniture(ax, s.trial)
    pts = []
    if len(s.head_path):
        ax.plot(s.head_path[:, 0], s.head_path[:, 1], "-", color="#c8289f", lw=1.5, label="head path")
        pts.append(s.head_path[:, :2])
    if s.frames:
        for parent, child in s.frame_edges:
            if parent == "world":  # the localisation edge, not a link of the robot
                continue
            a, b = s.frames[parent], s.frames[child]
            ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.25", lw=1)
        xy = np.array([p[:2] for f, p in s.frames.items() if f != "world"])
        ax.plot(xy[:, 0], xy[:, 1], "o", color="0.1", ms=3, label=f"robot links ({s.frames_source})")
        pts.append(xy)
    if s.plan:
        xy = np.array([p.position[:2] for p in s.plan])
        ax.plot(xy[:, 0], xy[:, 1], "o-", color="#ff8c00", ms=3, lw=1, label="navigation/plan")
        for p in s.plan:
            _arrow(ax, p.position[0], p.position[1], p.yaw, "#ff8c00", length=0.12, lw=0.8)
        pts.append(xy)
    for name, pose in s.targets.items():
        c = TARGET_COLOURS[name]
        ax.plot(*pose.position[:2], "s" if name == "head" else "^", color=c, ms=8, mec="k",
                label=f"wbc/targets {name} (z {pose.position[2]:.2f})")
        _arrow(ax, pose.position[0], pose.position[1], pose.yaw, c)
        pts.append(pose.position[None, :2])
    for name, p in s.true_targets.items():
        if not s.trial or name in s.trial:
            ax.plot(p[0], p[1], "*", color="gold", ms=14, mec="k", label=f"target {name} (z {p[2]:.2f})")
            pts.append(p[None, :2])
    centre = _robot_centre(s)
    if zoom_m is not None and centre is not None:
        ax.set_xlim(centre[0] - zoom_m / 2, centre[0] + zoom_m / 2)
        ax.set_ylim(centre[1] - zoom_m / 2, centre[1] + zoom_m / 2)
    elif room is not None:
        hx, hy = room
        ax.set_xlim(-hx - 0.2, hx + 0.2)
        ax.set_ylim(-hy - 0.2, hy + 0.2)
    elif pts:
        allxy = np.concatenate(pts)
        lo, hi = allxy.min(axis=0) - VIEW_MARGIN_M, allxy.max(axis=0) + VIEW_MARGIN_M
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.grid(True, lw=0.3)
    if zoom_m is not None and ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=6, framealpha=0.75)
    ax.set_title(f"around the robot ({zoom_m:g} m)" if zoom_m else "top-down (world)", fontsize=9)


def _robot_centre(s: Snapshot) -> Optional[np.ndarray]:
    """Where to centre a zoomed view: the head target, else the head's last position, else the pelvis."""
    if "head" in s.targets:
        return s.targets["head"].position[:2]
    if len(s.head_path):
        return s.head_path[-1][:2]
    if "pelvis" in s.frames:
        return s.frames["pelvis"][:2]
    return None


def state_panel(ax_text, ax_plot, s: Snapshot) -> None:
    ax_text.axis("off")
    lines = [f"t = {s.t_s:.2f} s of {s.duration_s:.2f} s" + (f"    trial {s.trial}" if s.trial else ""),
             f"g1_bridge/state: {s.bridge_state or '(none)'}",
             f"arbiter/status: {s.phase or '(none)'}"
             + (f", {s.distance_m:.2f} m to go" if s.distance_m is not None else ""),
             f"    {s.detail}" if s.detail else "",
             f"wbc/targets from: {s.targets_source or '(none)'}"]
    ax_text.text(0.0, 1.0, "\n".join(line for line in lines if line), va="top", ha="left", family="monospace",
                 fontsize=8, transform=ax_text.transAxes)
    h = s.status_history
    if h:
        t = [x[0] for x in h]
        d = [x[2] for x in h]
        for i, (t0, phase, _) in enumerate(h):
            t1 = h[i + 1][0] if i + 1 < len(h) else s.duration_s
            ax_plot.axvspan(t0, t1, color=PHASE_COLOURS.get(phase, "#eeeeee"), lw=0)
        ax_plot.plot(t, d, "-", color="k", lw=1)
        seen = []
        for _, phase, _ in h:
            if phase not in seen:
                seen.append(phase)
        from matplotlib.patches import Patch

        ax_plot.legend(handles=[Patch(color=PHASE_COLOURS.get(p, "#eeeeee"), label=p) for p in seen],
                       fontsize=6, loc="upper right")
    ax_plot.axvline(s.t_s, color="r", lw=1)
    ax_plot.set_xlabel("t (s)")
    ax_plot.set_ylabel("arbiter distance (m)")
    ax_plot.set_title("arbiter/status", fontsize=9)
    ax_plot.grid(True, lw=0.3)


def _image_panel(ax, img: Optional[Image.Image], title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.axis("off")
    if img is None:
        ax.text(0.5, 0.5, "no image in the bag", ha="center", va="center", transform=ax.transAxes)
    else:
        ax.imshow(img)


def render(s: Snapshot, out: Path, dpi: int = 100) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 9), dpi=dpi)
    grid = fig.add_gridspec(2, 3, height_ratios=[1.0, 0.8], width_ratios=[1, 1, 1.0])
    nav = annotate_nav(s.nav_image, s.track) if s.nav_image is not None else None
    reach = annotate_reach(s.reach_image, s.reaching_goal_px) if s.reach_image is not None else None
    _image_panel(fig.add_subplot(grid[0, 0]), nav, "nav_camera/image_raw + point_tracker/track")
    _image_panel(fig.add_subplot(grid[0, 1]), reach, "reach_camera/color/image_raw")
    topdown(fig.add_subplot(grid[0, 2]), s)
    topdown(fig.add_subplot(grid[1, 2]), s, zoom_m=ZOOM_M)
    state_panel(fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1]), s)
    fig.suptitle(f"HEAD operator view — {Path(s.bag).name} at {s.t_s:.2f} s", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
