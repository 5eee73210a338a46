//! The weight image (`<name>_L3_Flash_Const.dat`): every constant block of the schedule, in
//! image order, little-endian. A convolution block holds the int8 weights of its output channels
//! over its input channels (`[channel][input channel][kh][kw]`), then the channels' int32 biases,
//! int32 multipliers and uint8 shifts; a Mul/Add block holds the second operand's codes per channel.

use crate::error::{Error, Result};
use crate::plan::schedule::Schedule;
use crate::quant::qgraph::{QGraph, QOp};

/// The image bytes; an error if a block does not come out at the size the schedule gave it.
pub fn image(q: &QGraph, s: &Schedule, file: &str) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(s.flash_bytes);
    for b in &s.blocks {
        let l = &q.layers[b.layer];
        let start = out.len();
        let (c0, c1) = b.channels;
        match &l.op {
            QOp::Conv {
                weights,
                weight_shape,
                bias,
                requant,
                group,
                ..
            } => {
                let [_, cg, kh, kw] = *weight_shape;
                let kk = kh * kw;
                for m in c0..c1 {
                    // a depthwise channel has its one input channel; a dense one the block's range
                    let (k0, k1) = if *group > 1 { (0, 1) } else { b.in_channels };
                    for ci in k0..k1 {
                        let at = (m * cg + ci) * kk;
                        out.extend(weights[at..at + kk].iter().map(|&v| v as u8));
                    }
                }
                out.extend(bias[c0..c1].iter().flat_map(|v| v.to_le_bytes()));
                out.extend(
                    requant[c0..c1]
                        .iter()
                        .flat_map(|r| r.multiplier.to_le_bytes()),
                );
                out.extend(requant[c0..c1].iter().map(|r| r.shift as u8));
            }
            QOp::Mul { .. } | QOp::Add { .. } => {
                let side = &q.tensors[l.inputs[1]];
                let data = side.data.as_deref().unwrap_or(&[]);
                for c in c0..c1 {
                    let v = data.get(c).or(data.first()).copied().unwrap_or(0);
                    match side.qtype.bytes() {
                        1 => out.push(v as u8),
                        _ => out.extend((v as i16).to_le_bytes()),
                    }
                }
            }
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
