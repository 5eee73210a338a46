//! Pre-quantized ONNX (QDQ), the last step of import: a QuantizeLinear -> DequantizeLinear pair
//! on an activation is the model's own quantization of that tensor: its scale and zero point
//! become the tensor's range (`Graph::ranges`), which quantization takes as the calibration.
//! (Pairs on constants, the weights, were folded into f32 by shape inference.) The graph import
//! returns is the model's dequantized float graph: the float reference nfc's integer output is
//! measured against.
//!
//! In the float graph the pair is the tensor clamped to that range, less the rounding. The clamp
//! matters at zero: quantizers drop a Relu after a Conv and let the pair's range, which starts at
//! 0, do its work (onnxruntime does). So a pair after a convolution becomes a Clip to its range
//! (which the convolution takes as its activation, at no cost); elsewhere a pair whose range
//! starts at or above 0 becomes a Relu where the tensor can be negative, and every other pair the
//! tensor itself (clamping at the range's ends is the saturation quantization does anyway).

use crate::error::{Error, Result};
use crate::ir::sign::non_negative;
use crate::ir::{Graph, Op, Tensor, Unary};

/// Turns every runtime QuantizeLinear -> DequantizeLinear pair into a Relu (range from 0, a
/// tensor that can be negative) or an Identity of the quantized tensor, recording its range;
/// returns how many pairs it removed.
pub fn fake_quant_pairs(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    // graph inputs may be negative; constants count by their data
    let mut nonneg = crate::ir::sign::non_negative_constants(g);
    for i in 0..g.nodes.len() {
        let nn = non_negative(g, &g.nodes[i], &nonneg);
        for &o in &g.nodes[i].outputs {
            nonneg[o.0] = nn;
        }
        if !matches!(g.nodes[i].op, Op::DequantizeLinear { .. }) {
            continue;
        }
        let Some(p) = g.nodes[i].input(0).and_then(|v| g.producer(v)) else {
            continue;
        };
        let (Op::QuantizeLinear { lo, hi, .. }, Some(x)) = (&g.nodes[p].op, g.nodes[p].input(0))
        else {
            continue;
        };
        let (lo, codes) = (*lo as f32, (*hi - *lo + 1) as u32);
        let param = |k: usize| {
            g.nodes[p]
                .input(k)
                .and_then(|v| g.constant(v))
                .map(|t| t.to_f32_vec())
        };
        let scale = param(1).unwrap_or_default();
        let zero = param(2).unwrap_or_else(|| vec![0.0]);
        let [s] = scale[..] else {
            return Err(Error::Node {
                file: g.source.clone(),
                node: g.nodes[p].name.clone(),
                op: "QuantizeLinear".into(),
                msg: format!(
                    "an activation quantized with {} scales (per channel); nfc takes per-tensor activation ranges",
                    scale.len()
                ),
            });
        };
        let z = zero.first().copied().unwrap_or(0.0);
        let range = crate::ir::ModelRange::of_codes(s, z, lo, codes);
        let y = g.nodes[i].outputs[0];
        for v in [x, y] {
            let name = g.value(v).name.clone();
            g.ranges.entry(name).or_insert(range);
        }
        let after_conv = g
            .producer(x)
            .is_some_and(|p| matches!(g.nodes[p].op, Op::Conv { .. } | Op::ConvTranspose { .. }));
        let clamps = range.min >= 0.0 && !nonneg[x.0];
        if after_conv {
            // the whole clamp: it folds into the convolution as its activation, for free
            let name = g.nodes[i].name.clone();
            let lo = g.add_constant(&format!("{name}_min"), Tensor::f32(vec![], vec![range.min]));
            let hi = g.add_constant(&format!("{name}_max"), Tensor::f32(vec![], vec![range.max]));
            nonneg.extend([false, false]);
            g.nodes[i].op = Op::Clip;
            g.nodes[i].inputs = vec![Some(x), Some(lo), Some(hi)];
        } else {
            g.nodes[i].op = if clamps {
                Op::Unary(Unary::Relu)
            } else {
                Op::Identity
            };
            g.nodes[i].inputs = vec![Some(x)];
        }
        nonneg[y.0] = range.min >= 0.0 || nonneg[x.0];
        count += 1;
    }
    // the QuantizeLinear nodes nothing reads now, so the tensors they read have their one
    // consumer again (the later passes fuse only sole consumers)
    let read: std::collections::HashSet<usize> = g
        .nodes
        .iter()
        .flat_map(|n| n.inputs.iter().flatten().map(|v| v.0))
        .chain(g.outputs.iter().map(|v| v.0))
        .collect();
    g.nodes.retain(|n| {
        !matches!(n.op, Op::QuantizeLinear { .. }) || n.outputs.iter().any(|o| read.contains(&o.0))
    });
    Ok(count)
}
