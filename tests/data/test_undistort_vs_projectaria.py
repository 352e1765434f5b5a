"""Fisheye -> 640x480 pinhole (f = 320 px, 90 degrees horizontal) undistortion of aria-data against
projectaria-tools' own `distort_by_calibration` with a linear camera: PSNR >= 40 dB on a rendered room."""
import numpy as np
import pytest

from aria_helpers import RGB_PARAMS_1408, RGB_SIZE_1408, aria_camera, run_aria_data, write_device_calibration

pytest.importorskip("projectaria_tools")
MIN_PSNR_DB = 40.0


def psnr_db(a, b):
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return 10 * np.log10(255.0 ** 2 / mse)


def test_undistortion_matches_projectaria_tools(tmp_path):
    from PIL import Image
    from projectaria_tools.core import calibration
    from synthetic_recording import T_DEVICE_CAMERA, Fisheye624, device_pose, render

    fisheye = render(Fisheye624(RGB_PARAMS_1408), device_pose(1.0) @ T_DEVICE_CAMERA, RGB_SIZE_1408)
    Image.fromarray(fisheye).save(tmp_path / "fisheye.png")
    calib = write_device_calibration(tmp_path / "calibration.json")
    run_aria_data("undistort", "--calibration", calib, "--width", RGB_SIZE_1408, "--height", RGB_SIZE_1408,
                  "--input", tmp_path / "fisheye.png", "--output", tmp_path / "ours.png")
    ours = np.asarray(Image.open(tmp_path / "ours.png"))
    pinhole = calibration.get_linear_camera_calibration(640, 480, 320.0)
    theirs = calibration.distort_by_calibration(fisheye, pinhole, aria_camera())
    assert ours.shape == theirs.shape == (480, 640, 3)
    value = psnr_db(ours, theirs)
    print(f"undistortion PSNR vs projectaria-tools: {value:.1f} dB")
    assert value >= MIN_PSNR_DB
    # the image has content everywhere (the 90 degree view lies inside the 110 degree fisheye)
    assert (ours.sum(axis=2) > 0).mean() > 0.99
