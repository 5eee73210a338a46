//! Operator families: every rule of a quantized operator class in one place.
//!
//! A layer of the quantized graph is classified once, by [`classify`], into a [`Family`]; the
//! planner (its tile geometry and cost class), the schedule (where a second operand travels), the
//! emitter (its kernel's constants and template branch), the weight image (its constant blocks)
//! and the reports all read that one value, so two parts of the compiler cannot classify the
//! same layer differently. Each family's module holds the rest of its rules:
//!
//! | family | module | kernel template branch |
//! | --- | --- | --- |
//! | pointwise, depthwise, dense convolution | [`conv`] | `conv` |
//! | average and max pooling, global average pool | [`pool`] | `pool`, `gap` |
//! | one code in, one code out: table, clamp, requantize | [`unary`] | `lut`, `clamp`, `requant` |
//! | Mul, Add/Sub with their broadcast form | [`binary`] | `mul`, `add` |
//! | resize | [`resize`] | `resize` |
//! | channel gather (split, slice, shuffle) | [`gather`] | `gather` |
//! | concat, reshape (aliasing, no kernel) | [`alias`] | none |
//!
//! A family that the C kernels do not cover (a grouped convolution, a broadcast the kernels
//! cannot read) is rejected here, with the layer's name, before anything is planned.

pub mod alias;
pub mod binary;
pub mod conv;
pub mod gather;
pub mod pool;
pub mod resize;
pub mod support;
pub mod unary;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::plan::tile::Geometry;
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::target::KernelClass;

/// What a quantized layer is, decided once for every consumer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Family {
    /// a convolution in one of the forms the kernels cover
    Conv(conv::ConvForm),
    /// average or max pooling over a window
    Pool(pool::PoolForm),
    /// the mean over H and W
    GlobalAvgPool,
    /// one input code gives one output code
    Unary(unary::UnaryForm),
    /// Mul or Add of two operands, the second in a broadcast form the kernels read
    Binary(binary::BinaryForm),
    /// spatial resize of an NCHW tensor
    Resize,
    /// output channels copied from any input channels
    Gather,
    /// no kernel: the output shares the input's bytes
    Alias(alias::AliasForm),
}

impl Family {
    /// The module of `ops/` that holds the family's rules (the operator table names it).
    pub fn module(&self) -> &'static str {
        match self {
            Family::Conv(_) => "conv",
            Family::Pool(_) | Family::GlobalAvgPool => "pool",
            Family::Unary(_) => "unary",
            Family::Binary(_) => "binary",
            Family::Resize => "resize",
            Family::Gather => "gather",
            Family::Alias(_) => "alias",
        }
    }
}

/// Why a layer cannot be classified: what the kernels support instead.
pub type Unsupported = String;

/// The family of `layer`, or what the C kernels cannot do about it.
pub fn classify(q: &QGraph, layer: &QLayer) -> Result<Family, Unsupported> {
    let x = &q.tensors[layer.inputs[0]];
    let y = &q.tensors[layer.output];
    if !matches!(layer.op, QOp::Concat { .. } | QOp::Reshape) {
        kernel_shapes(&x.shape, &y.shape)?;
    }
    Ok(match &layer.op {
        QOp::Conv { .. } => Family::Conv(conv::classify(q, layer)?),
        QOp::AvgPool { .. } => Family::Pool(pool::PoolForm::Average),
        QOp::MaxPool { .. } => Family::Pool(pool::PoolForm::Max),
        QOp::GlobalAvgPool { .. } => Family::GlobalAvgPool,
        QOp::Lut { .. } => Family::Unary(unary::UnaryForm::Table),
        QOp::Clamp { .. } => Family::Unary(unary::UnaryForm::Clamp),
        QOp::Requantize { .. } => Family::Unary(unary::UnaryForm::Requantize),
        QOp::Mul { .. } | QOp::Add { .. } => Family::Binary(binary::classify(q, layer)?),
        QOp::Resize { .. } => {
            resize::check(q, layer)?;
            Family::Resize
        }
        QOp::Concat { .. } => {
            if layer.inputs.iter().any(|&i| q.tensors[i].data.is_some()) {
                return Err(
                    "supports concatenating computed tensors and graph inputs, not constants"
                        .into(),
                );
            }
            Family::Alias(alias::AliasForm::Concat)
        }
        QOp::Reshape => Family::Alias(alias::AliasForm::Reshape),
        QOp::GatherChannels { .. } => {
            gather::check(q, layer)?;
            Family::Gather
        }
    })
}

/// Whether float node `n` may read an int16 input: the int32 sums of its kernel hold every
/// int16 code ([`conv::int16_sums_fit`], [`pool::int16_sums_fit`]; the other families
/// compute in 64 bits or sum nothing). One rule for `--int16 auto`, which keeps such an input
/// in 8 bits, and for the quantizer, which refuses one asked for by name.
pub fn int16_input_fits(g: &crate::ir::Graph, n: &crate::ir::Node) -> bool {
    use crate::ir::Op;
    match &n.op {
        Op::Conv { group, .. } | Op::ConvTranspose { group, .. } => {
            let transposed = matches!(n.op, Op::ConvTranspose { .. });
            n.input(1)
                .and_then(|w| g.constant(w))
                .is_some_and(|w| conv::int16_sums_fit(w, *group, transposed))
        }
        Op::Pool { .. } | Op::GlobalAvgPool { .. } => n
            .input(0)
            .is_some_and(|x| pool::int16_sums_fit(&n.op, &g.value(x).shape)),
        _ => true,
    }
}

/// The family of every layer, in layer order; the first layer the kernels cannot compute is an
/// error naming it.
pub fn classify_all(q: &QGraph) -> Result<Vec<Family>> {
    q.layers
        .iter()
        .map(|l| {
            classify(q, l).map_err(|msg| Error::Codegen {
                file: q.source.clone(),
                layer: l.name.clone(),
                op: l.op.name().to_string(),
                msg,
            })
        })
        .collect()
}

/// The tiler's view of a layer of family `f`; None for aliasing layers.
pub fn geometry(q: &QGraph, layer: &QLayer, f: &Family) -> Option<Geometry> {
    match f {
        Family::Conv(form) => Some(conv::geometry(q, layer, *form)),
        Family::Pool(_) | Family::GlobalAvgPool => Some(pool::geometry(q, layer)),
        Family::Unary(_) => Some(unary::geometry(q, layer)),
        Family::Binary(form) => Some(binary::geometry(q, layer, *form)),
        Family::Resize => Some(resize::geometry(q, layer)),
        Family::Gather => Some(gather::geometry(q, layer)),
        Family::Alias(_) => None,
    }
}

/// (channels, height, width) of a tensor as the kernels address it: `[1, C, H, W]`, or `[1, C]`
/// as C x 1 x 1; None for any other shape.
pub fn kernel_chw(shape: &[usize]) -> Option<[usize; 3]> {
    match *shape {
        [1, c, h, w] => Some([c, h, w]),
        [1, c] => Some([c, 1, 1]),
        _ => None,
    }
}

/// Whether a kernel can stream input `x` into output `y`: both batch 1, NCHW or `[1, C]`.
fn kernel_shapes(x: &[usize], y: &[usize]) -> Result<(), String> {
    if kernel_chw(x).is_none() || kernel_chw(y).is_none() {
        Err("supports batch 1 with NCHW (or [1, C]) tensors only".into())
    } else {
        Ok(())
    }
}

/// (channels, height, width) of a kernel operand; every layer that [`classify`] accepts has
/// kernel shapes, so this is only called on those.
pub(crate) fn dims(shape: &[usize]) -> [usize; 3] {
    kernel_chw(shape).unwrap_or([0, 0, 0])
}

/// The tensors whose 16-bit codes put a layer's kernel at the cost model's int16 rate: its
/// operands, and its output unless it is a convolution (whose MAC loop reads only its input's
/// codes; the output's type changes the clamp and the store). The geometry
/// (`Geometry::wide`) and the mixed-precision prices both read this one rule.
pub fn widening_tensors(layer: &QLayer) -> Vec<crate::quant::qgraph::TensorId> {
    let conv = matches!(layer.op, QOp::Conv { .. });
    let mut t = layer.inputs.clone();
    if !conv {
        t.push(layer.output);
    }
    t
}

/// Whether `layer`'s kernel runs at the cost model's int16 rate (`Geometry::wide`): one of its
/// [`widening_tensors`] has 16-bit codes.
pub(crate) fn wide(q: &QGraph, layer: &QLayer) -> bool {
    widening_tensors(layer)
        .iter()
        .any(|&t| q.tensors[t].qtype.bytes() == 2)
}

/// Elements of a shape, as the cost model counts work.
pub(crate) fn elements(shape: &[usize]) -> u64 {
    shape.iter().product::<usize>() as u64
}

/// The geometry of a kernel that maps each input channel to the same output channel (pooling,
/// elementwise, resize) of cost class `class`, with `rows` input rows per output rows.
pub(crate) fn channelwise(
    q: &QGraph,
    layer: &QLayer,
    (class, rows): (KernelClass, crate::plan::tile::RowMap),
    params_per_channel: usize,
    work: u64,
) -> Geometry {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    Geometry {
        class,
        input: dims(&x.shape),
        in_bytes: x.qtype.bytes(),
        output: dims(&y.shape),
        out_bytes: y.qtype.bytes(),
        rows,
        channelwise: true,
        weights_per_pair: 0,
        params_per_channel,
        work,
        head: None,
        wide: wide(q, layer),
    }
}

/// Where the schedule takes a layer's second activation operand from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SecondInput {
    /// none: the layer reads one activation (its constants, if any, come from the weight image)
    None,
    /// an activation tiled like the input and loaded right after it (a same-shape operand)
    WithInput(crate::quant::qgraph::TensorId),
    /// an activation with one value per channel, loaded into the constants slot
    InConstSlot(crate::quant::qgraph::TensorId),
}

/// The second activation operand of a layer of family `f` and how it travels.
pub fn second_input(layer: &QLayer, f: &Family) -> SecondInput {
    match f {
        Family::Binary(b) => match b.second {
            binary::SecondOperand::Same => SecondInput::WithInput(binary::second(layer)),
            binary::SecondOperand::PerChannel { constant: false } => {
                SecondInput::InConstSlot(binary::second(layer))
            }
            _ => SecondInput::None,
        },
        _ => SecondInput::None,
    }
}

/// Every node of the float graph that the GAP8 back end cannot compile, with what it supports
/// instead, as "node 'NAME' (OP): WHAT" lines, in node order. It applies the families' own rules
/// (`quant::quantize::quantizable`, `conv::form`, `binary::second_operand`, the kernels' tensor
/// shapes) to the float graph, so `nfc compile` can list them all before calibrating.
pub fn precheck(g: &crate::ir::Graph) -> Vec<String> {
    use crate::ir::Op;
    let mut problems = Vec::new();
    for n in &g.nodes {
        let say = |msg: String| format!("node '{}' ({}): {msg}", n.name, n.op.name());
        let problem = (|| -> Result<(), String> {
            crate::quant::quantize::quantizable(&n.op)?;
            let shape = |i: usize| n.input(i).map(|v| &g.value(v).shape[..]);
            let out = &g.value(n.outputs[0]).shape[..];
            let x = shape(0).ok_or("input 0 is missing")?;
            // (a binary op's kernel operand is the one of the output's shape, whichever input)
            let first = if matches!(n.op, Op::Binary(_)) {
                out
            } else {
                x
            };
            if !matches!(n.op, Op::Concat { .. } | Op::Reshape { .. }) {
                kernel_shapes(first, out)?;
            }
            match &n.op {
                Op::Conv { window, group, .. } => {
                    let w = n.input(1).and_then(|v| g.constant(v));
                    let ws: [usize; 4] = w
                        .and_then(|w| w.shape.clone().try_into().ok())
                        .ok_or("needs constant 4-D weights")?;
                    conv::form(window, *group, ws, dims(x)[0], false).map(|_| ())
                }
                Op::ConvTranspose { window, group, .. } => {
                    let w = n.input(1).and_then(|v| g.constant(v));
                    let [ci, mg, kh, kw]: [usize; 4] = w
                        .and_then(|w| w.shape.clone().try_into().ok())
                        .ok_or("needs constant 4-D weights")?;
                    let oihw = [mg * group, ci / (*group).max(1), kh, kw];
                    conv::form(window, *group, oihw, dims(x)[0], true).map(|_| ())
                }
                Op::Binary(_) => {
                    let operand = |i: usize| -> Result<binary::Operand<'_>, String> {
                        let v = n.input(i).ok_or(format!("input {i} is missing"))?;
                        Ok(binary::Operand {
                            shape: &g.value(v).shape,
                            constant: g.constant(v).map(|_| 0),
                        })
                    };
                    let (a, b) = (operand(0)?, operand(1)?);
                    let swap = binary::canonical_order(
                        (a.shape, a.constant.is_some()),
                        (b.shape, b.constant.is_some()),
                        out,
                    );
                    let (a, b) = if swap { (b, a) } else { (a, b) };
                    binary::second_operand(a, b, out).map(|_| ())
                }
                Op::Concat { .. } => {
                    let constant = n.inputs.iter().flatten().any(|&v| g.constant(v).is_some());
                    if constant {
                        Err("supports concatenating computed tensors and graph inputs, not constants".into())
                    } else {
                        Ok(())
                    }
                }
                Op::Resize { .. } if x.len() != 4 || x[..2] != out[..2] => {
                    Err("supports spatial resizing of NCHW tensors only".into())
                }
                _ => Ok(()),
            }
        })();
        if let Err(msg) = problem {
            problems.push(say(msg));
        }
    }
    problems
}
