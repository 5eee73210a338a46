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

/// ReduceMean over exactly H and W of a 4-D tensor becomes `GlobalAvgPool`; GlobalMaxPool a
/// MaxPool whose window is the whole image (so the pool family is its one home).
pub fn global_pool(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let node = &g.nodes[i];
        if let (Op::GlobalMaxPool, Some(x)) = (&node.op, node.input(0))
            && let &[_, _, h, w] = &g.value(x).shape[..]
        {
            // the max over H and W is a max pool whose window is the whole image
            g.nodes[i].op = Op::Pool {
                kind: crate::ir::PoolKind::Max,
                window: crate::ir::Window::valid([h, w]),
            };
            count += 1;
            continue;
        }
        let Op::ReduceMean { keepdims, .. } = node.op else {
            continue;
        };
        let Some(x) = node.input(0) else { continue };
        let rank = g.value(x).shape.len();
        let axes = node
            .input(1)
            .and_then(|a| g.constant(a))
            .map(|t| t.to_i64_vec());
        let Some(mut axes) = axes else { continue };
        for a in &mut axes {
            if *a < 0 {
                *a += rank as i64;
            }
        }
        axes.sort_unstable();
        if rank == 4 && axes == [2, 3] {
            let node = &mut g.nodes[i];
            node.op = Op::GlobalAvgPool { keepdims };
            node.inputs.truncate(1);
            count += 1;
        }
    }
    Ok(count)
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
