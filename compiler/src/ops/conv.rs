//! Convolutions: which forms the kernels cover, their tile geometry and cost class, the layout of
//! their constants in the weight image and in L1, and their kernel's constants.

use serde::Serialize;

use super::{dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::{Activation, Tensor, Window};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::arith::{MAX_RESCALE, MIN_RESCALE};
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::quant::quantize::{NodeCtx, round_weights};
use crate::target::KernelClass;

/// Bytes of per-output-channel constants after a channel tile's weights, in the weight image and
/// in L1: an int32 bias, an int32 multiplier and a uint8 shift.
pub const CONSTS_PER_CHANNEL: usize = 4 + 4 + 1;

/// The convolution forms the kernels compute.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum ConvKind {
    /// dense 1x1, stride 1, no padding: a dot product over the input channels per pixel
    Pointwise,
    /// one input channel per output channel (groups = channels)
    Depthwise,
    /// any other dense (groups = 1) convolution
    Dense,
    /// a dense transposed convolution (ConvTranspose, groups = 1, no dilation)
    Transposed,
    /// a depthwise transposed convolution (groups = channels, no dilation)
    TransposedDepthwise,
}

impl ConvKind {
    /// Whether each output channel reads only its own input channel.
    pub fn channelwise(self) -> bool {
        matches!(self, ConvKind::Depthwise | ConvKind::TransposedDepthwise)
    }

    /// Whether the kernel scatters input rows to output rows (`o = i * stride - pad + k`).
    pub fn transposed(self) -> bool {
        matches!(self, ConvKind::Transposed | ConvKind::TransposedDepthwise)
    }
}

/// A convolution's form and the cost-model class it is planned with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ConvForm {
    /// the kernel that computes it
    pub kind: ConvKind,
    /// its class in the cost model: every 1x1 dense convolution (strided or padded too) at the
    /// pointwise rate, a 3x3 depthwise at the depthwise rate, everything else at the conv rate
    pub class: KernelClass,
}

/// True when a convolution with `group` groups, `out_channels` outputs, `per_group` input
/// channels per group and `in_channels` inputs is depthwise: the one rule for the quantized and
/// the float graph alike.
pub fn is_depthwise(
    group: usize,
    out_channels: usize,
    per_group: usize,
    in_channels: usize,
) -> bool {
    group == out_channels && per_group == 1 && group == in_channels
}

/// The form of a Conv layer, or why the kernels cannot compute it.
pub fn classify(q: &QGraph, layer: &QLayer) -> Result<ConvForm, String> {
    let QOp::Conv {
        window,
        group,
        weight_shape,
        transposed,
        ..
    } = &layer.op
    else {
        return Err("is not a convolution".into());
    };
    let ic = dims(&q.tensors[layer.inputs[0]].shape)[0];
    form(window, *group, *weight_shape, ic, *transposed)
}

/// Whether a layer of family `dw` feeding one of family `pw` may run as one fused kernel: a
/// depthwise convolution (not a transposed one: the fused kernel slides a window) into a
/// pointwise one. The geometries must also fit ([`crate::plan::fuse::fusable`]).
pub fn fusable(dw: &super::Family, pw: &super::Family) -> bool {
    matches!(
        (dw, pw),
        (
            super::Family::Conv(ConvForm {
                kind: ConvKind::Depthwise,
                ..
            }),
            super::Family::Conv(ConvForm {
                kind: ConvKind::Pointwise,
                ..
            })
        )
    )
}

/// The form of a convolution (`transposed`: a ConvTranspose) with `group` groups and OIHW
/// weights of `weight_shape` over `ic` input channels, or why the kernels cannot compute it: the
/// one rule, for the quantized graph ([`classify`]) and the float graph before calibration
/// ([`super::precheck`]).
pub fn form(
    window: &Window,
    group: usize,
    weight_shape: [usize; 4],
    ic: usize,
    transposed: bool,
) -> Result<ConvForm, String> {
    let [m, cg, kh, kw] = weight_shape;
    let depthwise = is_depthwise(group, m, cg, ic);
    if group != 1 && !depthwise {
        // `passes::groups` turns the other groupings of a Conv with constant weights (the
        // precheck asks for them) into dense and depthwise ones
        return Err(if transposed {
            "supports dense and depthwise transposed convolutions, not other groupings".into()
        } else {
            "a grouped convolution is split into one dense convolution per group, which needs constant weights".into()
        });
    }
    if transposed {
        if window.dilations != [1, 1] {
            return Err("supports transposed convolutions without dilation".into());
        }
        let kind = if depthwise {
            ConvKind::TransposedDepthwise
        } else {
            ConvKind::Transposed
        };
        return Ok(ConvForm {
            kind,
            class: KernelClass::Conv,
        });
    }
    let kind = if depthwise {
        ConvKind::Depthwise
    } else if kh == 1 && kw == 1 && window.strides == [1, 1] && window.pads == [0; 4] {
        ConvKind::Pointwise
    } else {
        ConvKind::Dense
    };
    let class = if kh == 1 && kw == 1 && group == 1 {
        KernelClass::Pointwise
    } else if depthwise && kh == 3 && kw == 3 {
        KernelClass::Depthwise
    } else {
        KernelClass::Conv
    };
    Ok(ConvForm { kind, class })
}

/// The tiler's view: a sliding window over rows, weights per (output, input) channel pair and
/// the per-channel constants streamed with them.
pub fn geometry(q: &QGraph, layer: &QLayer, form: ConvForm) -> Geometry {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    let QOp::Conv {
        window,
        weight_shape,
        ..
    } = &layer.op
    else {
        unreachable!("classified as a convolution");
    };
    let [m, cg, kh, kw] = *weight_shape;
    let extent = window.dilations[0] * (kh - 1) + 1;
    let (rows, work) = if form.kind.transposed() {
        // every input pixel meets each tap of its output channels once
        let per_input = m / (dims(&x.shape)[0] / cg).max(1) * kh * kw;
        (
            RowMap::Transposed {
                extent,
                stride: window.strides[0],
            },
            elements(&x.shape) * per_input as u64,
        )
    } else {
        (
            RowMap::Window {
                extent,
                stride: window.strides[0],
            },
            elements(&y.shape) * (cg * kh * kw) as u64,
        )
    };
    Geometry {
        class: form.class,
        input: dims(&x.shape),
        in_bytes: x.qtype.bytes(),
        output: dims(&y.shape),
        out_bytes: y.qtype.bytes(),
        rows,
        channelwise: form.kind.channelwise(),
        weights_per_pair: kh * kw,
        params_per_channel: CONSTS_PER_CHANNEL,
        work,
        head: None,
        // a 16-bit input, not output: `ops::widening_tensors`
        wide: super::wide(q, layer),
    }
}

/// Bytes of all of a convolution's constants (weights and per-channel constants) in the image.
pub fn image_bytes(op: &QOp) -> usize {
    match op {
        QOp::Conv { weights, bias, .. } => weights.len() + CONSTS_PER_CHANNEL * bias.len(),
        _ => 0,
    }
}

/// Appends the constant block of output channels `channels` over input channels `in_channels`
/// to the image: int8 weights `[channel][input channel][kh][kw]`, then the channels' int32
/// biases, int32 multipliers and uint8 shifts, little-endian.
pub fn image_block(
    op: &QOp,
    form: ConvForm,
    (c0, c1): (usize, usize),
    in_channels: (usize, usize),
    out: &mut Vec<u8>,
) {
    let QOp::Conv {
        weights,
        weight_shape,
        bias,
        requant,
        ..
    } = op
    else {
        return;
    };
    let [_, cg, kh, kw] = *weight_shape;
    let kk = kh * kw;
    // a depthwise channel has its one input channel; a dense one the block's range
    let (k0, k1) = if form.kind.channelwise() {
        (0, 1)
    } else {
        in_channels
    };
    for m in c0..c1 {
        for ci in k0..k1 {
            let at = (m * cg + ci) * kk;
            out.extend(weights[at..at + kk].iter().map(|&v| v as u8));
        }
    }
    out.extend(bias[c0..c1].iter().flat_map(|v| v.to_le_bytes()));
    out.extend(
        requant[c0..c1]
            .iter()
            .flat_map(|r| r.multiplier.to_le_bytes()),
    );
    // the kernels requantize `(acc + bias) << k` by the shift + k (see `pre_shift`)
    let k = pre_shift(op);
    out.extend(requant[c0..c1].iter().map(|r| (r.shift + k) as u8));
}

/// The largest magnitude of an activation code nfc has (int16; 8-bit codes are smaller).
const CODE_MAGNITUDE: i64 = 1 << 15;

/// The left shift `k` the kernels apply to a convolution's sums (bias included) before they
/// requantize them by each channel's shift + k, so that every shift is above 32 and the
/// requantization takes the high word of one 32-bit multiply (`nfc_requant_high`) instead of
/// a 64-bit product: 0 where every shift is above 32 already, or where the shift would not be
/// exact. It is exact when no sum can overflow 32 bits once shifted: round_half_up(a m / 2^s)
/// equals round_half_up(a 2^k m / 2^(s + k)). Every channel's sum is at most the sum of its
/// weights' magnitudes times the largest code's, plus its bias; a shift above 62 is out of the
/// requantization's range, and k stays below 32. The weight image (`image_block`) and the kernels (`kernel`) both
/// take it from here.
pub fn pre_shift(op: &QOp) -> u32 {
    let QOp::Conv {
        weights,
        weight_shape,
        bias,
        requant,
        ..
    } = op
    else {
        return 0;
    };
    let (Some(low), Some(high)) = (
        requant.iter().map(|r| r.shift).min(),
        requant.iter().map(|r| r.shift).max(),
    ) else {
        return 0;
    };
    if low > 32 {
        return 0;
    }
    let k = 33 - low;
    let per_channel = weight_shape[1..].iter().product::<usize>();
    let largest = weights
        .chunks(per_channel.max(1))
        .zip(bias)
        .map(|(w, &b)| {
            w.iter().map(|&v| i64::from(v).abs()).sum::<i64>() * CODE_MAGNITUDE + i64::from(b).abs()
        })
        .max()
        .unwrap_or(0);
    // (a C shift by 32 or more is undefined, whatever the sums)
    if k > 31 || high + k > 62 || largest << k >= 1 << 31 {
        return 0;
    }
    k
}

/// The kernel's constants: window, form, clamp (the per-channel bias, multiplier and shift live
/// in the weight image).
pub fn kernel(k: &mut KernelCtx, op: &QOp, form: ConvForm) {
    let QOp::Conv {
        window,
        weight_shape,
        clamp,
        requant,
        ..
    } = op
    else {
        return;
    };
    let [_, _, kh, kw] = *weight_shape;
    k.conv.pre_shift = pre_shift(op);
    k.conv.high_shift = requant.iter().all(|r| r.shift + k.conv.pre_shift > 32);
    k.set_window(window, kh, kw);
    k.kind = "conv";
    k.conv.channelwise = form.kind.channelwise();
    k.conv.pointwise = form.kind == ConvKind::Pointwise;
    k.conv.transposed = form.kind.transposed();
    [k.lo, k.hi] = *clamp;
}

/// The largest float bias in codes of `s_in * s_w` a convolution's weight scale allows: 2^29,
/// so that a quarter of the int32 accumulator holds it and the rest the sums ([`sums_step`]
/// keeps them there).
const BIAS_LIMIT: f64 = (1u64 << 29) as f64;

/// Quantizes a Conv node: per output channel, symmetric int8 weights (data-aware rounding with
/// bias correction where the calibration has the input's patch statistics, else round to
/// nearest), the int32 bias at `s_in * s_w`, the requantization `s_in * s_w / s_out`, and the
/// output clamp (the type's range intersected with a fused activation).
pub fn quantize(
    c: &NodeCtx,
    window: &Window,
    group: usize,
    activation: Option<&Activation>,
) -> Result<QOp> {
    let w = c
        .constant(1)
        .ok_or_else(|| c.err("weights must be constant"))?;
    quantize_oihw(c, w, window, group, activation, false)
}

/// Quantizes a ConvTranspose node as [`quantize`] does a Conv, after laying its weights out
/// output channel first: ONNX's `[C_in, C_out / group, kH, kW]` becomes OIHW
/// `[C_out, C_in / group, kH, kW]`, so the weight image, the per-channel constants and the
/// kernels' channel tiles are the same as a convolution's.
pub fn quantize_transposed(
    c: &NodeCtx,
    window: &Window,
    group: usize,
    activation: Option<&Activation>,
) -> Result<QOp> {
    let w = c
        .constant(1)
        .ok_or_else(|| c.err("weights must be constant"))?;
    let w = transposed_as_oihw(w, group).ok_or_else(|| c.err("weights must be 4-D"))?;
    quantize_oihw(c, &w, window, group, activation, true)
}

/// A ConvTranspose's weights `[C_in, C_out / group, kH, kW]` laid out OIHW,
/// `[C_out, C_in / group, kH, kW]`: row `m` holds every weight output channel `m` sums.
fn transposed_as_oihw(w: &Tensor, group: usize) -> Option<Tensor> {
    let &[ci, mg, kh, kw] = &w.shape[..] else {
        return None;
    };
    let (cg, kk) = (ci / group.max(1), kh * kw);
    let wv = w.to_f32_vec();
    let mut oihw = Vec::with_capacity(wv.len());
    for m in 0..mg * group {
        let (g, mo) = (m / mg, m % mg);
        for i in 0..cg {
            oihw.extend_from_slice(&wv[((g * cg + i) * mg + mo) * kk..][..kk]);
        }
    }
    Some(Tensor::f32(vec![mg * group, cg, kh, kw], oihw))
}

/// Whether a convolution's int32 sums hold every int16 input at its weights' own steps (per
/// output channel: [`sums_step`] with int16's largest code, and the largest bias the weight
/// step allows, is at most the channel's step).
/// Weights `w` are OIHW, or a ConvTranspose's when `transposed`.
pub fn int16_sums_fit(w: &Tensor, group: usize, transposed: bool) -> bool {
    let w = if transposed {
        match transposed_as_oihw(w, group) {
            Some(t) => std::borrow::Cow::Owned(t),
            None => return false,
        }
    } else {
        std::borrow::Cow::Borrowed(w)
    };
    let (rows, wv) = (w.shape.first().copied().unwrap_or(0), w.to_f32_vec());
    let per = wv.len().checked_div(rows).unwrap_or(0);
    wv.chunks(per.max(1)).all(|row| {
        sums_step(row, f64::from(1u32 << 15), BIAS_LIMIT)
            .is_some_and(|least| least <= fine_step(row))
    })
}

/// A channel's weight step at full precision: its largest magnitude over 127 (1 for a channel
/// of zeros).
fn fine_step(row: &[f32]) -> f64 {
    let top = row.iter().fold(0f32, |a, &x| a.max(x.abs())) as f64;
    if top > 0.0 { top / 127.0 } else { 1.0 }
}

/// The smallest weight step at which a channel's int32 sums hold every input: each weight code
/// is at most `|w| / step + 1` (whatever the rounding) and data-aware rounding's bias correction
/// adds at most one code per tap, so the sums, which start at the bias, stay within
/// `bias + (sum |w| / step + 2 taps) code`, below 2^31, where `code` is the largest input code's
/// magnitude plus the zero point's (the bias holds `-z sum w`) and `bias` bounds the float
/// bias's codes. None where no step does (more taps than the accumulator holds at all).
fn sums_step(row: &[f32], code: f64, bias: f64) -> Option<f64> {
    let room = (f64::from(1u32 << 31) - bias) / code - 2.0 * row.len() as f64;
    let total: f64 = row.iter().map(|&x| x.abs() as f64).sum();
    (room > 0.0).then(|| total / room)
}

/// One output channel's weight codes at step `sw` and the bias shift that keeps its expected
/// output the float weights' (data-aware rounding under the patch statistics of its group, where
/// calibration gathered them; nearest rounding otherwise, or for a patch too long for a Gram
/// matrix, still bias-corrected).
fn channel_codes(
    row: &[f32],
    sw: f64,
    patches: Option<(&crate::quant::calibrate::ConvInputStats, usize)>,
) -> (Vec<i32>, f64) {
    let scaled: Vec<f64> = row.iter().map(|&x| x as f64 / sw).collect();
    let nearest = || -> Vec<i32> {
        scaled
            .iter()
            .map(|&x| x.round().clamp(-127.0, 127.0) as i32)
            .collect()
    };
    let Some((st, gi)) = patches else {
        return (nearest(), 0.0);
    };
    let codes = if st.gram[gi].is_empty() {
        nearest()
    } else {
        round_weights(&scaled, &st.gram[gi])
    };
    let shift: f64 = (0..row.len())
        .map(|i| (row[i] as f64 - sw * codes[i] as f64) * st.mean[gi][i])
        .sum();
    (codes, shift)
}

/// The output codes a fused activation keeps (all of the output type's without one).
fn activation_clamp(activation: Option<&Activation>, full: [i32; 2], so: f64) -> [i32; 2] {
    match activation {
        None => full,
        Some(Activation::Relu) => [0.max(full[0]), full[1]],
        Some(Activation::Clip { min, max }) => {
            let lo = ((*min as f64 / so).round().max(full[0] as f64)) as i32;
            let hi = ((*max as f64 / so).round().min(full[1] as f64)) as i32;
            [lo, hi.max(lo)]
        }
    }
}

/// The warnings of a convolution's weight steps: channels compiled as zero-weight ones (how many
/// and their largest weight), and channels given coarser steps for the bias or for the sums.
fn warn_weight_steps(
    c: &NodeCtx,
    si: f64,
    channels: usize,
    per: usize,
    (dead, dead_top): (usize, f32),
    coarser_bias: usize,
    coarser_sums: usize,
) -> Result<()> {
    let x = c.g.value(c.input(0)?).name.as_str();
    if dead > 0 {
        c.warn(format!(
            "{dead} of {} output channels have weights so small (at most {dead_top:.1e}) that no output code can show them; they are compiled as zero-weight channels, their output the bias alone",
            channels
        ));
    }
    if coarser_bias > 0 {
        c.warn(format!(
            "its input '{x}' is all but zero over the calibration set (one code step is {si:.3e}), so its output is mostly the bias; {coarser_bias} of {} output channels take coarser weight steps so that the int32 bias holds it; check that the samples exercise the network (a trained model's activations do not vanish)",
            channels
        ));
    }
    if coarser_sums > 0 {
        c.warn(format!(
            "{coarser_sums} of {} output channels take coarser weight steps so that the int32 sums of their {per} taps hold every code of '{x}' (pooling the input first would keep the weights' precision)",
            channels
        ));
    }
    Ok(())
}

/// The quantization of a convolution with OIHW weights `w`, plain or transposed.
fn quantize_oihw(
    c: &NodeCtx,
    w: &Tensor,
    window: &Window,
    group: usize,
    activation: Option<&Activation>,
    transposed: bool,
) -> Result<QOp> {
    let (si, zi) = (c.scale[c.input(0)?.0], c.zp(c.input(0)?));
    if transposed && zi != 0 {
        return Err(c.err(
            "internal error: a transposed convolution's input has a zero point (please report)",
        ));
    }
    let (so, full) = (c.out_scale(), c.full());
    let ws: [usize; 4] = w
        .shape
        .clone()
        .try_into()
        .map_err(|_| c.err("weights must be 4-D"))?;
    let b = c
        .constant(2)
        .map(Tensor::to_f32_vec)
        .unwrap_or_else(|| vec![0.0; ws[0]]);
    let wv = w.to_f32_vec();
    let per = wv.len() / ws[0];
    let mut weights = Vec::with_capacity(wv.len());
    let mut weight_scales = Vec::with_capacity(ws[0]);
    let mut bias = Vec::with_capacity(ws[0]);
    let mut requant = Vec::with_capacity(ws[0]);
    // patch statistics are a plain convolution's (calibration gathers none for a transposed one)
    let inputs = (!transposed)
        .then(|| c.conv_inputs.get(&c.index).filter(|st| st.len == per))
        .flatten();
    let per_group = ws[0] / group;
    // the largest magnitude of an input code, plus the zero point's that the bias holds
    let qx = c.qtype[c.input(0)?.0];
    let code = f64::from(qx.min().abs().max(qx.max()) + zi.abs());
    let (mut coarser_bias, mut coarser_sums) = (0, 0);
    let (mut dead, mut dead_top) = (0, 0f32);
    let zeros = vec![0f32; per];
    // the weights' step, coarser where the int32 bias could not hold `b / (s_in * s_w)` with
    // room for the sums (an input that all but vanishes: its step is so small that the output is
    // mostly the bias, and the weights' fine steps would not show in it), and where the sums of a
    // very long patch could overflow (a fully connected layer over a large flattened image);
    // with the fine step, the one for the bias and the one for the sums
    let steps = |row: &[f32], m: usize| -> Result<(f64, f64, f64)> {
        let fine = fine_step(row);
        let for_bias = f64::from(b[m].abs()) / (si * BIAS_LIMIT);
        // (the bias's codes at the step chosen: at most those at the fine step, and at most
        // the limit the bias's own step keeps them under)
        let bias_codes = (f64::from(b[m].abs()) / (si * fine)).min(BIAS_LIMIT);
        let for_sums = sums_step(row, code, bias_codes).ok_or_else(|| {
            c.err(format!(
                "its {per} taps per output channel are more than an int32 sum of {}-bit codes holds; pool or split the input first",
                if code > 256.0 { 16 } else { 8 }
            ))
        })?;
        Ok((fine, for_bias, for_sums))
    };
    for m in 0..ws[0] {
        let mut row = &wv[m * per..][..per];
        let (mut fine, mut for_bias, mut for_sums) = steps(row, m)?;
        let mut sw = fine.max(for_bias).max(for_sums);
        // weights so small that the channel's rescale underflows cannot move an output code:
        // the channel is the zero-weight channel it all but is (its output the bias alone)
        if si * sw / so < MIN_RESCALE && row.iter().any(|&x| x != 0.0) {
            dead += 1;
            dead_top = row.iter().fold(dead_top, |a, &x| a.max(x.abs()));
            row = &zeros;
            (fine, for_bias, for_sums) = steps(row, m)?;
            sw = fine.max(for_bias).max(for_sums);
        }
        if si * sw / so >= MAX_RESCALE {
            return Err(c.err(format!(
                "output channel {m}'s rescale factor {:.3e} (input step {si:.3e} x weight step {sw:.3e} / output step {so:.3e}) is 2^30 or more: the output's calibrated range is far below what its weights and inputs give; check the samples",
                si * sw / so
            )));
        }
        let weighted = row.iter().any(|&x| x != 0.0);
        coarser_bias += usize::from(weighted && for_bias > fine && for_bias >= for_sums);
        coarser_sums += usize::from(for_sums > fine && for_sums > for_bias);
        let patches = inputs.map(|st| (st, m / per_group));
        let (codes, bias_shift) = channel_codes(row, sw, patches);
        weights.extend(codes.iter().map(|&c| c as i8));
        weight_scales.push(sw);
        let b_real = b[m] as f64 + bias_shift;
        // the input's zero point: acc = sum w * (x - z) = sum w * x - z * sum w, the padded taps
        // reading z (a transposed convolution's input never has one)
        let folded = -(zi as f64) * codes.iter().map(|&c| c as f64).sum::<f64>();
        let b_code = (b_real / (si * sw) + folded).round();
        if b_code.is_nan() || b_code.abs() >= f64::from(i32::MAX) {
            return Err(c.err(format!(
                "internal error: output channel {m}'s bias is {b_code:e} codes, which int32 does not hold (please report)"
            )));
        }
        bias.push(b_code as i32);
        requant.push(c.requant(si * sw / so)?);
    }
    warn_weight_steps(
        c,
        si,
        ws[0],
        per,
        (dead, dead_top),
        coarser_bias,
        coarser_sums,
    )?;
    let clamp = activation_clamp(activation, full, so);
    Ok(QOp::Conv {
        window: window.clone(),
        group,
        weights,
        weight_shape: ws,
        weight_scales,
        bias,
        requant,
        clamp,
        transposed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quant::arith::Requant;

    /// A 1x1 convolution of `n` input channels with every weight `w`, bias `b` and the given
    /// shifts, one per output channel.
    fn pointwise(n: usize, w: i8, b: i32, shifts: &[u32]) -> QOp {
        QOp::Conv {
            window: crate::ir::Window::valid([1, 1]),
            group: 1,
            weights: vec![w; n * shifts.len()],
            weight_shape: [shifts.len(), n, 1, 1],
            weight_scales: vec![1.0; shifts.len()],
            bias: vec![b; shifts.len()],
            requant: shifts
                .iter()
                .map(|&shift| Requant {
                    multiplier: 1 << 30,
                    shift,
                })
                .collect(),
            clamp: [-128, 127],
            transposed: false,
        }
    }

    /// The pre-shift lifts the smallest shift to 33 where the sums cannot overflow once shifted,
    /// and is 0 where every shift is above 32, where a sum could overflow, or where a shift
    /// would leave the requantization's range.
    #[test]
    fn the_pre_shift_is_taken_only_where_it_is_exact() {
        // 16 x 127 x 2^15 + 1000 < 2^26: shifted by 2, below 2^31
        assert_eq!(pre_shift(&pointwise(16, 127, 1000, &[31, 36])), 2);
        assert_eq!(pre_shift(&pointwise(16, 127, 1000, &[33, 40])), 0);
        // 1024 x 127 x 2^15 > 2^31 / 2: a shift by 1 could overflow
        assert_eq!(pre_shift(&pointwise(1024, 127, 0, &[32])), 0);
        assert_eq!(pre_shift(&pointwise(1024, 1, 0, &[32])), 1);
        assert_eq!(pre_shift(&pointwise(4, 1, 0, &[30, 61])), 0);
        // zero weights and bias bound nothing, but a C shift stays below 32
        assert_eq!(pre_shift(&pointwise(4, 0, 0, &[1])), 0);
    }
}
