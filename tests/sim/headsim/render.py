"""Offscreen cameras: RGB, aligned depth (metres along the optical axis, REP-118) and segmentation.

One GL context and one MjrContext serve every camera of a model; each `render` is one mjr_render pass that reads
colour and, when asked, depth from the same frame (a second pass only for segmentation). CPU rendering works with
MUJOCO_GL=egl (Mesa llvmpipe) or osmesa. Intrinsics follow from MuJoCo's pinhole model with square pixels:
fy = (H/2)/tan(fovy/2), fx = fy, principal point at the image centre, i.e. cx = (W−1)/2, cy = (H−1)/2 in the
ROS convention where pixel (0, 0) has its centre at (0, 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from . import constants as C
from .model import RENDERED_GROUPS


# MuJoCo camera frame (x right, y up, z back) → optical frame (x right, y down, z forward): rotate π about x.
MJ_CAM_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraSpec:
    name: str  # MuJoCo camera name
    frame_id: str  # ROS optical frame of its images
    width: int
    height: int
    depth: bool


NAV_CAMERA = CameraSpec("nav_camera", "nav_camera_optical_frame", C.NAV_WIDTH, C.NAV_HEIGHT, depth=False)
REACH_CAMERA = CameraSpec("reach_camera", "reach_camera_color_optical_frame", C.REACH_WIDTH, C.REACH_HEIGHT,
                          depth=True)


def intrinsics(model: mujoco.MjModel, cam: CameraSpec) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of the rendering, in pixels."""
    fovy = math.radians(model.cam_fovy[model.camera(cam.name).id])
    fy = cam.height / 2 / math.tan(fovy / 2)
    return fy, fy, (cam.width - 1) / 2, (cam.height - 1) / 2


def camera_info(model: mujoco.MjModel, cam: CameraSpec) -> dict:
    """sensor_msgs/CameraInfo fields (without header stamp). Square pixels: fx == fy; no distortion."""
    fx, fy, cx, cy = intrinsics(model, cam)
    return {"frame_id": cam.frame_id, "width": cam.width, "height": cam.height, "distortion_model": "plumb_bob",
            "d": [0.0] * 5, "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}


def optical_pose(model: mujoco.MjModel, data: mujoco.MjData, cam: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix (columns = optical x, y, z axes) of the camera's optical frame."""
    cid = model.camera(cam.name).id
    rot = data.cam_xmat[cid].reshape(3, 3) @ MJ_CAM_TO_OPTICAL
    return data.cam_xpos[cid].copy(), rot


def project(model, data, cam: CameraSpec, point_world: np.ndarray) -> tuple[np.ndarray, float]:
    """Pixel (u, v) and depth z (metres) of a world point through camera_info and the camera's true pose."""
    pos, rot = optical_pose(model, data, cam)
    p = rot.T @ (np.asarray(point_world) - pos)
    fx, fy, cx, cy = intrinsics(model, cam)
    return np.array([fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy]), float(p[2])


class Renderer:
    """Renders the cameras of one model. Not thread-safe: use it from the thread that created it."""

    def __init__(self, model: mujoco.MjModel, max_geom: int = 2000):
        self.model = model
        width = max(C.NAV_WIDTH, C.REACH_WIDTH)
        height = max(C.NAV_HEIGHT, C.REACH_HEIGHT)
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        # Read depth as 1 at the near plane and 0 at the far plane ("reversed Z"): float precision is then spent
        # where the distances are small (millimetres at a few metres).
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = 0
        for g in RENDERED_GROUPS:
            self._opt.geomgroup[g] = 1
        self._opt.sitegroup[:] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._pert = mujoco.MjvPerturb()
        extent = model.stat.extent
        self._near = np.float32(model.vis.map.znear * extent)
        self._far = np.float32(model.vis.map.zfar * extent)

    def close(self) -> None:
        if self._gl is not None:
            self._ctx.free()
            self._gl.free()
            self._gl = None

    def _draw(self, data, cam: CameraSpec, segmentation: bool):
        self._gl.make_current()
        self._cam.fixedcamid = self.model.camera(cam.name).id
        mujoco.mjv_updateScene(self.model, data, self._opt, self._pert, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segmentation
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segmentation
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        rect = mujoco.MjrRect(0, 0, cam.width, cam.height)
        mujoco.mjr_render(rect, self._scene, self._ctx)
        return rect

    def render(self, data, cam: CameraSpec) -> tuple[np.ndarray, np.ndarray | None]:
        """rgb (H, W, 3) uint8 and, for a depth camera, depth (H, W) float32 metres (z along the optical axis;
        NaN where nothing is hit). Row 0 is the top of the image."""
        rect = self._draw(data, cam, segmentation=False)
        rgb = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
        if not cam.depth:
            mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
            return np.flipud(rgb), None
        buf = np.empty((cam.height, cam.width), dtype=np.float32)
        mujoco.mjr_readPixels(rgb, buf, rect, self._ctx)
        return np.flipud(rgb), np.flipud(self._linear_depth(buf))

    def _linear_depth(self, buf: np.ndarray) -> np.ndarray:
        # Reversed Z (readDepthMap above): window depth d = 1 at the near plane and 0 at the far plane; invert the
        # projection in float64 (float32 loses millimetres at a few metres).
        n, f = self._near, self._far
        c = -(f + n) / (f - n)
        dcoef = -(np.float32(2) * f * n) / (f - n)
        c = np.float32(-0.5) * c - np.float32(0.5)
        dcoef = np.float32(-0.5) * dcoef
        depth = (dcoef / (buf.astype(np.float64) + c)).astype(np.float32)
        depth[buf <= 0.0] = np.nan  # nothing rendered there (beyond the far plane)
        return depth

    def segmentation(self, data, cam: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel (objid, objtype) of the geom seen there; (−1, −1) for background."""
        rect = self._draw(data, cam, segmentation=True)
        rgb = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
        rgb = np.flipud(rgb).astype(np.uint32)
        segid = rgb[..., 0] + (rgb[..., 1] << 8) + (rgb[..., 2] << 16)
        n = self._scene.ngeom
        lut = np.full((n + 1, 2), -1, dtype=np.int32)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0:
                lut[g.segid + 1] = (g.objid, g.objtype)
        segid = np.minimum(segid, n)
        out = lut[segid]
        return out[..., 0], out[..., 1]
