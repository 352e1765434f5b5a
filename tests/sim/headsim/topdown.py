"""Top-down plan of a trial (PIL): walls, furniture footprints with their heights, the target, the start pose with
the navigation camera's field of view, and optionally the path the robot walked (for the benchmark's plots)."""
from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from . import constants as C
from . import model as M

PIXELS_PER_M = 80
MARGIN_PX = 30
FOV_RAY_M = 1.5


def draw(scene: M.BuiltScene, start_xy_yaw: tuple[float, float, float], target_name: str,
         path_xy: np.ndarray | None = None, title: str = "") -> Image.Image:
    sx, sy = scene.room.size_m
    w, h = int(sx * PIXELS_PER_M) + 2 * MARGIN_PX, int(sy * PIXELS_PER_M) + 2 * MARGIN_PX
    img = Image.new("RGB", (w, h), (250, 250, 250))
    g = ImageDraw.Draw(img)

    def px(x: float, y: float) -> tuple[float, float]:  # world (x right, y up) → image
        return MARGIN_PX + (x + sx / 2) * PIXELS_PER_M, MARGIN_PX + (sy / 2 - y) * PIXELS_PER_M

    g.rectangle([px(-sx / 2, sy / 2), px(sx / 2, -sy / 2)], fill=(225, 225, 228), outline=(40, 40, 40), width=4)
    for f in scene.furniture:
        colour = tuple(int(255 * c) for c in M.FURNITURE_RGBA[f.kind][:3])
        g.polygon([px(*c) for c in f.corners_xy], fill=colour, outline=(30, 30, 30))
        cx, cy = px(*f.pos)
        g.text((cx - 18, cy - 6), f"{f.name} {f.size[2]:.2f}m", fill=(0, 0, 0))
    for t in scene.targets:
        r = max(4, t.radius_m * PIXELS_PER_M)
        cx, cy = px(*t.pos[:2])
        chosen = t.name == target_name
        g.ellipse([cx - r, cy - r, cx + r, cy + r], fill=tuple(int(255 * c) for c in t.rgba[:3]),
                  outline=(0, 0, 0), width=3 if chosen else 1)
        if chosen:
            g.text((cx + r + 2, cy - 6), f"{t.name} z={t.pos[2]:.2f}", fill=(0, 0, 0))
    chosen = next((t for t in scene.targets if t.name == target_name), None)
    if chosen is not None:  # the straight line from the start to the target, for orientation
        g.line([px(*start_xy_yaw[:2]), px(*chosen.pos[:2])], fill=(150, 150, 150), width=1)
    if path_xy is not None and len(path_xy) > 1:
        g.line([px(*p) for p in path_xy], fill=(200, 40, 160), width=3)
    x, y, yaw = start_xy_yaw
    half_fov = math.atan(C.NAV_WIDTH / 2 / C.NAV_FX)
    for a in (yaw - half_fov, yaw + half_fov):
        g.line([px(x, y), px(x + FOV_RAY_M * math.cos(a), y + FOV_RAY_M * math.sin(a))], fill=(0, 120, 255), width=2)
    r = 0.2 * PIXELS_PER_M
    cx, cy = px(x, y)
    g.ellipse([cx - r, cy - r, cx + r, cy + r], outline=(0, 90, 200), width=3)
    g.line([px(x, y), px(x + 0.35 * math.cos(yaw), y + 0.35 * math.sin(yaw))], fill=(0, 90, 200), width=4)
    if title:
        g.text((MARGIN_PX, 8), title, fill=(0, 0, 0))
    return img
