//! Pooling: average (with per-position divisors at the borders) and max over a window, and the
//! global average pool over H and W.

use serde::Serialize;

use super::{channelwise, dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::{Op, PoolKind};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::quant::quantize::NodeCtx;
use crate::target::KernelClass;

/// Which window pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum PoolForm {
    /// the mean of the valid (or, with count_include_pad, all) taps
    Average,
    /// the largest code
    Max,
}

/// The tiler's view: a window over rows (the whole height for the global pool).
pub fn geometry(q: &QGraph, layer: &QLayer) -> Geometry {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    match &layer.op {
        QOp::AvgPool { window, .. } | QOp::MaxPool { window } => channelwise(
            q,
            layer,
            (
                KernelClass::Pool,
                RowMap::Window {
                    extent: window.dilations[0] * (window.kernel[0] - 1) + 1,
                    stride: window.strides[0],
                },
            ),
            0,
            elements(&x.shape).max(elements(&y.shape)),
        ),
        _ => channelwise(
            q,
            layer,
            (
                KernelClass::GlobalPool,
                RowMap::Window {
                    extent: dims(&x.shape)[1],
                    stride: 1,
                },
            ),
            0,
            elements(&x.shape),
        ),
    }
}

/// The kernel's constants: the window, the divisor tables or the max flag, the global pool's
/// factor.
pub fn kernel(k: &mut KernelCtx, op: &QOp) {
    match op {
        QOp::AvgPool {
            window,
            count_include_pad,
            requant,
        } => {
            k.set_window(window, window.kernel[0], window.kernel[1]);
            k.kind = "pool";
            k.pool.count_include_pad = *count_include_pad;
            k.rescale.mult = requant.iter().map(|r| r.multiplier).collect();
            k.rescale.shift = requant.iter().map(|r| r.shift).collect();
        }
        QOp::MaxPool { window } => {
            k.set_window(window, window.kernel[0], window.kernel[1]);
            k.kind = "pool";
            k.pool.max = true;
        }
        QOp::GlobalAvgPool { requant, clamp } => {
            k.kind = "gap";
            k.set_requant(requant, *clamp);
        }
        _ => {}
    }
}

/// Whether an average pool's int32 sums hold every int16 input: its window's (or, for the
/// global pool, the image's) taps times the largest int16 code below 2^31. `x` is the input's
/// NCHW shape.
pub fn int16_sums_fit(op: &Op, x: &[usize]) -> bool {
    let taps = match op {
        Op::Pool {
            kind: PoolKind::Average { .. },
            window,
        } => window.kernel[0] * window.kernel[1],
        Op::GlobalAvgPool { .. } => x[2..].iter().product(),
        _ => 1,
    };
    (taps as u64) << 15 < 1 << 31
}

/// Quantizes a pool: an average pool's requantization per tap count (the border divisors), a
/// max pool as it is (input and output share the scale), the global pool's `s_in / (H W s_out)`.
pub fn quantize(c: &NodeCtx) -> Result<QOp> {
    let x = c.input(0)?;
    let (si, so) = (c.scale[x.0], c.out_scale());
    Ok(match &c.n.op {
        Op::Pool {
            kind: PoolKind::Average { count_include_pad },
            window,
        } => {
            let taps = window.kernel[0] * window.kernel[1];
            let requant = (1..=taps)
                .map(|n| c.requant(si / (n as f64 * so)))
                .collect::<Result<Vec<_>>>()?;
            QOp::AvgPool {
                window: window.clone(),
                count_include_pad: *count_include_pad,
                requant,
            }
        }
        Op::Pool {
            kind: PoolKind::Max,
            window,
        } => QOp::MaxPool {
            window: window.clone(),
        },
        _ => {
            let s = c.shape(x);
            QOp::GlobalAvgPool {
                requant: c.requant(si / ((s[2] * s[3]) as f64 * so))?,
                clamp: c.full(),
            }
        }
    })
}
