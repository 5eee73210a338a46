//! Elementwise Mul and Add (Sub is an Add with a negative factor) of two operands: their
//! canonical operand order, the broadcast form of the second operand, their tile geometry, where
//! the second operand travels, its constant block and the kernel's constants.
//!
//! The operands are put in canonical order once, when the layer is quantized ([`canonical_order`]):
//! the operand with the output's shape first, the broadcast one second. Both integer formulas are
//! symmetric under the swap (`requant(a * b)`, and `a * a_mul + b * b_mul` with the factors
//! swapped along), so the order changes no result, only which operand the kernels stream.

use serde::Serialize;

use super::{dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::numel;
use crate::ir::{Binary, ValueId};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::arith::{AddRescale, Requant};
use crate::quant::qgraph::{QGraph, QLayer, QOp, QTensor, TensorId};
use crate::quant::quantize::NodeCtx;
use crate::target::KernelClass;

/// The two binary operations of the quantized graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum BinaryOp {
    /// `requant(a * b)`
    Mul,
    /// `round_shift(a * a_mul + b * b_mul)` (Sub: a negative `b_mul`)
    Add,
}

/// How the second operand covers the output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum SecondOperand {
    /// an activation of the output's shape, loaded into L1 right after the first operand
    Same,
    /// one value per output channel (`[1, C, 1, 1]`): an activation loaded into the constants
    /// slot, or constants from the weight image
    PerChannel {
        /// the values are constants (in the weight image)
        constant: bool,
    },
    /// one constant for every element, written into the kernel
    Scalar {
        /// its code
        value: i32,
    },
}

/// A binary layer's operation and the form of its second operand.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct BinaryForm {
    /// the operation
    pub op: BinaryOp,
    /// the second operand's form
    pub second: SecondOperand,
}

/// Whether the operands `a`, `b` (shape, and whether it is a constant) of a binary op with
/// output shape `out` must be swapped to be in canonical order: first the operand that is a
/// computed tensor of the output's shape, the one the kernel streams; second the broadcast or
/// constant one.
pub fn canonical_order(a: (&[usize], bool), b: (&[usize], bool), out: &[usize]) -> bool {
    let score = |(shape, constant): (&[usize], bool)| 2 * (shape == out) as u8 + !constant as u8;
    score(b) > score(a)
}

/// The quantized Mul or Add for operand scales `sa`, `sb` (in canonical order) and output scale
/// `so`; `subtract` negates the second operand's factor (for a swapped Sub, the first's).
pub fn quantize(
    op: BinaryOp,
    (sa, sb, so): (f64, f64, f64),
    (sign_a, sign_b): (f64, f64),
    clamp: [i32; 2],
) -> Result<QOp, String> {
    Ok(match op {
        BinaryOp::Mul => QOp::Mul {
            requant: Requant::from_real(sa * sb / so)?,
            clamp,
        },
        BinaryOp::Add => QOp::Add {
            rescale: AddRescale::from_reals(sign_a * sa / so, sign_b * sb / so)?,
            clamp,
        },
    })
}

/// The form of a Mul or Add layer (operands already in canonical order), or why the kernels
/// cannot compute it.
pub fn classify(q: &QGraph, layer: &QLayer) -> Result<BinaryForm, String> {
    let op = match layer.op {
        QOp::Mul { .. } => BinaryOp::Mul,
        QOp::Add { .. } => BinaryOp::Add,
        _ => return Err("is not a binary operation".into()),
    };
    let [a, b] = layer.inputs[..] else {
        return Err("needs two inputs".into());
    };
    let (x, b, y) = (&q.tensors[a], &q.tensors[b], &q.tensors[layer.output]);
    fn operand(t: &QTensor) -> Operand<'_> {
        Operand {
            shape: &t.shape,
            constant: t.data.as_ref().map(|d| d.first().copied().unwrap_or(0)),
        }
    }
    let second = second_operand(operand(x), operand(b), &y.shape)?;
    Ok(BinaryForm { op, second })
}

/// An operand as the broadcast rules see it: its shape, and for a constant its first code (the
/// value of a scalar).
#[derive(Clone, Copy, Debug)]
pub struct Operand<'a> {
    /// the shape
    pub shape: &'a [usize],
    /// Some(first value) for a constant, None for a computed tensor
    pub constant: Option<i32>,
}

/// The form of the second operand `b` of a binary op whose first operand is `x` and whose output
/// has shape `out` (operands in canonical order), or why the kernels cannot read it. The one rule,
/// applied to the quantized graph by [`classify`] and to the float graph before calibration by
/// [`super::precheck`].
pub fn second_operand(x: Operand, b: Operand, out: &[usize]) -> Result<SecondOperand, String> {
    if x.constant.is_some() {
        return Err("supports a computed first operand, not two constants".into());
    }
    if x.shape != out {
        return Err(format!(
            "supports a first operand of the output's shape {out:?} (here {:?} with {:?}); a broadcast in both operands is not supported",
            x.shape, b.shape
        ));
    }
    let c = dims(out)[0];
    Ok(if b.shape == out && b.constant.is_none() {
        SecondOperand::Same
    } else if (b.shape.len() == 4 && b.shape[..2] == [1, c] && b.shape[2..] == [1, 1])
        // a [1, C] tensor (after a fully connected layer) has one element per channel
        || (out.len() == 2 && b.shape == out)
    {
        SecondOperand::PerChannel {
            constant: b.constant.is_some(),
        }
    } else if numel(b.shape) == 1 && b.constant.is_some() {
        SecondOperand::Scalar {
            value: b.constant.unwrap_or(0),
        }
    } else {
        return Err(format!(
            "supports a computed second operand of the output's shape, one value per channel, or a single constant value (here {} {:?} with output {out:?})",
            if b.constant.is_some() {
                "a constant"
            } else {
                "a computed"
            },
            b.shape
        ));
    })
}

/// The second operand's tensor of a binary layer (its inputs are in canonical order).
pub fn second(layer: &QLayer) -> TensorId {
    layer.inputs[1]
}

/// The tiler's view: row for row; a same-shape second operand is tiled alongside the input, a
/// per-channel or scalar one travels with the constants.
pub fn geometry(q: &QGraph, layer: &QLayer, form: BinaryForm) -> Geometry {
    let (x, b, y) = (
        &q.tensors[layer.inputs[0]],
        &q.tensors[second(layer)],
        &q.tensors[layer.output],
    );
    let (in_bytes, params_per_channel) = match form.second {
        SecondOperand::Same => (x.qtype.bytes() + b.qtype.bytes(), 0),
        // a scalar is replicated per channel in the image like a per-channel operand (the
        // kernel only reads it from its constants; the block is a few bytes)
        SecondOperand::PerChannel { .. } | SecondOperand::Scalar { .. } => {
            (x.qtype.bytes(), b.qtype.bytes())
        }
    };
    Geometry {
        class: match layer.op {
            QOp::Mul { .. } => KernelClass::Mul,
            _ => KernelClass::Add,
        },
        input: dims(&x.shape),
        in_bytes,
        output: dims(&y.shape),
        out_bytes: y.qtype.bytes(),
        rows: RowMap::Same,
        channelwise: true,
        weights_per_pair: 0,
        params_per_channel,
        work: (elements(&x.shape) + elements(&b.shape)).max(elements(&y.shape)),
        head: None,
        wide: super::wide(q, layer),
    }
}

/// Appends the constant block of channels `c0..c1`: the second operand's code per channel
/// (a scalar repeated), as int8/uint8 bytes or little-endian int16.
pub fn image_block(side: &QTensor, (c0, c1): (usize, usize), out: &mut Vec<u8>) {
    let data = side.data.as_deref().unwrap_or(&[]);
    for c in c0..c1 {
        let v = data.get(c).or(data.first()).copied().unwrap_or(0);
        match side.qtype.bytes() {
            1 => out.push(v as u8),
            _ => out.extend((v as i16).to_le_bytes()),
        }
    }
}

/// The kernel's constants: the second operand's type and form, the clamp, the factors.
pub fn kernel(k: &mut KernelCtx, q: &QGraph, layer: &QLayer, form: BinaryForm) {
    k.binary.b = (&q.tensors[second(layer)]).into();
    k.binary.side = match form.second {
        SecondOperand::Same => "full",
        SecondOperand::PerChannel { .. } => "channel",
        SecondOperand::Scalar { value } => {
            k.binary.scalar = value;
            "scalar"
        }
    };
    match &layer.op {
        QOp::Add { rescale, clamp } => {
            [k.lo, k.hi] = *clamp;
            k.kind = "add";
            k.binary.a_mul = rescale.a_mul;
            k.binary.b_mul = rescale.b_mul;
            k.binary.add_shift = rescale.shift;
        }
        QOp::Mul { requant, clamp } => {
            k.kind = "mul";
            k.set_requant(requant, *clamp);
        }
        _ => {}
    }
}

/// Why a PRelu reaches the quantizer: the passes rewrite every one whose slope is a constant
/// with one value or one per channel.
pub const PRELU_SLOPE: &str = "nfc compiles PRelu with a constant slope, one value or one per channel; this one's slope is computed or varies along H or W";

/// Quantizes a Mul, Add or Sub node with its operands in canonical order; also whether they were
/// swapped (the layer's inputs are then stored the other way round).
pub fn quantize_node(c: &NodeCtx, b: Binary) -> Result<(QOp, bool)> {
    let (x, y) = (c.input(0)?, c.input(1)?);
    let op = match b {
        Binary::Mul => BinaryOp::Mul,
        Binary::Add | Binary::Sub => BinaryOp::Add,
        Binary::Div => return Err(c.err("nfc cannot quantize Div yet")),
        Binary::PRelu => return Err(c.err(PRELU_SLOPE)),
    };
    let sign = if b == Binary::Sub { -1.0 } else { 1.0 };
    let (sx, sy, so) = (c.scale[x.0], c.scale[y.0], c.out_scale());
    let operand = |v: ValueId| (c.shape(v), c.g.constant(v).is_some());
    let swapped = canonical_order(operand(x), operand(y), c.shape(c.out()));
    let (scales, signs) = if swapped {
        ((sy, sx, so), (sign, 1.0))
    } else {
        ((sx, sy, so), (1.0, sign))
    };
    let q = quantize(op, scales, signs, c.full()).map_err(|m| c.err(m))?;
    Ok((q, swapped))
}
