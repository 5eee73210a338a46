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
