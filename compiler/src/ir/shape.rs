//! Shape inference: the output shapes and types of every operator from its input shapes (and, for
//! shape-like inputs such as Reshape's target or Resize's scales, their constant values).
//!
//! The float interpreter computes its output shapes with these same functions, so the graph's
//! static shapes and the tensors the interpreter produces cannot disagree.

use super::{AutoPad, CoordMode, DType, Op, PoolKind, Tensor, Window, numel};

/// One input as shape inference sees it.
#[derive(Clone, Copy, Debug)]
pub struct Arg<'a> {
    /// static shape
    pub shape: &'a [usize],
    /// element type
    pub dtype: DType,
    /// the data, when the input is a constant
    pub data: Option<&'a Tensor>,
}

/// Largest number of elements nfc accepts in one tensor (2^26, 256 MiB of f32): far above any
/// MCU network (NanoFlowNet's largest is 107,520), and a bound that keeps a malformed model from
/// making the interpreter allocate without limit.
pub const MAX_ELEMENTS: usize = 1 << 26;

type R<T> = Result<T, String>;

/// Every output's shape and type.
type Outputs = Vec<(Vec<usize>, DType)>;

/// Resolves an axis that may be negative against `rank`.
pub fn normalize_axis(axis: i64, rank: usize) -> R<usize> {
    let r = rank as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if a < 0 || a >= r {
        return Err(format!("axis {axis} is out of range for rank {rank}"));
    }
    Ok(a as usize)
}

/// Numpy (multidirectional) broadcasting of two shapes.
pub fn broadcast(a: &[usize], b: &[usize]) -> R<Vec<usize>> {
    let rank = a.len().max(b.len());
    let mut out = vec![0; rank];
    for i in 0..rank {
        let da = if i + a.len() >= rank {
            a[i + a.len() - rank]
        } else {
            1
        };
        let db = if i + b.len() >= rank {
            b[i + b.len() - rank]
        } else {
            1
        };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return Err(format!("shapes {a:?} and {b:?} do not broadcast")),
        };
    }
    Ok(out)
}

fn arg<'a>(inputs: &[Option<Arg<'a>>], i: usize, what: &str) -> R<Arg<'a>> {
    inputs
        .get(i)
        .copied()
        .flatten()
        .ok_or_else(|| format!("input {i} ({what}) is missing"))
}

fn const_input<'a>(inputs: &[Option<Arg<'a>>], i: usize, what: &str) -> R<Option<&'a Tensor>> {
    match inputs.get(i).copied().flatten() {
        None => Ok(None),
        Some(a) if a.shape.contains(&0) && a.data.is_none() => Ok(None),
        Some(a) => a.data.map(Some).ok_or_else(|| {
            format!("input {i} ({what}) must be a constant (computed from initializers or shapes)")
        }),
    }
}

/// Integer values of an optional constant input (shape-like parameter).
pub fn const_ints(inputs: &[Option<Arg<'_>>], i: usize, what: &str) -> R<Option<Vec<i64>>> {
    Ok(const_input(inputs, i, what)?.map(|t| t.to_i64_vec()))
}

/// Float values of an optional constant input.
pub fn const_floats(inputs: &[Option<Arg<'_>>], i: usize, what: &str) -> R<Option<Vec<f32>>> {
    Ok(const_input(inputs, i, what)?.map(|t| t.to_f32_vec()))
}

fn rank4<'a>(a: &Arg<'a>, what: &str) -> R<[usize; 4]> {
    match *a.shape {
        [n, c, h, w] => Ok([n, c, h, w]),
        _ => Err(format!(
            "{what} must be 4-D NCHW (2-D spatial), got shape {:?}",
            a.shape
        )),
    }
}

/// `window` with a missing kernel size taken from the weights, checked to have positive kernel,
/// strides and dilations.
fn with_kernel(window: &Window, kernel_from_weights: Option<[usize; 2]>) -> R<Window> {
    let mut w = window.clone();
    if w.kernel == [0, 0] {
        w.kernel = kernel_from_weights.ok_or("kernel_shape is missing")?;
    }
    if w.kernel.contains(&0) || w.strides.contains(&0) || w.dilations.contains(&0) {
        return Err(format!(
            "kernel {:?}, strides {:?} and dilations {:?} must be positive",
            w.kernel, w.strides, w.dilations
        ));
    }
    Ok(w)
}

/// Resolves `auto_pad` into explicit pads for an input of spatial size `hw`; also infers a missing
/// kernel size from the weights' shape.
pub fn resolve_window(
    window: &Window,
    hw: [usize; 2],
    kernel_from_weights: Option<[usize; 2]>,
) -> R<Window> {
    let mut w = with_kernel(window, kernel_from_weights)?;
    if w.auto_pad != AutoPad::NotSet {
        for axis in 0..2 {
            let (begin, end) = match w.auto_pad {
                AutoPad::Valid | AutoPad::NotSet => (0, 0),
                AutoPad::SameUpper | AutoPad::SameLower => {
                    let out = hw[axis].div_ceil(w.strides[axis]);
                    let extent = w.dilations[axis] * (w.kernel[axis] - 1) + 1;
                    let total = ((out - 1) * w.strides[axis] + extent).saturating_sub(hw[axis]);
                    let small = total / 2;
                    if w.auto_pad == AutoPad::SameUpper {
                        (small, total - small)
                    } else {
                        (total - small, small)
                    }
                }
            };
            w.pads[axis] = begin;
            w.pads[axis + 2] = end;
        }
        w.auto_pad = AutoPad::NotSet;
    }
    Ok(w)
}

/// Resolves a ConvTranspose window for an input of spatial size `hw` and weights of `kernel`:
/// the kernel size from the weights where the model omits it, and the pads from `output_shape`
/// or `auto_pad` by the ONNX rule (total padding = the full output minus the one asked for; with
/// SAME_UPPER the odd pad goes to the end, otherwise to the beginning).
pub fn resolve_transposed(
    window: &Window,
    hw: [usize; 2],
    kernel: [usize; 2],
    output_padding: [usize; 2],
    output_shape: Option<[usize; 2]>,
) -> R<Window> {
    let mut w = with_kernel(window, Some(kernel))?;
    if (0..2).any(|a| output_padding[a] >= w.strides[a].max(w.dilations[a])) {
        return Err(format!(
            "output_padding {output_padding:?} must be smaller than the stride {:?} or the dilation {:?}",
            w.strides, w.dilations
        ));
    }
    let wanted = match (output_shape, w.auto_pad) {
        (Some(out), _) => Some(out),
        (None, AutoPad::SameUpper | AutoPad::SameLower) => {
            Some([hw[0] * w.strides[0], hw[1] * w.strides[1]])
        }
        (None, AutoPad::Valid) => {
            w.pads = [0; 4];
            None
        }
        (None, AutoPad::NotSet) => None,
    };
    if let Some(out) = wanted {
        for axis in 0..2 {
            let full = transposed_extent(&w, axis, hw[axis], output_padding[axis]);
            let total = full.checked_sub(out[axis]).ok_or_else(|| {
                format!(
                    "output_shape {out:?} is larger than the {full} the input of {hw:?} gives along axis {axis}"
                )
            })?;
            let small = total / 2;
            let (begin, end) = if w.auto_pad == AutoPad::SameUpper {
                (small, total - small)
            } else {
                (total - small, small)
            };
            w.pads[axis] = begin;
            w.pads[axis + 2] = end;
        }
    }
    w.auto_pad = AutoPad::NotSet;
    Ok(w)
}

/// The output length of a transposed convolution along `axis` before its pads crop it:
/// `stride * (size - 1) + output_padding + dilated kernel`.
fn transposed_extent(w: &Window, axis: usize, size: usize, output_padding: usize) -> usize {
    w.strides[axis] * size.saturating_sub(1)
        + output_padding
        + w.dilations[axis] * (w.kernel[axis] - 1)
        + 1
}

/// Output H and W of a resolved ConvTranspose window over an `h` x `wd` input.
pub fn transposed_output(
    w: &Window,
    h: usize,
    wd: usize,
    output_padding: [usize; 2],
) -> R<[usize; 2]> {
    let mut out = [0; 2];
    for (axis, size) in [h, wd].into_iter().enumerate() {
        let full = transposed_extent(w, axis, size, output_padding[axis]);
        let pads = w.pads[axis] + w.pads[axis + 2];
        out[axis] = full.checked_sub(pads).filter(|&o| o > 0).ok_or_else(|| {
            format!(
                "pads {:?} crop away the whole output ({full} along axis {axis})",
                w.pads
            )
        })?;
    }
    Ok(out)
}

fn window_output(w: &Window, h: usize, wd: usize) -> R<[usize; 2]> {
    let oh = w.output_size(0, h);
    let ow = w.output_size(1, wd);
    match (oh, ow) {
        (Some(oh), Some(ow)) => Ok([oh, ow]),
        _ => Err(format!(
            "window {:?} with pads {:?} does not fit input {h}x{wd}",
            w.kernel, w.pads
        )),
    }
}

/// Returns `op` with everything that depends on input shapes resolved (auto_pad, missing kernel
/// size). Ops without such attributes are returned unchanged.
pub fn resolve_op(op: &Op, inputs: &[Option<Arg<'_>>]) -> R<Op> {
    match op {
        Op::Conv {
            window,
            group,
            activation,
        } => {
            let x = rank4(&arg(inputs, 0, "X")?, "X")?;
            let w = arg(inputs, 1, "W")?;
            let kw = match *w.shape {
                [_, _, kh, kw] => Some([kh, kw]),
                _ => None,
            };
            Ok(Op::Conv {
                window: resolve_window(window, [x[2], x[3]], kw)?,
                group: *group,
                activation: activation.clone(),
            })
        }
        Op::ConvTranspose {
            window,
            group,
            output_padding,
            output_shape,
            activation,
        } => {
            let x = rank4(&arg(inputs, 0, "X")?, "X")?;
            let w = rank4(&arg(inputs, 1, "W")?, "W")?;
            Ok(Op::ConvTranspose {
                window: resolve_transposed(
                    window,
                    [x[2], x[3]],
                    [w[2], w[3]],
                    *output_padding,
                    *output_shape,
                )?,
                group: *group,
                output_padding: *output_padding,
                output_shape: None,
                activation: activation.clone(),
            })
        }
        Op::Pool { kind, window } => {
            let x = rank4(&arg(inputs, 0, "X")?, "X")?;
            Ok(Op::Pool {
                kind: *kind,
                window: resolve_window(window, [x[2], x[3]], None)?,
            })
        }
        other => Ok(other.clone()),
    }
}

/// The (start, length) along the normalised axis of part `index` of a Split of a `dim`-long
/// axis into `parts`: the given sizes (which must add up to `dim`), else equal parts of
/// ceil(dim / parts), the last one what remains.
pub fn split_range(
    dim: usize,
    index: usize,
    parts: usize,
    sizes: Option<&[usize]>,
) -> R<(usize, usize)> {
    match sizes {
        Some(sz) => {
            if sz.iter().sum::<usize>() != dim {
                return Err(format!("split sizes {sz:?} do not add up to {dim}"));
            }
            Ok((sz[..index].iter().sum(), sz[index]))
        }
        None => {
            let chunk = dim.div_ceil(parts.max(1));
            let start = (chunk * index).min(dim);
            Ok((start, chunk.min(dim - start)))
        }
    }
}

/// The normalised axis, start and length of Split part `index` of `parts` along `axis` of a
/// tensor of shape `x` (see [`split_range`]).
pub fn split_part(
    x: &[usize],
    axis: i64,
    index: usize,
    parts: usize,
    sizes: Option<&[usize]>,
) -> R<(usize, usize, usize)> {
    let a = normalize_axis(axis, x.len())?;
    let (start, len) = split_range(x[a], index, parts, sizes)?;
    Ok((a, start, len))
}

/// Split part `index` as the (start, step, count) per axis that [`slice_ranges`] gives a Slice:
/// the part's range along its axis, every other axis whole.
pub fn split_part_ranges(
    x: &[usize],
    axis: i64,
    index: usize,
    parts: usize,
    sizes: Option<&[usize]>,
) -> R<Vec<(i64, i64, usize)>> {
    let (a, start, len) = split_part(x, axis, index, parts, sizes)?;
    Ok((0..x.len())
        .map(|d| {
            if d == a {
                (start as i64, 1, len)
            } else {
                (0, 1, x[d])
            }
        })
        .collect())
}

/// Output shape of Resize and the per-axis scale factors actually used.
pub fn resize_output(x: &[usize], inputs: &[Option<Arg<'_>>]) -> R<(Vec<usize>, Vec<f32>)> {
    let scales = const_floats(inputs, 2, "scales")?.filter(|s| !s.is_empty());
    let sizes = const_ints(inputs, 3, "sizes")?.filter(|s| !s.is_empty());
    match (scales, sizes) {
        (Some(s), None) => {
            if s.len() != x.len() {
                return Err(format!(
                    "scales has {} entries for a rank-{} input",
                    s.len(),
                    x.len()
                ));
            }
            if s.iter().any(|&v| !(v > 0.0 && v.is_finite())) {
                return Err(format!("scales {s:?} must be positive"));
            }
            let out = x
                .iter()
                .zip(&s)
                .map(|(&d, &f)| (d as f32 * f).floor() as usize)
                .collect();
            Ok((out, s))
        }
        (None, Some(z)) => {
            if z.len() != x.len() || z.iter().any(|&v| v <= 0) {
                return Err(format!(
                    "sizes {z:?} must give one positive size per input dim"
                ));
            }
            let out: Vec<usize> = z.iter().map(|&v| v as usize).collect();
            let s = out
                .iter()
                .zip(x)
                .map(|(&o, &i)| o as f32 / i as f32)
                .collect();
            Ok((out, s))
        }
        (Some(_), Some(_)) => Err("only one of scales and sizes may be given".into()),
        (None, None) => Err("one of scales and sizes must be given".into()),
    }
}

/// The target shape of Reshape.
pub fn reshape_target(x: &[usize], target: &[i64], allowzero: bool) -> R<Vec<usize>> {
    let total = numel(x);
    let mut out = Vec::with_capacity(target.len());
    let mut infer_at = None;
    for (i, &d) in target.iter().enumerate() {
        match d {
            -1 if infer_at.is_none() => {
                infer_at = Some(i);
                out.push(1);
            }
            0 if !allowzero => out.push(*x.get(i).ok_or(format!(
                "shape {target:?}: 0 at {i} has no input dim to copy"
            ))?),
            d if d >= 0 => out.push(d as usize),
            _ => return Err(format!("shape {target:?} is not a valid Reshape target")),
        }
    }
    let known = out
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or(format!("shape {target:?} is too large"))?;
    if let Some(i) = infer_at {
        if known == 0 || !total.is_multiple_of(known) {
            return Err(format!("cannot reshape {x:?} to {target:?}"));
        }
        out[i] = total / known;
    } else if known != total {
        return Err(format!(
            "cannot reshape {x:?} ({total} elements) to {target:?}"
        ));
    }
    Ok(out)
}

/// Start, step and count for each axis of a Slice.
pub fn slice_ranges(x: &[usize], inputs: &[Option<Arg<'_>>]) -> R<Vec<(i64, i64, usize)>> {
    let starts = const_ints(inputs, 1, "starts")?.ok_or("starts is missing")?;
    let ends = const_ints(inputs, 2, "ends")?.ok_or("ends is missing")?;
    let axes = const_ints(inputs, 3, "axes")?.unwrap_or_else(|| (0..starts.len() as i64).collect());
    let steps = const_ints(inputs, 4, "steps")?.unwrap_or_else(|| vec![1; starts.len()]);
    if ends.len() != starts.len() || axes.len() != starts.len() || steps.len() != starts.len() {
        return Err("starts, ends, axes and steps must have the same length".into());
    }
    let mut ranges: Vec<(i64, i64, usize)> = x.iter().map(|&d| (0, 1, d)).collect();
    for k in 0..starts.len() {
        let axis = normalize_axis(axes[k], x.len())?;
        let dim = x[axis] as i64;
        let step = steps[k];
        if step == 0 {
            return Err("slice step must not be 0".into());
        }
        let clampi = |v: i64, lo: i64, hi: i64| v.max(lo).min(hi);
        let fix = |v: i64| if v < 0 { v.saturating_add(dim) } else { v };
        let (start, end) = if step > 0 {
            (clampi(fix(starts[k]), 0, dim), clampi(fix(ends[k]), 0, dim))
        } else {
            (
                clampi(fix(starts[k]), 0, dim - 1),
                clampi(fix(ends[k]), -1, dim - 1),
            )
        };
        // i128: steps and bounds come from the model and may be anywhere in i64
        let (s128, e128, st128) = (start as i128, end as i128, step as i128);
        let count = if step > 0 {
            if e128 > s128 {
                (e128 - s128 + st128 - 1) / st128
            } else {
                0
            }
        } else if s128 > e128 {
            (s128 - e128 - st128 - 1) / -st128
        } else {
            0
        };
        ranges[axis] = (start, step, count as usize);
    }
    Ok(ranges)
}

/// Axes of Squeeze/Unsqueeze/ReduceMean from the axes input, normalised against `rank`.
fn axes_of(inputs: &[Option<Arg<'_>>], i: usize, rank: usize) -> R<Option<Vec<usize>>> {
    match const_ints(inputs, i, "axes")? {
        None => Ok(None),
        Some(a) => {
            let mut v = a
                .iter()
                .map(|&x| normalize_axis(x, rank))
                .collect::<R<Vec<_>>>()?;
            v.sort_unstable();
            if v.windows(2).any(|p| p[0] == p[1]) {
                return Err(format!("axes {a:?} repeat an axis"));
            }
            Ok(Some(v))
        }
    }
}

/// The shapes of the operators over windows and channel selections (convolutions, pools,
/// channel gathers and split parts); None for the others.
fn windowed(op: &Op, x: Arg<'_>, inputs: &[Option<Arg<'_>>]) -> R<Option<Outputs>> {
    let f = |s: Vec<usize>| -> R<Outputs> { Ok(vec![(s, DType::F32)]) };
    let out = match op {
        Op::Conv { window, group, .. } => {
            let [n, c, h, wd] = rank4(&x, "X")?;
            let w = arg(inputs, 1, "W")?;
            let [m, cg, kh, kw] = rank4(&w, "W")?;
            let g = *group;
            if g == 0 || c % g != 0 || m % g != 0 || cg * g != c {
                return Err(format!(
                    "group {g} does not fit input channels {c} and weights {:?}",
                    w.shape
                ));
            }
            if [kh, kw] != window.kernel {
                return Err(format!(
                    "kernel_shape {:?} differs from the weights' {:?}",
                    window.kernel,
                    [kh, kw]
                ));
            }
            if let Some(b) = inputs.get(2).copied().flatten()
                && b.shape != [m]
            {
                return Err(format!("bias shape {:?} must be [{m}]", b.shape));
            }
            let [oh, ow] = window_output(window, h, wd)?;
            f(vec![n, m, oh, ow])
        }
        Op::ConvTranspose {
            window,
            group,
            output_padding,
            ..
        } => {
            let [n, c, h, wd] = rank4(&x, "X")?;
            let w = arg(inputs, 1, "W")?;
            let [wc, mg, kh, kw] = rank4(&w, "W")?;
            let g = *group;
            if g == 0 || wc != c || c % g != 0 {
                return Err(format!(
                    "group {g} does not fit input channels {c} and weights {:?} ([C_in, C_out / group, kH, kW])",
                    w.shape
                ));
            }
            if [kh, kw] != window.kernel {
                return Err(format!(
                    "kernel_shape {:?} differs from the weights' {:?}",
                    window.kernel,
                    [kh, kw]
                ));
            }
            let m = mg * g;
            if let Some(b) = inputs.get(2).copied().flatten()
                && b.shape != [m]
            {
                return Err(format!("bias shape {:?} must be [{m}]", b.shape));
            }
            let [oh, ow] = transposed_output(window, h, wd, *output_padding)?;
            f(vec![n, m, oh, ow])
        }
        Op::GlobalMaxPool => {
            let [n, c, _, _] = rank4(&x, "X")?;
            f(vec![n, c, 1, 1])
        }
        Op::SplitPart {
            axis,
            index,
            parts,
            sizes,
        } => {
            let (a, _, len) = split_part(x.shape, *axis, *index, *parts, sizes.as_deref())?;
            let mut shape = x.shape.to_vec();
            shape[a] = len;
            Ok(vec![(shape, x.dtype)])
        }
        Op::GatherChannels { indices } => {
            if x.shape.len() < 2 || indices.iter().any(|&i| i >= x.shape[1]) {
                return Err(format!(
                    "channel indices {indices:?} do not fit the input {:?}",
                    x.shape
                ));
            }
            let mut shape = x.shape.to_vec();
            shape[1] = indices.len();
            f(shape)
        }
        Op::Pool { window, kind } => {
            let [n, c, h, wd] = rank4(&x, "X")?;
            if matches!(kind, PoolKind::Average { .. }) && window.dilations != [1, 1] {
                // AveragePool gained dilations in opset 19; the interpreter supports them, so no error.
            }
            let [oh, ow] = window_output(window, h, wd)?;
            f(vec![n, c, oh, ow])
        }
        _ => return Ok(None),
    }?;
    Ok(Some(out))
}

/// The shapes of products, elementwise operators, reductions, concatenations, resizes and
/// Softmax; None for the others.
fn combining(op: &Op, x: Arg<'_>, inputs: &[Option<Arg<'_>>]) -> R<Option<Outputs>> {
    let f = |s: Vec<usize>| -> R<Outputs> { Ok(vec![(s, DType::F32)]) };
    let out = match op {
        Op::Gemm {
            trans_a, trans_b, ..
        } => {
            let b = arg(inputs, 1, "B")?;
            let (a2, b2) = match (x.shape, b.shape) {
                ([a0, a1], [b0, b1]) => ([*a0, *a1], [*b0, *b1]),
                _ => {
                    return Err(format!(
                        "Gemm needs 2-D A and B, got {:?} and {:?}",
                        x.shape, b.shape
                    ));
                }
            };
            let (m, k) = if *trans_a {
                (a2[1], a2[0])
            } else {
                (a2[0], a2[1])
            };
            let (k2, n) = if *trans_b {
                (b2[1], b2[0])
            } else {
                (b2[0], b2[1])
            };
            if k != k2 {
                return Err(format!("inner dimensions differ: {k} vs {k2}"));
            }
            if let Some(c) = inputs.get(2).copied().flatten() {
                let bc = broadcast(c.shape, &[m, n])?;
                if bc != [m, n] {
                    return Err(format!("C {:?} does not broadcast to [{m}, {n}]", c.shape));
                }
            }
            f(vec![m, n])
        }
        Op::MatMul => {
            let b = arg(inputs, 1, "B")?;
            f(matmul_shape(x.shape, b.shape)?)
        }
        Op::BatchNorm { .. } => {
            if x.shape.len() < 2 {
                return Err(format!("input {:?} needs a channel dimension", x.shape));
            }
            let c = x.shape[1];
            for (i, what) in [(1, "scale"), (2, "bias"), (3, "mean"), (4, "var")] {
                if arg(inputs, i, what)?.shape != [c] {
                    return Err(format!("{what} must have shape [{c}]"));
                }
            }
            f(x.shape.to_vec())
        }
        Op::Unary(_) | Op::Clip | Op::Identity => Ok(vec![(x.shape.to_vec(), x.dtype)]),
        Op::Binary(_) => {
            let b = arg(inputs, 1, "B")?;
            let dt = if x.dtype == DType::F32 || b.dtype == DType::F32 {
                DType::F32
            } else {
                DType::I64
            };
            Ok(vec![(broadcast(x.shape, b.shape)?, dt)])
        }
        Op::GlobalAvgPool { keepdims } => {
            let [n, c, _, _] = rank4(&x, "X")?;
            f(if *keepdims {
                vec![n, c, 1, 1]
            } else {
                vec![n, c]
            })
        }
        Op::ReduceMean {
            keepdims,
            noop_with_empty_axes,
        }
        | Op::ReduceMax {
            keepdims,
            noop_with_empty_axes,
        } => {
            let rank = x.shape.len();
            let axes = match axes_of(inputs, 1, rank)? {
                Some(a) if !a.is_empty() => a,
                _ if *noop_with_empty_axes => return f(x.shape.to_vec()).map(Some),
                _ => (0..rank).collect(),
            };
            let mut out = Vec::new();
            for (i, &d) in x.shape.iter().enumerate() {
                if !axes.contains(&i) {
                    out.push(d);
                } else if *keepdims {
                    out.push(1);
                }
            }
            f(out)
        }
        Op::Concat { axis } => {
            let rank = x.shape.len();
            let a = normalize_axis(*axis, rank)?;
            let mut out = x.shape.to_vec();
            out[a] = 0;
            for (i, inp) in inputs.iter().enumerate() {
                let inp = inp.ok_or(format!("input {i} is missing"))?;
                if inp.shape.len() != rank
                    || inp
                        .shape
                        .iter()
                        .enumerate()
                        .any(|(d, &s)| d != a && s != x.shape[d])
                {
                    return Err(format!(
                        "input {i} shape {:?} does not match {:?} off axis {a}",
                        inp.shape, x.shape
                    ));
                }
                if inp.dtype != x.dtype {
                    return Err("inputs must have one element type".into());
                }
                out[a] += inp.shape[a];
            }
            Ok(vec![(out, x.dtype)])
        }
        Op::Resize { coord, .. } => {
            let (out, _) = resize_output(x.shape, inputs)?;
            if *coord == CoordMode::AlignCorners && out.contains(&0) {
                return Err("output size 0".into());
            }
            Ok(vec![(out, x.dtype)])
        }
        Op::Softmax { axis, .. } => {
            normalize_axis(*axis, x.shape.len())?;
            f(x.shape.to_vec())
        }
        _ => return Ok(None),
    }?;
    Ok(Some(out))
}

/// The shapes of the layout, shape and type operators (the rest).
fn rearranging(op: &Op, x: Arg<'_>, inputs: &[Option<Arg<'_>>]) -> R<Outputs> {
    match op {
        Op::Transpose { perm } => {
            let rank = x.shape.len();
            let perm: Vec<usize> = if perm.is_empty() {
                (0..rank).rev().collect()
            } else {
                perm.clone()
            };
            let mut seen = vec![false; rank];
            if perm.len() != rank
                || perm
                    .iter()
                    .any(|&p| p >= rank || std::mem::replace(&mut seen[p], true))
            {
                return Err(format!("perm {perm:?} is not a permutation of {rank} axes"));
            }
            Ok(vec![(perm.iter().map(|&p| x.shape[p]).collect(), x.dtype)])
        }
        Op::Pad { .. } => {
            let pads = pad_amounts(x.shape, inputs)?;
            let mut out = Vec::with_capacity(x.shape.len());
            for (i, &d) in x.shape.iter().enumerate() {
                let v = d as i128 + pads[i] as i128 + pads[i + x.shape.len()] as i128;
                if v < 0 || v > MAX_ELEMENTS as i128 {
                    return Err(format!("pads {pads:?} remove more than the input has"));
                }
                out.push(v as usize);
            }
            Ok(vec![(out, x.dtype)])
        }
        Op::Reshape { allowzero } => {
            let t = const_ints(inputs, 1, "shape")?.ok_or("shape is missing")?;
            Ok(vec![(reshape_target(x.shape, &t, *allowzero)?, x.dtype)])
        }
        Op::Flatten { axis } => {
            let rank = x.shape.len();
            let a = if *axis == rank as i64 {
                rank
            } else {
                normalize_axis(*axis, rank)?
            };
            Ok(vec![(
                vec![numel(&x.shape[..a]), numel(&x.shape[a..])],
                x.dtype,
            )])
        }
        Op::Squeeze => {
            let rank = x.shape.len();
            let out = match axes_of(inputs, 1, rank)? {
                Some(axes) => {
                    if let Some(&a) = axes.iter().find(|&&a| x.shape[a] != 1) {
                        return Err(format!("cannot squeeze axis {a} of size {}", x.shape[a]));
                    }
                    x.shape
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| !axes.contains(i))
                        .map(|(_, &d)| d)
                        .collect()
                }
                None => x.shape.iter().copied().filter(|&d| d != 1).collect(),
            };
            Ok(vec![(out, x.dtype)])
        }
        Op::Unsqueeze => {
            let raw = const_ints(inputs, 1, "axes")?.ok_or("axes is missing")?;
            let rank = x.shape.len() + raw.len();
            let axes = axes_of(inputs, 1, rank)?.unwrap_or_default();
            let mut rest = x.shape.iter();
            let out = (0..rank)
                .map(|i| {
                    if axes.contains(&i) {
                        1
                    } else {
                        *rest.next().unwrap_or(&1)
                    }
                })
                .collect();
            Ok(vec![(out, x.dtype)])
        }
        Op::Shape { start, end } => {
            let (s, e) = shape_range(x.shape.len(), *start, *end);
            Ok(vec![(vec![e.saturating_sub(s)], DType::I64)])
        }
        Op::Gather { axis } => {
            let idx = arg(inputs, 1, "indices")?;
            let a = normalize_axis(*axis, x.shape.len())?;
            let mut out = x.shape[..a].to_vec();
            out.extend_from_slice(idx.shape);
            out.extend_from_slice(&x.shape[a + 1..]);
            Ok(vec![(out, x.dtype)])
        }
        Op::Slice => Ok(vec![(
            slice_ranges(x.shape, inputs)?.iter().map(|r| r.2).collect(),
            x.dtype,
        )]),
        Op::Cast { to } => Ok(vec![(x.shape.to_vec(), *to)]),
        Op::QuantizeLinear { axis, .. } | Op::DequantizeLinear { axis } => {
            let a = normalize_axis(*axis, x.shape.len())?;
            for (i, what) in [(1, "scale"), (2, "zero_point")] {
                if let Some(Some(p)) = inputs.get(i) {
                    let n = numel(p.shape);
                    if n != 1 && (p.shape.len() != 1 || n != x.shape[a]) {
                        return Err(format!(
                            "{what} of shape {:?} is neither one value nor one per slice of axis {a} ({} slices)",
                            p.shape, x.shape[a]
                        ));
                    }
                }
            }
            let dtype = if matches!(op, Op::QuantizeLinear { .. }) {
                DType::I64
            } else {
                DType::F32
            };
            Ok(vec![(x.shape.to_vec(), dtype)])
        }
        Op::ConstantOfShape { dtype, .. } => {
            let s = const_ints(inputs, 0, "shape")?.ok_or("shape is missing")?;
            if s.iter().any(|&d| d < 0) {
                return Err(format!("shape {s:?} has a negative dimension"));
            }
            Ok(vec![(s.iter().map(|&d| d as usize).collect(), *dtype)])
        }
        _ => Err(format!(
            "internal error: {} has no shape rule (please report)",
            op.name()
        )),
    }
}

/// Output shape and type of every output of `op` (which must already be resolved by
/// [`resolve_op`]).
pub fn infer(op: &Op, inputs: &[Option<Arg<'_>>]) -> R<Vec<(Vec<usize>, DType)>> {
    let x = arg(inputs, 0, "X")?;
    let out = match windowed(op, x, inputs)? {
        Some(out) => out,
        None => match combining(op, x, inputs)? {
            Some(out) => out,
            None => rearranging(op, x, inputs)?,
        },
    };
    for (shape, _) in &out {
        // bound every dimension too: a zero elsewhere would hide a gigantic one from the product
        let n = shape.iter().try_fold(1usize, |acc, &d| {
            if d > MAX_ELEMENTS {
                None
            } else {
                acc.checked_mul(d)
            }
        });
        if n.is_none_or(|n| n > MAX_ELEMENTS) {
            return Err(format!(
                "output shape {shape:?} exceeds nfc's limit of {MAX_ELEMENTS} elements"
            ));
        }
    }
    Ok(out)
}

/// The [start, end) dims Shape reports, clamped as ONNX specifies.
pub fn shape_range(rank: usize, start: i64, end: Option<i64>) -> (usize, usize) {
    let r = rank as i64;
    let fix = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r) as usize;
    (fix(start), fix(end.unwrap_or(r)))
}

/// Pad amounts as [begin_0.., end_0..] over all axes, from the pads and optional axes inputs.
pub fn pad_amounts(x: &[usize], inputs: &[Option<Arg<'_>>]) -> R<Vec<i64>> {
    let rank = x.len();
    let pads = const_ints(inputs, 1, "pads")?.ok_or("pads is missing")?;
    let axes = match const_ints(inputs, 3, "axes")? {
        Some(a) => a
            .iter()
            .map(|&v| normalize_axis(v, rank))
            .collect::<R<Vec<_>>>()?,
        None => (0..rank).collect(),
    };
    if pads.len() != 2 * axes.len() {
        return Err(format!(
            "pads has {} entries, expected {}",
            pads.len(),
            2 * axes.len()
        ));
    }
    let mut full = vec![0; 2 * rank];
    for (k, &a) in axes.iter().enumerate() {
        full[a] = pads[k];
        full[a + rank] = pads[k + axes.len()];
    }
    Ok(full)
}

/// Output shape of numpy matmul.
pub fn matmul_shape(a: &[usize], b: &[usize]) -> R<Vec<usize>> {
    if a.is_empty() || b.is_empty() {
        return Err("MatMul inputs must not be scalars".into());
    }
    let a2 = if a.len() == 1 {
        vec![1, a[0]]
    } else {
        a.to_vec()
    };
    let b2 = if b.len() == 1 {
        vec![b[0], 1]
    } else {
        b.to_vec()
    };
    let (m, k) = (a2[a2.len() - 2], a2[a2.len() - 1]);
    let (k2, n) = (b2[b2.len() - 2], b2[b2.len() - 1]);
    if k != k2 {
        return Err(format!("inner dimensions differ: {a:?} x {b:?}"));
    }
    let mut out = broadcast(&a2[..a2.len() - 2], &b2[..b2.len() - 2])?;
    if a.len() > 1 {
        out.push(m);
    }
    if b.len() > 1 {
        out.push(n);
    }
    Ok(out)
}
