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
use std::path::Path;

use super::opcodes::BUILTIN_NAMES;
use super::schema::{
    FusedActivation, Model, OpCode, Operator, Padding, SubGraph, TensorType, WindowOptions,
    options_type,
};
use crate::error::{Error, Result};
use crate::ir::{
    AutoPad, Binary, CoordMode, DType, Graph, NearestMode, Node, Op, PadMode, PoolKind, ResizeMode,
    Tensor, Unary, Value, ValueId, Window,
};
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
    "FULLY_CONNECTED",
    "HARD_SWISH",
    "LEAKY_RELU",
    "LOGISTIC",
    "MAX_POOL_2D",
    "MEAN",
    "MUL",
    "PAD",
    "PADV2",
    "QUANTIZE",
    "RELU",
    "RELU6",
    "RELU_N1_TO_1",
    "RESHAPE",
    "RESIZE_BILINEAR",
    "RESIZE_NEAREST_NEIGHBOR",
    "SOFTMAX",
    "SQUEEZE",
    "SUB",
    "TANH",
    "TRANSPOSE_CONV",
];

/// True if `bytes` is a TFLite flatbuffer (by its file identifier, not the file name).
pub fn is_tflite(bytes: &[u8]) -> bool {
    bytes.get(4..8) == Some(super::schema::FILE_IDENTIFIER.as_slice())
}

/// Reads and imports a `.tflite` file.
pub fn load(path: &Path, opts: &ImportOptions) -> Result<Graph> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    import_bytes(&bytes, &path.display().to_string(), opts)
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
fn ir_shape(shape: &[usize]) -> Vec<usize> {
    match *shape {
        [n, h, w, c] => vec![n, c, h, w],
        _ => shape.to_vec(),
    }
}

/// Permutes rank-4 constant data NHWC -> NCHW (other ranks unchanged).
fn ir_constant(t: &Tensor) -> Tensor {
    if t.shape.len() != 4 {
        return t.clone();
    }
    let out = ir_shape(&t.shape);
    crate::interp::transpose(t, &[0, 3, 1, 2], &out)
}

/// True if NHWC and NCHW order the elements of a rank-4 shape alike (C = 1, or H = W = 1).
fn layout_free(shape: &[usize]) -> bool {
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

struct Importer<'a, 'm> {
    file: &'a str,
    model: &'a Model<'m>,
    sg: &'a SubGraph<'m>,
    /// display name of every tensor
    names: Vec<String>,
    g: Graph,
    /// IR value of each tensor imported so far (rank 4 in NCHW)
    values: HashMap<usize, ValueId>,
    /// constants computed at import (DEQUANTIZE of a constant), in TFLite layout
    folded: HashMap<usize, Tensor>,
    /// the declared IR shape of every operator output, by value name, with the operator index
    declared: BTreeMap<String, (usize, Vec<usize>)>,
}

/// What an operator is, for messages.
struct OpInfo {
    index: usize,
    name: &'static str,
    version: i32,
}

impl<'a, 'm> Importer<'a, 'm> {
    fn malformed(&self, msg: String) -> Error {
        Error::Malformed {
            file: self.file.into(),
            msg,
        }
    }

    fn bad(&self, op: &OpInfo, msg: impl Into<String>) -> Error {
        Error::Node {
            file: self.file.into(),
            node: format!("operator {}", op.index),
            op: op.name.into(),
            msg: msg.into(),
        }
    }

    fn unsupported(&self, op: &OpInfo, msg: impl Into<String>) -> Error {
        Error::Unsupported {
            file: self.file.into(),
            node: format!("operator {}", op.index),
            op: op.name.into(),
            domain: "tflite".into(),
            opset: op.version as i64,
            msg: msg.into(),
        }
    }

    fn tensor(&self, t: i32) -> Result<&'a super::schema::Tensor> {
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
    fn shape(&self, t: i32) -> Result<Vec<usize>> {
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

    /// Defines the graph inputs (rank 4 as NCHW), with `--input-shape` applied by IR name.
    fn inputs(&mut self, opts: &ImportOptions) -> Result<()> {
        for &t in &self.sg.inputs {
            let tensor = self.tensor(t)?;
            let name = self.g.fresh_name(&self.names[t as usize]);
            let shape = match opts.input_shapes.get(&name) {
                Some(s) => s.clone(),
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
    fn live_operators(&self) -> Result<Vec<bool>> {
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

    fn info(&self, index: usize, op: &Operator) -> Result<OpInfo> {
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
    fn constant(&self, t: i32) -> Result<Option<Tensor>> {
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
    fn dequantize(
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
    fn runtime(&mut self, t: i32, op: usize, role: &str) -> Result<ValueId> {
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
    fn required_constant(&self, op: &OpInfo, t: i32, what: &str) -> Result<Tensor> {
        self.constant(t)?.ok_or_else(|| {
            self.unsupported(
                op,
                format!("its {what} must be a constant (it is computed at run time)"),
            )
        })
    }

    /// Input `k` of an operator (tensor index), or an error if it is missing.
    fn input(&self, op: &OpInfo, o: &Operator, k: usize) -> Result<i32> {
        match o.inputs.get(k) {
            Some(&t) if t >= 0 => Ok(t),
            _ => Err(self.bad(op, format!("input {k} is missing"))),
        }
    }

    /// The value an operator's output tensor becomes, with its declared shape recorded.
    fn output(&mut self, op: &OpInfo, t: i32) -> Result<ValueId> {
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
    fn record_range(&mut self, t: i32, name: &str) {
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
    fn value(&mut self, name: String) -> ValueId {
        self.g.add_value(Value {
            name,
            shape: vec![],
            dtype: DType::F32,
            constant: None,
        })
    }

    fn node(&mut self, name: &str, op: Op, inputs: Vec<Option<ValueId>>, outputs: Vec<ValueId>) {
        self.g.nodes.push(Node {
            name: name.to_string(),
            op,
            inputs,
            outputs,
        });
    }

    /// Adds `op` computing operator output 0, followed by its fused activation.
    fn emit(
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

    fn operator(&mut self, index: usize, o: &Operator<'m>) -> Result<()> {
        let info = self.info(index, o)?;
        match info.name {
            "CONV_2D" => {
                let opts = self.opt(&info, o.conv_options())?;
                self.conv(&info, o, &opts, false)
            }
            "DEPTHWISE_CONV_2D" => {
                let opts = self.opt(&info, o.depthwise_options())?;
                self.conv(&info, o, &opts, true)
            }
            "TRANSPOSE_CONV" => {
                let opts = self.opt(&info, o.transpose_conv_options())?;
                self.transpose_conv(&info, o, &opts)
            }
            "AVERAGE_POOL_2D" | "MAX_POOL_2D" => {
                let opts = self.opt(&info, o.pool_options())?;
                let kind = if info.name == "MAX_POOL_2D" {
                    PoolKind::Max
                } else {
                    PoolKind::Average {
                        count_include_pad: false,
                    }
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                let window = window(&opts, opts.filter);
                self.emit(
                    &info,
                    o,
                    Op::Pool { kind, window },
                    vec![Some(x)],
                    opts.activation,
                )
            }
            "FULLY_CONNECTED" => self.fully_connected(&info, o),
            "ADD" | "SUB" | "MUL" | "DIV" => {
                let (binary, ty) = match info.name {
                    "ADD" => (Binary::Add, options_type::ADD),
                    "SUB" => (Binary::Sub, options_type::SUB),
                    "MUL" => (Binary::Mul, options_type::MUL),
                    _ => (Binary::Div, options_type::DIV),
                };
                let act = self.opt(&info, o.fused_activation(ty))?;
                let (a, b) = (self.input(&info, o, 0)?, self.input(&info, o, 1)?);
                let rank = self.shape(a)?.len().max(self.shape(b)?.len());
                let a = self.operand(&info, a, rank)?;
                let b = self.operand(&info, b, rank)?;
                self.emit(&info, o, Op::Binary(binary), vec![Some(a), Some(b)], act)
            }
            "CONCATENATION" => {
                let act = self.opt(&info, o.fused_activation(options_type::CONCATENATION))?;
                if act != FusedActivation::None {
                    return Err(self.unsupported(
                        &info,
                        "a fused activation on CONCATENATION: TFLite's float kernel ignores it, so which result is meant is not clear; apply the activation as its own operator",
                    ));
                }
                let first = self.input(&info, o, 0)?;
                let rank = self.shape(first)?.len();
                let axis = self.axis(&info, self.opt(&info, o.concat_axis())? as i64, rank)?;
                let inputs = o
                    .inputs
                    .clone()
                    .into_iter()
                    .map(|t| self.runtime(t, index, "input").map(Some))
                    .collect::<Result<Vec<_>>>()?;
                self.emit(&info, o, Op::Concat { axis: axis as i64 }, inputs, act)
            }
            "MEAN" => {
                let x_t = self.input(&info, o, 0)?;
                let rank = self.shape(x_t)?.len();
                let axes = self.required_constant(&info, self.input(&info, o, 1)?, "axes")?;
                let mut ir_axes = axes
                    .to_i64_vec()
                    .into_iter()
                    .map(|a| self.axis(&info, a, rank).map(|a| a as i64))
                    .collect::<Result<Vec<_>>>()?;
                ir_axes.sort_unstable();
                let x = self.runtime(x_t, index, "input")?;
                let axes = self
                    .g
                    .add_constant("mean_axes", Tensor::i64(vec![ir_axes.len()], ir_axes));
                let op = Op::ReduceMean {
                    keepdims: self.opt(&info, o.keep_dims())?,
                    noop_with_empty_axes: false,
                };
                self.emit(
                    &info,
                    o,
                    op,
                    vec![Some(x), Some(axes)],
                    FusedActivation::None,
                )
            }
            "RESHAPE" | "SQUEEZE" => self.reshape(&info, o),
            "PAD" | "PADV2" => self.pad(&info, o),
            "RESIZE_BILINEAR" | "RESIZE_NEAREST_NEIGHBOR" => self.resize(&info, o),
            "SOFTMAX" => {
                let x_t = self.input(&info, o, 0)?;
                let rank = self.shape(x_t)?.len();
                let mut x = self.runtime(x_t, index, "input")?;
                let beta = self.opt(&info, o.softmax_beta())?;
                if beta != 1.0 {
                    let b = self
                        .g
                        .add_constant("softmax_beta", Tensor::f32(vec![], vec![beta]));
                    let scaled = self
                        .g
                        .fresh_name(&format!("{}/beta", self.names[x_t as usize]));
                    let scaled = self.value(scaled);
                    self.node(
                        "softmax_beta",
                        Op::Binary(Binary::Mul),
                        vec![Some(x), Some(b)],
                        vec![scaled],
                    );
                    x = scaled;
                }
                let axis = self.axis(&info, -1, rank)? as i64;
                let op = Op::Softmax {
                    axis,
                    coerce_2d: false,
                };
                self.emit(&info, o, op, vec![Some(x)], FusedActivation::None)
            }
            "LOGISTIC" | "TANH" | "RELU" | "LEAKY_RELU" | "HARD_SWISH" | "QUANTIZE" => {
                let op = match info.name {
                    "LOGISTIC" => Op::Unary(Unary::Sigmoid),
                    "TANH" => Op::Unary(Unary::Tanh),
                    "RELU" => Op::Unary(Unary::Relu),
                    "LEAKY_RELU" => Op::Unary(Unary::LeakyRelu {
                        alpha: self.opt(&info, o.leaky_alpha())?,
                    }),
                    "HARD_SWISH" => Op::Unary(Unary::HardSwish),
                    // the float graph carries real values: a requantization is a copy
                    _ => Op::Identity,
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                self.emit(&info, o, op, vec![Some(x)], FusedActivation::None)
            }
            "RELU6" | "RELU_N1_TO_1" => {
                let act = if info.name == "RELU6" {
                    FusedActivation::Relu6
                } else {
                    FusedActivation::ReluN1To1
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                self.emit(&info, o, Op::Identity, vec![Some(x)], act)
            }
            "DEQUANTIZE" => {
                let x_t = self.input(&info, o, 0)?;
                match self.constant(x_t)? {
                    // float16 or int8 weights: fold now, so filters stay constants
                    Some(c) => {
                        let out_t = *o
                            .outputs
                            .first()
                            .ok_or_else(|| self.bad(&info, "it has no output"))?;
                        self.folded.insert(out_t as usize, c);
                        Ok(())
                    }
                    None => {
                        let x = self.runtime(x_t, index, "input")?;
                        self.emit(&info, o, Op::Identity, vec![Some(x)], FusedActivation::None)
                    }
                }
            }
            _ => Err(self.unsupported(
                &info,
                format!(
                    "nfc imports these TFLite operators: {}",
                    SUPPORTED_OPS.join(", ")
                ),
            )),
        }
    }

    /// An option read, its error as the operator's.
    fn opt<T>(&self, info: &OpInfo, r: std::result::Result<T, String>) -> Result<T> {
        r.map_err(|m| self.bad(info, m))
    }

    /// A rank-`rank` axis of the model (may be negative) as the IR axis.
    fn axis(&self, op: &OpInfo, axis: i64, rank: usize) -> Result<usize> {
        let a = if axis < 0 { axis + rank as i64 } else { axis };
        if a < 0 || a >= rank as i64 {
            return Err(self.bad(op, format!("axis {axis} is out of range for rank {rank}")));
        }
        Ok(if rank == 4 {
            NHWC_AXIS[a as usize]
        } else {
            a as usize
        })
    }

    /// An elementwise operand broadcast against a rank-`rank` result: numpy aligns shapes at the
    /// last axis, which for NHWC is the channel, so a lower-rank operand of a rank-4 result is
    /// first given leading 1s (constants are re-laid out; a runtime one is reshaped when that
    /// keeps its element order).
    fn operand(&mut self, op: &OpInfo, t: i32, rank: usize) -> Result<ValueId> {
        let shape = self.shape(t)?;
        if shape.len() == rank || rank != 4 {
            return self.runtime(t, op.index, "operand");
        }
        let mut full = vec![1; rank - shape.len()];
        full.extend(&shape);
        if let Some(c) = self.constant(t)? {
            let c = ir_constant(&c.reshaped(full));
            return Ok(self.g.add_constant(&self.names[t as usize], c));
        }
        if !layout_free(&full) {
            return Err(self.unsupported(
                op,
                format!("operand '{}' of shape {shape:?} broadcasts over a rank-4 tensor in an order NCHW cannot keep", self.names[t as usize]),
            ));
        }
        let x = self.runtime(t, op.index, "operand")?;
        let target = ir_shape(&full);
        Ok(self.reshape_value(x, &target, &self.names[t as usize].clone()))
    }

    /// A Reshape of `x` to `shape` (IR order) as a new value.
    fn reshape_value(&mut self, x: ValueId, shape: &[usize], hint: &str) -> ValueId {
        let s = self.g.add_constant(
            &format!("{hint}/shape"),
            Tensor::i64(vec![shape.len()], shape.iter().map(|&d| d as i64).collect()),
        );
        let name = self.g.fresh_name(&format!("{hint}/reshaped"));
        let out = self.value(name.clone());
        self.node(
            &name,
            Op::Reshape { allowzero: false },
            vec![Some(x), Some(s)],
            vec![out],
        );
        out
    }

    fn conv(
        &mut self,
        info: &OpInfo,
        o: &Operator,
        opts: &WindowOptions,
        depthwise: bool,
    ) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "filter")?;
        let in_shape = self.shape(x_t)?;
        let (&[_, kh, kw, wc], &[_, _, _, c]) = (w.shape.as_slice(), in_shape.as_slice()) else {
            return Err(self.bad(info, "the filter and the input must be rank 4 (NHWC)"));
        };
        let (weights, group) = if depthwise {
            // [1, kH, kW, C * M] -> [C * M, 1, kH, kW]; output channel c * M + m in both
            let m = wc / c.max(1);
            if c == 0 || wc != c * m || (opts.depth_multiplier != 0 && opts.depth_multiplier != m) {
                return Err(self.bad(info, format!("a depthwise filter of {wc} channels does not fit {c} input channels with depth_multiplier {}", opts.depth_multiplier)));
            }
            let out = vec![wc, 1, kh, kw];
            (crate::interp::transpose(&w, &[3, 0, 1, 2], &out), c)
        } else {
            // OHWI -> OIHW; a filter with fewer input channels than the input is grouped
            if wc == 0 || c % wc != 0 {
                return Err(self.bad(
                    info,
                    format!("a filter of {wc} input channels does not divide the input's {c}"),
                ));
            }
            let o_ch = w.shape[0];
            let out = vec![o_ch, wc, kh, kw];
            (crate::interp::transpose(&w, &[0, 3, 1, 2], &out), c / wc)
        };
        let x = self.runtime(x_t, info.index, "input")?;
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 2)?;
        let op = Op::Conv {
            window: window(opts, [kh, kw]),
            group,
            activation: None,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], opts.activation)
    }

    /// The optional bias input `k` as an IR constant.
    fn bias(&mut self, info: &OpInfo, o: &Operator, k: usize) -> Result<Option<ValueId>> {
        match o.inputs.get(k) {
            Some(&t) if t >= 0 => {
                let b = self.required_constant(info, t, "bias")?;
                Ok(Some(self.g.add_constant(&self.names[t as usize], b)))
            }
            _ => Ok(None),
        }
    }

    fn transpose_conv(&mut self, info: &OpInfo, o: &Operator, opts: &WindowOptions) -> Result<()> {
        // inputs: output_shape, weights [O, kH, kW, I], input, [bias]
        let x_t = self.input(info, o, 2)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "filter")?;
        let out_t = *o
            .outputs
            .first()
            .ok_or_else(|| self.bad(info, "it has no output"))?;
        let in_shape = self.shape(x_t)?;
        let out_shape = self.shape(out_t)?;
        let (&[o_ch, kh, kw, i_ch], &[_, ih, iw, c], &[_, oh, ow, _]) = (
            w.shape.as_slice(),
            in_shape.as_slice(),
            out_shape.as_slice(),
        ) else {
            return Err(self.bad(info, "filter, input and output must be rank 4"));
        };
        if i_ch != c {
            return Err(self.unsupported(info, format!("a filter of {i_ch} input channels on an input of {c} (grouped transposed convolutions)")));
        }
        // TFLite pads as the forward convolution from the output size to the input size would
        let mut pads = [0; 4];
        let mut output_padding = [0; 2];
        for (axis, (i, out, k)) in [(ih, oh, kh), (iw, ow, kw)].into_iter().enumerate() {
            let s = opts.stride[axis];
            let begin = match opts.padding {
                Padding::Valid => 0,
                Padding::Same => {
                    let fwd = out.div_ceil(s);
                    ((fwd.saturating_sub(1)) * s + k).saturating_sub(out) / 2
                }
            };
            let full = (i.max(1) - 1) * s + k;
            let Some(rest) = full.checked_sub(begin) else {
                return Err(self.bad(info, "the padding exceeds the output"));
            };
            if rest >= out {
                pads[axis] = begin;
                pads[axis + 2] = rest - out;
            } else {
                pads[axis] = begin;
                output_padding[axis] = out - rest;
            }
        }
        // [O, kH, kW, I] -> ONNX's [I, O, kH, kW]
        let weights = crate::interp::transpose(&w, &[3, 0, 1, 2], &[i_ch, o_ch, kh, kw]);
        let x = self.runtime(x_t, info.index, "input")?;
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 3)?;
        let mut window = window(opts, [kh, kw]);
        window.auto_pad = AutoPad::NotSet;
        window.pads = pads;
        let op = Op::ConvTranspose {
            window,
            group: 1,
            output_padding,
            output_shape: None,
            activation: None,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], opts.activation)
    }

    fn fully_connected(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let act = o
            .fused_activation(options_type::FULLY_CONNECTED)
            .map_err(|m| self.bad(info, m))?;
        if o.fc_keep_num_dims().map_err(|m| self.bad(info, m))? {
            return Err(self.unsupported(info, "keep_num_dims"));
        }
        let x_t = self.input(info, o, 0)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "weights")?;
        let in_shape = self.shape(x_t)?;
        let &[out_ch, k] = w.shape.as_slice() else {
            return Err(self.bad(info, "the weights are not [outputs, inputs]"));
        };
        let mut x = self.runtime(x_t, info.index, "input")?;
        let mut weights = w;
        match *in_shape.as_slice() {
            [_, kk] if kk == k => {}
            [n, h, wd, c] if n == 1 && h * wd * c == k => {
                // TFLite flattens NHWC; the IR flattens NCHW: permute the weights' columns
                if !layout_free(&in_shape) {
                    let cols = weights.to_f32_vec();
                    let mut perm = vec![0f32; cols.len()];
                    for oc in 0..out_ch {
                        for y in 0..h {
                            for xx in 0..wd {
                                for ch in 0..c {
                                    let nhwc = (y * wd + xx) * c + ch;
                                    let nchw = (ch * h + y) * wd + xx;
                                    perm[oc * k + nchw] = cols[oc * k + nhwc];
                                }
                            }
                        }
                    }
                    weights = Tensor::f32(vec![out_ch, k], perm);
                }
                let name = self
                    .g
                    .fresh_name(&format!("{}/flat", self.names[x_t as usize]));
                let flat = self.value(name.clone());
                self.node(&name, Op::Flatten { axis: 1 }, vec![Some(x)], vec![flat]);
                x = flat;
            }
            _ => {
                return Err(self.unsupported(
                    info,
                    format!("an input of shape {in_shape:?} with weights of {k} inputs (nfc takes [N, {k}] or one [1, H, W, C] image)"),
                ));
            }
        }
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 2)?;
        let op = Op::Gemm {
            alpha: 1.0,
            beta: 1.0,
            trans_a: false,
            trans_b: true,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], act)
    }

    fn reshape(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let out_t = *o
            .outputs
            .first()
            .ok_or_else(|| self.bad(info, "it has no output"))?;
        let (from, to) = (self.shape(x_t)?, self.shape(out_t)?);
        let mut x = self.runtime(x_t, info.index, "input")?;
        let name = self.names[out_t as usize].clone();
        if layout_free(&from) && layout_free(&to) {
            let target = ir_shape(&to);
            let shape = self.g.add_constant(
                &format!("{name}/shape"),
                Tensor::i64(
                    vec![target.len()],
                    target.iter().map(|&d| d as i64).collect(),
                ),
            );
            let op = Op::Reshape { allowzero: false };
            return self.emit(
                info,
                o,
                op,
                vec![Some(x), Some(shape)],
                FusedActivation::None,
            );
        }
        // the element order differs between the layouts: reshape in NHWC between transposes
        if from.len() == 4 {
            let t = self.g.fresh_name(&format!("{name}/nhwc"));
            let t = self.value(t);
            self.node(
                &format!("{name}/to_nhwc"),
                Op::Transpose {
                    perm: vec![0, 2, 3, 1],
                },
                vec![Some(x)],
                vec![t],
            );
            x = t;
        }
        if to.len() == 4 {
            let r = self.reshape_value(x, &to, &name);
            self.emit(
                info,
                o,
                Op::Transpose {
                    perm: vec![0, 3, 1, 2],
                },
                vec![Some(r)],
                FusedActivation::None,
            )
        } else {
            let shape = self.g.add_constant(
                &format!("{name}/shape"),
                Tensor::i64(vec![to.len()], to.iter().map(|&d| d as i64).collect()),
            );
            self.emit(
                info,
                o,
                Op::Reshape { allowzero: false },
                vec![Some(x), Some(shape)],
                FusedActivation::None,
            )
        }
    }

    fn pad(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let rank = self.shape(x_t)?.len();
        let p = self
            .required_constant(info, self.input(info, o, 1)?, "paddings")?
            .to_i64_vec();
        if p.len() != 2 * rank || p.iter().any(|&v| v < 0) {
            return Err(self.bad(
                info,
                format!("paddings {p:?} are not [{rank}, 2] non-negative values"),
            ));
        }
        let mut pads = vec![0i64; 2 * rank];
        for a in 0..rank {
            let ir = if rank == 4 { NHWC_AXIS[a] } else { a };
            pads[ir] = p[2 * a];
            pads[rank + ir] = p[2 * a + 1];
        }
        let x = self.runtime(x_t, info.index, "input")?;
        let pads = self
            .g
            .add_constant("paddings", Tensor::i64(vec![2 * rank], pads));
        let value = match o.inputs.get(2) {
            Some(&t) if t >= 0 => {
                let v = self.required_constant(info, t, "constant value")?;
                Some(self.g.add_constant(
                    "pad_value",
                    Tensor::f32(vec![], vec![v.to_f32_vec().first().copied().unwrap_or(0.0)]),
                ))
            }
            _ => None,
        };
        let op = Op::Pad {
            mode: PadMode::Constant,
        };
        self.emit(
            info,
            o,
            op,
            vec![Some(x), Some(pads), value],
            FusedActivation::None,
        )
    }

    fn resize(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let bilinear = info.name == "RESIZE_BILINEAR";
        let ty = if bilinear {
            options_type::RESIZE_BILINEAR
        } else {
            options_type::RESIZE_NEAREST_NEIGHBOR
        };
        let (align, half) = o.resize_options(ty).map_err(|m| self.bad(info, m))?;
        let x_t = self.input(info, o, 0)?;
        let size = self
            .required_constant(info, self.input(info, o, 1)?, "size")?
            .to_i64_vec();
        let &[n, _, _, c] = self.shape(x_t)?.as_slice() else {
            return Err(self.bad(info, "the input is not rank 4 (NHWC)"));
        };
        let &[h, w] = size.as_slice() else {
            return Err(self.bad(info, format!("size {size:?} is not [height, width]")));
        };
        if align && half {
            return Err(self.bad(info, "align_corners and half_pixel_centers are both set"));
        }
        // TFLite's rules as ONNX coordinate modes (nearest: floor of the mapped coordinate,
        // rounded half up with align_corners or half pixel centres)
        let (coord, nearest) = match (align, half) {
            (true, _) => (CoordMode::AlignCorners, NearestMode::RoundPreferCeil),
            (_, true) if bilinear => (CoordMode::HalfPixel, NearestMode::RoundPreferFloor),
            (_, true) => (CoordMode::HalfPixel, NearestMode::RoundPreferCeil),
            _ if bilinear => (CoordMode::Asymmetric, NearestMode::RoundPreferFloor),
            _ => (CoordMode::Asymmetric, NearestMode::Floor),
        };
        let x = self.runtime(x_t, info.index, "input")?;
        let sizes = self.g.add_constant(
            "resize_sizes",
            Tensor::i64(vec![4], vec![n as i64, c as i64, h, w]),
        );
        let op = Op::Resize {
            mode: if bilinear {
                ResizeMode::Linear
            } else {
                ResizeMode::Nearest
            },
            coord,
            nearest,
        };
        self.emit(
            info,
            o,
            op,
            vec![Some(x), None, None, Some(sizes)],
            FusedActivation::None,
        )
    }
}

/// The IR window of a TFLite convolution or pool (SAME is ONNX's SAME_UPPER).
fn window(o: &WindowOptions, kernel: [usize; 2]) -> Window {
    Window {
        kernel,
        strides: o.stride,
        dilations: o.dilation,
        pads: [0; 4],
        auto_pad: match o.padding {
            Padding::Same => AutoPad::SameUpper,
            Padding::Valid => AutoPad::Valid,
        },
        ceil_mode: false,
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
