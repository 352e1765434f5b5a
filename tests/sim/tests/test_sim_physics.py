"""The simulator core without DDS: the motor law's torque clamp, joint ranges, furniture contacts."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from headsim import constants as C
from headsim import scenario as S
from headsim.model import SIM_DIR
from headsim.sim import MotorCommand, Simulator

WRIST_PITCH = C.JOINT_NAMES.index("left_wrist_pitch_joint")


def test_motor_torque_is_clamped_to_the_fact_sheet_limit():
    sim = Simulator(S.load("lab_l1_stool_low"), mode="physics", support_band=True)
    cmd = MotorCommand.zero()
    cmd.q[:] = C.STANDING_Q
    cmd.kp[:], cmd.kd[:] = C.REAL_KP, C.REAL_KD
    cmd.q[WRIST_PITCH] = 1.5  # 1.5 rad error × kp 1000 = 1500 N·m asked of a 5 N·m motor
    cmd.kp[WRIST_PITCH] = 1000.0
    sim.set_motor_command(cmd)
    sim.step()
    tau = sim.joint_state()[2]
    assert tau[WRIST_PITCH] == pytest.approx(C.TORQUE_LIMIT_NM[WRIST_PITCH])
    assert np.all(np.abs(tau) <= np.asarray(C.TORQUE_LIMIT_NM) + 1e-9)


def test_kinematic_mode_keeps_joints_in_range_and_passive_motors_still():
    sim = Simulator(S.load("lab_l1_stool_low"), mode="kinematic")
    cmd = MotorCommand.zero()
    cmd.q[:] = 10.0
    sim.set_motor_command(cmd)  # zero gains: passive motors do not move
    sim.step()
    np.testing.assert_allclose(sim.joint_state()[0], C.STANDING_Q)
    cmd.kp[:] = C.REAL_KP
    sim.set_motor_command(cmd)
    sim.step()
    np.testing.assert_allclose(sim.joint_state()[0], sim.joint_range[:, 1])


def test_contacts_with_furniture_are_reported():
    trial = S.load("lab_l1_table_mid")
    sim = Simulator(trial, mode="kinematic")
    sim.step()
    assert sim.furniture_contacts() == []  # the start pose is clear
    table = next(f for f in sim.scene.furniture if f.name == "table_a")
    sim.set_base_pose(np.array([table.pos[0], table.pos[1] + 0.3, 0.793]), np.array([1.0, 0, 0, 0]))
    sim.step()
    hits = sim.furniture_contacts()
    assert hits and all(geom.startswith("furniture/table_a/") for _, geom, _ in hits)


def test_fetch_model_refuses_a_wheel_with_the_wrong_hash(tmp_path):
    fake = tmp_path / "mjlab-1.6.0-py3-none-any.whl"
    fake.write_bytes(b"not the pinned wheel")
    cache = tmp_path / "cache"
    r = subprocess.run([sys.executable, str(SIM_DIR / "fetch_model.py"), "--wheel", str(fake), "--cache-dir",
                        str(cache)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "sha256" in r.stderr and "nothing unpacked" in r.stderr
    assert not cache.exists()


@pytest.mark.parametrize("args, name", [(["--mode", "walking"], "mode"),
                                        (["--ros-args", "-p", "lowstate_rate_hz:=fast"], "lowstate_rate_hz"),
                                        (["--scenario", "no_such_trial"], "scenario")])
def test_a_bad_parameter_stops_the_node_with_one_line_and_exit_code_2(args, name):
    r = subprocess.run([sys.executable, str(SIM_DIR / "headsim" / "__main__.py"), *args], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0], r.stderr


def test_parameters_from_a_ros_params_file(tmp_path):
    from headsim.node import parse_params

    f = tmp_path / "sim.yaml"
    f.write_text("/**:\n  ros__parameters:\n    nav_camera_rate_hz: 5.0\n"
                 "headsim:\n  ros__parameters:\n    mode: kinematic\n    support_band: true\n")
    p = parse_params(["--ros-args", "--params-file", str(f), "-p", "reach_camera_rate_hz:=2.0"])
    assert (p.mode, p.support_band, p.nav_camera_rate_hz, p.reach_camera_rate_hz) == ("kinematic", True, 5.0, 2.0)
    f.write_text("headsim:\n  ros__parameters:\n    lowstate_rate_hz: 1.0e6\n")
    with pytest.raises(ValueError, match="lowstate_rate_hz"):
        parse_params(["--ros-args", "--params-file", str(f)])
