"""Fisheye624 projection and unprojection of aria-data against projectaria-tools on 10,000 random points."""
import numpy as np
import pytest

from aria_helpers import (RGB_SIZE_1408, aria_camera, factory_params, read_csv, run_aria_data, write_csv,
                          write_device_calibration)

pytest.importorskip("projectaria_tools")

N_POINTS = 10_000
MAX_ERROR_PX = 1e-6
# Rays up to 55 degrees off axis: the RGB camera's 110 degree field of view.
MAX_POLAR_RAD = np.deg2rad(55.0)


def random_points(rng, n):
    polar = np.arccos(rng.uniform(np.cos(MAX_POLAR_RAD), 1.0, n))
    azimuth = rng.uniform(0.0, 2 * np.pi, n)
    depth = rng.uniform(0.2, 20.0, n)
    rays = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
    return rays * depth[:, None]


@pytest.fixture(scope="module")
def calib_file(tmp_path_factory):
    return write_device_calibration(tmp_path_factory.mktemp("calib") / "calibration.json")


def test_projection_matches_projectaria_tools(calib_file, tmp_path):
    rng = np.random.default_rng(7)
    points = random_points(rng, N_POINTS)
    write_csv(tmp_path / "points.csv", points)
    run_aria_data("project", "--calibration", calib_file, "--width", RGB_SIZE_1408, "--height", RGB_SIZE_1408,
                  "--input", tmp_path / "points.csv", "--output", tmp_path / "pixels.csv")
    ours = read_csv(tmp_path / "pixels.csv")
    cam = aria_camera()
    theirs = np.array([cam.project_no_checks(p) for p in points])
    error = np.linalg.norm(ours - theirs, axis=1)
    assert ours.shape == (N_POINTS, 2)
    assert error.max() < MAX_ERROR_PX, f"max projection difference {error.max():.3g} px"


def test_unprojection_matches_projectaria_tools(calib_file, tmp_path):
    rng = np.random.default_rng(8)
    cam = aria_camera()
    pixels = np.array([cam.project_no_checks(p) for p in random_points(rng, N_POINTS)])
    write_csv(tmp_path / "pixels.csv", pixels)
    run_aria_data("unproject", "--calibration", calib_file, "--width", RGB_SIZE_1408, "--height", RGB_SIZE_1408,
                  "--input", tmp_path / "pixels.csv", "--output", tmp_path / "rays.csv")
    ours = read_csv(tmp_path / "rays.csv")
    theirs = np.array([cam.unproject_no_checks(p) for p in pixels])
    assert np.all(np.isfinite(ours))
    # Express the ray difference in pixels: reproject both rays through the reference model.
    ours_px = np.array([cam.project_no_checks(r) for r in ours])
    theirs_px = np.array([cam.project_no_checks(r) for r in theirs])
    error = np.linalg.norm(ours_px - theirs_px, axis=1)
    assert error.max() < MAX_ERROR_PX, f"max unprojection difference {error.max():.3g} px"
    # and each of ours reprojects onto its input pixel
    assert np.linalg.norm(ours_px - pixels, axis=1).max() < MAX_ERROR_PX


def test_factory_calibration_is_rescaled_like_projectaria_tools(calib_file, tmp_path):
    """The JSON holds the 2880 px factory calibration; asking for 1408 px frames rescales it as Aria does."""
    from projectaria_tools.core import calibration
    full = aria_camera(params=factory_params(), size=2880)
    rescaled = calibration.rescale_camera_calibration(full, np.array([RGB_SIZE_1408, RGB_SIZE_1408], dtype=np.int32),
                                                      calibration.DeviceVersion.Gen1)
    points = random_points(np.random.default_rng(9), 200)
    write_csv(tmp_path / "points.csv", points)
    run_aria_data("project", "--calibration", calib_file, "--width", RGB_SIZE_1408, "--height", RGB_SIZE_1408,
                  "--input", tmp_path / "points.csv", "--output", tmp_path / "pixels.csv")
    ours = read_csv(tmp_path / "pixels.csv")
    theirs = np.array([rescaled.project_no_checks(p) for p in points])
    assert np.abs(ours - theirs).max() < MAX_ERROR_PX
