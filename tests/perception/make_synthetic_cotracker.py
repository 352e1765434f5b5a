#!/usr/bin/env python3
"""Builds a tiny ONNX model with the CoTracker3-online I/O contract of nodes/tracking (see its README)
whose outputs are a known function of its inputs, so the Rust side (frame order, RGB order, 0..255
scaling, resizing, coordinate mapping, query time index, output parsing) can be checked exactly.

Inputs:  video   float32 [1, T, 3, H, W]  (T dynamic, H=48, W=64 static), RGB in 0..255
         queries float32 [1, N, 3]        (t, x, y) in model pixels
Outputs (m_c[t] = mean over the frame of channel c at time t, in 0..255):
         tracks     [1, T, N, 2]: x = qx + qt + 10 * m_R[t] / 255,  y = qy + 10 * m_B[t] / 255
         visibility [1, T, N]   : m_G[t] / 255
         confidence [1, T, N]   : m_R[t] / 255

Usage: make_synthetic_cotracker.py OUT.onnx
"""
import sys

import onnx
from onnx import TensorProto, helper

HEIGHT, WIDTH = 48, 64


def const(name, values, dtype=TensorProto.INT64, dims=None):
    return helper.make_node(
        "Constant", [], [name],
        value=helper.make_tensor(name + "_v", dtype, dims if dims is not None else [len(values)], values))


def build():
    video = helper.make_tensor_value_info("video", TensorProto.FLOAT, [1, "T", 3, HEIGHT, WIDTH])
    queries = helper.make_tensor_value_info("queries", TensorProto.FLOAT, [1, "N", 3])
    tracks = helper.make_tensor_value_info("tracks", TensorProto.FLOAT, [1, "T", "N", 2])
    visibility = helper.make_tensor_value_info("visibility", TensorProto.FLOAT, [1, "T", "N"])
    confidence = helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [1, "T", "N"])
    nodes = [
        # Channel means per frame: [1, T, 3]
        helper.make_node("ReduceMean", ["video"], ["means"], axes=[3, 4], keepdims=0),
        const("i0", [0]), const("i1", [1]), const("i2", [2]),
        const("scale10", [10.0 / 255.0], TensorProto.FLOAT, []),
        const("inv255", [1.0 / 255.0], TensorProto.FLOAT, []),
        const("zero", [0.0], TensorProto.FLOAT, []),
        # m_c as [1, T, 1]
        helper.make_node("Gather", ["means", "i0"], ["m_r"], axis=2),
        helper.make_node("Gather", ["means", "i1"], ["m_g"], axis=2),
        helper.make_node("Gather", ["means", "i2"], ["m_b"], axis=2),
        # query parts as [1, 1, N]
        helper.make_node("Gather", ["queries", "i0"], ["q_t_n"], axis=2),
        helper.make_node("Gather", ["queries", "i1"], ["q_x_n"], axis=2),
        helper.make_node("Gather", ["queries", "i2"], ["q_y_n"], axis=2),
        helper.make_node("Transpose", ["q_t_n"], ["q_t"], perm=[0, 2, 1]),
        helper.make_node("Transpose", ["q_x_n"], ["q_x"], perm=[0, 2, 1]),
        helper.make_node("Transpose", ["q_y_n"], ["q_y"], perm=[0, 2, 1]),
        # x = qx + qt + 10 m_R / 255 ; y = qy + 10 m_B / 255 -> [1, T, N]
        helper.make_node("Mul", ["m_r", "scale10"], ["dx"]),
        helper.make_node("Mul", ["m_b", "scale10"], ["dy"]),
        helper.make_node("Add", ["q_x", "q_t"], ["x0"]),
        helper.make_node("Add", ["x0", "dx"], ["x"]),
        helper.make_node("Add", ["q_y", "dy"], ["y"]),
        helper.make_node("Unsqueeze", ["x", "i3"], ["x_u"]),
        helper.make_node("Unsqueeze", ["y", "i3"], ["y_u"]),
        helper.make_node("Concat", ["x_u", "y_u"], ["tracks"], axis=3),
        # broadcast the per-frame values over N
        helper.make_node("Mul", ["q_x", "zero"], ["zeros_n"]),
        helper.make_node("Mul", ["m_g", "inv255"], ["vis_t"]),
        helper.make_node("Add", ["vis_t", "zeros_n"], ["visibility"]),
        helper.make_node("Mul", ["m_r", "inv255"], ["conf_t"]),
        helper.make_node("Add", ["conf_t", "zeros_n"], ["confidence"]),
    ]
    nodes.insert(1, const("i3", [3]))
    # Gather with a 1-element index keeps the axis: means [1,T,3] -> [1,T,1]; queries [1,N,3] -> [1,N,1].
    graph = helper.make_graph(nodes, "synthetic_cotracker", [video, queries], [tracks, visibility, confidence])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="make_synthetic_cotracker")
    model.ir_version = 8
    onnx.checker.check_model(model, full_check=True)
    return model


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    onnx.save(build(), sys.argv[1])
    print(f"wrote {sys.argv[1]}")
