//! The subset of TFLite's `schema.fbs` nfc reads, with the schema's field ids (a union field
//! takes two ids: its type, then its value), decoded eagerly into plain structs.
//!
//! The ids are those of TensorFlow 2.18's schema (version 3, file identifier `TFL3`); the schema
//! only ever appends fields, so older files read the same and newer ones add what nfc ignores.

use super::flatbuf::{ReadResult, Table};

/// The FlatBuffers file identifier of a TFLite model (bytes 4 to 8).
pub const FILE_IDENTIFIER: &[u8; 4] = b"TFL3";

/// Element types (`TensorType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TensorType {
    /// 32-bit float
    F32,
    /// 16-bit float (weights of "float16-quantized" models)
    F16,
    /// 32-bit signed integer (biases of int8 models, shapes, axes)
    I32,
    /// 8-bit unsigned integer
    U8,
    /// 64-bit signed integer
    I64,
    /// 16-bit signed integer
    I16,
    /// 8-bit signed integer
    I8,
    /// any other type, by its schema number
    Other(i8),
}

impl TensorType {
    fn from_code(code: i8) -> TensorType {
        match code {
            0 => TensorType::F32,
            1 => TensorType::F16,
            2 => TensorType::I32,
            3 => TensorType::U8,
            4 => TensorType::I64,
            7 => TensorType::I16,
            9 => TensorType::I8,
            other => TensorType::Other(other),
        }
    }

    /// Bytes per element, for the types nfc decodes.
    pub fn size(self) -> Option<usize> {
        match self {
            TensorType::F32 | TensorType::I32 => Some(4),
            TensorType::F16 | TensorType::I16 => Some(2),
            TensorType::U8 | TensorType::I8 => Some(1),
            TensorType::I64 => Some(8),
            TensorType::Other(_) => None,
        }
    }
}

/// A tensor's affine quantization: real = scale * (q - zero_point), per tensor or per slice of
/// `dimension`.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantization {
    /// one scale, or one per slice
    pub scale: Vec<f32>,
    /// one zero point, or one per slice
    pub zero_point: Vec<i64>,
    /// the axis of per-slice parameters
    pub dimension: usize,
}

/// One tensor of a subgraph.
#[derive(Clone, Debug)]
pub struct Tensor {
    /// its name in the model
    pub name: String,
    /// static shape (TFLite order: NHWC for images)
    pub shape: Vec<i32>,
    /// element type
    pub dtype: TensorType,
    /// index of its buffer (0 is the empty buffer: not a constant)
    pub buffer: usize,
    /// quantization parameters, when it has any
    pub quantization: Option<Quantization>,
}

/// One operator application.
#[derive(Clone, Debug)]
pub struct Operator<'a> {
    /// index into the model's operator codes
    pub opcode_index: usize,
    /// tensor indices; -1 is an omitted optional input
    pub inputs: Vec<i32>,
    /// tensor indices
    pub outputs: Vec<i32>,
    /// the `BuiltinOptions` union's type
    pub options_type: u8,
    /// the union's value
    pub options: Option<Table<'a>>,
}

/// A subgraph: tensors, operators in execution order, inputs and outputs.
#[derive(Clone, Debug)]
pub struct SubGraph<'a> {
    /// all tensors
    pub tensors: Vec<Tensor>,
    /// runtime inputs (tensor indices)
    pub inputs: Vec<i32>,
    /// outputs (tensor indices)
    pub outputs: Vec<i32>,
    /// operators in execution order
    pub operators: Vec<Operator<'a>>,
}

/// The name a signature gives one of its tensors.
#[derive(Clone, Debug)]
pub struct TensorMap {
    /// the signature's name for it
    pub name: String,
    /// the tensor
    pub tensor: usize,
}

/// A signature (TensorFlow's serving signature): friendly names of the inputs and outputs.
#[derive(Clone, Debug)]
pub struct Signature {
    /// named inputs
    pub inputs: Vec<TensorMap>,
    /// named outputs
    pub outputs: Vec<TensorMap>,
    /// the subgraph it describes
    pub subgraph: usize,
}

/// A whole model.
#[derive(Clone, Debug)]
pub struct Model<'a> {
    /// schema version
    pub version: u32,
    /// builtin operator code of every operator code entry (custom operators: their name)
    pub opcodes: Vec<OpCode>,
    /// subgraphs; the first is the main one
    pub subgraphs: Vec<SubGraph<'a>>,
    /// constant data of every buffer (empty for non-constants)
    pub buffers: Vec<&'a [u8]>,
    /// signatures, if the converter wrote any
    pub signatures: Vec<Signature>,
}

/// What an operator code names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OpCode {
    /// a builtin operator and its version
    Builtin {
        /// `BuiltinOperator` code
        code: i32,
        /// operator version
        version: i32,
    },
    /// a custom operator, by name
    Custom(String),
}

impl<'a> Model<'a> {
    /// Decodes the parts of a model nfc uses from a whole `.tflite` file.
    pub fn read(file: &'a [u8]) -> ReadResult<Model<'a>> {
        if file.get(4..8) != Some(FILE_IDENTIFIER.as_slice()) {
            return Err("not a TFLite flatbuffer (no TFL3 identifier at byte 4)".into());
        }
        let m = Table::root(file)?;
        let opcodes = m
            .tables(1)?
            .iter()
            .map(|c| {
                let custom = c.string(1)?;
                if !custom.is_empty() {
                    return Ok(OpCode::Custom(custom));
                }
                // code 127 in the old i8 field means "look at the i32 field"
                let old = c.scalar::<i8>(0, 0)? as i32;
                let new = c.scalar::<i32>(3, 0)?;
                Ok(OpCode::Builtin {
                    code: old.max(new),
                    version: c.scalar::<i32>(2, 1)?,
                })
            })
            .collect::<ReadResult<_>>()?;
        let subgraphs = m
            .tables(2)?
            .iter()
            .map(read_subgraph)
            .collect::<ReadResult<_>>()?;
        let buffers = m
            .tables(4)?
            .iter()
            .map(|b| {
                let data = b.bytes(0)?;
                let offset = b.scalar::<u64>(1, 0)?;
                let size = b.scalar::<u64>(2, 0)?;
                // files over 2 GB keep buffers after the flatbuffer, at an offset from the start
                if data.is_empty() && offset > 1 {
                    let (o, s) = (offset as usize, size as usize);
                    return o
                        .checked_add(s)
                        .and_then(|end| file.get(o..end))
                        .ok_or_else(|| {
                            format!("a buffer at offset {o} of {s} bytes lies outside the file")
                        });
                }
                Ok(data)
            })
            .collect::<ReadResult<_>>()?;
        let signatures = m
            .tables(7)?
            .iter()
            .map(|s| {
                let maps = |id| -> ReadResult<Vec<TensorMap>> {
                    s.tables(id)?
                        .iter()
                        .map(|t| {
                            Ok(TensorMap {
                                name: t.string(0)?,
                                tensor: t.scalar::<u32>(1, 0)? as usize,
                            })
                        })
                        .collect()
                };
                Ok(Signature {
                    inputs: maps(0)?,
                    outputs: maps(1)?,
                    subgraph: s.scalar::<u32>(4, 0)? as usize,
                })
            })
            .collect::<ReadResult<_>>()?;
        Ok(Model {
            version: m.scalar::<u32>(0, 0)?,
            opcodes,
            subgraphs,
            buffers,
            signatures,
        })
    }
}

fn read_subgraph<'a>(s: &Table<'a>) -> ReadResult<SubGraph<'a>> {
    let tensors = s
        .tables(0)?
        .iter()
        .map(|t| {
            let quantization = match t.table(4)? {
                Some(q) => {
                    let scale = q.scalars::<f32>(2)?;
                    (!scale.is_empty())
                        .then(|| {
                            Ok::<_, String>(Quantization {
                                scale,
                                zero_point: q.scalars::<i64>(3)?,
                                dimension: q.scalar::<i32>(6, 0)?.max(0) as usize,
                            })
                        })
                        .transpose()?
                }
                None => None,
            };
            Ok(Tensor {
                shape: t.scalars::<i32>(0)?,
                dtype: TensorType::from_code(t.scalar::<i8>(1, 0)?),
                buffer: t.scalar::<u32>(2, 0)? as usize,
                name: t.string(3)?,
                quantization,
            })
        })
        .collect::<ReadResult<_>>()?;
    let operators = s
        .tables(3)?
        .iter()
        .map(|o| {
            Ok(Operator {
                opcode_index: o.scalar::<u32>(0, 0)? as usize,
                inputs: o.scalars::<i32>(1)?,
                outputs: o.scalars::<i32>(2)?,
                options_type: o.scalar::<u8>(3, 0)?,
                options: o.table(4)?,
            })
        })
        .collect::<ReadResult<_>>()?;
    Ok(SubGraph {
        tensors,
        inputs: s.scalars::<i32>(1)?,
        outputs: s.scalars::<i32>(2)?,
        operators,
    })
}

/// `Padding`: how a convolution or pool pads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Padding {
    /// output = ceil(input / stride), the odd pixel of padding at the end
    Same,
    /// no padding
    Valid,
}

/// `ActivationFunctionType`: the activation an operator applies to its output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FusedActivation {
    /// none
    None,
    /// max(x, 0)
    Relu,
    /// clamp to [-1, 1]
    ReluN1To1,
    /// clamp to [0, 6]
    Relu6,
    /// tanh
    Tanh,
    /// any other (SIGN_BIT), by its schema number
    Other(i8),
}

/// The options of CONV_2D, DEPTHWISE_CONV_2D, TRANSPOSE_CONV and the 2-D pools, in one form.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowOptions {
    /// padding rule
    pub padding: Padding,
    /// strides (H, W)
    pub stride: [usize; 2],
    /// dilations (H, W); 1 for pools
    pub dilation: [usize; 2],
    /// pools: window size (H, W)
    pub filter: [usize; 2],
    /// depthwise: output channels per input channel
    pub depth_multiplier: usize,
    /// fused activation
    pub activation: FusedActivation,
}

/// Where a windowed operator's options table keeps its fields (W id, H id for pairs).
struct WindowFieldIds {
    dilation: Option<(usize, usize)>,
    filter: Option<(usize, usize)>,
    depth_multiplier: Option<usize>,
    activation: usize,
}

/// `BuiltinOptions` union type numbers of the options nfc reads.
pub mod options_type {
    /// Conv2DOptions
    pub const CONV_2D: u8 = 1;
    /// DepthwiseConv2DOptions
    pub const DEPTHWISE_CONV_2D: u8 = 2;
    /// Pool2DOptions
    pub const POOL_2D: u8 = 5;
    /// FullyConnectedOptions
    pub const FULLY_CONNECTED: u8 = 8;
    /// SoftmaxOptions
    pub const SOFTMAX: u8 = 9;
    /// ConcatenationOptions
    pub const CONCATENATION: u8 = 10;
    /// AddOptions
    pub const ADD: u8 = 11;
    /// ResizeBilinearOptions
    pub const RESIZE_BILINEAR: u8 = 15;
    /// MulOptions
    pub const MUL: u8 = 21;
    /// ReducerOptions
    pub const REDUCER: u8 = 27;
    /// SubOptions
    pub const SUB: u8 = 28;
    /// DivOptions
    pub const DIV: u8 = 29;
    /// TransposeConvOptions
    pub const TRANSPOSE_CONV: u8 = 49;
    /// ResizeNearestNeighborOptions
    pub const RESIZE_NEAREST_NEIGHBOR: u8 = 74;
    /// LeakyReluOptions
    pub const LEAKY_RELU: u8 = 75;
    /// GeluOptions
    pub const GELU: u8 = 116;
    /// StridedSliceOptions
    pub const STRIDED_SLICE: u8 = 32;
    /// SplitOptions
    pub const SPLIT: u8 = 35;
    /// SplitVOptions
    pub const SPLIT_V: u8 = 79;
}

/// STRIDED_SLICE's options.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StridedSlice {
    /// bit k: axis k starts at its first element (begin\[k\] is ignored)
    pub begin_mask: i32,
    /// bit k: axis k runs to its last element (end\[k\] is ignored)
    pub end_mask: i32,
    /// the ellipsis, new-axis and shrink-axis masks
    pub other_masks: [i32; 3],
    /// end is relative to begin
    pub offset: bool,
}

fn padding(code: i8) -> ReadResult<Padding> {
    match code {
        0 => Ok(Padding::Same),
        1 => Ok(Padding::Valid),
        other => Err(format!("padding {other} is neither SAME (0) nor VALID (1)")),
    }
}

fn activation(code: i8) -> FusedActivation {
    match code {
        0 => FusedActivation::None,
        1 => FusedActivation::Relu,
        2 => FusedActivation::ReluN1To1,
        3 => FusedActivation::Relu6,
        4 => FusedActivation::Tanh,
        other => FusedActivation::Other(other),
    }
}

fn positive(v: i32, what: &str) -> ReadResult<usize> {
    if v >= 1 {
        Ok(v as usize)
    } else {
        Err(format!("{what} is {v}; it must be at least 1"))
    }
}

impl<'a> Operator<'a> {
    /// The options table if it is of union type `ty`; absent options read as all defaults.
    fn options_of(&self, ty: u8) -> ReadResult<Option<Table<'a>>> {
        match self.options {
            Some(_) if self.options_type != ty => Err(format!(
                "its options are of union type {} where {ty} was expected",
                self.options_type
            )),
            t => Ok(t),
        }
    }

    /// A table field read through `f`, or `default` when the options are absent.
    fn option<T>(
        &self,
        ty: u8,
        default: T,
        f: impl FnOnce(&Table<'a>) -> ReadResult<T>,
    ) -> ReadResult<T> {
        match self.options_of(ty)? {
            Some(t) => f(&t),
            None => Ok(default),
        }
    }

    /// The options of a windowed operator: every such table has padding at field 0, stride_w at
    /// 1 and stride_h at 2; `ids` says where the rest are.
    fn window_options(&self, ty: u8, what: &str, ids: WindowFieldIds) -> ReadResult<WindowOptions> {
        let t = self
            .options_of(ty)?
            .ok_or_else(|| format!("{what} has no options"))?;
        // (W id, H id), the default, the schema's (H, W) field names
        let pair = |(w, h): (usize, usize), default: i32, [hn, wn]: [&str; 2]| {
            Ok::<_, String>([
                positive(t.scalar(h, default)?, hn)?,
                positive(t.scalar(w, default)?, wn)?,
            ])
        };
        Ok(WindowOptions {
            padding: padding(t.scalar(0, 0)?)?,
            stride: pair((1, 2), 0, ["stride_h", "stride_w"])?,
            dilation: match ids.dilation {
                Some(f) => pair(f, 1, ["dilation_h_factor", "dilation_w_factor"])?,
                None => [1, 1],
            },
            filter: match ids.filter {
                Some(f) => pair(f, 0, ["filter_height", "filter_width"])?,
                None => [0, 0],
            },
            depth_multiplier: match ids.depth_multiplier {
                Some(f) => t.scalar::<i32>(f, 0)?.max(0) as usize,
                None => 1,
            },
            activation: activation(t.scalar(ids.activation, 0)?),
        })
    }

    /// Options of CONV_2D (`Conv2DOptions`).
    pub fn conv_options(&self) -> ReadResult<WindowOptions> {
        let ids = WindowFieldIds {
            dilation: Some((4, 5)),
            filter: None,
            depth_multiplier: None,
            activation: 3,
        };
        self.window_options(options_type::CONV_2D, "CONV_2D", ids)
    }

    /// Options of DEPTHWISE_CONV_2D (`DepthwiseConv2DOptions`).
    pub fn depthwise_options(&self) -> ReadResult<WindowOptions> {
        let ids = WindowFieldIds {
            dilation: Some((5, 6)),
            filter: None,
            depth_multiplier: Some(3),
            activation: 4,
        };
        self.window_options(options_type::DEPTHWISE_CONV_2D, "DEPTHWISE_CONV_2D", ids)
    }

    /// Options of TRANSPOSE_CONV (`TransposeConvOptions`).
    pub fn transpose_conv_options(&self) -> ReadResult<WindowOptions> {
        let ids = WindowFieldIds {
            dilation: None,
            filter: None,
            depth_multiplier: None,
            activation: 3,
        };
        self.window_options(options_type::TRANSPOSE_CONV, "TRANSPOSE_CONV", ids)
    }

    /// Options of AVERAGE_POOL_2D and MAX_POOL_2D (`Pool2DOptions`).
    pub fn pool_options(&self) -> ReadResult<WindowOptions> {
        let ids = WindowFieldIds {
            dilation: None,
            filter: Some((3, 4)),
            depth_multiplier: None,
            activation: 5,
        };
        self.window_options(options_type::POOL_2D, "the pool", ids)
    }

    /// The fused activation of ADD, SUB, MUL, DIV, CONCATENATION or FULLY_CONNECTED (field 0 of
    /// their options, field 1 for CONCATENATION).
    pub fn fused_activation(&self, ty: u8) -> ReadResult<FusedActivation> {
        let id = if ty == options_type::CONCATENATION {
            1
        } else {
            0
        };
        self.option(ty, FusedActivation::None, |t| {
            Ok(activation(t.scalar(id, 0)?))
        })
    }

    /// CONCATENATION's axis.
    pub fn concat_axis(&self) -> ReadResult<i32> {
        self.option(options_type::CONCATENATION, 0, |t| t.scalar(0, 0))
    }

    /// FULLY_CONNECTED's keep_num_dims.
    pub fn fc_keep_num_dims(&self) -> ReadResult<bool> {
        self.option(options_type::FULLY_CONNECTED, false, |t| t.flag(2))
    }

    /// STRIDED_SLICE's masks (fields 0 to 4: begin, end, ellipsis, new axis, shrink axis) and
    /// offset (field 5); all 0 and false when the options are absent.
    pub fn strided_slice(&self) -> ReadResult<StridedSlice> {
        self.option(options_type::STRIDED_SLICE, StridedSlice::default(), |t| {
            Ok(StridedSlice {
                begin_mask: t.scalar(0, 0)?,
                end_mask: t.scalar(1, 0)?,
                other_masks: [t.scalar(2, 0)?, t.scalar(3, 0)?, t.scalar(4, 0)?],
                offset: t.flag(5)?,
            })
        })
    }

    /// SPLIT's or SPLIT_V's num_splits (options of union type `ty`); `None` when the options
    /// are absent.
    pub fn num_splits(&self, ty: u8) -> ReadResult<Option<i32>> {
        self.option(ty, None, |t| t.scalar(0, 0).map(Some))
    }

    /// MEAN's keep_dims.
    pub fn keep_dims(&self) -> ReadResult<bool> {
        self.option(options_type::REDUCER, false, |t| t.flag(0))
    }

    /// SOFTMAX's beta.
    pub fn softmax_beta(&self) -> ReadResult<f32> {
        self.option(options_type::SOFTMAX, 1.0, |t| t.scalar(0, 1.0))
    }

    /// LEAKY_RELU's alpha.
    pub fn leaky_alpha(&self) -> ReadResult<f32> {
        self.option(options_type::LEAKY_RELU, 0.0, |t| t.scalar(0, 0.0))
    }

    /// GELU's approximate (the tanh form); false when the options are absent.
    pub fn gelu_approximate(&self) -> ReadResult<bool> {
        self.option(options_type::GELU, false, |t| t.flag(0))
    }

    /// align_corners and half_pixel_centers of RESIZE_BILINEAR (fields 2, 3) or
    /// RESIZE_NEAREST_NEIGHBOR (fields 0, 1).
    pub fn resize_options(&self, ty: u8) -> ReadResult<(bool, bool)> {
        let first = if ty == options_type::RESIZE_BILINEAR {
            2
        } else {
            0
        };
        self.option(ty, (false, false), |t| {
            Ok((t.flag(first)?, t.flag(first + 1)?))
        })
    }
}
