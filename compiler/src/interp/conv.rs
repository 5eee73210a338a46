//! Convolution, pooling and matrix products in f32. Convolutions with several output channels per
//! group are patch matrix x weight matrix products through `matrixmultiply` (the float
//! interpreter runs the network many times per sample in calibration); the rest are direct loops
//! over the window, with the valid output range of each tap computed once so the inner loop has
//! no bounds tests.

use crate::ir::{PoolKind, Tensor, Window, numel};

/// Range of output positions `o` for which `o * stride + offset` lies in `[0, size)`, clipped to
/// `[0, out)`. `offset` is the tap position minus the begin padding.
pub fn valid_range(out: usize, stride: usize, offset: isize, size: usize) -> (usize, usize) {
    let s = stride as isize;
    let lo = if offset >= 0 {
        0
    } else {
        (-offset + s - 1) / s
    };
    let hi = (size as isize - 1 - offset).div_euclid(s) + 1;
    let lo = lo.clamp(0, out as isize) as usize;
    let hi = hi.clamp(0, out as isize) as usize;
    (lo, hi.max(lo))
}

/// 2-D convolution, NCHW input, OIHW weights, optional bias; `out_hw` from shape inference.
/// Groups with several output channels are a matrix product ([`gemm_conv_into`]); depthwise and
/// other one-output-per-group convolutions run the direct loops (`direct_conv_into`).
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    window: &Window,
    group: usize,
    out_hw: [usize; 2],
) -> Tensor {
    let (xs, ws) = (&x.shape, &w.shape);
    let (n, m) = (xs[0], ws[0]);
    let p = out_hw[0] * out_hw[1];
    let bias = b.map(|t| t.to_f32_vec());
    let mut out = vec![0f32; n * m * p];
    for (mi, plane) in out.chunks_mut(p).enumerate() {
        plane.fill(bias.as_ref().map_or(0.0, |b| b[mi % m]));
    }
    let shapes = ConvShapes {
        x: [xs[0], xs[1], xs[2], xs[3]],
        w: [ws[0], ws[1], ws[2], ws[3]],
        out_hw,
    };
    let (xd, wd) = (x.f32_data(), w.f32_data());
    if m / group.max(1) >= 2 {
        gemm_conv_into(&xd, &wd, &shapes, window, group, &mut out);
    } else if group == xs[1] && m == group {
        depthwise_into(&xd, &wd, &shapes, window, &mut out);
    } else {
        direct_conv_into(&xd, &wd, &shapes, window, group, &mut out);
    }
    Tensor::f32(vec![n, m, out_hw[0], out_hw[1]], out)
}

/// The shapes of a convolution: input NCHW, weights OIHW, output H and W.
pub struct ConvShapes {
    /// input `[N, C, H, W]`
    pub x: [usize; 4],
    /// weights `[M, C / group, kH, kW]`
    pub w: [usize; 4],
    /// output height and width
    pub out_hw: [usize; 2],
}

/// Adds the convolution of `x` by `w` to `out` (`[N, M, oH, oW]`, preloaded with the bias), as
/// one matrix product per image and group: `out[m][p] += sum_k W[m][k] col[k][p]` over the patch
/// matrix `col` (k = input channel, tap row, tap column; p = output pixel). A 1x1, stride-1,
/// unpadded convolution reads its input as `col` directly. The product is
/// `matrixmultiply::sgemm`, deterministic for a given build. (The integer interpreter uses it too,
/// where every partial sum is an integer f32 holds exactly.)
pub fn gemm_conv_into(
    xd: &[f32],
    wdata: &[f32],
    shapes: &ConvShapes,
    window: &Window,
    group: usize,
    out: &mut [f32],
) {
    let [n, c, h, wd] = shapes.x;
    let [m, cg, kh, kw] = shapes.w;
    let [oh, ow] = shapes.out_hw;
    let (mg, k, p) = (m / group, cg * kh * kw, oh * ow);
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0] as isize, window.pads[1] as isize);
    let direct =
        kh == 1 && kw == 1 && sy == 1 && sx == 1 && pt == 0 && pl == 0 && (oh, ow) == (h, wd);
    let mut col = if direct {
        Vec::new()
    } else {
        vec![0f32; k * p]
    };
    for ni in 0..n {
        for g in 0..group {
            let xg = &xd[(ni * c + g * cg) * h * wd..][..cg * h * wd];
            let b_matrix: &[f32] = if direct {
                xg
            } else {
                col.fill(0.0);
                for ci in 0..cg {
                    let xplane = &xg[ci * h * wd..][..h * wd];
                    for ky in 0..kh {
                        let oy_off = (ky * dy) as isize - pt;
                        let (y0, y1) = valid_range(oh, sy, oy_off, h);
                        for kx in 0..kw {
                            let ox_off = (kx * dx) as isize - pl;
                            let (x0, x1) = valid_range(ow, sx, ox_off, wd);
                            let row_k = &mut col[((ci * kh + ky) * kw + kx) * p..][..p];
                            for oy in y0..y1 {
                                let iy = ((oy * sy) as isize + oy_off) as usize;
                                let src = &xplane[iy * wd..][..wd];
                                let dst = &mut row_k[oy * ow..][..ow];
                                if sx == 1 && x1 > x0 {
                                    let from = (x0 as isize + ox_off) as usize;
                                    dst[x0..x1].copy_from_slice(&src[from..from + x1 - x0]);
                                } else {
                                    for ox in x0..x1 {
                                        dst[ox] = src[((ox * sx) as isize + ox_off) as usize];
                                    }
                                }
                            }
                        }
                    }
                }
                &col
            };
            let a = &wdata[g * mg * k..][..mg * k];
            let c_out = &mut out[(ni * m + g * mg) * p..][..mg * p];
            // SAFETY: the three slices hold exactly mg x k, k x p and mg x p row-major matrices
            // with the strides given, and `c_out` does not alias `a` or `b_matrix`.
            unsafe {
                matrixmultiply::sgemm(
                    mg,
                    k,
                    p,
                    1.0,
                    a.as_ptr(),
                    k as isize,
                    1,
                    b_matrix.as_ptr(),
                    p as isize,
                    1,
                    1.0,
                    c_out.as_mut_ptr(),
                    p as isize,
                    1,
                );
            }
        }
    }
}

/// Adds the convolution of `x` by `w` to `out` (preloaded with the bias) by direct loops over
/// the window, the valid output range of each tap computed once.
/// A depthwise convolution (one input and one output channel per group) added into `out`.
/// Each channel's plane is copied once into a zero-padded buffer split by row and column phase
/// of the stride (`sy x sx` sub-planes of `P` columns; one plane without a stride), and the
/// outputs are computed `P` to a row: then every tap of the kernel is one contiguous run over the
/// whole output plane (long enough to vectorize), reading its sub-plane at a fixed offset; the
/// columns past the output's width are scratch. Each output gets its taps in the direct loops'
/// order (row by row of the kernel) and a padding tap adds an exact zero, so the sums are the
/// direct loops'.
fn depthwise_into(
    xd: &[f32],
    wdata: &[f32],
    shapes: &ConvShapes,
    window: &Window,
    out: &mut [f32],
) {
    let [n, c, h, wd] = shapes.x;
    let [_, _, kh, kw] = shapes.w;
    let [oh, ow] = shapes.out_hw;
    if oh == 0 || ow == 0 || kh == 0 || kw == 0 {
        return;
    }
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0], window.pads[1]);
    // the padded extent the outputs read, and its sub-planes: padded (y, x) is row y / sy,
    // column x / sx of sub-plane (y % sy, x % sx)
    let hp = (oh - 1) * sy + (kh - 1) * dy + 1;
    let wp = (ow - 1) * sx + (kw - 1) * dx + 1;
    let (rows, pitch) = (hp.div_ceil(sy), wp.div_ceil(sx));
    // (one spare row: a tap's run over the scratch columns of the last row reads past it)
    let sub = (rows + 1) * pitch;
    let mut planes = vec![0f32; sy * sx * sub];
    let mut full = vec![0f32; oh * pitch];
    let at = |y: usize, x: usize| ((y % sy) * sx + x % sx) * sub + (y / sy) * pitch + x / sx;
    // where the image's rows and columns go, worked out once: per padded row inside the image,
    // (its offset in the sub-planes, the input row); per column phase, (its offset, the first
    // input column, how many)
    let row_at: Vec<(usize, usize)> = (0..hp)
        .filter_map(|py| {
            let iy = py.checked_sub(pt).filter(|&iy| iy < h)?;
            Some((at(py, 0) - at(0, 0), iy))
        })
        .collect();
    let end = (pl + wd).min(wp);
    let col_runs: Vec<(usize, usize, usize)> = (0..sx)
        .filter_map(|rx| {
            let px0 = pl + (rx + sx - pl % sx) % sx;
            (px0 < end).then(|| (at(0, px0), px0 - pl, (end - px0).div_ceil(sx)))
        })
        .collect();
    let tap_at: Vec<usize> = (0..kh * kw)
        .map(|t| at((t / kw) * dy, (t % kw) * dx))
        .collect();
    for ni in 0..n {
        for ch in 0..c {
            let xplane = &xd[(ni * c + ch) * h * wd..][..h * wd];
            for &(row_offset, iy) in &row_at {
                let row = &xplane[iy * wd..][..wd];
                for &(col_offset, ix, count) in &col_runs {
                    let dst = &mut planes[row_offset + col_offset..][..count];
                    if sx == 1 {
                        dst.copy_from_slice(&row[ix..ix + count]);
                    } else {
                        for (d, &v) in dst.iter_mut().zip(row[ix..].iter().step_by(sx)) {
                            *d = v;
                        }
                    }
                }
            }
            let plane = &mut out[(ni * c + ch) * oh * ow..][..oh * ow];
            for (frow, orow) in full.chunks_exact_mut(pitch).zip(plane.chunks_exact(ow)) {
                frow[..ow].copy_from_slice(orow);
            }
            let taps = &wdata[ch * kh * kw..][..kh * kw];
            for (&wv, &start) in taps.iter().zip(&tap_at) {
                add_scaled(&mut full, wv, &planes[start..start + oh * pitch]);
            }
            for (frow, orow) in full.chunks_exact(pitch).zip(plane.chunks_exact_mut(ow)) {
                orow.copy_from_slice(&frow[..ow]);
            }
        }
    }
}

/// `o[i] += w * v[i]`, a multiply then an add (never fused: the same rounding on every machine),
/// compiled for the widest vector unit the machine has, picked at run time.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2", "x86_64+avx"))]
fn add_scaled(o: &mut [f32], w: f32, v: &[f32]) {
    for (o, &v) in o.iter_mut().zip(v) {
        *o += w * v;
    }
}

fn direct_conv_into(
    xd: &[f32],
    wdata: &[f32],
    shapes: &ConvShapes,
    window: &Window,
    group: usize,
    out: &mut [f32],
) {
    let [n, c, h, wd] = shapes.x;
    let [m, cg, kh, kw] = shapes.w;
    let [oh, ow] = shapes.out_hw;
    let mg = m / group;
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0] as isize, window.pads[1] as isize);
    for ni in 0..n {
        for mi in 0..m {
            let g = mi / mg;
            let plane = &mut out[(ni * m + mi) * oh * ow..][..oh * ow];
            for ci in 0..cg {
                let ch = g * cg + ci;
                let xplane = &xd[(ni * c + ch) * h * wd..][..h * wd];
                for ky in 0..kh {
                    let oy_off = (ky * dy) as isize - pt;
                    let (y0, y1) = valid_range(oh, sy, oy_off, h);
                    for kx in 0..kw {
                        let wv = wdata[((mi * cg + ci) * kh + ky) * kw + kx];
                        let ox_off = (kx * dx) as isize - pl;
                        let (x0, x1) = valid_range(ow, sx, ox_off, wd);
                        for oy in y0..y1 {
                            let iy = (oy * sy) as isize + oy_off;
                            let row = &xplane[iy as usize * wd..][..wd];
                            let orow = &mut plane[oy * ow..][..ow];
                            if sx == 1 && x1 > x0 {
                                // contiguous taps: a loop the compiler vectorizes
                                let from = (x0 as isize + ox_off) as usize;
                                for (o, &v) in orow[x0..x1].iter_mut().zip(&row[from..]) {
                                    *o += wv * v;
                                }
                            } else {
                                for (ox, o) in orow.iter_mut().enumerate().take(x1).skip(x0) {
                                    let ix = ((ox * sx) as isize + ox_off) as usize;
                                    *o += wv * row[ix];
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// 2-D transposed convolution, NCHW input, weights `[C_in, C_out / group, kH, kW]`, optional
/// bias, resolved pads; `out_hw` from shape inference. Each input pixel scatters its products
/// to `o = i * stride - pad_begin + k * dilation`, the definition written out.
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    window: &Window,
    group: usize,
    out_hw: [usize; 2],
) -> Tensor {
    let (xs, ws) = (&x.shape, &w.shape);
    let (n, c, h, wd) = (xs[0], xs[1], xs[2], xs[3]);
    let (mg, kh, kw) = (ws[1], ws[2], ws[3]);
    let (m, cg) = (mg * group, c / group);
    let [oh, ow] = out_hw;
    let xd = x.f32_data();
    let wdata = w.f32_data();
    let bias = b.map(|t| t.to_f32_vec());
    let mut out = vec![0f32; n * m * oh * ow];
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let (pt, pl) = (window.pads[0] as isize, window.pads[1] as isize);
    for ni in 0..n {
        for mi in 0..m {
            let plane = &mut out[(ni * m + mi) * oh * ow..][..oh * ow];
            plane.fill(bias.as_ref().map_or(0.0, |b| b[mi]));
        }
        for ch in 0..c {
            let (g, xplane) = (ch / cg, &xd[(ni * c + ch) * h * wd..][..h * wd]);
            for mo in 0..mg {
                let mi = g * mg + mo;
                let plane = &mut out[(ni * m + mi) * oh * ow..][..oh * ow];
                for ky in 0..kh {
                    for kx in 0..kw {
                        let wv = wdata[((ch * mg + mo) * kh + ky) * kw + kx];
                        for iy in 0..h {
                            let oy = (iy * sy + ky * dy) as isize - pt;
                            if oy < 0 || oy >= oh as isize {
                                continue;
                            }
                            for ix in 0..wd {
                                let ox = (ix * sx + kx * dx) as isize - pl;
                                if ox >= 0 && ox < ow as isize {
                                    plane[oy as usize * ow + ox as usize] +=
                                        wv * xplane[iy * wd + ix];
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Tensor::f32(vec![n, m, oh, ow], out)
}

/// GlobalMaxPool over NCHW: the maximum of each channel's plane, as `[N, C, 1, 1]`.
pub fn global_max_pool(x: &Tensor) -> Tensor {
    let xs = &x.shape;
    let (n, c, plane) = (xs[0], xs[1], xs[2] * xs[3]);
    let xd = x.f32_data();
    let out = (0..n * c)
        .map(|i| {
            xd[i * plane..][..plane]
                .iter()
                .fold(f32::NEG_INFINITY, |a, &v| a.max(v))
        })
        .collect();
    Tensor::f32(vec![n, c, 1, 1], out)
}

/// Along one axis, for a window starting at `start` (padding included) over `size` pixels with
/// `end_pad` padding after them: the taps `lo..hi` that fall inside the image and how many fall
/// inside the padded image.
fn taps(
    start: isize,
    size: isize,
    end_pad: isize,
    kernel: usize,
    dilation: usize,
) -> (usize, usize, usize) {
    let (k, d) = (kernel as isize, dilation as isize);
    let lo = if start < 0 { (-start + d - 1) / d } else { 0 }.min(k);
    let hi = if size - 1 - start >= 0 {
        ((size - 1 - start) / d + 1).min(k)
    } else {
        0
    };
    let padded = if size + end_pad - start > 0 {
        ((size + end_pad - start + d - 1) / d).min(k)
    } else {
        0
    };
    (lo as usize, hi.max(lo) as usize, padded as usize)
}

/// Max or average pooling over NCHW with ONNX's border rules: padding never counts for max; for
/// average it counts (up to the padded extent) only with `count_include_pad`.
pub fn pool2d(x: &Tensor, kind: PoolKind, window: &Window, out_hw: [usize; 2]) -> Tensor {
    let xs = &x.shape;
    let (n, c, h, wd) = (xs[0], xs[1], xs[2], xs[3]);
    let [oh, ow] = out_hw;
    let xd = x.f32_data();
    let mut out = vec![0f32; n * c * oh * ow];
    let [kh, kw] = window.kernel;
    let [sy, sx] = window.strides;
    let [dy, dx] = window.dilations;
    let p = window.pads.map(|v| v as isize);
    let (h_i, w_i) = (h as isize, wd as isize);
    // each output row's and column's taps inside the image (and inside the padded image), once
    let rows: Vec<(isize, (usize, usize, usize))> = (0..oh)
        .map(|oy| {
            let start = (oy * sy) as isize - p[0];
            (start, taps(start, h_i, p[2], kh, dy))
        })
        .collect();
    let cols: Vec<(isize, (usize, usize, usize))> = (0..ow)
        .map(|ox| {
            let start = (ox * sx) as isize - p[1];
            (start, taps(start, w_i, p[3], kw, dx))
        })
        .collect();
    // for each kernel column that is inside the image for some output (not every column of a
    // malformed, huge window), the output columns it is a tap of: a run
    let kx_lo = cols.iter().map(|c| c.1.0).min().unwrap_or(0);
    let kx_hi = cols.iter().map(|c| c.1.1).max().unwrap_or(0);
    let runs: Vec<(usize, (usize, usize))> = (kx_lo..kx_hi.max(kx_lo))
        .map(|kx| {
            let inside = |ox: usize| cols[ox].1.0 <= kx && kx < cols[ox].1.1;
            let lo = (0..ow).find(|&ox| inside(ox)).unwrap_or(ow);
            let hi = (lo..ow).find(|&ox| !inside(ox)).unwrap_or(ow);
            (kx, (lo, hi))
        })
        .collect();
    let init = match kind {
        PoolKind::Max => f32::NEG_INFINITY,
        PoolKind::Average { .. } => 0.0,
    };
    for nc in 0..n * c {
        let xplane = &xd[nc * h * wd..][..h * wd];
        let oplane = &mut out[nc * oh * ow..][..oh * ow];
        for (&(y_start, (ky0, ky1, pad_y)), orow) in rows.iter().zip(oplane.chunks_exact_mut(ow)) {
            // a whole output row at once, its taps in the per-output order (kernel row by
            // kernel row, column by column), only the taps inside the image (a malformed window
            // may be huge)
            orow.fill(init);
            for ky in ky0..ky1 {
                let iy = (y_start + (ky * dy) as isize) as usize;
                let row = &xplane[iy * wd..][..wd];
                for &(kx, (lo, hi)) in &runs {
                    if lo >= hi {
                        continue;
                    }
                    let first = (cols[lo].0 + (kx * dx) as isize) as usize;
                    let taps = row[first..].iter().step_by(sx);
                    let outs = orow[lo..hi].iter_mut();
                    match kind {
                        PoolKind::Max => outs.zip(taps).for_each(|(o, &v)| *o = o.max(v)),
                        PoolKind::Average { .. } => outs.zip(taps).for_each(|(o, &v)| *o += v),
                    }
                }
            }
            if let PoolKind::Average { count_include_pad } = kind {
                // the taps inside the padded image are counted
                for (o, &(_, (kx0, kx1, pad_x))) in orow.iter_mut().zip(&cols) {
                    let count = if count_include_pad {
                        pad_y * pad_x
                    } else {
                        (ky1 - ky0) * (kx1 - kx0)
                    };
                    *o /= count.max(1) as f32;
                }
            }
        }
    }
    Tensor::f32(vec![n, c, oh, ow], out)
}

/// C = A(m x k) * B(k x n) on row-major slices, accumulating into `c`.
pub fn matmul_into(a: &[f32], b: &[f32], c: &mut [f32], m: usize, k: usize, n: usize) {
    for i in 0..m {
        let crow = &mut c[i * n..][..n];
        for p in 0..k {
            let av = a[i * k + p];
            let brow = &b[p * n..][..n];
            for j in 0..n {
                crow[j] += av * brow[j];
            }
        }
    }
}

/// Numpy matmul with broadcast batch dimensions; `out_shape` from shape inference.
pub fn matmul(a: &Tensor, b: &Tensor, out_shape: &[usize]) -> Tensor {
    let a2 = if a.shape.len() == 1 {
        vec![1, a.shape[0]]
    } else {
        a.shape.clone()
    };
    let b2 = if b.shape.len() == 1 {
        vec![b.shape[0], 1]
    } else {
        b.shape.clone()
    };
    let (m, k, n) = (a2[a2.len() - 2], a2[a2.len() - 1], b2[b2.len() - 1]);
    let batch =
        crate::ir::shape::broadcast(&a2[..a2.len() - 2], &b2[..b2.len() - 2]).unwrap_or_default();
    let (ad, bd) = (a.to_f32_vec(), b.to_f32_vec());
    let a_index = super::tensor_ops::broadcast_index(&a2[..a2.len() - 2], &batch);
    let b_index = super::tensor_ops::broadcast_index(&b2[..b2.len() - 2], &batch);
    let nb = numel(&batch);
    let mut out = vec![0f32; nb * m * n];
    for i in 0..nb {
        matmul_into(
            &ad[a_index[i] * m * k..][..m * k],
            &bd[b_index[i] * k * n..][..k * n],
            &mut out[i * m * n..][..m * n],
            m,
            k,
            n,
        );
    }
    Tensor::f32(out_shape.to_vec(), out)
}

/// Gemm: alpha * op(A) * op(B) + beta * C, with C broadcast to the output.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    a: &Tensor,
    b: &Tensor,
    c: Option<&Tensor>,
    alpha: f32,
    beta: f32,
    trans_a: bool,
    trans_b: bool,
) -> Tensor {
    let t = |x: &Tensor, tr: bool| {
        let (r, cc) = (x.shape[0], x.shape[1]);
        let d = x.to_f32_vec();
        if !tr {
            return (d, r, cc);
        }
        let mut o = vec![0f32; r * cc];
        for i in 0..r {
            for j in 0..cc {
                o[j * r + i] = d[i * cc + j];
            }
        }
        (o, cc, r)
    };
    let (ad, m, k) = t(a, trans_a);
    let (bd, _, n) = t(b, trans_b);
    let mut out = vec![0f32; m * n];
    matmul_into(&ad, &bd, &mut out, m, k, n);
    for v in &mut out {
        *v *= alpha;
    }
    if let Some(c) = c {
        let cb = super::tensor_ops::broadcast_to(c, &[m, n]);
        for (o, cv) in out.iter_mut().zip(cb.to_f32_vec()) {
            *o += beta * cv;
        }
    }
    Tensor::f32(vec![m, n], out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ir::AutoPad;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        /// The padded, phase-split depthwise convolution gives the direct loops' sums exactly:
        /// kernels 1 to 5 (not square), strides and dilations 1 to 3, asymmetric padding.
        #[test]
        fn the_depthwise_path_is_the_direct_loops(
            (c, h, w) in (1usize..4, 1usize..10, 1usize..10),
            (kh, kw) in (1usize..6, 1usize..6),
            (sy, sx, dy, dx) in (1usize..4, 1usize..4, 1usize..3, 1usize..3),
            pads in prop::array::uniform4(0usize..3),
            seed in any::<u64>(),
        ) {
            let window = Window {
                kernel: [kh, kw],
                strides: [sy, sx],
                dilations: [dy, dx],
                pads,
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
                (r % 2001) as f32 / 1000.0 - 1.0
            };
            let x: Vec<f32> = (0..c * h * w).map(|_| next()).collect();
            let wd: Vec<f32> = (0..c * kh * kw).map(|_| next()).collect();
            let shapes = ConvShapes { x: [1, c, h, w], w: [c, 1, kh, kw], out_hw: [oh, ow] };
            let bias: Vec<f32> = (0..c).map(|_| next()).collect();
            let start: Vec<f32> = (0..c * oh * ow).map(|i| bias[i / (oh * ow)]).collect();
            let (mut fast, mut direct) = (start.clone(), start);
            depthwise_into(&x, &wd, &shapes, &window, &mut fast);
            direct_conv_into(&x, &wd, &shapes, &window, c, &mut direct);
            prop_assert_eq!(fast, direct);
        }
    }
}
