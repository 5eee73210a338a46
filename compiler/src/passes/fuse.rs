//! Rewrites that merge a node into its neighbour: Pad into the window of the next Conv or
//! AveragePool, BatchNormalization into the Conv before it (one that has none becomes a
//! depthwise 1x1 Conv), a Mul or Add by per-channel constants into the Conv before it (a
//! BatchNormalization written out), and Relu/Clip into the Conv as its activation.

use super::sole_consumer;
use crate::error::Result;
use crate::ir::{Activation, Binary, Graph, Op, PadMode, PoolKind, Tensor, Window};

/// Zero padding of an NCHW tensor's C, H and W (non-negative, none along N), as
/// ([before, after] channels, [top, left, bottom, right]).
fn zero_pads(g: &Graph, node: usize) -> Option<([usize; 2], [usize; 4])> {
    let n = &g.nodes[node];
    if n.op
        != (Op::Pad {
            mode: PadMode::Constant,
        })
        || n.input(3).is_some()
    {
        return None;
    }
    let x = g.value(n.input(0)?);
    if x.shape.len() != 4 {
        return None;
    }
    let pads = g.constant(n.input(1)?)?.to_i64_vec();
    let value = match n.input(2) {
        Some(v) => g.constant(v)?.to_f32_vec().first().copied().unwrap_or(0.0),
        None => 0.0,
    };
    if value != 0.0
        || pads.len() != 8
        || pads.iter().any(|&p| p < 0)
        || pads[0] != 0
        || pads[4] != 0
    {
        return None;
    }
    let p = |k: usize| pads[k] as usize;
    Some(([p(1), p(5)], [p(2), p(3), p(6), p(7)]))
}

/// Zero padding of only H and W (non-negative), as [top, left, bottom, right].
fn spatial_zero_pads(g: &Graph, node: usize) -> Option<[usize; 4]> {
    zero_pads(g, node)
        .filter(|(channels, _)| *channels == [0, 0])
        .map(|(_, spatial)| spatial)
}

/// Folds a zero Pad into the following Conv, or AveragePool that counts padding (where zeros
/// from a Pad and implicit padding are the same thing), or MaxPool of a tensor that cannot be
/// negative (Keras' ZeroPadding2D before ResNet's and DenseNet's stem pool, after a ReLU: a zero
/// never wins over the window's values where implicit padding is never read). A zero Pad of H
/// and W left is a depthwise 1x1 Conv of weight 1 with those pads, which writes zeros where it
/// reads only padding (NASNet's pads before a MaxPool of values of either sign).
pub fn fold_pad(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    let nonneg = crate::ir::sign::non_negative_values(g);
    while i < g.nodes.len() {
        let Some(extra) = spatial_zero_pads(g, i) else {
            i += 1;
            continue;
        };
        let out = g.nodes[i].outputs[0];
        let Some(c) = sole_consumer(g, out) else {
            i += 1;
            continue;
        };
        let foldable = match &g.nodes[c].op {
            Op::Conv { .. } => g.nodes[c].input(0) == Some(out),
            Op::Pool {
                kind:
                    PoolKind::Average {
                        count_include_pad: true,
                    },
                window,
            } => !window.ceil_mode,
            Op::Pool {
                kind: PoolKind::Max,
                window,
            } => {
                // every window keeps a value of its own, so implicit padding is never its max
                let small = (0..4).all(|k| window.pads[k] + extra[k] < window.kernel[k % 2]);
                !window.ceil_mode
                    && window.dilations == [1, 1]
                    && small
                    && g.nodes[i].input(0).is_some_and(|x| nonneg[x.0])
            }
            _ => false,
        };
        if !foldable {
            i += 1;
            continue;
        }
        let input = g.nodes[i].input(0);
        match &mut g.nodes[c].op {
            Op::Conv { window, .. } | Op::Pool { window, .. } => {
                for k in 0..4 {
                    window.pads[k] += extra[k];
                }
            }
            _ => {}
        }
        g.nodes[c].inputs[0] = input;
        g.nodes.remove(i);
        count += 1;
    }
    Ok(count + pads_to_depthwise(g) + channel_pads_to_conv(g))
}

/// Each zero Pad of only H and W that [`fold_pad`] left becomes a depthwise 1x1 Conv of weight
/// 1 and bias 0 with the Pad's pads: exactly the padded tensor.
fn pads_to_depthwise(g: &mut Graph) -> usize {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let Some(pads) = spatial_zero_pads(g, i) else {
            continue;
        };
        let x = g.nodes[i].input(0).expect("spatial_zero_pads checked it");
        if g.value(x).dtype != crate::ir::DType::F32 {
            continue;
        }
        let c = g.value(x).shape[1];
        let name = g.nodes[i].name.clone();
        let w = g.add_constant(
            &format!("{name}_identity"),
            Tensor::f32(vec![c, 1, 1, 1], vec![1.0; c]),
        );
        let n = &mut g.nodes[i];
        n.op = Op::Conv {
            window: Window {
                pads,
                ..Window::valid([1, 1])
            },
            group: c,
            activation: None,
        };
        n.inputs = vec![Some(x), Some(w)];
        count += 1;
    }
    count
}

/// Each zero Pad along the channels (MediaPipe's `channel_padding` before a residual Add, with
/// or without H and W pads) becomes a 1x1 Conv whose weights copy input channel `k` to output
/// channel `before + k` and leave the padded channels all zero, with the Pad's H and W pads:
/// exactly the padded tensor, through the one convolution family (a zero-weight channel is its
/// bias, 0). It costs C_out x C_in MACs a pixel where a copy would cost none; the pads seen are a
/// few channels on small tensors.
fn channel_pads_to_conv(g: &mut Graph) -> usize {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let Some(([before, after], pads)) = zero_pads(g, i) else {
            continue;
        };
        if before + after == 0 {
            continue;
        }
        let x = g.nodes[i].input(0).expect("zero_pads checked it");
        if g.value(x).dtype != crate::ir::DType::F32 {
            continue;
        }
        let c = g.value(x).shape[1];
        let out = before + c + after;
        let mut w = vec![0.0; out * c];
        for k in 0..c {
            w[(before + k) * c + k] = 1.0;
        }
        let name = g.nodes[i].name.clone();
        let w = g.add_constant(
            &format!("{name}_channel_pad"),
            Tensor::f32(vec![out, c, 1, 1], w),
        );
        let n = &mut g.nodes[i];
        n.op = Op::Conv {
            window: Window {
                pads,
                ..Window::valid([1, 1])
            },
            group: 1,
            activation: None,
        };
        n.inputs = vec![Some(x), Some(w)];
        count += 1;
    }
    count
}

/// For a Conv or ConvTranspose without a fused activation and with 4-D weights `w`: the output
/// channel that weight element `at` belongs to (OIHW for Conv; `[C_in, C_out / group, kH, kW]`
/// for ConvTranspose, so a group's input channels share its block of output channels).
fn output_channel_of(op: &Op, w: Option<&Tensor>) -> Option<impl Fn(usize) -> usize + use<>> {
    let w = w?;
    let &[c, mg, kh, kw] = &w.shape[..] else {
        return None;
    };
    let (per_out, transposed_group) = match op {
        Op::Conv {
            activation: None, ..
        } => (mg * kh * kw, None),
        Op::ConvTranspose {
            activation: None,
            group,
            ..
        } => (kh * kw, Some(((c / group).max(1), mg))),
        _ => return None,
    };
    Some(move |at: usize| match transposed_group {
        None => at / per_out,
        Some((cg, mg)) => {
            let (ch, mo) = (at / per_out / mg, at / per_out % mg);
            ch / cg * mg + mo
        }
    })
}

/// A BatchNormalization's scale, bias, mean and variance when all four are constants.
fn batch_norm_params(g: &Graph, bn: &crate::ir::Node) -> Option<Vec<Vec<f32>>> {
    (1..5)
        .map(|k| {
            bn.input(k)
                .and_then(|v| g.constant(v))
                .map(Tensor::to_f32_vec)
        })
        .collect()
}

/// Folds an inference BatchNormalization into the Conv or ConvTranspose that feeds it:
/// w' = w * s / sqrt(var + eps), b' = (b - mean) * s / sqrt(var + eps) + beta.
pub fn fold_batch_norm(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let Op::BatchNorm { epsilon } = g.nodes[i].op else {
            i += 1;
            continue;
        };
        let bn = &g.nodes[i];
        let params = batch_norm_params(g, bn);
        let conv = bn
            .input(0)
            .and_then(|x| g.producer(x).filter(|_| sole_consumer(g, x) == Some(i)));
        let (Some(p), Some(c)) = (params, conv) else {
            i += 1;
            continue;
        };
        let Some(FoldableConv {
            w,
            mut wv,
            mut bv,
            channel_of,
        }) = foldable_conv(g, c)
        else {
            i += 1;
            continue;
        };
        let m = bv.len();
        let k: Vec<f32> = (0..m)
            .map(|o| p[0][o] / (p[3][o] + epsilon).sqrt())
            .collect();
        for (at, x) in wv.iter_mut().enumerate() {
            *x *= k[channel_of(at)];
        }
        for o in 0..m {
            bv[o] = (bv[o] - p[2][o]) * k[o] + p[1][o];
        }
        refold(g, c, i, &w.shape, wv, bv, "bn");
        count += 1;
    }
    Ok(count)
}

/// Folds a Mul by a constant, or an Add or Sub of one, that alone reads a Conv's (or
/// ConvTranspose's) output into its weights and bias, when the constant holds one value per
/// output channel (`[C, 1, 1]`, `[1, C, 1, 1]`) or a single one: the
/// BatchNormalization that converters from TensorFlow (tf2onnx) write out as `x * s + t`.
/// `y = conv(x) * s` is the convolution with weights `w * s` and bias `b * s`; `conv(x) + t`
/// (or `- t`) the one with bias `b + t` (`b - t`).
pub fn fold_affine(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        match affine_fold(g, i) {
            Some(()) => count += 1,
            None => i += 1,
        }
    }
    Ok(count)
}

/// [`fold_affine`] at node `i`; `None` when it does not apply (the graph untouched).
fn affine_fold(g: &mut Graph, i: usize) -> Option<()> {
    let n = &g.nodes[i];
    let Op::Binary(op @ (Binary::Mul | Binary::Add | Binary::Sub)) = n.op else {
        return None;
    };
    let out = n.outputs[0];
    // the convolution's output and the constant, in either order (Sub: the constant second)
    let (x, k) = match (n.input(0)?, n.input(1)?) {
        (a, b) if g.constant(b).is_some() => (a, b),
        (a, b) if g.constant(a).is_some() && op != Binary::Sub => (b, a),
        _ => return None,
    };
    let c = g.producer(x).filter(|_| sole_consumer(g, x) == Some(i))?;
    let FoldableConv {
        w,
        mut wv,
        mut bv,
        channel_of,
    } = foldable_conv(g, c)?;
    let shape = &g.value(x).shape;
    if shape.len() != 4 || g.value(out).shape != *shape {
        return None;
    }
    let m = shape[1];
    // one value per output channel, or one for all
    let kt = g.constant(k)?;
    let ks = &kt.shape;
    // (a `[C]` vector broadcasts along W in NCHW: not one per channel)
    let per_channel = match ks.len() {
        _ if kt.len() == 1 && ks.len() <= 4 => false,
        3 if ks == &[m, 1, 1] => true,
        4 if ks == &[1, m, 1, 1] => true,
        _ => return None,
    };
    let kv = kt.to_f32_vec();
    let at = |o: usize| if per_channel { kv[o] } else { kv[0] };
    if bv.len() != m {
        return None;
    }
    match op {
        Binary::Mul => {
            for (a, v) in wv.iter_mut().enumerate() {
                *v *= at(channel_of(a));
            }
            for (o, b) in bv.iter_mut().enumerate() {
                *b *= at(o);
            }
        }
        Binary::Add => bv.iter_mut().enumerate().for_each(|(o, b)| *b += at(o)),
        _ => bv.iter_mut().enumerate().for_each(|(o, b)| *b -= at(o)),
    }
    refold(g, c, i, &w.shape, wv, bv, "affine");
    Some(())
}

/// A Conv or ConvTranspose without an activation whose weights (and bias, if it has one) are
/// constants: what a following per-channel map can be folded into.
struct FoldableConv<F> {
    /// the weights as they are
    w: Tensor,
    /// their values, to be rescaled
    wv: Vec<f32>,
    /// the bias (zeros when the node has none), one per output channel
    bv: Vec<f32>,
    /// the output channel of each weight element
    channel_of: F,
}

/// Node `c` as a [`FoldableConv`], or None.
fn foldable_conv(g: &Graph, c: usize) -> Option<FoldableConv<impl Fn(usize) -> usize + use<>>> {
    let cn = &g.nodes[c];
    let w = cn.input(1).and_then(|w| g.constant(w))?.clone();
    let channel_of = output_channel_of(&cn.op, Some(&w))?;
    let bv = match cn.input(2) {
        Some(b) => g.constant(b)?.to_f32_vec(),
        None => vec![0.0; channel_of(w.len() - 1) + 1],
    };
    Some(FoldableConv {
        wv: w.to_f32_vec(),
        w,
        bv,
        channel_of,
    })
}

/// Makes convolution node `c` compute with weights `wv` (of `shape`) and bias `bv` (constants
/// named after it and `tag`) and write the output of node `i`, which it replaces.
fn refold(
    g: &mut Graph,
    c: usize,
    i: usize,
    shape: &[usize],
    wv: Vec<f32>,
    bv: Vec<f32>,
    tag: &str,
) {
    let name = g.nodes[c].name.clone();
    let m = bv.len();
    let wid = g.add_constant(&format!("{name}_w_{tag}"), Tensor::f32(shape.to_vec(), wv));
    let bid = g.add_constant(&format!("{name}_b_{tag}"), Tensor::f32(vec![m], bv));
    let out = g.nodes[i].outputs[0];
    let cn = &mut g.nodes[c];
    cn.inputs = vec![cn.input(0), Some(wid), Some(bid)];
    cn.outputs = vec![out];
    g.nodes.remove(i);
}

/// Turns an inference BatchNormalization that `fold_batch_norm` left (its input is not a Conv's
/// alone: a Concat's, as in DenseNet, a graph input, a tensor with other readers) into the
/// per-channel affine map it is, a depthwise 1x1 Conv: weight s / sqrt(var + eps) and bias
/// beta - mean * s / sqrt(var + eps) per channel. Only for NCHW inputs with constant parameters.
pub fn batch_norm_to_depthwise(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let Op::BatchNorm { epsilon } = g.nodes[i].op else {
            continue;
        };
        let n = &g.nodes[i];
        let params = batch_norm_params(g, n);
        let (Some(p), Some(x), 1) = (params, n.input(0), n.outputs.len()) else {
            continue;
        };
        let shape = &g.value(x).shape;
        let c = match shape.as_slice() {
            [_, c, _, _] if p.iter().all(|v| v.len() == *c) => *c,
            _ => continue,
        };
        let k: Vec<f32> = (0..c)
            .map(|o| p[0][o] / (p[3][o] + epsilon).sqrt())
            .collect();
        let b: Vec<f32> = (0..c).map(|o| p[1][o] - p[2][o] * k[o]).collect();
        let name = n.name.clone();
        let w = g.add_constant(&format!("{name}_scale"), Tensor::f32(vec![c, 1, 1, 1], k));
        let b = g.add_constant(&format!("{name}_shift"), Tensor::f32(vec![c], b));
        let n = &mut g.nodes[i];
        n.op = Op::Conv {
            window: Window::valid([1, 1]),
            group: c,
            activation: None,
        };
        n.inputs = vec![Some(x), Some(w), Some(b)];
        count += 1;
    }
    Ok(count)
}

/// Makes a Relu, or a Clip with constant bounds, that alone reads a Conv's (or ConvTranspose's)
/// output its activation.
pub fn fuse_activation(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let act = {
            let n = &g.nodes[i];
            let bound = |k: usize, default: f32| match n.input(k) {
                None => Some(default),
                Some(v) => g.constant(v).and_then(|t| t.to_f32_vec().first().copied()),
            };
            match n.op {
                Op::Unary(crate::ir::Unary::Relu) => Some(Activation::Relu),
                Op::Clip => match (bound(1, f32::NEG_INFINITY), bound(2, f32::INFINITY)) {
                    (Some(min), Some(max)) if min == 0.0 && max == f32::INFINITY => {
                        Some(Activation::Relu)
                    }
                    (Some(min), Some(max)) if min <= max => Some(Activation::Clip { min, max }),
                    _ => None,
                },
                _ => None,
            }
        };
        let x = g.nodes[i].input(0);
        let conv = x.and_then(|x| g.producer(x).filter(|_| sole_consumer(g, x) == Some(i)));
        let (Some(act), Some(c)) = (act, conv) else {
            i += 1;
            continue;
        };
        if !matches!(
            g.nodes[c].op,
            Op::Conv {
                activation: None,
                ..
            } | Op::ConvTranspose {
                activation: None,
                ..
            }
        ) || g.value(g.nodes[i].outputs[0]).dtype != crate::ir::DType::F32
        {
            i += 1;
            continue;
        }
        let out = g.nodes[i].outputs[0];
        if let Op::Conv { activation, .. } | Op::ConvTranspose { activation, .. } =
            &mut g.nodes[c].op
        {
            *activation = Some(act);
        }
        g.nodes[c].outputs = vec![out];
        g.nodes.remove(i);
        count += 1;
    }
    Ok(count)
}
