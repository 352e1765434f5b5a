"""What a camera sees of a target: the rendered silhouette (segmentation) against the ground-truth projection.

Used by the scenario generator (is the target visible and unoccluded from the start pose?), by the camera test
(does camera_info + the true camera pose predict the rendering?) and by the picture script.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from . import model as M
from . import render as R


@dataclass
class TargetView:
    pixels: int  # rendered target pixels
    expected_pixels: float  # area of the projected sphere (unoccluded)
    centroid: np.ndarray | None  # (u, v) of the rendered pixels
    projected: np.ndarray  # (u, v) of the true centre through camera_info
    centre_depth_m: float  # z of the true centre in the optical frame

    @property
    def error_px(self) -> float:
        return math.inf if self.centroid is None else float(np.linalg.norm(self.centroid - self.projected))

    def in_image(self, cam: R.CameraSpec, margin_px: float) -> bool:
        u, v = self.projected
        return (self.centre_depth_m > 0 and margin_px <= u <= cam.width - 1 - margin_px
                and margin_px <= v <= cam.height - 1 - margin_px)


def target_geom_id(model: mujoco.MjModel, target: str) -> int:
    return model.geom(M.TARGET_PREFIX + target).id


def target_view(sim, renderer: R.Renderer, cam: R.CameraSpec, target: str) -> TargetView:
    m, d = sim.model, sim.data
    gid = target_geom_id(m, target)
    objid, objtype = renderer.segmentation(d, cam)
    mask = (objid == gid) & (objtype == int(mujoco.mjtObj.mjOBJ_GEOM))
    centre = d.geom_xpos[gid]
    projected, z = R.project(m, d, cam, centre)
    fx, fy, _, _ = R.intrinsics(m, cam)
    radius = m.geom_size[gid][0]
    expected = math.pi * (fx * radius / z) ** 2 if z > 0 else 0.0
    n = int(mask.sum())
    centroid = None
    if n:
        vs, us = np.nonzero(mask)
        centroid = np.array([us.mean(), vs.mean()])
    return TargetView(pixels=n, expected_pixels=expected, centroid=centroid, projected=projected,
                      centre_depth_m=z)


def ray_sphere_depth(sim, cam: R.CameraSpec, pixel: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """True z-depth (optical frame) of the first hit of the ray through `pixel` on a sphere; NaN on a miss."""
    pos, rot = R.optical_pose(sim.model, sim.data, cam)
    fx, fy, cx, cy = R.intrinsics(sim.model, cam)
    ray = np.array([(pixel[0] - cx) / fx, (pixel[1] - cy) / fy, 1.0])  # z = 1: t is the z-depth
    c = rot.T @ (np.asarray(centre) - pos)
    a, b, cc = ray @ ray, -2 * ray @ c, c @ c - radius ** 2
    disc = b * b - 4 * a * cc
    if disc < 0:
        return math.nan
    return float((-b - math.sqrt(disc)) / (2 * a))
