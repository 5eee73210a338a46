//! Fully connected layers become convolutions: a Gemm or MatMul of a `[1, K]` row by constant
//! weights is a Conv whose kernel covers the whole `[1, C, H, W]` image that was flattened into
//! the row (C*H*W = K; Flatten's order is C, H, W, which is the kernel's), or a 1x1 Conv of a
//! `[1, K, 1, 1]` view of it. So the quantizer, the planner and the kernels see one operator, the
//! convolution, and a classifier head (global pool, Flatten, Gemm) compiles like any pointwise
//! layer. A Reshape back to `[1, N]` keeps the graph's shapes; a constant Add after a MatMul
//! becomes the Conv's bias.

use super::{derived, sole_consumer};
use crate::error::Result;
use crate::ir::{Graph, Node, Op, Tensor, ValueId, Window};

/// The `[1, K]` row `a` as a 4-D image `[1, C, H, W]` with C*H*W = K, looking through what made
/// it: a Reshape (or Flatten) of a 4-D value, a global pool without keepdims (given them back),
/// or an elementwise activation of such a row (moved before the flattening, where it computes
/// the same values). None when `a` has no 4-D origin.
fn image_of(g: &mut Graph, a: ValueId) -> Option<ValueId> {
    let k: usize = g.value(a).shape.iter().product();
    let p = g.producer(a)?;
    match g.nodes[p].op {
        Op::Reshape { .. } => {
            let x = g.nodes[p].input(0)?;
            let s = &g.value(x).shape;
            (s.len() == 4 && s[0] == 1 && s.iter().product::<usize>() == k).then_some(x)
        }
        Op::GlobalAvgPool { keepdims: false } if sole_consumer(g, a).is_some() => {
            g.nodes[p].op = Op::GlobalAvgPool { keepdims: true };
            g.value_mut(a).shape = vec![1, k, 1, 1];
            Some(a)
        }
        Op::Unary(_) | Op::Clip if sole_consumer(g, a).is_some() => {
            let x = image_of(g, g.nodes[p].input(0)?)?;
            g.nodes[p].inputs[0] = Some(x);
            g.value_mut(a).shape = g.value(x).shape.clone();
            Some(a)
        }
        _ => None,
    }
}

/// A fully connected layer's constants: `n` outputs of `k` inputs, weights `[N, K]` (row n,
/// column k) scaled by alpha, the bias scaled by beta if it has one.
struct Dense {
    n: usize,
    k: usize,
    weights: Vec<f32>,
    bias: Option<Vec<f32>>,
}

/// The constants of a Gemm or MatMul node, or None when the node is not a fully connected layer
/// nfc rewrites.
fn dense_weights(g: &Graph, node: &Node) -> Option<Dense> {
    let a = g.value(node.input(0)?);
    let b = g.constant(node.input(1)?)?;
    if a.shape.len() != 2 || a.shape[0] != 1 || b.shape.len() != 2 {
        return None;
    }
    let k = a.shape[1];
    let bv = b.to_f32_vec();
    let (trans_b, alpha, beta) = match node.op {
        Op::Gemm {
            alpha,
            beta,
            trans_a: false,
            trans_b,
        } => (trans_b, alpha, beta),
        Op::MatMul => (false, 1.0, 0.0),
        _ => return None,
    };
    let n = if trans_b { b.shape[0] } else { b.shape[1] };
    if (if trans_b { b.shape[1] } else { b.shape[0] }) != k {
        return None;
    }
    let w = (0..n * k)
        .map(|i| {
            let (row, col) = (i / k, i % k);
            alpha
                * if trans_b {
                    bv[row * k + col]
                } else {
                    bv[col * n + row]
                }
        })
        .collect();
    let bias = match (&node.op, node.input(2)) {
        (Op::Gemm { .. }, Some(c)) => {
            let c = g.constant(c)?.to_f32_vec();
            match c.len() {
                1 => Some(vec![beta * c[0]; n]),
                len if len == n => Some(c.iter().map(|v| beta * v).collect()),
                _ => return None,
            }
        }
        _ => None,
    };
    Some(Dense {
        n,
        k,
        weights: w,
        bias,
    })
}

/// A constant Add of `[N]` (or `[1, N]`) to `y`, when it is `y`'s only consumer: its node and
/// the constant.
fn bias_add(g: &Graph, y: ValueId, n: usize) -> Option<(usize, Vec<f32>)> {
    let c = sole_consumer(g, y)?;
    let node = &g.nodes[c];
    if node.op != Op::Binary(crate::ir::Binary::Add) {
        return None;
    }
    let other = if node.input(0) == Some(y) {
        node.input(1)?
    } else {
        node.input(0)?
    };
    let t = g.constant(other)?;
    (t.shape.iter().product::<usize>() == n && g.value(node.outputs[0]).shape == [1, n])
        .then(|| (c, t.to_f32_vec()))
}

/// A Reshape node of `x` to `shape`, writing `out`.
fn reshape(g: &mut Graph, name: &str, x: ValueId, out: ValueId) -> Node {
    let shape = g.value(out).shape.clone();
    let dims = Tensor::i64(vec![shape.len()], shape.iter().map(|&d| d as i64).collect());
    let c = g.add_constant(&format!("{name}_shape"), dims);
    Node {
        name: name.to_string(),
        op: Op::Reshape { allowzero: false },
        inputs: vec![Some(x), Some(c)],
        outputs: vec![out],
    }
}

/// Rewrites every fully connected Gemm/MatMul into a Conv (see the module comment).
pub fn dense_to_conv(g: &mut Graph) -> Result<usize> {
    let mut count = 0;
    let mut i = 0;
    while i < g.nodes.len() {
        let Some(Dense {
            n,
            k,
            weights: w,
            bias,
        }) = dense_weights(g, &g.nodes[i])
        else {
            i += 1;
            continue;
        };
        let a = g.nodes[i].input(0).expect("checked");
        let name = g.nodes[i].name.clone();
        // the image the row was flattened from, or a [1, K, 1, 1] view of the row
        let image = match image_of(g, a) {
            Some(x) => x,
            None => {
                let x = derived(g, a, "image", vec![1, k, 1, 1]);
                let node = reshape(g, &format!("{name}_image"), a, x);
                g.nodes.insert(i, node);
                i += 1;
                x
            }
        };
        let [_, c, h, wd] = <[usize; 4]>::try_from(g.value(image).shape.clone()).expect("4-D");
        let mut out = g.nodes[i].outputs[0];
        let mut bias = bias.unwrap_or_else(|| vec![0.0; n]);
        if let Some((add, extra)) = bias_add(g, out, n) {
            for (b, e) in bias.iter_mut().zip(extra) {
                *b += e;
            }
            out = g.nodes[add].outputs[0];
            g.nodes.remove(add);
        }
        let y = derived(g, out, "conv", vec![1, n, 1, 1]);
        let weights = g.add_constant(
            &format!("{name}_weights"),
            Tensor::f32(vec![n, c, h, wd], w),
        );
        let b = g.add_constant(&format!("{name}_bias"), Tensor::f32(vec![n], bias));
        let node = &mut g.nodes[i];
        node.op = Op::Conv {
            window: Window::valid([h, wd]),
            group: 1,
            activation: None,
        };
        node.inputs = vec![Some(image), Some(weights), Some(b)];
        node.outputs = vec![y];
        let back = reshape(g, &format!("{name}_row"), y, out);
        g.nodes.insert(i + 1, back);
        count += 1;
        i += 2;
    }
    // the Reshapes an activation was moved above are unused now: with them gone the activation
    // is the Conv's only consumer and fuses into it
    let unused: Vec<usize> = (0..g.nodes.len())
        .filter(|&n| {
            let node = &g.nodes[n];
            matches!(node.op, Op::Reshape { .. })
                && node
                    .outputs
                    .iter()
                    .all(|&o| g.consumers(o).is_empty() && !g.is_output(o))
        })
        .collect();
    for n in unused.into_iter().rev() {
        g.nodes.remove(n);
    }
    Ok(count)
}
