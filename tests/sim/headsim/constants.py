"""Numbers the simulator shares with the robot and with urdf/: the fact sheet's joint table, frames, cameras.

Source: shared/reference/head-deploy-facts.md §1.2 (joint table, real gains and torque limits), §1.3 (startup
pose), §1.4 (tracking sites, sensor mounts), §3 (hg message layout). All lengths in metres, angles in radians.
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
MOTOR_SLOTS = 35  # hg messages carry 35 motor slots; 29..34 are unused on the G1 29-DoF

# Gains sent to the real robot (LOW_KP / LOW_KD) and torque limits (actuatorfrcrange), fact sheet §1.2.
REAL_KP: tuple[float, ...] = (100, 100, 100, 150, 40, 40, 100, 100, 100, 150, 40, 40, 120, 120, 120,
                              40, 40, 40, 40, 20, 20, 20, 40, 40, 40, 40, 20, 20, 20)
REAL_KD: tuple[float, ...] = (2, 2, 2, 4, 2, 2, 2, 2, 2, 4, 2, 2, 8, 8, 8,
                              12, 12, 12, 12, 8, 8, 8, 12, 12, 12, 12, 8, 8, 8)
TORQUE_LIMIT_NM: tuple[float, ...] = (88, 139, 88, 139, 50, 50, 88, 139, 88, 139, 50, 50, 88, 50, 50,
                                      25, 25, 25, 25, 25, 5, 5, 25, 25, 25, 25, 25, 5, 5)

# Joint dynamics of the deployment MJCF (fact sheet §1.2: damping 0.001, armature 0.01, frictionloss 0.1).
JOINT_DAMPING = 0.001
JOINT_ARMATURE = 0.01
JOINT_FRICTIONLOSS = 0.1

# Startup ("default standing") pose, fact sheet §1.3: zeros except shoulder yaw and elbows; root at qpos0.
STANDING_Q: tuple[float, ...] = tuple(
    {17: math.pi / 6, 18: math.pi / 6, 24: -math.pi / 6, 25: math.pi / 6}.get(i, 0.0) for i in range(29))
STANDING_PELVIS_HEIGHT_M = 0.793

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
