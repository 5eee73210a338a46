//! Non-negativity by construction: which values cannot be negative whatever the inputs, from
//! their operators (ReLU, Sigmoid, clamps from 0, and what pools, concats, reshapes, sums and
//! products of non-negative values keep). Quantization types such tensors uint8; a QDQ model's
//! import uses it to know where a range from 0 is a ReLU.

use super::{Activation, Binary, Graph, Node, Op, Unary, ValueId};

/// The inputs of a node that carry data (not weights, shapes or other parameters): both operands
/// of a binary op, every input of a concat, else the first.
pub fn data_inputs(n: &Node) -> Vec<ValueId> {
    let take = match n.op {
        Op::Binary(_) => 2,
        Op::Concat { .. } => n.inputs.len(),
        _ => 1,
    };
    n.inputs.iter().take(take).flatten().copied().collect()
}

/// One flag per value: true for the constants with no negative element, false for the rest (the
/// caller sets graph inputs and walks the nodes with [`non_negative`]).
pub fn non_negative_constants(g: &Graph) -> Vec<bool> {
    g.values
        .iter()
        .map(|v| {
            v.constant
                .as_ref()
                .is_some_and(|t| t.to_f32_vec().iter().all(|&x| x >= 0.0))
        })
        .collect()
}

/// True if the node's output is non-negative whatever its inputs are, or if it keeps the
/// non-negativity its data inputs have (`nonneg`, one flag per value).
pub fn non_negative(g: &Graph, n: &Node, nonneg: &[bool]) -> bool {
    let all_in = || data_inputs(n).iter().all(|v| nonneg[v.0]);
    match &n.op {
        Op::Conv { activation, .. } | Op::ConvTranspose { activation, .. } => match activation {
            Some(Activation::Relu) => true,
            Some(Activation::Clip { min, .. }) => *min >= 0.0,
            None => false,
        },
        Op::Unary(Unary::Relu | Unary::Sigmoid | Unary::HardSigmoid { .. } | Unary::Softplus) => {
            true
        }
        Op::Clip => n
            .input(1)
            .and_then(|v| g.constant(v))
            .is_some_and(|t| t.to_f32_vec().first().is_some_and(|&m| m >= 0.0)),
        Op::Binary(Binary::Mul | Binary::Add)
        | Op::Pool { .. }
        | Op::GlobalAvgPool { .. }
        | Op::GlobalMaxPool
        | Op::ReduceMean { .. }
        | Op::ReduceMax { .. }
        | Op::Concat { .. }
        | Op::Reshape { .. }
        | Op::Flatten { .. }
        | Op::Squeeze
        | Op::Unsqueeze
        | Op::Transpose { .. }
        | Op::Identity
        | Op::GatherChannels { .. }
        | Op::SplitPart { .. }
        | Op::Slice
        | Op::Resize { .. } => all_in(),
        _ => false,
    }
}

/// One flag per value: whether it cannot be negative (constants by their data, graph inputs
/// never, every node's outputs by [`non_negative`] in topological order).
pub fn non_negative_values(g: &Graph) -> Vec<bool> {
    let mut nonneg = non_negative_constants(g);
    for n in &g.nodes {
        let nn = non_negative(g, n, &nonneg);
        for &o in &n.outputs {
            nonneg[o.0] = nn;
        }
    }
    nonneg
}
