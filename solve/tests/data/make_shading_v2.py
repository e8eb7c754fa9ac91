"""Writes shading_v2.onnx: a tiny graph of contract mtpscnn-onnx/2 (per-pixel lights) that
the tests can compute by hand: normals = normalize(sum_k mean_c(images_k) * lights_k) * mask
(the length plus 1e-12, so that empty pixels give 0).
For Lambertian pixels this is (sum_k l_k l_k^T) n up to scale, which depends on every
pixel's own light directions, so it checks that the per-pixel maps reach the graph in the
images' order, per pixel and per tile.

    python3 solve/tests/data/make_shading_v2.py    # needs the onnx package
"""
from pathlib import Path

import onnx
from onnx import TensorProto, helper

dims5 = ["B", "Q", 3, "H", "W"]
inputs = [
    helper.make_tensor_value_info("images", TensorProto.FLOAT, dims5),
    helper.make_tensor_value_info("lights", TensorProto.FLOAT, dims5),
    helper.make_tensor_value_info("mask", TensorProto.FLOAT, ["B", 1, "H", "W"]),
]
output = helper.make_tensor_value_info("normals", TensorProto.FLOAT, ["B", 3, "H", "W"])
axes_q = helper.make_tensor("axes_q", TensorProto.INT64, [1], [1])
tiny = helper.make_tensor("tiny", TensorProto.FLOAT, [], [1e-12])
nodes = [
    helper.make_node("ReduceMean", ["images"], ["grey"], axes=[2], keepdims=1),
    helper.make_node("Mul", ["grey", "lights"], ["weighted"]),
    helper.make_node("ReduceSum", ["weighted", "axes_q"], ["sum"], keepdims=0),
    helper.make_node("ReduceL2", ["sum"], ["l2"], axes=[1], keepdims=1),
    helper.make_node("Add", ["l2", "tiny"], ["length"]),
    helper.make_node("Div", ["sum", "length"], ["unit"]),
    helper.make_node("Mul", ["unit", "mask"], ["normals"]),
]
graph = helper.make_graph(nodes, "shading_v2", inputs, [output], initializer=[axes_q, tiny])
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
onnx.checker.check_model(model)
out = Path(__file__).with_name("shading_v2.onnx")
onnx.save(model, out)
print(out)
