"""Physics mode against the trained locomotion policy (holosoma-inference 0.1.3, tests/sim/fetch_policy.py): the
simulator's IMU and joint conventions are the policy's, and the policy stands, walks and turns without a fall on
the simulator's own outputs (tests/sim/scripts/walk_policy.py, CI-sized)."""
from __future__ import annotations

import importlib.util
import math
import sys

import mujoco
import numpy as np
import pytest

from headsim import constants as C
from headsim import scenario as S
from headsim.model import SIM_DIR
from headsim.sim import Simulator

_spec = importlib.util.spec_from_file_location("headsim_walk_policy", SIM_DIR / "scripts" / "walk_policy.py")
W = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = W  # its dataclasses look their module up
_spec.loader.exec_module(W)

needs_policy = pytest.mark.skipif(not (W.POLICY_DIR / W.POLICIES["ppo"]).is_file(),
                                  reason=f"no locomotion policy in {W.POLICY_DIR}: run tests/sim/fetch_policy.py")


def test_imu_quaternion_is_wxyz_and_gyro_is_in_the_pelvis_frame():
    sim = Simulator(S.load("lab_l1_stool_low"), mode="physics")
    sim.reset(C.LOCO_DEFAULT_Q, C.LOCO_PELVIS_HEIGHT_M)
    pitch, yaw = 0.3, 1.0  # pelvis pitched nose-down by 0.3 rad, heading 1 rad
    q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qp = np.array([math.cos(pitch / 2), 0, math.sin(pitch / 2), 0])
    w1, v1, w2, v2 = q[0], q[1:], qp[0], qp[1:]
    sim.data.qpos[3:7] = np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)]
    sim.data.qvel[3:6] = [0.1, -0.2, 0.3]  # free joint: angular velocity in the body frame
    mujoco.mj_forward(sim.model, sim.data)  # sensors of this state
    quat, gyro, _ = sim.imu()
    np.testing.assert_allclose(quat, sim.data.qpos[3:7])
    assert W.yaw_of(quat) == pytest.approx(yaw, abs=1e-3)
    rot = sim.data.xmat[sim.pelvis_id].reshape(3, 3)
    np.testing.assert_allclose(gyro, sim.data.qvel[3:6], atol=1e-9)  # IMU site has the pelvis's orientation
    g_body = W.projected_gravity(quat)
    np.testing.assert_allclose(g_body, rot.T @ [0, 0, -1], atol=1e-9)
    assert g_body[0] == pytest.approx(math.sin(pitch), abs=1e-9)  # nose down: gravity along body +x
    assert W.obs_slice("projected_gravity") == slice(95, 98) and W.obs_slice("actions") == slice(0, 29)


@needs_policy
def test_the_observation_is_laid_out_as_the_network_reads_it():
    net = W.LocomotionPolicy(W.policy_path("ppo"))
    q, dq = np.asarray(C.LOCO_DEFAULT_Q) + 0.01, np.full(29, 2.0)
    quat, gyro = np.array([1.0, 0, 0, 0]), np.array([0.4, 0.8, 1.2])
    net.update_phase(np.array([0.5, 0.0, 0.0]))  # walking from the start: (0, π) advanced by one tick
    obs = net.observation(q, dq, quat, gyro, np.array([0.5, -0.1, 0.3]))[0]
    assert obs.shape == (100,) and obs.dtype == np.float32
    sl = W.obs_slice
    np.testing.assert_allclose(obs[sl("base_ang_vel")], [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(obs[sl("command_ang_vel")], [0.3])
    np.testing.assert_allclose(obs[sl("command_lin_vel")], [0.5, -0.1], rtol=1e-6)
    np.testing.assert_allclose(obs[sl("dof_pos")], 0.01, rtol=1e-4)
    np.testing.assert_allclose(obs[sl("dof_vel")], 0.1, rtol=1e-6)
    np.testing.assert_allclose(obs[sl("projected_gravity")], [0, 0, -1])
    dt = 2 * math.pi * 0.02
    np.testing.assert_allclose(obs[sl("sin_phase")], np.sin([dt, -math.pi + dt]), atol=1e-6)
    np.testing.assert_allclose(obs[sl("cos_phase")], np.cos([dt, -math.pi + dt]), atol=1e-6)
    net.update_phase(np.zeros(3))
    np.testing.assert_allclose(net.phase, [math.pi, math.pi])  # standing
    net.update_phase(np.array([0.0, 0.0, 0.5]))
    np.testing.assert_allclose(net.phase, [0.0, math.pi])  # walking again restarts the gait


@needs_policy
def test_the_policy_stands_walks_and_turns_without_a_fall():
    run = W.walk("ppo", "lab_l1_stool_low", stand_s=3.0, walk_s=3.0, turn_s=2.0, stop_s=0.0, vx=0.5, yaw_rate=0.5)
    lines = "\n".join(s.line() for s in run.segments)
    assert not run.fell, f"fell at {run.fell_at_s} s\n{lines}"
    stand, walk, turn = run.segment("stand"), run.segment("walk"), run.segment("turn")
    assert stand.min_height_m > 0.7 and stand.max_tilt_deg < 10 and stand.distance_m < 0.1, lines
    assert walk.forward_m > 0.6, lines
    assert turn.yaw_deg > 30, lines


@needs_policy
def test_the_policy_takes_over_from_the_simulators_startup_pose():
    """sim.reset()'s straight-legged startup pose (not the policy's knees-bent default): the policy settles it."""
    run = W.walk("ppo", "lab_l1_stool_low", stand_s=3.0, walk_s=0.0, turn_s=0.0, stop_s=0.0, start="startup")
    stand = run.segment("stand")
    assert not run.fell and stand.min_height_m > 0.7 and stand.max_tilt_deg < 10, stand.line()
