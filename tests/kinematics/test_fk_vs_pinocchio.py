"""Forward kinematics and centre of mass of the Rust `kinematics` crate (through `head-kinematics fk`)
against Pinocchio, for 1000 seeded random configurations within the joint limits and random root poses.

Run: .venv/bin/python -m pytest tests/kinematics/test_fk_vs_pinocchio.py
"""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import kin_common as kc  # noqa: E402

pin = pytest.importorskip("pinocchio")

CONFIGURATIONS = 1000
POSITION_TOLERANCE_M = 1e-6
ORIENTATION_TOLERANCE_RAD = 1e-6
COM_TOLERANCE_M = 1e-6


def compare(urdf, seed):
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    data = model.createData()
    joint_names = [n for n in model.names[2:]]  # universe, root_joint, then the URDF joints
    lower, upper = kc.joint_limits(model, joint_names)
    rng = np.random.default_rng(seed)
    states, pin_qs = [], []
    for _ in range(CONFIGURATIONS):
        joints = rng.uniform(lower, upper)
        position = rng.uniform(-2.0, 2.0, size=3)
        quat = kc.random_quaternion_xyzw(rng)
        q = pin.neutral(model)
        q[0:3], q[3:7] = position, quat  # Pinocchio's free flyer: x y z, then quaternion x y z w
        for name, value in zip(joint_names, joints):
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin_qs.append(q)
        states.append({"base": {"position": position.tolist(), "orientation": quat.tolist()},
                       "joints": dict(zip(joint_names, joints.tolist()))})
    code, answers, stderr = kc.run_cli("fk", urdf, states)
    assert code == 0, stderr
    assert len(answers) == CONFIGURATIONS
    bodies = [f for f in model.frames if f.type == pin.FrameType.BODY]
    assert len(bodies) > 30
    worst_position, worst_orientation, worst_com = 0.0, 0.0, 0.0
    for q, answer in zip(pin_qs, answers):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        com = pin.centerOfMass(model, data, q)
        frames = answer["frames"]
        for f in bodies:
            placement = data.oMf[model.getFrameId(f.name)]
            rust = frames[f.name]
            worst_position = max(worst_position, np.linalg.norm(np.array(rust["position"]) - placement.translation))
            x, y, z, w = rust["orientation"]
            rotation = pin.Quaternion(w, x, y, z).toRotationMatrix()
            worst_orientation = max(worst_orientation, np.linalg.norm(pin.log3(placement.rotation.T @ rotation)))
        worst_com = max(worst_com, np.linalg.norm(np.array(answer["com"]) - com))
    return len(bodies), worst_position, worst_orientation, worst_com


@pytest.mark.parametrize("urdf", [kc.REFERENCE_URDF, kc.G1_URDF], ids=["unitree_reference", "head_g1_29dof"])
def test_fk_and_com_match_pinocchio(urdf):
    if not Path(urdf).exists():
        pytest.skip(f"{urdf} not present")
    links, position, orientation, com = compare(urdf, seed=2025)
    print(f"{urdf.name}: {links} links x {CONFIGURATIONS} configurations: worst position {position:.2e} m, "
          f"orientation {orientation:.2e} rad, CoM {com:.2e} m")
    assert position < POSITION_TOLERANCE_M
    assert orientation < ORIENTATION_TOLERANCE_RAD
    assert com < COM_TOLERANCE_M


def test_head_urdf_keeps_the_reference_kinematics():
    """Every link of Unitree's description sits where it does in ours (only collision shapes and frames differ)."""
    if not kc.REFERENCE_URDF.exists():
        pytest.skip("reference URDF not present")
    rng = np.random.default_rng(3)
    reference = pin.buildModelFromUrdf(str(kc.REFERENCE_URDF))
    lower, upper = kc.joint_limits(reference, kc.G1_MOTOR_JOINT_NAMES)
    states = [{"q": rng.uniform(lower, upper).tolist()} for _ in range(50)]
    _, ref_answers, _ = kc.run_cli("fk", kc.REFERENCE_URDF, states)
    _, our_answers, _ = kc.run_cli("fk", kc.G1_URDF, states)
    for ref, ours in zip(ref_answers, our_answers):
        for name, pose in ref["frames"].items():
            assert np.allclose(pose["position"], ours["frames"][name]["position"], atol=1e-12), name
        assert np.allclose(ref["com"], ours["com"], atol=1e-12)
    for frame in ["head_track", "left_hand_track", "right_hand_track", "nav_camera_optical_frame",
                  "reach_camera_color_optical_frame", "imu_in_torso", "imu_in_pelvis"]:
        assert frame in our_answers[0]["frames"]


def test_bad_lines_are_reported_and_the_rest_answered():
    lines = [{"q": [0.0] * 29}, {"q": [0.0] * 3}, {"joints": {"no_such_joint": 1.0}},
             {"base": {"position": [0, 0, 0], "orientation": [0, 0, 0, 2]}}, {"q": [0.0] * 29}]
    code, answers, _ = kc.run_cli("fk", kc.G1_URDF, lines)
    assert code == 1
    assert [("error" in a) for a in answers] == [False, True, True, True, False]
    assert answers[1]["line"] == 2
