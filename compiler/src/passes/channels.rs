//! Channel moves in one canonical form, `GatherChannels` (output channel `c` is input channel
//! `indices[c]`): a Split or Slice along the channels of an NCHW tensor, ShuffleNet's channel
//! shuffle (Reshape to `[N, g, C/g, H, W]`, Transpose `[0, 2, 1, 3, 4]`, Reshape back), and a
//! gather of a gather composed into one. The back end then has one family for all of them. A
//! Slice or Split along H and W becomes a depthwise convolution instead ([`spatial_slices`]).

use crate::error::Result;
use crate::ir::shape::{self, Arg};
use crate::ir::{DType, Graph, Op, ValueId};

/// Applies the rewrites; returns how many nodes changed.
pub fn gather_channels(g: &mut Graph) -> Result<usize> {
    let mut count = gathers_of_channels(g);
    for i in 0..g.nodes.len() {
        if let Some((x, indices)) = channel_range(g, i).or_else(|| shuffle(g, i)) {
            let node = &mut g.nodes[i];
            node.op = Op::GatherChannels { indices };
            node.inputs = vec![Some(x)];
            count += 1;
        }
    }
    // a gather of a gather reads the first one's input directly
    for i in 0..g.nodes.len() {
        let Op::GatherChannels { indices } = &g.nodes[i].op else {
            continue;
        };
        let Some(x) = g.nodes[i].input(0) else {
            continue;
        };
        let Some(p) = g.producer(x) else { continue };
        if let Op::GatherChannels { indices: inner } = &g.nodes[p].op {
            let composed: Vec<usize> = indices.iter().map(|&k| inner[k]).collect();
            let from = g.nodes[p].input(0);
            g.nodes[i].op = Op::GatherChannels { indices: composed };
            g.nodes[i].inputs = vec![from];
            count += 1;
        }
    }
    Ok(count)
}

/// A Gather along the channels of a 4-D float tensor by constant indices (`x[:, [2, 0]]`, or
/// `x[:, 0]` as torch.onnx writes it, Inception's input transform): one index per output channel
/// is a `GatherChannels`; a single index (a 0-D tensor) drops the axis, so it is a gather of one
/// channel and a Reshape to the Gather's shape. Returns how many it rewrote.
fn gathers_of_channels(g: &mut Graph) -> usize {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let n = &g.nodes[i];
        let (Op::Gather { axis }, Some(x), Some(k)) = (&n.op, n.input(0), n.input(1)) else {
            i += 1;
            continue;
        };
        let (xs, y) = (g.value(x).shape.clone(), n.outputs[0]);
        let on_channels = xs.len() == 4
            && g.value(x).dtype == DType::F32
            && shape::normalize_axis(*axis, 4).ok() == Some(1);
        let c = xs.get(1).copied().unwrap_or(0) as i64;
        let indices = g
            .constant(k)
            .filter(|t| on_channels && t.shape.len() <= 1)
            .map(|t| {
                t.to_i64_vec()
                    .into_iter()
                    .map(|v| if v < 0 { v + c } else { v })
                    .collect::<Vec<_>>()
            });
        let Some(indices) =
            indices.filter(|v| !v.is_empty() && v.iter().all(|&i| (0..c).contains(&i)))
        else {
            i += 1;
            continue;
        };
        let indices: Vec<usize> = indices.into_iter().map(|c| c as usize).collect();
        count += 1;
        if g.constant(k).is_some_and(|t| t.shape.len() == 1) {
            let node = &mut g.nodes[i];
            node.op = Op::GatherChannels { indices };
            node.inputs = vec![Some(x)];
            i += 1;
            continue;
        }
        let name = g.nodes[i].name.clone();
        let one = super::derived(g, x, "channel", vec![xs[0], 1, xs[2], xs[3]]);
        let dims: Vec<i64> = g.value(y).shape.iter().map(|&d| d as i64).collect();
        let dims = g.add_constant(
            &format!("{name}_shape"),
            crate::ir::Tensor::i64(vec![dims.len()], dims),
        );
        let nodes = [
            crate::ir::Node {
                name: format!("{name}_channel"),
                op: Op::GatherChannels { indices },
                inputs: vec![Some(x)],
                outputs: vec![one],
            },
            crate::ir::Node {
                name,
                op: Op::Reshape { allowzero: false },
                inputs: vec![Some(one), Some(dims)],
                outputs: vec![y],
            },
        ];
        g.nodes.splice(i..=i, nodes);
        i += 2;
    }
    count
}

/// The input and the channels a Split part or a Slice along axis 1 of a 4-D float tensor keeps.
fn channel_range(g: &Graph, i: usize) -> Option<(ValueId, Vec<usize>)> {
    let n = &g.nodes[i];
    let x = n.input(0)?;
    let xv = g.value(x);
    if xv.shape.len() != 4 || xv.dtype != DType::F32 {
        return None;
    }
    match &n.op {
        Op::SplitPart {
            axis,
            index,
            parts,
            sizes,
        } => {
            let (a, start, len) =
                shape::split_part(&xv.shape, *axis, *index, *parts, sizes.as_deref()).ok()?;
            (a == 1).then(|| (x, (start..start + len).collect()))
        }
        Op::Slice => {
            let ranges = slice_ranges(g, i)?;
            let whole = |d: usize| ranges[d] == (0, 1, xv.shape[d]);
            if !(whole(0) && whole(2) && whole(3)) {
                return None;
            }
            let (start, step, len) = ranges[1];
            Some((
                x,
                (0..len as i64)
                    .map(|k| (start + k * step) as usize)
                    .collect(),
            ))
        }
        _ => None,
    }
}

/// What a slice keeps of one axis: (start, step, count).
type AxisRange = (i64, i64, usize);

/// The (start, step, count) per axis of Slice node `i`, when its bounds are constants.
fn slice_ranges(g: &Graph, i: usize) -> Option<Vec<AxisRange>> {
    let n = &g.nodes[i];
    let args: Vec<Option<Arg<'_>>> = n
        .inputs
        .iter()
        .map(|v| {
            v.map(|v| Arg {
                shape: &g.value(v).shape,
                dtype: g.value(v).dtype,
                data: g.constant(v),
            })
        })
        .collect();
    shape::slice_ranges(&g.value(n.input(0)?).shape, &args).ok()
}

/// A Slice or Split along H and W of a 4-D float tensor (forward steps) becomes a depthwise
/// convolution with a one-hot window: output row `y` of a slice (start `a`, step `s`, `n` rows)
/// of `H` rows is input row `s * y + a`, which a window of `H - s * (n - 1)` rows at stride `s`
/// with its one weight at tap `a` reads, exactly (the other taps add zeros), and the same along
/// W. YOLOv5's Focus (`x[..., ::2, ::2]` and its three shifts) is a 2x2 window at stride 2; a
/// crop of `k` rows is a window of `k + 1` rows, so wide crops spend MACs on zeros. A Slice that
/// also keeps some of the channels is a channel gather first, then the window.
pub fn spatial_slices(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let Some((x, ranges)) = spatial_ranges(g, i) else {
            i += 1;
            continue;
        };
        let xs = g.value(x).shape.clone();
        let (start, step, kept) = ranges[1];
        let channels: Vec<usize> = (0..kept as i64)
            .map(|k| (start + k * step) as usize)
            .collect();
        let name = g.nodes[i].name.clone();
        // the channels first, as their own gather, so the window is depthwise over what is kept
        let x = if kept == xs[1] && start == 0 && step == 1 {
            x
        } else {
            let gathered = super::derived(g, x, "channels", vec![xs[0], kept, xs[2], xs[3]]);
            let gather = crate::ir::Node {
                name: format!("{name}_channels"),
                op: Op::GatherChannels { indices: channels },
                inputs: vec![Some(x)],
                outputs: vec![gathered],
            };
            g.nodes.insert(i, gather);
            i += 1;
            gathered
        };
        // per spatial axis: the window's extent, its stride and the tap that is read
        let axis = |d: usize| {
            let (start, step, n) = ranges[d];
            let step = step as usize;
            (xs[d] - step * (n - 1), step, start as usize)
        };
        let ((kh, sh, th), (kw, sw, tw)) = (axis(2), axis(3));
        let mut w = vec![0f32; kept * kh * kw];
        for ch in 0..kept {
            w[(ch * kh + th) * kw + tw] = 1.0;
        }
        let w = g.add_constant(
            &format!("{name}_window"),
            crate::ir::Tensor::f32(vec![kept, 1, kh, kw], w),
        );
        let node = &mut g.nodes[i];
        node.op = Op::Conv {
            window: crate::ir::Window {
                strides: [sh, sw],
                ..crate::ir::Window::valid([kh, kw])
            },
            group: kept,
            activation: None,
        };
        node.inputs = vec![Some(x), Some(w)];
        count += 1;
        i += 1;
    }
    Ok(count)
}

/// The input and the (start, step, count) per axis of a Slice or Split part of node `i` that
/// [`spatial_slices`] rewrites: a 4-D float tensor, the batch whole, forward steps along H and
/// W, and H or W not whole.
fn spatial_ranges(g: &Graph, i: usize) -> Option<(ValueId, Vec<AxisRange>)> {
    let n = &g.nodes[i];
    let x = n.input(0)?;
    let xs = &g.value(x).shape;
    if xs.len() != 4 || g.value(x).dtype != DType::F32 {
        return None;
    }
    let ranges = match &n.op {
        Op::Slice => slice_ranges(g, i)?,
        Op::SplitPart {
            axis,
            index,
            parts,
            sizes,
        } => shape::split_part_ranges(xs, *axis, *index, *parts, sizes.as_deref()).ok()?,
        _ => return None,
    };
    let whole = |d: usize| ranges[d] == (0, 1, xs[d]);
    let forward = |d: usize| ranges[d].1 > 0 && ranges[d].2 > 0;
    (whole(0) && forward(1) && forward(2) && forward(3) && !(whole(2) && whole(3)))
        .then_some((x, ranges))
}

/// The input and channel order of a shuffle ending at Reshape node `i`: `[N, C, H, W]` reshaped to
/// `[N, g, C/g, H, W]`, the two group axes swapped, reshaped back to `[N, C, H, W]`; output
/// channel `a * g + b` is input channel `b * C/g + a`. The intermediate values must have no
/// other reader.
fn shuffle(g: &Graph, i: usize) -> Option<(ValueId, Vec<usize>)> {
    let back = &g.nodes[i];
    if !matches!(back.op, Op::Reshape { .. }) {
        return None;
    }
    let t_out = back.input(0)?;
    let t = g.producer(t_out)?;
    let Op::Transpose { perm } = &g.nodes[t].op else {
        return None;
    };
    let r_out = g.nodes[t].input(0)?;
    let r = g.producer(r_out)?;
    if !matches!(g.nodes[r].op, Op::Reshape { .. }) || perm != &[0, 2, 1, 3, 4] {
        return None;
    }
    let x = g.nodes[r].input(0)?;
    let (xs, mid, out) = (
        &g.value(x).shape,
        &g.value(r_out).shape,
        &g.value(back.outputs[0]).shape,
    );
    let sole = |v: ValueId| g.consumers(v).len() == 1 && !g.is_output(v);
    if xs.len() != 4
        || out != xs
        || g.value(x).dtype != DType::F32
        || !sole(r_out)
        || !sole(t_out)
        || mid.len() != 5
        || mid[0] != xs[0]
        || mid[1] * mid[2] != xs[1]
        || mid[3..] != xs[2..]
    {
        return None;
    }
    let (groups, per) = (mid[1], mid[2]);
    Some((
        x,
        (0..xs[1])
            .map(|j| (j % groups) * per + j / groups)
            .collect(),
    ))
}
