//! One input code gives one output code: activation tables (Sigmoid, Tanh, ...), clamps
//! (standalone Relu/Clip) and requantizing copies.

use serde::Serialize;

use super::{channelwise, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::{Op, Unary};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::qgraph::QType;
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::quant::quantize::NodeCtx;
use crate::target::KernelClass;

/// Which elementwise function of one code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum UnaryForm {
    /// a table from every input code to its output code
    Table,
    /// a clamp of the codes (the scale is unchanged)
    Clamp,
    /// a copy at another scale
    Requantize,
}

/// The tiler's view: row for row, nothing besides the input.
pub fn geometry(q: &QGraph, layer: &QLayer) -> Geometry {
    let work = elements(&q.tensors[layer.inputs[0]].shape);
    channelwise(q, layer, (KernelClass::Elementwise, RowMap::Same), 0, work)
}

/// The kernel's constants: the table, the clamp, or the factor.
pub fn kernel(k: &mut KernelCtx, op: &QOp) {
    match op {
        QOp::Lut { table, .. } => {
            k.kind = "lut";
            k.lut.table = table.clone();
        }
        QOp::Clamp { clamp } => {
            k.kind = "clamp";
            [k.lo, k.hi] = *clamp;
        }
        QOp::Requantize { requant, clamp } => {
            k.kind = "requant";
            k.set_requant(requant, *clamp);
        }
        _ => {}
    }
}

/// Whether the float operator `op` becomes a table (`QOp::Lut`) here: every activation but a
/// standalone Relu (and Clip, a clamp of the codes).
pub fn is_table(op: &Op) -> bool {
    matches!(op, Op::Unary(u) if *u != Unary::Relu)
}

/// Quantizes a one-input elementwise node: a standalone Relu or Clip as a clamp of the codes (its
/// input and output share the scale), any other activation as a table from every input code to
/// its output code (8-bit inputs only; either side may have a zero point).
pub fn quantize(c: &NodeCtx) -> Result<QOp> {
    let x = c.input(0)?;
    let (si, so, full) = (c.scale[x.0], c.out_scale(), c.full());
    Ok(match &c.n.op {
        Op::Unary(Unary::Relu) => QOp::Clamp {
            clamp: [0, full[1]],
        },
        Op::Clip => {
            let bound = |i: usize, d: f32| {
                c.constant(i)
                    .and_then(|t| t.to_f32_vec().first().copied())
                    .unwrap_or(d)
            };
            let lo = (bound(1, f32::MIN) as f64 / so).round().max(full[0] as f64) as i32;
            let hi = (bound(2, f32::MAX) as f64 / so).round().min(full[1] as f64) as i32;
            QOp::Clamp {
                clamp: [lo, hi.max(lo)],
            }
        }
        Op::Unary(u) => {
            let qi = c.qtype[x.0];
            if qi == QType::I16 {
                return Err(c.err(
                    "a table-driven activation needs an 8-bit input; remove its input from --int16",
                ));
            }
            let (zi, zo) = (c.zp(x) as f64, c.zp(c.out()) as f64);
            let table = (qi.min()..=qi.max())
                .map(|code| {
                    let y = crate::interp::unary_f32(u, ((code as f64 - zi) * si) as f32) as f64;
                    ((y / so).round() + zo).clamp(full[0] as f64, full[1] as f64) as i32
                })
                .collect();
            QOp::Lut {
                op: c.n.op.name().to_string(),
                table,
            }
        }
        other => return Err(c.err(format!("{} is not an elementwise function", other.name()))),
    })
}
