"""The seeded G1 reach problem set of the IK benchmark (documented in nodes/ik/README.md).

200 problems (SEED 2025), 50 per category, alternating left and right hand (`*_hand_track`):
  reach_position     target = the hand site of a random arm configuration (that arm's 7 joints uniform
                     within limits, the rest at `stand`): reachable by construction, position only
  reach_pose         the same with the site's orientation as well
  far_position       a point 2.0-3.0 m from the pelvis in a random direction above the floor: unreachable
  far_pose           the same with a random orientation
Start: the deployment's IK keyframe `stand`, pelvis at (0, 0, 0.79), with uniform +-0.05 rad noise on the
joints (clipped to limits). Floating base. Tasks (mink names): goal FrameTask (position cost 1, orientation
cost 1 or 0), both feet FrameTask held at the start (position 10, orientation 1, as the deployment),
pelvis FrameTask held (position 0.2, orientation 0.5, as the deployment); every frame task lm_damping 0.1;
solver damping 1e-3; ConfigurationLimit (gain 0.95). Converged: position <= 1 mm and (with orientation)
<= 0.01 rad; unreachable: the best residual improved by < 0.1 % over 10 iterations; at most 200 iterations.
"""
import numpy as np

import kin_common as kc

SEED = 2025
PER_CATEGORY = 50
CATEGORIES = ["reach_position", "reach_pose", "far_position", "far_pose"]
STAND = np.array([-0.612, 0, 0, 0.669, -0.363, 0] * 2 + [0, 0, 0.073]
                 + [0.2, 0.2, 0, 1.28, 0, 0, 0] + [0.2, -0.2, 0, 1.28, 0, 0, 0])
PELVIS_START = [0.0, 0.0, 0.79]
START_NOISE_RAD = 0.05
FAR_DISTANCE_M = (2.0, 3.0)
LM_DAMPING = 0.1
OPTIONS = {"dt_s": 1.0, "damping": 1e-3, "max_iterations": 200, "position_tolerance_m": 1e-3,
           "orientation_tolerance_rad": 1e-2, "stall_iterations": 10, "stall_improvement": 1e-3}
HOLDS = [{"frame": "left_ankle_roll_link", "position_cost": 10.0, "orientation_cost": 1.0},
         {"frame": "right_ankle_roll_link", "position_cost": 10.0, "orientation_cost": 1.0},
         {"frame": "pelvis", "position_cost": 0.2, "orientation_cost": 0.5}]
ARM_SLICE = {"left": slice(15, 22), "right": slice(22, 29)}


def generate(lower, upper, fk_site):
    """Problems as `head-kinematics ik` lines. `fk_site(q29, frame) -> (position, quat_xyzw)` with the pelvis
    at PELVIS_START; lower/upper: joint limits in motor order."""
    rng = np.random.default_rng(SEED)
    problems = []
    for category in CATEGORIES:
        for k in range(PER_CATEGORY):
            side = "left" if k % 2 == 0 else "right"
            frame = f"{side}_hand_track"
            start = np.clip(STAND + rng.uniform(-START_NOISE_RAD, START_NOISE_RAD, size=29), lower, upper)
            if category.startswith("reach"):
                q = STAND.copy()
                arm = ARM_SLICE[side]
                q[arm] = rng.uniform(lower[arm], upper[arm])
                position, quat = fk_site(q, frame)
            else:
                direction = rng.normal(size=3)
                direction[2] = abs(direction[2])
                direction /= np.linalg.norm(direction)
                position = np.array(PELVIS_START) + direction * rng.uniform(*FAR_DISTANCE_M)
                quat = kc.random_quaternion_xyzw(rng)
            target = {"frame": frame, "position": [float(v) for v in position],
                      "position_cost": 1.0, "orientation_cost": 1.0}
            if category.endswith("pose"):
                target["orientation"] = [float(v) for v in quat]
            problems.append({
                "id": f"{category}-{k:02d}",
                "start": {"base": {"position": PELVIS_START, "orientation": [0, 0, 0, 1]},
                          "joints": dict(zip(kc.G1_MOTOR_JOINT_NAMES, start.tolist()))},
                "floating_base": True, "targets": [target], "hold": HOLDS, "lm_damping": LM_DAMPING,
                "options": OPTIONS,
            })
    return problems
