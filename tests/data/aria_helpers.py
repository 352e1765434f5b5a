"""Helpers shared by the aria-data tests: the Rust binary, calibration files and projectaria-tools objects.

The calibration values have the magnitude of a real Aria RGB camera at 1408 x 1408 px (110 degree field).
"""
import json
import os
import subprocess
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

# f, cx, cy, k0..k5, p0, p1, s0..s3 (Aria's one-focal FisheyeRadTanThinPrism layout)
RGB_PARAMS_1408 = [610.9, 715.1, 716.6, 0.3958, -0.3556, -0.2226, 1.4507, -1.6972, 0.6125,
                   5.6e-4, -2.2e-4, -3.9e-4, 2.5e-4, 6.0e-4, -1.0e-4]
RGB_SIZE_1408 = 1408
FACTORY_RGB_SIZE = 2880
# T_Device_Camera of the RGB camera: quaternion (w, [x, y, z]) and translation (m)
RGB_QUAT_WXYZ = (0.9426, (0.3336, 0.0121, 0.0054))
RGB_TRANSLATION = (-0.004, -0.012, -0.005)


# Aria Gen1 records 1408 / 704 px RGB as the central 2816 px of the sensor binned by 2 / 4.
RGB_CROP_PX = 32
RGB_BINNED_SOURCE_PX = FACTORY_RGB_SIZE - 2 * RGB_CROP_PX


def binned_params(params_full, size):
    """Factory (2880 px) parameters -> those of a 1408 or 704 px recording (crop 32 px, then bin)."""
    s = size / RGB_BINNED_SOURCE_PX
    p = list(params_full)
    p[0] *= s
    p[1] = (p[1] - RGB_CROP_PX + 0.5) * s - 0.5
    p[2] = (p[2] - RGB_CROP_PX + 0.5) * s - 0.5
    return p


def factory_params(params_1408=RGB_PARAMS_1408):
    """The same camera at the factory 2880 px size (inverse of binned_params at 1408 px)."""
    s = RGB_BINNED_SOURCE_PX / RGB_SIZE_1408
    p = list(params_1408)
    p[0] *= s
    p[1] = (p[1] + 0.5) * s - 0.5 + RGB_CROP_PX
    p[2] = (p[2] + 0.5) * s - 0.5 + RGB_CROP_PX
    return p


def write_device_calibration(path, params=None, quat=RGB_QUAT_WXYZ, translation=RGB_TRANSLATION):
    """Writes an Aria device-calibration JSON with the camera-rgb entry (factory 2880 px parameters)."""
    params = factory_params() if params is None else params
    doc = {"CameraCalibrations": [{
        "Calibrated": True, "Label": "camera-rgb", "SerialNumber": "synthetic",
        "Projection": {"Name": "FisheyeRadTanThinPrism", "Description": "Fisheye624", "Params": list(params)},
        "T_Device_Camera": {"Translation": list(translation), "UnitQuaternion": [quat[0], list(quat[1])]},
    }]}
    Path(path).write_text(json.dumps(doc))
    return path


def aria_camera(params=RGB_PARAMS_1408, size=RGB_SIZE_1408, quat=RGB_QUAT_WXYZ, translation=RGB_TRANSLATION):
    """The same camera as a projectaria-tools CameraCalibration."""
    from projectaria_tools.core import calibration
    from projectaria_tools.core.sophus import SE3
    t = SE3.from_quat_and_translation(quat[0], np.array(quat[1]), np.array(translation))
    return calibration.CameraCalibration("camera-rgb", calibration.CameraModelType.FISHEYE624,
                                         np.array(params, dtype=float), t, size, size, None, np.pi, "synthetic")


def aria_data_bin(release=False):
    """Path of the `aria-data` binary: $ARIA_DATA_BIN, else built with cargo in $CARGO_TARGET_DIR
    (dev profile for tests, whose dependencies are optimised anyway; release for the benchmark)."""
    if os.environ.get("ARIA_DATA_BIN"):
        return os.environ["ARIA_DATA_BIN"]
    # The binary scripts/setup built (`cargo build --release --workspace`): no rebuild inside the tests'
    # network namespace, where cargo cannot reach the registry.
    built = Path(os.environ.get("HEAD_BIN_DIR", str(REPO / "target" / "release"))) / "aria-data"
    if built.exists():
        return str(built)
    target = os.environ.get("CARGO_TARGET_DIR", str(REPO / "target"))
    profile = ["--release"] if release else []
    subprocess.run(["cargo", "build", *profile, "-q", "-p", "aria-data", "--bin", "aria-data"],
                   cwd=REPO, check=True, env={**os.environ, "CARGO_TARGET_DIR": target})
    return str(Path(target) / ("release" if release else "debug") / "aria-data")


def run_aria_data(*args):
    subprocess.run([aria_data_bin(), *map(str, args)], check=True)


def write_csv(path, rows):
    with open(path, "w") as f:
        for row in rows:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def read_csv(path):
    return np.loadtxt(path, delimiter=",", ndmin=2)
