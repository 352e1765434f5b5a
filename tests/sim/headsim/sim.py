"""The simulator core without DDS: one trial's model and state, the motor PD law, the two modes.

- `physics`: full dynamics. Every physics step each motor applies tau = kp (q_des − q) + kd (dq_des − dq) + tau_ff,
  clamped to the fact sheet's torque limit, like the motor drivers do with the gains of the last LowCmd. The optional
  support band (off by default) is a spring-damper that holds the pelvis at its start pose, like an elastic band
  from a gantry.
- `kinematic`: no dynamics. Joints whose motor has kp > 0 are set to the commanded q (clamped to the joint range;
  zero-gain and damping-only motors hold still) and the pelvis to the last `sim/base_pose_command`; velocities are
  finite differences. Contacts are still detected (for collisions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from . import constants as C
from . import model as M
from .scenario import Scenario

MODES = ("physics", "kinematic")
GRAVITY_MPS2 = 9.81

# Support band: stiff enough to carry the 35 kg robot with a few centimetres of sag, critically-ish damped.
BAND_STIFFNESS_N_PER_M = 8000.0
BAND_DAMPING_NS_PER_M = 600.0
BAND_ROT_STIFFNESS_NM_PER_RAD = 800.0
BAND_ROT_DAMPING_NMS_PER_RAD = 60.0


@dataclass
class MotorCommand:
    """The last accepted LowCmd for the 29 body motors (motor order)."""
    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray

    @classmethod
    def zero(cls) -> "MotorCommand":
        z = np.zeros(C.NUM_BODY_MOTORS)
        return cls(z.copy(), z.copy(), z.copy(), z.copy(), z.copy())


def yaw_to_quat_wxyz(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class Simulator:
    def __init__(self, scenario: Scenario, mode: str = "physics", support_band: bool = False,
                 timestep_s: float = C.PHYSICS_TIMESTEP_S, gantry_release_s: float = 0.0):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
        if not (math.isfinite(gantry_release_s) and gantry_release_s >= 0.0):
            raise ValueError(f"gantry_release_s must be >= 0, not {gantry_release_s}")
        self.mode = mode
        self.support_band = support_band
        # The gantry (physics, gantry_release_s > 0): each reset starts in the locomotion policy's default pose
        # with the support band holding the pelvis, as a real G1 hangs in its gantry while it is switched on and
        # armed; once the leg motors have been stiff (kp > 0) for gantry_release_s of sim time the band lets go,
        # as an operator lowers the robot onto its feet. Zero-gain commands before that leave it hanging.
        self.gantry_release_s = gantry_release_s
        self.gantry_holding = False
        self._stiff_legs_s = 0.0
        self.timestep_s = timestep_s
        self.steps = 0  # steps since start, monotonic across resets: sim_time_s is steps x timestep_s, not a sum
        self.sim_time_s = 0.0  # monotonic across resets (what /clock publishes)
        self.load(scenario)

    # ---------------------------------------------------------------- trial handling
    def load(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.scene = M.build(scenario.room, scenario.layout, self.timestep_s)
        m = self.model = self.scene.model
        self.data = mujoco.MjData(m)
        self.joint_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in C.JOINT_NAMES])
        self.joint_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in C.JOINT_NAMES])
        self.joint_range = np.array([m.jnt_range[m.joint(n).id] for n in C.JOINT_NAMES])
        self.torque_limit = np.asarray(C.TORQUE_LIMIT_NM, dtype=float)
        self.pelvis_id = m.body("pelvis").id
        self.robot_bodies = [b for b in range(m.nbody) if m.body_rootid[b] == self.pelvis_id]
        self.furniture_geoms = {g: m.geom(g).name for g in range(m.ngeom)
                                if m.geom(g).name.startswith(M.FURNITURE_PREFIX)}
        robot = set(self.robot_bodies)
        self.robot_geom = np.array([m.geom_bodyid[g] in robot for g in range(m.ngeom)])
        self.furniture_mask = np.array([g in self.furniture_geoms for g in range(m.ngeom)])
        self.sensor_adr = {n: m.sensor_adr[m.sensor(n).id] for n in ("imu_ang_vel", "imu_lin_acc")}
        self.target_mocap = {t.name: m.body_mocapid[m.body(M.TARGET_PREFIX + t.name).id] for t in self.scene.targets}
        self.reset_for_trial()

    def reset(self, joint_q=None, pelvis_height_m: float | None = None) -> None:
        """Back to the trial's start: standing pose at the start pose, zero velocity, zero command.

        `joint_q` (motor order) and `pelvis_height_m` replace the startup pose (C.STANDING_Q at 0.793 m), e.g.
        C.LOCO_DEFAULT_Q at C.LOCO_PELVIS_HEIGHT_M for the locomotion policy; the command's q is that pose."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = np.asarray(C.STANDING_Q if joint_q is None else joint_q, dtype=float)
        height = C.STANDING_PELVIS_HEIGHT_M if pelvis_height_m is None else float(pelvis_height_m)
        start = self.scenario.start_pose
        d.qpos[0:3] = [start.x, start.y, height]
        d.qpos[3:7] = yaw_to_quat_wxyz(start.yaw_rad)
        d.qpos[self.joint_qpos] = q
        cmd = MotorCommand.zero()
        cmd.q[:] = q
        self.set_motor_command(cmd)
        self.base_pose_cmd = (d.qpos[0:3].copy(), d.qpos[3:7].copy())
        self.band_anchor = (d.qpos[0:3].copy(), d.qpos[3:7].copy())
        self.tau_applied = np.zeros(C.NUM_BODY_MOTORS)
        self._prev_qpos = d.qpos.copy()
        self.gantry_holding = self.mode == "physics" and self.gantry_release_s > 0.0
        self._stiff_legs_s = 0.0
        mujoco.mj_forward(m, d)

    def reset_for_trial(self) -> None:
        """A trial's start: in the gantry (the policy's default pose) when the gantry is on, else standing."""
        if self.mode == "physics" and self.gantry_release_s > 0.0:
            self.reset(joint_q=C.LOCO_DEFAULT_Q, pelvis_height_m=C.LOCO_PELVIS_HEIGHT_M)
        else:
            self.reset()

    # ---------------------------------------------------------------- inputs
    def set_motor_command(self, cmd: MotorCommand) -> None:
        self.command = cmd
        self.model.actuator_biasprm[:, 1] = -cmd.kp
        self.model.actuator_biasprm[:, 2] = -cmd.kd

    def set_base_pose(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Pelvis pose for kinematic mode (ignored in physics mode)."""
        q = np.asarray(quat_wxyz, dtype=float)
        self.base_pose_cmd = (np.asarray(pos, dtype=float).copy(), q / np.linalg.norm(q))

    # ---------------------------------------------------------------- stepping
    def pd_torque(self) -> np.ndarray:
        d, c = self.data, self.command
        q, dq = d.qpos[self.joint_qpos], d.qvel[self.joint_dof]
        tau = c.kp * (c.q - q) + c.kd * (c.dq - dq) + c.tau
        return np.clip(tau, -self.torque_limit, self.torque_limit)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            if self.mode == "physics":
                self._step_physics()
            else:
                self._step_kinematic()
            self.steps += 1
            self.sim_time_s = self.steps * self.timestep_s

    def _step_physics(self) -> None:
        m, d = self.model, self.data
        c = self.command
        d.ctrl[:] = c.kp * c.q + c.kd * c.dq + c.tau  # actuators are in motor order (model.add_robot_extras)
        if self.gantry_holding:
            legs_stiff = bool(np.all(c.kp[:C.NUM_LEG_MOTORS] > 0.0))
            self._stiff_legs_s = self._stiff_legs_s + self.timestep_s if legs_stiff else 0.0
            if self._stiff_legs_s >= self.gantry_release_s:
                self.gantry_holding = False
        held = self.support_band or self.gantry_holding
        d.xfrc_applied[self.pelvis_id] = self._band_wrench() if held else 0.0
        mujoco.mj_step(m, d)
        self.tau_applied = d.actuator_force.copy()

    def _band_wrench(self) -> np.ndarray:
        d = self.data
        pos0, quat0 = self.band_anchor
        force = BAND_STIFFNESS_N_PER_M * (pos0 - d.qpos[0:3]) - BAND_DAMPING_NS_PER_M * d.qvel[0:3]
        err = np.zeros(3)
        q_inv = np.zeros(4)
        mujoco.mju_negQuat(q_inv, d.qpos[3:7])
        dq = np.zeros(4)
        mujoco.mju_mulQuat(dq, quat0, q_inv)
        mujoco.mju_quat2Vel(err, dq, 1.0)  # world-frame rotation vector from current to anchor
        ang_vel_world = d.xmat[self.pelvis_id].reshape(3, 3) @ d.qvel[3:6]
        torque = BAND_ROT_STIFFNESS_NM_PER_RAD * err - BAND_ROT_DAMPING_NMS_PER_RAD * ang_vel_world
        return np.concatenate([force, torque])

    def _step_kinematic(self) -> None:
        m, d = self.model, self.data
        prev = d.qpos.copy()
        lo, hi = self.joint_range[:, 0], self.joint_range[:, 1]
        # Only motors with stiffness track their q: zero-gain (passive) and damping-only commands, as the bridge
        # sends before arming and after a fault, leave the joint where it is.
        tracking = self.command.kp > 0
        q = d.qpos[self.joint_qpos]
        d.qpos[self.joint_qpos] = np.where(tracking, np.clip(self.command.q, lo, hi), q)
        d.qpos[0:3], d.qpos[3:7] = self.base_pose_cmd
        mujoco.mj_differentiatePos(m, d.qvel, self.timestep_s, prev, d.qpos)
        self.tau_applied = self.pd_torque()
        d.time += self.timestep_s
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)
        mujoco.mj_collision(m, d)

    # ---------------------------------------------------------------- outputs
    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.data
        return d.qpos[self.joint_qpos].copy(), d.qvel[self.joint_dof].copy(), self.tau_applied.copy()

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pelvis IMU: quaternion wxyz (pelvis in world), gyroscope rad/s and accelerometer m/s² (body frame,
        specific force: +g up at rest). Kinematic mode: gyro from the finite-difference velocity, accel = gravity
        reaction only."""
        d = self.data
        quat = d.qpos[3:7].copy()
        if self.mode == "physics":
            a, g = self.sensor_adr["imu_lin_acc"], self.sensor_adr["imu_ang_vel"]
            return quat, d.sensordata[g:g + 3].copy(), d.sensordata[a:a + 3].copy()
        rot = d.xmat[self.pelvis_id].reshape(3, 3)
        return quat, d.qvel[3:6].copy(), rot.T @ np.array([0.0, 0.0, GRAVITY_MPS2])

    def site_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion wxyz of a site (head_link, head_track, left/right_hand_track)."""
        sid = self.model.site(name).id
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, self.data.site_xmat[sid])
        return self.data.site_xpos[sid].copy(), q

    def body_poses(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, position, quaternion wxyz) of every robot link in world."""
        m, d = self.model, self.data
        return [(m.body(b).name, d.xpos[b].copy(), d.xquat[b].copy()) for b in self.robot_bodies]

    def target_positions(self) -> dict[str, np.ndarray]:
        return {n: self.data.mocap_pos[i].copy() for n, i in self.target_mocap.items()}

    def furniture_contacts(self) -> list[tuple[str, str, np.ndarray]]:
        """(robot body, furniture geom, contact point) for every contact of the robot with furniture now."""
        m, d = self.model, self.data
        out = []
        for i in self.furniture_contact_indices():
            c = d.contact[int(i)]
            g1, g2 = int(c.geom1), int(c.geom2)
            robot_g, other = (g1, g2) if self.robot_geom[g1] else (g2, g1)
            out.append((m.body(m.geom_bodyid[robot_g]).name, self.furniture_geoms[other], c.pos.copy()))
        return out

    def furniture_contact_indices(self) -> np.ndarray:
        """Indices into data.contact of robot–furniture contacts (vectorised: called after every step)."""
        d = self.data
        if d.ncon == 0:
            return np.zeros(0, dtype=int)
        geom = d.contact.geom[: d.ncon]
        robot = self.robot_geom[geom]
        furn = self.furniture_mask[geom]
        hit = (robot[:, 0] & furn[:, 1]) | (robot[:, 1] & furn[:, 0])
        return np.nonzero(hit)[0]

    def pelvis_height_m(self) -> float:
        return float(self.data.qpos[2])
