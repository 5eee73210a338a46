"""The output SQNR that 8-bit activation codes at static scales allow, with float weights: a
reference for what a calibrated int8 network can reach at all, independent of nfc.

Usage: static_int8_bound.py MODEL CALIB_DIR EVAL_DIR. Every activation of MODEL (the output of
each Conv, unless a Relu follows it, and of every Relu, Add, Mul, Concat, AveragePool,
GlobalAveragePool, Resize, Sigmoid and Clip) is rounded to 8-bit codes with onnxruntime's
QuantizeLinear / DequantizeLinear (uint8 where the calibration never saw a negative value, else
symmetric int8), at the 99.99th percentile of |x| over the calibration pairs, as nfc's default
calibration does; the weights stay float. Two granularities: one scale per tensor (what nfc's
kernels have) and one per channel (what no equalization can beat). The graph inputs stay float:
nfc's input codes are exact for NanoFlowNet's normalisation (pixel - 128 at scale 1/128).
Prints two lines, `per-tensor DB` and `per-channel DB`: the mean over EVAL_DIR's pairs of the
output SQNR against the float model's own output.
"""

import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

ROUNDED = ("Conv", "Relu", "Add", "Mul", "Concat", "AveragePool", "GlobalAveragePool",
           "Resize", "Sigmoid", "Clip")
PERCENTILE = 99.99


def pgm(path):
    data = open(path, "rb").read()
    _, dims, _, pixels = data.split(b"\n", 3)
    w, h = map(int, dims.split())
    return np.frombuffer(pixels, np.uint8).reshape(1, 1, h, w)


def pairs(folder):
    dirs = sorted(os.path.join(folder, d) for d in os.listdir(folder))
    return [{n: (pgm(os.path.join(d, n + ".pgm")).astype(np.float32) - 128) / 128
             for n in ("frame0", "frame1")} for d in dirs]


def session(model):
    opts = ort.SessionOptions()
    # no fusion of the rounding into quantized kernels: each QuantizeLinear / DequantizeLinear
    # pair runs as written
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    return ort.InferenceSession(model.SerializeToString(), opts,
                                providers=["CPUExecutionProvider"])


def rounded_values(model):
    readers = {}
    for n in model.graph.node:
        for i in n.input:
            readers.setdefault(i, []).append(n.op_type)
    out = []
    for n in model.graph.node:
        if n.op_type not in ROUNDED:
            continue
        y = n.output[0]
        if n.op_type == "Conv" and readers.get(y) == ["Relu"]:
            continue  # rounded after the Relu, as a fused Conv+Relu writes its codes
        out.append(y)
    return out


def calibrate(model, values, feeds):
    probe = onnx.ModelProto()
    probe.CopyFrom(model)
    for v in values:
        probe.graph.output.append(helper.make_tensor_value_info(v, TensorProto.FLOAT, None))
    sess = session(probe)
    names = [o.name for o in sess.get_outputs()]
    seen = {v: [] for v in values}
    for f in feeds:
        for n, y in zip(names, sess.run(None, f)):
            if n in seen:
                seen[n].append(y)
    return {v: np.concatenate(ys, 0) for v, ys in seen.items()}


def rounded_model(model, acts, per_channel):
    m = onnx.ModelProto()
    m.CopyFrom(model)
    renamed = {v: v + "_rounded" for v in acts}
    for n in m.graph.node:
        for k, i in enumerate(n.input):
            if i in renamed:
                n.input[k] = renamed[i]
    out_name = m.graph.output[0].name
    for v, a in acts.items():
        nonneg = a.min() >= 0
        levels = 255.0 if nonneg else 127.0
        if per_channel and a.ndim == 4:
            mags = np.abs(a.transpose(1, 0, 2, 3).reshape(a.shape[1], -1))
            r = np.percentile(mags, PERCENTILE, axis=1)
            attrs = {"axis": 1}
        else:
            r = np.percentile(np.abs(a), PERCENTILE)
            attrs = {}
        scale = np.asarray(np.maximum(r, 1e-8) / levels, np.float32)
        zero = np.zeros(scale.shape, np.uint8 if nonneg else np.int8)
        m.graph.initializer.extend([numpy_helper.from_array(scale, v + "_scale"),
                                    numpy_helper.from_array(zero, v + "_zero")])
        m.graph.node.extend([
            helper.make_node("QuantizeLinear", [v, v + "_scale", v + "_zero"], [v + "_codes"],
                             **attrs),
            helper.make_node("DequantizeLinear", [v + "_codes", v + "_scale", v + "_zero"],
                             [renamed[v]], **attrs)])
    m.graph.output.append(helper.make_tensor_value_info(renamed.get(out_name, out_name),
                                                        TensorProto.FLOAT, None))
    return m, renamed.get(out_name, out_name)


def main():
    path, calib_dir, eval_dir = sys.argv[1:4]
    model = onnx.load(path)
    evals = pairs(eval_dir)
    ref = session(model)
    floats = [ref.run(None, f)[0].astype(np.float64) for f in evals]
    values = rounded_values(model)
    acts = calibrate(model, values, pairs(calib_dir))
    for tag, per_channel in (("per-tensor", False), ("per-channel", True)):
        m, out = rounded_model(model, acts, per_channel)
        sess = session(m)
        db = [10 * np.log10(np.sum(f ** 2) / np.sum((sess.run([out], e)[0] - f) ** 2))
              for f, e in zip(floats, evals)]
        print(f"{tag} {np.mean(db):.4f}")


if __name__ == "__main__":
    main()
