"""Writes one small TFLite model per operator nfc imports, with inputs and the outputs that
TensorFlow Lite's own interpreter (ai-edge-litert) computes for them.

Usage: cases.py OUT_DIR. For every case, OUT_DIR/cases/<case>/ gets model.tflite, in<i>.npy and
out<i>.npy; OUT_DIR/unsupported.tflite is a model with an operator nfc does not import (GELU,
whose code needs the schema's 32-bit field); rank-4 arrays are stored NCHW (nfc's layout), so the test compares them directly.
The models are written with the `tflite` package's flatbuffer builders, as a converter would lay
them out (NHWC tensors, OHWI filters, 1HWO depthwise filters, options tables).
"""

import os
import sys

import importlib

import flatbuffers
import numpy as np
from ai_edge_litert.interpreter import Interpreter
# the generated modules (the package's __init__ re-exports only their classes)
Buffer = importlib.import_module("tflite.Buffer")
ConcatenationOptions = importlib.import_module("tflite.ConcatenationOptions")
Conv2DOptions = importlib.import_module("tflite.Conv2DOptions")
DepthwiseConv2DOptions = importlib.import_module("tflite.DepthwiseConv2DOptions")
FullyConnectedOptions = importlib.import_module("tflite.FullyConnectedOptions")
LeakyReluOptions = importlib.import_module("tflite.LeakyReluOptions")
GeluOptions = importlib.import_module("tflite.GeluOptions")
StridedSliceOptions = importlib.import_module("tflite.StridedSliceOptions")
SplitOptions = importlib.import_module("tflite.SplitOptions")
SplitVOptions = importlib.import_module("tflite.SplitVOptions")
Model = importlib.import_module("tflite.Model")
MulOptions = importlib.import_module("tflite.MulOptions")
AddOptions = importlib.import_module("tflite.AddOptions")
Operator = importlib.import_module("tflite.Operator")
OperatorCode = importlib.import_module("tflite.OperatorCode")
Pool2DOptions = importlib.import_module("tflite.Pool2DOptions")
QuantizationParameters = importlib.import_module("tflite.QuantizationParameters")
ReducerOptions = importlib.import_module("tflite.ReducerOptions")
ReshapeOptions = importlib.import_module("tflite.ReshapeOptions")
ResizeBilinearOptions = importlib.import_module("tflite.ResizeBilinearOptions")
ResizeNearestNeighborOptions = importlib.import_module("tflite.ResizeNearestNeighborOptions")
SoftmaxOptions = importlib.import_module("tflite.SoftmaxOptions")
SubGraph = importlib.import_module("tflite.SubGraph")
SubOptions = importlib.import_module("tflite.SubOptions")
DivOptions = importlib.import_module("tflite.DivOptions")
SqueezeOptions = importlib.import_module("tflite.SqueezeOptions")
Tensor = importlib.import_module("tflite.Tensor")
TransposeConvOptions = importlib.import_module("tflite.TransposeConvOptions")
from tflite.BuiltinOperator import BuiltinOperator as OP
from tflite.BuiltinOptions import BuiltinOptions as OPT
from tflite.TensorType import TensorType

SAME, VALID = 0, 1
NONE, RELU, RELU_N1_TO_1, RELU6, TANH = 0, 1, 2, 3, 4
TYPES = {np.float32: TensorType.FLOAT32, np.float16: TensorType.FLOAT16,
         np.int32: TensorType.INT32, np.int8: TensorType.INT8, np.int64: TensorType.INT64}

rng = np.random.default_rng(7)


class Net:
    """A one-subgraph model under construction."""

    def __init__(self):
        self.tensors, self.buffers, self.ops, self.codes = [], [b""], [], []
        self.inputs, self.outputs = [], []

    def tensor(self, shape, data=None, dtype=np.float32, quant=None):
        buf = 0
        if data is not None:
            self.buffers.append(np.asarray(data, dtype).reshape(shape).tobytes())
            buf = len(self.buffers) - 1
        self.tensors.append(dict(shape=list(shape), type=TYPES[dtype], buffer=buf,
                                 name=f"t{len(self.tensors)}", quant=quant))
        return len(self.tensors) - 1

    def input(self, shape, name=None):
        t = self.tensor(shape)
        if name:
            self.tensors[t]["name"] = name
        self.inputs.append(t)
        return t

    def const(self, shape, data=None, dtype=np.float32):
        if data is None:
            data = rng.normal(size=shape).astype(np.float32)
        return self.tensor(shape, data, dtype)

    def op(self, code, inputs, out_shape, opt_type=0, opt=None, dtype=np.float32, quant=None):
        if code not in self.codes:
            self.codes.append(code)
        out = self.tensor(out_shape, dtype=dtype, quant=quant)
        self.ops.append(dict(code=self.codes.index(code), inputs=inputs, outputs=[out],
                             opt_type=opt_type, opt=opt))
        return out

    def op_n(self, code, inputs, out_shapes, opt_type=0, opt=None):
        """An operator with several outputs (SPLIT, SPLIT_V); returns their tensors."""
        if code not in self.codes:
            self.codes.append(code)
        outs = [self.tensor(s) for s in out_shapes]
        self.ops.append(dict(code=self.codes.index(code), inputs=inputs, outputs=outs,
                             opt_type=opt_type, opt=opt))
        return outs

    def build(self):
        b = flatbuffers.Builder(1024)

        def vec(start, offs):
            start(b, len(offs))
            for o in reversed(offs):
                b.PrependUOffsetTRelative(o)
            return b.EndVector()

        def ints(v, dtype=np.int32):
            return b.CreateNumpyVector(np.array(v, dtype))

        bufs = []
        for data in self.buffers:
            d = b.CreateNumpyVector(np.frombuffer(data, np.uint8)) if data else None
            Buffer.Start(b)
            if d is not None:
                Buffer.AddData(b, d)
            bufs.append(Buffer.End(b))
        tens = []
        for t in self.tensors:
            name, shape = b.CreateString(t["name"]), ints(t["shape"])
            q = None
            if t["quant"]:
                scale, zp, dim = t["quant"]
                s, z = b.CreateNumpyVector(np.array(scale, np.float32)), ints(zp, np.int64)
                QuantizationParameters.Start(b)
                QuantizationParameters.AddScale(b, s)
                QuantizationParameters.AddZeroPoint(b, z)
                QuantizationParameters.AddQuantizedDimension(b, dim)
                q = QuantizationParameters.End(b)
            Tensor.Start(b)
            Tensor.AddShape(b, shape)
            Tensor.AddType(b, t["type"])
            Tensor.AddBuffer(b, t["buffer"])
            Tensor.AddName(b, name)
            if q is not None:
                Tensor.AddQuantization(b, q)
            tens.append(Tensor.End(b))
        ops = []
        for o in self.ops:
            opt = o["opt"](b) if o["opt"] else None
            ins, outs = ints(o["inputs"]), ints(o["outputs"])
            Operator.Start(b)
            Operator.AddOpcodeIndex(b, o["code"])
            Operator.AddInputs(b, ins)
            Operator.AddOutputs(b, outs)
            if opt is not None:
                Operator.AddBuiltinOptionsType(b, o["opt_type"])
                Operator.AddBuiltinOptions(b, opt)
            ops.append(Operator.End(b))
        tv, ov = vec(SubGraph.StartTensorsVector, tens), vec(SubGraph.StartOperatorsVector, ops)
        iv, outv = ints(self.inputs), ints(self.outputs)
        SubGraph.Start(b)
        SubGraph.AddTensors(b, tv)
        SubGraph.AddInputs(b, iv)
        SubGraph.AddOutputs(b, outv)
        SubGraph.AddOperators(b, ov)
        sg = SubGraph.End(b)
        codes = []
        for c in self.codes:
            OperatorCode.Start(b)
            OperatorCode.AddDeprecatedBuiltinCode(b, min(c, 127))
            OperatorCode.AddBuiltinCode(b, c)
            OperatorCode.AddVersion(b, 1)
            codes.append(OperatorCode.End(b))
        cv = vec(Model.StartOperatorCodesVector, codes)
        sv = vec(Model.StartSubgraphsVector, [sg])
        bv = vec(Model.StartBuffersVector, bufs)
        Model.Start(b)
        Model.AddVersion(b, 3)
        Model.AddOperatorCodes(b, cv)
        Model.AddSubgraphs(b, sv)
        Model.AddBuffers(b, bv)
        b.Finish(Model.End(b), file_identifier=b"TFL3")
        return bytes(b.Output())


def options(module, prefix, **fields):
    """An options-table writer: module.<prefix>Add<Field>(builder, value) for every field."""
    def write(b):
        getattr(module, "Start")(b)
        for k, v in fields.items():
            getattr(module, "Add" + k)(b, v)
        return getattr(module, "End")(b)
    return write


def conv_opts(padding, stride, act=NONE, dilation=1):
    return options(Conv2DOptions, "", Padding=padding, StrideH=stride, StrideW=stride,
                   FusedActivationFunction=act, DilationHFactor=dilation,
                   DilationWFactor=dilation)


def same_out(n, k, s, d=1, padding=SAME):
    if padding == SAME:
        return -(-n // s)
    return (n - (d * (k - 1) + 1)) // s + 1


def conv(padding, stride, act=NONE, dilation=1, cin=3, cout=5, k=3, h=9, w=8):
    n = Net()
    x = n.input([1, h, w, cin])
    wt = n.const([cout, k, k, cin])
    bias = n.const([cout])
    oh, ow = same_out(h, k, stride, dilation, padding), same_out(w, k, stride, dilation, padding)
    y = n.op(OP.CONV_2D, [x, wt, bias], [1, oh, ow, cout], OPT.Conv2DOptions,
             conv_opts(padding, stride, act, dilation))
    n.outputs = [y]
    return n


def depthwise(padding, stride, mult, act=NONE, c=4, k=3, h=8, w=7):
    n = Net()
    x = n.input([1, h, w, c])
    wt = n.const([1, k, k, c * mult])
    bias = n.const([c * mult])
    oh, ow = same_out(h, k, stride, 1, padding), same_out(w, k, stride, 1, padding)
    opt = options(DepthwiseConv2DOptions, "", Padding=padding, StrideH=stride, StrideW=stride,
                  DepthMultiplier=mult, FusedActivationFunction=act, DilationHFactor=1,
                  DilationWFactor=1)
    n.outputs = [n.op(OP.DEPTHWISE_CONV_2D, [x, wt, bias], [1, oh, ow, c * mult],
                      OPT.DepthwiseConv2DOptions, opt)]
    return n


def transpose_conv(padding, stride, k, h=5, w=4, cin=3, cout=2, bias=True):
    n = Net()
    x = n.input([1, h, w, cin])
    oh, ow = (h * stride, w * stride) if padding == SAME else \
        ((h - 1) * stride + k, (w - 1) * stride + k)
    shape = n.const([4], [1, oh, ow, cout], np.int32)
    wt = n.const([cout, k, k, cin])
    ins = [shape, wt, x] + ([n.const([cout])] if bias else [])
    opt = options(TransposeConvOptions, "", Padding=padding, StrideH=stride, StrideW=stride)
    n.outputs = [n.op(OP.TRANSPOSE_CONV, ins, [1, oh, ow, cout], OPT.TransposeConvOptions, opt)]
    return n


def pool(code, padding, k, s, h=9, w=7, c=3):
    n = Net()
    x = n.input([1, h, w, c])
    opt = options(Pool2DOptions, "", Padding=padding, StrideH=s, StrideW=s, FilterHeight=k,
                  FilterWidth=k)
    oh, ow = same_out(h, k, s, 1, padding), same_out(w, k, s, 1, padding)
    n.outputs = [n.op(code, [x], [1, oh, ow, c], OPT.Pool2DOptions, opt)]
    return n


def unary(code, opt_type=0, opt=None, shape=(1, 5, 6, 3)):
    n = Net()
    x = n.input(list(shape))
    n.outputs = [n.op(code, [x], list(shape), opt_type, opt)]
    return n


def binary(code, opt_type, opt, b_shape, runtime_b=False, shape=(1, 4, 5, 3), divisor=False):
    n = Net()
    x = n.input(list(shape))
    if runtime_b:
        y = n.input(list(b_shape))
    elif divisor:
        y = n.const(list(b_shape), rng.uniform(0.5, 2.0, size=b_shape).astype(np.float32))
    else:
        y = n.const(list(b_shape))
    n.outputs = [n.op(code, [x, y], list(shape), opt_type, opt)]
    return n


def max_gate(keep):
    """CBAM's max over H, W (REDUCE_MAX), kept as [1, 1, 1, C] times the image, or not kept."""
    n = Net()
    x = n.input([1, 6, 5, 4])
    axes = n.const([2], [1, 2], np.int32)
    m = n.op(OP.REDUCE_MAX, [x, axes], [1, 1, 1, 4] if keep else [1, 4], OPT.ReducerOptions,
             options(ReducerOptions, "", KeepDims=keep))
    if keep:
        m = n.op(OP.MUL, [m, x], [1, 6, 5, 4], OPT.MulOptions,
                 options(MulOptions, "", FusedActivationFunction=NONE))
    n.outputs = [m]
    return n


def mean_gate():
    """Squeeze-excitation's gate: MEAN over H, W (keep_dims) times the image."""
    n = Net()
    x = n.input([1, 6, 5, 4])
    axes = n.const([2], [1, 2], np.int32)
    m = n.op(OP.MEAN, [x, axes], [1, 1, 1, 4], OPT.ReducerOptions,
             options(ReducerOptions, "", KeepDims=True))
    n.outputs = [n.op(OP.MUL, [m, x], [1, 6, 5, 4], OPT.MulOptions,
                      options(MulOptions, "", FusedActivationFunction=NONE))]
    return n


def classifier_head(flatten_image):
    """MEAN without keep_dims (or a whole image) into FULLY_CONNECTED, then SOFTMAX."""
    n = Net()
    x = n.input([1, 3, 4, 5])
    if flatten_image:
        # FULLY_CONNECTED flattens its NHWC input: the weights' columns are in H, W, C order
        feat, k = x, 3 * 4 * 5
    else:
        axes = n.const([2], [1, 2], np.int32)
        feat = n.op(OP.MEAN, [x, axes], [1, 5], OPT.ReducerOptions,
                    options(ReducerOptions, "", KeepDims=False))
        k = 5
    wt, bias = n.const([6, k]), n.const([6])
    fc = n.op(OP.FULLY_CONNECTED, [feat, wt, bias], [1, 6], OPT.FullyConnectedOptions,
              options(FullyConnectedOptions, "", FusedActivationFunction=RELU))
    n.outputs = [n.op(OP.SOFTMAX, [fc], [1, 6], OPT.SoftmaxOptions,
                      options(SoftmaxOptions, "", Beta=1.0))]
    return n


def strided_slices_focus():
    """YOLOv5's Focus as TensorFlow writes it: four STRIDED_SLICEs of every other row and column
    (the begin and end masks on N and C), concatenated on the channels."""
    n = Net()
    x = n.input([1, 8, 6, 3])
    end = n.const([4], [0, 8, 6, 0], np.int32)
    strides = n.const([4], [1, 2, 2, 1], np.int32)
    opt = options(StridedSliceOptions, "", BeginMask=0b1001, EndMask=0b1001)
    parts = []
    for dy, dx in [(0, 0), (1, 0), (0, 1), (1, 1)]:
        begin = n.const([4], [0, dy, dx, 0], np.int32)
        parts.append(n.op(OP.STRIDED_SLICE, [x, begin, end, strides], [1, 4, 3, 3],
                          OPT.StridedSliceOptions, opt))
    cat = options(ConcatenationOptions, "", Axis=3, FusedActivationFunction=NONE)
    n.outputs = [n.op(OP.CONCATENATION, parts, [1, 4, 3, 12], OPT.ConcatenationOptions, cat)]
    return n


def strided_slice(begin, end, strides, out_shape, begin_mask=0, end_mask=0):
    n = Net()
    x = n.input([1, 6, 5, 4])
    b, e, s = (n.const([4], v, np.int32) for v in (begin, end, strides))
    opt = options(StridedSliceOptions, "", BeginMask=begin_mask, EndMask=end_mask)
    n.outputs = [n.op(OP.STRIDED_SLICE, [x, b, e, s], out_shape, OPT.StridedSliceOptions, opt)]
    return n


def split(axis, parts, in_shape, sizes=None):
    """SPLIT into `parts` equal parts, or SPLIT_V by `sizes` (one may be -1), along NHWC `axis`;
    every part is a graph output."""
    n = Net()
    x = n.input(in_shape)
    a = n.const([], [axis], np.int32)
    dim = in_shape[axis]
    widths = sizes if sizes is not None else [dim // parts] * parts
    widths = [dim - sum(s for s in widths if s >= 0) if s == -1 else s for s in widths]
    shapes = [in_shape[:axis] + [w] + in_shape[axis + 1:] for w in widths]
    if sizes is None:
        opt = options(SplitOptions, "", NumSplits=parts)
        n.outputs = n.op_n(OP.SPLIT, [a, x], shapes, OPT.SplitOptions, opt)
    else:
        s = n.const([len(sizes)], sizes, np.int32)
        opt = options(SplitVOptions, "", NumSplits=len(sizes))
        n.outputs = n.op_n(OP.SPLIT_V, [x, s, a], shapes, OPT.SplitVOptions, opt)
    return n


def concat(axis):
    n = Net()
    a, b = n.input([1, 4, 3, 2]), n.input([1, 4, 3, 5])
    opt = options(ConcatenationOptions, "", Axis=axis, FusedActivationFunction=NONE)
    n.outputs = [n.op(OP.CONCATENATION, [a, b], [1, 4, 3, 7], OPT.ConcatenationOptions, opt)]
    return n


def reshape(out_shape, in_shape=(1, 2, 3, 4)):
    n = Net()
    x = n.input(list(in_shape))
    s = n.const([len(out_shape)], list(out_shape), np.int32)
    opt = options(ReshapeOptions, "")
    n.outputs = [n.op(OP.RESHAPE, [x, s], list(out_shape), OPT.ReshapeOptions, opt)]
    return n


def squeeze():
    """MEAN keeping dims, then SQUEEZE of H and W (the other classifier-head spelling)."""
    n = Net()
    x = n.input([1, 3, 4, 5])
    axes = n.const([2], [1, 2], np.int32)
    m = n.op(OP.MEAN, [x, axes], [1, 1, 1, 5], OPT.ReducerOptions,
             options(ReducerOptions, "", KeepDims=True))

    def dims(b):
        v = b.CreateNumpyVector(np.array([1, 2], np.int32))
        SqueezeOptions.Start(b)
        SqueezeOptions.AddSqueezeDims(b, v)
        return SqueezeOptions.End(b)
    n.outputs = [n.op(OP.SQUEEZE, [m], [1, 5], OPT.SqueezeOptions, dims)]
    return n


def pad(v2):
    n = Net()
    x = n.input([1, 4, 5, 2])
    p = n.const([4, 2], [[0, 0], [1, 2], [0, 3], [0, 0]], np.int32)
    ins = [x, p] + ([n.const([], [0.5])] if v2 else [])
    n.outputs = [n.op(OP.PADV2 if v2 else OP.PAD, ins, [1, 7, 8, 2])]
    return n


def pad_channels():
    """MediaPipe's channel_padding: zeros after the channels, before a residual ADD."""
    n = Net()
    x = n.input([1, 4, 5, 2])
    p = n.const([4, 2], [[0, 0], [0, 0], [0, 0], [0, 3]], np.int32)
    n.outputs = [n.op(OP.PAD, [x, p], [1, 4, 5, 5])]
    return n


def resize(bilinear, align, half, h=4, w=5, oh=8, ow=9):
    n = Net()
    x = n.input([1, h, w, 3])
    size = n.const([2], [oh, ow], np.int32)
    if bilinear:
        opt = options(ResizeBilinearOptions, "", AlignCorners=align, HalfPixelCenters=half)
        code, ty = OP.RESIZE_BILINEAR, OPT.ResizeBilinearOptions
    else:
        opt = options(ResizeNearestNeighborOptions, "", AlignCorners=align, HalfPixelCenters=half)
        code, ty = OP.RESIZE_NEAREST_NEIGHBOR, OPT.ResizeNearestNeighborOptions
    n.outputs = [n.op(code, [x, size], [1, oh, ow, 3], ty, opt)]
    return n


def float16_weights():
    """Float16-quantized weights: a DEQUANTIZE of a float16 constant feeds the convolution."""
    n = Net()
    x = n.input([1, 6, 6, 2])
    w16 = n.tensor([4, 3, 3, 2], rng.normal(size=(4, 3, 3, 2)).astype(np.float16), np.float16)
    w = n.op(OP.DEQUANTIZE, [w16], [4, 3, 3, 2])
    y = n.op(OP.CONV_2D, [x, w, n.const([4])], [1, 6, 6, 4], OPT.Conv2DOptions,
             conv_opts(SAME, 1, RELU))
    n.outputs = [y]
    return n


def int8_weights():
    """int8 weights per output channel, dequantized in the graph (dynamic-range models)."""
    n = Net()
    x = n.input([1, 5, 5, 3])
    q = rng.integers(-127, 128, size=(4, 3, 3, 3)).astype(np.int8)
    scales = list(rng.uniform(0.005, 0.02, size=4))
    wq = n.tensor([4, 3, 3, 3], q, np.int8, quant=(scales, [0] * 4, 0))
    w = n.op(OP.DEQUANTIZE, [wq], [4, 3, 3, 3])
    n.outputs = [n.op(OP.CONV_2D, [x, w, n.const([4])], [1, 3, 3, 4], OPT.Conv2DOptions,
                      conv_opts(VALID, 1))]
    return n


CASES = {
    "conv_same_s2_relu6": conv(SAME, 2, RELU6),
    "conv_valid_s1": conv(VALID, 1),
    "conv_same_dilation2_relu": conv(SAME, 1, RELU, dilation=2),
    "conv_1x1_relu_n1_to_1": conv(SAME, 1, RELU_N1_TO_1, k=1),
    "conv_same_s2_even": conv(SAME, 2, RELU, h=8, w=6),
    "depthwise_same_s1": depthwise(SAME, 1, 1, RELU),
    "depthwise_same_s2_multiplier2": depthwise(SAME, 2, 2),
    "depthwise_valid_s2": depthwise(VALID, 2, 1, RELU6),
    "transpose_conv_same_s2_k3": transpose_conv(SAME, 2, 3),
    "transpose_conv_same_s2_k2_nobias": transpose_conv(SAME, 2, 2, bias=False),
    "transpose_conv_same_s2_k4": transpose_conv(SAME, 2, 4),
    "transpose_conv_valid_s2_k3": transpose_conv(VALID, 2, 3),
    "average_pool_same_3x3_s2": pool(OP.AVERAGE_POOL_2D, SAME, 3, 2),
    "average_pool_valid_2x2": pool(OP.AVERAGE_POOL_2D, VALID, 2, 2),
    "max_pool_same_3x3_s2": pool(OP.MAX_POOL_2D, SAME, 3, 2),
    "max_pool_valid_2x2": pool(OP.MAX_POOL_2D, VALID, 2, 2),
    "mean_gate_mul": mean_gate(),
    "reduce_max_gate_mul": max_gate(True),
    "reduce_max": max_gate(False),
    "mean_fully_connected_softmax": classifier_head(False),
    "fully_connected_of_an_image": classifier_head(True),
    "add_channel_constant": binary(OP.ADD, OPT.AddOptions,
                                   options(AddOptions, "", FusedActivationFunction=RELU), [3]),
    "add_two_images": binary(OP.ADD, OPT.AddOptions,
                             options(AddOptions, "", FusedActivationFunction=NONE),
                             [1, 4, 5, 3], runtime_b=True),
    "sub_image_constant": binary(OP.SUB, OPT.SubOptions,
                                 options(SubOptions, "", FusedActivationFunction=NONE),
                                 [1, 4, 5, 3]),
    "mul_channel_constant": binary(OP.MUL, OPT.MulOptions,
                                   options(MulOptions, "", FusedActivationFunction=NONE),
                                   [1, 1, 1, 3]),
    "div_by_constant": binary(OP.DIV, OPT.DivOptions,
                              options(DivOptions, "", FusedActivationFunction=NONE), [1, 1, 1, 3],
                              divisor=True),
    "squeeze": squeeze(),
    "concat_channels": concat(3),
    "strided_slice_focus": strided_slices_focus(),
    "strided_slice_crop": strided_slice([0, 1, 1, 0], [1, -1, 4, 4], [1, 1, 1, 1], [1, 4, 3, 4]),
    "strided_slice_channels": strided_slice([0, 0, 0, 1], [0, 0, 0, 4], [1, 1, 1, 2], [1, 6, 5, 2],
                                            begin_mask=0b0111, end_mask=0b0111),
    "strided_slice_reversed": strided_slice([0, 0, -1, 0], [0, 0, 0, 0], [1, 1, -1, 1], [1, 6, 5, 4],
                                            begin_mask=0b1011, end_mask=0b1111),
    "concat_negative_axis": concat(-1),
    "split_channels": split(3, 2, [1, 4, 5, 6]),
    "split_rows": split(1, 3, [1, 6, 5, 2]),
    "split_v_cols": split(2, 3, [1, 4, 6, 3], sizes=[1, -1, 2]),
    "reshape_that_reorders": reshape([1, 6, 4]),
    "reshape_to_image": reshape([1, 3, 2, 4], in_shape=(1, 24)),
    "pad": pad(False),
    "padv2": pad(True),
    "pad_channels": pad_channels(),
    "resize_bilinear": resize(True, False, False),
    "resize_bilinear_half_pixel": resize(True, False, True),
    "resize_bilinear_align_corners": resize(True, True, False),
    "resize_nearest": resize(False, False, False),
    "resize_nearest_half_pixel": resize(False, False, True),
    "resize_nearest_align_corners": resize(False, True, False),
    "resize_nearest_downscale_half_pixel": resize(False, False, True, h=9, w=7, oh=4, ow=3),
    "logistic": unary(OP.LOGISTIC),
    "tanh": unary(OP.TANH),
    "relu": unary(OP.RELU),
    "relu6": unary(OP.RELU6),
    "relu_n1_to_1": unary(OP.RELU_N1_TO_1),
    "leaky_relu": unary(OP.LEAKY_RELU, OPT.LeakyReluOptions,
                        options(LeakyReluOptions, "", Alpha=0.2)),
    "hard_swish": unary(OP.HARD_SWISH),
    "elu": unary(OP.ELU),
    "gelu": unary(OP.GELU),
    "gelu_tanh": unary(OP.GELU, OPT.GeluOptions, options(GeluOptions, "", Approximate=True)),
    "prelu_channels": binary(OP.PRELU, 0, None, [1, 1, 3]),
    "prelu_shared": binary(OP.PRELU, 0, None, [1, 1, 1]),
    "softmax_channels": unary(OP.SOFTMAX, OPT.SoftmaxOptions,
                              options(SoftmaxOptions, "", Beta=1.0)),
    "float16_weights": float16_weights(),
    "int8_weights": int8_weights(),
}


def nchw(a):
    return np.ascontiguousarray(a.transpose(0, 3, 1, 2)) if a.ndim == 4 else a


def main():
    out = sys.argv[1]
    unsupported = unary(OP.LOG_SOFTMAX)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "unsupported.tflite"), "wb") as f:
        f.write(unsupported.build())
    # a form nfc refuses: STRIDED_SLICE with a shrink-axis mask (drops the sliced axis)
    shrink = Net()
    x = shrink.input([1, 6, 5, 4])
    b, e, s = (shrink.const([4], v, np.int32) for v in ([0, 2, 0, 0], [1, 3, 5, 4], [1, 1, 1, 1]))
    opt = options(StridedSliceOptions, "", ShrinkAxisMask=0b0010)
    shrink.outputs = [shrink.op(OP.STRIDED_SLICE, [x, b, e, s], [1, 5, 4], OPT.StridedSliceOptions, opt)]
    with open(os.path.join(out, "unsupported_strided_slice.tflite"), "wb") as f:
        f.write(shrink.build())
    for name, net in CASES.items():
        d = os.path.join(out, "cases", name)
        os.makedirs(d, exist_ok=True)
        model = net.build()
        with open(os.path.join(d, "model.tflite"), "wb") as f:
            f.write(model)
        it = Interpreter(model_content=model)
        it.allocate_tensors()
        for i, det in enumerate(it.get_input_details()):
            x = rng.normal(scale=2.0, size=det["shape"]).astype(np.float32)
            it.set_tensor(det["index"], x)
            np.save(os.path.join(d, f"in{i}.npy"), nchw(x))
        it.invoke()
        for i, det in enumerate(it.get_output_details()):
            np.save(os.path.join(d, f"out{i}.npy"), nchw(it.get_tensor(det["index"])))


if __name__ == "__main__":
    main()
