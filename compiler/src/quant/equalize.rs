//! Range equalization: per-channel positive scales moved from activations into weights, so that
//! every channel of a per-tensor-quantized activation uses the tensor's range.
//!
//! A convolution's output channel `c` may be multiplied by any `s_c > 0` (its weight row and
//! bias times `s_c`) if every reader of that channel undoes it: a convolution divides its weights
//! of input channel `c` by `s_c`. Between the two the channel may pass through operators that
//! commute with a positive per-channel scale: ReLU, pools, Resize, Reshape that keeps the channel
//! axis, channel gathers, Concat (each input keeps its own channels' scales), a Mul by an unscaled
//! tensor (the squeeze-excitation gate), an Add of two operands that carry the same scales (the
//! residual after the gate). Anything else (Sigmoid, a clamp at a fixed bound, a graph output)
//! pins the channels that reach it to scale 1. This is cross-layer equalization (Nagel et al.
//! 2019) carried through to the activations and across concat branches, which is where a
//! per-tensor scale costs most: a narrow branch of a concat is quantized with the widest branch's
//! step.
//!
//! The scales come from the calibration statistics: channel `c` of tie group `G` (the tensors
//! sharing one scale, `quantize::tie_groups`) is scaled towards the group's range,
//! `s_c = (R_G / r_c)^alpha`, at most [`MAX_SCALE`]. Scaling a narrow channel up costs precision
//! in the readers' weights (they are quantized per output channel, so a column divided by `s_c`
//! gets fewer codes), so `alpha` is measured rather than assumed: [`equalize`] quantizes the
//! graph for each candidate and keeps the one whose output SQNR over the calibration samples is
//! best (alpha 0 is the graph as it was). The float graph's outputs are unchanged up to f32
//! rounding; its intermediate tensors are the scaled ones.

use std::collections::{BTreeMap, BTreeSet};

use rayon::prelude::*;

use super::calibrate::{self, Method, Sample};
use super::quantize::{QuantOptions, quantize, tie_group_of};
use super::{interp, report::ErrorAcc};
use crate::error::Result;
use crate::ir::{Activation, Binary, Graph, Op, PadMode, Tensor, Unary, ValueId, numel};

/// The largest scale a channel is given: beyond it a reader's weights for the channel keep too
/// few codes.
pub const MAX_SCALE: f64 = 64.0;

/// The exponents tried, in order; 0 leaves the graph as it is. (On NanoFlowNet the measured
/// optimum is 0.75 on either half of the shared pairs; 0.25 never won.)
const ALPHAS: [f64; 4] = [0.0, 0.5, 0.75, 1.0];

/// At most this many calibration samples measure the candidates (each candidate is a
/// calibration, a quantization and a run per sample: on NanoFlowNet the search costs 2.4 s).
const SEARCH_SAMPLES: usize = 8;

/// Histogram bins of one channel's |x|.
const CHANNEL_BINS: usize = 256;

/// A channel whose scale can be chosen: output channel `.1` of the convolution at node `.0`.
type Source = (usize, usize);

/// For one value: the source whose scale each channel carries (None: a channel nothing scales).
type ChannelMap = Vec<Option<Source>>;

/// What equalization did, for the report.
#[derive(Clone, Debug, Default)]
pub struct Equalization {
    /// the exponent chosen (0: the graph was left as it was)
    pub alpha: f64,
    /// output SQNR over the search samples per exponent tried
    pub tried: Vec<(f64, f64)>,
    /// per convolution whose output channels were scaled: its node name and the scales
    pub scaled: Vec<(String, Vec<f32>)>,
    /// channels that could be scaled, and how many of them are pinned to 1 by a reader that does
    /// not commute with a scale
    pub free_channels: usize,
    /// see `free_channels`
    pub pinned_channels: usize,
    /// the graph quantized without equalization, calibrated on the search samples (the
    /// report's "before")
    pub before: Option<super::QGraph>,
    /// how many samples the exponents were measured on
    pub search_samples: usize,
}

/// Channel maps of every value (None: no channel carries a scale) and the sources that must
/// keep scale 1.
struct Channels {
    maps: Vec<Option<ChannelMap>>,
    pinned: BTreeSet<Source>,
}

/// True if node `n`'s output channels can take a scale: a convolution with constant weights
/// whose activation commutes with a positive scale.
fn is_producer(g: &Graph, n: &crate::ir::Node) -> bool {
    let act_ok = |a: &Option<Activation>| matches!(a, None | Some(Activation::Relu));
    let ok = match &n.op {
        Op::Conv { activation, .. } | Op::ConvTranspose { activation, .. } => act_ok(activation),
        _ => false,
    };
    ok && has_constant_weights(g, n) && g.value(n.outputs[0]).shape.len() >= 2
}

/// The channel count of a value (axis 1), if it has one.
fn channels_of(g: &Graph, v: ValueId) -> Option<usize> {
    g.value(v).shape.get(1).copied()
}

fn channel_maps(g: &Graph) -> Channels {
    let mut maps: Vec<Option<ChannelMap>> = vec![None; g.values.len()];
    let mut pinned = BTreeSet::new();
    let pin = |pinned: &mut BTreeSet<Source>, m: &Option<ChannelMap>| {
        pinned.extend(m.iter().flatten().flatten().copied());
    };
    for (index, n) in g.nodes.iter().enumerate() {
        let map_of = |i: usize| n.input(i).and_then(|v| maps[v.0].clone());
        let out_c = channels_of(g, n.outputs[0]);
        let out: Option<ChannelMap> = match &n.op {
            Op::Conv { .. } | Op::ConvTranspose { .. } => {
                // the data input is absorbed by the weights (if they can be edited)
                if !has_constant_weights(g, n) {
                    pin(&mut pinned, &map_of(0));
                }
                for i in 1..n.inputs.len() {
                    pin(&mut pinned, &map_of(i));
                }
                is_producer(g, n)
                    .then(|| (0..out_c.unwrap_or(0)).map(|c| Some((index, c))).collect())
            }
            Op::Unary(Unary::Relu)
            | Op::Pool { .. }
            | Op::GlobalAvgPool { .. }
            | Op::GlobalMaxPool
            | Op::Resize { .. }
            | Op::Identity => {
                for i in 1..n.inputs.len() {
                    pin(&mut pinned, &map_of(i));
                }
                map_of(0)
            }
            Op::Pad { mode } => {
                let zero_fill = n
                    .input(2)
                    .and_then(|v| g.constant(v))
                    .is_none_or(|t| t.to_f32_vec().iter().all(|&x| x == 0.0));
                if *mode == PadMode::Constant && !zero_fill {
                    pin(&mut pinned, &map_of(0));
                    None
                } else {
                    map_of(0)
                }
            }
            Op::Reshape { .. } => {
                let (a, b) = (
                    &g.value(n.inputs[0].unwrap()).shape,
                    &g.value(n.outputs[0]).shape,
                );
                if a.len() >= 2 && b.len() >= 2 && a[..2] == b[..2] {
                    map_of(0)
                } else {
                    pin(&mut pinned, &map_of(0));
                    None
                }
            }
            Op::GatherChannels { indices } => {
                map_of(0).map(|m| indices.iter().map(|&i| m[i]).collect())
            }
            Op::Concat { axis } => {
                let rank = g.value(n.outputs[0]).shape.len() as i64;
                let on_channels = *axis == 1 || *axis == 1 - rank;
                let ins: Vec<Option<ChannelMap>> = (0..n.inputs.len()).map(map_of).collect();
                if !on_channels {
                    ins.iter().for_each(|m| pin(&mut pinned, m));
                    None
                } else if ins.iter().all(Option::is_none) {
                    None
                } else {
                    let mut m = Vec::new();
                    for (i, part) in ins.into_iter().enumerate() {
                        let c = n.input(i).and_then(|v| channels_of(g, v)).unwrap_or(0);
                        m.extend(part.unwrap_or_else(|| vec![None; c]));
                    }
                    Some(m)
                }
            }
            Op::Binary(b) => {
                let (ma, mb) = (map_of(0), map_of(1));
                let c = out_c.unwrap_or(0);
                let ranks_match = n
                    .inputs
                    .iter()
                    .flatten()
                    .all(|&v| g.value(v).shape.len() == g.value(n.outputs[0]).shape.len());
                // per output channel: the operand's source, broadcasting a single channel
                let spread = |m: &Option<ChannelMap>| -> ChannelMap {
                    match m {
                        Some(m) if m.len() == c => m.clone(),
                        Some(m) if m.len() == 1 => vec![m[0]; c],
                        _ => vec![None; c],
                    }
                };
                let out = match b {
                    _ if !ranks_match || c == 0 => None,
                    // (s x) * y = s (x y) for an unscaled y; x / y likewise
                    Binary::Mul if ma.is_none() || mb.is_none() => {
                        Some(spread(&ma.clone().or(mb.clone())))
                    }
                    Binary::Div if mb.is_none() => Some(spread(&ma)),
                    // s x + s y = s (x + y): both operands must carry the same scales
                    Binary::Add | Binary::Sub if spread(&ma) == spread(&mb) => Some(spread(&ma)),
                    _ => None,
                };
                if out.is_none() {
                    pin(&mut pinned, &ma);
                    pin(&mut pinned, &mb);
                }
                out.filter(|m| m.iter().any(Option::is_some))
            }
            _ => {
                for i in 0..n.inputs.len() {
                    pin(&mut pinned, &map_of(i));
                }
                None
            }
        };
        maps[n.outputs[0].0] = out;
    }
    for &o in &g.outputs {
        pin(&mut pinned, &maps[o.0]);
    }
    Channels { maps, pinned }
}

/// Per value observed: per-channel |x| maxima, then histograms over them.
struct ChannelStats {
    /// value id -> per channel max |x|
    max: BTreeMap<usize, Vec<f32>>,
    /// value id -> per channel histogram of |x| over [0, max]
    hist: BTreeMap<usize, Vec<Vec<u64>>>,
}

/// Calls `f(channel, x)` for every element of `t` (channel = axis 1).
fn per_channel(t: &Tensor, mut f: impl FnMut(usize, f32)) {
    let c = t.shape.get(1).copied().unwrap_or(1).max(1);
    let inner = numel(t.shape.get(2..).unwrap_or(&[]));
    for (i, &x) in t.f32_data().iter().enumerate() {
        f((i / inner.max(1)) % c, x);
    }
}

fn channel_stats(g: &Graph, samples: &[Sample], watch: &BTreeSet<usize>) -> Result<ChannelStats> {
    // pass 1: per channel max |x| (maxima merge exactly in any order)
    let max = samples
        .par_iter()
        .map(|s| -> Result<BTreeMap<usize, Vec<f32>>> {
            let mut m: BTreeMap<usize, Vec<f32>> = BTreeMap::new();
            crate::interp::run_observed(g, &s.inputs()?, |id, t| {
                if watch.contains(&id.0) {
                    let e = m
                        .entry(id.0)
                        .or_insert_with(|| vec![0.0; t.shape.get(1).copied().unwrap_or(1)]);
                    per_channel(t, |c, x| e[c] = e[c].max(x.abs()));
                }
            })?;
            Ok(m)
        })
        .try_reduce(BTreeMap::new, |mut a, b| {
            for (k, v) in b {
                let e = a.entry(k).or_insert_with(|| vec![0.0; v.len()]);
                e.iter_mut().zip(v).for_each(|(x, y)| *x = x.max(y));
            }
            Ok(a)
        })?;
    // pass 2: per channel histograms over those maxima (integer counts add exactly)
    let hist = samples
        .par_iter()
        .map(|s| -> Result<BTreeMap<usize, Vec<Vec<u64>>>> {
            let mut h: BTreeMap<usize, Vec<Vec<u64>>> = BTreeMap::new();
            crate::interp::run_observed(g, &s.inputs()?, |id, t| {
                if let Some(top) = max.get(&id.0) {
                    let e = h
                        .entry(id.0)
                        .or_insert_with(|| vec![vec![0; CHANNEL_BINS]; top.len()]);
                    per_channel(t, |c, x| {
                        if top[c] > 0.0 {
                            let b = (x.abs() / top[c] * CHANNEL_BINS as f32) as usize;
                            e[c][b.min(CHANNEL_BINS - 1)] += 1;
                        }
                    });
                }
            })?;
            Ok(h)
        })
        .try_reduce(BTreeMap::new, |mut a, b| {
            for (k, v) in b {
                match a.get_mut(&k) {
                    None => {
                        a.insert(k, v);
                    }
                    Some(e) => {
                        for (x, y) in e.iter_mut().zip(v) {
                            x.iter_mut().zip(y).for_each(|(p, q)| *p += q);
                        }
                    }
                }
            }
            Ok(a)
        })?;
    Ok(ChannelStats { max, hist })
}

/// One channel's range for `method`: its max, or the percentile of its |x| (the MSE method
/// takes the default percentile: a channel's range only sets the ratio to its group's).
fn channel_range(max: f32, hist: &[u64], method: Method) -> f64 {
    let p = match method {
        Method::MinMax => return max as f64,
        Method::Percentile(p) => p,
        Method::Mse => 99.99,
    };
    let total: u64 = hist.iter().sum();
    let want = (total as f64 * p / 100.0).ceil() as u64;
    let mut seen = 0;
    for (i, &c) in hist.iter().enumerate() {
        seen += c;
        if seen >= want {
            return (i + 1) as f64 / CHANNEL_BINS as f64 * max as f64;
        }
    }
    max as f64
}

/// The largest scale of every free source that keeps it within the ranges of its tie groups
/// (the scale at alpha 1): the group's range over the channel's own, at most [`MAX_SCALE`].
fn full_scales(
    g: &Graph,
    ch: &Channels,
    st: &ChannelStats,
    method: Method,
) -> BTreeMap<Source, f64> {
    let group = tie_group_of(g);
    let range = |v: usize, c: usize| channel_range(st.max[&v][c], &st.hist[&v][c], method);
    let mut group_range: BTreeMap<usize, f64> = BTreeMap::new();
    for &v in st.max.keys() {
        let e = group_range.entry(group[v]).or_default();
        for c in 0..st.max[&v].len() {
            *e = e.max(range(v, c));
        }
    }
    // None while no value shows the channel non-zero: a channel that is zero everywhere gains
    // nothing from a scale
    let mut cap: BTreeMap<Source, Option<f64>> = BTreeMap::new();
    for (v, m) in ch.maps.iter().enumerate() {
        let Some(m) = m else { continue };
        for (c, src) in m.iter().enumerate() {
            let Some(src) = src.filter(|s| !ch.pinned.contains(s)) else {
                continue;
            };
            let r = range(v, c);
            let e = cap.entry(src).or_default();
            if r > 0.0 {
                let s = group_range[&group[v]] / r;
                *e = Some(e.map_or(s, |e| e.min(s)));
            }
        }
    }
    cap.into_iter()
        .filter_map(|(src, s)| Some((src, s?.clamp(1.0, MAX_SCALE))))
        .filter(|&(_, s)| s > 1.0)
        .collect()
}

/// `g` with output channel `c` of each source's convolution scaled by `s^alpha` and every reader
/// compensated.
fn apply(
    g: &Graph,
    ch: &Channels,
    full: &BTreeMap<Source, f64>,
    alpha: f64,
) -> (Graph, Vec<(String, Vec<f32>)>) {
    let mut out = g.clone();
    let scale = |src: Option<Source>| -> f64 {
        src.and_then(|s| full.get(&s))
            .map_or(1.0, |s| s.powf(alpha))
    };
    let mut scaled = Vec::new();
    for (index, n) in g.nodes.iter().enumerate() {
        if !matches!(n.op, Op::Conv { .. } | Op::ConvTranspose { .. })
            || !has_constant_weights(g, n)
        {
            continue;
        }
        let out_c = channels_of(g, n.outputs[0]).unwrap_or(0);
        let s_out: Vec<f64> = (0..out_c)
            .map(|c| {
                if is_producer(g, n) {
                    scale(Some((index, c)))
                } else {
                    1.0
                }
            })
            .collect();
        let in_map = n.input(0).and_then(|v| ch.maps[v.0].clone());
        let s_in: Vec<f64> = match &in_map {
            Some(m) => m.iter().map(|&s| scale(s)).collect(),
            None => vec![1.0; n.input(0).and_then(|v| channels_of(g, v)).unwrap_or(0)],
        };
        if s_out.iter().chain(&s_in).all(|&s| s == 1.0) {
            continue;
        }
        let (wid, w) = (
            n.input(1).unwrap(),
            g.constant(n.input(1).unwrap()).unwrap(),
        );
        let transposed = matches!(n.op, Op::ConvTranspose { .. });
        let group = match n.op {
            Op::Conv { group, .. } | Op::ConvTranspose { group, .. } => group.max(1),
            _ => 1,
        };
        let mut data = w.to_f32_vec();
        let inner = numel(&w.shape[2..]);
        let (d0, d1) = (w.shape[0], w.shape[1]);
        for (i, x) in data.iter_mut().enumerate() {
            let (a, b) = (i / inner / d1, (i / inner) % d1);
            // (output channel, input channel) of this weight
            let (o, ci) = if transposed {
                (a / (d0 / group) * d1 + b, a)
            } else {
                (a, a / (d0 / group) * d1 + b)
            };
            *x = (*x as f64 * s_out[o] / s_in[ci]) as f32;
        }
        let name = g.value(wid).name.clone();
        let new_w = out.add_constant(&format!("{name}_eq"), Tensor::f32(w.shape.clone(), data));
        out.nodes[index].inputs[1] = Some(new_w);
        if let Some(bid) = n.input(2) {
            let b = g.constant(bid).unwrap();
            let data = b
                .to_f32_vec()
                .iter()
                .zip(&s_out)
                .map(|(&x, &s)| (x as f64 * s) as f32)
                .collect();
            let new_b = out.add_constant(
                &format!("{}_eq", g.value(bid).name),
                Tensor::f32(b.shape.clone(), data),
            );
            out.nodes[index].inputs[2] = Some(new_b);
        }
        if s_out.iter().any(|&s| s != 1.0) {
            scaled.push((n.name.clone(), s_out.iter().map(|&s| s as f32).collect()));
        }
    }
    out.compact();
    (out, scaled)
}

/// True if node `n`'s weights and bias are constants, so that they can take a scale (on the
/// output channels or on the input channels).
fn has_constant_weights(g: &Graph, n: &crate::ir::Node) -> bool {
    n.input(1).is_some_and(|w| g.constant(w).is_some())
        && n.input(2).is_none_or(|b| g.constant(b).is_some())
}

/// Mean output SQNR (dB) per sample over `samples` of `g` quantized with `opts` (data-aware
/// rounding as asked): the figure a user reads per frame, which a few frames of small output
/// would dominate if the error were pooled.
fn measure(
    g: &Graph,
    samples: &[Sample],
    float: &[Tensor],
    opts: &QuantOptions,
    data_aware: bool,
) -> Result<(f64, super::QGraph)> {
    let (stats, convs) = calibrate::collect_with_patches(g, samples, data_aware)?;
    let (q, _) = quantize(g, &stats, &convs, opts)?;
    let mut sum = 0.0;
    for (s, f) in samples.iter().zip(float) {
        let c = interp::run(&q, &s.inputs()?)?;
        let d = interp::dequantize(&q, q.outputs[0], &c[0]);
        let mut acc = ErrorAcc::default();
        acc.add(&f.to_f32_vec(), &d.to_f32_vec());
        sum += acc.sqnr().min(100.0);
    }
    Ok((sum / samples.len() as f64, q))
}

/// Equalizes `g` for quantization with `opts` on `samples`: the graph with the best measured
/// exponent (possibly `g` itself, alpha 0) and what was done. Channels of the tensors `opts`
/// keeps in int16 stay unscaled, and every candidate is measured with them in int16.
pub fn equalize(
    g: &Graph,
    samples: &[Sample],
    opts: &QuantOptions,
    data_aware: bool,
) -> Result<(Graph, Equalization)> {
    let mut ch = channel_maps(g);
    // an int16 tensor has codes to spare: a scale would only cost its readers' weight precision
    let group = tie_group_of(g);
    let wide: BTreeSet<usize> = (0..g.values.len())
        .filter(|&v| opts.int16.contains(&g.values[v].name))
        .map(|v| group[v])
        .collect();
    for (v, m) in ch.maps.iter().enumerate() {
        if wide.contains(&group[v]) {
            ch.pinned.extend(m.iter().flatten().flatten().copied());
        }
    }
    let free: BTreeSet<Source> = ch
        .maps
        .iter()
        .flatten()
        .flatten()
        .flatten()
        .copied()
        .collect();
    let mut report = Equalization {
        free_channels: free.len(),
        pinned_channels: free.intersection(&ch.pinned).count(),
        ..Default::default()
    };
    if samples.is_empty() || free.len() == report.pinned_channels {
        return Ok((g.clone(), report));
    }
    // every value of a tie group that holds a scalable channel: their ranges set the group's
    let groups: BTreeSet<usize> = ch
        .maps
        .iter()
        .enumerate()
        .filter(|(_, m)| m.iter().flatten().flatten().any(|s| !ch.pinned.contains(s)))
        .map(|(v, _)| group[v])
        .collect();
    let watch: BTreeSet<usize> = (0..g.values.len())
        .filter(|&v| {
            groups.contains(&group[v])
                && g.values[v].constant.is_none()
                && g.values[v].shape.len() >= 2
        })
        .collect();
    let stats = channel_stats(g, samples, &watch)?;
    let full = full_scales(g, &ch, &stats, opts.method);
    if full.is_empty() {
        return Ok((g.clone(), report));
    }
    let search = &samples[..samples.len().min(SEARCH_SAMPLES)];
    report.search_samples = search.len();
    let float: Vec<Tensor> = search
        .iter()
        .map(|s| crate::interp::run(g, &s.inputs()?).map(|mut o| o.remove(0)))
        .collect::<Result<_>>()?;
    let mut best = (f64::NEG_INFINITY, 0.0);
    for alpha in ALPHAS {
        let (eq, _) = apply(g, &ch, &full, alpha);
        let (db, q) = measure(&eq, search, &float, opts, data_aware)?;
        if alpha == 0.0 {
            report.before = Some(q);
        }
        report.tried.push((alpha, db));
        if db > best.0 {
            best = (db, alpha);
        }
    }
    report.alpha = best.1;
    if best.1 == 0.0 {
        return Ok((g.clone(), report));
    }
    let (eq, scaled) = apply(g, &ch, &full, best.1);
    report.scaled = scaled;
    Ok((eq, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::write::{Attr, ModelWriter};

    /// `a = relu(conv(x))`, `b = relu(conv(x))`, `y = conv(concat(a, b))`, `z = sigmoid(conv(x))`.
    fn graph() -> Graph {
        let mut w = ModelWriter::new("eq", 13, "test");
        w.input("x", &[1, 2, 6, 6]);
        let mut k = 0.0f32;
        let mut conv = |w: &mut ModelWriter, name: &str, x: &str, c_in: usize, c_out: usize| {
            let wv: Vec<f32> = (0..c_out * c_in * 9)
                .map(|i| {
                    k += 1.0;
                    ((i as f32 * 0.37 + k).sin()) * 0.5
                })
                .collect();
            w.init_f32(&format!("{name}.w"), &[c_out, c_in, 3, 3], &wv);
            w.init_f32(&format!("{name}.b"), &[c_out], &vec![0.1; c_out]);
            let attrs = [
                ("kernel_shape", Attr::Ints(vec![3, 3])),
                ("pads", Attr::Ints(vec![1, 1, 1, 1])),
            ];
            let out = format!("{name}_out");
            w.node(
                "Conv",
                name,
                &[x, &format!("{name}.w"), &format!("{name}.b")],
                &[&out],
                &attrs,
            );
            out
        };
        let a = conv(&mut w, "conv_a", "x", 2, 4);
        let b = conv(&mut w, "conv_b", "x", 2, 4);
        let d = conv(&mut w, "conv_d", "x", 2, 4);
        w.node("Relu", "relu_a", &[&a], &["ra"], &[]);
        w.node("Relu", "relu_b", &[&b], &["rb"], &[]);
        w.node(
            "Concat",
            "cat",
            &["ra", "rb"],
            &["c"],
            &[("axis", Attr::Int(1))],
        );
        let y = conv(&mut w, "conv_c", "c", 8, 4);
        w.node("Sigmoid", "sig", &[&d], &["z"], &[]);
        w.output(&y, &[1, 4, 6, 6]);
        w.output("z", &[1, 4, 6, 6]);
        let mut g =
            crate::onnx::import_bytes(&w.to_bytes(), "eq.onnx", &Default::default()).unwrap();
        crate::passes::canonicalize(&mut g).unwrap();
        g
    }

    fn node(g: &Graph, name: &str) -> usize {
        g.nodes.iter().position(|n| n.name == name).unwrap()
    }

    #[test]
    fn concat_branches_are_free_and_sigmoid_or_output_readers_pin() {
        let g = graph();
        let ch = channel_maps(&g);
        for (name, pinned) in [
            ("conv_a", false),
            ("conv_b", false),
            ("conv_c", true),
            ("conv_d", true),
        ] {
            let i = node(&g, name);
            assert_eq!(
                (0..4).all(|c| ch.pinned.contains(&(i, c))),
                pinned,
                "{name}"
            );
        }
        // the concat's channels carry conv_a's then conv_b's scales
        let cat = g.nodes[node(&g, "cat")].outputs[0];
        let m = ch.maps[cat.0].as_ref().unwrap();
        assert_eq!(m[5], Some((node(&g, "conv_b"), 1)));
    }

    #[test]
    fn scaling_moves_into_the_readers_weights_and_keeps_the_outputs() {
        let g = graph();
        let ch = channel_maps(&g);
        let a = node(&g, "conv_a");
        let full: BTreeMap<Source, f64> = (0..4).map(|c| ((a, c), 1.0 + c as f64)).collect();
        let (eq, scaled) = apply(&g, &ch, &full, 1.0);
        assert_eq!(
            scaled,
            vec![("conv_a".to_string(), vec![1.0, 2.0, 3.0, 4.0])]
        );
        // conv_a's output channel 3 times 4; conv_c's weights of input channel 3 divided by 4
        let w = |g: &Graph, n: &str| {
            g.constant(g.nodes[node(g, n)].input(1).unwrap())
                .unwrap()
                .to_f32_vec()
        };
        let (wa, wa_eq) = (w(&g, "conv_a"), w(&eq, "conv_a"));
        assert!((wa_eq[3 * 18] - 4.0 * wa[3 * 18]).abs() < 1e-6);
        let (wc, wc_eq) = (w(&g, "conv_c"), w(&eq, "conv_c"));
        assert!((wc_eq[3 * 9] - wc[3 * 9] / 4.0).abs() < 1e-6);
        assert_eq!(wc_eq[4 * 9], wc[4 * 9], "conv_b's channels are not scaled");
        let x = Tensor::f32(
            vec![1, 2, 6, 6],
            (0..72).map(|i| (i as f32 * 0.71).cos()).collect(),
        );
        let (before, after) = (
            crate::interp::run(&g, std::slice::from_ref(&x)).unwrap(),
            crate::interp::run(&eq, std::slice::from_ref(&x)).unwrap(),
        );
        for (p, q) in before.iter().zip(&after) {
            for (u, v) in p.to_f32_vec().iter().zip(q.to_f32_vec()) {
                assert!((u - v).abs() <= 1e-5 * u.abs().max(1.0), "{u} vs {v}");
            }
        }
    }
}
