"""Quantizes an ONNX model with onnxruntime's static QDQ quantizer and prints the SQNR of
onnxruntime's own run of it against the float references.

Usage: make_qdq.py MODEL PAIRS OUT.onnx. Calibration: the first 8 frame pairs of PAIRS
(frame0.pgm, frame1.pgm normalised (p - 128) / 128, as NanoFlowNet was trained); per-channel int8
weights, int8 activations (asymmetric, onnxruntime's default). Prints one line: the mean over all
pairs of the SQNR (dB) of the QDQ model's output against flow_ref.npy.
"""

import os
import sys

import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType,
                                      quantize_static)


def pgm(path):
    data = open(path, "rb").read()
    _, dims, _, pixels = data.split(b"\n", 3)
    w, h = map(int, dims.split())
    return np.frombuffer(pixels, np.uint8).reshape(1, 1, h, w)


def frames(pair):
    return {n: (pgm(os.path.join(pair, n + ".pgm")).astype(np.float32) - 128) / 128
            for n in ("frame0", "frame1")}


class Pairs(CalibrationDataReader):
    def __init__(self, pairs):
        self.it = iter([frames(p) for p in pairs])

    def get_next(self):
        return next(self.it, None)


def main():
    model, pairs_dir, out = sys.argv[1:4]
    pairs = sorted(os.path.join(pairs_dir, d) for d in os.listdir(pairs_dir))
    quantize_static(model, out, Pairs(pairs[:8]), quant_format=QuantFormat.QDQ,
                    per_channel=True, activation_type=QuantType.QInt8,
                    weight_type=QuantType.QInt8)
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    sess = ort.InferenceSession(out, opts, providers=["CPUExecutionProvider"])
    sqnr = []
    for p in pairs:
        y = sess.run(None, frames(p))[0]
        ref = np.load(os.path.join(p, "flow_ref.npy"))
        sqnr.append(10 * np.log10(np.sum(ref.astype(np.float64) ** 2)
                                  / np.sum((y - ref).astype(np.float64) ** 2)))
    print(f"{np.mean(sqnr):.4f}")


if __name__ == "__main__":
    main()
