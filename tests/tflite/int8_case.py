"""Writes a small int8 TFLite CNN the way TensorFlow's converter lays one out (float input,
QUANTIZE, int8 operators with per-channel int8 weights and int32 biases, DEQUANTIZE), its
activation ranges calibrated on random inputs with TensorFlow Lite's own float run, and the
outputs of TensorFlow Lite's float and int8 runs.

Usage: int8_case.py OUT_DIR. Writes model_int8.tflite, inputs/<k>/x.npy (NCHW, 8 samples),
float/<k>.npy and int8/<k>.npy (the TFLite outputs, NCHW).
"""

import os
import sys

import numpy as np
from ai_edge_litert.interpreter import Interpreter, OpResolverType

sys.path.insert(0, os.path.dirname(__file__))
from cases import (NONE, OP, OPT, RELU, RELU6, SAME, VALID, ConcatenationOptions, Net,  # noqa: E402
                   Pool2DOptions, conv_opts, options, DepthwiseConv2DOptions, nchw)

rng = np.random.default_rng(11)
H, W, C = 12, 10, 3
WEIGHTS = {
    "c1": rng.normal(scale=0.4, size=(8, 3, 3, C)).astype(np.float32),
    "b1": rng.normal(scale=0.1, size=8).astype(np.float32),
    "dw": rng.normal(scale=0.4, size=(1, 3, 3, 8)).astype(np.float32),
    "bdw": rng.normal(scale=0.1, size=8).astype(np.float32),
    "c2": rng.normal(scale=0.4, size=(4, 1, 1, 8)).astype(np.float32),
    "b2": rng.normal(scale=0.1, size=4).astype(np.float32),
    "c3": rng.normal(scale=0.3, size=(5, 1, 1, 12)).astype(np.float32),
    "b3": rng.normal(scale=0.1, size=5).astype(np.float32),
}


def network(q=None):
    """The float network, or with q (tensor name -> (scale, zero point)) its int8 form."""
    n = Net()
    i8 = np.int8 if q else np.float32

    def act(name):
        return dict(dtype=i8, quant=([q[name][0]], [q[name][1]], 0)) if q else {}

    def weights(key, dim, in_scale):
        w = WEIGHTS[key]
        if not q:
            return n.const(list(w.shape), w)
        axes = tuple(a for a in range(4) if a != dim)
        s = np.maximum(np.abs(w).max(axis=axes), 1e-8) / 127
        shape = [1, 1, 1, 1]
        shape[dim] = -1
        codes = np.clip(np.round(w / s.reshape(shape)), -127, 127).astype(np.int8)
        return n.tensor(list(w.shape), codes, np.int8, quant=(list(s), [0] * len(s), dim)), s

    def bias(key, s_in, s_w):
        b = WEIGHTS[key]
        if not q:
            return n.const(list(b.shape), b)
        s = s_in * s_w
        return n.tensor(list(b.shape), np.round(b / s).astype(np.int32), np.int32,
                        quant=(list(s), [0] * len(s), 0))

    def conv(x, s_x, wkey, bkey, out, shape, opt, code=OP.CONV_2D, ty=OPT.Conv2DOptions, dim=0):
        if q:
            w, s_w = weights(wkey, dim, s_x)
            b = bias(bkey, s_x, s_w)
        else:
            w, b = weights(wkey, dim, s_x), bias(bkey, None, None)
        return n.op(code, [x, w, b], shape, ty, opt, **act(out))

    x = n.input([1, H, W, C], name="x")
    s = lambda name: q[name][0] if q else None  # noqa: E731
    if q:
        x = n.op(OP.QUANTIZE, [x], [1, H, W, C], **act("x"))
    y1 = conv(x, s("x"), "c1", "b1", "y1", [1, H, W, 8], conv_opts(SAME, 1, RELU))
    dw_opt = options(DepthwiseConv2DOptions, "", Padding=SAME, StrideH=1, StrideW=1,
                     DepthMultiplier=1, FusedActivationFunction=RELU6, DilationHFactor=1,
                     DilationWFactor=1)
    a = conv(y1, s("y1"), "dw", "bdw", "a", [1, H, W, 8], dw_opt, OP.DEPTHWISE_CONV_2D,
             OPT.DepthwiseConv2DOptions, dim=3)
    b = conv(y1, s("y1"), "c2", "b2", "b", [1, H, W, 4], conv_opts(SAME, 1, RELU))
    cat = n.op(OP.CONCATENATION, [a, b], [1, H, W, 12], OPT.ConcatenationOptions,
               options(ConcatenationOptions, "", Axis=3, FusedActivationFunction=NONE),
               **act("cat"))
    pool = n.op(OP.AVERAGE_POOL_2D, [cat], [1, H // 2, W // 2, 12], OPT.Pool2DOptions,
                options(Pool2DOptions, "", Padding=VALID, StrideH=2, StrideW=2, FilterHeight=2,
                        FilterWidth=2), **act("cat"))
    out = conv(pool, s("cat"), "c3", "b3", "out", [1, H // 2, W // 2, 5], conv_opts(SAME, 1, NONE))
    if q:
        out = n.op(OP.DEQUANTIZE, [out], [1, H // 2, W // 2, 5])
    n.outputs = [out]
    return n, {"x": x, "y1": y1, "a": a, "b": b, "cat": cat, "out": out}


def run(model, x, keep=False):
    # TFLite's reference kernels (XNNPACK, the default delegate, refuses int8 concatenations of
    # differently scaled inputs)
    it = Interpreter(model_content=model, experimental_preserve_all_tensors=keep,
                     experimental_op_resolver_type=OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES)
    it.allocate_tensors()
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return it


def main():
    out = sys.argv[1]
    samples = [rng.normal(size=(1, H, W, C)).astype(np.float32) for _ in range(8)]
    net, tensors = network()
    model = net.build()
    lo = {k: 0.0 for k in tensors}
    hi = {k: 0.0 for k in tensors}
    for x in samples:
        it = run(model, x, keep=True)
        for k, t in tensors.items():
            v = x if k == "x" else it.get_tensor(t)
            lo[k], hi[k] = min(lo[k], float(v.min())), max(hi[k], float(v.max()))
    # the converter's asymmetric int8: 256 codes over [min, max], zero exactly representable
    q = {}
    for k in tensors:
        scale = (hi[k] - lo[k]) / 255
        q[k] = (scale, int(np.clip(round(-128 - lo[k] / scale), -128, 127)))
    # TFLite's int8 CONCATENATION wants its inputs at the output's scale, as the converter
    # arranges
    q["a"] = q["b"] = q["cat"]
    int8_model = network(q)[0].build()
    with open(os.path.join(out, "model_int8.tflite"), "wb") as f:
        f.write(int8_model)
    for k, x in enumerate(samples):
        d = os.path.join(out, "inputs", f"{k:02}")
        os.makedirs(d, exist_ok=True)
        np.save(os.path.join(d, "x.npy"), nchw(x))
        for kind, m in (("float", model), ("int8", int8_model)):
            os.makedirs(os.path.join(out, kind), exist_ok=True)
            it = run(m, x)
            y = it.get_tensor(it.get_output_details()[0]["index"])
            np.save(os.path.join(out, kind, f"{k:02}.npy"), nchw(y))


if __name__ == "__main__":
    main()
