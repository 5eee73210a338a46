//! Graph rewrites that turn an imported graph into nfc's canonical form.
//!
//! `infer` runs inside import (it is what makes shapes static). `canonicalize` then applies the
//! rewrites in a fixed order; each one keeps the float interpreter's output unchanged (up to f32
//! rounding where weights are refolded), which the tests check on every pass.

mod activations;
mod channels;
mod dense;
mod fuse;
mod groups;
pub mod infer;
mod layout;
mod order;
mod simplify;

use crate::error::Result;
use crate::ir::Graph;

/// The single consumer of `v`, if exactly one node reads it and it is not a graph output: the
/// condition for a rewrite to fold a node into the next one.
fn sole_consumer(g: &Graph, v: crate::ir::ValueId) -> Option<usize> {
    match g.consumers(v).as_slice() {
        [c] if !g.is_output(v) => Some(*c),
        _ => None,
    }
}

/// A value like `like` with another shape and a fresh name (`like`'s name and `suffix`).
fn derived(
    g: &mut Graph,
    like: crate::ir::ValueId,
    suffix: &str,
    shape: Vec<usize>,
) -> crate::ir::ValueId {
    let v = g.value(like);
    let name = g.fresh_name(&format!("{}_{suffix}", v.name));
    let dtype = v.dtype;
    g.add_value(crate::ir::Value {
        name,
        shape,
        dtype,
        constant: None,
    })
}

/// One named rewrite, so tests and `--dump` can run and report them one by one.
pub struct Pass {
    /// Short name.
    pub name: &'static str,
    /// What it does.
    pub about: &'static str,
    /// The rewrite; returns how many places it changed.
    pub run: fn(&mut Graph) -> Result<usize>,
}

/// The canonicalizing passes in the order `canonicalize` runs them.
pub const PASSES: &[Pass] = &[
    Pass {
        name: "remove-identity",
        about: "drop Identity and inference-mode Dropout",
        run: simplify::remove_identity,
    },
    Pass {
        name: "layout-transpose",
        about: "NHWC/NCHW Transposes (tf2onnx's) move down through axis-order-free layers and cancel; a graph input's NHWC-to-NCHW Transpose makes the input NCHW, a graph output's NCHW-to-NHWC one leaves the output NCHW",
        run: layout::layout_transposes,
    },
    Pass {
        name: "static-reshape",
        about: "Reshape/Flatten/Squeeze/Unsqueeze become one Reshape to a constant shape",
        run: simplify::static_reshape,
    },
    Pass {
        name: "gather-channels",
        about: "channel Split/Slice and ShuffleNet's Reshape-Transpose-Reshape become GatherChannels; gathers of gathers compose",
        run: channels::gather_channels,
    },
    Pass {
        name: "spatial-slice",
        about: "a Slice along H and W becomes a depthwise Conv with a one-hot window (its stride the slice's step)",
        run: channels::spatial_slices,
    },
    Pass {
        name: "global-pool",
        about: "ReduceMean over H,W and GlobalAveragePool become one op; GlobalMaxPool and ReduceMax over H,W a whole-image MaxPool",
        run: simplify::global_pool,
    },
    Pass {
        name: "dense-to-conv",
        about: "Gemm and MatMul of a flattened image by constant weights become a Conv over the image",
        run: dense::dense_to_conv,
    },
    Pass {
        name: "prelu",
        about: "PRelu with one constant slope becomes LeakyRelu; with one per channel Relu(x) * (1 - s) + x * s",
        run: activations::prelu,
    },
    Pass {
        name: "written-out-activations",
        about: "relu6(x + 3) / 6 becomes HardSigmoid, x * HardSigmoid(x) and x * relu6(x + 3) / 6 HardSwish, x * sigmoid(x) SiLU, x * (1 + erf(x / sqrt 2)) / 2 GELU",
        run: activations::written_out,
    },
    Pass {
        name: "div-by-constant",
        about: "Div by a constant becomes Mul by its reciprocal",
        run: simplify::div_by_constant,
    },
    Pass {
        name: "fold-pad",
        about: "zero Pad of H,W folded into the following Conv or AveragePool",
        run: fuse::fold_pad,
    },
    Pass {
        name: "fold-batchnorm",
        about: "BatchNormalization folded into the producing Conv",
        run: fuse::fold_batch_norm,
    },
    Pass {
        name: "fold-affine",
        about: "a Mul by, or Add or Sub of, a per-channel or single constant after a Conv folded into its weights and bias (a BatchNormalization written out)",
        run: fuse::fold_affine,
    },
    Pass {
        name: "batchnorm-to-depthwise",
        about: "a BatchNormalization with no Conv to fold into becomes a depthwise 1x1 Conv (its per-channel scale and shift)",
        run: fuse::batch_norm_to_depthwise,
    },
    Pass {
        name: "fuse-activation",
        about: "Relu and Clip become the producing Conv's activation",
        run: fuse::fuse_activation,
    },
    Pass {
        name: "grouped-conv",
        about: "a grouped Conv (RegNet, ResNeXt) becomes per group a channel gather and a dense Conv, then a Concat",
        run: groups::split_grouped_convs,
    },
    Pass {
        name: "channel-multiplier",
        about: "a depthwise Conv with several outputs per input channel becomes a channel gather repeating each channel, then a depthwise Conv",
        run: groups::split_channel_multipliers,
    },
    Pass {
        name: "dead-code",
        about: "remove nodes whose outputs nothing uses",
        run: simplify::dead_code,
    },
    Pass {
        name: "canonical-order",
        about: "nodes depth first from the outputs, inputs in operand order: the order depends on the graph, not on the file",
        run: order::canonical_order,
    },
];

/// Runs every canonicalizing pass once, in order.
pub fn canonicalize(g: &mut Graph) -> Result<()> {
    for pass in PASSES {
        (pass.run)(g)?;
    }
    g.compact();
    Ok(())
}
