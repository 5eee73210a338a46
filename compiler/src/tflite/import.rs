//! Import of a TFLite model into nfc's IR: everything TFLite-specific ends here.
//!
//! TFLite keeps images NHWC and filters OHWI (depthwise 1HWO, transposed OHWI); nfc's IR is NCHW
//! with OIHW filters. The importer keeps one rule: every rank-4 tensor of the model is the IR
//! value with its axes permuted NHWC -> NCHW, so rank-4 axes in options (concat axis, mean axes,
//! paddings) are mapped through [`NHWC_AXIS`], rank-4 constants are permuted on import, and
//! filters are re-laid out OIHW. A reshape that changes the element order between the two layouts
//! is imported as transpose, reshape, transpose. Quantized tensors (int8 models) are dequantized:
//! the IR is the model's own float graph. TFLite's SAME padding is ONNX's SAME_UPPER, its average
//! pool counts only the taps inside the image, its transposed convolution's padding comes from the
//! declared output size, as TFLite's kernels compute them.
//!
//! Only operators that reach an output are imported: converters leave shape arithmetic
//! (SHAPE -> STRIDED_SLICE -> PACK) in front of RESHAPE, whose output shape the file declares
//! anyway. After shape inference every imported tensor's shape is checked against the one the file
//! declares, so a layout or padding rule applied wrongly is an error at import, not a wrong result.

use std::collections::{BTreeMap, HashMap};

use super::opcodes::BUILTIN_NAMES;
use super::schema::{FusedActivation, Model, OpCode, Operator, SubGraph, TensorType};
use crate::error::{Error, Result};
use crate::ir::{DType, Graph, Node, Op, Tensor, Unary, Value, ValueId};
use crate::onnx::ImportOptions;

/// The NCHW axis of each NHWC axis of a rank-4 tensor.
pub const NHWC_AXIS: [usize; 4] = [0, 2, 3, 1];

/// The builtin operators nfc imports, as TFLite names them.
pub const SUPPORTED_OPS: &[&str] = &[
    "ADD",
    "AVERAGE_POOL_2D",
    "CONCATENATION",
    "CONV_2D",
    "DEPTHWISE_CONV_2D",
    "DEQUANTIZE",
    "DIV",
    "ELU",
    "FULLY_CONNECTED",
    "GELU",
    "HARD_SWISH",
    "LEAKY_RELU",
    "LOGISTIC",
    "MAX_POOL_2D",
    "MEAN",
    "MUL",
    "PAD",
    "PADV2",
    "PRELU",
    "QUANTIZE",
    "REDUCE_MAX",
    "RELU",
    "RELU6",
    "RELU_N1_TO_1",
    "RESHAPE",
    "RESIZE_BILINEAR",
    "RESIZE_NEAREST_NEIGHBOR",
    "SOFTMAX",
    "SPLIT",
    "SPLIT_V",
    "SQUEEZE",
    "STRIDED_SLICE",
    "SUB",
    "TANH",
    "TRANSPOSE_CONV",
];

/// True if `bytes` is a TFLite flatbuffer (by its file identifier, not the file name).
pub fn is_tflite(bytes: &[u8]) -> bool {
    bytes.get(4..8) == Some(super::schema::FILE_IDENTIFIER.as_slice())
}

/// Imports a TFLite model from its bytes; `file` names it in error messages.
pub fn import_bytes(bytes: &[u8], file: &str, opts: &ImportOptions) -> Result<Graph> {
    let malformed = |msg: String| Error::Malformed {
        file: file.to_string(),
        msg,
    };
    let model = Model::read(bytes).map_err(malformed)?;
    let signature = model.signatures.first();
    let index = signature.map_or(0, |s| s.subgraph);
    let sg = model
        .subgraphs
        .get(index)
        .ok_or_else(|| malformed(format!("the model has no subgraph {index}")))?;
    let mut names = vec![String::new(); sg.tensors.len()];
    for (i, t) in sg.tensors.iter().enumerate() {
        // converters join the names of fused TF ops with ';': the first one says what it is
        let first = t.name.split(';').next().unwrap_or_default();
        names[i] = if first.is_empty() {
            format!("tensor_{i}")
        } else {
            first.to_string()
        };
    }
    // a signature's names ("input_1") read better than the serving tensors' names
    for m in signature
        .iter()
        .flat_map(|s| s.inputs.iter().chain(&s.outputs))
    {
        if m.tensor < names.len() && !m.name.is_empty() {
            names[m.tensor] = m.name.clone();
        }
    }
    let mut im = Importer {
        file,
        model: &model,
        sg,
        names,
        g: Graph {
            name: "tflite".into(),
            source: file.into(),
            opset: 0,
            ..Default::default()
        },
        values: HashMap::new(),
        folded: HashMap::new(),
        declared: BTreeMap::new(),
    };
    im.inputs(opts)?;
    let live = im.live_operators()?;
    for (i, op) in sg.operators.iter().enumerate() {
        if live[i] {
            im.operator(i, op)?;
        }
    }
    for &t in &sg.outputs {
        let id = im.runtime(t, usize::MAX, "output")?;
        im.g.outputs.push(id);
    }
    if im.g.outputs.is_empty() {
        return Err(malformed("the subgraph has no outputs".into()));
    }
    let declared = std::mem::take(&mut im.declared);
    let mut g = im.g;
    crate::passes::infer::infer_and_fold(&mut g)?;
    check_declared_shapes(&g, &declared, file)?;
    Ok(g)
}

/// Compares every value's inferred shape with the shape the file declares (in IR order).
fn check_declared_shapes(
    g: &Graph,
    declared: &BTreeMap<String, (usize, Vec<usize>)>,
    file: &str,
) -> Result<()> {
    for v in &g.values {
        let Some((op, shape)) = declared.get(&v.name) else {
            continue;
        };
        // some converters declare an unknown shape as rank 0: nothing to hold it to
        if shape.is_empty() {
            continue;
        }
        if &v.shape != shape {
            return Err(Error::Malformed {
                file: file.into(),
                msg: format!(
                    "tensor '{}' (output of operator {op}) is declared {:?} (NCHW order) but its inputs make it {:?}",
                    v.name, shape, v.shape
                ),
            });
        }
    }
    Ok(())
}

/// The IR shape of a TFLite shape: rank 4 permuted NHWC -> NCHW.
pub(super) fn ir_shape(shape: &[usize]) -> Vec<usize> {
    match *shape {
        [n, h, w, c] => vec![n, c, h, w],
        _ => shape.to_vec(),
    }
}

/// Permutes rank-4 constant data NHWC -> NCHW (other ranks unchanged).
pub(super) fn ir_constant(t: &Tensor) -> Tensor {
    if t.shape.len() != 4 {
        return t.clone();
    }
    let out = ir_shape(&t.shape);
    crate::interp::transpose(t, &[0, 3, 1, 2], &out)
}

/// True if NHWC and NCHW order the elements of a rank-4 shape alike (C = 1, or H = W = 1).
pub(super) fn layout_free(shape: &[usize]) -> bool {
    match *shape {
        [_, h, w, c] => c == 1 || (h == 1 && w == 1),
        _ => true,
    }
}

/// An IEEE half-precision value as f32 (float16-quantized weights).
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h >> 15 == 1 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f32;
    sign * match exp {
        0 => frac * 2f32.powi(-24),
        31 if frac == 0.0 => f32::INFINITY,
        31 => f32::NAN,
        _ => (1.0 + frac / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// One import in progress: the model, the IR being built and what maps one to the other.
pub(super) struct Importer<'a, 'm> {
    pub(super) file: &'a str,
    pub(super) model: &'a Model<'m>,
    pub(super) sg: &'a SubGraph<'m>,
    /// display name of every tensor
    pub(super) names: Vec<String>,
    pub(super) g: Graph,
    /// IR value of each tensor imported so far (rank 4 in NCHW)
    pub(super) values: HashMap<usize, ValueId>,
    /// constants computed at import (DEQUANTIZE of a constant), in TFLite layout
    pub(super) folded: HashMap<usize, Tensor>,
    /// the declared IR shape of every operator output, by value name, with the operator index
    pub(super) declared: BTreeMap<String, (usize, Vec<usize>)>,
}

/// What an operator is, for messages.
pub(super) struct OpInfo {
    pub(super) index: usize,
    pub(super) name: &'static str,
    pub(super) version: i32,
}

impl<'a, 'm> Importer<'a, 'm> {
    pub(super) fn malformed(&self, msg: String) -> Error {
        Error::Malformed {
            file: self.file.into(),
            msg,
        }
    }

    pub(super) fn bad(&self, op: &OpInfo, msg: impl Into<String>) -> Error {
        Error::Node {
            file: self.file.into(),
            node: format!("operator {}", op.index),
            op: op.name.into(),
            msg: msg.into(),
        }
    }

    pub(super) fn unsupported(&self, op: &OpInfo, msg: impl Into<String>) -> Error {
        Error::Unsupported {
            file: self.file.into(),
            node: format!("operator {}", op.index),
            op: op.name.into(),
            domain: "tflite".into(),
            opset: op.version as i64,
            msg: msg.into(),
        }
    }

    pub(super) fn tensor(&self, t: i32) -> Result<&'a super::schema::Tensor> {
        usize::try_from(t)
            .ok()
            .and_then(|i| self.sg.tensors.get(i))
            .ok_or_else(|| {
                self.malformed(format!(
                    "tensor index {t} is out of range ({} tensors)",
                    self.sg.tensors.len()
                ))
            })
    }

    /// The declared (TFLite-order) shape of a tensor.
    pub(super) fn shape(&self, t: i32) -> Result<Vec<usize>> {
        let tensor = self.tensor(t)?;
        tensor
            .shape
            .iter()
            .map(|&d| usize::try_from(d).ok())
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| {
                self.malformed(format!(
                    "tensor '{}' has a dynamic or negative shape {:?}; give static input shapes with --input-shape",
                    tensor.name, tensor.shape
                ))
            })
    }

    /// Defines the graph inputs (rank 4 as NCHW), with `--input-shape` (NHWC, as the model
    /// declares its inputs) applied by IR name.
    pub(super) fn inputs(&mut self, opts: &ImportOptions) -> Result<()> {
        for &t in &self.sg.inputs {
            let tensor = self.tensor(t)?;
            let name = self.g.fresh_name(&self.names[t as usize]);
            // --input-shape gives the shape as the model declares it (NHWC for an image)
            let shape = match opts.input_shapes.get(&name) {
                Some(s) => ir_shape(s),
                None => ir_shape(&self.shape(t)?),
            };
            if !matches!(
                tensor.dtype,
                TensorType::F32 | TensorType::I8 | TensorType::U8 | TensorType::I16
            ) {
                return Err(self.malformed(format!(
                    "input '{name}' is of type {:?}; nfc compiles float or quantized image inputs",
                    tensor.dtype
                )));
            }
            let id = self.g.add_value(Value {
                name,
                shape,
                dtype: DType::F32,
                constant: None,
            });
            self.g.inputs.push(id);
            self.values.insert(t as usize, id);
            let name = self.g.value(id).name.clone();
            self.record_range(t, &name);
        }
        let known: Vec<&str> = self
            .g
            .inputs
            .iter()
            .map(|&i| self.g.value(i).name.as_str())
            .collect();
        if let Some(name) = opts
            .input_shapes
            .keys()
            .find(|k| !known.contains(&k.as_str()))
        {
            return Err(Error::Usage(format!(
                "--input-shape names '{name}', which is not an input of {} (its inputs: {})",
                self.file,
                known.join(", ")
            )));
        }
        Ok(())
    }

    /// Which operators an output depends on. RESHAPE and SQUEEZE take their shape from the
    /// declared output, TRANSPOSE_CONV its size likewise, so their shape inputs are not followed.
    pub(super) fn live_operators(&self) -> Result<Vec<bool>> {
        let mut needed = vec![false; self.sg.tensors.len()];
        for &t in &self.sg.outputs {
            self.tensor(t)?;
            needed[t as usize] = true;
        }
        let mut live = vec![false; self.sg.operators.len()];
        for (i, op) in self.sg.operators.iter().enumerate().rev() {
            let info = self.info(i, op)?;
            if !op
                .outputs
                .iter()
                .any(|&t| usize::try_from(t).is_ok_and(|t| needed.get(t) == Some(&true)))
            {
                continue;
            }
            live[i] = true;
            for (k, &t) in op.inputs.iter().enumerate() {
                let shape_input = match info.name {
                    "RESHAPE" => k == 1,
                    "TRANSPOSE_CONV" => k == 0,
                    _ => false,
                };
                if t >= 0 && !shape_input {
                    self.tensor(t)?;
                    needed[t as usize] = true;
                }
            }
        }
        Ok(live)
    }

    pub(super) fn info(&self, index: usize, op: &Operator) -> Result<OpInfo> {
        let code = self.model.opcodes.get(op.opcode_index).ok_or_else(|| {
            self.malformed(format!(
                "operator {index} uses operator code {} of {}",
                op.opcode_index,
                self.model.opcodes.len()
            ))
        })?;
        match code {
            OpCode::Builtin { code, version } => Ok(OpInfo {
                index,
                name: usize::try_from(*code)
                    .ok()
                    .and_then(|c| BUILTIN_NAMES.get(c))
                    .copied()
                    .unwrap_or("unknown builtin"),
                version: *version,
            }),
            OpCode::Custom(name) => Err(Error::Unsupported {
                file: self.file.into(),
                node: format!("operator {index}"),
                op: name.clone(),
                domain: "tflite custom".into(),
                opset: 1,
                msg: "custom operators have no definition nfc could follow; convert the model with only builtin operators".into(),
            }),
        }
    }

    /// A constant tensor's data in TFLite layout: floats as f32, quantized integers dequantized,
    /// plain integers (shapes, axes) as i64. None for a runtime tensor.
    pub(super) fn constant(&self, t: i32) -> Result<Option<Tensor>> {
        if let Some(c) = self.folded.get(&(t as usize)) {
            return Ok(Some(c.clone()));
        }
        let tensor = self.tensor(t)?;
        let data = self
            .model
            .buffers
            .get(tensor.buffer)
            .copied()
            .unwrap_or(&[]);
        if tensor.buffer == 0 || data.is_empty() {
            return Ok(None);
        }
        let shape = self.shape(t)?;
        let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        let size = tensor.dtype.size().ok_or_else(|| {
            self.malformed(format!(
                "constant '{}' is of type {:?}, which nfc does not read",
                tensor.name, tensor.dtype
            ))
        })?;
        if n.and_then(|n| n.checked_mul(size)) != Some(data.len()) {
            return Err(self.malformed(format!(
                "constant '{}' of shape {shape:?} and {size}-byte elements has {} bytes of data",
                tensor.name,
                data.len()
            )));
        }
        let ints = || -> Vec<i64> {
            data.chunks_exact(size)
                .map(|b| match tensor.dtype {
                    TensorType::I8 => b[0] as i8 as i64,
                    TensorType::U8 => b[0] as i64,
                    TensorType::I16 => i16::from_le_bytes([b[0], b[1]]) as i64,
                    TensorType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64,
                    _ => i64::from_le_bytes(b.try_into().unwrap_or_default()),
                })
                .collect()
        };
        Ok(Some(match tensor.dtype {
            TensorType::F32 => Tensor::f32(
                shape,
                data.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect(),
            ),
            TensorType::F16 => Tensor::f32(
                shape,
                data.chunks_exact(2)
                    .map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]])))
                    .collect(),
            ),
            _ => match &tensor.quantization {
                Some(q) => Tensor::f32(shape.clone(), self.dequantize(&ints(), &shape, q, t)?),
                None => Tensor::i64(shape, ints()),
            },
        }))
    }

    /// real = scale * (q - zero_point), per tensor or per slice of the quantized dimension.
    pub(super) fn dequantize(
        &self,
        q: &[i64],
        shape: &[usize],
        p: &super::schema::Quantization,
        t: i32,
    ) -> Result<Vec<f32>> {
        let slices = if p.scale.len() == 1 {
            1
        } else {
            *shape.get(p.dimension).unwrap_or(&0)
        };
        if p.scale.len() != slices || !(p.zero_point.is_empty() || p.zero_point.len() == slices) {
            return Err(self.malformed(format!(
                "tensor '{}' has {} scales and {} zero points for {slices} slices",
                self.names[t as usize],
                p.scale.len(),
                p.zero_point.len()
            )));
        }
        let inner: usize = shape.get(p.dimension + 1..).unwrap_or(&[]).iter().product();
        Ok(q.iter()
            .enumerate()
            .map(|(i, &v)| {
                let s = if slices == 1 { 0 } else { (i / inner) % slices };
                let zp = p.zero_point.get(s).copied().unwrap_or(0);
                p.scale[s] * (v - zp) as f32
            })
            .collect())
    }

    /// The IR value of a tensor an operator reads: an earlier output, an input, or a constant
    /// (imported in IR layout on first use).
    pub(super) fn runtime(&mut self, t: i32, op: usize, role: &str) -> Result<ValueId> {
        if let Some(&id) = self.values.get(&(t as usize)) {
            return Ok(id);
        }
        match self.constant(t)? {
            Some(c) => {
                let id = self
                    .g
                    .add_constant(&self.names[t as usize], ir_constant(&c));
                self.values.insert(t as usize, id);
                Ok(id)
            }
            None => Err(self.malformed(format!(
                "{role} '{}' of operator {op} is neither a constant nor computed before it",
                self.names[t as usize]
            ))),
        }
    }

    /// A constant input in TFLite layout, or an error naming what it is for.
    pub(super) fn required_constant(&self, op: &OpInfo, t: i32, what: &str) -> Result<Tensor> {
        self.constant(t)?.ok_or_else(|| {
            self.unsupported(
                op,
                format!("its {what} must be a constant (it is computed at run time)"),
            )
        })
    }

    /// Input `k` of an operator (tensor index), or an error if it is missing.
    pub(super) fn input(&self, op: &OpInfo, o: &Operator, k: usize) -> Result<i32> {
        match o.inputs.get(k) {
            Some(&t) if t >= 0 => Ok(t),
            _ => Err(self.bad(op, format!("input {k} is missing"))),
        }
    }

    /// The value an operator's output tensor becomes, with its declared shape recorded.
    pub(super) fn output(&mut self, op: &OpInfo, t: i32) -> Result<ValueId> {
        let shape = ir_shape(&self.shape(t)?);
        let name = self.g.fresh_name(&self.names[t as usize]);
        self.declared.insert(name.clone(), (op.index, shape));
        self.record_range(t, &name);
        let id = self.value(name);
        self.values.insert(t as usize, id);
        Ok(id)
    }

    /// Keeps the real range a quantized tensor's codes span (per-tensor int8, uint8, int16):
    /// an int8 model's own calibration.
    pub(super) fn record_range(&mut self, t: i32, name: &str) {
        let Ok(tensor) = self.tensor(t) else { return };
        let (lo, codes) = match tensor.dtype {
            TensorType::I8 => (-128.0, 256),
            TensorType::U8 => (0.0, 256),
            TensorType::I16 => (-32768.0, 65536),
            _ => return,
        };
        if let Some(q) = &tensor.quantization
            && let ([scale], zero) = (
                q.scale.as_slice(),
                q.zero_point.first().copied().unwrap_or(0),
            )
            && scale.is_finite()
            && *scale > 0.0
        {
            let range = crate::ir::ModelRange::of_codes(*scale, zero as f32, lo, codes);
            self.g.ranges.insert(name.to_string(), range);
        }
    }

    /// A fresh runtime value (shape filled in by inference).
    pub(super) fn value(&mut self, name: String) -> ValueId {
        self.g.add_value(Value {
            name,
            shape: vec![],
            dtype: DType::F32,
            constant: None,
        })
    }

    pub(super) fn node(
        &mut self,
        name: &str,
        op: Op,
        inputs: Vec<Option<ValueId>>,
        outputs: Vec<ValueId>,
    ) {
        self.g.nodes.push(Node {
            name: name.to_string(),
            op,
            inputs,
            outputs,
        });
    }

    /// Adds `op` computing operator output 0, followed by its fused activation.
    pub(super) fn emit(
        &mut self,
        info: &OpInfo,
        o: &Operator,
        op: Op,
        inputs: Vec<Option<ValueId>>,
        act: FusedActivation,
    ) -> Result<()> {
        let out_t = *o
            .outputs
            .first()
            .ok_or_else(|| self.bad(info, "it has no output"))?;
        let out = self.output(info, out_t)?;
        let name = self.g.value(out).name.clone();
        let (lo, hi) = match act {
            FusedActivation::None => {
                self.node(&name, op, inputs, vec![out]);
                return Ok(());
            }
            FusedActivation::Relu => (0.0, f32::INFINITY),
            FusedActivation::Relu6 => (0.0, 6.0),
            FusedActivation::ReluN1To1 => (-1.0, 1.0),
            // TFLite's kernels clamp to the activation's range and have none for TANH or
            // SIGN_BIT: they run as if it were NONE, so which result is meant is not clear
            FusedActivation::Tanh | FusedActivation::Other(_) => {
                return Err(self.unsupported(
                    info,
                    format!("fused activation {act:?}, which TFLite's own kernels do not apply; nfc fuses NONE, RELU, RELU6 and RELU_N1_TO_1 (make the activation its own operator)"),
                ));
            }
        };
        let fresh = self.g.fresh_name(&format!("{name}/pre_activation"));
        let pre = self.value(fresh);
        self.node(&name, op, inputs, vec![pre]);
        let (act_op, extra) = if hi.is_infinite() {
            (Op::Unary(Unary::Relu), vec![])
        } else {
            let lo = self
                .g
                .add_constant(&format!("{name}/min"), Tensor::f32(vec![], vec![lo]));
            let hi = self
                .g
                .add_constant(&format!("{name}/max"), Tensor::f32(vec![], vec![hi]));
            (Op::Clip, vec![Some(lo), Some(hi)])
        };
        let mut act_inputs = vec![Some(pre)];
        act_inputs.extend(extra);
        self.node(&format!("{name}/activation"), act_op, act_inputs, vec![out]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_decode_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert!(f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn only_c1_or_1x1_images_keep_their_order_in_both_layouts() {
        assert!(layout_free(&[1, 7, 5, 1]));
        assert!(layout_free(&[1, 1, 1, 9]));
        assert!(!layout_free(&[1, 1, 5, 9]));
        assert!(layout_free(&[3, 5]));
    }
}
