"""`aria-data aria` on a synthetic recording with exactly known poses, points and gaze (synthetic_recording.py):
goals within 2 px of the truth, future trajectories within 1e-6, drops counted by reason."""
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from aria_helpers import run_aria_data

HERE = Path(__file__).resolve().parent
MAX_GOAL_ERROR_PX = 2.0
MAX_TRAJECTORY_ERROR = 1e-6


def make_recording(out, *extra):
    subprocess.run([sys.executable, str(HERE / "synthetic_recording.py"), str(out), *extra], check=True)
    return json.loads((out / "truth.json").read_text())


def read_samples(ds):
    return [json.loads(line) for line in (ds / "samples.jsonl").read_text().splitlines()]


def canonical(pose):
    """Quaternion sign fixed (qw >= 0) so equal rotations compare equal."""
    p = np.array(pose, dtype=float)
    if p[6] < 0:
        p[3:] = -p[3:]
    return p


def compare(truth, samples):
    expected = {(s["clip"], s["frame"]): s for s in truth["samples"] if s["status"] == "ok"}
    got = {(s["clip"], s["frame"]): s for s in samples}
    assert set(got) == set(expected)
    goal_errors, traj_errors = [], []
    for key, s in got.items():
        e = expected[key]
        goal_errors.append(np.linalg.norm(np.subtract(s["goal_px"], e["goal_px"])))
        assert len(s["future"]) == len(e["future"])
        for a, b in zip(s["future"], e["future"]):
            traj_errors.append(np.abs(canonical(a) - canonical(b)).max())
        assert np.allclose(s["goal_world"], truth["target_world"], atol=1e-9)
    return max(goal_errors), max(traj_errors)


@pytest.mark.parametrize("gaze_format", ["old", "new"])
def test_goals_and_futures_match_truth(tmp_path, gaze_format):
    rec, ds = tmp_path / "rec", tmp_path / "ds"
    truth = make_recording(rec, "--no-images", "--gaze-format", gaze_format)
    run_aria_data("aria", rec, "--out", ds, "--no-images")
    samples = read_samples(ds)
    assert len(samples) > 50
    goal_error, traj_error = compare(truth, samples)
    assert goal_error < MAX_GOAL_ERROR_PX, goal_error
    assert traj_error < MAX_TRAJECTORY_ERROR, traj_error
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["counts"]["samples"] == len(samples)
    # the two low-confidence decoys on the gaze ray were filtered, else they would have been the goal
    assert manifest["counts"]["semidense_points_filtered"] == 2


def test_goals_out_of_view_are_dropped_and_counted(tmp_path):
    """A robot camera looking 50 degrees down puts the far target above the image: those samples are dropped."""
    rec, ds = tmp_path / "rec", tmp_path / "ds"
    truth = make_recording(rec, "--no-images", "--robot-elevation-deg", "-50")
    run_aria_data("aria", rec, "--out", ds, "--no-images", "--robot-elevation-deg", "-50")
    status = Counter(s["status"] for s in truth["samples"])
    assert status["outside_image"] > 0
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["counts"]["dropped"].get("outside_image", 0) == status["outside_image"]
    goal_error, traj_error = compare(truth, read_samples(ds))
    assert goal_error < MAX_GOAL_ERROR_PX and traj_error < MAX_TRAJECTORY_ERROR


def test_images_previews_and_manifest_are_written(tmp_path):
    rec, ds = tmp_path / "rec", tmp_path / "ds"
    make_recording(rec, "--image-stride", "5")   # clips start on multiples of 5 frames
    run_aria_data("aria", rec, "--out", ds, "--frame-stride", "5")
    samples = read_samples(ds)
    from PIL import Image
    assert len(samples) > 10
    for s in samples:
        with Image.open(ds / s["image"]) as im:
            assert im.size == (640, 480)
            # The goal is the red target cube's centre: in the undistorted, upright, re-pitched image the
            # goal pixel must show the cube (checks rotation, undistortion and homography against the goal).
            r, g, b = np.asarray(im.convert("RGB"))[int(round(s["goal_px"][1])), int(round(s["goal_px"][0]))]
            assert r > 140 and g < 90 and b < 90, (s["image"], (r, g, b))
    assert sorted(p.name for p in (ds / "previews").iterdir()) == ["walk_a.png", "walk_b.png"]
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["robot_camera"]["fx"] == pytest.approx(320.0)
    assert manifest["config"]["robot_speed_ratio"] == 7.0


def test_bad_parameter_exits_2_naming_it(tmp_path):
    from aria_helpers import aria_data_bin
    rec = tmp_path / "rec"
    make_recording(rec, "--no-images")
    done = subprocess.run([aria_data_bin(), "aria", str(rec), "--out", str(tmp_path / "ds"), "--future-step-s", "0"],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert "future_step_s" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_broken_mps_file_is_reported_with_file_line_and_column(tmp_path):
    from aria_helpers import aria_data_bin
    rec = tmp_path / "rec"
    make_recording(rec, "--no-images")
    traj = rec / "mps" / "closed_loop_trajectory.csv"
    lines = traj.read_text().splitlines()
    fields = lines[5].split(",")
    fields[5] = "oops"   # tz_world_device
    lines[5] = ",".join(fields)
    traj.write_text("\n".join(lines) + "\n")
    done = subprocess.run([aria_data_bin(), "aria", str(rec), "--out", str(tmp_path / "ds"), "--no-images"],
                          capture_output=True, text=True)
    assert done.returncode == 1
    assert "closed_loop_trajectory.csv:6 column 'tz_world_device'" in done.stderr, done.stderr


def test_without_clip_marks_walking_is_split_automatically(tmp_path):
    rec, ds = tmp_path / "rec", tmp_path / "ds"
    make_recording(rec, "--no-images")
    (rec / "clips.yaml").unlink()
    run_aria_data("aria", rec, "--out", ds, "--no-images", "--goal-gaze", "horizon-end")
    manifest = json.loads((ds / "manifest.json").read_text())
    assert [c["name"] for c in manifest["clips"]] == ["auto_000"]   # 5 s of walking: one 4 s clip
    assert manifest["counts"]["samples"] > 30
    for s in read_samples(ds):   # the person looks at the target throughout, so every goal is the target
        assert np.allclose(s["goal_world"], json.loads((rec / "truth.json").read_text())["target_world"])
