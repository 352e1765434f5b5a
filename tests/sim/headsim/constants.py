"""Numbers the simulator shares with the robot and with urdf/: the fact sheet's joint table, frames, cameras.

Source: the original HEAD deployment (Stanford-TML/HEAD_rl_deploy: joint table, real gains and torque limits,
startup pose, tracking sites, sensor mounts) and Unitree's unitree_hg message layout. All lengths in metres, angles in radians.
"""
from __future__ import annotations

import math

# Motor order = Unitree motor_cmd[i] index = MJCF joint order of the G1 model (fact sheet §1.2).
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)
NUM_BODY_MOTORS = len(JOINT_NAMES)  # 29
NUM_LEG_MOTORS = 12  # motors 0..11: both legs (hip pitch .. ankle roll)
MOTOR_SLOTS = 35  # hg messages carry 35 motor slots; 29..34 are unused on the G1 29-DoF

# Gains sent to the real robot (LOW_KP / LOW_KD) and torque limits (actuatorfrcrange), fact sheet §1.2.
REAL_KP: tuple[float, ...] = (100, 100, 100, 150, 40, 40, 100, 100, 100, 150, 40, 40, 120, 120, 120,
                              40, 40, 40, 40, 20, 20, 20, 40, 40, 40, 40, 20, 20, 20)
REAL_KD: tuple[float, ...] = (2, 2, 2, 4, 2, 2, 2, 2, 2, 4, 2, 2, 8, 8, 8,
                              12, 12, 12, 12, 8, 8, 8, 12, 12, 12, 12, 8, 8, 8)
TORQUE_LIMIT_NM: tuple[float, ...] = (88, 139, 88, 139, 50, 50, 88, 139, 88, 139, 50, 50, 88, 50, 50,
                                      25, 25, 25, 25, 25, 5, 5, 25, 25, 25, 25, 25, 5, 5)

# Joint dynamics of physics mode: those of the model the locomotion policy (holosoma-inference 0.1.3's
# ppo/fastsac_g1_29dof.onnx, tests/sim/fetch_policy.py) was trained on, i.e. mjlab's G1 articulation.
# Source: mjlab 1.6.0 wheel, mjlab/asset_zoo/robots/unitree_g1/g1_constants.py (G1_ARTICULATION): each joint's
# armature is the reflected rotor inertia of its motor class (reflected_inertia_from_two_stage_planetary in
# mjlab/utils/actuator.py: J1 (g2 g3)^2 + J2 g3^2 + J3); the ankles and waist roll/pitch are 4-bar linkages
# driven by two 5020 motors and get twice the 5020 value. mjlab sets neither frictionloss nor viscous joint
# damping (BuiltinPositionActuatorCfg leaves both None = the XML value, and g1.xml has none), so both are 0.
# The policy's kp/kd metadata are exactly mjlab's stiffness/damping of these classes (armature × (2π·10 Hz)^2,
# 2 × 2.0 × armature × 2π·10 Hz). Without this armature the explicit PD law diverges within 0.1 s.
# (The deployment MJCF of fact sheet §1.2 has armature 0.01, frictionloss 0.1, damping 0.001 on every joint;
# that model is not what the policy saw.)
def _two_stage_planetary(rotor_inertia: tuple[float, float, float], gears: tuple[float, float, float]) -> float:
    return rotor_inertia[0] * (gears[1] * gears[2]) ** 2 + rotor_inertia[1] * gears[2] ** 2 + rotor_inertia[2]


MOTOR_ARMATURE: dict[str, float] = {
    "5020": _two_stage_planetary((0.139e-4, 0.017e-4, 0.169e-4), (1, 1 + 46 / 18, 1 + 56 / 16)),  # 0.0036097
    "7520_14": _two_stage_planetary((0.489e-4, 0.098e-4, 0.533e-4), (1, 4.5, 1 + 48 / 22)),  # 0.0101775
    "7520_22": _two_stage_planetary((0.489e-4, 0.109e-4, 0.738e-4), (1, 4.5, 5)),  # 0.0251019
    "4010": _two_stage_planetary((0.068e-4, 0.0, 0.0), (1, 5, 5)),  # 0.00425
}
MOTOR_ARMATURE["2x5020"] = 2 * MOTOR_ARMATURE["5020"]  # 0.0072194: ankles, waist roll/pitch (4-bar linkage)


def _motor_class(joint: str) -> str:
    """mjlab's actuator group of a G1 joint (g1_constants.py G1_ACTUATOR_*)."""
    if any(k in joint for k in ("hip_pitch", "hip_yaw", "waist_yaw")):
        return "7520_14"
    if any(k in joint for k in ("hip_roll", "knee")):
        return "7520_22"
    if any(k in joint for k in ("ankle", "waist_roll", "waist_pitch")):
        return "2x5020"
    if any(k in joint for k in ("wrist_pitch", "wrist_yaw")):
        return "4010"
    return "5020"  # shoulders, elbows, wrist roll


JOINT_MOTOR_CLASS: tuple[str, ...] = tuple(_motor_class(n) for n in JOINT_NAMES)
JOINT_ARMATURE: tuple[float, ...] = tuple(MOTOR_ARMATURE[c] for c in JOINT_MOTOR_CLASS)  # kg·m², motor order
JOINT_DAMPING = 0.0  # N·m·s/rad, passive viscous damping (mjlab: none)
JOINT_FRICTIONLOSS = 0.0  # N·m (mjlab: none)

# Contacts as mjlab's G1 FULL_COLLISION (same file): the 14 foot capsules (left/right_foot1..7_collision) have
# condim 3, friction 0.6 and priority 1, so a foot–floor contact uses the foot's friction (0.6; training
# randomised it in 0.3–1.2 per robot) rather than the floor's; every other robot collision geom has condim 1
# (frictionless). g1.xml itself leaves all of them at MuJoCo's defaults (condim 3, friction 1).
FOOT_GEOM_PATTERN = r"^(left|right)_foot[1-7]_collision$"
FOOT_CONDIM, FOOT_FRICTION, FOOT_PRIORITY = 3, 0.6, 1
ROBOT_OTHER_CONDIM = 1

# Startup ("default standing") pose, fact sheet §1.3: zeros except shoulder yaw and elbows; root at qpos0.
STANDING_Q: tuple[float, ...] = tuple(
    {17: math.pi / 6, 18: math.pi / 6, 24: -math.pi / 6, 25: math.pi / 6}.get(i, 0.0) for i in range(29))
STANDING_PELVIS_HEIGHT_M = 0.793

# Default pose of the locomotion policy (holosoma-inference 0.1.3, config/config_values/robot.py g1_29dof
# default_dof_angles = mjlab's KNEES_BENT_KEYFRAME joints): its actions are offsets from this pose and its dof_pos
# observation is q minus this pose. Motor order. Pelvis height with both soles on the floor in this pose.
LOCO_DEFAULT_Q: tuple[float, ...] = (
    -0.312, 0.0, 0.0, 0.669, -0.363, 0.0,  # left leg
    -0.312, 0.0, 0.0, 0.669, -0.363, 0.0,  # right leg
    0.0, 0.0, 0.0,  # waist
    0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0,  # left arm
    0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0,  # right arm
)
LOCO_PELVIS_HEIGHT_M = 0.76  # mjlab KNEES_BENT_KEYFRAME pos z; the soles are 3.5 mm above the floor there

MODE_MACHINE_G1_29DOF = 5  # resources/robots/g1/README.md: g1_29dof_rev_1_0 = mode_machine 5

# Frames on torso_link (fact sheet §1.4). Tracking sites are bodies with identity orientation.
HEAD_TRACK_IN_TORSO = (0.0039635, 0.0, 0.4)
HEAD_LINK_IN_TORSO = (0.0039635, 0.0, -0.044)  # URDF head_link: what localization/head_pose reports
LEFT_HAND_TRACK_IN_WRIST_YAW = (0.1192, 0.0046, 0.0)
RIGHT_HAND_TRACK_IN_WRIST_YAW = (0.1192, -0.0046, 0.0)
IMU_IN_PELVIS = (0.04525, 0.0, -0.08339)

# Navigation camera: on the head, looking along torso +x (the paper: "fixed at the top of the head, always looks
# forward"). As urdf/g1_29dof.urdf nav_camera_link: head_link + (0.06, 0, 0.444) = head_track + (0.06, 0, 0).
NAV_CAMERA_IN_TORSO = (0.0639635, 0.0, 0.4)
NAV_CAMERA_PITCH_DOWN_RAD = 0.0
NAV_WIDTH, NAV_HEIGHT = 640, 480
NAV_FX = NAV_FY = 320.0  # 90° horizontal field of view with square pixels: 2·atan(320/320); vertical 73.7°

# Reach RGB-D camera: the G1's D435 (URDF d435_link on torso_link, rpy (0, 0.8307767, 0) = 47.6° down), with the
# deployment's extra +2° pitch of the colour image (reaching_server.py, fact sheet §4.3), i.e. exactly
# urdf/g1_29dof.urdf reach_camera_color_optical_frame: 49.6° down in all. Colour and depth share that optical frame
# (depth aligned to colour, as realsense's align_depth).
REACH_CAMERA_IN_TORSO = (0.0576235, 0.01753, 0.42987)
D435_PITCH_DOWN_RAD = 0.8307767
COLOR_IMAGE_EXTRA_PITCH_RAD = math.pi / 90
REACH_CAMERA_PITCH_DOWN_RAD = D435_PITCH_DOWN_RAD + COLOR_IMAGE_EXTRA_PITCH_RAD
REACH_WIDTH, REACH_HEIGHT = 640, 480
REACH_FX = REACH_FY = 615.0  # a D435 colour stream at 640×480 (≈ 69° × 43° field of view), square pixels

# Default physics step: the PD law runs every step, like a motor driver; lowstate goes out at 500 Hz.
PHYSICS_TIMESTEP_S = 0.002
