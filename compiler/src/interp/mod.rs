//! The float interpreter: runs a graph on f32 tensors, one node at a time in topological order.
//!
//! It is written plainly and is the reference the quantizer calibrates against, so correctness
//! beats speed everywhere. Output shapes come from `ir::shape`, the same code that gives the graph
//! its static shapes.

mod conv;
mod resize;
mod tensor_ops;
pub use tensor_ops::transpose;

pub use conv::{ConvShapes, gemm_conv_into, valid_range};
pub use resize::tap as resize_tap;
pub use tensor_ops::{broadcast_index, unary_f32};

use crate::error::{Error, Result};
use crate::ir::shape::{self, Arg};
use crate::ir::{Graph, Node, Op, Tensor, ValueId};

/// The axes a ReduceMean or ReduceMax of `x` reduces, sorted (its `axes` input, all of them when
/// it has none), or None when it is the identity (no axes and `noop_with_empty_axes`).
fn reduced_axes(
    args: &[Option<shape::Arg>],
    x: &Tensor,
    noop_with_empty_axes: bool,
) -> Result<Option<Vec<usize>>, String> {
    let rank = x.shape.len();
    let axes = shape::const_ints(args, 1, "axes")?.unwrap_or_default();
    if axes.is_empty() && noop_with_empty_axes {
        return Ok(None);
    }
    let mut a: Vec<usize> = if axes.is_empty() {
        (0..rank).collect()
    } else {
        axes.iter()
            .map(|&v| shape::normalize_axis(v, rank))
            .collect::<Result<_, _>>()?
    };
    a.sort_unstable();
    Ok(Some(a))
}

/// Evaluates one operator on concrete inputs. Errors are plain messages; callers add the node.
pub fn eval(op: &Op, inputs: &[Option<&Tensor>]) -> Result<Vec<Tensor>, String> {
    let args: Vec<Option<Arg<'_>>> = inputs
        .iter()
        .map(|t| {
            t.map(|t| Arg {
                shape: &t.shape,
                dtype: t.dtype(),
                data: Some(t),
            })
        })
        .collect();
    let op = shape::resolve_op(op, &args)?;
    let out_shapes = shape::infer(&op, &args)?;
    let out = &out_shapes[0].0;
    let x = inputs
        .first()
        .copied()
        .flatten()
        .ok_or("input 0 is missing")?;
    let t = match compute(&op, x, inputs, &args, out)? {
        Some(t) => t,
        None => rearrange(&op, x, inputs, &args, out)?,
    };
    Ok(vec![t])
}

/// The operators that compute new values (convolutions, pools, matrix products, elementwise
/// functions, reductions, resizes); None for the others, which [`rearrange`] evaluates.
fn compute(
    op: &Op,
    x: &Tensor,
    inputs: &[Option<&Tensor>],
    args: &[Option<Arg<'_>>],
    out: &[usize],
) -> Result<Option<Tensor>, String> {
    let input = |i: usize| inputs.get(i).copied().flatten();
    Ok(Some(match op {
        Op::Conv {
            window,
            group,
            activation,
        } => {
            let w = input(1).ok_or("weights are missing")?;
            let mut y = conv::conv2d(x, w, input(2), window, *group, [out[2], out[3]]);
            if let Some(act) = activation {
                tensor_ops::apply_in_place(&mut y, |v| act.apply(v));
            }
            y
        }
        Op::ConvTranspose {
            window,
            group,
            activation,
            ..
        } => {
            let w = input(1).ok_or("weights are missing")?;
            let mut y = conv::conv_transpose2d(x, w, input(2), window, *group, [out[2], out[3]]);
            if let Some(act) = activation {
                tensor_ops::apply_in_place(&mut y, |v| act.apply(v));
            }
            y
        }
        Op::Pool { kind, window } => conv::pool2d(x, *kind, window, [out[2], out[3]]),
        Op::GlobalMaxPool => conv::global_max_pool(x),
        Op::Gemm {
            alpha,
            beta,
            trans_a,
            trans_b,
        } => conv::gemm(
            x,
            input(1).ok_or("B is missing")?,
            input(2),
            *alpha,
            *beta,
            *trans_a,
            *trans_b,
        ),
        Op::MatMul => conv::matmul(x, input(1).ok_or("B is missing")?, out),
        Op::BatchNorm { epsilon } => {
            let p = |i| input(i).map(Tensor::to_f32_vec).unwrap_or_default();
            tensor_ops::batch_norm(x, &p(1), &p(2), &p(3), &p(4), *epsilon)
        }
        Op::Unary(u) => tensor_ops::map_f32(x, |v| tensor_ops::unary_f32(u, v)),
        Op::Clip => {
            let bound = |i| {
                shape::const_floats(args, i, "bound").map(|b| b.and_then(|b| b.first().copied()))
            };
            tensor_ops::clip(x, bound(1)?, bound(2)?)
        }
        Op::Binary(b) => tensor_ops::binary(*b, x, input(1).ok_or("B is missing")?, out),
        Op::GlobalAvgPool { .. } => tensor_ops::reduce_mean(x, &[2, 3], out),
        Op::ReduceMean {
            noop_with_empty_axes,
            ..
        } => match reduced_axes(args, x, *noop_with_empty_axes)? {
            Some(a) => tensor_ops::reduce_mean(x, &a, out),
            None => x.clone(),
        },
        Op::ReduceMax {
            noop_with_empty_axes,
            ..
        } => match reduced_axes(args, x, *noop_with_empty_axes)? {
            Some(a) => tensor_ops::reduce_max(x, &a, out),
            None => x.clone(),
        },
        Op::Concat { axis } => {
            let all: Vec<&Tensor> = inputs.iter().flatten().copied().collect();
            tensor_ops::concat(&all, shape::normalize_axis(*axis, x.shape.len())?, out)
        }
        Op::Resize {
            mode,
            coord,
            nearest,
        } => {
            let (_, scales) = shape::resize_output(&x.shape, args)?;
            resize::resize(x, *mode, *coord, *nearest, &scales, out)
        }
        Op::Softmax { axis, coerce_2d } => {
            tensor_ops::softmax(x, shape::normalize_axis(*axis, x.shape.len())?, *coerce_2d)
        }
        _ => return Ok(None),
    }))
}

/// The operators that move, select or convert values (layouts, pads, shapes, gathers, slices,
/// casts, quantize and dequantize, constants).
fn rearrange(
    op: &Op,
    x: &Tensor,
    inputs: &[Option<&Tensor>],
    args: &[Option<Arg<'_>>],
    out: &[usize],
) -> Result<Tensor, String> {
    let input = |i: usize| inputs.get(i).copied().flatten();
    Ok(match op {
        Op::Transpose { perm } => tensor_ops::transpose(x, perm, out),
        Op::Pad { mode } => {
            let pads = shape::pad_amounts(&x.shape, args)?;
            let value = shape::const_floats(args, 2, "constant_value")?
                .and_then(|v| v.first().copied())
                .unwrap_or(0.0);
            tensor_ops::pad(x, &pads, *mode, value, out)?
        }
        Op::Reshape { .. } | Op::Flatten { .. } | Op::Squeeze | Op::Unsqueeze | Op::Identity => {
            x.reshaped(out.to_vec())
        }
        Op::Shape { start, end } => {
            let (s, e) = shape::shape_range(x.shape.len(), *start, *end);
            let dims = x.shape.get(s..e).unwrap_or(&[]);
            Tensor::i64(out.to_vec(), dims.iter().map(|&d| d as i64).collect())
        }
        Op::Gather { axis } => tensor_ops::gather(
            x,
            input(1).ok_or("indices are missing")?,
            shape::normalize_axis(*axis, x.shape.len())?,
            out,
        )?,
        Op::Slice => tensor_ops::slice(x, &shape::slice_ranges(&x.shape, args)?),
        Op::SplitPart {
            axis,
            index,
            parts,
            sizes,
        } => tensor_ops::slice(
            x,
            &shape::split_part_ranges(&x.shape, *axis, *index, *parts, sizes.as_deref())?,
        ),
        Op::GatherChannels { indices } => tensor_ops::gather_channels(x, indices),
        Op::Cast { to } => tensor_ops::cast(x, *to),
        Op::QuantizeLinear { axis, lo, hi } => {
            let a = shape::normalize_axis(*axis, x.shape.len())?;
            let s = input(1).ok_or("scale is missing")?;
            tensor_ops::quantize_linear(x, s, input(2), a, (*lo, *hi))
        }
        Op::DequantizeLinear { axis } => {
            let a = shape::normalize_axis(*axis, x.shape.len())?;
            let s = input(1).ok_or("scale is missing")?;
            tensor_ops::dequantize_linear(x, s, input(2), a)
        }
        Op::ConstantOfShape { value, dtype } => tensor_ops::cast(
            &Tensor::f32(out.to_vec(), vec![*value; crate::ir::numel(out)]),
            *dtype,
        ),
        _ => {
            return Err(format!(
                "internal error: {} has no float evaluation (please report)",
                op.name()
            ));
        }
    })
}

fn node_error(graph: &Graph, node: &Node, msg: String) -> Error {
    Error::Node {
        file: graph.source.clone(),
        node: node.name.clone(),
        op: node.op.name().into(),
        msg,
    }
}

/// Runs the graph on `inputs` (one tensor per graph input, in order) and returns the outputs.
/// `observe` sees every node output as it is computed (the calibrator's hook).
pub fn run_observed(
    graph: &Graph,
    inputs: &[Tensor],
    mut observe: impl FnMut(ValueId, &Tensor),
) -> Result<Vec<Tensor>> {
    if inputs.len() != graph.inputs.len() {
        return Err(Error::Usage(format!(
            "the graph has {} inputs, {} were given",
            graph.inputs.len(),
            inputs.len()
        )));
    }
    // computed values only: constants are read from the graph where they are (not copied per run)
    let mut env: Vec<Option<Tensor>> = vec![None; graph.values.len()];
    let value_of = |env: &[Option<Tensor>], id: ValueId| -> Option<Tensor> {
        graph
            .value(id)
            .constant
            .clone()
            .or_else(|| env[id.0].clone())
    };
    for (&id, t) in graph.inputs.iter().zip(inputs) {
        let v = graph.value(id);
        if t.shape != v.shape {
            return Err(Error::Usage(format!(
                "input '{}' has shape {:?}, the graph expects {:?}",
                v.name, t.shape, v.shape
            )));
        }
        env[id.0] = Some(t.clone());
    }
    // last use of each value, so intermediate tensors are freed as soon as they are dead
    let mut last_use = vec![usize::MAX; graph.values.len()];
    for (i, node) in graph.nodes.iter().enumerate() {
        for id in node.inputs.iter().flatten() {
            last_use[id.0] = i;
        }
    }
    for (i, node) in graph.nodes.iter().enumerate() {
        let args: Vec<Option<&Tensor>> = node
            .inputs
            .iter()
            .map(|id| id.and_then(|id| graph.value(id).constant.as_ref().or(env[id.0].as_ref())))
            .collect();
        if node
            .inputs
            .iter()
            .zip(&args)
            .any(|(id, a)| id.is_some() && a.is_none())
        {
            return Err(node_error(
                graph,
                node,
                "an input was not computed before this node".into(),
            ));
        }
        let outs = eval(&node.op, &args).map_err(|m| node_error(graph, node, m))?;
        for (&id, t) in node.outputs.iter().zip(outs) {
            observe(id, &t);
            env[id.0] = Some(t);
        }
        for id in node.inputs.iter().flatten() {
            if last_use[id.0] == i && graph.value(*id).constant.is_none() && !graph.is_output(*id) {
                env[id.0] = None;
            }
        }
    }
    graph
        .outputs
        .iter()
        .map(|id| {
            value_of(&env, *id).ok_or_else(|| {
                Error::Usage(format!(
                    "output '{}' was not computed",
                    graph.value(*id).name
                ))
            })
        })
        .collect()
}

/// Runs the graph on `inputs` and returns its outputs.
pub fn run(graph: &Graph, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
    run_observed(graph, inputs, |_, _| {})
}
