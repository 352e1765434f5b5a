"""Builds a synthetic navigation model of the ONNX contract v1 (nodes/navigation/README.md) with the
`onnx` package: no training, a closed-form function of the inputs, so tests can predict its output.

    image [1, 3, 168, 224] (ImageNet-normalised RGB), goal [1, 2] in [-1, 1]  ->  relative_poses [1, 10, 9]

Per step k = 0..9 (each pose relative to the previous one, nav_camera_link: x forward, y left, z up):
    m      = per-channel mean of `image`                          (3 values)
    speed  = SPEED_BASE_M + SPEED_WEIGHTS . m                      (R and B weigh differently: RGB order matters)
    lat    = LATERAL_GAIN * (mean of the top half - mean of the bottom half)   (rows vs columns matter)
    yaw    = -YAW_GAIN * gx        (a goal right of centre turns right: walking towards its bearing)
    tz     = -CLIMB_GAIN * gy
    f_k    = 1 - STEP_DECAY * k    (later steps are shorter: step order matters)
    row_k  = [f_k speed cos(yaw), f_k (speed sin(yaw) + lat), f_k tz,  cos(yaw), sin(yaw), 0,  -sin(yaw), cos(yaw), 0]

`expected_output(image, goal)` is the same function in numpy. Usage:
    python tests/navigation/make_synthetic_nav_model.py OUT.onnx [--variant wrong_shape]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

HEIGHT, WIDTH, HORIZON, POSE_DIM = 168, 224, 10, 9
SPEED_BASE_M = 0.25
SPEED_WEIGHTS = np.array([0.04, 0.0, -0.03], dtype=np.float32)
LATERAL_GAIN = 0.02
YAW_GAIN = 0.12
CLIMB_GAIN = 0.01
STEP_DECAY = 0.04
OPSET = 17


def expected_output(image: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The model's function in numpy: image [1, 3, H, W], goal [1, 2] -> [1, 10, 9] (float64)."""
    image = image.astype(np.float64)
    m = image.mean(axis=(2, 3))[0]
    speed = SPEED_BASE_M + float(SPEED_WEIGHTS.astype(np.float64) @ m)
    half = image.shape[2] // 2
    lat = LATERAL_GAIN * (image[:, :, :half].mean() - image[:, :, half:].mean())
    gx, gy = float(goal[0, 0]), float(goal[0, 1])
    yaw = -YAW_GAIN * gx
    tz = -CLIMB_GAIN * gy
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((1, HORIZON, POSE_DIM))
    for k in range(HORIZON):
        f = 1.0 - STEP_DECAY * k
        out[0, k] = [f * speed * c, f * (speed * s + lat), f * tz, c, s, 0.0, -s, c, 0.0]
    return out


def const(name: str, value) -> onnx.NodeProto:
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(np.asarray(value), name))


def build(variant: str = "contract") -> onnx.ModelProto:
    nodes = [
        const("speed_w", SPEED_WEIGHTS.reshape(3, 1)),
        const("speed_b", np.array([[SPEED_BASE_M]], dtype=np.float32)),
        const("lat_gain", np.array([[LATERAL_GAIN]], dtype=np.float32)),
        const("yaw_gain", np.array([[-YAW_GAIN]], dtype=np.float32)),
        const("climb_gain", np.array([[-CLIMB_GAIN]], dtype=np.float32)),
        const("zero", np.zeros((1, 1), dtype=np.float32)),
        const("half_lo", np.array([0], dtype=np.int64)),
        const("half_mid", np.array([HEIGHT // 2], dtype=np.int64)),
        const("half_hi", np.array([HEIGHT], dtype=np.int64)),
        const("axis_h", np.array([2], dtype=np.int64)),
        const("g0", np.array([0], dtype=np.int64)),
        const("g1", np.array([1], dtype=np.int64)),
        const("g2", np.array([2], dtype=np.int64)),
        const("axis_1", np.array([1], dtype=np.int64)),
        const("shape_11", np.array([1, 1], dtype=np.int64)),
    ]
    # Translation columns shrink by f_k; rotation columns do not.
    scale = np.ones((1, HORIZON, POSE_DIM), dtype=np.float32)
    for k in range(HORIZON):
        scale[0, k, :3] = 1.0 - STEP_DECAY * k
    nodes.append(const("step_scale", scale))
    nodes += [
        helper.make_node("ReduceMean", ["image"], ["ch_mean"], axes=[2, 3], keepdims=0),
        helper.make_node("MatMul", ["ch_mean", "speed_w"], ["speed_lin"]),
        helper.make_node("Add", ["speed_lin", "speed_b"], ["speed"]),
        helper.make_node("Slice", ["image", "half_lo", "half_mid", "axis_h"], ["top"]),
        helper.make_node("Slice", ["image", "half_mid", "half_hi", "axis_h"], ["bottom"]),
        helper.make_node("ReduceMean", ["top"], ["top_mean4"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("ReduceMean", ["bottom"], ["bottom_mean4"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Sub", ["top_mean4", "bottom_mean4"], ["diff4"]),
        helper.make_node("Reshape", ["diff4", "shape_11"], ["diff"]),
        helper.make_node("Mul", ["diff", "lat_gain"], ["lat"]),
        helper.make_node("Slice", ["goal", "g0", "g1", "axis_1"], ["gx"]),
        helper.make_node("Slice", ["goal", "g1", "g2", "axis_1"], ["gy"]),
        helper.make_node("Mul", ["gx", "yaw_gain"], ["yaw"]),
        helper.make_node("Mul", ["gy", "climb_gain"], ["tz"]),
        helper.make_node("Cos", ["yaw"], ["c"]),
        helper.make_node("Sin", ["yaw"], ["s"]),
        helper.make_node("Neg", ["s"], ["neg_s"]),
        helper.make_node("Mul", ["speed", "c"], ["tx"]),
        helper.make_node("Mul", ["speed", "s"], ["ty_walk"]),
        helper.make_node("Add", ["ty_walk", "lat"], ["ty"]),
        helper.make_node("Concat", ["tx", "ty", "tz", "c", "s", "zero", "neg_s", "c", "zero"], ["row"], axis=1),
        helper.make_node("Unsqueeze", ["row", "axis_1"], ["row3"]),
        helper.make_node("Mul", ["row3", "step_scale"], ["relative_poses_full"]),
    ]
    if variant == "wrong_shape":
        # Only the first 5 steps: a model that breaks the contract.
        nodes += [
            const("s0", np.array([0], dtype=np.int64)),
            const("s5", np.array([5], dtype=np.int64)),
            helper.make_node("Slice", ["relative_poses_full", "s0", "s5", "axis_1"], ["relative_poses"]),
        ]
        out_shape = [1, 5, POSE_DIM]
    else:
        nodes.append(helper.make_node("Identity", ["relative_poses_full"], ["relative_poses"]))
        out_shape = [1, HORIZON, POSE_DIM]
    graph = helper.make_graph(
        nodes,
        "synthetic_head_navigation",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, HEIGHT, WIDTH]),
         helper.make_tensor_value_info("goal", TensorProto.FLOAT, [1, 2])],
        [helper.make_tensor_value_info("relative_poses", TensorProto.FLOAT, out_shape)],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="tests/navigation/make_synthetic_nav_model.py")
    model.ir_version = 8
    helper.set_model_props(model, {"head_nav_contract": "1"})
    onnx.checker.check_model(model)
    return model


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--variant", choices=["contract", "wrong_shape"], default="contract")
    a = p.parse_args(argv)
    onnx.save(build(a.variant), a.out)
    print(f"wrote {a.out} ({a.variant})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
