"""`navigation_eval` (the paper's open-loop metric) on a tiny dataset in the `headctl data aria` format,
built here: images, goals and ground-truth futures (optical frame, each pose relative to the previous
one) made from the synthetic model's own predictions plus known lateral offsets, so every error is
known: clip `exact` 0 m, `near` 0.05 k m at step k (final 0.5 m: success), `far` 0.1 k m (final 1.0 m:
a miss).

Run: .venv/bin/python -m pytest tests/navigation/test_navigation_eval.py (ORT_DYLIB_PATH from .venv/head.env)
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
import navhelpers as nh  # noqa: E402
from harness.pytest_plugin import require_executable  # noqa: E402

ort = pytest.importorskip("onnxruntime")
MODEL = Path(__file__).resolve().parent / "synthetic_nav.onnx"
OFFSETS_M = {"exact": 0.0, "near": 0.05, "far": 0.1}
FRAMES_PER_CLIP = 4
W, H = 160, 120


def future_in_dataset_convention(poses):
    """Link-frame poses relative to the current camera -> optical-frame poses relative to the previous."""
    o = nh.OPTICAL_IN_BODY
    prev_r, prev_t = o, np.zeros(3)
    out = []
    for r, t in poses:
        opt_r = r @ o
        d_r = prev_r.T @ opt_r
        d_t = prev_r.T @ (t - prev_t)
        out.append([*d_t, *nh.quat_xyzw_of(d_r)])
        prev_r, prev_t = opt_r, t
    return out


def make_dataset(root: Path):
    session = ort.InferenceSession(str(MODEL), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(3)
    (root / "images").mkdir(parents=True)
    lines, expected = [], {}
    for clip, offset in OFFSETS_M.items():
        (root / "images" / clip).mkdir()
        for frame in range(FRAMES_PER_CLIP):
            rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
            rel = f"images/{clip}/{frame:06d}.png"
            Image.fromarray(rgb).save(root / rel)
            goal_px = [float(rng.uniform(0, W)), float(rng.uniform(0, H))]
            goal = np.array([[2 * goal_px[0] / W - 1, 2 * goal_px[1] / H - 1]], dtype=np.float32)
            raw = session.run(None, {"image": nh.preprocess(rgb), "goal": goal})[0][0]
            truth = [(r, t + np.array([0.0, offset * (k + 1), 0.0])) for k, (r, t) in enumerate(nh.compose(raw))]
            lines.append(json.dumps({"clip": clip, "frame": frame, "timestamp_ns": frame * 10**8, "image": rel,
                                     "goal_px": goal_px, "goal_world": [0, 0, 0],
                                     "future": future_in_dataset_convention(truth), "camera_elevation_rad": 0.0}))
        expected[clip] = (offset * 5.5, offset * 10.0)
    (root / "samples.jsonl").write_text("\n".join(lines) + "\n")
    (root / "manifest.json").write_text(json.dumps({
        "format": "head-nav-samples/1", "config": {"horizon": 10, "future_step_s": 0.1, "robot_speed_ratio": 7.0},
        "table": "samples.jsonl"}))
    return expected


def run_eval(*args):
    exe = require_executable("navigation_eval")
    if not os.environ.get("ORT_DYLIB_PATH"):
        pytest.skip("ORT_DYLIB_PATH not set (source .venv/head.env)")
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=120)


def test_the_open_loop_table_has_the_known_errors_and_success_rate(tmp_path):
    expected = make_dataset(tmp_path / "ds")
    out = run_eval("--dataset", tmp_path / "ds", "--model", MODEL, "--out", tmp_path / "report.json")
    assert out.returncode == 0, out.stderr
    assert "SR" in out.stdout and "Error (m)" in out.stdout and "far" in out.stdout, out.stdout
    report = json.loads((tmp_path / "report.json").read_text())
    clips = {c["name"]: c for c in report["clips"]}
    for clip, (mean_m, final_m) in expected.items():
        # Float reference preprocessing vs OpenCV's: a few 1e-5 m.
        assert abs(clips[clip]["mean_error_m"] - mean_m) < 1e-3, (clip, clips[clip])
        assert abs(clips[clip]["mean_final_error_m"] - final_m) < 1e-3, (clip, clips[clip])
        assert clips[clip]["samples"] == FRAMES_PER_CLIP
    assert clips["exact"]["success_rate"] == 1.0 and clips["near"]["success_rate"] == 1.0
    assert clips["far"]["success_rate"] == 0.0
    overall = report["overall"]
    assert overall["samples"] == 3 * FRAMES_PER_CLIP
    assert abs(overall["success_rate"] - 2 / 3) < 1e-9
    assert abs(overall["mean_error_m"] - np.mean([m for m, _ in expected.values()])) < 1e-3
    assert report["success_radius_m"] == 0.6 and len(report["samples"]) == 3 * FRAMES_PER_CLIP
    print(out.stdout)


def test_a_dataset_that_is_not_one_exits_with_code_2(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    out = run_eval("--dataset", tmp_path, "--model", MODEL, "--out", tmp_path / "r.json")
    assert out.returncode == 2 and "--dataset" in out.stderr and "format" in out.stderr, out.stderr
