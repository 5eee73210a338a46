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

/// The concats read piece by piece, as a flag per tensor (true for such a concat's output).
///
/// A concat is normally one buffer that its producers write into, slice by slice. It cannot be
/// one when an input's bytes are placed by something else: an input that lives in memory the
/// concat cannot own (a graph input or a graph output: the caller's buffers), that is itself
/// such a concat, that another aliasing layer also reads (DenseNet concatenates each block's
/// first features into every later concat: a tensor cannot sit in two buffers; a concat that
/// is a graph output keeps it, the others are split), that the concat reads twice, or that is
/// a reshape's output (its bytes are its input's). Its output then has no home of its own, every
/// computed input gets its own buffer, and each reader loads the pieces from where they live
/// (`plan::schedule` resolves them). This is the one place that decides it: with it, every
/// tensor is part of at most one buffer at one offset, and the planner's buffers
/// ([`groups`]), slice offsets and homes all follow it.
pub fn split_concats(q: &QGraph) -> Vec<bool> {
    let mut split = vec![false; q.tensors.len()];
    let caller = |t: TensorId| q.inputs.contains(&t) || q.outputs.contains(&t);
    let mut alias_readers = vec![0usize; q.tensors.len()];
    let mut reshaped = vec![false; q.tensors.len()];
    for l in q.layers.iter().filter(|l| is_alias(&l.op)) {
        // a layer that reads one tensor twice places it twice
        for &i in &l.inputs {
            alias_readers[i] += 1;
        }
        reshaped[l.output] = matches!(l.op, QOp::Reshape);
    }
    // a graph output cannot be read piece by piece (its bytes are the caller's buffer): of the
    // concats that share a tensor, the one that is a graph output keeps it and the others are
    // split (if two graph outputs share it, neither keeps it and `plan` refuses them)
    let mut output_readers: Vec<Vec<TensorId>> = vec![Vec::new(); q.tensors.len()];
    for l in &q.layers {
        if matches!(l.op, QOp::Concat { .. }) && q.outputs.contains(&l.output) {
            for &i in &l.inputs {
                output_readers[i].push(l.output);
            }
        }
    }
    let keeper = |i: TensorId| match output_readers[i].as_slice() {
        [o] => Some(*o),
        _ => None,
    };
    for l in &q.layers {
        if matches!(l.op, QOp::Concat { .. }) {
            // a tensor this concat reads twice counts as two readers, and a graph output
            // reading it twice is listed twice, so it keeps nothing: both make `shared`
            split[l.output] = l.inputs.iter().any(|&i| {
                let shared = alias_readers[i] > 1 && keeper(i) != Some(l.output);
                (caller(i) && !q.outputs.contains(&l.output)) || split[i] || shared || reshaped[i]
            });
        }
    }
    split
}

/// The buffer each tensor's bytes are part of, named by its smallest tensor: a tensor and the
/// concats (not read piece by piece, `split` from [`split_concats`]) and reshapes that alias it
/// share one. Tensors with their own bytes are their own group.
pub fn groups(q: &QGraph, split: &[bool]) -> Vec<TensorId> {
    let mut parent: Vec<TensorId> = (0..q.tensors.len()).collect();
    fn find(p: &mut [TensorId], x: TensorId) -> TensorId {
        let mut r = x;
        while p[r] != r {
            r = p[r];
        }
        p[x] = r;
        r
    }
    for l in q
        .layers
        .iter()
        .filter(|l| is_alias(&l.op) && !split[l.output])
    {
        for &i in &l.inputs {
            let (a, b) = (find(&mut parent, i), find(&mut parent, l.output));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    (0..parent.len()).map(|t| find(&mut parent, t)).collect()
}

/// The graph output whose bytes hold `t` (through concats and reshapes; `groups` from
/// [`groups`]), if any.
pub fn in_graph_output(q: &QGraph, groups: &[TensorId], t: TensorId) -> Option<TensorId> {
    q.outputs.iter().copied().find(|&o| groups[o] == groups[t])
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
