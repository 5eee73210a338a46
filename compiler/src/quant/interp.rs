//! The integer interpreter: runs a quantized graph on integer codes with the formulas of
//! `quant::arith` only. It is the golden model the generated C must match bit for bit.

use super::arith::{RESIZE_BITS, clamp, resize_weight, round_shift};
use super::qgraph::{QGraph, QOp, QTensor, TensorId};
use crate::error::{Error, Result};
use crate::ir::{CoordMode, NearestMode, ResizeMode, Tensor, Window, numel};

/// One interpolation tap pair on an axis: input indices i0, i1 and the fixed-point weight of i1
/// (the weight of i0 is `2^RESIZE_BITS - w1`).
pub type ResizeTap = (usize, usize, i32);

/// The integer taps of one resized axis: the float coordinate mapping of ONNX Resize with the
/// weight rounded to RESIZE_BITS bits (exact for x2 half-pixel: 1/4 and 3/4).
pub fn resize_taps(
    mode: ResizeMode,
    coord: CoordMode,
    nearest: NearestMode,
    scale: f32,
    len_in: usize,
    len_out: usize,
) -> Vec<ResizeTap> {
    (0..len_out)
        .map(|o| {
            let t = crate::interp::resize_tap(mode, coord, nearest, scale, len_in, len_out, o);
            match mode {
                ResizeMode::Nearest => (t[0].0, t[0].0, 0),
                ResizeMode::Linear => (t[0].0, t[1].0, resize_weight(t[1].1)),
            }
        })
        .collect()
}

/// A quantized convolution of input `x` (tensor `xt`, whose zero point the padded taps read).
fn conv(x: &[i32], xt: &QTensor, out_shape: &[usize], op: &QOp) -> Vec<i32> {
    let QOp::Conv {
        weights,
        weight_shape: [_, cg, kh, kw],
        bias,
        ..
    } = op
    else {
        return vec![];
    };
    let xs = &xt.shape;
    let z = xt.zero_point;
    if z != 0 {
        // The same sums (they wrap, so any order of the same terms gives the same i32): the
        // codes less the zero point with zero padding, and the bias without its folded
        // -z * sum w; the kernels keep the codes and read z at the padded taps instead.
        let shifted: Vec<i32> = x.iter().map(|&v| v - z).collect();
        let per = cg * kh * kw;
        let unfolded: Vec<i32> = bias
            .iter()
            .zip(weights.chunks(per))
            .map(|(&b, w)| b.wrapping_add(z.wrapping_mul(w.iter().map(|&v| v as i32).sum())))
            .collect();
        return conv_sums(&shifted, xs, out_shape, op, &unfolded);
    }
    conv_sums(x, xs, out_shape, op, bias)
}

/// The convolution of zero-point-0 codes `x` with the bias `bias`: the matrix product where its
/// sums are exact in f32, else the direct loops (transposed convolutions, depthwise, int16 codes
/// with wide sums).
fn conv_sums(x: &[i32], xs: &[usize], out_shape: &[usize], op: &QOp, bias: &[i32]) -> Vec<i32> {
    let QOp::Conv {
        group,
        weights,
        weight_shape: [m, cg, kh, kw],
        transposed,
        ..
    } = op
    else {
        return vec![];
    };
    let mg = m / group;
    if !*transposed && mg >= 2 && exact_in_f32(x, weights, cg * kh * kw) {
        return conv_gemm(x, xs, out_shape, op, bias);
    }
    conv_direct(x, xs, out_shape, op, bias)
}

/// Whether every partial sum of a convolution over `k` taps of these codes and weights stays
/// below 2^24 in magnitude: then f32 sums of them are exact integers in any order and none can
/// wrap, so a float matrix product gives the i32 sums bit for bit.
fn exact_in_f32(x: &[i32], weights: &[i8], k: usize) -> bool {
    let max_x = x.iter().map(|v| v.unsigned_abs()).max().unwrap_or(0) as u64;
    let max_w = weights.iter().map(|v| v.unsigned_abs()).max().unwrap_or(0) as u64;
    (k as u64) * max_x * max_w < 1 << 24
}

/// The convolution as the float interpreter's matrix product (`exact_in_f32` must hold).
fn conv_gemm(x: &[i32], xs: &[usize], out_shape: &[usize], op: &QOp, bias: &[i32]) -> Vec<i32> {
    let QOp::Conv {
        window,
        group,
        weights,
        weight_shape,
        requant,
        clamp: [lo, hi],
        ..
    } = op
    else {
        return vec![];
    };
    let (n, c, h, w) = (xs[0], xs[1], xs[2], xs[3]);
    let [m, cg, kh, kw] = *weight_shape;
    let (oh, ow) = (out_shape[2], out_shape[3]);
    let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let wf: Vec<f32> = weights.iter().map(|&v| v as f32).collect();
    let mut sums = vec![0f32; n * m * oh * ow];
    let shapes = crate::interp::ConvShapes {
        x: [n, c, h, w],
        w: [m, cg, kh, kw],
        out_hw: [oh, ow],
    };
    crate::interp::gemm_conv_into(&xf, &wf, &shapes, window, *group, &mut sums);
    sums.iter()
        .enumerate()
        .map(|(i, &s)| {
            let mi = (i / (oh * ow)) % m;
            clamp(requant[mi].apply(bias[mi].wrapping_add(s as i32)), *lo, *hi)
        })
        .collect()
}

/// The convolution by direct loops over the window, the sums wrapping as the C's do.
fn conv_direct(x: &[i32], xs: &[usize], out_shape: &[usize], op: &QOp, bias: &[i32]) -> Vec<i32> {
    let QOp::Conv {
        window,
        group,
        weights,
        weight_shape,
        requant,
        clamp: [lo, hi],
        transposed,
        ..
    } = op
    else {
        return vec![];
    };
    let (n, c, h, w) = (xs[0], xs[1], xs[2], xs[3]);
    let [m, cg, kh, kw] = *weight_shape;
    let (oh, ow) = (out_shape[2], out_shape[3]);
    let mg = m / group;
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0] as isize, window.pads[1] as isize);
    let mut out = vec![0i32; n * m * oh * ow];
    let mut acc = vec![0i32; oh * ow];
    for ni in 0..n {
        for mi in 0..m {
            let g = mi / mg;
            acc.fill(bias[mi]);
            for ci in 0..cg {
                let plane = &x[(ni * c + g * cg + ci) * h * w..][..h * w];
                if *transposed {
                    let taps = &weights[(mi * cg + ci) * kh * kw..][..kh * kw];
                    scatter_transposed(&mut acc, [oh, ow], plane, [h, w], taps, [kh, kw], window);
                    continue;
                }
                for ky in 0..kh {
                    let y_off = (ky * dy) as isize - pt;
                    let (y0, y1) = crate::interp::valid_range(oh, sy, y_off, h);
                    for kx in 0..kw {
                        let wv = weights[((mi * cg + ci) * kh + ky) * kw + kx] as i32;
                        let x_off = (kx * dx) as isize - pl;
                        let (x0, x1) = crate::interp::valid_range(ow, sx, x_off, w);
                        for oy in y0..y1 {
                            let row = &plane[((oy * sy) as isize + y_off) as usize * w..][..w];
                            let arow = &mut acc[oy * ow..][..ow];
                            if sx == 1 && x1 > x0 {
                                // contiguous taps, a loop the compiler vectorizes; wrapping sums
                                // are the same in any order
                                let from = (x0 as isize + x_off) as usize;
                                for (a, &v) in arow[x0..x1].iter_mut().zip(&row[from..]) {
                                    *a = a.wrapping_add(wv.wrapping_mul(v));
                                }
                                continue;
                            }
                            for ox in x0..x1 {
                                arow[ox] = arow[ox]
                                    .wrapping_add(wv * row[((ox * sx) as isize + x_off) as usize]);
                            }
                        }
                    }
                }
            }
            let dst = &mut out[(ni * m + mi) * oh * ow..][..oh * ow];
            for (d, &a) in dst.iter_mut().zip(&acc) {
                *d = clamp(requant[mi].apply(a), *lo, *hi);
            }
        }
    }
    out
}

/// Adds one input plane's contribution to one output channel of a transposed convolution: input
/// `(iy, ix)` times tap `(ky, kx)` lands on output `(iy * sy - pt + ky * dy, ix * sx - pl + kx *
/// dx)` when that is inside the output (the pads crop it). The sums wrap as the C's do.
fn scatter_transposed(
    acc: &mut [i32],
    [oh, ow]: [usize; 2],
    plane: &[i32],
    [h, w]: [usize; 2],
    taps: &[i8],
    [kh, kw]: [usize; 2],
    window: &Window,
) {
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0] as isize, window.pads[1] as isize);
    for ky in 0..kh {
        for kx in 0..kw {
            let wv = taps[ky * kw + kx] as i32;
            for iy in 0..h {
                let oy = (iy * sy + ky * dy) as isize - pt;
                if oy < 0 || oy >= oh as isize {
                    continue;
                }
                for ix in 0..w {
                    let ox = (ix * sx + kx * dx) as isize - pl;
                    if ox >= 0 && ox < ow as isize {
                        let a = &mut acc[oy as usize * ow + ox as usize];
                        *a = a.wrapping_add(wv * plane[iy * w + ix]);
                    }
                }
            }
        }
    }
}

/// Visits the valid taps of every output position of a 2-D window: `f(out_index, taps, padded)`
/// gets the input indices and the count of taps inside the padded extent.
fn windows(
    xs: &[usize],
    out_shape: &[usize],
    window: &Window,
    mut f: impl FnMut(usize, &[usize], usize),
) {
    let (nc, h, w) = (xs[0] * xs[1], xs[2] as isize, xs[3] as isize);
    let (oh, ow) = (out_shape[2], out_shape[3]);
    let p = window.pads.map(|v| v as isize);
    let mut taps = Vec::with_capacity(window.kernel[0] * window.kernel[1]);
    for plane in 0..nc {
        for oy in 0..oh {
            for ox in 0..ow {
                taps.clear();
                let mut padded = 0;
                for ky in 0..window.kernel[0] {
                    let iy = (oy * window.strides[0] + ky * window.dilations[0]) as isize - p[0];
                    if iy >= h + p[2] {
                        continue;
                    }
                    for kx in 0..window.kernel[1] {
                        let ix =
                            (ox * window.strides[1] + kx * window.dilations[1]) as isize - p[1];
                        if ix >= w + p[3] {
                            continue;
                        }
                        padded += 1;
                        if iy >= 0 && ix >= 0 && iy < h && ix < w {
                            taps.push(
                                (plane * h as usize + iy as usize) * w as usize + ix as usize,
                            );
                        }
                    }
                }
                f((plane * oh + oy) * ow + ox, &taps, padded);
            }
        }
    }
}

/// `f(a, b)` of two inputs under numpy broadcasting, in the output's order.
fn broadcast2(ins: &[(&[i32], &QTensor)], out: &QTensor, f: impl Fn(i32, i32) -> i32) -> Vec<i32> {
    let ((a, at), (b, bt)) = (ins[0], ins[1]);
    let ia = crate::interp::broadcast_index(&at.shape, &out.shape);
    let ib = crate::interp::broadcast_index(&bt.shape, &out.shape);
    ia.iter().zip(&ib).map(|(&i, &j)| f(a[i], b[j])).collect()
}

fn eval(op: &QOp, ins: &[(&[i32], &QTensor)], out: &QTensor) -> Result<Vec<i32>, String> {
    let (x, xt) = ins[0];
    let n_out = numel(&out.shape);
    let (lo_t, hi_t) = (out.qtype.min(), out.qtype.max());
    Ok(match op {
        QOp::Conv { .. } => conv(x, xt, &out.shape, op),
        QOp::AvgPool {
            window,
            count_include_pad,
            requant,
        } => {
            let mut y = vec![0; n_out];
            windows(&xt.shape, &out.shape, window, |o, taps, padded| {
                let sum: i32 = taps.iter().map(|&i| x[i]).sum();
                let count = if *count_include_pad {
                    padded
                } else {
                    taps.len()
                };
                y[o] = clamp(requant[count.max(1) - 1].apply(sum), lo_t, hi_t);
            });
            y
        }
        QOp::MaxPool { window } => {
            let mut y = vec![0; n_out];
            windows(&xt.shape, &out.shape, window, |o, taps, _| {
                y[o] = taps.iter().map(|&i| x[i]).max().unwrap_or(lo_t);
            });
            y
        }
        QOp::GlobalAvgPool {
            requant,
            clamp: [lo, hi],
        } => {
            let hw = xt.shape[2] * xt.shape[3];
            let offset = (hw as i32).wrapping_mul(xt.zero_point);
            x.chunks(hw)
                .map(|plane| {
                    let sum = plane.iter().sum::<i32>().wrapping_sub(offset);
                    clamp(requant.apply(sum), *lo, *hi)
                })
                .collect()
        }
        QOp::Lut { table, .. } => x
            .iter()
            .map(|&v| table[(v - xt.qtype.min()) as usize])
            .collect(),
        QOp::Clamp { clamp: [lo, hi] } => x.iter().map(|&v| v.clamp(*lo, *hi)).collect(),
        QOp::Requantize {
            requant,
            clamp: [lo, hi],
        } => x
            .iter()
            .map(|&v| clamp(requant.apply(v), *lo, *hi))
            .collect(),
        QOp::Mul {
            requant,
            clamp: [lo, hi],
        } => {
            let (za, zb, zo) = (ins[0].1.zero_point, ins[1].1.zero_point, out.zero_point);
            broadcast2(ins, out, |a, b| {
                clamp(requant.apply((a - za) * (b - zb)) + zo as i64, *lo, *hi)
            })
        }
        QOp::Add {
            rescale,
            clamp: [lo, hi],
        } => broadcast2(ins, out, |a, b| clamp(rescale.apply(a, b), *lo, *hi)),
        QOp::Concat { axis } => {
            let outer = numel(&out.shape[..*axis]);
            let inner = numel(&out.shape[axis + 1..]);
            let mut y = Vec::with_capacity(n_out);
            for o in 0..outer {
                for (d, t) in ins {
                    let block = t.shape[*axis] * inner;
                    y.extend_from_slice(&d[o * block..][..block]);
                }
            }
            y
        }
        QOp::Resize {
            mode,
            coord,
            nearest,
            scales,
        } => {
            let (nc, h, w) = (xt.shape[0] * xt.shape[1], xt.shape[2], xt.shape[3]);
            let (oh, ow) = (out.shape[2], out.shape[3]);
            let ty = resize_taps(*mode, *coord, *nearest, scales[2], h, oh);
            let tx = resize_taps(*mode, *coord, *nearest, scales[3], w, ow);
            let one = 1i64 << RESIZE_BITS;
            let mut y = vec![0; n_out];
            for p in 0..nc {
                let plane = &x[p * h * w..][..h * w];
                for (oy, &(y0, y1, wy)) in ty.iter().enumerate() {
                    let (wy0, wy1) = (one - wy as i64, wy as i64);
                    for (ox, &(x0, x1, wx)) in tx.iter().enumerate() {
                        let (wx0, wx1) = (one - wx as i64, wx as i64);
                        let acc = wy0
                            * (wx0 * plane[y0 * w + x0] as i64 + wx1 * plane[y0 * w + x1] as i64)
                            + wy1
                                * (wx0 * plane[y1 * w + x0] as i64
                                    + wx1 * plane[y1 * w + x1] as i64);
                        y[(p * oh + oy) * ow + ox] =
                            clamp(round_shift(acc, 2 * RESIZE_BITS), lo_t, hi_t);
                    }
                }
            }
            y
        }
        QOp::Reshape => x.to_vec(),
        QOp::GatherChannels { indices } => {
            let xs = &xt.shape;
            let (c, inner) = (xs[1], xs[2..].iter().product::<usize>());
            let mut y = Vec::with_capacity(x.len() / c.max(1) * indices.len());
            for b in 0..xs[0] {
                for &i in indices {
                    y.extend_from_slice(&x[(b * c + i) * inner..][..inner]);
                }
            }
            y
        }
    })
}

/// Evaluates one layer on the given input codes (the isolated-error report uses it).
pub fn eval_layer(
    q: &QGraph,
    layer: &super::qgraph::QLayer,
    inputs: &[Vec<i32>],
) -> Result<Vec<i32>> {
    let ins: Vec<(&[i32], &QTensor)> = inputs
        .iter()
        .zip(&layer.inputs)
        .map(|(d, &i)| (d.as_slice(), &q.tensors[i]))
        .collect();
    eval(&layer.op, &ins, &q.tensors[layer.output])
        .map_err(|m| Error::Usage(format!("layer '{}': {m}", layer.name)))
}

/// Quantizes a float input for graph input `k`: clamp(round(x / scale)) (a graph input has zero
/// point 0).
pub fn quantize_input(q: &QGraph, k: usize, t: &Tensor) -> Result<Vec<i32>> {
    let qt = &q.tensors[q.inputs[k]];
    if t.shape != qt.shape {
        return Err(Error::Usage(format!(
            "input '{}' has shape {:?}, the network expects {:?}",
            qt.name, t.shape, qt.shape
        )));
    }
    Ok(qt.codes(&t.to_f32_vec()))
}

/// Runs the quantized graph on input codes; `observe` sees every layer's output codes.
pub fn run_codes(
    q: &QGraph,
    inputs: Vec<Vec<i32>>,
    mut observe: impl FnMut(TensorId, &[i32]),
) -> Result<Vec<Vec<i32>>> {
    let mut env: Vec<Option<Vec<i32>>> = q.tensors.iter().map(|t| t.data.clone()).collect();
    for (&i, codes) in q.inputs.iter().zip(inputs) {
        env[i] = Some(codes);
    }
    for layer in &q.layers {
        let ins: Vec<(&[i32], &QTensor)> = layer
            .inputs
            .iter()
            .map(|&i| env[i].as_deref().map(|d| (d, &q.tensors[i])))
            .collect::<Option<_>>()
            .ok_or_else(|| {
                Error::Usage(format!("layer '{}': an input was not computed", layer.name))
            })?;
        let y = eval(&layer.op, &ins, &q.tensors[layer.output])
            .map_err(|m| Error::Usage(format!("layer '{}': {m}", layer.name)))?;
        observe(layer.output, &y);
        env[layer.output] = Some(y);
    }
    q.outputs
        .iter()
        .map(|&o| {
            env[o].clone().ok_or_else(|| {
                Error::Usage(format!("output '{}' was not computed", q.tensors[o].name))
            })
        })
        .collect()
}

/// Runs the quantized graph on float inputs and returns the output codes.
pub fn run(q: &QGraph, inputs: &[Tensor]) -> Result<Vec<Vec<i32>>> {
    let codes = inputs
        .iter()
        .enumerate()
        .map(|(k, t)| quantize_input(q, k, t))
        .collect::<Result<Vec<_>>>()?;
    run_codes(q, codes, |_, _| {})
}

/// Codes of tensor `id` as real values.
pub fn dequantize(q: &QGraph, id: TensorId, codes: &[i32]) -> Tensor {
    let t = &q.tensors[id];
    Tensor::f32(
        t.shape.clone(),
        codes.iter().map(|&c| t.real(c) as f32).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ir::AutoPad;
    use crate::quant::arith::Requant;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        /// The matrix-product convolution gives the direct loops' codes bit for bit wherever it
        /// is taken: strides, dilations, paddings, groups, kernels 1 to 3, int8 and uint8 codes.
        #[test]
        fn the_matrix_product_convolution_is_the_direct_one(
            (c_per_group, m_per_group, group) in (1usize..5, 2usize..5, 1usize..3),
            (h, w) in (1usize..9, 1usize..9),
            k in 1usize..4,
            (stride, dilation, pad) in (1usize..3, 1usize..3, 0usize..3),
            unsigned in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let (c, m) = (c_per_group * group, m_per_group * group);
            let window = Window {
                kernel: [k, k],
                strides: [stride, stride],
                dilations: [dilation, dilation],
                pads: [pad; 4],
                auto_pad: AutoPad::NotSet,
                ceil_mode: false,
            };
            let (Some(oh), Some(ow)) = (window.output_size(0, h), window.output_size(1, w)) else {
                return Ok(());
            };
            let mut r = seed | 1;
            let mut next = move || {
                r ^= r << 13;
                r ^= r >> 7;
                r ^= r << 17;
                r
            };
            let x: Vec<i32> = (0..c * h * w)
                .map(|_| if unsigned { (next() % 256) as i32 } else { (next() % 256) as i32 - 128 })
                .collect();
            let weights: Vec<i8> = (0..m * c_per_group * k * k).map(|_| next() as i8).collect();
            prop_assert!(exact_in_f32(&x, &weights, c_per_group * k * k));
            let op = QOp::Conv {
                window,
                group,
                weights,
                weight_shape: [m, c_per_group, k, k],
                weight_scales: vec![1.0; m],
                bias: (0..m).map(|_| (next() % 2001) as i32 - 1000).collect(),
                requant: (0..m)
                    .map(|_| Requant::from_real(1.0 / (1 + next() % 4000) as f64).unwrap())
                    .collect(),
                clamp: [-128, 127],
                transposed: false,
            };
            let (xs, out) = ([1, c, h, w], [1, m, oh, ow]);
            let QOp::Conv { bias, .. } = &op else { unreachable!() };
            prop_assert_eq!(conv_gemm(&x, &xs, &out, &op, bias), conv_direct(&x, &xs, &out, &op, bias));
        }
    }
}
