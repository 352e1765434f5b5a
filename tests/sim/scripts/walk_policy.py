#!/usr/bin/env python3
"""Walks the G1 in the simulator's physics mode with the trained locomotion policy (holosoma-inference 0.1.3).

No DDS: one trial is loaded through headsim.scenario + headsim.sim.Simulator (physics mode), and the policy is run
with onnxruntime at 50 Hz on the simulator's own outputs (Simulator.joint_state(), Simulator.imu()), so a run also
checks the simulator's conventions against the policy's: joint q/dq in Unitree motor order, IMU quaternion wxyz
(pelvis in world), gyroscope in the pelvis frame. Its joint targets go back as a MotorCommand with the policy's
kp/kd (ONNX metadata); the simulator applies the PD law every physics step, like the motor drivers.

Policy contract (holosoma_inference/policies/base.py, locomotion.py, config/config_values/{observation,robot,task}.py):
- input `actor_obs` float32 [1, 100]: the terms of config `loco_g1_29dof` concatenated in alphabetical order of
  their names (base.py sorts them), history 1, no clipping:
  actions (29, last raw output) | base_ang_vel (3, gyro × 0.25) | command_ang_vel (1, yaw rate) |
  command_lin_vel (2, vx vy) | cos_phase (2) | dof_pos (29, q − default) | dof_vel (29, dq × 0.05) |
  projected_gravity (3, R^T (0, 0, −1)) | sin_phase (2);
- output `action` [1, 29]: q* = default + 0.25 × clip(action, −100, 100);
- gait phase (left, right): starts at (0, π); every tick before inference phase += 2π · 0.02 s / 1.0 s, wrapped
  with fmod(x + π, 2π) − π; while |v| < 0.01 and |ω| < 0.01 it is held at (π, π) (standing); the first tick with a
  command again restarts it at (0, π).

Usage: python tests/sim/scripts/walk_policy.py [--policy ppo|fastsac|FILE] [--timestep-s 0.002]
       [--stand-s 5 --walk-s 6 --turn-s 4 --stop-s 2] [--vx 0.5] [--yaw-rate 0.5] [--start default|startup|ramp]
Exit 0 when the robot never fell (pelvis > 0.5 m and tilt < 45° throughout), 1 when it fell, 2 on bad arguments
or a missing policy (run tests/sim/fetch_policy.py).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SIM_DIR = Path(__file__).resolve().parents[1]
if str(SIM_DIR) not in sys.path:
    sys.path.insert(0, str(SIM_DIR))

from headsim import constants as C  # noqa: E402
from headsim import scenario as S  # noqa: E402
from headsim.sim import MotorCommand, Simulator  # noqa: E402

POLICY_DIR = SIM_DIR.parents[1] / ".cache" / "g1_policy"
POLICIES = {"ppo": "ppo_g1_29dof.onnx", "fastsac": "fastsac_g1_29dof.onnx"}

POLICY_RATE_HZ = 50.0
GAIT_PERIOD_S = 1.0
ACTION_SCALE = 0.25
ACTION_CLIP = 100.0
OBS_SCALES = {"base_ang_vel": 0.25, "dof_vel": 0.05}
STANDING_THRESHOLD = 0.01

FALL_HEIGHT_M = 0.5
FALL_TILT_DEG = 45.0


# Observation terms and sizes in the order the network reads them (alphabetical, as base.py sorts them).
OBS_TERMS = {"actions": 29, "base_ang_vel": 3, "command_ang_vel": 1, "command_lin_vel": 2, "cos_phase": 2,
             "dof_pos": 29, "dof_vel": 29, "projected_gravity": 3, "sin_phase": 2}
assert list(OBS_TERMS) == sorted(OBS_TERMS) and sum(OBS_TERMS.values()) == 100


def obs_slice(term: str) -> slice:
    start = 0
    for name, size in OBS_TERMS.items():
        if name == term:
            return slice(start, start + size)
        start += size
    raise KeyError(term)


def projected_gravity(quat_wxyz) -> np.ndarray:
    """R^T (0, 0, −1) for the body-to-world rotation R of a wxyz quaternion (holosoma quat_rotate_inverse)."""
    w, v = float(quat_wxyz[0]), np.asarray(quat_wxyz[1:], dtype=float)
    g = np.array([0.0, 0.0, -1.0])
    return g * (2 * w * w - 1) - np.cross(v, g) * w * 2 + v * np.dot(v, g) * 2


def policy_path(name: str) -> Path:
    return POLICY_DIR / POLICIES[name] if name in POLICIES else Path(name)


class LocomotionPolicy:
    """The holosoma G1 29-DoF locomotion policy: observation, gait phase, action → joint targets."""

    def __init__(self, path: Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        self.dof_names = tuple(json.loads(meta["dof_names"]))
        if self.dof_names != C.JOINT_NAMES:
            raise ValueError(f"{path.name}: dof_names are not the Unitree motor order of headsim")
        self.kp = np.asarray(json.loads(meta["kp"]), dtype=float)
        self.kd = np.asarray(json.loads(meta["kd"]), dtype=float)
        self.command_ranges = json.loads(meta["command_ranges"])
        inp, out = self.session.get_inputs()[0], self.session.get_outputs()[0]
        if (inp.name, list(inp.shape), out.name, list(out.shape)) != ("actor_obs", [1, 100], "action", [1, 29]):
            raise ValueError(f"{path.name}: unexpected signature {inp.name}{inp.shape} -> {out.name}{out.shape}")
        self.default_q = np.asarray(C.LOCO_DEFAULT_Q, dtype=float)
        self.phase_dt = 2 * math.pi / (POLICY_RATE_HZ * GAIT_PERIOD_S)
        self.reset()

    def reset(self) -> None:
        self.last_action = np.zeros(C.NUM_BODY_MOTORS, dtype=np.float32)
        self.phase = np.array([0.0, math.pi])
        self.is_standing = False

    def update_phase(self, command: np.ndarray) -> None:
        """locomotion.py update_phase_time, called once per tick before the observation."""
        self.phase = np.fmod(self.phase + self.phase_dt + math.pi, 2 * math.pi) - math.pi
        if np.linalg.norm(command[:2]) < STANDING_THRESHOLD and abs(command[2]) < STANDING_THRESHOLD:
            self.phase[:] = math.pi
            self.is_standing = True
        elif self.is_standing:
            self.phase = np.array([0.0, math.pi])
            self.is_standing = False

    def observation(self, q, dq, quat_wxyz, gyro, command) -> np.ndarray:
        """The [1, 100] input; `command` = (vx, vy, yaw rate)."""
        terms = {
            "actions": self.last_action,
            "base_ang_vel": np.asarray(gyro) * OBS_SCALES["base_ang_vel"],
            "command_ang_vel": command[2:3],
            "command_lin_vel": command[0:2],
            "cos_phase": np.cos(self.phase),
            "dof_pos": np.asarray(q) - self.default_q,
            "dof_vel": np.asarray(dq) * OBS_SCALES["dof_vel"],
            "projected_gravity": projected_gravity(quat_wxyz),
            "sin_phase": np.sin(self.phase),
        }
        return np.concatenate([np.asarray(terms[k], dtype=np.float32).ravel() for k in OBS_TERMS])[None, :]

    def step(self, q, dq, quat_wxyz, gyro, command) -> np.ndarray:
        """One 50 Hz tick: phase, observation, inference; returns the joint targets q* (motor order)."""
        command = np.asarray(command, dtype=float)
        self.update_phase(command)
        obs = self.observation(q, dq, quat_wxyz, gyro, command)
        action = self.session.run(["action"], {"actor_obs": obs})[0][0]
        action = np.clip(action, -ACTION_CLIP, ACTION_CLIP)
        self.last_action = action.astype(np.float32)
        return self.default_q + ACTION_SCALE * action


def tilt_deg(quat_wxyz) -> float:
    """Angle between the pelvis z axis and the world's vertical."""
    w, x, y, _ = quat_wxyz
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


def yaw_of(quat_wxyz) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass
class Segment:
    name: str
    duration_s: float
    command: tuple  # vx, vy, yaw rate
    min_height_m: float = math.inf
    max_tilt_deg: float = 0.0
    final_height_m: float = 0.0
    final_tilt_deg: float = 0.0
    distance_m: float = 0.0  # xy displacement over the segment
    forward_m: float = 0.0  # along the heading at the segment's start
    yaw_deg: float = 0.0  # unwrapped heading change
    extra: dict = field(default_factory=dict)

    def line(self) -> str:
        vx, vy, wz = self.command
        return (f"{self.name:6s} {self.duration_s:4.1f} s  cmd ({vx:+.2f}, {vy:+.2f}, {wz:+.2f})  "
                f"pelvis min {self.min_height_m:.3f} final {self.final_height_m:.3f} m  "
                f"tilt max {self.max_tilt_deg:4.1f} final {self.final_tilt_deg:4.1f} deg  "
                f"moved {self.distance_m:.2f} m (forward {self.forward_m:+.2f})  turned {self.yaw_deg:+6.1f} deg")


@dataclass
class Run:
    segments: list
    fell: bool
    fell_at_s: float | None
    timestep_s: float
    physics_steps_per_tick: int
    wall_s: float
    sim_s: float

    def segment(self, name: str) -> Segment:
        return next(s for s in self.segments if s.name == name)


def walk(policy: str | Path = "ppo", scenario: str = "lab_l1_stool_low", timestep_s: float = C.PHYSICS_TIMESTEP_S,
         stand_s: float = 5.0, walk_s: float = 6.0, turn_s: float = 4.0, stop_s: float = 2.0, vx: float = 0.5,
         yaw_rate: float = 0.5, start: str = "default", ramp_s: float = 2.0, log=None) -> Run:
    """Stand, walk forward, turn on the spot, stop; returns per-segment figures. `start`: `default` resets the
    simulator in the policy's default pose (knees bent, soles on the floor); `ramp` starts from the simulator's
    own startup pose (straight legs) and moves the targets linearly to the default pose over `ramp_s` with the
    policy's gains before the policy takes over (the stand segment then includes the ramp); `startup` starts from
    that startup pose with the policy in charge from the first tick."""
    net = LocomotionPolicy(policy_path(str(policy)))
    sim = Simulator(S.load(scenario), mode="physics", timestep_s=timestep_s)
    ratio = 1.0 / (POLICY_RATE_HZ * timestep_s)
    steps = int(round(ratio))
    if abs(ratio - steps) > 1e-6:
        raise ValueError(f"timestep {timestep_s} s does not divide the 50 Hz policy tick")
    if start == "default":
        sim.reset(C.LOCO_DEFAULT_Q, C.LOCO_PELVIS_HEIGHT_M)
    elif start in ("ramp", "startup"):
        sim.reset()
    else:
        raise ValueError(f"start must be default, startup or ramp, not {start!r}")
    cmd = MotorCommand.zero()
    cmd.kp[:], cmd.kd[:] = net.kp, net.kd
    q0 = sim.joint_state()[0]
    cmd.q[:] = q0
    sim.set_motor_command(cmd)

    plan = [Segment("stand", stand_s, (0.0, 0.0, 0.0)), Segment("walk", walk_s, (vx, 0.0, 0.0)),
            Segment("turn", turn_s, (0.0, 0.0, yaw_rate)), Segment("stop", stop_s, (0.0, 0.0, 0.0))]
    plan = [s for s in plan if s.duration_s > 0]
    fell, fell_at = False, None
    t0 = time.perf_counter()
    tick_s = 1.0 / POLICY_RATE_HZ
    sim_t = 0.0
    ramp_ticks = int(round(ramp_s * POLICY_RATE_HZ)) if start == "ramp" else 0
    tick = 0
    for seg in plan:
        d = sim.data
        p0 = d.qpos[0:2].copy()
        yaw0 = yaw_prev = yaw_of(d.qpos[3:7])
        turned = 0.0
        for _ in range(int(round(seg.duration_s * POLICY_RATE_HZ))):
            q, dq, _ = sim.joint_state()
            quat, gyro, _ = sim.imu()
            if tick < ramp_ticks:
                a = (tick + 1) / ramp_ticks
                cmd.q[:] = (1 - a) * q0 + a * net.default_q
            else:
                cmd.q[:] = net.step(q, dq, quat, gyro, seg.command)
            sim.set_motor_command(cmd)
            sim.step(steps)
            tick += 1
            sim_t += tick_s
            quat = sim.imu()[0]
            h, tilt, yaw = sim.pelvis_height_m(), tilt_deg(quat), yaw_of(quat)
            turned += (yaw - yaw_prev + math.pi) % (2 * math.pi) - math.pi
            yaw_prev = yaw
            seg.min_height_m = min(seg.min_height_m, h)
            seg.max_tilt_deg = max(seg.max_tilt_deg, tilt)
            if not fell and (h < FALL_HEIGHT_M or tilt > FALL_TILT_DEG):
                fell, fell_at = True, sim_t
        d = sim.data
        move = d.qpos[0:2] - p0
        seg.distance_m = float(np.hypot(*move))
        seg.forward_m = float(move @ np.array([math.cos(yaw0), math.sin(yaw0)]))
        seg.yaw_deg = math.degrees(turned)
        seg.final_height_m, seg.final_tilt_deg = sim.pelvis_height_m(), tilt_deg(sim.imu()[0])
        if log:
            log(seg.line())
        if fell:
            break
    return Run(segments=plan, fell=fell, fell_at_s=fell_at, timestep_s=timestep_s, physics_steps_per_tick=steps,
               wall_s=time.perf_counter() - t0, sim_s=sim_t)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="ppo", help="ppo, fastsac or an ONNX file")
    parser.add_argument("--scenario", default="lab_l1_stool_low")
    parser.add_argument("--timestep-s", type=float, default=C.PHYSICS_TIMESTEP_S)
    parser.add_argument("--stand-s", type=float, default=5.0)
    parser.add_argument("--walk-s", type=float, default=6.0)
    parser.add_argument("--turn-s", type=float, default=4.0)
    parser.add_argument("--stop-s", type=float, default=2.0)
    parser.add_argument("--vx", type=float, default=0.5)
    parser.add_argument("--yaw-rate", type=float, default=0.5)
    parser.add_argument("--start", choices=("default", "startup", "ramp"), default="default")
    args = parser.parse_args(argv)
    path = policy_path(args.policy)
    if not path.is_file():
        print(f"walk_policy: no policy {path}: run `python tests/sim/fetch_policy.py`", file=sys.stderr)
        return 2
    print(f"walk_policy: {path.name} on {args.scenario}, physics timestep {args.timestep_s * 1000:g} ms, "
          f"start {args.start}")
    run = walk(path, args.scenario, args.timestep_s, args.stand_s, args.walk_s, args.turn_s, args.stop_s, args.vx,
               args.yaw_rate, args.start, log=print)
    verdict = f"FELL at {run.fell_at_s:.2f} s" if run.fell else "no fall"
    print(f"walk_policy: {verdict}; {run.physics_steps_per_tick} physics steps per policy tick; "
          f"{run.sim_s:.1f} s simulated in {run.wall_s:.1f} s wall ({run.sim_s / run.wall_s:.1f}x real time)")
    return 1 if run.fell else 0


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.exit(main())
