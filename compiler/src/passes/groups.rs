//! Grouped convolutions (RegNet, ResNeXt: `1 < group < C_in`) as the layers the kernels have: per
//! group, a channel gather of its input channels and a dense convolution with its slice of the
//! weights and bias (and the activation), then one Concat of the groups' outputs. The float
//! output is the same: each output channel sums the same products in the same order.
//!
//! A depthwise convolution with a channel multiplier (Keras' `depth_multiplier`, torch's
//! `groups = C` with `k * C` outputs) becomes a channel gather that repeats each input channel
//! once per output it feeds, then a plain depthwise convolution with the same weights: output
//! channel `o` reads input channel `o / k` either way.

use super::derived;
use crate::error::Result;
use crate::ir::{Graph, Node, Op, Tensor};

/// Splits every grouped Conv with constant weights into its groups; returns how many.
/// Depthwise convolutions (one input channel per group and per output) stay: the kernels have
/// them; a channel multiplier is [`split_channel_multipliers`]' (as groups of one channel it
/// would become one layer per channel).
pub fn split_grouped_convs(g: &mut Graph) -> Result<usize> {
    Ok(replace_each(g, grouped))
}

/// Replaces every node for which `replace` gives the nodes that stand in its place, in order
/// (they are not looked at again); returns how many it replaced.
fn replace_each(g: &mut Graph, replace: fn(&mut Graph, usize) -> Option<Vec<Node>>) -> usize {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let Some(parts) = replace(g, i) else {
            i += 1;
            continue;
        };
        let added = parts.len();
        g.nodes.splice(i..=i, parts);
        i += added;
        count += 1;
    }
    count
}

/// For a grouped Conv at `i`, the nodes that replace it: per group its gather and its dense
/// Conv, then the Concat that writes the Conv's output.
fn grouped(g: &mut Graph, i: usize) -> Option<Vec<Node>> {
    let n = &g.nodes[i];
    let Op::Conv {
        window,
        group,
        activation,
    } = &n.op
    else {
        return None;
    };
    let (window, group, activation) = (window.clone(), *group, activation.clone());
    let x = n.input(0)?;
    let w = g.constant(n.input(1)?)?.clone();
    let bias = match n.input(2) {
        Some(b) => Some(g.constant(b)?.to_f32_vec()),
        None => None,
    };
    let [m, cg, kh, kw] = <[usize; 4]>::try_from(w.shape.clone()).ok()?;
    let xs = g.value(x).shape.clone();
    let ys = g.value(n.outputs[0]).shape.clone();
    if group <= 1 || cg <= 1 || xs.len() != 4 || xs[1] != group * cg || m % group != 0 {
        return None;
    }
    let (name, y, mg, per_out) = (n.name.clone(), n.outputs[0], m / group, cg * kh * kw);
    let wv = w.to_f32_vec();
    let mut nodes = Vec::with_capacity(2 * group + 1);
    let mut outs = Vec::with_capacity(group);
    for j in 0..group {
        let part = format!("{name}_group{j}");
        let xj = derived(g, x, &format!("group{j}"), vec![xs[0], cg, xs[2], xs[3]]);
        nodes.push(Node {
            name: format!("{part}_channels"),
            op: Op::GatherChannels {
                indices: (j * cg..(j + 1) * cg).collect(),
            },
            inputs: vec![Some(x)],
            outputs: vec![xj],
        });
        let range = j * mg..(j + 1) * mg;
        let wj = g.add_constant(
            &format!("{part}_w"),
            Tensor::f32(
                vec![mg, cg, kh, kw],
                wv[range.start * per_out..range.end * per_out].to_vec(),
            ),
        );
        let bj = bias.as_ref().map(|b| {
            g.add_constant(
                &format!("{part}_b"),
                Tensor::f32(vec![mg], b[range].to_vec()),
            )
        });
        let yj = derived(g, y, &format!("group{j}"), vec![ys[0], mg, ys[2], ys[3]]);
        outs.push(Some(yj));
        nodes.push(Node {
            name: part,
            op: Op::Conv {
                window: window.clone(),
                group: 1,
                activation: activation.clone(),
            },
            inputs: vec![Some(xj), Some(wj), bj],
            outputs: vec![yj],
        });
    }
    nodes.push(Node {
        name: format!("{name}_groups"),
        op: Op::Concat { axis: 1 },
        inputs: outs,
        outputs: vec![y],
    });
    Some(nodes)
}

/// Turns every depthwise Conv with a channel multiplier (group = input channels, one input
/// channel per group, `k > 1` outputs per group) and constant weights into a GatherChannels that
/// repeats each input channel `k` times and a depthwise Conv over the repeated channels (the same
/// weights, bias and activation); returns how many.
pub fn split_channel_multipliers(g: &mut Graph) -> Result<usize> {
    Ok(replace_each(g, multiplied))
}

/// For a depthwise Conv with a channel multiplier at `i`, the nodes that replace it: the gather
/// that repeats its input channels, then the Conv over them as a depthwise one.
fn multiplied(g: &mut Graph, i: usize) -> Option<Vec<Node>> {
    let n = &g.nodes[i];
    let Op::Conv {
        window,
        group,
        activation,
    } = &n.op
    else {
        return None;
    };
    let (window, group, activation) = (window.clone(), *group, activation.clone());
    let x = n.input(0)?;
    let w = g.constant(n.input(1)?)?;
    let [m, cg, _, _] = <[usize; 4]>::try_from(w.shape.clone()).ok()?;
    let xs = g.value(x).shape.clone();
    if group <= 1 || cg != 1 || xs.len() != 4 || xs[1] != group || m <= group || m % group != 0 {
        return None;
    }
    let per = m / group;
    let repeated = derived(g, x, "repeated", vec![xs[0], m, xs[2], xs[3]]);
    let mut conv = g.nodes[i].clone();
    conv.inputs[0] = Some(repeated);
    conv.op = Op::Conv {
        window,
        group: m,
        activation,
    };
    let gather = Node {
        name: format!("{}_repeat", conv.name),
        op: Op::GatherChannels {
            indices: (0..m).map(|o| o / per).collect(),
        },
        inputs: vec![Some(x)],
        outputs: vec![repeated],
    };
    Some(vec![gather, conv])
}
