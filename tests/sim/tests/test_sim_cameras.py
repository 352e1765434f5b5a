"""Camera test: the ground-truth centre of each target, projected through camera_info and the camera's
ground-truth pose, lands on the rendered object's pixel centroid (segmentation) within 1.5 px, and the depth image
at that pixel equals the true distance to the object's surface along that pixel's ray within 1 cm."""
from __future__ import annotations

import math

import numpy as np
import pytest

from headsim import render as R
from headsim import scenario as S
from headsim.sim import Simulator
from headsim.views import ray_sphere_depth, target_view

CENTROID_TOLERANCE_PX = 1.5
DEPTH_TOLERANCE_M = 0.01
MIN_VISIBLE_FRACTION = 0.9


def _layouts():
    trials = S.load_all()
    return sorted({(t.room, t.layout) for t in trials}), trials


LAYOUTS, TRIALS = _layouts()


@pytest.fixture(scope="module", params=LAYOUTS, ids=[f"{r}-{l}" for r, l in LAYOUTS])
def scene(request):
    room, layout = request.param
    sim = Simulator(S.for_layout(room, layout), mode="kinematic")
    renderer = R.Renderer(sim.model)
    yield sim, renderer, [t for t in TRIALS if (t.room, t.layout) == (room, layout)]
    renderer.close()


def test_nav_camera_projects_each_target_onto_its_rendering(scene):
    sim, renderer, trials = scene
    assert len(trials) == 4
    for trial in trials:
        sim.scenario = trial
        sim.reset()
        view = target_view(sim, renderer, R.NAV_CAMERA, trial.target)
        assert view.pixels >= MIN_VISIBLE_FRACTION * view.expected_pixels, f"{trial.name}: target hidden"
        assert view.error_px <= CENTROID_TOLERANCE_PX, f"{trial.name}: {view.error_px:.2f} px"


def test_reach_camera_centroid_and_depth(scene):
    """Each target in turn is moved to places spread over the reach camera's view (0.35–1.2 m away)."""
    sim, renderer, trials = scene
    sim.scenario = trials[0]
    sim.reset()
    cam = R.REACH_CAMERA
    fx, fy, cx, cy = R.intrinsics(sim.model, cam)
    pos, rot = R.optical_pose(sim.model, sim.data, cam)
    rng = np.random.default_rng(7)
    home = sim.target_positions()
    for k, name in enumerate(home):
        # A pixel well inside the image, and a distance; the sphere centre goes on that pixel's ray.
        u, v = rng.uniform(80, cam.width - 80), rng.uniform(80, cam.height - 80)
        z = rng.uniform(0.35, 1.2)
        centre = pos + rot @ np.array([(u - cx) / fx * z, (v - cy) / fy * z, z])
        for other, p in home.items():  # the others back on their furniture
            sim.data.mocap_pos[sim.target_mocap[other]] = p
        sim.data.mocap_pos[sim.target_mocap[name]] = centre
        sim.step()  # kinematic step: forward kinematics with the moved target
        view = target_view(sim, renderer, cam, name)
        assert view.pixels >= MIN_VISIBLE_FRACTION * view.expected_pixels, f"{name} hidden"
        assert view.error_px <= CENTROID_TOLERANCE_PX, f"{name}: centroid off by {view.error_px:.2f} px"
        _, depth = renderer.render(sim.data, cam)
        pu, pv = int(round(view.centroid[0])), int(round(view.centroid[1]))
        radius = sim.model.geom_size[sim.model.geom("target/" + name).id][0]
        truth = ray_sphere_depth(sim, cam, np.array([pu, pv], float), centre, radius)
        assert math.isfinite(truth)
        assert abs(float(depth[pv, pu]) - truth) <= DEPTH_TOLERANCE_M, (
            f"{name}: depth {depth[pv, pu]:.4f} m vs true {truth:.4f} m")
    for other, p in home.items():
        sim.data.mocap_pos[sim.target_mocap[other]] = p
