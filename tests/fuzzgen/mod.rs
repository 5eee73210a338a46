//! A generator of small random CNNs for differential testing of the back end, in the manner of
//! `cranelift-fuzzgen`: every operator family (pointwise, depthwise and dense convolutions with
//! random strides, dilations and paddings; transposed ones with random crops and output padding;
//! channel splits, slices and shuffles; average, max and global pools; tables and clamps;
//! Mul/Add/Sub with every broadcast form in either operand order; x2 resizes; channel concats,
//! also of one tensor into several),
//! random shapes, random int16 tensors and random L1/L2 budgets that force splits, remainder
//! tiles and L3 spills. Each case is run through the whole `nfc compile` and
//! `nfc verify --layers --async-check` (the host C against the integer interpreter, every layer
//! bit for bit, the outputs with the adversarial asynchronous DMA), then `nfc verify --layers`
//! with the GAP8 kernel forms (the GAP8 builtins in portable C).
//!
//! Shared by `tests/backend_fuzz.rs` (a fixed, deterministic set of seeds that CI runs) and the
//! cargo-fuzz target `fuzz/fuzz_targets/backend.rs` (seeds from the fuzzer's bytes).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use nfc::onnx::write::{Attr, ModelWriter};

/// SplitMix64: a small, fixed generator, so a seed names one case forever.
pub struct Rng(u64);

impl Rng {
    /// The generator for `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x5DEE_CE66_D1CE_4E5B)
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in lo..=hi.
    pub fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next() % (hi - lo + 1) as u64) as usize
    }

    /// True with probability 1/n.
    pub fn one_in(&mut self, n: usize) -> bool {
        self.range(1, n) == 1
    }

    /// One of the items.
    pub fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.range(0, items.len() - 1)]
    }

    /// `n` values in about [-scale, scale].
    pub fn values(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n)
            .map(|_| ((self.next() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale)
            .collect()
    }
}

/// One generated case: the model, its input shapes, the flags to compile it with.
pub struct Case {
    /// the serialized ONNX model
    pub model: Vec<u8>,
    /// graph inputs
    pub inputs: Vec<(String, Vec<usize>)>,
    /// `nfc compile` flags beyond the model, build and calibration folder
    pub flags: Vec<String>,
    /// the operators, in order, for the failure message
    pub ops: Vec<String>,
}

/// A tensor the graph has made so far: its name and [C, H, W].
#[derive(Clone)]
struct Value {
    name: String,
    chw: [usize; 3],
}

/// A convolution to add: output channels, kernel size, groups, stride, dilation, pads.
#[derive(Clone, Copy)]
struct Conv {
    m: usize,
    k: usize,
    group: usize,
    stride: usize,
    dil: usize,
    pads: [usize; 4],
}

impl Conv {
    /// A 1x1 convolution to `m` channels.
    fn pointwise(m: usize) -> Conv {
        Conv {
            m,
            k: 1,
            group: 1,
            stride: 1,
            dil: 1,
            pads: [0; 4],
        }
    }
}

struct Builder {
    w: ModelWriter,
    rng: Rng,
    values: Vec<Value>,
    ops: Vec<String>,
    n: usize,
    /// outputs of convolutions (candidates for --int16)
    conv_outputs: Vec<String>,
    /// which later families are drawn: 0 none (the cases seeds gave before they were added),
    /// 1 transposed convolutions, 2 also channel gathers (split, slice, shuffle), 3 also
    /// one-sided activations read by the layers that take a zero point, 4 also concats of
    /// earlier values (DenseNet's: one tensor in several concats), 5 also concats of a
    /// fixed-range tensor (a Sigmoid's, whose table has a fixed scale) with a wide one (the
    /// clipping class: the concat's one scale must hold both)
    families: usize,
}

fn ints(v: &[usize]) -> Attr {
    Attr::Ints(v.iter().map(|&x| x as i64).collect())
}

impl Builder {
    fn fresh(&mut self, what: &str) -> String {
        self.n += 1;
        format!("{what}{}", self.n)
    }

    fn push(&mut self, name: String, chw: [usize; 3], op: String) -> Value {
        self.ops.push(op);
        let v = Value { name, chw };
        self.values.push(v.clone());
        v
    }

    /// A recent value (later values more likely), so chains grow deep.
    fn operand(&mut self) -> Value {
        let n = self.values.len();
        let i = n - 1 - self.rng.range(0, (n - 1).min(2));
        self.values[i].clone()
    }

    fn conv(&mut self, x: &Value, spec: Conv) -> Option<Value> {
        let Conv {
            m,
            k,
            group,
            stride,
            dil,
            pads,
        } = spec;
        let [c, h, w] = x.chw;
        let ext = dil * (k - 1) + 1;
        if h + pads[0] + pads[2] < ext || w + pads[1] + pads[3] < ext {
            return None;
        }
        let oh = (h + pads[0] + pads[2] - ext) / stride + 1;
        let ow = (w + pads[1] + pads[3] - ext) / stride + 1;
        let name = self.fresh("conv");
        let cg = c / group;
        let wv = self
            .rng
            .values(m * cg * k * k, 1.0 / ((cg * k * k) as f32).sqrt());
        let bv = self.rng.values(m, 0.3);
        self.w.init_f32(&format!("{name}_w"), &[m, cg, k, k], &wv);
        self.w.init_f32(&format!("{name}_b"), &[m], &bv);
        let out = format!("{name}_y");
        self.w.node(
            "Conv",
            &name,
            &[&x.name, &format!("{name}_w"), &format!("{name}_b")],
            &[&out],
            &[
                ("kernel_shape", ints(&[k, k])),
                ("strides", ints(&[stride, stride])),
                ("dilations", ints(&[dil, dil])),
                ("pads", ints(&pads)),
                ("group", Attr::Int(group as i64)),
            ],
        );
        self.conv_outputs.push(out.clone());
        Some(self.push(
            out,
            [m, oh, ow],
            format!("Conv(m={m},k={k},g={group},s={stride},d={dil},p={pads:?})"),
        ))
    }

    /// A transposed convolution (kernel 1 to 4, stride 1 or 2, random crop pads and
    /// output_padding, dense or depthwise), while the image stays small.
    fn conv_transpose(&mut self, x: &Value) -> Option<Value> {
        let [c, h, w] = x.chw;
        let k = self.rng.range(1, 4);
        let stride = self.rng.pick(&[1, 2, 2]);
        let depthwise = self.rng.one_in(3);
        let (m, group) = if depthwise {
            (c, c)
        } else {
            (self.rng.range(1, 8), 1)
        };
        let pads = [0; 4].map(|_| self.rng.range(0, (k - 1).min(1)));
        let op = self.rng.range(0, stride - 1);
        let oh = (stride * (h - 1) + op + k).checked_sub(pads[0] + pads[2])?;
        let ow = (stride * (w - 1) + op + k).checked_sub(pads[1] + pads[3])?;
        if oh == 0 || ow == 0 || oh > 24 || ow > 24 {
            return None;
        }
        let name = self.fresh("convt");
        let mg = m / group;
        let wv = self
            .rng
            .values(c * mg * k * k, 1.0 / ((mg * k * k) as f32).sqrt());
        let bv = self.rng.values(m, 0.3);
        self.w.init_f32(&format!("{name}_w"), &[c, mg, k, k], &wv);
        self.w.init_f32(&format!("{name}_b"), &[m], &bv);
        let out = format!("{name}_y");
        self.w.node(
            "ConvTranspose",
            &name,
            &[&x.name, &format!("{name}_w"), &format!("{name}_b")],
            &[&out],
            &[
                ("kernel_shape", ints(&[k, k])),
                ("strides", ints(&[stride, stride])),
                ("pads", ints(&pads)),
                ("output_padding", ints(&[op, op])),
                ("group", Attr::Int(group as i64)),
            ],
        );
        self.conv_outputs.push(out.clone());
        Some(self.push(
            out,
            [m, oh, ow],
            format!("ConvTranspose(m={m},k={k},g={group},s={stride},p={pads:?},op={op})"),
        ))
    }

    fn pads(&mut self, k: usize) -> [usize; 4] {
        match self.rng.range(0, 3) {
            0 => [0; 4],
            1 => [k / 2; 4],
            // TF "SAME" style: bottom/right only
            2 => [0, 0, k / 2, k / 2],
            _ => [
                self.rng.range(0, k / 2),
                self.rng.range(0, k / 2),
                self.rng.range(0, k / 2),
                self.rng.range(0, k / 2),
            ],
        }
    }

    fn unary(&mut self, x: &Value, op: &str) -> Value {
        let name = self.fresh("u");
        let out = format!("{name}_y");
        match op {
            "Clip" => {
                self.w.init_f32(&format!("{name}_lo"), &[], &[0.0]);
                self.w.init_f32(&format!("{name}_hi"), &[], &[1.5]);
                self.w.node(
                    "Clip",
                    &name,
                    &[&x.name, &format!("{name}_lo"), &format!("{name}_hi")],
                    &[&out],
                    &[],
                );
            }
            "LeakyRelu" => self.w.node(
                op,
                &name,
                &[&x.name],
                &[&out],
                &[("alpha", Attr::Float(0.1))],
            ),
            _ => self.w.node(op, &name, &[&x.name], &[&out], &[]),
        }
        self.push(out, x.chw, op.to_string())
    }

    /// A depthwise `k` x `k` convolution with random pads (drawn after `k` and `stride`).
    fn depthwise(&mut self, x: &Value, k: usize, stride: usize) -> Option<Value> {
        let pads = self.pads(k);
        self.conv(
            x,
            Conv {
                m: x.chw[0],
                k,
                group: x.chw[0],
                stride,
                dil: 1,
                pads,
            },
        )
    }

    /// A one-sided activation (LeakyRelu: `[-0.1 max, max]`, which quantizes to uint8 with a
    /// zero point) read at once by a layer that takes the zero point: a padded depthwise or
    /// dense convolution, a 1x1, or a Mul/Add/Sub (a squeeze-excitation gate among them; an Add
    /// reader leaves the tensor at zero point 0).
    fn one_sided(&mut self, x: &Value) {
        let a = self.unary(x, "LeakyRelu");
        match self.rng.range(0, 3) {
            0 => {
                let k = self.rng.pick(&[3, 5]);
                let stride = self.rng.range(1, 2);
                self.depthwise(&a, k, stride);
            }
            1 => {
                let (m, pads) = (self.rng.range(1, 8), self.pads(3));
                self.conv(
                    &a,
                    Conv {
                        m,
                        k: 3,
                        group: 1,
                        stride: 1,
                        dil: 1,
                        pads,
                    },
                );
            }
            2 => {
                let m = self.rng.range(1, 8);
                self.conv(&a, Conv::pointwise(m));
            }
            _ => {
                self.binary(&a);
            }
        }
    }

    fn gap(&mut self, x: &Value) -> Value {
        let name = self.fresh("gap");
        let out = format!("{name}_y");
        self.w
            .node("GlobalAveragePool", &name, &[&x.name], &[&out], &[]);
        self.push(out, [x.chw[0], 1, 1], "GlobalAveragePool".into())
    }

    fn binary(&mut self, x: &Value) -> Value {
        let op = self.rng.pick(&["Mul", "Add", "Sub"]);
        let [c, _, _] = x.chw;
        let (b, form) = match self.rng.range(0, 4) {
            // same shape: another branch on the same tensor
            0 => {
                let f = self.rng.pick(&["Relu", "Sigmoid", "Tanh"]);
                (self.unary(x, f).name, "same")
            }
            // one per channel, an activation: squeeze-excitation
            1 => {
                let g = self.gap(x);
                let v = self.conv(&g, Conv::pointwise(c)).expect("1x1 on 1x1");
                let s = if self.rng.one_in(2) {
                    self.unary(&v, "Sigmoid")
                } else {
                    v
                };
                (s.name, "channel")
            }
            // one per channel, constant
            2 => {
                let name = self.fresh("k");
                let v = self.rng.values(c, 1.0);
                self.w.init_f32(&name, &[1, c, 1, 1], &v);
                (name, "channel-const")
            }
            // one constant
            _ => {
                let name = self.fresh("s");
                let v = self.rng.values(1, 1.0);
                self.w.init_f32(&name, &[1], &[v[0] + 1.5]);
                (name, "scalar")
            }
        };
        let name = self.fresh("bin");
        let out = format!("{name}_y");
        let swap = self.rng.one_in(2);
        let (a0, a1) = if swap {
            (b.as_str(), x.name.as_str())
        } else {
            (x.name.as_str(), b.as_str())
        };
        self.w.node(op, &name, &[a0, a1], &[&out], &[]);
        self.push(
            out,
            x.chw,
            format!(
                "{op}({form}{})",
                if swap { ", broadcast first" } else { "" }
            ),
        )
    }

    fn pool(&mut self, x: &Value) -> Option<Value> {
        let [c, h, w] = x.chw;
        let k = self.rng.pick(&[2, 3]);
        let stride = self.rng.pick(&[1, 2]);
        let pads = if self.rng.one_in(2) {
            [0; 4]
        } else {
            [0, 0, 1, 1]
        };
        if h + pads[0] + pads[2] < k || w + pads[1] + pads[3] < k {
            return None;
        }
        let oh = (h + pads[0] + pads[2] - k) / stride + 1;
        let ow = (w + pads[1] + pads[3] - k) / stride + 1;
        let max = self.rng.one_in(2);
        let name = self.fresh("pool");
        let out = format!("{name}_y");
        let mut attrs = vec![
            ("kernel_shape", ints(&[k, k])),
            ("strides", ints(&[stride, stride])),
            ("pads", ints(&pads)),
        ];
        let cip = !max && self.rng.one_in(3);
        if cip {
            attrs.push(("count_include_pad", Attr::Int(1)));
        }
        self.w.node(
            if max { "MaxPool" } else { "AveragePool" },
            &name,
            &[&x.name],
            &[&out],
            &attrs,
        );
        Some(self.push(
            out,
            [c, oh, ow],
            format!(
                "{}(k={k},s={stride},p={pads:?}{})",
                if max { "MaxPool" } else { "AveragePool" },
                if cip { ",cip" } else { "" }
            ),
        ))
    }

    fn resize(&mut self, x: &Value) -> Option<Value> {
        let [c, h, w] = x.chw;
        if h * w > 100 {
            return None;
        }
        let mode = self.rng.pick(&["linear", "nearest"]);
        let name = self.fresh("up");
        let out = format!("{name}_y");
        self.w.init_f32(&format!("{name}_roi"), &[0], &[]);
        self.w
            .init_f32(&format!("{name}_sc"), &[4], &[1.0, 1.0, 2.0, 2.0]);
        let mut attrs = vec![("mode", Attr::Str(mode.into()))];
        if mode == "linear" {
            attrs.push((
                "coordinate_transformation_mode",
                Attr::Str("half_pixel".into()),
            ));
        }
        self.w.node(
            "Resize",
            &name,
            &[&x.name, &format!("{name}_roi"), &format!("{name}_sc")],
            &[&out],
            &attrs,
        );
        Some(self.push(out, [c, 2 * h, 2 * w], format!("Resize({mode})")))
    }

    /// A channel move the passes make a gather of: one part of a Split along the channels
    /// (random sizes), a strided channel Slice, or ShuffleNet's Reshape-Transpose-Reshape.
    fn channel_gather(&mut self, x: &Value) -> Option<Value> {
        let [c, h, w] = x.chw;
        if c < 2 {
            return None;
        }
        let name = self.fresh("gather");
        let out = format!("{name}_y");
        let dims = |v: &[usize]| v.iter().map(|&d| d as i64).collect::<Vec<_>>();
        let (m, op) = match self.rng.range(0, 2) {
            0 => {
                let first = self.rng.range(1, c - 1);
                let sizes = format!("{name}_sizes");
                self.w.init_i64(&sizes, &[2], &dims(&[first, c - first]));
                let keep = self.rng.range(0, 1);
                let outs = [format!("{name}_a"), format!("{name}_b")];
                self.w.node(
                    "Split",
                    &name,
                    &[&x.name, &sizes],
                    &[&outs[0], &outs[1]],
                    &[("axis", Attr::Int(1))],
                );
                self.w.node(
                    "Identity",
                    &format!("{name}_id"),
                    &[&outs[keep]],
                    &[&out],
                    &[],
                );
                let m = if keep == 0 { first } else { c - first };
                (m, format!("Split({first},{})[{keep}]", c - first))
            }
            1 => {
                let (start, step) = (self.rng.range(0, 1), self.rng.range(1, 2));
                let m = (c - start).div_ceil(step);
                for (k, v) in [("st", start), ("en", c), ("ax", 1), ("sp", step)] {
                    self.w.init_i64(&format!("{name}_{k}"), &[1], &[v as i64]);
                }
                let ins: Vec<String> = ["st", "en", "ax", "sp"]
                    .iter()
                    .map(|k| format!("{name}_{k}"))
                    .collect();
                self.w.node(
                    "Slice",
                    &name,
                    &[&x.name, &ins[0], &ins[1], &ins[2], &ins[3]],
                    &[&out],
                    &[],
                );
                (m, format!("Slice(channels {start}..{c} step {step})"))
            }
            _ => {
                if c % 2 != 0 {
                    return None;
                }
                let (g, r, t) = (
                    format!("{name}_groups"),
                    format!("{name}_r"),
                    format!("{name}_t"),
                );
                self.w.init_i64(&g, &[5], &dims(&[1, 2, c / 2, h, w]));
                self.w
                    .init_i64(&format!("{name}_back"), &[4], &dims(&[1, c, h, w]));
                self.w.node("Reshape", &r, &[&x.name, &g], &[&r], &[]);
                self.w.node(
                    "Transpose",
                    &t,
                    &[&r],
                    &[&t],
                    &[("perm", Attr::Ints(vec![0, 2, 1, 3, 4]))],
                );
                self.w.node(
                    "Reshape",
                    &name,
                    &[&t, &format!("{name}_back")],
                    &[&out],
                    &[],
                );
                (c, "ChannelShuffle(2)".to_string())
            }
        };
        Some(self.push(out, [m, h, w], op))
    }

    fn concat(&mut self, x: &Value) -> Value {
        // a second branch of the same spatial size: a 1x1 conv of x
        let m = self.rng.range(1, 6);
        let other = self.conv(x, Conv::pointwise(m)).expect("1x1");
        self.concat_pair(x, &other, "cat", "Concat")
    }

    /// A channel concat of `x` and `other` (same H and W) in a random order.
    fn concat_pair(&mut self, x: &Value, other: &Value, what: &str, op: &str) -> Value {
        let name = self.fresh(what);
        let out = format!("{name}_y");
        let (a, b) = if self.rng.one_in(2) {
            (&x.name, &other.name)
        } else {
            (&other.name, &x.name)
        };
        self.w
            .node("Concat", &name, &[a, b], &[&out], &[("axis", Attr::Int(1))]);
        self.push(
            out,
            [x.chw[0] + other.chw[0], x.chw[1], x.chw[2]],
            op.into(),
        )
    }

    /// A YOLO head's concat: a wide 1x1 branch of `x` (box regressions) beside a Sigmoid of
    /// another (scores), in either order; None when `x` is too large.
    fn fixed_range_concat(&mut self, x: &Value) -> Option<Value> {
        if x.chw[0] * x.chw[1] * x.chw[2] >= 2000 {
            return None;
        }
        let m = self.rng.range(1, 5);
        let wide = self.conv(x, Conv::pointwise(m)).expect("1x1");
        let m = self.rng.range(1, 3);
        let logits = self.conv(x, Conv::pointwise(m)).expect("1x1");
        let scores = self.unary(&logits, "Sigmoid");
        Some(self.concat_pair(&wide, &scores, "ycat", "Concat(wide, Sigmoid)"))
    }

    /// A concat of `x` and an earlier value of its size, maybe `x` itself (DenseNet: the same
    /// features go into every later concat, so a tensor is read by several), in either order;
    /// None when `x` is too large.
    fn shared_concat(&mut self, x: &Value) -> Option<Value> {
        let earlier: Vec<Value> = self
            .values
            .iter()
            .filter(|v| v.chw[1..] == x.chw[1..])
            .cloned()
            .collect();
        // x itself is among them: a concat of one tensor twice
        if x.chw[0] * x.chw[1] * x.chw[2] >= 2000 {
            return None;
        }
        let other = earlier[self.rng.range(0, earlier.len() - 1)].clone();
        Some(self.concat_pair(x, &other, "dcat", "Concat(shared)"))
    }

    /// One random layer (or a few, for patterns) on a recent value.
    fn step(&mut self) {
        let x = self.operand();
        let [c, h, w] = x.chw;
        let last = 9 + self.families;
        match self.rng.range(0, last) {
            0 | 1 => {
                let m = self.rng.range(1, 12);
                self.conv(&x, Conv::pointwise(m));
            }
            2 => {
                let k = self.rng.pick(&[3, 3, 5]);
                let stride = self.rng.pick(&[1, 2]);
                self.depthwise(&x, k, stride);
            }
            3 => {
                let k = self.rng.pick(&[1, 3]);
                let stride = self.rng.pick(&[1, 2]);
                let dil = if k == 3 && self.rng.one_in(4) { 2 } else { 1 };
                let m = self.rng.range(1, 10);
                let pads = self.pads(k * dil);
                self.conv(
                    &x,
                    Conv {
                        m,
                        k,
                        group: 1,
                        stride,
                        dil,
                        pads,
                    },
                );
            }
            4 => {
                self.pool(&x);
            }
            5 => {
                let op = self
                    .rng
                    .pick(&["Relu", "Clip", "Sigmoid", "Tanh", "LeakyRelu"]);
                self.unary(&x, op);
            }
            6 | 7 => {
                self.binary(&x);
            }
            8 => {
                self.resize(&x);
            }
            9 if self.families >= 1 => {
                self.conv_transpose(&x);
            }
            10 if self.families >= 2 => {
                self.channel_gather(&x);
            }
            11 if self.families >= 3 => {
                self.one_sided(&x);
            }
            12 if self.families >= 4 => {
                if self.shared_concat(&x).is_none() {
                    self.concat(&x);
                }
            }
            13 if self.families >= 5 => {
                if self.fixed_range_concat(&x).is_none() {
                    self.concat(&x);
                }
            }
            _ => {
                if h * w * c < 2000 {
                    self.concat(&x);
                }
            }
        }
    }
}

/// The case of `seed`.
pub fn generate(seed: u64) -> Case {
    generate_with(seed, 5)
}

/// The case `seed` gave before concats of fixed-range and wide tensors were drawn (the seeds of
/// the graph-output copies name these cases).
pub fn generate_before_fixed_range_concats(seed: u64) -> Case {
    generate_with(seed, 4)
}

/// The case `seed` gave before transposed convolutions and channel gathers were drawn (the
/// seeds that found bugs name these cases).
pub fn generate_before_transposed(seed: u64) -> Case {
    generate_with(seed, 0)
}

fn generate_with(seed: u64, families: usize) -> Case {
    let mut rng = Rng::new(seed);
    let chw = [rng.range(1, 8), rng.range(3, 14), rng.range(3, 16)];
    let mut b = Builder {
        w: ModelWriter::new("fuzz", 13, "nfc-fuzzgen"),
        rng,
        values: vec![],
        ops: vec![],
        n: 0,
        conv_outputs: vec![],
        families,
    };
    b.w.input("x", &[1, chw[0], chw[1], chw[2]]);
    b.values.push(Value {
        name: "x".into(),
        chw,
    });
    let layers = b.rng.range(2, 7);
    while b.ops.len() < layers {
        b.step();
    }
    let last = b.values.last().cloned().expect("a value");
    b.w.output(&last.name, &[1, last.chw[0], last.chw[1], last.chw[2]]);
    let mut flags: Vec<String> = vec!["--calib-method".into(), "minmax".into()];
    if !b.rng.one_in(4) {
        // tight budgets: splits, remainder tiles, spills
        flags.extend(["--l1".into(), b.rng.range(600, 6000).to_string()]);
        flags.extend(["--l2".into(), b.rng.range(1500, 16000).to_string()]);
    }
    if b.rng.one_in(3) {
        flags.push("--no-fusion".into());
    }
    if b.rng.one_in(4) && !b.conv_outputs.is_empty() {
        let t = b
            .rng
            .pick(
                &b.conv_outputs
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>(),
            )
            .to_string();
        flags.extend(["--int16".into(), t]);
    }
    Case {
        model: b.w.to_bytes(),
        inputs: vec![("x".into(), vec![1, chw[0], chw[1], chw[2]])],
        flags,
        ops: b.ops,
    }
}

/// What running a case gave.
#[derive(Debug, PartialEq, Eq)]
pub enum Outcome {
    /// compiled and bit-exact on every layer of every sample
    Exact,
    /// rejected with a user-facing error (a budget no tile fits, an operator form nfc does not
    /// compile); the message
    Rejected(String),
    /// a bug: a wrong result, an internal error, a crash; what happened
    Bug(String),
}

fn run(nfc: &Path, args: &[&str]) -> (i32, String) {
    let out = Command::new(nfc).args(args).output().expect("run nfc");
    (
        out.status.code().unwrap_or(-1),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// Writes the case into `dir` (model, two calibration samples) and runs `nfc compile` and
/// `nfc verify --layers --async-check` (host C at -O0: the check is the arithmetic and the
/// schedule's waits, not the optimiser): the outputs from the program with the adversarial
/// asynchronous DMA, every layer from the debug build; then the same build's GAP8 kernel
/// forms, every layer.
pub fn check(nfc: &Path, case: &Case, dir: &Path, seed: u64) -> Outcome {
    std::fs::create_dir_all(dir).expect("case dir");
    let model = dir.join("model.onnx");
    std::fs::write(&model, &case.model).expect("write model");
    let mut rng = Rng::new(seed ^ 0xABCD);
    for s in 0..2 {
        let sd = dir.join(format!("samples/s{s}"));
        std::fs::create_dir_all(&sd).expect("sample dir");
        for (name, shape) in &case.inputs {
            let n = shape.iter().product();
            let t = nfc::ir::Tensor::f32(shape.clone(), rng.values(n, 2.0));
            nfc::io::npy::write_f32(&sd.join(format!("{name}.npy")), &t).expect("write sample");
        }
    }
    let build = dir.join("build");
    let samples = dir.join("samples");
    let mut args: Vec<&str> = vec![
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        samples.to_str().unwrap(),
    ];
    args.extend(case.flags.iter().map(|s| s.as_str()));
    let (code, out) = run(nfc, &args);
    if code != 0 {
        let user_facing = code == 2
            && !out.contains("internal error")
            && !out.contains("panicked")
            && (out.contains("does not fit")
                || out.contains("cannot hold")
                || out.contains("supports")
                || out.contains("needs an 8-bit input")
                || out.contains("which is not a tensor of"));
        return if user_facing {
            Outcome::Rejected(out)
        } else {
            Outcome::Bug(format!("compile exited {code}: {out}"))
        };
    }
    // `nfc verify --layers` of the build with `extra` arguments and C flags `cflags`
    let verify = |extra: &[&str], cflags: &str| {
        let mut args = vec![
            "verify",
            build.to_str().unwrap(),
            "--inputs",
            samples.to_str().unwrap(),
            "--layers",
        ];
        args.extend_from_slice(extra);
        args.extend(["--extra-cflags", cflags]);
        let (code, out) = run(nfc, &args);
        (
            code == 0 && out.contains("all 2 samples bit-exact"),
            code,
            out,
        )
    };
    let (exact, code, out) = verify(&["--async-check"], "-O0");
    if !exact {
        return Outcome::Bug(format!("verify exited {code}: {out}"));
    }
    // the GAP8 forms of the kernels (4-way dot products, the 1x1 step functions, resize turns,
    // word-wise elementwise loops), with the GAP8 compiler's builtins in portable C
    // (gap8_builtins.h): the same outputs, every layer
    let stub = dir.join("gap8_builtins.h");
    std::fs::write(&stub, include_str!("../gap8_stub/gap8_builtins.h")).expect("write the stub");
    let gap8 = format!(
        "-O0 -D_POSIX_C_SOURCE=200112L -DNFC_GAP8 -include {}",
        stub.display()
    );
    let (exact, code, out) = verify(&[], &gap8);
    if exact {
        Outcome::Exact
    } else {
        Outcome::Bug(format!(
            "verify with the GAP8 kernel forms exited {code}: {out}"
        ))
    }
}

/// A scratch folder for case `seed` under `root`.
pub fn case_dir(root: &Path, seed: u64) -> PathBuf {
    root.join(format!("case-{seed}"))
}
