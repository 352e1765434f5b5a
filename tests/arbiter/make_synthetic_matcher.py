#!/usr/bin/env python3
"""Writes tests/arbiter/synthetic_matcher.onnx: a model with the arbiter's LoFTR-style matcher
contract (nodes/arbiter/README.md) whose output is a known function of its inputs, for the
contract test of the `onnx` backend (nodes/arbiter/tests/onnx_matcher.rs).

Inputs `image0`, `image1`: float32 [1, 1, 48, 64] (grey, [0, 1]). With c_k the intensity-weighted
centroid of image k (model pixels) and G a fixed 6 x 8 grid of model pixels:
  keypoints0 = G                              [48, 2]
  keypoints1 = G + (c_1 - c_0) + O            [48, 2]
  confidence = C                              [48]
O is zero except for 6 "outliers": 3 with confidence 0.9 and offsets of 7-12 model pixels (RANSAC
must reject them) and 3 with confidence 0.1 and the same kind of offsets (the confidence floor
must drop them). So for two images that differ by a translation t, every inlier says t.

Usage: .venv/bin/python tests/arbiter/make_synthetic_matcher.py [OUT]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

H, W = 48, 64
ROWS, COLS = 6, 8


def grid() -> np.ndarray:
    ys = np.linspace(6, H - 7, ROWS)
    xs = np.linspace(6, W - 7, COLS)
    return np.array([[x, y] for y in ys for x in xs], dtype=np.float32)


def outliers(n: int) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.zeros((n, 2), dtype=np.float32)
    confidence = np.full(n, 0.95, dtype=np.float32)
    for k, i in enumerate([5, 17, 30]):
        offsets[i] = [7.0 + 2 * k, -9.0 + 3 * k]
        confidence[i] = 0.9
    for k, i in enumerate([9, 22, 41]):
        offsets[i] = [-12.0 + k, 8.0 - 2 * k]
        confidence[i] = 0.1
    return offsets, confidence


def build() -> onnx.ModelProto:
    g = grid()
    o, c = outliers(len(g))
    xs = np.tile(np.arange(W, dtype=np.float32), (H, 1)).reshape(1, 1, H, W)
    ys = np.tile(np.arange(H, dtype=np.float32).reshape(H, 1), (1, W)).reshape(1, 1, H, W)
    inits = [
        numpy_helper.from_array(g, "grid"),
        numpy_helper.from_array(o, "offsets"),
        numpy_helper.from_array(c, "confidence_values"),
        numpy_helper.from_array(xs, "xs"),
        numpy_helper.from_array(ys, "ys"),
        numpy_helper.from_array(np.array([1, 2, 3], dtype=np.int64), "axes"),
    ]
    nodes = []
    for k in ("0", "1"):
        img = f"image{k}"
        nodes += [
            helper.make_node("ReduceSum", [img, "axes"], [f"mass{k}"], keepdims=0),
            helper.make_node("Mul", [img, "xs"], [f"wx{k}"]),
            helper.make_node("Mul", [img, "ys"], [f"wy{k}"]),
            helper.make_node("ReduceSum", [f"wx{k}", "axes"], [f"sx{k}"], keepdims=0),
            helper.make_node("ReduceSum", [f"wy{k}", "axes"], [f"sy{k}"], keepdims=0),
            helper.make_node("Div", [f"sx{k}", f"mass{k}"], [f"cx{k}"]),
            helper.make_node("Div", [f"sy{k}", f"mass{k}"], [f"cy{k}"]),
        ]
    nodes += [
        helper.make_node("Sub", ["cx1", "cx0"], ["dx"]),
        helper.make_node("Sub", ["cy1", "cy0"], ["dy"]),
        helper.make_node("Concat", ["dx", "dy"], ["d"], axis=0),  # [2]
        helper.make_node("Add", ["grid", "d"], ["moved"]),
        helper.make_node("Add", ["moved", "offsets"], ["keypoints1"]),
        helper.make_node("Identity", ["grid"], ["keypoints0"]),
        helper.make_node("Identity", ["confidence_values"], ["confidence"]),
    ]
    image = lambda name: helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, 1, H, W])  # noqa: E731
    n = len(g)
    graph = helper.make_graph(
        nodes,
        "synthetic_matcher",
        [image("image0"), image("image1")],
        [
            helper.make_tensor_value_info("keypoints0", TensorProto.FLOAT, [n, 2]),
            helper.make_tensor_value_info("keypoints1", TensorProto.FLOAT, [n, 2]),
            helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [n]),
        ],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="head-arbiter-tests")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).with_name("synthetic_matcher.onnx")
    onnx.save(build(), out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
