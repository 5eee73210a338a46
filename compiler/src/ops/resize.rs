//! Spatial resize of NCHW tensors in fixed point: per output row and column, two source taps
//! and the weight of the second (`quant::interp::resize_taps`, shared with the interpreter).

use super::{channelwise, dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::{CoordMode, NearestMode, ResizeMode, Tensor};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::interp::resize_taps;
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::quant::quantize::NodeCtx;
use crate::target::KernelClass;

/// Whether the kernels can resize this layer: H and W only, of a 4-D tensor.
pub fn check(q: &QGraph, layer: &QLayer) -> Result<(), String> {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    match &layer.op {
        QOp::Resize { scales, .. }
            if scales.len() == 4 && dims(&x.shape)[0] == dims(&y.shape)[0] =>
        {
            Ok(())
        }
        _ => Err("supports spatial resizing of NCHW tensors only".into()),
    }
}

/// The tiler's view: an output row reads the rows around its source row.
pub fn geometry(q: &QGraph, layer: &QLayer) -> Geometry {
    let QOp::Resize { scales, .. } = &layer.op else {
        unreachable!("classified as a resize");
    };
    let work = elements(&q.tensors[layer.output].shape);
    let factor = scales[2].round().max(1.0) as usize;
    channelwise(
        q,
        layer,
        (KernelClass::Resize, RowMap::Upsample { factor }),
        0,
        work,
    )
}

/// The kernel's constants: the taps of every output row and column.
pub fn kernel(k: &mut KernelCtx, q: &QGraph, layer: &QLayer) {
    let QOp::Resize {
        mode,
        coord,
        nearest,
        scales,
    } = &layer.op
    else {
        return;
    };
    let [_, h, w] = dims(&q.tensors[layer.inputs[0]].shape);
    let [_, oh, ow] = dims(&q.tensors[layer.output].shape);
    let taps = |s: f32, n_in: usize, n_out: usize| -> Vec<[i64; 3]> {
        resize_taps(*mode, *coord, *nearest, s, n_in, n_out)
            .into_iter()
            .map(|(a, b, w)| [a as i64, b as i64, w as i64])
            .collect()
    };
    k.kind = "resize";
    k.resize.taps_y = taps(scales[2], h, oh);
    k.resize.taps_x = taps(scales[3], w, ow);
}

/// Quantizes a Resize of H and W (same scale in and out): its per-axis scale factors.
pub fn quantize(
    c: &NodeCtx,
    mode: ResizeMode,
    coord: CoordMode,
    nearest: NearestMode,
) -> Result<QOp> {
    let xs = c.shape(c.input(0)?);
    let os = c.shape(c.out());
    if xs[..xs.len() - 2] != os[..os.len() - 2] || xs.len() != 4 {
        return Err(c.err("only Resize of H and W of a 4-D tensor can be quantized"));
    }
    let scales: Vec<f32> = (0..4).map(|a| os[a] as f32 / xs[a] as f32).collect();
    let given = c
        .constant(2)
        .map(Tensor::to_f32_vec)
        .filter(|s| s.len() == 4)
        .unwrap_or(scales);
    Ok(QOp::Resize {
        mode,
        coord,
        nearest,
        scales: given,
    })
}
