"""Generates ONNX conformance cases for nfc's float interpreter.

Each case is a one-node (or short-chain) model built with the `onnx` helper, random inputs from a
fixed seed, and onnxruntime's outputs. nfc did not write these models: they exercise the importer's
handling of every supported operator, attribute variant, opset form and broadcasting case.

usage: gen_cases.py OUT_DIR      writes OUT_DIR/<case>.onnx, <case>.in<k>.npy, <case>.out<k>.npy
                                 and OUT_DIR/manifest.json
"""
import json
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

OUT = Path(sys.argv[1])
OUT.mkdir(parents=True, exist_ok=True)
rng = np.random.default_rng(20231)
manifest = []


def ir_version(opset):
    return 7 if opset <= 12 else 8 if opset <= 18 else 9 if opset <= 20 else 10


def rand(*shape, low=-2.0, high=2.0):
    return rng.uniform(low, high, size=shape).astype(np.float32)


def case(name, opset, nodes, inputs, inits=None, outputs=("y",)):
    """inputs: dict name -> array (graph inputs); inits: dict name -> array (initializers)."""
    inits = inits or {}
    g = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(k, helper.np_dtype_to_tensor_dtype(v.dtype), v.shape) for k, v in inputs.items()],
        [helper.make_tensor_value_info(o, TensorProto.FLOAT, None) for o in outputs],
        [numpy_helper.from_array(v, k) for k, v in inits.items()],
    )
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)], ir_version=ir_version(opset))
    sess = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    res = sess.run(None, dict(inputs))
    (OUT / f"{name}.onnx").write_bytes(m.SerializeToString())
    for k, (_, v) in enumerate(inputs.items()):
        np.save(OUT / f"{name}.in{k}.npy", v)
    for k, v in enumerate(res):
        np.save(OUT / f"{name}.out{k}.npy", np.asarray(v, dtype=np.float32))
    manifest.append({"name": name, "inputs": list(inputs), "outputs": len(res)})


N = helper.make_node

# --- Conv: groups, depthwise, strides, dilations, asymmetric pads, bias, auto_pad -----------------
for i, (cin, cout, g, k, s, d, pads, bias, auto) in enumerate([
    (3, 8, 1, (3, 3), (1, 1), (1, 1), [1, 1, 1, 1], True, None),
    (4, 6, 2, (3, 3), (2, 2), (1, 1), [0, 0, 1, 1], True, None),
    (8, 8, 8, (3, 3), (2, 2), (1, 1), [0, 0, 1, 1], False, None),
    (8, 8, 8, (3, 3), (1, 1), (2, 2), [2, 1, 2, 1], True, None),
    (5, 7, 1, (1, 1), (1, 1), (1, 1), [0, 0, 0, 0], True, None),
    (3, 4, 1, (5, 3), (2, 1), (1, 1), [2, 0, 1, 3], False, None),
    (6, 6, 3, (3, 3), (2, 2), (1, 1), None, True, "SAME_UPPER"),
    (6, 6, 6, (3, 3), (2, 2), (1, 1), None, True, "SAME_LOWER"),
    (2, 3, 1, (3, 3), (1, 2), (1, 1), None, False, "VALID"),
]):
    h, w = int(rng.integers(7, 14)), int(rng.integers(7, 14))
    attrs = dict(kernel_shape=list(k), strides=list(s), dilations=list(d), group=g)
    if pads is not None:
        attrs["pads"] = pads
    if auto:
        attrs["auto_pad"] = auto
    inits = {"w": rand(cout, cin // g, *k)}
    ins = ["x", "w"]
    if bias:
        inits["b"] = rand(cout)
        ins.append("b")
    case(f"conv_{i}", 13, [N("Conv", ins, ["y"], **attrs)], {"x": rand(2 if i % 3 == 0 else 1, cin, h, w)}, inits)

# --- ConvTranspose: kernels 2/3/4, stride 2, groups 1 and depthwise, output_padding, pads,
# output_shape and auto_pad (the forms U-Net / FCN decoders export) ----------------------------------
for i, (cin, cout, g, k, s, d, pads, op, oshape, bias, auto) in enumerate([
    (4, 3, 1, (2, 2), (2, 2), (1, 1), None, None, None, True, None),
    (3, 5, 1, (3, 3), (2, 2), (1, 1), [1, 1, 1, 1], [1, 1], None, True, None),
    (4, 4, 1, (4, 4), (2, 2), (1, 1), [1, 1, 1, 1], None, None, False, None),
    (6, 6, 6, (3, 3), (2, 2), (1, 1), [1, 1, 1, 1], [1, 1], None, True, None),
    (6, 6, 6, (4, 4), (2, 2), (1, 1), [1, 1, 1, 1], None, None, False, None),
    (4, 6, 2, (3, 3), (2, 1), (1, 1), [0, 1, 2, 0], None, None, True, None),
    (3, 2, 1, (3, 3), (1, 1), (2, 2), [1, 1, 1, 1], None, None, True, None),
    (3, 4, 1, (3, 3), (2, 2), (1, 1), None, None, [14, 12], True, None),
    (3, 4, 1, (3, 3), (2, 2), (1, 1), None, None, [13, 11], True, "SAME_UPPER"),
    (2, 3, 1, (3, 3), (2, 2), (1, 1), None, None, None, True, "SAME_UPPER"),
    (2, 3, 1, (4, 3), (2, 2), (1, 1), None, None, None, False, "SAME_LOWER"),
    (2, 3, 1, (3, 3), (3, 2), (1, 1), None, [2, 1], None, True, "VALID"),
]):
    h, w = int(rng.integers(5, 9)), int(rng.integers(5, 9))
    if oshape is not None:
        h, w = 7, 6
    attrs = dict(kernel_shape=list(k), strides=list(s), dilations=list(d), group=g)
    for key, v in (("pads", pads), ("output_padding", op), ("output_shape", oshape), ("auto_pad", auto)):
        if v is not None:
            attrs[key] = v
    inits = {"w": rand(cin, cout // g, *k)}
    ins = ["x", "w"]
    if bias:
        inits["b"] = rand(cout)
        ins.append("b")
    case(f"convtranspose_{i}", 13, [N("ConvTranspose", ins, ["y"], **attrs)], {"x": rand(2 if i % 4 == 0 else 1, cin, h, w)}, inits)
case("convtranspose_opset11_relu", 11, [N("ConvTranspose", ["x", "w", "b"], ["c"], kernel_shape=[2, 2], strides=[2, 2]),
                                       N("Relu", ["c"], ["y"])],
     {"x": rand(1, 4, 5, 6)}, {"w": rand(4, 3, 2, 2), "b": rand(3)})
case("globalmaxpool", 13, [N("GlobalMaxPool", ["x"], ["y"])], {"x": rand(2, 3, 5, 4)})

# --- Split: attribute sizes (opset 11), input sizes and equal parts (13), num_outputs with an
# uneven last part (18), negative axis ----------------------------------------------------------
case("split_attr_opset11", 11, [N("Split", ["x"], ["y0", "y1"], axis=1, split=[2, 4])], {"x": rand(1, 6, 3, 4)}, outputs=("y0", "y1"))
case("split_input_opset13", 13, [N("Split", ["x", "s"], ["y0", "y1", "y2"], axis=1)], {"x": rand(2, 7, 3, 2)},
     {"s": np.array([3, 1, 3], np.int64)}, outputs=("y0", "y1", "y2"))
case("split_equal_opset13", 13, [N("Split", ["x"], ["y0", "y1"], axis=1)], {"x": rand(1, 8, 2, 3)}, outputs=("y0", "y1"))
case("split_num_outputs_opset18", 18, [N("Split", ["x"], ["y0", "y1", "y2"], axis=-1, num_outputs=3)], {"x": rand(1, 2, 3, 7)},
     outputs=("y0", "y1", "y2"))
case("split_then_add", 13, [N("Split", ["x"], ["a", "b"], axis=1), N("Add", ["a", "b"], ["y"])], {"x": rand(1, 4, 3, 3)})
# --- ShuffleNet's channel shuffle: Reshape -> Transpose -> Reshape -------------------------------
case("channel_shuffle", 13, [N("Reshape", ["x", "s5"], ["r"]), N("Transpose", ["r"], ["t"], perm=[0, 2, 1, 3, 4]),
                             N("Reshape", ["t", "s4"], ["y"])],
     {"x": rand(1, 6, 3, 4)}, {"s5": np.array([1, 2, 3, 3, 4], np.int64), "s4": np.array([1, -1, 3, 4], np.int64)})

# --- activations -------------------------------------------------------------------------------
x = rand(2, 3, 5, 4, low=-8, high=8)
case("relu", 13, [N("Relu", ["x"], ["y"])], {"x": x})
case("sigmoid", 13, [N("Sigmoid", ["x"], ["y"])], {"x": x})
case("tanh", 13, [N("Tanh", ["x"], ["y"])], {"x": x})
case("leakyrelu", 13, [N("LeakyRelu", ["x"], ["y"], alpha=0.1)], {"x": x})
case("leakyrelu_default", 13, [N("LeakyRelu", ["x"], ["y"])], {"x": x})
case("hardsigmoid", 13, [N("HardSigmoid", ["x"], ["y"], alpha=0.3, beta=0.4)], {"x": x})
case("hardswish", 14, [N("HardSwish", ["x"], ["y"])], {"x": x})
case("clip_opset6", 6, [N("Clip", ["x"], ["y"], min=0.0, max=6.0)], {"x": x})
case("clip_opset11", 11, [N("Clip", ["x", "lo", "hi"], ["y"])], {"x": x}, {"lo": np.array(-1.0, np.float32), "hi": np.array(2.5, np.float32)})
case("clip_max_only", 13, [N("Clip", ["x", "", "hi"], ["y"])], {"x": x}, {"hi": np.array(1.5, np.float32)})
case("conv_relu6", 13, [N("Conv", ["x", "w", "b"], ["c"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
                        N("Clip", ["c", "lo", "hi"], ["y"])],
     {"x": rand(1, 3, 8, 8)}, {"w": rand(4, 3, 3, 3), "b": rand(4), "lo": np.array(0.0, np.float32), "hi": np.array(6.0, np.float32)})

# --- pooling -------------------------------------------------------------------------------------
for i, (op, k, s, pads, cip, ceil, d, opset) in enumerate([
    ("AveragePool", [3, 3], [2, 2], [0, 0, 1, 1], 0, 0, None, 13),
    ("AveragePool", [3, 3], [2, 2], [1, 1, 1, 1], 1, 0, None, 13),
    ("AveragePool", [3, 3], [2, 2], [1, 1, 1, 1], 0, 1, None, 13),
    ("AveragePool", [2, 3], [2, 1], [0, 1, 1, 0], 1, 1, None, 11),
    ("AveragePool", [3, 3], [1, 1], [2, 2, 2, 2], 0, 0, [2, 2], 19),
    ("MaxPool", [3, 3], [2, 2], [1, 1, 1, 1], None, 0, None, 13),
    ("MaxPool", [2, 2], [2, 2], [0, 0, 0, 0], None, 1, None, 12),
    ("MaxPool", [3, 3], [1, 1], [2, 2, 2, 2], None, 0, [2, 2], 12),
    ("MaxPool", [3, 2], [1, 2], [0, 0, 1, 1], None, 0, None, 8),
]):
    attrs = dict(kernel_shape=k, strides=s, pads=pads)
    if cip is not None:
        attrs["count_include_pad"] = cip
    if opset >= 10:
        attrs["ceil_mode"] = ceil
    if d:
        attrs["dilations"] = d
    case(f"pool_{i}", opset, [N(op, ["x"], ["y"], **attrs)], {"x": rand(1, 3, int(rng.integers(7, 12)), int(rng.integers(7, 12)))})
case("pool_same_upper", 13, [N("AveragePool", ["x"], ["y"], kernel_shape=[3, 3], strides=[2, 2], auto_pad="SAME_UPPER")], {"x": rand(1, 2, 9, 8)})
case("globalavgpool", 13, [N("GlobalAveragePool", ["x"], ["y"])], {"x": rand(2, 5, 6, 7)})
case("reducemean_hw", 13, [N("ReduceMean", ["x"], ["y"], axes=[2, 3], keepdims=0)], {"x": rand(1, 6, 5, 4)})
case("reducemean_neg", 13, [N("ReduceMean", ["x"], ["y"], axes=[-1, -2], keepdims=1)], {"x": rand(1, 6, 5, 4)})
case("reducemean_c", 13, [N("ReduceMean", ["x"], ["y"], axes=[1])], {"x": rand(2, 6, 5, 4)})
case("reducemean_all", 13, [N("ReduceMean", ["x"], ["y"], keepdims=0)], {"x": rand(2, 3, 4)})
case("reducemax_hw", 13, [N("ReduceMax", ["x"], ["y"], axes=[2, 3], keepdims=0)], {"x": rand(1, 6, 5, 4)})
case("reducemax_hw_keep", 13, [N("ReduceMax", ["x"], ["y"], axes=[-1, -2])], {"x": rand(1, 6, 5, 4)})
case("reducemax_c", 13, [N("ReduceMax", ["x"], ["y"], axes=[1])], {"x": rand(2, 6, 5, 4)})
case("reducemax_all", 13, [N("ReduceMax", ["x"], ["y"], keepdims=0)], {"x": rand(2, 3, 4)})
case("reducemax_18", 18, [N("ReduceMax", ["x", "axes"], ["y"], keepdims=0)], {"x": rand(1, 6, 5, 4)}, {"axes": np.array([2, 3], np.int64)})
case("reducemax_18_noop", 18, [N("ReduceMax", ["x"], ["y"], noop_with_empty_axes=1)], {"x": rand(1, 6, 5, 4)})
case("reducemean_18", 18, [N("ReduceMean", ["x", "axes"], ["y"], keepdims=0)], {"x": rand(1, 6, 5, 4)}, {"axes": np.array([2, 3], np.int64)})

# --- binary ops with numpy broadcasting --------------------------------------------------------
shapes = [((2, 3, 4, 5), (5,)), ((2, 3, 4, 5), (1, 3, 1, 1)), ((1, 3, 1, 5), (2, 1, 4, 1)), ((2, 3, 4, 5), ()), ((3, 1), (1, 4)), ((4,), (2, 3, 4))]
for op in ["Add", "Sub", "Mul", "Div"]:
    for i, (sa, sb) in enumerate(shapes):
        b = rand(*sb) if sb else np.array(rng.uniform(0.5, 2), np.float32)
        if op == "Div":
            b = np.where(np.abs(b) < 0.3, 0.7, b).astype(np.float32)
        if i % 2 == 0:
            case(f"{op.lower()}_{i}", 13, [N(op, ["a", "b"], ["y"])], {"a": rand(*sa)}, {"b": b})
        else:
            case(f"{op.lower()}_{i}", 13, [N(op, ["a", "b"], ["y"])], {"a": rand(*sa), "b": b})

# --- concat ----------------------------------------------------------------------------------------
case("concat_c", 13, [N("Concat", ["a", "b", "c"], ["y"], axis=1)], {"a": rand(1, 2, 3, 4), "b": rand(1, 5, 3, 4), "c": rand(1, 1, 3, 4)})
case("concat_neg", 13, [N("Concat", ["a", "b"], ["y"], axis=-1)], {"a": rand(2, 3, 4), "b": rand(2, 3, 2)})
case("concat_init", 11, [N("Concat", ["a", "b"], ["y"], axis=0)], {"a": rand(2, 3)}, {"b": rand(1, 3)})

# --- resize / upsample -----------------------------------------------------------------------------
xs = rand(1, 2, 5, 6)
i = 0
for coord in ["half_pixel", "pytorch_half_pixel", "asymmetric", "align_corners"]:
    for mode, nearest in [("linear", None), ("nearest", "round_prefer_floor"), ("nearest", "round_prefer_ceil"), ("nearest", "floor"), ("nearest", "ceil")]:
        for scales in ([1, 1, 2, 2], [1, 1, 0.5, 1.5], [1, 1, 3, 1]):
            attrs = dict(mode=mode, coordinate_transformation_mode=coord)
            if nearest:
                attrs["nearest_mode"] = nearest
            case(f"resize_{i}", 13, [N("Resize", ["x", "", "scales"], ["y"], **attrs)], {"x": xs}, {"scales": np.array(scales, np.float32)})
            i += 1
case("resize_sizes", 13, [N("Resize", ["x", "", "", "sizes"], ["y"], mode="linear")], {"x": xs}, {"sizes": np.array([1, 2, 9, 13], np.int64)})
case("resize_11", 11, [N("Resize", ["x", "roi", "scales"], ["y"], mode="linear", coordinate_transformation_mode="half_pixel")],
     {"x": xs}, {"roi": np.array([], np.float32), "scales": np.array([1, 1, 2, 2], np.float32)})
case("resize_18", 18, [N("Resize", ["x", "", "scales"], ["y"], mode="linear")], {"x": xs}, {"scales": np.array([1, 1, 2, 2], np.float32)})
case("resize_10_nearest", 10, [N("Resize", ["x", "scales"], ["y"], mode="nearest")], {"x": xs}, {"scales": np.array([1, 1, 2, 3], np.float32)})
case("resize_10_linear", 10, [N("Resize", ["x", "scales"], ["y"], mode="linear")], {"x": xs}, {"scales": np.array([1, 1, 2, 2], np.float32)})
case("upsample_7", 7, [N("Upsample", ["x"], ["y"], mode="nearest", scales=[1.0, 1.0, 2.0, 2.0])], {"x": xs})
case("upsample_9", 9, [N("Upsample", ["x", "scales"], ["y"], mode="linear")], {"x": xs}, {"scales": np.array([1, 1, 2, 2], np.float32)})

# --- gemm / matmul / softmax / transpose -------------------------------------------------------------
case("gemm", 13, [N("Gemm", ["a", "b", "c"], ["y"])], {"a": rand(3, 4)}, {"b": rand(4, 5), "c": rand(5)})
case("gemm_trans", 13, [N("Gemm", ["a", "b", "c"], ["y"], alpha=0.5, beta=2.0, transA=1, transB=1)], {"a": rand(4, 3)}, {"b": rand(5, 4), "c": rand(3, 5)})
case("gemm_noc", 13, [N("Gemm", ["a", "b"], ["y"], transB=1)], {"a": rand(2, 6)}, {"b": rand(3, 6)})
case("gemm_scalar_c", 9, [N("Gemm", ["a", "b", "c"], ["y"])], {"a": rand(2, 3)}, {"b": rand(3, 4), "c": np.array([0.5], np.float32)})
# one row by constant weights: the passes turn these into convolutions (dense-to-conv)
case("gemm_row", 13, [N("Gemm", ["a", "b", "c"], ["y"], alpha=0.5, beta=2.0, transB=1)], {"a": rand(1, 6)}, {"b": rand(3, 6), "c": rand(3)})
case("gemm_row_scalar_c", 13, [N("Gemm", ["a", "b", "c"], ["y"])], {"a": rand(1, 4)}, {"b": rand(4, 5), "c": np.array([0.25], np.float32)})
case("flatten_matmul_add", 13, [N("Flatten", ["x"], ["f"]), N("MatMul", ["f", "b"], ["m"]), N("Add", ["m", "c"], ["y"])], {"x": rand(1, 2, 3, 4)}, {"b": rand(24, 5), "c": rand(5)})
case("mean_relu_gemm", 13, [N("ReduceMean", ["x"], ["m"], axes=[2, 3], keepdims=0), N("Relu", ["m"], ["r"]), N("Gemm", ["r", "b"], ["y"], transB=1)], {"x": rand(1, 3, 4, 4)}, {"b": rand(2, 3)})
# hard activations written out, as exporters before opset 14 do: the passes make them one operator
case("hardswish_written_out", 13, [N("Add", ["x", "three"], ["a"]), N("Clip", ["a", "zero", "six"], ["c"]), N("Mul", ["x", "c"], ["m"]), N("Div", ["m", "six"], ["y"])], {"x": rand(1, 3, 4, 4) * 8}, {"three": np.array(3.0, np.float32), "six": np.array(6.0, np.float32), "zero": np.array(0.0, np.float32)})
case("hardsigmoid_written_out", 13, [N("Add", ["three", "x"], ["a"]), N("Clip", ["a", "zero", "six"], ["c"]), N("Mul", ["c", "sixth"], ["y"])], {"x": rand(1, 3, 4, 4) * 8}, {"three": np.array(3.0, np.float32), "six": np.array(6.0, np.float32), "zero": np.array(0.0, np.float32), "sixth": np.array(1.0 / 6.0, np.float32)})
case("hardswish_from_hardsigmoid", 13, [N("HardSigmoid", ["x"], ["s"], alpha=1.0 / 6.0), N("Mul", ["s", "x"], ["y"])], {"x": rand(1, 3, 4, 4) * 8}, {})
case("silu_written_out", 13, [N("Sigmoid", ["x"], ["s"]), N("Mul", ["x", "s"], ["y"])], {"x": rand(1, 3, 4, 4) * 6}, {})
# more activations (each one table when quantized), PRelu and GELU as torch.onnx writes it
wide = rand(1, 3, 4, 4, low=-6, high=6)
case("elu", 13, [N("Elu", ["x"], ["y"], alpha=0.7)], {"x": wide})
case("elu_default", 6, [N("Elu", ["x"], ["y"])], {"x": wide})
case("selu", 13, [N("Selu", ["x"], ["y"])], {"x": wide})
case("selu_attrs", 13, [N("Selu", ["x"], ["y"], alpha=1.5, gamma=1.2)], {"x": wide})
case("celu", 13, [N("Celu", ["x"], ["y"], alpha=0.5)], {"x": wide})
case("softplus", 13, [N("Softplus", ["x"], ["y"])], {"x": rand(1, 3, 4, 4, low=-30, high=30)})
case("softsign", 13, [N("Softsign", ["x"], ["y"])], {"x": wide})
case("mish", 18, [N("Mish", ["x"], ["y"])], {"x": rand(1, 3, 4, 4, low=-30, high=30)})
case("gelu", 20, [N("Gelu", ["x"], ["y"])], {"x": wide})
case("gelu_tanh", 20, [N("Gelu", ["x"], ["y"], approximate="tanh")], {"x": wide})
case("erf", 13, [N("Erf", ["x"], ["y"])], {"x": wide})
case("gelu_written_out", 13, [N("Div", ["x", "sqrt2"], ["d"]), N("Erf", ["d"], ["e"]), N("Add", ["e", "one"], ["a"]),
                              N("Mul", ["x", "a"], ["m"]), N("Mul", ["m", "half"], ["y"])], {"x": wide},
     {"sqrt2": np.array(1.4142135381698608, np.float32), "one": np.array(1.0, np.float32), "half": np.array(0.5, np.float32)})
case("gelu_written_out_half_first", 13, [N("Mul", ["x", "half"], ["h"]), N("Mul", ["x", "isqrt2"], ["d"]), N("Erf", ["d"], ["e"]),
                                         N("Add", ["one", "e"], ["a"]), N("Mul", ["a", "h"], ["y"])], {"x": wide},
     {"isqrt2": np.array(0.7071067690849304, np.float32), "one": np.array(1.0, np.float32), "half": np.array(0.5, np.float32)})
case("prelu_scalar", 13, [N("PRelu", ["x", "s"], ["y"])], {"x": wide}, {"s": np.array([0.2], np.float32)})
case("prelu_channels", 13, [N("PRelu", ["x", "s"], ["y"])], {"x": wide}, {"s": np.array([[[0.1]], [[-0.3]], [[0.5]]], np.float32)})
case("prelu_channels_4d", 9, [N("PRelu", ["x", "s"], ["y"])], {"x": wide}, {"s": np.array([0.25, 0.0, 1.5], np.float32).reshape(1, 3, 1, 1)})
case("prelu_fc", 13, [N("Gemm", ["x", "w"], ["g"], transB=1), N("PRelu", ["g", "s"], ["y"])], {"x": rand(1, 8)},
     {"w": rand(5, 8), "s": np.array([0.1, -0.2, 0.3, 0.0, 0.5], np.float32)})
case("prelu_full", 13, [N("PRelu", ["x", "s"], ["y"])], {"x": wide}, {"s": rand(3, 4, 4)})
case("prelu_2d", 13, [N("PRelu", ["x", "s"], ["y"])], {"x": rand(2, 5)}, {"s": rand(5)})
case("matmul_2d", 13, [N("MatMul", ["a", "b"], ["y"])], {"a": rand(3, 4)}, {"b": rand(4, 2)})
case("matmul_batched", 13, [N("MatMul", ["a", "b"], ["y"])], {"a": rand(2, 3, 4), "b": rand(4, 5)})
case("matmul_bcast", 13, [N("MatMul", ["a", "b"], ["y"])], {"a": rand(2, 1, 3, 4), "b": rand(3, 4, 2)})
case("matmul_vec", 13, [N("MatMul", ["a", "b"], ["y"])], {"a": rand(4), "b": rand(2, 4, 3)})
case("softmax_11", 11, [N("Softmax", ["x"], ["y"])], {"x": rand(2, 3, 4, low=-5, high=5)})
case("softmax_11_axis2", 11, [N("Softmax", ["x"], ["y"], axis=2)], {"x": rand(2, 3, 4, low=-5, high=5)})
case("softmax_13", 13, [N("Softmax", ["x"], ["y"])], {"x": rand(2, 3, 4, low=-5, high=5)})
case("softmax_13_axis1", 13, [N("Softmax", ["x"], ["y"], axis=1)], {"x": rand(2, 3, 4, low=-5, high=5)})
case("transpose", 13, [N("Transpose", ["x"], ["y"], perm=[0, 2, 3, 1])], {"x": rand(2, 3, 4, 5)})
case("transpose_default", 13, [N("Transpose", ["x"], ["y"])], {"x": rand(2, 3, 4)})

# --- batchnorm / pad -----------------------------------------------------------------------------
bn = {"s": rand(4), "bb": rand(4), "m": rand(4), "v": rand(4, low=0.1, high=2)}
case("batchnorm_9", 9, [N("BatchNormalization", ["x", "s", "bb", "m", "v"], ["y"], epsilon=1e-3)], {"x": rand(2, 4, 3, 3)}, bn)
case("batchnorm_15", 15, [N("BatchNormalization", ["x", "s", "bb", "m", "v"], ["y"])], {"x": rand(1, 4, 5, 2)}, bn)
case("conv_bn_relu", 13, [N("Conv", ["x", "w"], ["c"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
                          N("BatchNormalization", ["c", "s", "bb", "m", "v"], ["n"]), N("Relu", ["n"], ["y"])],
     {"x": rand(1, 3, 6, 6)}, {"w": rand(4, 3, 3, 3), **bn})
case("pad_2", 6, [N("Pad", ["x"], ["y"], pads=[0, 0, 1, 2, 0, 0, 2, 1], value=0.5)], {"x": rand(1, 2, 3, 4)})
case("pad_11_const", 11, [N("Pad", ["x", "p", "v"], ["y"])], {"x": rand(1, 2, 3, 4)}, {"p": np.array([0, 0, 1, 0, 0, 1, 0, 2], np.int64), "v": np.array(-1.0, np.float32)})
case("pad_reflect", 13, [N("Pad", ["x", "p"], ["y"], mode="reflect")], {"x": rand(1, 2, 4, 5)}, {"p": np.array([0, 0, 2, 1, 0, 0, 1, 3], np.int64)})
case("pad_edge", 13, [N("Pad", ["x", "p"], ["y"], mode="edge")], {"x": rand(1, 2, 4, 5)}, {"p": np.array([0, 1, 2, 1, 0, 0, 1, 3], np.int64)})
case("pad_negative", 13, [N("Pad", ["x", "p"], ["y"])], {"x": rand(1, 2, 6, 5)}, {"p": np.array([0, 0, -1, 1, 0, 0, 2, -2], np.int64)})
case("pad_18_axes", 18, [N("Pad", ["x", "p", "", "ax"], ["y"])], {"x": rand(1, 2, 4, 5)}, {"p": np.array([1, 2, 0, 1], np.int64), "ax": np.array([2, 3], np.int64)})
case("pad_channels", 13, [N("Pad", ["x", "p"], ["y"])], {"x": rand(1, 3, 4, 5)}, {"p": np.array([0, 2, 1, 0, 0, 3, 0, 1], np.int64)})
case("pad_channels_residual", 13, [N("MaxPool", ["x"], ["m"], kernel_shape=[2, 2], strides=[2, 2]), N("Pad", ["m", "p"], ["q"]), N("Add", ["q", "r"], ["y"])],
     {"x": rand(1, 4, 6, 6), "r": rand(1, 8, 3, 3)}, {"p": np.array([0, 0, 0, 0, 0, 4, 0, 0], np.int64)})
case("pad_conv", 13, [N("Pad", ["x", "p"], ["q"]), N("Conv", ["q", "w", "b"], ["y"], kernel_shape=[3, 3], strides=[2, 2])],
     {"x": rand(1, 3, 8, 9)}, {"p": np.array([0, 0, 0, 0, 0, 0, 1, 1], np.int64), "w": rand(5, 3, 3, 3), "b": rand(5)})
case("pad_avgpool", 13, [N("Pad", ["x", "p"], ["q"]), N("AveragePool", ["q"], ["y"], kernel_shape=[3, 3], strides=[2, 2], count_include_pad=1)],
     {"x": rand(1, 3, 8, 9)}, {"p": np.array([0, 0, 1, 1, 0, 0, 1, 1], np.int64)})

# --- shape computations exporters emit -------------------------------------------------------------
case("shape_chain_reshape", 13, [
    N("Shape", ["x"], ["s"]), N("Gather", ["s", "i0"], ["n"], axis=0), N("Unsqueeze", ["n", "ax0"], ["nu"]),
    N("Concat", ["nu", "minus1"], ["target"], axis=0), N("Reshape", ["x", "target"], ["y"])],
    {"x": rand(2, 3, 4, 5)}, {"i0": np.array(0, np.int64), "ax0": np.array([0], np.int64), "minus1": np.array([-1], np.int64)})
case("flatten", 13, [N("Flatten", ["x"], ["y"], axis=2)], {"x": rand(2, 3, 4, 5)})
case("flatten_0", 11, [N("Flatten", ["x"], ["y"], axis=0)], {"x": rand(2, 3, 4)})
case("squeeze_11", 11, [N("Squeeze", ["x"], ["y"], axes=[0, 2])], {"x": rand(1, 3, 1, 5)})
case("squeeze_13", 13, [N("Squeeze", ["x", "ax"], ["y"])], {"x": rand(1, 3, 1, 5)}, {"ax": np.array([-2], np.int64)})
case("unsqueeze_11", 11, [N("Unsqueeze", ["x"], ["y"], axes=[0, 3])], {"x": rand(3, 5)})
case("unsqueeze_13", 13, [N("Unsqueeze", ["x", "ax"], ["y"])], {"x": rand(3, 5)}, {"ax": np.array([1, -1], np.int64)})
case("slice_9", 9, [N("Slice", ["x"], ["y"], starts=[1, 0], ends=[3, 100], axes=[1, 2])], {"x": rand(2, 4, 5)})
case("slice_13_steps", 13, [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": rand(2, 6, 7)},
     {"st": np.array([-1, 1], np.int64), "en": np.array([-100, 7], np.int64), "ax": np.array([1, 2], np.int64), "sp": np.array([-2, 3], np.int64)})
# slices along H and W of an image: the passes make each a depthwise Conv with a one-hot window
img = rand(1, 3, 8, 7)
big = np.array([2**62], np.int64)
case("slice_focus", 13, [N("Slice", ["x", "s0", "e", "ax", "st"], ["a"]), N("Slice", ["x", "s1", "e", "ax", "st"], ["b"]),
                         N("Slice", ["x", "s2", "e", "ax", "st"], ["c"]), N("Slice", ["x", "s3", "e", "ax", "st"], ["d"]),
                         N("Concat", ["a", "b", "c", "d"], ["y"], axis=1)], {"x": rand(1, 3, 8, 6)},
     {"s0": np.array([0, 0], np.int64), "s1": np.array([1, 0], np.int64), "s2": np.array([0, 1], np.int64), "s3": np.array([1, 1], np.int64),
      "e": np.array([2**62, 2**62], np.int64), "ax": np.array([2, 3], np.int64), "st": np.array([2, 2], np.int64)})
case("slice_crop_hw", 13, [N("Slice", ["x", "st", "en", "ax"], ["y"])], {"x": img},
     {"st": np.array([1, 2], np.int64), "en": np.array([-2, 6], np.int64), "ax": np.array([-2, -1], np.int64)})
case("slice_rows_step3", 13, [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": img},
     {"st": np.array([2], np.int64), "en": big, "ax": np.array([2], np.int64), "sp": np.array([3], np.int64)})
case("slice_cols_10", 10, [N("Slice", ["x", "st", "en", "ax"], ["y"])], {"x": img},
     {"st": np.array([3], np.int64), "en": np.array([5], np.int64), "ax": np.array([3], np.int64)})
case("slice_hw_reversed", 13, [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": img},
     {"st": np.array([-1], np.int64), "en": np.array([-100], np.int64), "ax": np.array([2], np.int64), "sp": np.array([-1], np.int64)})
case("cast_chain", 13, [N("Shape", ["x"], ["s"]), N("Cast", ["s"], ["sf"], to=TensorProto.FLOAT), N("Mul", ["x", "k"], ["xk"]),
                        N("ReduceMean", ["sf"], ["m"], keepdims=1), N("Add", ["xk", "m"], ["y"])], {"x": rand(2, 3)}, {"k": rand(3)})
case("constant_of_shape", 13, [N("Shape", ["x"], ["s"]), N("ConstantOfShape", ["s"], ["c"], value=numpy_helper.from_array(np.array([1.5], np.float32))),
                               N("Add", ["x", "c"], ["y"])], {"x": rand(2, 3)})
case("constant_node", 13, [N("Constant", [], ["c"], value=numpy_helper.from_array(rand(3))), N("Mul", ["x", "c"], ["y"])], {"x": rand(2, 3)})
case("constant_value_floats", 13, [N("Constant", [], ["c"], value_floats=[1.0, 2.0, 3.0]), N("Sub", ["x", "c"], ["y"])], {"x": rand(2, 3)})
case("identity_dropout", 13, [N("Identity", ["x"], ["i"]), N("Dropout", ["i"], ["d"]), N("Relu", ["d"], ["y"])], {"x": rand(2, 3)})
case("dropout_7", 7, [N("Dropout", ["x"], ["y"], ratio=0.3)], {"x": rand(2, 3)})
case("gather_float", 13, [N("Gather", ["x", "idx"], ["y"], axis=1)], {"x": rand(2, 5, 3)}, {"idx": np.array([[4, 0], [-1, 2]], np.int64)})
case("two_outputs", 13, [N("Relu", ["x"], ["y"]), N("Sigmoid", ["x"], ["z"])], {"x": rand(2, 3)}, outputs=("y", "z"))
case("opset_21", 21, [N("Conv", ["x", "w"], ["c"], kernel_shape=[1, 1]), N("Relu", ["c"], ["y"])], {"x": rand(1, 3, 4, 4)}, {"w": rand(2, 3, 1, 1)})

# Split along H or W, and a Slice of the channels and H, W at once: one-hot depthwise Convs
# after the passes (the channels first as a gather)
case("split_rows", 13, [N("Split", ["x", "s"], ["y0", "y1"], axis=2)], {"x": rand(1, 3, 8, 6)},
     {"s": np.array([3, 5], np.int64)}, outputs=("y0", "y1"))
case("split_cols_equal_11", 11, [N("Split", ["x"], ["y0", "y1", "y2"], axis=-1)], {"x": rand(1, 2, 4, 9)}, outputs=("y0", "y1", "y2"))
case("slice_channels_rows_cols", 13, [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": rand(1, 5, 8, 7)},
     {"st": np.array([1, 1, 0], np.int64), "en": np.array([4, 100, 5], np.int64), "ax": np.array([1, 2, 3], np.int64),
      "sp": np.array([1, 2, 1], np.int64)})
case("slice_channels_step_cols", 13, [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": rand(1, 6, 3, 10)},
     {"st": np.array([0, 2], np.int64), "en": np.array([6, 10], np.int64), "ax": np.array([1, 3], np.int64),
      "sp": np.array([2, 3], np.int64)})

# Gather along an image's channels by constant indices (torch's x[:, 0] and x[:, [2, 0]]): a
# channel gather after the passes (a single index then a Reshape that drops the axis)
case("gather_channel_scalar", 13, [N("Gather", ["x", "k"], ["y"], axis=1)], {"x": rand(1, 3, 4, 5)},
     {"k": np.array(-1, np.int64)})
case("gather_channels_list", 13, [N("Gather", ["x", "k"], ["y"], axis=-3)], {"x": rand(1, 4, 3, 5)},
     {"k": np.array([2, 0, -1, 2], np.int64)})

# tf2onnx's channels-last layout: an NHWC input, Transposes around each Conv and NHWC layers between
# them (per-channel constants as [C] vectors, hard-swish, Pad, mean with and without keepdims, the
# gate's Mul, a Concat along axis 3), an NHWC output; nfc's passes take and give it NCHW
to_nchw, to_nhwc = dict(perm=[0, 3, 1, 2]), dict(perm=[0, 2, 3, 1])
case("tf2onnx_layout", 13, [
    N("Mul", ["x", "half"], ["xs"]), N("Transpose", ["xs"], ["xt"], **to_nchw),
    N("Conv", ["xt", "w", "b"], ["c"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]), N("Transpose", ["c"], ["cn"], **to_nhwc),
    N("Mul", ["cn", "s"], ["bs"]), N("Add", ["bs", "t"], ["bn"]),
    N("Add", ["bn", "three"], ["h3"]), N("Clip", ["h3", "zero", "six"], ["hc"]), N("Mul", ["bn", "hc"], ["hm"]),
    N("Mul", ["hm", "sixth"], ["hs"]), N("Pad", ["hs", "pads"], ["hp"]),
    N("ReduceMean", ["hp"], ["m"], axes=[1, 2], keepdims=1), N("Sigmoid", ["m"], ["gate"]),
    N("Mul", ["hp", "gate"], ["se"]), N("Concat", ["se", "hp"], ["cat"], axis=3),
    N("Transpose", ["cat"], ["ct"], **to_nchw), N("Relu", ["ct"], ["r"]), N("Transpose", ["r"], ["y"], **to_nhwc),
    N("ReduceMean", ["cat"], ["z"], axes=[1, 2], keepdims=0),
], {"x": rand(1, 6, 5, 4)}, {
    "half": np.array(0.5, np.float32), "w": rand(6, 4, 3, 3), "b": rand(6), "s": rand(6), "t": rand(6),
    "three": np.array(3.0, np.float32), "zero": np.array(0.0, np.float32), "six": np.array(6.0, np.float32),
    "sixth": np.array(1 / 6, np.float32), "pads": np.array([0, 1, 0, 0, 0, 0, 1, 0], np.int64),
}, outputs=("y", "z"))

(OUT / "manifest.json").write_text(json.dumps(manifest, indent=1))
print(f"{len(manifest)} cases written to {OUT}")
