"""Shared helpers of the kinematics tests and benchmarks: the Rust CLI, the URDFs, seeded random states."""
import json
import os
import subprocess
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
G1_URDF = REPO / "urdf" / "g1_29dof.urdf"
# The reference description copied from the deployment; override with HEAD_REFERENCE_URDF.
REFERENCE_URDF = Path(os.environ.get(
    "HEAD_REFERENCE_URDF", REPO.parent / "shared" / "reference" / "g1" / "g1_29dof_rev_1_0.urdf"))

# G1 motor order (kinematics::G1_MOTOR_JOINT_NAMES).
G1_MOTOR_JOINT_NAMES = [
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
]


def cargo_target_dir():
    if "CARGO_TARGET_DIR" in os.environ:
        return Path(os.environ["CARGO_TARGET_DIR"])
    meta = subprocess.run(["cargo", "metadata", "--format-version", "1", "--no-deps"], cwd=REPO,
                          capture_output=True, text=True, check=True)
    return Path(json.loads(meta.stdout)["target_directory"])


def kinematics_binary():
    """Path of `head-kinematics` (release), built if needed; HEAD_KINEMATICS_BIN overrides."""
    if "HEAD_KINEMATICS_BIN" in os.environ:
        return Path(os.environ["HEAD_KINEMATICS_BIN"])
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "ik", "--bin", "head-kinematics"], cwd=REPO, check=True)
    return cargo_target_dir() / "release" / "head-kinematics"


def run_cli(verb, urdf, lines):
    """Runs `head-kinematics VERB --urdf URDF` with JSON lines in and returns the parsed answers."""
    text = "".join(json.dumps(line) + "\n" for line in lines)
    out = subprocess.run([str(kinematics_binary()), verb, "--urdf", str(urdf)], input=text,
                         capture_output=True, text=True)
    answers = [json.loads(l) for l in out.stdout.splitlines() if l.strip()]
    return out.returncode, answers, out.stderr


def joint_limits(pin_model, names):
    lower, upper = [], []
    for name in names:
        j = pin_model.getJointId(name)
        iq = pin_model.joints[j].idx_q
        lower.append(pin_model.lowerPositionLimit[iq])
        upper.append(pin_model.upperPositionLimit[iq])
    return np.array(lower), np.array(upper)


def random_quaternion_xyzw(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)
