//! Channel gathers: output channel `c` is input channel `indices[c]`, codes copied unchanged
//! (a channel split, slice or shuffle, in the canonical form `passes` gives them). Each tile
//! holds every input channel of its rows, so any order can be gathered; the channel indices
//! travel with the tile as its constants.

use super::{dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::target::KernelClass;

/// Bytes of one output channel's constant: its input channel, uint16 little-endian.
pub const INDEX_BYTES: usize = 2;

/// Whether the kernel can gather `layer`'s channels, or why not.
pub fn check(q: &QGraph, layer: &QLayer) -> Result<(), String> {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    if x.qtype != y.qtype {
        return Err("copies codes: its input and output need the same type".into());
    }
    if dims(&x.shape)[0] > u16::MAX as usize {
        return Err("supports at most 65535 input channels".into());
    }
    Ok(())
}

/// The tiler's view: rows for rows; every input channel in each tile (the kernel reads any of
/// them), the indices as per-channel constants.
pub fn geometry(q: &QGraph, layer: &QLayer) -> Geometry {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    Geometry {
        class: KernelClass::Copy,
        input: dims(&x.shape),
        in_bytes: x.qtype.bytes(),
        output: dims(&y.shape),
        out_bytes: y.qtype.bytes(),
        rows: RowMap::Same,
        channelwise: false,
        weights_per_pair: 0,
        params_per_channel: INDEX_BYTES,
        work: elements(&y.shape),
        head: None,
        wide: super::wide(q, layer),
    }
}

/// Appends the indices of output channels `c0..c1` to the weight image.
pub fn image_block(op: &QOp, (c0, c1): (usize, usize), out: &mut Vec<u8>) {
    if let QOp::GatherChannels { indices } = op {
        out.extend(
            indices[c0..c1]
                .iter()
                .flat_map(|&i| (i as u16).to_le_bytes()),
        );
    }
}

/// The kernel's constants: none beyond the kind (the indices are in the image).
pub fn kernel(k: &mut KernelCtx) {
    k.kind = "gather";
}
