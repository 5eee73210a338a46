//! Rewrites that remove indirection: identities, the reshape family, global pooling spelled as a
//! reduction, and dead nodes.

use crate::error::Result;
use crate::ir::{Graph, Op, Tensor};

/// Removes Identity nodes (Dropout is imported as Identity) by rewiring their consumers.
pub fn remove_identity(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let node = &g.nodes[i];
        if let (Op::Identity, Some(input)) = (&node.op, node.input(0)) {
            let out = node.outputs[0];
            // An identity from a graph input to a graph output must stay: the names differ.
            let keeps_name = g.is_output(out)
                && (g.inputs.contains(&input)
                    || g.is_output(input)
                    || g.value(input).constant.is_some());
            if !keeps_name {
                if g.is_output(out) {
                    // the producer's value takes over the output's name
                    let name = g.value(out).name.clone();
                    g.value_mut(out).name = format!("{name}__removed");
                    // and keeps its range (a dequantized output has none of its own)
                    let old = g.value(input).name.clone();
                    if let Some(r) = g.ranges.remove(&old) {
                        g.ranges.entry(name.clone()).or_insert(r);
                    }
                    g.value_mut(input).name = name;
                }
                g.nodes.remove(i);
                g.replace_uses(out, input);
                count += 1;
                continue;
            }
        }
        i += 1;
    }
    Ok(count)
}

/// Turns Flatten, Squeeze, Unsqueeze and Reshape into `Reshape` to the (static) output shape.
pub fn static_reshape(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        if !matches!(
            g.nodes[i].op,
            Op::Reshape { .. } | Op::Flatten { .. } | Op::Squeeze | Op::Unsqueeze
        ) {
            continue;
        }
        let shape = g.value(g.nodes[i].outputs[0]).shape.clone();
        let already = matches!(g.nodes[i].op, Op::Reshape { allowzero: false })
            && g.nodes[i]
                .input(1)
                .and_then(|s| g.constant(s))
                .is_some_and(|t| {
                    t.to_i64_vec() == shape.iter().map(|&d| d as i64).collect::<Vec<_>>()
                });
        if already {
            continue;
        }
        let name = format!("{}_shape", g.nodes[i].name);
        let c = g.add_constant(
            &name,
            Tensor::i64(vec![shape.len()], shape.iter().map(|&d| d as i64).collect()),
        );
        let node = &mut g.nodes[i];
        node.op = Op::Reshape { allowzero: false };
        node.inputs = vec![node.input(0), Some(c)];
        count += 1;
    }
    Ok(count)
}

/// ReduceMean over exactly H and W of a 4-D tensor becomes `GlobalAvgPool`; GlobalMaxPool, and
/// ReduceMax over exactly H and W, a MaxPool whose window is the whole image (so the pool family
/// is its one home; without keepdims, a Reshape drops the two 1s).
pub fn global_pool(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        // (every path below moves on: `i` already names the next node)
        let at = i;
        i += 1;
        if let Some(keepdims) = max_over_hw(g, &g.nodes[at]) {
            let x = g.nodes[at].input(0).expect("a ReduceMax has its input");
            let &[n, c, h, w] = &g.value(x).shape[..] else {
                unreachable!("max_over_hw takes 4-D inputs")
            };
            let node = &mut g.nodes[at];
            node.op = Op::Pool {
                kind: crate::ir::PoolKind::Max,
                window: crate::ir::Window::valid([h, w]),
            };
            node.inputs.truncate(1);
            if !keepdims {
                // the pool writes [n, c, 1, 1]; a Reshape gives the output its [n, c]
                let y = node.outputs[0];
                let name = node.name.clone();
                let pooled = super::derived(g, y, "pooled", vec![n, c, 1, 1]);
                g.nodes[at].outputs[0] = pooled;
                let dims = crate::ir::Tensor::i64(vec![2], vec![n as i64, c as i64]);
                let shape = g.add_constant(&format!("{name}_shape"), dims);
                let reshape = crate::ir::Node {
                    name: format!("{name}_reshape"),
                    op: Op::Reshape { allowzero: false },
                    inputs: vec![Some(pooled), Some(shape)],
                    outputs: vec![y],
                };
                g.nodes.insert(at + 1, reshape);
                i += 1;
            }
            count += 1;
            continue;
        }
        let node = &g.nodes[at];
        if let (Op::GlobalMaxPool, Some(x)) = (&node.op, node.input(0))
            && let &[_, _, h, w] = &g.value(x).shape[..]
        {
            // the max over H and W is a max pool whose window is the whole image
            g.nodes[at].op = Op::Pool {
                kind: crate::ir::PoolKind::Max,
                window: crate::ir::Window::valid([h, w]),
            };
            count += 1;
            continue;
        }
        let Op::ReduceMean { keepdims, .. } = node.op else {
            continue;
        };
        if reduces_hw(g, node) {
            let node = &mut g.nodes[at];
            node.op = Op::GlobalAvgPool { keepdims };
            node.inputs.truncate(1);
            count += 1;
        }
    }
    Ok(count)
}

/// `Some(keepdims)` when `node` is a ReduceMax over exactly H and W of a 4-D tensor.
fn max_over_hw(g: &Graph, node: &crate::ir::Node) -> Option<bool> {
    match node.op {
        Op::ReduceMax { keepdims, .. } if reduces_hw(g, node) => Some(keepdims),
        _ => None,
    }
}

/// Whether a ReduceMean or ReduceMax node reduces exactly H and W of a 4-D tensor (its axes a
/// constant).
fn reduces_hw(g: &Graph, node: &crate::ir::Node) -> bool {
    let (Some(x), Some(a)) = (node.input(0), node.input(1)) else {
        return false;
    };
    let rank = g.value(x).shape.len() as i64;
    let Some(mut axes) = g.constant(a).map(|t| t.to_i64_vec()) else {
        return false;
    };
    for a in &mut axes {
        if *a < 0 {
            *a += rank;
        }
    }
    axes.sort_unstable();
    rank == 4 && axes == [2, 3]
}

/// A float Div by a constant becomes a Mul by its reciprocal (within one rounding of f32), so
/// the binary family, which multiplies, is its one home. Divisors with a zero or a
/// non-finite reciprocal stay a Div.
pub fn div_by_constant(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let n = &g.nodes[i];
        let (Op::Binary(crate::ir::Binary::Div), Some(d)) = (&n.op, n.input(1)) else {
            continue;
        };
        let Some(t) = g.constant(d).filter(|t| t.dtype() == crate::ir::DType::F32) else {
            continue;
        };
        let inv: Vec<f32> = t.to_f32_vec().iter().map(|v| 1.0 / v).collect();
        if inv.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let shape = t.shape.clone();
        let name = format!("{}_reciprocal", n.name);
        let c = g.add_constant(&name, Tensor::f32(shape, inv));
        let node = &mut g.nodes[i];
        node.op = Op::Binary(crate::ir::Binary::Mul);
        node.inputs[1] = Some(c);
        count += 1;
    }
    Ok(count)
}

/// Removes nodes none of whose outputs is used by another node or is a graph output.
pub fn dead_code(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    loop {
        let before = g.nodes.len();
        let used: std::collections::HashSet<_> = g
            .nodes
            .iter()
            .flat_map(|n| n.inputs.iter().flatten().copied())
            .chain(g.outputs.iter().copied())
            .collect();
        g.nodes
            .retain(|n| n.outputs.iter().any(|o| used.contains(o)));
        if g.nodes.len() == before {
            return Ok(count);
        }
        count += before - g.nodes.len();
    }
}
