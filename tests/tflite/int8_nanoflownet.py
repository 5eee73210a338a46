"""Writes an int8 TFLite of NanoFlowNet from the published float one, as TensorFlow's converter
would (post-training quantization): float inputs, QUANTIZE, int8 activations with asymmetric
per-tensor ranges from TensorFlow Lite's own float run on calibration pairs, per-channel int8
filters, int32 biases at input scale x filter scale, DEQUANTIZE at the output; the tensors
TFLite's int8 kernels need at one scale (a concatenation's inputs and output, a pool's, a
reshape's, a resize's) share one, LOGISTIC outputs are at 1/256. Every table of the float model
(operators, their options, shape arithmetic) is copied through the `tflite` package's generated
readers and builders.

Usage: int8_nanoflownet.py MODEL.tflite PAIRS OUT.tflite. Calibrates on the first 8 pairs and
prints the mean SQNR (dB) over all pairs of TensorFlow Lite's int8 run against flow_ref.npy.
"""

import importlib
import os
import sys

import numpy as np
from ai_edge_litert.interpreter import Interpreter, OpResolverType
import tflite
from tflite.BuiltinOperator import BuiltinOperator as OP
from tflite.BuiltinOptions import BuiltinOptions
from tflite.TensorType import TensorType

sys.path.insert(0, os.path.dirname(__file__))
from cases import Net  # noqa: E402

OPTION_MODULES = {v: k for k, v in BuiltinOptions.__dict__.items() if not k.startswith("_")}
REFERENCE = OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES


def module(name):
    return importlib.import_module(f"tflite.{name}")


def pgm(path):
    _, dims, _, pixels = open(path, "rb").read().split(b"\n", 3)
    w, h = map(int, dims.split())
    return np.frombuffer(pixels, np.uint8).reshape(1, h, w, 1)


def frames(pair):
    return [(pgm(os.path.join(pair, f"frame{k}.pgm")).astype(np.float32) - 128) / 128
            for k in (0, 1)]


def run(model, inputs, keep=False):
    it = Interpreter(model_content=model, experimental_preserve_all_tensors=keep,
                     experimental_op_resolver_type=REFERENCE)
    it.allocate_tensors()
    for det, x in zip(it.get_input_details(), inputs):
        it.set_tensor(det["index"], x)
    it.invoke()
    return it


def copy_options(b, op):
    """Rebuilds an operator's options table field by field (scalars and int vectors)."""
    ty = op.BuiltinOptionsType()
    if ty == 0:
        return 0, None
    name = OPTION_MODULES[ty]
    mod = module(name)
    table = op.BuiltinOptions()
    reader = getattr(mod, name)()
    reader.Init(table.Bytes, table.Pos)
    prefix = name + "Add"
    fields = [f[len(prefix):] for f in dir(mod) if f.startswith(prefix)]
    vectors = {}
    for f in fields:
        if hasattr(reader, f + "AsNumpy"):
            v = getattr(reader, f + "AsNumpy")()
            if isinstance(v, np.ndarray):
                vectors[f] = b.CreateNumpyVector(v)
    getattr(mod, name + "Start")(b)
    for f in fields:
        if f in vectors:
            getattr(mod, prefix + f)(b, vectors[f])
        elif not hasattr(reader, f + "AsNumpy"):
            getattr(mod, prefix + f)(b, getattr(reader, f)())
    return ty, getattr(mod, name + "End")(b)


class Ties:
    """Union-find over tensor indices: tensors int8 kernels want at one scale."""

    def __init__(self):
        self.parent = {}

    def find(self, t):
        self.parent.setdefault(t, t)
        while self.parent[t] != t:
            t = self.parent[t]
        return t

    def union(self, a, b):
        self.parent[self.find(a)] = self.find(b)


def main():
    src, pairs_dir, out = sys.argv[1:4]
    data = open(src, "rb").read()
    m = tflite.Model.GetRootAsModel(data, 0)
    sg = m.Subgraphs(0)
    codes = [max(m.OperatorCodes(i).BuiltinCode(), m.OperatorCodes(i).DeprecatedBuiltinCode())
             for i in range(m.OperatorCodesLength())]
    ops = [sg.Operators(i) for i in range(sg.OperatorsLength())]
    tensors = [sg.Tensors(i) for i in range(sg.TensorsLength())]
    buf = [m.Buffers(t.Buffer()).DataAsNumpy() for t in tensors]
    is_const = [t.Buffer() > 0 and not isinstance(d, int) and d.size > 0 for t, d in zip(tensors, buf)]
    const = {i: np.frombuffer(buf[i].tobytes(), np.float32).reshape(tensors[i].ShapeAsNumpy())
             for i in range(len(tensors))
             if is_const[i] and tensors[i].Type() == TensorType.FLOAT32}
    float_acts = [i for i, t in enumerate(tensors)
                  if t.Type() == TensorType.FLOAT32 and not is_const[i]]

    # ranges of every float activation over the calibration pairs, TFLite's float run
    pairs = sorted(os.path.join(pairs_dir, d) for d in os.listdir(pairs_dir))
    lo = {i: 0.0 for i in float_acts}
    hi = {i: 0.0 for i in float_acts}
    for p in pairs[:8]:
        it = run(data, frames(p), keep=True)
        for i in float_acts:
            v = it.get_tensor(i)
            lo[i], hi[i] = min(lo[i], float(v.min())), max(hi[i], float(v.max()))
    ties = Ties()
    for op in ops:
        code = codes[op.OpcodeIndex()]
        ins, outs = op.InputsAsNumpy(), op.OutputsAsNumpy()
        if code == OP.CONCATENATION:
            for i in ins:
                ties.union(int(i), int(outs[0]))
        elif code in (OP.AVERAGE_POOL_2D, OP.RESHAPE, OP.RESIZE_BILINEAR):
            ties.union(int(ins[0]), int(outs[0]))
    group_lo, group_hi = {}, {}
    for i in float_acts:
        r = ties.find(i)
        group_lo[r] = min(group_lo.get(r, 0.0), lo[i])
        group_hi[r] = max(group_hi.get(r, 0.0), hi[i])
    quant = {}
    for i in float_acts:
        r = ties.find(i)
        a, z = group_lo[r], group_hi[r]
        scale = max(z - a, 1e-6) / 255
        quant[i] = (scale, int(np.clip(round(-128 - a / scale), -128, 127)))
    for op in ops:
        if codes[op.OpcodeIndex()] == OP.LOGISTIC:
            quant[int(op.OutputsAsNumpy()[0])] = (1 / 256, -128)

    # weights per output channel, biases at input scale x weight scale
    weights = {}
    for op in ops:
        code = codes[op.OpcodeIndex()]
        if code not in (OP.CONV_2D, OP.DEPTHWISE_CONV_2D):
            continue
        x, w, bias = (int(v) for v in op.InputsAsNumpy()[:3])
        dim = 0 if code == OP.CONV_2D else 3
        f = const[w]
        axes = tuple(a for a in range(4) if a != dim)
        top = np.abs(f).max(axis=axes)
        s = np.where(top > 0, top / 127, 1.0)  # an all-zero channel gets scale 1
        shape = [1, 1, 1, 1]
        shape[dim] = -1
        weights[w] = (np.clip(np.round(f / s.reshape(shape)), -127, 127).astype(np.int8), s, dim)
        sb = quant[x][0] * s
        bias_codes = np.clip(np.round(const[bias] / sb), -(2 ** 31), 2 ** 31 - 1)
        weights[bias] = (bias_codes.astype(np.int32), sb, 0)

    n_old = len(tensors)
    inputs, outputs = list(sg.InputsAsNumpy()), list(sg.OutputsAsNumpy())
    # new tensors: one int8 copy per input (after QUANTIZE), one float output (after DEQUANTIZE)
    q_in = {int(t): n_old + k for k, t in enumerate(inputs)}
    f_out = n_old + len(inputs)

    buffers = [b""]
    tensor_specs = []
    for i, t in enumerate(tensors):
        spec = dict(shape=t.ShapeAsNumpy(), name=t.Name(), type=t.Type(), buffer=0, quant=None)
        if i in weights:
            codes_i, s, dim = weights[i]
            spec.update(type=TensorType.INT8 if codes_i.dtype == np.int8 else TensorType.INT32,
                        quant=(s, np.zeros(len(s), np.int64), dim))
            buffers.append(codes_i.tobytes())
            spec["buffer"] = len(buffers) - 1
        elif is_const[i]:
            buffers.append(buf[i].tobytes())
            spec["buffer"] = len(buffers) - 1
        elif i in quant and int(i) not in q_in:
            s, z = quant[i]
            spec.update(type=TensorType.INT8, quant=(np.array([s]), np.array([z]), 0))
        tensor_specs.append(spec)
    for t in inputs:
        s, z = quant[int(t)]
        tensor_specs.append(dict(shape=tensors[t].ShapeAsNumpy(), name=tensors[t].Name() + b"_int8",
                                 type=TensorType.INT8, buffer=0,
                                 quant=(np.array([s]), np.array([z]), 0)))
    out_t = int(outputs[0])
    tensor_specs.append(dict(shape=tensors[out_t].ShapeAsNumpy(), name=b"flow", type=TensorType.FLOAT32,
                             buffer=0, quant=None))

    code_list = list(codes) + [OP.QUANTIZE, OP.DEQUANTIZE]
    op_specs = [dict(code=len(codes), inputs=[int(t)], outputs=[q_in[int(t)]], op=None)
                for t in inputs]
    for op in ops:
        ins = [q_in.get(int(v), int(v)) for v in op.InputsAsNumpy()]
        op_specs.append(dict(code=op.OpcodeIndex(), inputs=ins,
                             outputs=[int(v) for v in op.OutputsAsNumpy()], op=op))
    op_specs.append(dict(code=len(codes) + 1, inputs=[out_t], outputs=[f_out], op=None))

    # the same builder the per-operator cases use, fed the copied tables
    net = Net()
    net.tensors, net.buffers, net.codes = tensor_specs, buffers, code_list
    net.inputs, net.outputs = [int(t) for t in inputs], [f_out]
    for o in op_specs:
        op = o["op"]
        ty = op.BuiltinOptionsType() if op is not None else 0
        net.ops.append(dict(code=o["code"], inputs=o["inputs"], outputs=o["outputs"], opt_type=ty,
                            opt=(lambda b, op=op: copy_options(b, op)[1]) if ty else None))
    model = net.build()
    with open(out, "wb") as f:
        f.write(model)
    sqnr = []
    for p in pairs:
        it = run(model, frames(p))
        y = it.get_tensor(it.get_output_details()[0]["index"]).transpose(0, 3, 1, 2)
        ref = np.load(os.path.join(p, "flow_ref.npy")).astype(np.float64)
        sqnr.append(10 * np.log10(np.sum(ref ** 2) / np.sum((y - ref) ** 2)))
    print(f"{np.mean(sqnr):.4f}")


if __name__ == "__main__":
    main()
