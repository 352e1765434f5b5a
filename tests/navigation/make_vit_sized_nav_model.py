"""A navigation model of the paper's size with random weights, for timing only (its output means
nothing): DINOv2 ViT-S/14 on the contract's 224x168 input (16 x 12 = 192 patches of 14 px, 384 wide,
12 blocks of 6-head attention and a 4x MLP), the goal as a token with a positional embedding, and a
4-block transformer decoder whose 10 queries attend to the image tokens and become the 10 x 9
relative poses. About 26 M parameters (~100 MB), so it is written where asked, not checked in.

    python tests/navigation/make_vit_sized_nav_model.py /tmp/vit_nav.onnx
    target/release/navigation_bench --model /tmp/vit_nav.onnx
"""
from __future__ import annotations

import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

D, HEADS, MLP, ENC_BLOCKS, DEC_BLOCKS, PATCH = 384, 6, 1536, 12, 4, 14
TOKENS = (224 // PATCH) * (168 // PATCH)
OPSET = 17


class Graph:
    def __init__(self, seed=0):
        self.nodes, self.inits, self.n = [], [], 0
        self.rng = np.random.default_rng(seed)

    def name(self, p):
        self.n += 1
        return f"{p}_{self.n}"

    def w(self, *shape, scale=0.02):
        n = self.name("w")
        self.inits.append(numpy_helper.from_array((self.rng.standard_normal(shape) * scale).astype(np.float32), n))
        return n

    def c(self, value, dtype=np.int64):
        n = self.name("c")
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), n))
        return n

    def op(self, kind, inputs, **attrs):
        out = self.name(kind.lower())
        self.nodes.append(helper.make_node(kind, inputs, [out], **attrs))
        return out

    def linear(self, x, d_in, d_out):
        return self.op("Add", [self.op("MatMul", [x, self.w(d_in, d_out)]), self.w(d_out)])

    def norm(self, x):
        return self.op("LayerNormalization", [x, self.c(np.ones(D), np.float32), self.c(np.zeros(D), np.float32)],
                       axis=-1)

    def heads(self, x):  # [N, D] -> [H, N, D/H]
        return self.op("Transpose", [self.op("Reshape", [x, self.c([-1, HEADS, D // HEADS])])], perm=[1, 0, 2])

    def attention(self, q_in, kv_in):
        q, k, v = (self.heads(self.linear(t, D, D)) for t in (q_in, kv_in, kv_in))
        scores = self.op("Mul", [self.op("MatMul", [q, self.op("Transpose", [k], perm=[0, 2, 1])]),
                                 self.c(1.0 / np.sqrt(D // HEADS), np.float32)])
        out = self.op("MatMul", [self.op("Softmax", [scores], axis=-1), v])
        merged = self.op("Reshape", [self.op("Transpose", [out], perm=[1, 0, 2]), self.c([-1, D])])
        return self.linear(merged, D, D)

    def mlp(self, x):
        h = self.linear(x, D, MLP)
        h = self.op("Mul", [h, self.op("Sigmoid", [self.op("Mul", [h, self.c(1.702, np.float32)])])])  # GELU
        return self.linear(h, MLP, D)

    def block(self, x, memory=None):
        x = self.op("Add", [x, self.attention(self.norm(x), self.norm(x) if memory is None else memory)])
        return self.op("Add", [x, self.mlp(self.norm(x))])


def build() -> onnx.ModelProto:
    g = Graph()
    patches = g.op("Conv", ["image", g.w(D, 3, PATCH, PATCH), g.w(D)], strides=[PATCH, PATCH])  # [1, D, 12, 16]
    tokens = g.op("Transpose", [g.op("Reshape", [patches, g.c([D, TOKENS])])], perm=[1, 0])  # [192, D]
    tokens = g.op("Add", [tokens, g.w(TOKENS, D)])
    goal_token = g.op("Add", [g.linear("goal", 2, D), g.w(1, D)])  # goal with its positional embedding
    x = g.op("Concat", [goal_token, tokens], axis=0)
    for _ in range(ENC_BLOCKS):
        x = g.block(x)
    memory = g.norm(x)
    q = g.w(10, D)
    for _ in range(DEC_BLOCKS):
        q = g.block(q, memory)
    out = g.op("Reshape", [g.linear(g.norm(q), D, 9), g.c([1, 10, 9])])
    g.nodes.append(helper.make_node("Identity", [out], ["relative_poses"]))
    graph = helper.make_graph(
        g.nodes, "vit_sized_head_navigation",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 168, 224]),
         helper.make_tensor_value_info("goal", TensorProto.FLOAT, [1, 2])],
        [helper.make_tensor_value_info("relative_poses", TensorProto.FLOAT, [1, 10, 9])], g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    helper.set_model_props(model, {"head_nav_contract": "1"})
    onnx.checker.check_model(model)
    return model


if __name__ == "__main__":
    m = build()
    onnx.save(m, sys.argv[1])
    params = sum(int(np.prod(t.dims)) for t in m.graph.initializer)
    print(f"wrote {sys.argv[1]}: {params / 1e6:.1f} M parameters")
