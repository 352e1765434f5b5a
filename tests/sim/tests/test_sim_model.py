"""The composed G1 model: motor order, limits and frames agree with the fact sheet and urdf/."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from headsim import constants as C
from headsim import model as M
from headsim import render as R
from headsim import scenario as S
from headsim.sim import Simulator


@pytest.fixture(scope="module")
def sim():
    return Simulator(S.for_layout("lab", "layout_1"), mode="kinematic")


def test_motors_in_unitree_order_with_torque_limits(sim):
    m = sim.model
    assert m.nu == 29
    for i, (name, limit) in enumerate(zip(C.JOINT_NAMES, C.TORQUE_LIMIT_NM)):
        assert m.joint(m.actuator_trnid[i, 0]).name == name
        assert tuple(m.actuator_forcerange[i]) == (-limit, limit)
    # The motor joints are qpos[7:36] in motor order (what the policy and the bridge assume).
    assert list(sim.joint_qpos) == list(range(7, 36))


# mjlab 1.6.0 g1_constants.py: reflected inertia of each joint's motor class (the policy's training model).
EXPECTED_ARMATURE = {"hip_pitch": 0.0101775, "hip_yaw": 0.0101775, "waist_yaw": 0.0101775, "hip_roll": 0.0251019,
                     "knee": 0.0251019, "ankle": 0.0072194, "waist_roll": 0.0072194, "waist_pitch": 0.0072194,
                     "shoulder": 0.0036097, "elbow": 0.0036097, "wrist_roll": 0.0036097, "wrist_pitch": 0.00425,
                     "wrist_yaw": 0.00425}


def test_joint_dynamics_and_contacts_are_those_of_the_policys_training_model(sim):
    m = sim.model
    for name, dof in zip(C.JOINT_NAMES, sim.joint_dof):
        expected = next(v for k, v in EXPECTED_ARMATURE.items() if k in name)
        assert m.dof_armature[dof] == pytest.approx(expected, rel=1e-4), name
        assert m.dof_frictionloss[dof] == 0 and m.dof_damping[dof] == 0, name
    robot = set(sim.robot_bodies)
    colliding = [g for g in range(m.ngeom) if m.geom_bodyid[g] in robot and m.geom_contype[g]]
    feet = [g for g in colliding if "_foot" in m.geom(g).name]
    assert len(feet) == 14
    assert all(m.geom_condim[g] == 3 and m.geom_priority[g] == 1 and m.geom_friction[g][0] == 0.6 for g in feet)
    assert all(m.geom_condim[g] == 1 and m.geom_priority[g] == 0 for g in colliding if g not in feet)


def test_sites_and_cameras_at_the_fact_sheet_positions(sim):
    d = sim.data
    d.qpos[:] = 0
    d.qpos[2], d.qpos[3] = C.STANDING_PELVIS_HEIGHT_M, 1.0
    mujoco.mj_forward(sim.model, d)
    site = lambda n: sim.site_pose(n)[0]  # noqa: E731
    np.testing.assert_allclose(site("head_track"), [0, 0, 1.237], atol=2e-4)
    np.testing.assert_allclose(site("left_hand_track"), [0.319, 0.1532, 0.8882], atol=2e-4)
    np.testing.assert_allclose(site("right_hand_track"), [0.319, -0.1532, 0.8882], atol=2e-4)
    np.testing.assert_allclose(site("head_track") - site("head_link"), [0, 0, 0.444], atol=1e-9)
    pos, rot = R.optical_pose(sim.model, d, R.REACH_CAMERA)
    np.testing.assert_allclose(pos, [0.05366, 0.01753, 1.26687], atol=2e-5)
    pitch = C.REACH_CAMERA_PITCH_DOWN_RAD
    np.testing.assert_allclose(rot[:, 2], [math.cos(pitch), 0, -math.sin(pitch)], atol=1e-6)  # optical z: view
    np.testing.assert_allclose(rot[:, 0], [0, -1, 0], atol=1e-6)  # optical x: image right = robot's right
    pos, rot = R.optical_pose(sim.model, d, R.NAV_CAMERA)
    np.testing.assert_allclose(rot, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-9)  # looks forward, level


def test_camera_info_has_square_pixels_and_the_specified_fields_of_view(sim):
    nav = R.camera_info(sim.model, R.NAV_CAMERA)
    fx, fy = nav["k"][0], nav["k"][4]
    assert fx == pytest.approx(320.0) and fy == pytest.approx(fx)
    assert math.degrees(2 * math.atan(320 / fx)) == pytest.approx(90.0)
    assert math.degrees(2 * math.atan(240 / fy)) == pytest.approx(73.74, abs=0.01)
    reach = R.camera_info(sim.model, R.REACH_CAMERA)
    assert reach["k"][0] == pytest.approx(C.REACH_FX) and reach["k"][4] == pytest.approx(C.REACH_FY)
    assert (reach["width"], reach["height"]) == (640, 480)


URDF = M.REPO_ROOT / "urdf" / "g1_29dof.urdf"


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _urdf_frame_in(parent: str, child: str) -> tuple[np.ndarray, np.ndarray]:
    """Pose of `child` in `parent` through the URDF's fixed joints."""
    import xml.etree.ElementTree as ET

    joints = {}
    for j in ET.parse(URDF).getroot().iter("joint"):
        origin = j.find("origin")
        xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()] if origin is not None else [0, 0, 0]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()] if origin is not None else [0, 0, 0]
        joints[j.find("child").get("link")] = (j.find("parent").get("link"), j.get("type"), np.array(xyz), rpy)
    pos, rot = np.zeros(3), np.eye(3)
    link = child
    while link != parent:
        up, kind, xyz, rpy = joints[link]
        assert kind == "fixed", f"{link} hangs on a {kind} joint"
        r = _rpy_matrix(*rpy)
        pos, rot = r @ pos + xyz, r @ rot
        link = up
    return pos, rot


@pytest.mark.skipif(not URDF.is_file(), reason="urdf/g1_29dof.urdf not present")
@pytest.mark.parametrize("cam", [R.NAV_CAMERA, R.REACH_CAMERA], ids=lambda c: c.name)
def test_camera_frames_equal_the_urdf(sim, cam):
    """The rendered cameras sit exactly at urdf/'s optical frames (what every other node computes with)."""
    d = sim.data
    d.qpos[:] = 0
    d.qpos[3] = 1.0
    mujoco.mj_forward(sim.model, d)
    torso = sim.model.body("torso_link").id
    t_pos, t_rot = d.xpos[torso], d.xmat[torso].reshape(3, 3)
    pos, rot = R.optical_pose(sim.model, d, cam)
    want_pos, want_rot = _urdf_frame_in("torso_link", cam.frame_id)
    np.testing.assert_allclose(t_rot.T @ (pos - t_pos), want_pos, atol=1e-6)
    np.testing.assert_allclose(t_rot.T @ rot, want_rot, atol=1e-6)
