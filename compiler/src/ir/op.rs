//! The operators of nfc's IR, with their attributes in canonical, typed form.
//!
//! Import normalises every opset's spelling to one form: attributes that later opsets turned into
//! inputs (Pad's pads, Clip's bounds, Squeeze's axes, Resize's scales, ...) are always inputs here,
//! so passes and the interpreter see a single definition of each operator.

use serde::{Deserialize, Serialize};

/// How a convolution or pool chooses its padding when `pads` is not given explicitly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AutoPad {
    /// Use the explicit `pads`.
    NotSet,
    /// Pad so that output = ceil(input / stride); the odd pixel goes at the end.
    SameUpper,
    /// As `SameUpper`, the odd pixel at the start.
    SameLower,
    /// No padding.
    Valid,
}

/// The 2-D sliding-window geometry shared by Conv and the pools (NCHW, spatial dims H, W).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Kernel height and width.
    pub kernel: [usize; 2],
    /// Strides along H and W.
    pub strides: [usize; 2],
    /// Dilations along H and W.
    pub dilations: [usize; 2],
    /// Padding: top, left, bottom, right (the ONNX order for 2-D is begin H, begin W, end H, end W).
    pub pads: [usize; 4],
    /// Padding rule; shape inference resolves it into `pads` and sets it to `NotSet`.
    pub auto_pad: AutoPad,
    /// Pools only: output size uses ceil instead of floor.
    pub ceil_mode: bool,
}

impl Window {
    /// A `kernel` window with stride 1, no dilation and no padding: what the passes write when
    /// they turn another operator into a convolution or pool.
    pub fn valid(kernel: [usize; 2]) -> Window {
        Window {
            kernel,
            strides: [1, 1],
            dilations: [1, 1],
            pads: [0; 4],
            auto_pad: AutoPad::NotSet,
            ceil_mode: false,
        }
    }

    /// Output size along one spatial axis (0 = H, 1 = W) for an input of `size`, after auto_pad has
    /// been resolved. `None` when the window does not fit.
    pub fn output_size(&self, axis: usize, size: usize) -> Option<usize> {
        let padded = size + self.pads[axis] + self.pads[axis + 2];
        let extent = self.dilations[axis] * (self.kernel[axis] - 1) + 1;
        if padded < extent {
            return None;
        }
        let span = padded - extent;
        let s = self.strides[axis];
        let mut out = if self.ceil_mode {
            span.div_ceil(s) + 1
        } else {
            span / s + 1
        };
        // ONNX (like PyTorch) drops a last ceil-mode window that would start inside the end padding.
        if self.ceil_mode && (out - 1) * s >= size + self.pads[axis] {
            out -= 1;
        }
        Some(out)
    }
}

/// An activation fused into the producing convolution (applied to its float output).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    /// max(x, 0)
    Relu,
    /// min(max(x, lo), hi): ReLU6 is Clip(0, 6).
    Clip {
        /// lower bound
        min: f32,
        /// upper bound
        max: f32,
    },
}

impl Activation {
    /// Applies the activation to one value.
    pub fn apply(&self, x: f32) -> f32 {
        match *self {
            Activation::Relu => x.max(0.0),
            Activation::Clip { min, max } => x.max(min).min(max),
        }
    }
}

/// Elementwise unary functions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Unary {
    /// max(x, 0)
    Relu,
    /// 1 / (1 + e^-x)
    Sigmoid,
    /// tanh(x)
    Tanh,
    /// x if x >= 0 else alpha * x
    LeakyRelu {
        /// slope for negative inputs
        alpha: f32,
    },
    /// max(0, min(1, alpha * x + beta))
    HardSigmoid {
        /// slope
        alpha: f32,
        /// offset
        beta: f32,
    },
    /// x * max(0, min(1, x / 6 + 1/2)) (ONNX HardSwish, opset 14)
    HardSwish,
    /// x * sigmoid(x) (SiLU, Swish): no ONNX operator; the passes recognise the Mul
    Silu,
    /// x if x >= 0 else alpha * (e^x - 1)
    Elu {
        /// scale of the negative part
        alpha: f32,
    },
    /// gamma * x if x > 0 else gamma * alpha * (e^x - 1)
    Selu {
        /// scale of the negative part
        alpha: f32,
        /// scale of the whole
        gamma: f32,
    },
    /// max(0, x) + min(0, alpha * (e^(x / alpha) - 1))
    Celu {
        /// scale of the negative part
        alpha: f32,
    },
    /// ln(1 + e^x)
    Softplus,
    /// x / (1 + |x|)
    Softsign,
    /// x * tanh(ln(1 + e^x))
    Mish,
    /// x * (1 + erf(x / sqrt 2)) / 2, or with `tanh` the approximation
    /// x * (1 + tanh(sqrt(2 / pi) * (x + 0.044715 x^3))) / 2
    Gelu {
        /// the tanh approximation (ONNX `approximate="tanh"`)
        tanh: bool,
    },
    /// the error function
    Erf,
}

/// Elementwise binary functions with numpy broadcasting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Binary {
    /// a + b
    Add,
    /// a - b
    Sub,
    /// a * b
    Mul,
    /// a / b (integer division truncates, as ONNX does)
    Div,
    /// a if a >= 0 else b * a (ONNX PRelu: `b` is the slope, broadcast to `a`)
    PRelu,
}

/// Pooling kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PoolKind {
    /// maximum over the window
    Max,
    /// mean over the window
    Average {
        /// divide by the full window size, padding included, instead of the valid taps only
        count_include_pad: bool,
    },
}

/// Resize interpolation mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ResizeMode {
    /// nearest neighbour
    Nearest,
    /// (multi)linear
    Linear,
}

/// How an output coordinate maps back to an input coordinate in Resize.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CoordMode {
    /// (x + 0.5) / scale - 0.5
    HalfPixel,
    /// as HalfPixel, but 0 when the output length is 1
    PytorchHalfPixel,
    /// x / scale
    Asymmetric,
    /// x * (in - 1) / (out - 1)
    AlignCorners,
}

/// How Resize's nearest mode rounds a fractional coordinate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NearestMode {
    /// round, ties down
    RoundPreferFloor,
    /// round, ties up
    RoundPreferCeil,
    /// floor
    Floor,
    /// ceil
    Ceil,
}

/// Pad modes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PadMode {
    /// fill with the constant value
    Constant,
    /// mirror without repeating the edge
    Reflect,
    /// repeat the edge
    Edge,
}

/// An operator and its attributes. Input order is ONNX's; optional inputs that are absent are `None`
/// in the node's input list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Op {
    /// inputs: `X, W, [B]. Weights OIHW`.
    Conv {
        /// window geometry
        window: Window,
        /// number of groups (C_in for depthwise)
        group: usize,
        /// activation fused in by the passes
        activation: Option<Activation>,
    },
    /// inputs: `X, W, [B]`; weights `[C_in, C_out / group, kH, kW]` as ONNX has them. Output
    /// position `o = i * stride - pad_begin + k * dilation` receives input `i` times tap `k`.
    ConvTranspose {
        /// window geometry; shape inference resolves `pads` (from `auto_pad` or `output_shape`)
        window: Window,
        /// number of groups
        group: usize,
        /// extra rows and columns at the end of the output (H, W)
        output_padding: [usize; 2],
        /// the output's H and W when the model gives them; shape inference turns them into pads
        output_shape: Option<[usize; 2]>,
        /// activation fused in by the passes
        activation: Option<Activation>,
    },
    /// inputs: `A, B, [C]`
    Gemm {
        /// scale of A*B
        alpha: f32,
        /// scale of C
        beta: f32,
        /// A is transposed
        trans_a: bool,
        /// B is transposed
        trans_b: bool,
    },
    /// inputs: `A, B (numpy matmul semantics)`
    MatMul,
    /// inputs: `X, scale, bias, mean, var (inference mode)`
    BatchNorm {
        /// added to the variance
        epsilon: f32,
    },
    /// elementwise unary function of input 0
    Unary(Unary),
    /// inputs: `X, [min], [max]`
    Clip,
    /// inputs: `A, B`
    Binary(Binary),
    /// sliding-window pool of input 0
    Pool {
        /// max or average
        kind: PoolKind,
        /// window geometry
        window: Window,
    },
    /// mean over H and W (GlobalAveragePool, or ReduceMean over axes 2,3 after the passes)
    GlobalAvgPool {
        /// keep H and W as dimensions of size 1
        keepdims: bool,
    },
    /// max over H and W, keeping them as dimensions of size 1 (the passes turn it into a MaxPool
    /// whose window is the whole image)
    GlobalMaxPool,
    /// inputs: `data, [axes]`
    ReduceMean {
        /// keep reduced dims as size 1
        keepdims: bool,
        /// with no axes: identity instead of reducing all
        noop_with_empty_axes: bool,
    },
    /// inputs: `data, [axes]`; the passes turn a max over H and W into a MaxPool whose window is
    /// the whole image
    ReduceMax {
        /// keep reduced dims as size 1
        keepdims: bool,
        /// with no axes: identity instead of reducing all
        noop_with_empty_axes: bool,
    },
    /// concatenation of all inputs along `axis` (may be negative)
    Concat {
        /// axis
        axis: i64,
    },
    /// inputs: `X, [roi], [scales], [sizes]`
    Resize {
        /// interpolation
        mode: ResizeMode,
        /// coordinate mapping
        coord: CoordMode,
        /// rounding for nearest
        nearest: NearestMode,
    },
    /// softmax of input 0
    Softmax {
        /// axis (may be negative)
        axis: i64,
        /// opset < 13: flatten to 2-D at `axis` and normalise over the inner block
        coerce_2d: bool,
    },
    /// permutation of the axes
    Transpose {
        /// output axis i is input axis perm\[i\]; empty means reverse
        perm: Vec<usize>,
    },
    /// inputs: `data, pads, [constant_value], [axes]`
    Pad {
        /// fill mode
        mode: PadMode,
    },
    /// inputs: `data, shape`
    Reshape {
        /// a 0 in shape means zero instead of "copy the input dim"
        allowzero: bool,
    },
    /// flattens to 2-D at `axis`
    Flatten {
        /// axis (may be negative)
        axis: i64,
    },
    /// inputs: `data, [axes]`
    Squeeze,
    /// inputs: `data, axes`
    Unsqueeze,
    /// shape of input 0 as an i64 vector, sliced to [start, end)
    Shape {
        /// first dim (may be negative)
        start: i64,
        /// one past the last dim (may be negative)
        end: Option<i64>,
    },
    /// inputs: `data, indices`
    Gather {
        /// axis (may be negative)
        axis: i64,
    },
    /// inputs: `data, starts, ends, [axes], [steps]`
    Slice,
    /// one output of an ONNX Split (the importer gives each output its own node): part `index`
    /// of `parts` along `axis`, of the sizes `sizes` when the model gives them, else equal
    /// parts (the last one smaller, as opset 18 defines)
    SplitPart {
        /// axis (may be negative)
        axis: i64,
        /// which part
        index: usize,
        /// how many parts
        parts: usize,
        /// the parts' sizes, when given (attribute or constant input)
        sizes: Option<Vec<usize>>,
    },
    /// channel `c` of the output is channel `indices[c]` of the input (axis 1): the canonical
    /// form of channel splits, slices and shuffles
    GatherChannels {
        /// input channel of each output channel
        indices: Vec<usize>,
    },
    /// inputs: `x, scale, [zero_point]`: the integer codes
    /// `clamp(round_half_even(x / scale) + zero_point, lo, hi)` (ONNX QuantizeLinear), per tensor
    /// or per slice of `axis`. Folded on constants; on an activation the `qdq` pass turns a
    /// QuantizeLinear -> DequantizeLinear pair into the model's range for that tensor.
    QuantizeLinear {
        /// the axis of per-slice parameters (may be negative)
        axis: i64,
        /// smallest code (-128 for int8, 0 for uint8)
        lo: i64,
        /// largest code
        hi: i64,
    },
    /// inputs: `x, scale, [zero_point]`: `(x - zero_point) * scale` (ONNX DequantizeLinear)
    DequantizeLinear {
        /// the axis of per-slice parameters (may be negative)
        axis: i64,
    },
    /// conversion to `to`
    Cast {
        /// target type
        to: crate::ir::DType,
    },
    /// input: shape; output filled with `value`
    ConstantOfShape {
        /// the fill value (a one-element tensor)
        value: f32,
        /// element type of the output
        dtype: crate::ir::DType,
    },
    /// copy (Identity, Dropout in inference)
    Identity,
}

impl Op {
    /// The operator's short name, as ONNX spells it (canonical forms get their own names).
    pub fn name(&self) -> &'static str {
        match self {
            Op::Conv { .. } => "Conv",
            Op::ConvTranspose { .. } => "ConvTranspose",
            Op::Gemm { .. } => "Gemm",
            Op::MatMul => "MatMul",
            Op::BatchNorm { .. } => "BatchNormalization",
            Op::Unary(u) => match u {
                Unary::Relu => "Relu",
                Unary::Sigmoid => "Sigmoid",
                Unary::Tanh => "Tanh",
                Unary::LeakyRelu { .. } => "LeakyRelu",
                Unary::HardSigmoid { .. } => "HardSigmoid",
                Unary::HardSwish => "HardSwish",
                Unary::Silu => "SiLU",
                Unary::Elu { .. } => "Elu",
                Unary::Selu { .. } => "Selu",
                Unary::Celu { .. } => "Celu",
                Unary::Softplus => "Softplus",
                Unary::Softsign => "Softsign",
                Unary::Mish => "Mish",
                Unary::Gelu { .. } => "Gelu",
                Unary::Erf => "Erf",
            },
            Op::Clip => "Clip",
            Op::Binary(b) => match b {
                Binary::Add => "Add",
                Binary::Sub => "Sub",
                Binary::Mul => "Mul",
                Binary::Div => "Div",
                Binary::PRelu => "PRelu",
            },
            Op::Pool {
                kind: PoolKind::Max,
                ..
            } => "MaxPool",
            Op::Pool {
                kind: PoolKind::Average { .. },
                ..
            } => "AveragePool",
            Op::GlobalAvgPool { .. } => "GlobalAveragePool",
            Op::GlobalMaxPool => "GlobalMaxPool",
            Op::ReduceMean { .. } => "ReduceMean",
            Op::ReduceMax { .. } => "ReduceMax",
            Op::Concat { .. } => "Concat",
            Op::Resize { .. } => "Resize",
            Op::Softmax { .. } => "Softmax",
            Op::Transpose { .. } => "Transpose",
            Op::Pad { .. } => "Pad",
            Op::Reshape { .. } => "Reshape",
            Op::Flatten { .. } => "Flatten",
            Op::Squeeze => "Squeeze",
            Op::Unsqueeze => "Unsqueeze",
            Op::Shape { .. } => "Shape",
            Op::Gather { .. } => "Gather",
            Op::Slice => "Slice",
            Op::SplitPart { .. } => "Split",
            Op::GatherChannels { .. } => "GatherChannels",
            Op::QuantizeLinear { .. } => "QuantizeLinear",
            Op::DequantizeLinear { .. } => "DequantizeLinear",
            Op::Cast { .. } => "Cast",
            Op::ConstantOfShape { .. } => "ConstantOfShape",
            Op::Identity => "Identity",
        }
    }
}
