"""The seeded 200-problem G1 reach set (ik_problems.py) through `head-kinematics ik`: every answer within the
joint limits (checked against the URDF limits here, not only the solver's own flag), reachable targets
converge within tolerance, far targets are reported unreachable. Timing lives in bench_ik_vs_mink.py.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import kin_common as kc  # noqa: E402
import ik_problems  # noqa: E402

pin = pytest.importorskip("pinocchio")


def test_problem_set_statuses_and_limits():
    model = pin.buildModelFromUrdf(str(kc.G1_URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    lower, upper = kc.joint_limits(model, kc.G1_MOTOR_JOINT_NAMES)
    fid = {f: model.getFrameId(f) for f in ("left_hand_track", "right_hand_track")}

    def fk_site(q29, frame):
        q = pin.neutral(model)
        q[0:3] = ik_problems.PELVIS_START
        for name, v in zip(kc.G1_MOTOR_JOINT_NAMES, q29):
            q[model.joints[model.getJointId(name)].idx_q] = v
        pin.framesForwardKinematics(model, data, q)
        placement = data.oMf[fid[frame]]
        quat = pin.Quaternion(placement.rotation)
        return placement.translation.copy(), np.array([quat.x, quat.y, quat.z, quat.w])

    problems = ik_problems.generate(lower, upper, fk_site)
    assert len(problems) == 200
    code, answers, stderr = kc.run_cli("ik", kc.G1_URDF, problems)
    assert code == 0, stderr
    assert len(answers) == len(problems)
    converged = 0
    for problem, answer in zip(problems, answers):
        assert answer["id"] == problem["id"]
        joints = np.array([answer["solution"]["joints"][n] for n in kc.G1_MOTOR_JOINT_NAMES])
        assert np.all(joints >= lower) and np.all(joints <= upper), problem["id"]
        assert answer["within_limits"]
        if problem["id"].startswith("reach"):
            if answer["status"] == "converged":
                converged += 1
                assert answer["position_residual_m"] <= 1e-3
                assert answer["orientation_residual_rad"] <= 1e-2
        else:
            assert answer["status"] == "unreachable", problem["id"]
            assert answer["position_residual_m"] > 0.5
    assert converged >= 95, f"{converged}/100 reachable problems converged"
