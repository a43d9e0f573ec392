"""Builds the tiny ONNX point networks the features3d tests load.

features = relu(points @ W + b), W 3x8, b 8 (values below), in two input
layouts: [1, N, 3] (tiny_pointnet_nc.onnx) and [1, 3, N] with output
[1, 8, N] (tiny_pointnet_cn.onnx). Run with any Python that has `onnx`:
    python make_tiny_pointnet.py
"""
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

W = np.array([[1, 0, 0, 1, -1, 0, 0.5, 2],
              [0, 1, 0, 1, 0, -1, 0.5, -1],
              [0, 0, 1, 1, 0, 0, -1, 0.5]], dtype=np.float32)
B = np.array([0, 0, 0, -0.5, 0.1, 0.2, 0, -0.3], dtype=np.float32)


def build(channels_first: bool, path: str) -> None:
    inits = [numpy_helper.from_array(W, "W"), numpy_helper.from_array(B, "B")]
    nodes = []
    src = "points"
    if channels_first:
        nodes.append(helper.make_node("Transpose", ["points"], ["pts_nc"], perm=[0, 2, 1]))
        src = "pts_nc"
    nodes += [
        helper.make_node("MatMul", [src, "W"], ["mm"]),
        helper.make_node("Add", ["mm", "B"], ["pre"]),
    ]
    if channels_first:
        nodes += [helper.make_node("Relu", ["pre"], ["act"]),
                  helper.make_node("Transpose", ["act"], ["features"], perm=[0, 2, 1])]
        ins = [helper.make_tensor_value_info("points", TensorProto.FLOAT, [1, 3, "N"])]
        outs = [helper.make_tensor_value_info("features", TensorProto.FLOAT, [1, 8, "N"])]
    else:
        nodes.append(helper.make_node("Relu", ["pre"], ["features"]))
        ins = [helper.make_tensor_value_info("points", TensorProto.FLOAT, [1, "N", 3])]
        outs = [helper.make_tensor_value_info("features", TensorProto.FLOAT, [1, "N", 8])]
    graph = helper.make_graph(nodes, "tiny_pointnet", ins, outs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)


if __name__ == "__main__":
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    build(False, os.path.join(here, "tiny_pointnet_nc.onnx"))
    build(True, os.path.join(here, "tiny_pointnet_cn.onnx"))
