//! The quantized graph: integer tensors with per-tensor scales, and layers whose every constant
//! (weights, biases, multipliers, shifts, tables) is fixed. It is what `model.nfc.json` stores and
//! what the integer interpreter (and, later, the planner and the C emitter) consume.

use serde::{Deserialize, Serialize};

use super::arith::{AddRescale, Requant};
use crate::io::InputNorm;
use crate::ir::{CoordMode, NearestMode, ResizeMode, Window};

/// Integer type of a tensor's codes (real value = (code - zero point) * scale; the zero point is
/// 0 except on the one-sided uint8 tensors [`QTensor::zero_point`] describes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum QType {
    /// signed 8-bit, codes -128..=127
    I8,
    /// unsigned 8-bit for non-negative tensors, codes 0..=255
    U8,
    /// signed 16-bit (mixed precision), codes -32768..=32767
    I16,
}

impl QType {
    /// Smallest code.
    pub fn min(self) -> i32 {
        match self {
            QType::I8 => -128,
            QType::U8 => 0,
            QType::I16 => -32768,
        }
    }

    /// Largest code.
    pub fn max(self) -> i32 {
        match self {
            QType::I8 => 127,
            QType::U8 => 255,
            QType::I16 => 32767,
        }
    }

    /// The largest magnitude a symmetric scale maps a range onto (127, 255, 32767).
    pub fn levels(self) -> f64 {
        self.max() as f64
    }

    /// Bytes per element.
    pub fn bytes(self) -> usize {
        match self {
            QType::I8 | QType::U8 => 1,
            QType::I16 => 2,
        }
    }

    /// The C type name.
    pub fn c_type(self) -> &'static str {
        match self {
            QType::I8 => "int8_t",
            QType::U8 => "uint8_t",
            QType::I16 => "int16_t",
        }
    }
}

/// Index of a tensor in `QGraph::tensors`.
pub type TensorId = usize;

/// A quantized tensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QTensor {
    /// the float graph's value name
    pub name: String,
    /// static shape
    pub shape: Vec<usize>,
    /// code type
    pub qtype: QType,
    /// real value of one code step
    pub scale: f64,
    /// the code of real 0: 0, except on a uint8 activation whose range is one-sided with a small
    /// negative part (a HardSwish or SiLU output, `[-0.375, max]`), whose 256 codes then cover
    /// `[min, max]` instead of a symmetric range twice as wide. Only the layers that can read
    /// such a tensor get one (see `QOp::reads_zero_point`); the quantizer chooses them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub zero_point: i32,
    /// codes of a constant operand (for example the constant of a Mul); None for activations
    pub data: Option<Vec<i32>>,
}

fn is_zero(v: &i32) -> bool {
    *v == 0
}

impl QTensor {
    /// The real value of `code`.
    pub fn real(&self, code: i32) -> f64 {
        (code - self.zero_point) as f64 * self.scale
    }

    /// Codes of float values: clamp(round(x / scale) + zero point) to the type's range.
    pub fn codes(&self, x: &[f32]) -> Vec<i32> {
        codes(x, self.scale, self.zero_point, self.qtype)
    }
}

/// Codes of float values at `scale` and zero point `zp`: clamp(round(x / scale) + zp) to the
/// range of `q`.
pub fn codes(x: &[f32], scale: f64, zp: i32, q: QType) -> Vec<i32> {
    let (lo, hi) = (q.min() as f64, q.max() as f64);
    x.iter()
        .map(|&v| ((v as f64 / scale).round() + zp as f64).clamp(lo, hi) as i32)
        .collect()
}

/// A quantized operator with all its constants.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum QOp {
    /// 2-D convolution: acc = bias\[m\] + sum x * w (i32), out = clamp(requant\[m\](acc), lo, hi).
    /// An input with a zero point z reads z at the padded taps, and the bias holds -z * sum w\[m\]
    /// (so acc is the sum of w * (x - z) plus the real bias).
    Conv {
        /// geometry (pads explicit)
        window: Window,
        /// groups
        group: usize,
        /// weights, OIHW, int8 codes (symmetric per output channel)
        weights: Vec<i8>,
        /// weight shape OIHW
        weight_shape: [usize; 4],
        /// per-channel weight scale
        weight_scales: Vec<f64>,
        /// int32 bias at scale s_in * s_w\[m\]
        bias: Vec<i32>,
        /// per-channel s_in * s_w\[m\] / s_out
        requant: Vec<Requant>,
        /// output clamp (type range intersected with a fused activation)
        clamp: [i32; 2],
        /// a transposed convolution (ONNX ConvTranspose): output `o = i * stride - pad + k *
        /// dilation` takes input `i` times tap `k`; `weights` are still OIHW (output channel
        /// first), re-laid out by the quantizer
        #[serde(default)]
        transposed: bool,
    },
    /// average pool: sum of the valid taps, then requant\[count - 1\] (border divisors).
    AvgPool {
        /// geometry
        window: Window,
        /// divide by the padded window size instead of the valid taps
        count_include_pad: bool,
        /// per tap count n (index n-1): s_in / (n * s_out)
        requant: Vec<Requant>,
    },
    /// max pool over codes (input and output share the scale).
    MaxPool {
        /// geometry
        window: Window,
    },
    /// mean over H, W: requant(sum - H*W*z_in) with s_in / (H*W*s_out).
    GlobalAvgPool {
        /// the factor
        requant: Requant,
        /// output clamp
        clamp: [i32; 2],
    },
    /// a function of one input as a table from input code to output code
    Lut {
        /// operator it implements (for reports)
        op: String,
        /// table[code - qtype.min()] for every input code
        table: Vec<i32>,
    },
    /// clamp of codes (standalone Relu/Clip; the scale is unchanged)
    Clamp {
        /// bounds
        clamp: [i32; 2],
    },
    /// out = clamp(requant((a - z_a) * (b - z_b)) + z_out) with numpy broadcasting
    Mul {
        /// s_a * s_b / s_out
        requant: Requant,
        /// output clamp
        clamp: [i32; 2],
    },
    /// out = clamp(round_shift(a * a_mul + b * b_mul, shift)) with broadcasting (Sub: b_mul < 0)
    Add {
        /// the factors
        rescale: AddRescale,
        /// output clamp
        clamp: [i32; 2],
    },
    /// concatenation along an axis; all inputs have the output's scale, so it is pure aliasing
    Concat {
        /// axis (non-negative)
        axis: usize,
    },
    /// copy with rescale (only where a tied scale could not be shared)
    Requantize {
        /// s_in / s_out
        requant: Requant,
        /// output clamp
        clamp: [i32; 2],
    },
    /// resize in fixed point (same scale in and out)
    Resize {
        /// interpolation
        mode: ResizeMode,
        /// coordinate mapping
        coord: CoordMode,
        /// nearest rounding
        nearest: NearestMode,
        /// per-axis scale factors
        scales: Vec<f32>,
    },
    /// same codes, new shape
    Reshape,
    /// output channel c is input channel indices\[c\] (codes copied; one scale)
    GatherChannels {
        /// input channel of each output channel
        indices: Vec<usize>,
    },
}

impl QOp {
    /// Whether this operator's arithmetic (and kernel) takes its inputs' zero points into
    /// account: a convolution (not transposed), the global average pool, a table and Mul. Every
    /// other reader needs its inputs at zero point 0; [`QGraph::validate`] holds the quantizer to
    /// that.
    pub fn reads_zero_point(&self) -> bool {
        match self {
            QOp::Conv { transposed, .. } => !transposed,
            QOp::GlobalAvgPool { .. } | QOp::Lut { .. } | QOp::Mul { .. } => true,
            _ => false,
        }
    }

    /// A short name for reports.
    pub fn name(&self) -> &str {
        match self {
            QOp::Conv {
                transposed: true, ..
            } => "ConvTranspose",
            QOp::Conv {
                group,
                weight_shape,
                ..
            } if *group > 1 && *group == weight_shape[0] => "DwConv",
            QOp::Conv { .. } => "Conv",
            QOp::AvgPool { .. } => "AvgPool",
            QOp::MaxPool { .. } => "MaxPool",
            QOp::GlobalAvgPool { .. } => "GlobalAvgPool",
            QOp::Lut { op, .. } => op,
            QOp::Clamp { .. } => "Clamp",
            QOp::Mul { .. } => "Mul",
            QOp::Add { .. } => "Add",
            QOp::Concat { .. } => "Concat",
            QOp::Requantize { .. } => "Requantize",
            QOp::Resize { .. } => "Resize",
            QOp::Reshape => "Reshape",
            QOp::GatherChannels { .. } => "GatherChannels",
        }
    }
}

/// One quantized layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QLayer {
    /// the float graph's node name
    pub name: String,
    /// the operator
    pub op: QOp,
    /// input tensors
    pub inputs: Vec<TensorId>,
    /// the output tensor
    pub output: TensorId,
}

/// The quantized network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QGraph {
    /// format version of model.nfc.json
    pub format: u32,
    /// the model file it came from
    pub source: String,
    /// how it was imported (`--input-shape`, `--input-names`), to reload it the same way
    #[serde(
        default,
        skip_serializing_if = "crate::onnx::ImportOptions::is_default"
    )]
    pub import: crate::onnx::ImportOptions,
    /// how images become inputs (remembered from `--input-norm`)
    pub input_norm: Option<InputNorm>,
    /// how activation ranges were chosen
    pub calib_method: String,
    /// all tensors
    pub tensors: Vec<QTensor>,
    /// graph inputs (float in, quantized by q = round(x / scale))
    pub inputs: Vec<TensorId>,
    /// graph outputs
    pub outputs: Vec<TensorId>,
    /// layers in execution order
    pub layers: Vec<QLayer>,
}

/// Current `QGraph::format`.
pub const FORMAT: u32 = 1;

impl QGraph {
    /// Reads `model.nfc.json`.
    pub fn load(path: &std::path::Path) -> crate::Result<QGraph> {
        let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
        let q: QGraph = serde_json::from_slice(&bytes).map_err(|e| crate::Error::Data {
            path: path.into(),
            msg: format!("not a readable nfc build ({e}); rebuild it with nfc compile"),
        })?;
        q.validate().map_err(|msg| crate::Error::Data {
            path: path.into(),
            msg,
        })?;
        Ok(q)
    }

    /// The file's JSON text (deterministic: fixed field order, shortest float representation).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Checks the internal consistency a hand-edited or damaged file could break, so the
    /// interpreter can index without checks.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!(
                "format {} is not {FORMAT}; rebuild it with this nfc",
                self.format
            ));
        }
        let n = self.tensors.len();
        let id_ok = |i: TensorId| {
            if i < n {
                Ok(())
            } else {
                Err(format!("tensor id {i} out of range"))
            }
        };
        for t in &self.tensors {
            let count = t
                .shape
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .filter(|&c| c <= crate::ir::shape::MAX_ELEMENTS);
            let count = count.ok_or(format!("tensor '{}' is too large", t.name))?;
            if t.data.as_ref().is_some_and(|d| d.len() != count)
                || !(t.scale.is_finite() && t.scale >= 0.0)
                || !(t.qtype.min()..=t.qtype.max()).contains(&t.zero_point)
                || (t.zero_point != 0 && t.data.is_some())
            {
                return Err(format!("tensor '{}' is inconsistent", t.name));
            }
        }
        self.inputs
            .iter()
            .chain(&self.outputs)
            .try_for_each(|&i| id_ok(i))?;
        // the runtime's interface gives a graph input or output one scale and no zero point
        if let Some(&i) = self
            .inputs
            .iter()
            .chain(&self.outputs)
            .find(|&&i| self.tensors[i].zero_point != 0)
        {
            return Err(format!(
                "graph input or output '{}' has a zero point",
                self.tensors[i].name
            ));
        }
        let mut defined: Vec<bool> = self.tensors.iter().map(|t| t.data.is_some()).collect();
        for &i in &self.inputs {
            defined[i] = true;
        }
        for l in &self.layers {
            l.inputs.iter().try_for_each(|&i| id_ok(i))?;
            id_ok(l.output)?;
            if l.inputs.is_empty() || l.inputs.iter().any(|&i| !defined[i]) {
                return Err(format!(
                    "layer '{}' reads a tensor before it is computed",
                    l.name
                ));
            }
            defined[l.output] = true;
            if !l.op.reads_zero_point()
                && let Some(&i) = l.inputs.iter().find(|&&i| self.tensors[i].zero_point != 0)
            {
                return Err(format!(
                    "layer '{}' ({}) cannot read tensor '{}' with a zero point",
                    l.name,
                    l.op.name(),
                    self.tensors[i].name
                ));
            }
            let x = &self.tensors[l.inputs[0]];
            let y = &self.tensors[l.output];
            let bad = |what: &str| Err(format!("layer '{}': {what}", l.name));
            let rank4 = x.shape.len() == 4 && y.shape.len() == 4;
            match &l.op {
                QOp::Conv {
                    weights,
                    weight_shape,
                    bias,
                    requant,
                    weight_scales,
                    group,
                    ..
                } => {
                    let [m, cg, kh, kw] = *weight_shape;
                    if !rank4
                        || weights.len() != m * cg * kh * kw
                        || bias.len() != m
                        || requant.len() != m
                        || weight_scales.len() != m
                        || *group == 0
                        || m % group != 0
                        || cg * group != x.shape[1]
                        || y.shape[1] != m
                    {
                        return bad("weights do not fit the tensors");
                    }
                }
                QOp::AvgPool {
                    window, requant, ..
                } if !rank4 || requant.len() != window.kernel[0] * window.kernel[1] => {
                    return bad("divisor table does not fit the window");
                }
                QOp::MaxPool { .. } | QOp::Resize { .. } if !rank4 => {
                    return bad("needs 4-D tensors");
                }
                QOp::GlobalAvgPool { .. } if x.shape.len() != 4 => return bad("needs a 4-D input"),
                QOp::Lut { table, .. }
                    if table.len() != (x.qtype.max() - x.qtype.min() + 1) as usize =>
                {
                    return bad("table size");
                }
                QOp::Mul { .. } | QOp::Add { .. } if l.inputs.len() != 2 => {
                    return bad("needs two inputs");
                }
                _ => {}
            }
            let shift_ok = |s: u32| (1..=62).contains(&s);
            let ok = match &l.op {
                QOp::Conv { requant, .. } | QOp::AvgPool { requant, .. } => {
                    requant.iter().all(|r| shift_ok(r.shift))
                }
                QOp::GlobalAvgPool { requant, .. }
                | QOp::Mul { requant, .. }
                | QOp::Requantize { requant, .. } => shift_ok(requant.shift),
                QOp::Add { rescale, .. } => (1..=40).contains(&rescale.shift),
                _ => true,
            };
            if !ok {
                return bad("a shift is out of range");
            }
        }
        Ok(())
    }
}
