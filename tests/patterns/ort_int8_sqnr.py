"""onnxruntime's own static int8 of a float model, as the reference nfc's int8 is held to.

usage: ort_int8_sqnr.py MODEL SAMPLES_DIR

SAMPLES_DIR holds one folder per sample with one NAME.npy per graph input (nfc's sample
layout). The model is quantized with onnxruntime's quantize_static (QDQ, per-channel int8
weights, its default uint8 activations and MinMax calibration) on those samples, run on the same
samples, and compared with the float model's outputs, all of them pooled. Prints the mean over
samples of the SQNR in dB (10 log10 of signal over error energy, both summed over every output),
the figure `nfc verify` prints for nfc's int8, and
writes onnxruntime's float output 0 of each sample as `ort_float.npy` in the sample's folder (the
reference nfc's float interpreter is compared with).
"""
import math
import os
import sys
import tempfile

import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, quantize_static

model, samples = sys.argv[1], sys.argv[2]
dirs = sorted(os.path.join(samples, d) for d in os.listdir(samples))
float_session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
names = [i.name for i in float_session.get_inputs()]
feeds = [{n: np.load(os.path.join(d, n + ".npy")) for n in names} for d in dirs]


class Reader(CalibrationDataReader):
    def __init__(self):
        self.it = iter(feeds)

    def get_next(self):
        return next(self.it, None)


with tempfile.TemporaryDirectory() as tmp:
    q = os.path.join(tmp, "int8.onnx")
    quantize_static(model, q, Reader(), quant_format=QuantFormat.QDQ, per_channel=True)
    int8_session = ort.InferenceSession(q, providers=["CPUExecutionProvider"])
    sqnr = []
    for d, f in zip(dirs, feeds):
        wants = float_session.run(None, f)
        np.save(os.path.join(d, "ort_float.npy"), wants[0].astype(np.float32))
        gots = int8_session.run(None, f)
        signal, noise = 0.0, 0.0
        for want, got in zip(wants, gots):
            want, got = want.astype(np.float64), got.astype(np.float64)
            signal += float((want**2).sum())
            noise += float(((want - got) ** 2).sum())
        sqnr.append(10 * math.log10(signal / max(noise, 1e-30)))
    print(f"{sum(sqnr) / len(sqnr):.3f}")
