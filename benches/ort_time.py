"""Times onnxruntime (CPU, one thread, default optimisations) on a model with zero inputs.

usage: ort_time.py MODEL REPEATS   prints the median seconds of one inference
"""
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort

so = ort.SessionOptions()
so.intra_op_num_threads = 1
so.inter_op_num_threads = 1
s = ort.InferenceSession(sys.argv[1], so, providers=["CPUExecutionProvider"])
feeds = {i.name: np.zeros([d if isinstance(d, int) else 1 for d in i.shape], np.float32) for i in s.get_inputs()}
for _ in range(3):
    s.run(None, feeds)
times = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    s.run(None, feeds)
    times.append(time.perf_counter() - t)
print(statistics.median(times))
