//! Layout transposes: the NHWC <-> NCHW Transposes that converters from channels-last
//! frameworks (tf2onnx) write on a model's input, around the layers they did not lay out again
//! (hard-swish, squeeze-excite, padding), and on its output. nfc's IR is NCHW throughout, so
//! such a Transpose is moved down through layers that do not care about the order of the axes
//! (elementwise operators, Pad, ReduceMean/ReduceMax, Concat) until it meets its inverse and both
//! vanish; a channels-last graph input or output becomes NCHW, as nfc takes every model's (a
//! TFLite model's too).

use crate::error::Result;
use crate::ir::{DType, Graph, Node, Op, Tensor, ValueId};

/// NHWC to NCHW: the Transpose converters put on a channels-last model's 4-D input.
const TO_NCHW: [usize; 4] = [0, 3, 1, 2];
/// NCHW to NHWC: the one they put on its 4-D output.
const TO_NHWC: [usize; 4] = [0, 2, 3, 1];

/// Removes layout Transposes: a channels-last graph input becomes NCHW
/// ([`channels_first_inputs`]); every 4-D Transpose moves down through axis-order-free layers
/// ([`sink_past`]) and cancels against its inverse; one that then only moves axes of size 1 is
/// a Reshape; an NCHW-to-NHWC Transpose that makes a graph output leaves the output NCHW.
/// What is left is a Transpose nfc does not compile, named as before.
pub fn layout_transposes(g: &mut Graph) -> Result<usize> {
    let mut count = channels_first_inputs(g);
    // each sweep moves every movable Transpose one layer down, so the graph's depth bounds it
    for _ in 0..=g.nodes.len() {
        let moved = sink_sweep(g);
        if moved == 0 {
            break;
        }
        count += moved;
        // a Transpose pair that cancelled into a graph output left an Identity, which would
        // hide the Transposes in front of it from the next sweep
        super::simplify::remove_identity(g)?;
    }
    count += unit_transposes(g);
    count += channels_first_outputs(g);
    if count > 0 {
        super::simplify::remove_identity(g)?;
        super::simplify::dead_code(g)?;
    }
    Ok(count)
}

/// The permutation of Transpose node `i` when it permutes a 4-D f32 tensor (an empty `perm`
/// reverses the axes).
fn perm_of(g: &Graph, i: usize) -> Option<[usize; 4]> {
    let n = &g.nodes[i];
    let Op::Transpose { perm } = &n.op else {
        return None;
    };
    let x = g.value(n.input(0)?);
    if x.shape.len() != 4 || x.dtype != DType::F32 {
        return None;
    }
    match perm.as_slice() {
        [] => Some([3, 2, 1, 0]),
        &[a, b, c, d] => Some([a, b, c, d]),
        _ => None,
    }
}

/// `p` inverted: `inverse(p)[p[i]] == i`.
fn inverse(p: [usize; 4]) -> [usize; 4] {
    let mut q = [0; 4];
    for (i, &a) in p.iter().enumerate() {
        q[a] = i;
    }
    q
}

/// `shape` permuted by `p`: axis `i` of the result is axis `p[i]` of `shape`.
fn permuted<T: Copy>(shape: &[T], p: [usize; 4]) -> Vec<T> {
    p.iter().map(|&a| shape[a]).collect()
}

/// Each 4-D graph input of a channels-last model (an NHWC-to-NCHW Transpose reads it, directly
/// or through layers [`sink_past`] moves a Transpose through, such as a rescaling's Mul and Add)
/// becomes NCHW: the input takes the layout the Transpose makes, under its own name (and model
/// range), and an NCHW-to-NHWC Transpose in front of its old readers makes the old tensor, which
/// the sweeps then move down to cancel. Samples, `nfc run` and the C take the input NCHW.
fn channels_first_inputs(g: &mut Graph) -> usize {
    let mut count = 0;
    for k in 0..g.inputs.len() {
        let x = g.inputs[k];
        if g.value(x).shape.len() != 4
            || g.value(x).dtype != DType::F32
            || g.is_output(x)
            || !reaches_to_nchw(g, x)
        {
            continue;
        }
        let name = g.value(x).name.clone();
        let nchw = permuted(&g.value(x).shape, TO_NCHW);
        let input = super::derived(g, x, "nchw", nchw);
        g.value_mut(x).name = g.fresh_name(&format!("{name}_nhwc"));
        g.value_mut(input).name = name;
        g.inputs[k] = input;
        let transpose = Node {
            name: g.fresh_node_name(&format!("{}_to_nhwc", g.value(input).name)),
            op: Op::Transpose {
                perm: TO_NHWC.to_vec(),
            },
            inputs: vec![Some(input)],
            outputs: vec![x],
        };
        g.nodes.insert(0, transpose);
        count += 1;
    }
    count
}

/// Whether an NHWC-to-NCHW Transpose reads `x`, directly or through layers [`sink_past`] moves
/// a Transpose through ([`commuting_inputs`]).
fn reaches_to_nchw(g: &Graph, x: ValueId) -> bool {
    let mut todo = vec![x];
    let mut seen = std::collections::HashSet::new();
    while let Some(v) = todo.pop() {
        for c in g.consumers(v) {
            if !seen.insert(c) {
                continue;
            }
            let n = &g.nodes[c];
            if perm_of(g, c) == Some(TO_NCHW) {
                return true;
            }
            if commuting_inputs(n).is_some()
                && n.outputs.len() == 1
                && g.value(n.outputs[0]).shape.len() == 4
            {
                todo.push(n.outputs[0]);
            }
        }
    }
    false
}

/// One pass over the nodes, moving each Transpose past the node that reads it where
/// [`sink_past`] can; returns how many moved or cancelled.
fn sink_sweep(g: &mut Graph) -> usize {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        if sink_past(g, i) {
            count += 1;
            i += 1; // the new Transpose after node i is looked at in the next sweep
        }
        i += 1;
    }
    count
}

/// The source and permutation of value `v` when a 4-D Transpose makes it.
fn transposed(g: &Graph, v: ValueId) -> Option<(ValueId, [usize; 4])> {
    let p = g.producer(v)?;
    Some((g.nodes[p].input(0)?, perm_of(g, p)?))
}

/// Rewrites node `i` to read the sources of the Transposes it reads and to make its output in
/// their layout, followed by one Transpose back to its old layout, when the node commutes with
/// the permutation: an elementwise unary or Clip, a binary operator whose operands are each a
/// same-permutation Transpose or a constant (permuted, after numpy's broadcasting to 4-D), a
/// Pad with constant pads, a ReduceMean or ReduceMax that keeps its axes, a Concat of
/// same-permutation Transposes. A Transpose of a Transpose composes into one (none when they
/// cancel). Returns whether it changed the graph. The node's output keeps its name (and its
/// model range).
fn sink_past(g: &mut Graph, i: usize) -> bool {
    if reduce_without_kept_axes(g, i) {
        return true;
    }
    let node = &g.nodes[i];
    if node.outputs.len() != 1 || g.value(node.outputs[0]).shape.len() != 4 {
        return false;
    }
    let out = node.outputs[0];
    // a Transpose of a Transpose
    if let Some(q) = perm_of(g, i) {
        let Some((x, p)) = node.input(0).and_then(|v| transposed(g, v)) else {
            return false;
        };
        let composed: [usize; 4] = [p[q[0]], p[q[1]], p[q[2]], p[q[3]]];
        let n = &mut g.nodes[i];
        n.inputs = vec![Some(x)];
        n.op = if composed == [0, 1, 2, 3] {
            Op::Identity
        } else {
            Op::Transpose {
                perm: composed.to_vec(),
            }
        };
        if n.op == Op::Identity && !g.is_output(out) {
            g.nodes.remove(i);
            g.replace_uses(out, x);
            // node i is now the next node; the sweep steps over one, which is only a delay
        }
        return true;
    }
    let Some(data) = commuting_inputs(node) else {
        return false;
    };
    let mut perm = None;
    for &k in &data {
        let Some(v) = node.input(k) else {
            return false;
        };
        if let Some((_, p)) = transposed(g, v) {
            if perm.is_some_and(|q| q != p) {
                return false;
            }
            perm = Some(p);
        } else {
            let constant_operand = matches!(node.op, Op::Binary(_))
                && g.constant(v).is_some()
                && g.value(v).shape.len() <= 4
                && g.value(v).dtype == DType::F32;
            if !constant_operand {
                return false;
            }
        }
    }
    let Some(p) = perm else {
        return false;
    };
    let q = inverse(p);
    // the attributes and constant inputs in the source layout
    let mut op = node.op.clone();
    let mut inputs = node.inputs.clone();
    let name = node.name.clone();
    match &mut op {
        Op::Pad { .. } => {
            let Some(pads) = node.input(1).and_then(|v| g.constant(v)) else {
                return false;
            };
            let pads = pads.to_i64_vec();
            if pads.len() != 8 {
                return false;
            }
            let mut moved = permuted(&pads[..4], q);
            moved.extend(permuted(&pads[4..], q));
            inputs[1] = Some(g.add_constant(&format!("{name}_pads"), Tensor::i64(vec![8], moved)));
        }
        Op::ReduceMean { .. } | Op::ReduceMax { .. } => {
            if let Some(axes) = node.input(1) {
                let Some(axes) = g.constant(axes) else {
                    return false;
                };
                let moved: Vec<i64> = axes
                    .to_i64_vec()
                    .iter()
                    .map(|&a| p[a.rem_euclid(4) as usize] as i64)
                    .collect();
                inputs[1] = Some(g.add_constant(
                    &format!("{name}_axes"),
                    Tensor::i64(vec![moved.len()], moved),
                ));
            }
        }
        Op::Concat { axis } => *axis = p[axis.rem_euclid(4) as usize] as i64,
        _ => {}
    }
    for &k in &data {
        let v = inputs[k].expect("checked above");
        inputs[k] = Some(match transposed(g, v) {
            Some((x, _)) => x,
            None => {
                let c = g.constant(v).expect("checked above");
                let mut shape = vec![1; 4 - c.shape.len()];
                shape.extend(&c.shape);
                let c4 = c.reshaped(shape.clone());
                let moved = crate::interp::transpose(&c4, &q, &permuted(&shape, q));
                let hint = format!("{}_{}", g.value(v).name, "nchw");
                g.add_constant(&hint, moved)
            }
        });
    }
    // the node's output in the source layout keeps its value (and name); a new value in the old
    // layout takes over its readers
    let old_shape = g.value(out).shape.clone();
    let back = super::derived(g, out, "transposed", old_shape.clone());
    g.replace_uses(out, back);
    if g.is_output(back) {
        // a graph output keeps its name: the new value in the source layout takes the other
        let (a, b) = (g.value(out).name.clone(), g.value(back).name.clone());
        if let Some(&r) = g.ranges.get(&a) {
            g.ranges.insert(b.clone(), r);
        }
        g.value_mut(out).name = b;
        g.value_mut(back).name = a;
    }
    g.value_mut(out).shape = permuted(&old_shape, q);
    let transpose = Node {
        name: g.fresh_node_name(&format!("{name}_transpose")),
        op: Op::Transpose { perm: p.to_vec() },
        inputs: vec![Some(out)],
        outputs: vec![back],
    };
    let n = &mut g.nodes[i];
    n.op = op;
    n.inputs = inputs;
    g.nodes.insert(i + 1, transpose);
    true
}

/// The inputs of node `n` that carry data in its output's layout, when the node commutes with
/// a permutation of the axes (an elementwise unary or Clip, a binary operator, a Pad without
/// `axes`, a ReduceMean or ReduceMax that keeps its axes, a Concat): the one list of what
/// [`sink_past`] moves a Transpose through.
fn commuting_inputs(n: &Node) -> Option<Vec<usize>> {
    Some(match &n.op {
        Op::Unary(_) | Op::Clip => vec![0],
        Op::Binary(_) => vec![0, 1],
        Op::Pad { .. } if n.input(3).is_none() => vec![0],
        Op::ReduceMean { keepdims: true, .. } | Op::ReduceMax { keepdims: true, .. } => vec![0],
        Op::Concat { .. } => (0..n.inputs.len()).collect(),
        _ => return None,
    })
}

/// Whether `axes` are in increasing order: a permutation that keeps them so moves only the
/// other axes.
fn increasing(axes: &[usize]) -> bool {
    axes.windows(2).all(|w| w[0] < w[1])
}

/// A ReduceMean or ReduceMax without keepdims of a 4-D Transpose whose remaining axes keep
/// their order (a classifier's mean over H and W of an NHWC tensor: N, C either way) reduces
/// the Transpose's source instead, over the same axes there; its output is unchanged.
fn reduce_without_kept_axes(g: &mut Graph, i: usize) -> bool {
    let n = &g.nodes[i];
    if !matches!(
        n.op,
        Op::ReduceMean {
            keepdims: false,
            ..
        } | Op::ReduceMax {
            keepdims: false,
            ..
        }
    ) {
        return false;
    }
    let (Some((x, p)), Some(axes)) = (
        n.input(0).and_then(|v| transposed(g, v)),
        n.input(1).and_then(|a| g.constant(a)),
    ) else {
        return false;
    };
    let reduced: Vec<usize> = axes
        .to_i64_vec()
        .iter()
        .map(|&a| a.rem_euclid(4) as usize)
        .collect();
    let kept: Vec<usize> = (0..4)
        .filter(|a| !reduced.contains(a))
        .map(|a| p[a])
        .collect();
    if !increasing(&kept) {
        return false;
    }
    let moved: Vec<i64> = reduced.iter().map(|&a| p[a] as i64).collect();
    let name = format!("{}_axes", n.name);
    let axes = g.add_constant(&name, Tensor::i64(vec![moved.len()], moved));
    g.nodes[i].inputs = vec![Some(x), Some(axes)];
    true
}

/// A 4-D Transpose that only moves axes of size 1 (the non-1 axes keep their order) is a
/// Reshape: a classifier's `[1, 1000, 1, 1]` to `[1, 1, 1, 1000]`.
fn unit_transposes(g: &mut Graph) -> usize {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let Some(p) = perm_of(g, i) else {
            continue;
        };
        let x = &g
            .value(g.nodes[i].inputs[0].expect("perm_of checked it"))
            .shape;
        let kept: Vec<usize> = p.iter().copied().filter(|&a| x[a] != 1).collect();
        if !increasing(&kept) {
            continue;
        }
        let shape: Vec<i64> = permuted(x, p).iter().map(|&d| d as i64).collect();
        let name = format!("{}_shape", g.nodes[i].name);
        let s = g.add_constant(&name, Tensor::i64(vec![4], shape));
        let n = &mut g.nodes[i];
        n.op = Op::Reshape { allowzero: false };
        n.inputs.push(Some(s));
        count += 1;
    }
    count
}

/// Whether node `i` moves the channels last: an NCHW-to-NHWC Transpose of a 4-D tensor, or a
/// `[0, 2, 1]` one of a `[1, C, N]` tensor (a detector's `[1, 6, N] -> [1, N, 6]` head).
fn moves_channels_last(g: &Graph, i: usize) -> bool {
    if perm_of(g, i) == Some(TO_NHWC) {
        return true;
    }
    let n = &g.nodes[i];
    let Op::Transpose { perm } = &n.op else {
        return false;
    };
    n.input(0).is_some_and(|x| {
        let x = g.value(x);
        x.dtype == DType::F32 && x.shape.len() == 3 && x.shape[0] == 1 && perm[..] == [0, 2, 1]
    })
}

/// A graph output that a Transpose moving the channels last makes from a computed tensor
/// ([`moves_channels_last`]), and that no node reads, becomes that tensor, under the output's
/// name: nfc's outputs are channels-first (the load notes the change).
fn channels_first_outputs(g: &mut Graph) -> usize {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let out = g.nodes[i].outputs[0];
        // (a node that reads the channels-last tensor would read the other one instead)
        if !moves_channels_last(g, i) || !g.is_output(out) || !g.consumers(out).is_empty() {
            continue;
        }
        let z = g.nodes[i].inputs[0].expect("perm_of checked it");
        if g.inputs.contains(&z) || g.is_output(z) || g.constant(z).is_some() {
            continue;
        }
        g.value_mut(out).shape = g.value(z).shape.clone();
        g.nodes[i].op = Op::Identity;
        count += 1;
    }
    count
}
