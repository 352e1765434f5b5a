"""The fixed-base G1 reach problem set in mink's setup (issue #21), generated from a seed.

`generate(seed, ...)` gives 200 problems as `head-kinematics ik` lines:
  reach_position  75  target = the hand site at a witness configuration (the hand's chain, waist and arm,
                      uniform within the joint limits; the other joints at `stand`): reachable by construction
  reach_pose      75  the same, with the site's orientation as well
  far_position    25  a point 1-3 m from that side's shoulder in a uniformly random direction: unreachable
  far_pose        25  the same with a uniformly random orientation
Sides alternate (left_hand_track, right_hand_track). Starts: one problem in four (chosen at random) starts
uniform in the middle half of every joint's range, the others at `stand` with uniform +-0.05 rad noise.
Tasks: the goal frame task (position cost 1, orientation cost 1 with an orientation, else 0), a posture task
of cost 1e-2 towards the start, the joint position limits (ConfigurationLimit, gain 0.95). Pelvis fixed at the
origin. Converged: position <= 1e-3 m and orientation <= 1e-3 rad; at most 200 iterations.

The seed of the benchmark's first set is SEED; any other seed gives a set no code was tuned on.
"""
import numpy as np

import ik_problems
import kin_common as kc

SEED = 21
COUNTS = {"reach_position": 75, "reach_pose": 75, "far_position": 25, "far_pose": 25}
CATEGORIES = list(COUNTS)
STAND = ik_problems.STAND  # the deployment's IK keyframe `stand`
START_NOISE_RAD = 0.05
MIDDLE_START_FRACTION = 0.25
MIDDLE_HALF_WIDTH = 0.25  # of the range: the middle half
FAR_DISTANCE_M = (1.0, 3.0)
POSITION_COST = 1.0
ORIENTATION_COST = 1.0
POSTURE_COST = 1e-2
POSITION_TOLERANCE_M = 1e-3
ORIENTATION_TOLERANCE_RAD = 1e-3
MAX_ITERATIONS = 200
CHAIN = {"left": list(range(12, 22)), "right": list(range(12, 15)) + list(range(22, 29))}
SHOULDER = {"left": "left_shoulder_pitch_link", "right": "right_shoulder_pitch_link"}


def generate(seed, lower, upper, fk_site, body_position):
    """Problems as `head-kinematics ik` lines. `fk_site(q29, frame) -> (position, quat_xyzw)` with the pelvis
    at the origin; `body_position(q29, body) -> position` likewise; lower/upper: joint limits, motor order."""
    rng = np.random.default_rng(seed)
    problems = []
    for category, count in COUNTS.items():
        for k in range(count):
            side = "left" if k % 2 == 0 else "right"
            frame = f"{side}_hand_track"
            if rng.uniform() < MIDDLE_START_FRACTION:
                middle, half = (lower + upper) / 2, (upper - lower) * MIDDLE_HALF_WIDTH
                start = rng.uniform(middle - half, middle + half)
                start_kind = "middle"
            else:
                start = np.clip(STAND + rng.uniform(-START_NOISE_RAD, START_NOISE_RAD, size=29), lower, upper)
                start_kind = "stand"
            if category.startswith("reach"):
                witness = STAND.copy()
                chain = CHAIN[side]
                witness[chain] = rng.uniform(lower[chain], upper[chain])
                position, quat = fk_site(witness, frame)
            else:
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                shoulder = body_position(start, SHOULDER[side])
                position = shoulder + direction * rng.uniform(*FAR_DISTANCE_M)
                quat = kc.random_quaternion_xyzw(rng)
            target = {"frame": frame, "position": [float(v) for v in position],
                      "position_cost": POSITION_COST, "orientation_cost": ORIENTATION_COST}
            if category.endswith("pose"):
                target["orientation"] = [float(v) for v in quat]
            problems.append({
                "id": f"{category}-{k:02d}",
                "start_kind": start_kind,
                "start": {"base": {"position": [0.0, 0.0, 0.0], "orientation": [0, 0, 0, 1]},
                          "joints": dict(zip(kc.G1_MOTOR_JOINT_NAMES, start.tolist()))},
                "floating_base": False, "targets": [target], "posture_cost": POSTURE_COST,
                "options": {"position_tolerance_m": POSITION_TOLERANCE_M,
                            "orientation_tolerance_rad": ORIENTATION_TOLERANCE_RAD,
                            "max_iterations": MAX_ITERATIONS},
            })
    return problems


LIMIT_SLACK_RAD = 1e-9
# The independent check recomputes the residual from the returned joints; printing and parsing the
# joints as JSON decimals moves the hand by far less than this.
RECHECK_SLACK = 1e-9


class MujocoG1:
    """The G1 compiled by MuJoCo with the pelvis fixed at the world origin."""

    def __init__(self):
        import mujoco

        self._mujoco = mujoco
        self.model = mujoco.MjSpec.from_file(str(kc.G1_URDF)).compile()
        self.data = mujoco.MjData(self.model)
        self.adr = [self.model.jnt_qposadr[self.model.joint(n).id] for n in kc.G1_MOTOR_JOINT_NAMES]
        self.lower = np.array([self.model.jnt_range[self.model.joint(n).id][0] for n in kc.G1_MOTOR_JOINT_NAMES])
        self.upper = np.array([self.model.jnt_range[self.model.joint(n).id][1] for n in kc.G1_MOTOR_JOINT_NAMES])

    def qpos(self, q29):
        qpos = np.zeros(self.model.nq)
        qpos[self.adr] = q29
        return qpos

    def forward(self, q29):
        self.data.qpos[:] = self.qpos(q29)
        self._mujoco.mj_kinematics(self.model, self.data)

    def site(self, q29, frame):
        self.forward(q29)
        body = self.model.body(frame).id
        w, x, y, z = self.data.xquat[body]
        return self.data.xpos[body].copy(), np.array([x, y, z, w])

    def body_position(self, q29, body):
        self.forward(q29)
        return self.data.xpos[self.model.body(body).id].copy()

    def residuals(self, q29, target):
        position, quat = self.site(q29, target["frame"])
        p_err = float(np.linalg.norm(position - np.array(target["position"])))
        o_err = 0.0
        if "orientation" in target:
            o_err = quaternion_angle(quat, np.array(target["orientation"]))
        return p_err, o_err

    def within(self, q29):
        return bool(np.all(q29 >= self.lower - LIMIT_SLACK_RAD) and np.all(q29 <= self.upper + LIMIT_SLACK_RAD))


def quaternion_angle(a_xyzw, b_xyzw):
    dot = abs(float(np.dot(a_xyzw, b_xyzw)))
    return 2.0 * float(np.arccos(min(1.0, dot)))


def cli_line(problem):
    """The problem as the CLI takes it (without the generator's own labels)."""
    return {k: v for k, v in problem.items() if k != "start_kind"}
