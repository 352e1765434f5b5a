"""The `onnx` backend's contract, from outside: `navigation_predict` (Rust: OpenCV resize, ORT) on PNG
images against onnxruntime in Python fed with a numpy reference preprocessing, and against the
synthetic model's closed form; Gram-Schmidt and composition recomputed here; a model that breaks the
contract is refused with exit code 2.

Run: .venv/bin/python -m pytest tests/navigation/test_onnx_contract.py (ORT_DYLIB_PATH from .venv/head.env)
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
import make_synthetic_nav_model as synth  # noqa: E402
import navhelpers as nh  # noqa: E402
from harness.pytest_plugin import require_executable  # noqa: E402

ort = pytest.importorskip("onnxruntime")
MODEL = Path(__file__).resolve().parent / "synthetic_nav.onnx"
# Float reference resize vs OpenCV's 8-bit one: at most one grey level per pixel, which the model's
# image means see as a few 1e-5.
RAW_TOLERANCE = 1e-4


def images(tmp_path):
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:480, 0:640]
    gradient = np.stack([xx * 255 / 639, yy * 255 / 479, (xx + yy) * 255 / 1118], axis=-1).astype(np.uint8)
    gradient[:120, :160] = [250, 10, 10]  # a red block top left: top/bottom and RGB order matter
    noise = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    odd = rng.integers(0, 256, size=(250, 333, 3), dtype=np.uint8)
    out = []
    for name, a, goal in [("gradient", gradient, (480.0, 100.0)), ("noise", noise, (12.5, 230.0)),
                          ("odd", odd, (166.0, 125.0))]:
        p = tmp_path / f"{name}.png"
        Image.fromarray(a).save(p)
        out.append((p, a, goal))
    return out


def predict(model: Path, image: Path, goal) -> dict:
    exe = require_executable("navigation_predict")
    if not os.environ.get("ORT_DYLIB_PATH"):
        pytest.skip("ORT_DYLIB_PATH not set (source .venv/head.env)")
    out = subprocess.run([str(exe), "--model", str(model), "--image", str(image), "--goal", str(goal[0]),
                          str(goal[1])], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_checked_in_model_is_what_the_script_builds(tmp_path):
    """Same I/O and the same outputs as a fresh build (not bytes: serialisation may change with onnx)."""
    fresh = tmp_path / "m.onnx"
    synth.main([str(fresh)])
    a = ort.InferenceSession(str(MODEL), providers=["CPUExecutionProvider"])
    b = ort.InferenceSession(str(fresh), providers=["CPUExecutionProvider"])
    for s in (a, b):
        assert [(i.name, i.shape) for i in s.get_inputs()] == [("image", [1, 3, 168, 224]), ("goal", [1, 2])]
        assert [(o.name, o.shape) for o in s.get_outputs()] == [("relative_poses", [1, 10, 9])]
        assert s.get_modelmeta().custom_metadata_map.get("head_nav_contract") == "1"
    rng = np.random.default_rng(1)
    for _ in range(3):
        feed = {"image": rng.normal(size=(1, 3, 168, 224)).astype(np.float32),
                "goal": rng.uniform(-1, 1, size=(1, 2)).astype(np.float32)}
        assert np.array_equal(a.run(None, feed)[0], b.run(None, feed)[0]), "regenerate synthetic_nav.onnx"


def test_rust_predictions_match_onnxruntime_and_the_closed_form(tmp_path):
    session = ort.InferenceSession(str(MODEL), providers=["CPUExecutionProvider"])
    for path, rgb, goal in images(tmp_path):
        got = predict(MODEL, path, goal)
        h, w = rgb.shape[:2]
        goal_n = np.array([[2 * goal[0] / w - 1, 2 * goal[1] / h - 1]], dtype=np.float32)
        assert np.allclose(got["goal"], goal_n[0], atol=1e-7)
        image = nh.preprocess(rgb)
        reference = session.run(None, {"image": image, "goal": goal_n})[0][0]
        raw = np.array(got["raw"])
        assert raw.shape == (10, 9)
        assert np.abs(raw - reference).max() < RAW_TOLERANCE, (path.name, np.abs(raw - reference).max())
        assert np.abs(raw - synth.expected_output(image, goal_n)[0]).max() < RAW_TOLERANCE
        # Orthonormalised and composed as the contract says.
        for (r, t), pose in zip(nh.compose(raw), got["poses"]):
            assert np.allclose(pose["position"], t, atol=1e-9)
            assert np.allclose(nh.rotation_of(pose["orientation_xyzw"]), r, atol=1e-9)


def test_a_model_that_breaks_the_contract_is_refused(tmp_path):
    exe = require_executable("navigation_predict")
    if not os.environ.get("ORT_DYLIB_PATH"):
        pytest.skip("ORT_DYLIB_PATH not set (source .venv/head.env)")
    bad = tmp_path / "five_steps.onnx"
    synth.main([str(bad), "--variant", "wrong_shape"])
    image = tmp_path / "i.png"
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(image)
    out = subprocess.run([str(exe), "--model", str(bad), "--image", str(image), "--goal", "1", "2"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "relative_poses" in out.stderr and "[1, 10, 9]" in out.stderr, out.stderr
    missing = subprocess.run([str(exe), "--model", str(tmp_path / "none.onnx"), "--image", str(image),
                              "--goal", "1", "2"], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "does not exist" in missing.stderr
