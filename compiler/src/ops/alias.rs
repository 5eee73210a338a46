//! Aliasing layers: a Concat (every input has the concat's scale and type, so each producer
//! writes straight into its slice of the concat's buffer) and a Reshape (the same bytes under a
//! new shape). They have no kernel, no tile and cost nothing. Where a graph output's bytes would
//! have to hold a tensor placed elsewhere, the quantizer inserts a copy ([`insert_copies`]).

use serde::Serialize;

use crate::quant::qgraph::{QGraph, QLayer, QOp, QTensor, TensorId};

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
    let placement = Placement::new(q);
    let mut split = vec![false; q.tensors.len()];
    for l in &q.layers {
        if matches!(l.op, QOp::Concat { .. }) {
            split[l.output] = l
                .inputs
                .iter()
                .any(|&i| placement.splits(q, &split, l.output, i));
        }
    }
    split
}

/// What [`split_concats`] decides by: how many aliasing layers read each tensor, which tensors
/// are a reshape's output, and which concats that are graph outputs read each tensor.
struct Placement {
    alias_readers: Vec<usize>,
    reshaped: Vec<bool>,
    output_readers: Vec<Vec<TensorId>>,
}

impl Placement {
    fn new(q: &QGraph) -> Placement {
        let mut alias_readers = vec![0usize; q.tensors.len()];
        let mut reshaped = vec![false; q.tensors.len()];
        for l in q.layers.iter().filter(|l| is_alias(&l.op)) {
            // a layer that reads one tensor twice places it twice
            for &i in &l.inputs {
                alias_readers[i] += 1;
            }
            reshaped[l.output] = matches!(l.op, QOp::Reshape);
        }
        // a graph output cannot be read piece by piece (its bytes are the caller's buffer): of
        // the concats that share a tensor, the one that is a graph output keeps it and the others
        // are split (if two graph outputs share it, neither keeps it: [`insert_copies`] gives one
        // of them a copy)
        let mut output_readers: Vec<Vec<TensorId>> = vec![Vec::new(); q.tensors.len()];
        for l in &q.layers {
            if matches!(l.op, QOp::Concat { .. }) && q.outputs.contains(&l.output) {
                for &i in &l.inputs {
                    output_readers[i].push(l.output);
                }
            }
        }
        Placement {
            alias_readers,
            reshaped,
            output_readers,
        }
    }

    /// Whether input `i` of the concat `out` makes it read piece by piece (`split`: the
    /// decisions for the concats before it).
    fn splits(&self, q: &QGraph, split: &[bool], out: TensorId, i: TensorId) -> bool {
        let caller = q.inputs.contains(&i) || q.outputs.contains(&i);
        // a tensor this concat reads twice counts as two readers, and a graph output reading it
        // twice is listed twice, so it keeps nothing: both make it shared
        let keeper = match self.output_readers[i].as_slice() {
            [o] => Some(*o),
            _ => None,
        };
        let shared = self.alias_readers[i] > 1 && keeper != Some(out);
        (caller && !q.outputs.contains(&out)) || split[i] || shared || self.reshaped[i]
    }
}

/// The first input (layer index, input position) whose bytes a graph output would have to hold
/// but cannot: an input of a concat that is (part of) a graph output and that is placed elsewhere
/// (a graph input, another graph output, a concat read piece by piece, or a tensor that concat
/// would split on, see [`split_concats`]), or the input of a reshape of a concat read piece by
/// piece. [`insert_copies`] removes every one; the planner checks that none is left.
pub fn first_misplaced(q: &QGraph) -> Option<(usize, usize)> {
    let split = split_concats(q);
    let group = groups(q, &split);
    let placement = Placement::new(q);
    q.layers.iter().enumerate().find_map(|(li, l)| match l.op {
        QOp::Concat { .. } => {
            let top = in_graph_output(q, &group, l.output)?;
            l.inputs
                .iter()
                .position(|&i| {
                    q.tensors[i].data.is_none()
                        && (q.inputs.contains(&i)
                            || (q.outputs.contains(&i) && i != top)
                            || split[i]
                            || (split[l.output] && placement.splits(q, &split, l.output, i)))
                })
                .map(|k| (li, k))
        }
        QOp::Reshape if split[l.inputs[0]] => Some((li, 0)),
        _ => None,
    })
}

/// Copies (a clamp over the whole code range: the same codes, scale and type) where a graph
/// output would have to hold a tensor placed elsewhere ([`first_misplaced`]): the concat or
/// reshape then reads the copy, a tensor of its own with one reader, which the output's buffer
/// holds. Each copy is placed just before its reader, so the graph stays in order.
pub fn insert_copies(q: &mut QGraph) {
    // a copy is a fresh tensor with one reader, never misplaced itself: each round removes one
    // misplaced input, so the rounds end within the number of inputs the layers have
    let rounds = q.layers.iter().map(|l| l.inputs.len()).sum::<usize>();
    for _ in 0..rounds {
        let Some((li, k)) = first_misplaced(q) else {
            return;
        };
        let i = q.layers[li].inputs[k];
        let name = unique(q, &format!("{}_copy", q.tensors[i].name));
        let copy = QTensor {
            name: name.clone(),
            data: None,
            ..q.tensors[i].clone()
        };
        let clamp = [copy.qtype.min(), copy.qtype.max()];
        q.tensors.push(copy);
        let c = q.tensors.len() - 1;
        q.layers[li].inputs[k] = c;
        q.layers.insert(
            li,
            QLayer {
                name,
                op: QOp::Clamp { clamp },
                inputs: vec![i],
                output: c,
            },
        );
    }
}

/// `base`, or `base` with the first number that makes it no tensor's or layer's name.
fn unique(q: &QGraph, base: &str) -> String {
    let taken =
        |n: &str| q.tensors.iter().any(|t| t.name == n) || q.layers.iter().any(|l| l.name == n);
    std::iter::once(base.to_string())
        .chain((2..).map(|k| format!("{base}{k}")))
        .find(|n| !taken(n))
        .expect("some name is free")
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
