//! Layout and elementwise operators of the float interpreter: broadcasting arithmetic, activations,
//! transpose, concat, pad, slice, gather, reductions and softmax.

use crate::ir::{Binary, DType, PadMode, Tensor, TensorData, Unary, numel, strides};

/// For every element of `out` (row-major), the flat index of the element of a tensor of shape
/// `shape` that numpy broadcasting maps onto it.
pub fn broadcast_index(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let rank = out.len();
    let s = strides(shape);
    // stride of each output axis in the input (0 where the input is broadcast)
    let mut bs = vec![0usize; rank];
    for i in 0..shape.len() {
        let o = i + rank - shape.len();
        bs[o] = if shape[i] == 1 { 0 } else { s[i] };
    }
    let total = numel(out);
    let mut idx = Vec::with_capacity(total);
    let mut counter = vec![0usize; rank];
    let mut flat = 0usize;
    for _ in 0..total {
        idx.push(flat);
        for ax in (0..rank).rev() {
            counter[ax] += 1;
            flat += bs[ax];
            if counter[ax] < out[ax] {
                break;
            }
            flat -= bs[ax] * counter[ax];
            counter[ax] = 0;
        }
    }
    idx
}

/// A tensor broadcast (materialised) to `out`.
pub fn broadcast_to(t: &Tensor, out: &[usize]) -> Tensor {
    let idx = broadcast_index(&t.shape, out);
    match &t.data {
        TensorData::F32(v) => Tensor::f32(out.to_vec(), idx.iter().map(|&i| v[i]).collect()),
        TensorData::I64(v) => Tensor::i64(out.to_vec(), idx.iter().map(|&i| v[i]).collect()),
    }
}

/// ONNX PRelu of one element: `x` where it is not negative, else `slope * x`.
fn prelu<T: Copy + PartialOrd + Default + std::ops::Mul<Output = T>>(x: T, slope: T) -> T {
    if x < T::default() { slope * x } else { x }
}

/// Elementwise a (op) b with broadcasting; integer when both inputs are integers.
pub fn binary(op: Binary, a: &Tensor, b: &Tensor, out: &[usize]) -> Tensor {
    if a.dtype() == DType::I64 && b.dtype() == DType::I64 {
        let (av, bv) = (a.to_i64_vec(), b.to_i64_vec());
        let f = |x: i64, y: i64| match op {
            Binary::Add => x.wrapping_add(y),
            Binary::Sub => x.wrapping_sub(y),
            Binary::Mul => x.wrapping_mul(y),
            Binary::Div => x.checked_div(y).unwrap_or(0),
            Binary::PRelu => prelu(x, y),
        };
        return Tensor::i64(
            out.to_vec(),
            zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, f),
        );
    }
    let (av, bv) = (a.f32_data(), b.f32_data());
    let v = match op {
        Binary::Add => zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, |x, y| x + y),
        Binary::Sub => zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, |x, y| x - y),
        Binary::Mul => zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, |x, y| x * y),
        Binary::Div => zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, |x, y| x / y),
        Binary::PRelu => zip_broadcast((&av, &a.shape), (&bv, &b.shape), out, prelu),
    };
    Tensor::f32(out.to_vec(), v)
}

/// `f(a[i], b[j])` for every element of `out` (row-major), with numpy broadcasting of `a` and
/// `b` (each given with its shape). Adjacent axes along which both operands step alike are
/// merged first, so the inner loop runs over whole rows, planes or channels (a per-channel
/// operand of an NCHW tensor: C runs of H*W with one value each).
pub fn zip_broadcast<T: Copy, U>(
    (a, a_shape): (&[T], &[usize]),
    (b, b_shape): (&[T], &[usize]),
    out: &[usize],
    f: impl Fn(T, T) -> U,
) -> Vec<U> {
    let total = numel(out);
    let mut v = Vec::with_capacity(total);
    if total == 0 {
        return v;
    }
    let (dims, sa, sb) = merged_axes(
        out,
        &broadcast_strides(a_shape, out),
        &broadcast_strides(b_shape, out),
    );
    let rank = dims.len();
    let (n, ia, ib) = (dims[rank - 1], sa[rank - 1], sb[rank - 1]);
    let mut counter = vec![0usize; rank - 1];
    let (mut oa, mut ob) = (0usize, 0usize);
    loop {
        match (ia, ib) {
            (1, 1) => v.extend(
                a[oa..oa + n]
                    .iter()
                    .zip(&b[ob..ob + n])
                    .map(|(&x, &y)| f(x, y)),
            ),
            (1, 0) => v.extend(a[oa..oa + n].iter().map(|&x| f(x, b[ob]))),
            (0, 1) => v.extend(b[ob..ob + n].iter().map(|&y| f(a[oa], y))),
            _ => v.extend((0..n).map(|k| f(a[oa + k * ia], b[ob + k * ib]))),
        }
        // the next outer index (odometer over all but the last merged axis)
        let mut ax = rank - 1;
        loop {
            if ax == 0 {
                return v;
            }
            ax -= 1;
            counter[ax] += 1;
            oa += sa[ax];
            ob += sb[ax];
            if counter[ax] < dims[ax] {
                break;
            }
            oa -= sa[ax] * counter[ax];
            ob -= sb[ax] * counter[ax];
            counter[ax] = 0;
        }
    }
}

/// The stride of each axis of `out` in a tensor of `shape` broadcast onto it (right-aligned; 0
/// along broadcast axes).
fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let s = strides(shape);
    let mut bs = vec![0usize; out.len()];
    for i in 0..shape.len() {
        bs[i + out.len() - shape.len()] = if shape[i] == 1 { 0 } else { s[i] };
    }
    bs
}

/// `out`'s axes with the size-1 axes dropped and each run of adjacent axes that both operands
/// step through contiguously (or both not at all) merged into one, with the operands' strides;
/// at least one axis.
fn merged_axes(out: &[usize], sa: &[usize], sb: &[usize]) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let (mut dims, mut ma, mut mb): (Vec<usize>, Vec<usize>, Vec<usize>) = (vec![], vec![], vec![]);
    for ((&d, &x), &y) in out.iter().zip(sa).zip(sb) {
        if d == 1 {
            continue;
        }
        if let (Some(pd), Some(px), Some(py)) = (dims.last_mut(), ma.last_mut(), mb.last_mut())
            && *px == x * d
            && *py == y * d
        {
            *pd *= d;
            *px = x;
            *py = y;
            continue;
        }
        dims.push(d);
        ma.push(x);
        mb.push(y);
    }
    if dims.is_empty() {
        (vec![1], vec![0], vec![0])
    } else {
        (dims, ma, mb)
    }
}

/// The float value of an elementwise unary function.
pub fn unary_f32(u: &Unary, x: f32) -> f32 {
    match *u {
        Unary::Relu => x.max(0.0),
        Unary::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        Unary::Tanh => x.tanh(),
        Unary::LeakyRelu { alpha } => {
            if x >= 0.0 {
                x
            } else {
                alpha * x
            }
        }
        Unary::HardSigmoid { alpha, beta } => (alpha * x + beta).clamp(0.0, 1.0),
        // onnxruntime's form: x * HardSigmoid(x) with alpha = 1/6, beta = 1/2
        Unary::HardSwish => x * (x * (1.0 / 6.0) + 0.5).clamp(0.0, 1.0),
        // the same products as the Mul of x and Sigmoid(x) it replaces
        Unary::Silu => x * (1.0 / (1.0 + (-x).exp())),
        Unary::Elu { alpha } => {
            if x >= 0.0 {
                x
            } else {
                alpha * x.exp_m1()
            }
        }
        Unary::Selu { alpha, gamma } => {
            if x > 0.0 {
                gamma * x
            } else {
                gamma * (alpha * x.exp() - alpha)
            }
        }
        Unary::Celu { alpha } => x.max(0.0) + (alpha * (x / alpha).exp_m1()).min(0.0),
        Unary::Softplus => softplus(x),
        Unary::Softsign => x / (1.0 + x.abs()),
        Unary::Mish => x * softplus(x).tanh(),
        Unary::Gelu { tanh: false } => {
            0.5 * x * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2))
        }
        Unary::Gelu { tanh: true } => {
            // sqrt(2 / pi)
            const K: f32 = 0.797_884_6;
            0.5 * x * (1.0 + (K * (x + 0.044_715 * x * x * x)).tanh())
        }
        Unary::Erf => libm::erff(x),
    }
}

/// ln(1 + e^x), without overflow for large x.
fn softplus(x: f32) -> f32 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

/// Applies a float function to every element of a float tensor in place (an integer tensor is
/// converted to float first).
pub fn apply_in_place(x: &mut Tensor, f: impl Fn(f32) -> f32) {
    match &mut x.data {
        TensorData::F32(v) => v.iter_mut().for_each(|e| *e = f(*e)),
        TensorData::I64(_) => *x = map_f32(x, f),
    }
}

/// Applies a float function to every element (integers are converted to float first).
pub fn map_f32(x: &Tensor, f: impl Fn(f32) -> f32) -> Tensor {
    Tensor::f32(
        x.shape.clone(),
        x.f32_data().iter().map(|&v| f(v)).collect(),
    )
}

/// Clip with optional bounds; integer tensors stay integer.
pub fn clip(x: &Tensor, lo: Option<f32>, hi: Option<f32>) -> Tensor {
    match &x.data {
        TensorData::I64(v) => {
            let lo = lo.map_or(i64::MIN, |l| l as i64);
            let hi = hi.map_or(i64::MAX, |h| h as i64);
            Tensor::i64(
                x.shape.clone(),
                v.iter().map(|&e| e.max(lo).min(hi)).collect(),
            )
        }
        TensorData::F32(_) => {
            let (lo, hi) = (lo.unwrap_or(f32::NEG_INFINITY), hi.unwrap_or(f32::INFINITY));
            map_f32(x, |e| e.max(lo).min(hi))
        }
    }
}

/// Gathers elements of `x` at flat indices `idx` into a tensor of shape `shape`.
fn take(x: &Tensor, idx: impl Iterator<Item = usize>, shape: Vec<usize>) -> Tensor {
    match &x.data {
        TensorData::F32(v) => Tensor::f32(shape, idx.map(|i| v[i]).collect()),
        TensorData::I64(v) => Tensor::i64(shape, idx.map(|i| v[i]).collect()),
    }
}

/// Flat input index of every output element of a strided view: output axis `a` reads input
/// position `start\[a\] + k * step\[a\]` for k in 0..count\[a\]; `perm` maps output to input axes.
fn view_index(
    in_shape: &[usize],
    perm: &[usize],
    start: &[i64],
    step: &[i64],
    count: &[usize],
) -> Vec<usize> {
    let s = strides(in_shape);
    let rank = count.len();
    let total = numel(count);
    let mut out = Vec::with_capacity(total);
    let mut k = vec![0usize; rank];
    for _ in 0..total {
        let mut flat = 0i64;
        for a in 0..rank {
            flat += (start[a] + k[a] as i64 * step[a]) * s[perm[a]] as i64;
        }
        out.push(flat as usize);
        for a in (0..rank).rev() {
            k[a] += 1;
            if k[a] < count[a] {
                break;
            }
            k[a] = 0;
        }
    }
    out
}

/// Axis permutation.
pub fn transpose(x: &Tensor, perm: &[usize], out_shape: &[usize]) -> Tensor {
    let rank = x.shape.len();
    let perm: Vec<usize> = if perm.is_empty() {
        (0..rank).rev().collect()
    } else {
        perm.to_vec()
    };
    let idx = view_index(&x.shape, &perm, &vec![0; rank], &vec![1; rank], out_shape);
    take(x, idx.into_iter(), out_shape.to_vec())
}

/// Slice with per-axis (start, step, count) from shape inference.
pub fn slice(x: &Tensor, ranges: &[(i64, i64, usize)]) -> Tensor {
    let rank = x.shape.len();
    let start: Vec<i64> = ranges.iter().map(|r| r.0).collect();
    let step: Vec<i64> = ranges.iter().map(|r| r.1).collect();
    let count: Vec<usize> = ranges.iter().map(|r| r.2).collect();
    let perm: Vec<usize> = (0..rank).collect();
    let idx = view_index(&x.shape, &perm, &start, &step, &count);
    take(x, idx.into_iter(), count)
}

/// Channel `c` of the output is channel `indices[c]` of `x` (axis 1, f32).
pub fn gather_channels(x: &Tensor, indices: &[usize]) -> Tensor {
    let (n, c) = (x.shape[0], x.shape[1]);
    let inner = numel(&x.shape[2..]);
    let xd = x.to_f32_vec();
    let mut out = Vec::with_capacity(n * indices.len() * inner);
    for b in 0..n {
        for &i in indices {
            out.extend_from_slice(&xd[(b * c + i) * inner..][..inner]);
        }
    }
    let mut shape = x.shape.clone();
    shape[1] = indices.len();
    Tensor::f32(shape, out)
}

/// Concatenation along `axis` (already normalised).
pub fn concat(inputs: &[&Tensor], axis: usize, out_shape: &[usize]) -> Tensor {
    let outer = numel(&out_shape[..axis]);
    let inner = numel(&out_shape[axis + 1..]);
    let is_int = inputs.first().is_some_and(|t| t.dtype() == DType::I64);
    let mut f = Vec::new();
    let mut i = Vec::new();
    for o in 0..outer {
        for t in inputs {
            let block = t.shape[axis] * inner;
            match &t.data {
                TensorData::F32(v) => f.extend_from_slice(&v[o * block..][..block]),
                TensorData::I64(v) => i.extend_from_slice(&v[o * block..][..block]),
            }
        }
    }
    if is_int {
        Tensor::i64(out_shape.to_vec(), i)
    } else {
        Tensor::f32(out_shape.to_vec(), f)
    }
}

/// Gather along `axis` with (possibly negative) indices; out-of-range indices are an error.
pub fn gather(
    x: &Tensor,
    indices: &Tensor,
    axis: usize,
    out_shape: &[usize],
) -> Result<Tensor, String> {
    let dim = x.shape[axis] as i64;
    let outer = numel(&x.shape[..axis]);
    let inner = numel(&x.shape[axis + 1..]);
    let mut idx = Vec::with_capacity(numel(out_shape));
    let ind = indices.to_i64_vec();
    for &k in &ind {
        if k < -dim || k >= dim {
            return Err(format!("index {k} is out of range for axis of size {dim}"));
        }
    }
    for o in 0..outer {
        for &k in &ind {
            let k = if k < 0 { k + dim } else { k } as usize;
            for j in 0..inner {
                idx.push((o * x.shape[axis] + k) * inner + j);
            }
        }
    }
    Ok(take(x, idx.into_iter(), out_shape.to_vec()))
}

/// Pad with explicit amounts per axis ([begin.., end..], negative crops).
pub fn pad(
    x: &Tensor,
    pads: &[i64],
    mode: PadMode,
    value: f32,
    out_shape: &[usize],
) -> Result<Tensor, String> {
    let rank = x.shape.len();
    if mode != PadMode::Constant && x.shape.iter().zip(pads).any(|(&d, &p)| d == 0 && p != 0) {
        return Err("reflect and edge padding need a non-empty input".into());
    }
    if mode == PadMode::Reflect
        && (0..rank).any(|a| {
            x.shape[a] > 0 && (pads[a] >= x.shape[a] as i64 || pads[a + rank] >= x.shape[a] as i64)
        })
    {
        return Err("reflect padding must be smaller than the input dimension".into());
    }
    let xs = strides(&x.shape);
    let total = numel(out_shape);
    let xv = x.to_f32_vec();
    let mut out = Vec::with_capacity(total);
    let mut k = vec![0usize; rank];
    for _ in 0..total {
        let mut flat = Some(0usize);
        for a in 0..rank {
            let d = x.shape[a] as i64;
            let mut p = k[a] as i64 - pads[a];
            if p < 0 || p >= d {
                p = match mode {
                    PadMode::Constant => {
                        flat = None;
                        break;
                    }
                    PadMode::Edge => p.clamp(0, d - 1),
                    PadMode::Reflect => {
                        let period = 2 * (d - 1);
                        if period == 0 {
                            0
                        } else {
                            let m = p.rem_euclid(period);
                            if m < d { m } else { period - m }
                        }
                    }
                };
            }
            if let Some(f) = flat.as_mut() {
                *f += p as usize * xs[a];
            }
        }
        out.push(flat.map_or(value, |f| xv[f]));
        for a in (0..rank).rev() {
            k[a] += 1;
            if k[a] < out_shape[a] {
                break;
            }
            k[a] = 0;
        }
    }
    let t = Tensor::f32(out_shape.to_vec(), out);
    Ok(if x.dtype() == DType::I64 {
        cast(&t, DType::I64)
    } else {
        t
    })
}

/// Mean over the given (sorted, normalised) axes; `out_shape` from shape inference.
pub fn reduce_mean(x: &Tensor, axes: &[usize], out_shape: &[usize]) -> Tensor {
    let rank = x.shape.len();
    // reduced shape with kept dims of size 1, for index mapping
    let kept: Vec<usize> = (0..rank)
        .map(|a| if axes.contains(&a) { 1 } else { x.shape[a] })
        .collect();
    let n = numel(&kept);
    let mut sum = vec![0f64; n];
    let xv = x.f32_data();
    let count = (numel(&x.shape) / n.max(1)).max(1) as f64;
    let mean = |sum: Vec<f64>| {
        Tensor::f32(
            out_shape.to_vec(),
            sum.iter().map(|&s| (s / count) as f32).collect(),
        )
    };
    // the trailing axes (a global pool): each mean is one contiguous run, summed in order (the
    // same sums as the general walk below)
    let first = rank - (0..rank).filter(|a| axes.contains(a)).count();
    if (first..rank).all(|a| axes.contains(&a)) {
        let run = numel(&x.shape[first..]).max(1);
        for (s, chunk) in sum.iter_mut().zip(xv.chunks(run)) {
            *s = chunk.iter().fold(0f64, |acc, &v| acc + v as f64);
        }
        return mean(sum);
    }
    // each element's mean: the kept shape broadcast onto the input's, in element order
    for (&v, flat) in xv.iter().zip(broadcast_index(&kept, &x.shape)) {
        sum[flat] += v as f64;
    }
    mean(sum)
}

/// The max over `axes` (sorted), into `out_shape`.
pub fn reduce_max(x: &Tensor, axes: &[usize], out_shape: &[usize]) -> Tensor {
    let kept: Vec<usize> = (0..x.shape.len())
        .map(|a| if axes.contains(&a) { 1 } else { x.shape[a] })
        .collect();
    let mut max = vec![f32::NEG_INFINITY; numel(&kept)];
    for (&v, flat) in x.f32_data().iter().zip(broadcast_index(&kept, &x.shape)) {
        // NaN propagates, as onnxruntime's max does
        if v > max[flat] || v.is_nan() {
            max[flat] = v;
        }
    }
    Tensor::f32(out_shape.to_vec(), max)
}

/// Softmax along `axis`; with `coerce_2d` (opset < 13) over all axes from `axis` on.
pub fn softmax(x: &Tensor, axis: usize, coerce_2d: bool) -> Tensor {
    let xv = x.to_f32_vec();
    let mut out = vec![0f32; xv.len()];
    let (outer, len, inner) = if coerce_2d {
        (numel(&x.shape[..axis]), numel(&x.shape[axis..]), 1)
    } else {
        (
            numel(&x.shape[..axis]),
            x.shape[axis],
            numel(&x.shape[axis + 1..]),
        )
    };
    for o in 0..outer {
        for i in 0..inner {
            let at = |j: usize| (o * len + j) * inner + i;
            let max = (0..len)
                .map(|j| xv[at(j)])
                .fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0f32;
            for j in 0..len {
                let e = (xv[at(j)] - max).exp();
                out[at(j)] = e;
                sum += e;
            }
            for j in 0..len {
                out[at(j)] /= sum;
            }
        }
    }
    Tensor::f32(x.shape.clone(), out)
}

/// Inference-mode batch normalisation over axis 1.
pub fn batch_norm(
    x: &Tensor,
    scale: &[f32],
    bias: &[f32],
    mean: &[f32],
    var: &[f32],
    eps: f32,
) -> Tensor {
    let c = x.shape[1];
    let inner = numel(&x.shape[2..]);
    let mut xv = x.to_f32_vec();
    for (i, v) in xv.iter_mut().enumerate() {
        let ch = (i / inner) % c;
        *v = (*v - mean[ch]) / (var[ch] + eps).sqrt() * scale[ch] + bias[ch];
    }
    Tensor::f32(x.shape.clone(), xv)
}

/// Element type conversion.
pub fn cast(x: &Tensor, to: DType) -> Tensor {
    match to {
        DType::F32 => Tensor::f32(x.shape.clone(), x.to_f32_vec()),
        DType::I64 => Tensor::i64(x.shape.clone(), x.to_i64_vec()),
    }
}

/// The parameter of element `i` of a tensor of `shape`: one value, or one per slice of `axis`.
fn per_slice(p: &[f64], shape: &[usize], axis: usize, i: usize) -> f64 {
    if p.len() == 1 {
        p[0]
    } else {
        let inner: usize = shape[axis + 1..].iter().product();
        p[(i / inner) % shape[axis]]
    }
}

/// ONNX QuantizeLinear: clamp(round_half_even(x / scale) + zero_point, lo, hi) as integer codes.
pub fn quantize_linear(
    x: &Tensor,
    scale: &Tensor,
    zero: Option<&Tensor>,
    axis: usize,
    (lo, hi): (i64, i64),
) -> Tensor {
    let s: Vec<f64> = scale.to_f32_vec().iter().map(|&v| v as f64).collect();
    let z: Vec<f64> = zero.map_or(vec![0.0], |t| {
        t.to_i64_vec().iter().map(|&v| v as f64).collect()
    });
    let codes = x
        .to_f32_vec()
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let q = (v as f64 / per_slice(&s, &x.shape, axis, i)).round_ties_even()
                + per_slice(&z, &x.shape, axis, i);
            q.clamp(lo as f64, hi as f64) as i64
        })
        .collect();
    Tensor::i64(x.shape.clone(), codes)
}

/// ONNX DequantizeLinear: (x - zero_point) * scale.
pub fn dequantize_linear(x: &Tensor, scale: &Tensor, zero: Option<&Tensor>, axis: usize) -> Tensor {
    let s: Vec<f64> = scale.to_f32_vec().iter().map(|&v| v as f64).collect();
    let z: Vec<f64> = zero.map_or(vec![0.0], |t| {
        t.to_i64_vec().iter().map(|&v| v as f64).collect()
    });
    let data = x
        .to_i64_vec()
        .iter()
        .enumerate()
        .map(|(i, &q)| {
            ((q as f64 - per_slice(&z, &x.shape, axis, i)) * per_slice(&s, &x.shape, axis, i))
                as f32
        })
        .collect();
    Tensor::f32(x.shape.clone(), data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        /// The merged-axes broadcast pairs the same elements as the flat broadcast index, for any
        /// pair of shapes that broadcast (ranks 0 to 4, each axis kept or 1).
        #[test]
        fn merged_axes_broadcast_pairs_the_same_elements(
            out in prop::collection::vec(1usize..4, 0..5),
            keep_a in prop::collection::vec(any::<bool>(), 5),
            keep_b in prop::collection::vec(any::<bool>(), 5),
            (drop_a, drop_b) in (0usize..3, 0usize..3),
        ) {
            let shape = |keep: &[bool], drop: usize| -> Vec<usize> {
                out.iter().zip(keep).skip(drop.min(out.len())).map(|(&d, &k)| if k { d } else { 1 }).collect()
            };
            let (a, b) = (shape(&keep_a, drop_a), shape(&keep_b, drop_b));
            let av: Vec<i64> = (0..numel(&a) as i64).collect();
            let bv: Vec<i64> = (0..numel(&b) as i64).map(|v| v * 1000).collect();
            let got = zip_broadcast((&av, &a), (&bv, &b), &out, |x, y| x + y);
            let (ia, ib) = (broadcast_index(&a, &out), broadcast_index(&b, &out));
            let want: Vec<i64> = ia.iter().zip(&ib).map(|(&i, &j)| av[i] + bv[j]).collect();
            prop_assert_eq!(got, want);
        }
    }
}
