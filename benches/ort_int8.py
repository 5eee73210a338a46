"""Quantizes a float ONNX model statically to int8 with onnxruntime (QDQ, per-channel weights,
calibrated on the frame pairs as (p - 128) / 128) and times it (CPU, one thread).

usage: ort_int8.py MODEL PAIRS_DIR REPEATS   prints the median seconds of one inference
"""
import os
import statistics
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, quantize_static


def pgm(path):
    data = open(path, "rb").read()
    parts = data.split(b"\n", 3)
    w, h = map(int, parts[1].split())
    return np.frombuffer(parts[3][: w * h], np.uint8).reshape(1, 1, h, w)


model, pairs, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
dirs = sorted(os.path.join(pairs, d) for d in os.listdir(pairs))
feeds = [
    {n: ((pgm(os.path.join(d, n + ".pgm")).astype(np.float32) - 128) / 128) for n in ("frame0", "frame1")}
    for d in dirs
]


class Reader(CalibrationDataReader):
    def __init__(self):
        self.it = iter(feeds)

    def get_next(self):
        return next(self.it, None)


with tempfile.TemporaryDirectory() as tmp:
    q = os.path.join(tmp, "int8.onnx")
    quantize_static(model, q, Reader(), quant_format=QuantFormat.QDQ, per_channel=True)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(q, so, providers=["CPUExecutionProvider"])
    for _ in range(3):
        s.run(None, feeds[0])
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        s.run(None, feeds[0])
        times.append(time.perf_counter() - t)
    print(statistics.median(times))
