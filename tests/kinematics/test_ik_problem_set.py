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
import fixed_base_problems  # noqa: E402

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


@pytest.mark.parametrize("seed", [fixed_base_problems.SEED, 2026])
def test_fixed_base_set_in_minks_setup_is_solved_and_never_falsely(seed):
    """The issue's setup (fixed_base_problems.py): every answer re-checked with MuJoCo's FK and the URDF
    limits; at least 148 of the 150 reachable targets solved to 1e-3 m / 1e-3 rad, none of the 50
    unreachable ones claimed, every one of them reported unreachable."""
    pytest.importorskip("mujoco")
    g1 = fixed_base_problems.MujocoG1()
    problems = fixed_base_problems.generate(seed, g1.lower, g1.upper, g1.site, g1.body_position)
    code, answers, stderr = kc.run_cli("ik", kc.G1_URDF, [fixed_base_problems.cli_line(p) for p in problems])
    assert code == 0, stderr
    solved = 0
    for problem, answer in zip(problems, answers):
        (target,) = problem["targets"]
        q = np.array([answer["solution"]["joints"][n] for n in kc.G1_MOTOR_JOINT_NAMES])
        assert g1.within(q), problem["id"]
        assert answer["iterations"] <= problem["options"]["max_iterations"]
        p_err, o_err = g1.residuals(q, target)
        if problem["id"].startswith("far"):
            assert answer["status"] == "unreachable", problem["id"]
            continue
        if answer["status"] == "converged":
            assert p_err <= 1e-3 + fixed_base_problems.RECHECK_SLACK, (problem["id"], p_err)
            assert o_err <= 1e-3 + fixed_base_problems.RECHECK_SLACK, (problem["id"], o_err)
            solved += 1
    assert solved >= 148, f"{solved}/150 reachable targets solved"
