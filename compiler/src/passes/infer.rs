//! Shape inference with constant folding, in one walk over the nodes in topological order.
//!
//! A node whose inputs are all constants (or a Shape of a value whose shape is known) is evaluated
//! by the float interpreter and becomes a constant; this is what turns exporters'
//! Shape/Gather/Unsqueeze/Concat chains into the constant shapes Reshape needs. Every other node gets
//! its output shapes from `ir::shape`, with shape-dependent attributes (auto_pad, kernel size)
//! resolved into explicit ones.

use crate::error::{Error, Result};
use crate::interp;
use crate::ir::shape::{self, Arg};
use crate::ir::{Graph, Op};

/// Gives every value a static shape and folds all constant subgraphs.
pub fn infer_and_fold(g: &mut Graph) -> Result<()> {
    let mut kept = Vec::with_capacity(g.nodes.len());
    for mut node in std::mem::take(&mut g.nodes) {
        let node_err = |msg: String, node: &crate::ir::Node| Error::Node {
            file: g.source.clone(),
            node: node.name.clone(),
            op: node.op.name().into(),
            msg,
        };
        let all_const = node
            .inputs
            .iter()
            .flatten()
            .all(|&id| g.value(id).constant.is_some());
        let shape_range = match node.op {
            Op::Shape { start, end } => Some((start, end)),
            _ => None,
        };
        if all_const || shape_range.is_some() {
            let tensors: Vec<_> = if let Some((start, end)) = shape_range {
                // Shape needs only the (static) shape of its input, not its data.
                let v = g.value(
                    node.inputs[0].ok_or_else(|| node_err("input 0 is missing".into(), &node))?,
                );
                let (s, e) = shape::shape_range(v.shape.len(), start, end);
                let dims: Vec<i64> = v.shape[s..e].iter().map(|&d| d as i64).collect();
                vec![crate::ir::Tensor::i64(vec![dims.len()], dims)]
            } else {
                let args: Vec<_> = node
                    .inputs
                    .iter()
                    .map(|id| id.and_then(|id| g.value(id).constant.as_ref()))
                    .collect();
                interp::eval(&node.op, &args).map_err(|m| node_err(m, &node))?
            };
            for (&id, t) in node.outputs.iter().zip(tensors) {
                let v = g.value_mut(id);
                v.shape = t.shape.clone();
                v.dtype = t.dtype();
                v.constant = Some(t);
            }
            continue;
        }
        let args: Vec<Option<Arg<'_>>> = node
            .inputs
            .iter()
            .map(|id| {
                id.map(|id| {
                    let v = g.value(id);
                    Arg {
                        shape: &v.shape,
                        dtype: v.dtype,
                        data: v.constant.as_ref(),
                    }
                })
            })
            .collect();
        let resolved = shape::resolve_op(&node.op, &args).map_err(|m| node_err(m, &node))?;
        let outs = shape::infer(&resolved, &args).map_err(|m| node_err(m, &node))?;
        node.op = resolved;
        for (&id, (s, dt)) in node.outputs.iter().zip(outs) {
            let v = g.value_mut(id);
            v.shape = s;
            v.dtype = dt;
        }
        kept.push(node);
    }
    g.nodes = kept;
    g.compact();
    Ok(())
}
