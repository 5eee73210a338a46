//! One input code gives one output code: activation tables (Sigmoid, Tanh, ...), clamps
//! (standalone Relu/Clip) and requantizing copies.

use serde::Serialize;

use super::{channelwise, elements};
use crate::emit::kernel::KernelCtx;
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::qgraph::{QGraph, QLayer, QOp};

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
    channelwise(q, layer, RowMap::Same, 0, work)
}

/// The kernel's constants: the table, the clamp, or the factor.
pub fn kernel(k: &mut KernelCtx, op: &QOp) {
    match op {
        QOp::Lut { table, .. } => {
            k.kind = "lut";
            k.table = table.clone();
        }
        QOp::Clamp { clamp } => {
            k.kind = "clamp";
            [k.lo, k.hi] = *clamp;
        }
        QOp::Requantize { requant, clamp } => {
            k.kind = "requant";
            k.mult = vec![requant.multiplier];
            k.shift = vec![requant.shift];
            [k.lo, k.hi] = *clamp;
        }
        _ => {}
    }
}
