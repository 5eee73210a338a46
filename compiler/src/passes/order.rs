//! The canonical node order: depth first from the graph outputs, each node's inputs in operand
//! order, every node after everything it reads.
//!
//! Import gives nodes in an order that depends on how the file lists them (ONNX files, TFLite's
//! execution order, a toposort's tie-breaking). The plan follows the node order (which layers are
//! neighbours to fuse, how long each tensor lives in L2), so two files of the same network must
//! reach the same order for nfc to give them the same plan: this order depends only on the
//! graph's structure.

use crate::error::Result;
use crate::ir::Graph;

/// Puts the nodes in canonical order; returns how many changed place.
pub fn canonical_order(g: &mut Graph) -> Result<usize> {
    let mut producer = vec![usize::MAX; g.values.len()];
    for (i, n) in g.nodes.iter().enumerate() {
        for o in &n.outputs {
            producer[o.0] = i;
        }
    }
    let mut placed = vec![false; g.nodes.len()];
    let mut order = Vec::with_capacity(g.nodes.len());
    // an explicit stack (node, next operand): graphs may be deeper than the call stack
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let roots: Vec<usize> = g
        .outputs
        .iter()
        .map(|o| producer[o.0])
        .chain(0..g.nodes.len()) // nodes no output needs keep a place too
        .filter(|&p| p != usize::MAX)
        .collect();
    let mut visiting = vec![false; g.nodes.len()];
    for root in roots {
        if placed[root] {
            continue;
        }
        stack.push((root, 0));
        visiting[root] = true;
        while let Some(top) = stack.last_mut() {
            let (n, k) = *top;
            let next = g.nodes[n].inputs.get(k).copied();
            match next {
                Some(input) => {
                    top.1 += 1;
                    let p = input.map_or(usize::MAX, |v| producer[v.0]);
                    // import rejects cycles; `visiting` keeps a malformed graph from looping
                    if p != usize::MAX && !placed[p] && !visiting[p] {
                        visiting[p] = true;
                        stack.push((p, 0));
                    }
                }
                None => {
                    stack.pop();
                    placed[n] = true;
                    order.push(n);
                }
            }
        }
    }
    let moved = order.iter().enumerate().filter(|&(i, &n)| i != n).count();
    let mut nodes: Vec<Option<crate::ir::Node>> =
        std::mem::take(&mut g.nodes).into_iter().map(Some).collect();
    g.nodes = order.into_iter().filter_map(|i| nodes[i].take()).collect();
    Ok(moved)
}
