//! Aliasing layers: a Concat (every input has the concat's scale and type, so each producer
//! writes straight into its slice of the concat's buffer) and a Reshape (the same bytes under a
//! new shape). They have no kernel, no tile and cost nothing.

use serde::Serialize;

use crate::quant::qgraph::{QGraph, QOp, TensorId};

/// Which aliasing layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum AliasForm {
    /// inputs side by side along an axis
    Concat,
    /// the input under another shape
    Reshape,
}

/// True for the operators whose output aliases its inputs.
pub fn is_alias(op: &QOp) -> bool {
    matches!(op, QOp::Concat { .. } | QOp::Reshape)
}

/// The outermost tensor `t` is part of through concats and reshapes (itself if none).
pub fn outermost(q: &QGraph, t: TensorId) -> TensorId {
    let mut cur = t;
    while let Some(up) = q
        .layers
        .iter()
        .find(|m| is_alias(&m.op) && m.inputs.contains(&cur))
    {
        cur = up.output;
    }
    cur
}

/// The concats read piece by piece, as a flag per tensor (true for such a concat's output).
///
/// A concat is normally one buffer that its producers write into, slice by slice. When one of its
/// inputs lives in memory the concat cannot own (a graph input or a graph output: the caller's
/// buffers), or is itself such a concat, it cannot be one buffer: its output then has no home of
/// its own, every computed input gets its own buffer, and each reader loads the pieces from
/// where they live (`plan::schedule` resolves them). This is the one place that decides it; the
/// planner's buffers, slice offsets and homes all follow it.
pub fn split_concats(q: &QGraph) -> Vec<bool> {
    let mut split = vec![false; q.tensors.len()];
    let caller = |t: TensorId| q.inputs.contains(&t) || q.outputs.contains(&t);
    for l in &q.layers {
        if matches!(l.op, QOp::Concat { .. }) {
            split[l.output] = l
                .inputs
                .iter()
                .any(|&i| (caller(i) && !q.outputs.contains(&l.output)) || split[i]);
        }
    }
    split
}

/// The tensors whose bytes a read of `t` touches: `t` itself, or, for a concat read piece by
/// piece (`split` from [`split_concats`]), its inputs' pieces.
pub fn pieces(q: &QGraph, split: &[bool], t: TensorId) -> Vec<TensorId> {
    if !split[t] {
        return vec![t];
    }
    q.layers
        .iter()
        .find(|l| l.output == t)
        .map(|l| l.inputs.iter().flat_map(|&i| pieces(q, split, i)).collect())
        .unwrap_or_else(|| vec![t])
}
