//! Activations as exporters write them out become the one operator each is:
//! `relu6(x + 3) / 6` (Add, Clip(0, 6), Div by 6 or Mul by 1/6) is HardSigmoid(1/6, 1/2);
//! `x * HardSigmoid(x)` with those constants, and `x * relu6(x + 3) / 6` (the Mul before or after
//! the division) are HardSwish (what exporters before opset 14 write); `x * sigmoid(x)` is SiLU
//! (ONNX has no operator for it); `x * (1 + erf(x / sqrt 2)) * 0.5` is GELU (what torch.onnx writes
//! before opset 20). Each is then one table in the quantized graph instead of two to
//! four layers with their rounding. A PRelu with a constant slope becomes a LeakyRelu, or, with
//! one slope per channel, the kernels nfc has ([`prelu`]).

use crate::error::Result;
use crate::ir::{Binary, Graph, Op, Unary, ValueId};

/// The scalar value of constant `v`, if it is one.
fn scalar(g: &Graph, v: Option<ValueId>) -> Option<f32> {
    let t = g.constant(v?)?;
    match t.to_f32_vec().as_slice() {
        [x] => Some(*x),
        _ => None,
    }
}

/// The node making `v` and its two operands, if it is `op`. (The operands' other uses do not
/// matter: the rewritten node computes the same value, and what is left unused goes.)
fn binary(g: &Graph, v: ValueId, op: Binary) -> Option<(usize, ValueId, ValueId)> {
    let p = g.producer(v)?;
    let n = &g.nodes[p];
    (n.op == Op::Binary(op)).then_some((p, n.input(0)?, n.input(1)?))
}

/// Whether `v` is `c * w` or `w / (1/c)` for a scalar constant: the other operand, given
/// `v` = `Div(w, d)` with d = 1/c or `Mul(w, c)` in either order.
fn scaled(g: &Graph, v: ValueId, c: f32) -> Option<ValueId> {
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
    if let Some((_, w, d)) = binary(g, v, Binary::Div)
        && scalar(g, Some(d)).is_some_and(|d| close(d, 1.0 / c))
    {
        return Some(w);
    }
    let (_, a, b) = binary(g, v, Binary::Mul)?;
    match (scalar(g, Some(a)), scalar(g, Some(b))) {
        (_, Some(s)) if close(s, c) => Some(a),
        (Some(s), _) if close(s, c) => Some(b),
        _ => None,
    }
}

/// `x` when `v` is `Clip(x + 3, 0, 6)` (the 3 on either side of the Add).
fn relu6_plus_3(g: &Graph, v: ValueId) -> Option<ValueId> {
    let p = g.producer(v)?;
    let n = &g.nodes[p];
    if n.op != Op::Clip || scalar(g, n.input(1)) != Some(0.0) || scalar(g, n.input(2)) != Some(6.0)
    {
        return None;
    }
    let (_, a, b) = binary(g, n.input(0)?, Binary::Add)?;
    match (scalar(g, Some(a)), scalar(g, Some(b))) {
        (_, Some(3.0)) => Some(a),
        (Some(3.0), _) => Some(b),
        _ => None,
    }
}

/// `x` when `v` is HardSigmoid(x) in either form: the operator with alpha 1/6 and beta 1/2, or
/// `relu6(x + 3) / 6`.
fn hard_sigmoid_of(g: &Graph, v: ValueId) -> Option<ValueId> {
    let p = g.producer(v)?;
    if let Op::Unary(Unary::HardSigmoid { alpha, beta }) = g.nodes[p].op {
        return ((alpha - 1.0 / 6.0).abs() < 1e-6 && (beta - 0.5).abs() < 1e-6)
            .then(|| g.nodes[p].input(0))
            .flatten();
    }
    relu6_plus_3(g, scaled(g, v, 1.0 / 6.0)?)
}

/// `x` when `v` is HardSwish(x) written out: `x * HardSigmoid(x)`, or `(x * relu6(x + 3)) / 6`.
fn hard_swish_of(g: &Graph, v: ValueId) -> Option<ValueId> {
    let of_product = |m: ValueId| {
        let (_, a, b) = binary(g, m, Binary::Mul)?;
        [(a, b), (b, a)].into_iter().find_map(|(x, other)| {
            let inner = hard_sigmoid_of(g, other).or_else(|| relu6_plus_3(g, other))?;
            (inner == x).then_some((x, other))
        })
    };
    // x * HardSigmoid(x)
    if let Some((x, other)) = of_product(v)
        && hard_sigmoid_of(g, other) == Some(x)
    {
        return Some(x);
    }
    // (x * relu6(x + 3)) / 6
    let m = scaled(g, v, 1.0 / 6.0)?;
    let (x, other) = of_product(m)?;
    (relu6_plus_3(g, other) == Some(x)).then_some(x)
}

/// `x` when `v` is `x * Sigmoid(x)` (either order).
fn silu_of(g: &Graph, v: ValueId) -> Option<ValueId> {
    let (_, a, b) = binary(g, v, Binary::Mul)?;
    [(a, b), (b, a)].into_iter().find_map(|(x, s)| {
        let p = g.producer(s)?;
        (g.nodes[p].op == Op::Unary(Unary::Sigmoid) && g.nodes[p].input(0) == Some(x)).then_some(x)
    })
}

/// `x` when `v` is `1 + erf(x / sqrt 2)` (the 1 on either side, the scaling a Div or a Mul).
fn one_plus_erf(g: &Graph, v: ValueId) -> Option<ValueId> {
    let (_, a, b) = binary(g, v, Binary::Add)?;
    let e = match (scalar(g, Some(a)), scalar(g, Some(b))) {
        (_, Some(1.0)) => a,
        (Some(1.0), _) => b,
        _ => return None,
    };
    let p = g.producer(e)?;
    if g.nodes[p].op != Op::Unary(Unary::Erf) {
        return None;
    }
    scaled(g, g.nodes[p].input(0)?, std::f32::consts::FRAC_1_SQRT_2)
}

/// `x` when `v` is GELU written out with Erf, as torch.onnx before opset 20 writes it:
/// `(x * (1 + erf(x / sqrt 2))) * 0.5`, or `(x * 0.5) * (1 + erf(x / sqrt 2))`, any operand order.
fn gelu_of(g: &Graph, v: ValueId) -> Option<ValueId> {
    let (_, a, b) = binary(g, v, Binary::Mul)?;
    [(a, b), (b, a)].into_iter().find_map(|(p, q)| {
        // x * 0.5 times 1 + erf(x / sqrt 2)
        if let Some(x) = scaled(g, p, 0.5)
            && one_plus_erf(g, q) == Some(x)
        {
            return Some(x);
        }
        // (x times 1 + erf(x / sqrt 2)) * 0.5
        if scalar(g, Some(q)).is_some_and(|h| (h - 0.5).abs() <= 1e-6) {
            let (_, c, d) = binary(g, p, Binary::Mul)?;
            return [(c, d), (d, c)]
                .into_iter()
                .find_map(|(x, e)| (one_plus_erf(g, e) == Some(x)).then_some(x));
        }
        None
    })
}

/// Rewrites the written-out forms (see the module comment); the nodes they leave unused go with
/// the dead-code pass.
pub fn written_out(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    for i in 0..g.nodes.len() {
        let Some(&out) = g.nodes[i].outputs.first() else {
            continue;
        };
        let (unary, x) = if let Some(x) = hard_swish_of(g, out) {
            (Unary::HardSwish, x)
        } else if let Some(x) = silu_of(g, out) {
            (Unary::Silu, x)
        } else if let Some(x) = gelu_of(g, out) {
            (Unary::Gelu { tanh: false }, x)
        } else if matches!(g.nodes[i].op, Op::Binary(_))
            && let Some(x) = hard_sigmoid_of(g, out)
        {
            (
                Unary::HardSigmoid {
                    alpha: 1.0 / 6.0,
                    beta: 0.5,
                },
                x,
            )
        } else {
            continue;
        };
        let node = &mut g.nodes[i];
        node.op = Op::Unary(unary);
        node.inputs = vec![Some(x)];
        count += 1;
    }
    Ok(count)
}

/// A PRelu's slope as one value, or as one value per channel (axis 1 of `x`'s shape), if it is a
/// constant that broadcasts so.
enum Slope {
    One(f32),
    PerChannel(Vec<f32>),
}

fn slope_of(g: &Graph, x: ValueId, s: ValueId) -> Option<Slope> {
    let t = g.constant(s)?;
    let v = t.to_f32_vec();
    let first = *v.first()?;
    if v.iter().all(|&e| e == first) {
        return Some(Slope::One(first));
    }
    let xs = &g.value(x).shape;
    let rank = xs.len();
    if rank < 2 || t.shape.len() > rank {
        return None;
    }
    // right-aligned against x (unidirectional broadcasting): only the channel axis may be > 1
    let lead = rank - t.shape.len();
    let per_channel = t
        .shape
        .iter()
        .enumerate()
        .all(|(k, &d)| d == 1 || (k + lead == 1 && d == xs[1]));
    per_channel.then_some(Slope::PerChannel(v))
}

/// PRelu with a constant slope: one slope is a LeakyRelu (one table); one per channel becomes
/// `Relu(x) * (1 - s) + x * s` (a clamp, two Muls by per-channel constants and an Add, all
/// kernels nfc has; exact in f32 up to one rounding where x >= 0). A computed slope, or one that
/// varies along H or W, stays and the quantizer says so.
pub fn prelu(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let n = &g.nodes[i];
        let (Op::Binary(Binary::PRelu), Some(x), Some(s)) = (&n.op, n.input(0), n.input(1)) else {
            i += 1;
            continue;
        };
        let (name, y) = (n.name.clone(), n.outputs[0]);
        match slope_of(g, x, s) {
            Some(Slope::One(alpha)) => {
                let node = &mut g.nodes[i];
                node.op = Op::Unary(Unary::LeakyRelu { alpha });
                node.inputs = vec![Some(x)];
                i += 1;
                count += 1;
            }
            Some(Slope::PerChannel(s)) => {
                let rank = g.value(x).shape.len();
                let mut shape = vec![1; rank];
                shape[1] = s.len();
                let keep: Vec<f32> = s.iter().map(|&v| 1.0 - v).collect();
                let keep = g.add_constant(
                    &format!("{name}_one_minus_slope"),
                    crate::ir::Tensor::f32(shape.clone(), keep),
                );
                let slope =
                    g.add_constant(&format!("{name}_slope"), crate::ir::Tensor::f32(shape, s));
                let x_shape = g.value(x).shape.clone();
                let pos = super::derived(g, x, "relu", x_shape.clone());
                let kept = super::derived(g, x, "relu_kept", x_shape.clone());
                let scaled = super::derived(g, x, "sloped", x_shape);
                let node =
                    |suffix: &str, op: Op, inputs: Vec<ValueId>, out: ValueId| crate::ir::Node {
                        name: format!("{name}_{suffix}"),
                        op,
                        inputs: inputs.into_iter().map(Some).collect(),
                        outputs: vec![out],
                    };
                let nodes = [
                    node("relu", Op::Unary(Unary::Relu), vec![x], pos),
                    node("keep", Op::Binary(Binary::Mul), vec![pos, keep], kept),
                    node("slope", Op::Binary(Binary::Mul), vec![x, slope], scaled),
                    node("add", Op::Binary(Binary::Add), vec![kept, scaled], y),
                ];
                g.nodes.splice(i..=i, nodes);
                i += 4;
                count += 1;
            }
            None => i += 1,
        }
    }
    Ok(count)
}
