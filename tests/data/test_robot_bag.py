"""`aria-data robot` (`headctl data robot`) on a synthetic bag with exactly known head poses, camera mount and
goals (synthetic_bag.py, written by rosbags): goals within 2 px of the truth, future trajectories within 1e-6,
drops counted by reason, and the human and robot datasets share one manifest and table schema."""
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from aria_helpers import aria_data_bin

HERE = Path(__file__).resolve().parent
MAX_GOAL_ERROR_PX = 2.0
MAX_TRAJECTORY_ERROR = 1e-6
HORIZON = 10
ROBOT_STEP_S = 0.7   # the default human step 0.1 s times the speed ratio 7
CLIP = ("walk", 2.0, 14.0)

sys.path.insert(0, str(HERE))
import synthetic_bag  # noqa: E402


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot_bag")
    path = synthetic_bag.write_bag(out)
    (out / "clips.yaml").write_text(f"clips:\n  - {{name: {CLIP[0]}, start_s: {CLIP[1]}, end_s: {CLIP[2]}}}\n")
    return out, path, json.loads((out / "truth.json").read_text())


def convert(bag_dir, bag_path, ds, *extra, check=True):
    return subprocess.run([aria_data_bin(), "robot", str(bag_path), "-o", str(ds),
                           "--urdf", str(bag_dir / "robot.urdf"), *map(str, extra)],
                          capture_output=True, text=True, check=check)


def read_samples(ds):
    return [json.loads(line) for line in (ds / "samples.jsonl").read_text().splitlines()]


def quat_xyzw_to_matrix(q):
    x, y, z, w = np.asarray(q) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def check_against_truth(truth, samples, manifest, goal):
    expected = synthetic_bag.expected_samples(truth, CLIP[1], CLIP[2], HORIZON, ROBOT_STEP_S, goal=goal)
    ok = {e["frame"]: e for e in expected if e["status"] == "ok"}
    got = {s["frame"]: s for s in samples}
    assert set(got) == set(ok), (sorted(set(got) ^ set(ok)))
    assert len(ok) > 20
    goal_errors, pose_errors = [], []
    for frame, s in got.items():
        e = ok[frame]
        goal_errors.append(np.linalg.norm(np.subtract(s["goal_px"], e["goal_px"])))
        assert len(s["future"]) == HORIZON
        for a, b in zip(s["future"], e["future"]):
            b = np.array(b)
            pose_errors.append(np.abs(np.array(a[:3]) - b[:3, 3]).max())
            pose_errors.append(np.abs(quat_xyzw_to_matrix(a[3:]) - b[:3, :3]).max())
        if goal == "target":
            assert np.allclose(s["goal_world"], truth["cup_world"], atol=1e-12)
        else:
            assert s["goal_world"] is None
    print(f"{len(got)} samples; goal error max {max(goal_errors):.2e} px; future pose error max {max(pose_errors):.2e}")
    assert max(goal_errors) < MAX_GOAL_ERROR_PX
    assert max(pose_errors) < MAX_TRAJECTORY_ERROR
    dropped = Counter(e["status"] for e in expected if e["status"] != "ok")
    assert sum(dropped.values()) > 0, "the synthetic path must exercise the drops"
    assert manifest["counts"]["dropped"] == dict(dropped)
    assert manifest["counts"]["samples"] == len(samples)


def test_target_goals_and_futures_match_the_truth(bag, tmp_path):
    bag_dir, bag_path, truth = bag
    ds = tmp_path / "ds"
    done = convert(bag_dir, bag_path, ds, "--clips", bag_dir / "clips.yaml", "--goal", "target")
    print(done.stdout)
    manifest = json.loads((ds / "manifest.json").read_text())
    check_against_truth(truth, read_samples(ds), manifest, "target")
    assert manifest["embodiment"] == "robot"
    assert manifest["future_step_s"] == pytest.approx(ROBOT_STEP_S)
    assert manifest["robot_speed_ratio"] == 7.0
    assert manifest["robot_camera"]["fx"] == pytest.approx(truth["k"][0][0])
    assert manifest["source_camera"]["goal_source"] == "target"
    assert np.allclose(np.array(manifest["source_camera"]["t_pose_frame_camera_xyz_qxyzw"][:3]),
                       np.array(truth["t_head_camera"])[:3, 3], atol=1e-12)


def test_tracked_goals_are_used_and_hidden_tracks_dropped(bag, tmp_path):
    bag_dir, bag_path, truth = bag
    ds = tmp_path / "ds"
    convert(bag_dir, bag_path, ds, "--clips", bag_dir / "clips.yaml", "--no-images")   # auto: tracks present
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["source_camera"]["goal_source"] == "track"
    check_against_truth(truth, read_samples(ds), manifest, "track")
    assert manifest["counts"]["dropped"]["track_not_visible"] > 0


def test_images_show_the_goal_and_previews_are_written(bag, tmp_path):
    from PIL import Image
    bag_dir, bag_path, truth = bag
    ds = tmp_path / "ds"
    convert(bag_dir, bag_path, ds, "--clips", bag_dir / "clips.yaml", "--goal", "target")
    samples = read_samples(ds)
    for s in samples:
        with Image.open(ds / s["image"]) as im:
            assert im.size == (truth["width"], truth["height"])
            r, g, b = np.asarray(im.convert("RGB"))[int(round(s["goal_px"][1])), int(round(s["goal_px"][0]))]
            assert r > 200 and g < 60 and b < 60, (s["image"], (r, g, b))   # the red disk: rgb8 kept as RGB
    assert [p.name for p in (ds / "previews").iterdir()] == ["walk.png"]


def test_without_clip_marks_the_walk_is_found(bag, tmp_path):
    bag_dir, bag_path, truth = bag
    ds = tmp_path / "ds"
    convert(bag_dir, bag_path, ds, "--goal", "target", "--no-images")
    manifest = json.loads((ds / "manifest.json").read_text())
    assert [c["name"] for c in manifest["clips"]] == ["auto_000"]
    clip = manifest["clips"][0]
    # the head walks from 2 s to 14 s after the first image (the split works on 0.2 s windows)
    assert abs(clip["start_s"] - truth["stand_s"]) <= 0.21
    assert abs(clip["end_s"] - (truth["stand_s"] + truth["walk_s"])) <= 0.21
    assert manifest["counts"]["samples"] > 20


def test_bad_parameters_exit_2_naming_them(bag, tmp_path):
    bag_dir, bag_path, _ = bag
    done = convert(bag_dir, bag_path, tmp_path / "ds", "--horizon", "0", check=False)
    assert done.returncode == 2 and "horizon" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = subprocess.run([aria_data_bin(), "robot", str(bag_path), "-o", str(tmp_path / "ds"),
                           "--urdf", str(tmp_path / "missing.urdf")], capture_output=True, text=True)
    assert done.returncode == 2 and "urdf" in done.stderr
    done = convert(bag_dir, bag_path, tmp_path / "ds", "--target", "teapot", "--goal", "target", check=False)
    assert done.returncode == 1 and "teapot" in done.stderr


def test_human_and_robot_datasets_share_one_schema(bag, tmp_path):
    bag_dir, bag_path, _ = bag
    robot_ds = tmp_path / "robot"
    convert(bag_dir, bag_path, robot_ds, "--clips", bag_dir / "clips.yaml", "--no-images")
    rec, human_ds = tmp_path / "rec", tmp_path / "human"
    subprocess.run([sys.executable, str(HERE / "synthetic_recording.py"), str(rec), "--no-images"], check=True)
    subprocess.run([aria_data_bin(), "aria", str(rec), "-o", str(human_ds), "--no-images"], check=True)
    manifests = [json.loads((d / "manifest.json").read_text()) for d in (human_ds, robot_ds)]
    assert set(manifests[0]) == set(manifests[1])
    assert [m["embodiment"] for m in manifests] == ["human", "robot"]
    for key in ("format", "horizon", "pose_format", "pose_frame", "table"):
        assert manifests[0][key] == manifests[1][key], key
    assert set(manifests[0]["robot_camera"]) == set(manifests[1]["robot_camera"])
    assert set(manifests[0]["counts"]) == set(manifests[1]["counts"])
    # one future step of the human is the robot's divided by the speed ratio
    assert manifests[1]["future_step_s"] == pytest.approx(manifests[0]["future_step_s"] * manifests[0]["robot_speed_ratio"])
    rows = [read_samples(d)[0] for d in (human_ds, robot_ds)]
    assert set(rows[0]) == set(rows[1])
    for key, value in rows[0].items():
        if value is not None and rows[1][key] is not None:
            assert type(value) is type(rows[1][key]), key
    assert all(len(p) == 7 for r in rows for p in r["future"])
