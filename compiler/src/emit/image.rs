//! The weight image (`<name>_L3_Flash_Const.dat`): every constant block of the schedule, in
//! image order, little-endian. Each family writes its own blocks: a convolution's weights and
//! per-channel constants (`ops::conv::image_block`), a Mul/Add's per-channel second operand
//! (`ops::binary::image_block`), a channel gather's indices (`ops::gather::image_block`).

use crate::error::{Error, Result};
use crate::ops::Family;
use crate::plan::schedule::Schedule;
use crate::quant::qgraph::QGraph;

/// The image bytes; an error if a block does not come out at the size the schedule gave it.
pub fn image(q: &QGraph, s: &Schedule, families: &[Family], file: &str) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(s.flash_bytes);
    for b in &s.blocks {
        let l = &q.layers[b.layer];
        let start = out.len();
        match families[b.layer] {
            Family::Conv(form) => {
                crate::ops::conv::image_block(&l.op, form, b.channels, b.in_channels, &mut out)
            }
            Family::Binary(_) => crate::ops::binary::image_block(
                &q.tensors[crate::ops::binary::second(l)],
                b.channels,
                &mut out,
            ),
            Family::Gather => crate::ops::gather::image_block(&l.op, b.channels, &mut out),
            _ => {}
        }
        if out.len() - start != b.bytes || start != b.offset {
            return Err(Error::Codegen {
                file: file.to_string(),
                layer: l.name.clone(),
                op: l.op.name().to_string(),
                msg: format!(
                    "made a constant block of {} bytes at {start} where the schedule has {} bytes at {} (internal error, please report)",
                    out.len() - start,
                    b.bytes,
                    b.offset
                ),
            });
        }
    }
    Ok(out)
}
