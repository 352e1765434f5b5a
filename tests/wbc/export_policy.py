#!/usr/bin/env python3
"""Builds an ONNX policy of the paper's architecture with seeded random weights, for tests and benchmarks.

Architecture (fact sheet §2.5): GRU(231 -> 256) over the 6-frame state window, read at `last_index`;
goal embedding Linear(G -> 256) -> ReLU -> Linear(256 -> 256), added to the GRU output; MLP
256 -> 2048 -> 2048 -> 1024 -> 1024 (ReLU) -> mu (29). The I/O contract is the one `whole_body_controller`
documents (inputs `state` [1,6,231] float32 normalised, `goal` [1,G] float32, `last_index` [1] int64;
output `action` [1,29] float32).

To export a trained PyTorch checkpoint to the same contract, note ONNX's GRU gate order is (z, r, h)
where PyTorch's is (r, z, n), and use linear_before_reset=1 (PyTorch applies r after the recurrent
linear map). This script writes random weights directly in ONNX order.

Usage: export_policy.py OUT.onnx [--normalizer OUT.yaml] [--seed N] [--goal-dim 134] [--small]
"""
import argparse

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

STATE_FRAMES, STATE_DIM, HIDDEN, NUM_JOINTS = 6, 231, 256, 29


def build(goal_dim: int, seed: int, mlp=(2048, 2048, 1024, 1024)) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)

    def weight(name, shape, fan_in):
        w = (rng.standard_normal(shape) / np.sqrt(fan_in)).astype(np.float32)
        return numpy_helper.from_array(w, name)

    inits = [
        weight("gru_W", (1, 3 * HIDDEN, STATE_DIM), STATE_DIM),
        weight("gru_R", (1, 3 * HIDDEN, HIDDEN), HIDDEN),
        weight("gru_B", (1, 6 * HIDDEN), HIDDEN),
        weight("goal_W0", (goal_dim, HIDDEN), goal_dim),
        weight("goal_b0", (HIDDEN,), HIDDEN),
        weight("goal_W1", (HIDDEN, HIDDEN), HIDDEN),
        weight("goal_b1", (HIDDEN,), HIDDEN),
        numpy_helper.from_array(np.array([1, HIDDEN], dtype=np.int64), "flat_shape"),
    ]
    nodes = [
        helper.make_node("Transpose", ["state"], ["state_tbf"], perm=[1, 0, 2]),
        helper.make_node(
            "GRU", ["state_tbf", "gru_W", "gru_R", "gru_B"], ["gru_Y", ""],
            hidden_size=HIDDEN, linear_before_reset=1,
        ),
        # gru_Y: [T, 1, 1, H]; pick the frame at last_index.
        helper.make_node("Gather", ["gru_Y", "last_index"], ["gru_last"], axis=0),
        helper.make_node("Reshape", ["gru_last", "flat_shape"], ["gru_out"]),
        helper.make_node("MatMul", ["goal", "goal_W0"], ["g0"]),
        helper.make_node("Add", ["g0", "goal_b0"], ["g0b"]),
        helper.make_node("Relu", ["g0b"], ["g0r"]),
        helper.make_node("MatMul", ["g0r", "goal_W1"], ["g1"]),
        helper.make_node("Add", ["g1", "goal_b1"], ["goal_embed"]),
        helper.make_node("Add", ["gru_out", "goal_embed"], ["h0"]),
    ]
    width, prev = HIDDEN, "h0"
    for k, out in enumerate(mlp):
        inits += [weight(f"mlp{k}_W", (width, out), width), weight(f"mlp{k}_b", (out,), width)]
        nodes += [
            helper.make_node("MatMul", [prev, f"mlp{k}_W"], [f"m{k}"]),
            helper.make_node("Add", [f"m{k}", f"mlp{k}_b"], [f"m{k}b"]),
            helper.make_node("Relu", [f"m{k}b"], [f"h{k + 1}"]),
        ]
        width, prev = out, f"h{k + 1}"
    inits += [weight("mu_W", (width, NUM_JOINTS), width), weight("mu_b", (NUM_JOINTS,), width)]
    nodes += [
        helper.make_node("MatMul", [prev, "mu_W"], ["mu0"]),
        helper.make_node("Add", ["mu0", "mu_b"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "head_tracking_policy",
        [
            helper.make_tensor_value_info("state", TensorProto.FLOAT, [1, STATE_FRAMES, STATE_DIM]),
            helper.make_tensor_value_info("goal", TensorProto.FLOAT, [1, goal_dim]),
            helper.make_tensor_value_info("last_index", TensorProto.INT64, [1]),
        ],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, NUM_JOINTS])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="head-export-policy")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def write_normalizer(path: str, seed: int) -> None:
    rng = np.random.default_rng(seed + 1)
    mean = rng.normal(0.0, 0.2, STATE_DIM)
    var = rng.uniform(0.05, 1.5, STATE_DIM)
    with open(path, "w") as f:
        f.write("# State normaliser of a randomly initialised test policy (seed %d).\n" % seed)
        f.write("mean: [%s]\n" % ", ".join(repr(float(v)) for v in mean))
        f.write("var: [%s]\n" % ", ".join(repr(float(v)) for v in var))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--normalizer")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--goal-dim", type=int, default=134)
    ap.add_argument("--small", action="store_true", help="a small MLP (256-256) for quick tests")
    args = ap.parse_args()
    mlp = (256, 256) if args.small else (2048, 2048, 1024, 1024)
    onnx.save(build(args.goal_dim, args.seed, mlp), args.out)
    if args.normalizer:
        write_normalizer(args.normalizer, args.seed)


if __name__ == "__main__":
    main()
