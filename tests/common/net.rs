//! Models written the way PyTorch's exporter writes them (BatchNorm folded into the
//! convolutions' biases, ReLU6 as Clip(0, 6), HardSwish as the opset-14 operator, SiLU as Sigmoid
//! and Mul), with He-scaled random weights from a fixed generator: the pattern tests' blocks and
//! the compile benchmark's whole networks are built from these.
#![allow(dead_code)]

use nfc::onnx::write::{Attr, ModelWriter};

/// A fixed generator (SplitMix64), so every run builds the same models and samples.
pub struct Rng(pub u64);

impl Rng {
    pub fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }

    pub fn values(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform() * scale).collect()
    }
}

/// The activation after a convolution, as the exporter writes it.
#[derive(Clone, Copy, PartialEq)]
pub enum Act {
    None,
    Relu,
    Relu6,
    HardSwish,
    Silu,
}

/// A model under construction: the writer, the generator and the last value's channels.
pub struct Net {
    /// the model
    pub w: ModelWriter,
    /// the weights' generator
    pub rng: Rng,
    n: usize,
}

impl Net {
    pub fn new(name: &str, opset: i64, seed: u64, input: [usize; 4]) -> Net {
        let mut w = ModelWriter::new(name, opset, "pytorch-style");
        w.input("x", &input);
        Net {
            w,
            rng: Rng(seed),
            n: 0,
        }
    }

    pub fn fresh(&mut self, what: &str) -> String {
        self.n += 1;
        format!("{what}_{}", self.n)
    }

    /// Conv (bias from the folded BatchNorm) of `c_in` channels to `m`, kernel `k`, then `act`.
    #[allow(clippy::too_many_arguments)]
    pub fn conv(
        &mut self,
        x: &str,
        c_in: usize,
        m: usize,
        k: usize,
        stride: usize,
        group: usize,
        act: Act,
    ) -> String {
        let name = self.fresh("conv");
        let fan_in = c_in / group * k * k;
        let wv = self.rng.values(m * fan_in, (6.0 / fan_in as f32).sqrt());
        let bv = self.rng.values(m, 0.1);
        self.w
            .init_f32(&format!("{name}.weight"), &[m, c_in / group, k, k], &wv);
        self.w.init_f32(&format!("{name}.bias"), &[m], &bv);
        let p = (k / 2) as i64;
        let y = format!("{name}_out");
        self.w.node(
            "Conv",
            &name,
            &[x, &format!("{name}.weight"), &format!("{name}.bias")],
            &[&y],
            &[
                ("kernel_shape", Attr::Ints(vec![k as i64, k as i64])),
                ("strides", Attr::Ints(vec![stride as i64, stride as i64])),
                ("pads", Attr::Ints(vec![p, p, p, p])),
                ("group", Attr::Int(group as i64)),
            ],
        );
        self.act(&y, act)
    }

    /// An inference BatchNormalization of `x` (`c` channels) that is not folded into a
    /// convolution (DenseNet's pre-activation), with random positive scales and variances.
    pub fn batch_norm(&mut self, x: &str, c: usize) -> String {
        let name = self.fresh("bn");
        let scale: Vec<f32> = self.rng.values(c, 0.5).iter().map(|v| 1.0 + v).collect();
        let bias = self.rng.values(c, 0.2);
        let mean = self.rng.values(c, 0.3);
        let var: Vec<f32> = self.rng.values(c, 0.5).iter().map(|v| 1.0 + v).collect();
        let params = [
            ("weight", scale),
            ("bias", bias),
            ("mean", mean),
            ("var", var),
        ];
        for (what, v) in &params {
            self.w.init_f32(&format!("{name}.{what}"), &[c], v);
        }
        let inputs: Vec<String> = params
            .iter()
            .map(|(what, _)| format!("{name}.{what}"))
            .collect();
        let y = format!("{name}_out");
        self.w.node(
            "BatchNormalization",
            &name,
            &[x, &inputs[0], &inputs[1], &inputs[2], &inputs[3]],
            &[&y],
            &[],
        );
        y
    }

    pub fn act(&mut self, x: &str, act: Act) -> String {
        let y = self.fresh("act");
        match act {
            Act::None => return x.to_string(),
            Act::Relu => self.w.node("Relu", &y, &[x], &[&y], &[]),
            Act::Relu6 => {
                self.w.init_f32(&format!("{y}_lo"), &[], &[0.0]);
                self.w.init_f32(&format!("{y}_hi"), &[], &[6.0]);
                self.w.node(
                    "Clip",
                    &y,
                    &[x, &format!("{y}_lo"), &format!("{y}_hi")],
                    &[&y],
                    &[],
                );
            }
            Act::HardSwish => self.w.node("HardSwish", &y, &[x], &[&y], &[]),
            Act::Silu => {
                let s = format!("{y}_sigmoid");
                self.w.node("Sigmoid", &s, &[x], &[&s], &[]);
                self.w.node("Mul", &y, &[x, &s], &[&y], &[]);
            }
        }
        y
    }

    /// Squeeze-excitation of `x` (`c` channels, `r` in the bottleneck) with `gate` after the
    /// expanding convolution: `x * gate(conv(act(conv(mean(x)))))`.
    pub fn squeeze_excite(
        &mut self,
        x: &str,
        c: usize,
        r: usize,
        act: Act,
        hard_gate: bool,
    ) -> String {
        let pooled = self.fresh("se_pool");
        self.w
            .node("GlobalAveragePool", &pooled, &[x], &[&pooled], &[]);
        let squeezed = self.conv(&pooled, c, r, 1, 1, 1, act);
        let expanded = self.conv(&squeezed, r, c, 1, 1, 1, Act::None);
        let gate = self.fresh("se_gate");
        let op = if hard_gate { "HardSigmoid" } else { "Sigmoid" };
        let attrs = if hard_gate {
            vec![
                ("alpha", Attr::Float(1.0 / 6.0)),
                ("beta", Attr::Float(0.5)),
            ]
        } else {
            vec![]
        };
        self.w.node(op, &gate, &[&expanded], &[&gate], &attrs);
        let y = self.fresh("se_scale");
        self.w.node("Mul", &y, &[x, &gate], &[&y], &[]);
        y
    }
}

/// A model as tf2onnx writes a Keras MobileNetV3 block from a channels-last graph: an NHWC
/// input `x` (`[1, h, w, c]`) rescaled by a Mul and an Add, then a Transpose to NCHW; every
/// convolution NCHW between Transposes, with what tf2onnx did not lay out again in NHWC
/// between them: the BatchNormalization written out (`* s + t`, `[C]` vectors), the
/// hard-swish (`x * relu6(x + 3) / 6`), a Pad (NHWC pads), the squeeze-excite's ReduceMean
/// over axes 1 and 2 and its gate's Mul, a residual Add and a Concat along the channels (axis
/// 3). Outputs: `y`, NHWC (`[1, h, w, 2m]`), and `z`, the classifier's row (`[1, k]`).
pub fn tf2onnx_block(seed: u64, [h, wd, c]: [usize; 3], m: usize, k: usize) -> Vec<u8> {
    let mut n = Net::new("tf2onnx", 13, seed, [1, h, wd, c]);
    let to_nchw = [("perm", Attr::Ints(vec![0, 3, 1, 2]))];
    let to_nhwc = [("perm", Attr::Ints(vec![0, 2, 3, 1]))];
    let transpose = |n: &mut Net, x: &str, perm: &[(&str, Attr)]| {
        let y = n.fresh("transpose");
        n.w.node("Transpose", &y, &[x], &[&y], perm);
        y
    };
    // a constant and the Mul, Add, ... that applies it
    let binary = |n: &mut Net, op: &str, x: &str, shape: &[usize], v: &[f32]| {
        let y = n.fresh(&op.to_lowercase());
        n.w.init_f32(&format!("{y}_k"), shape, v);
        n.w.node(op, &y, &[x, &format!("{y}_k")], &[&y], &[]);
        y
    };
    let r = binary(&mut n, "Mul", "x", &[], &[0.75]);
    let r = binary(&mut n, "Add", &r, &[], &[-0.25]);
    let t = transpose(&mut n, &r, &to_nchw);
    // the stem: Conv (NCHW), then its BatchNormalization written out in NHWC
    let a = n.conv(&t, c, m, 3, 1, 1, Act::None);
    let a = transpose(&mut n, &a, &to_nhwc);
    let s: Vec<f32> = n.rng.values(m, 0.4).iter().map(|v| 1.0 + v).collect();
    let a = binary(&mut n, "Mul", &a, &[m], &s);
    let sh = n.rng.values(m, 0.2);
    let a = binary(&mut n, "Add", &a, &[m], &sh);
    // hard-swish written out: x * relu6(x + 3) / 6
    let p3 = binary(&mut n, "Add", &a, &[], &[3.0]);
    let clip = n.fresh("relu6");
    n.w.init_f32(&format!("{clip}_lo"), &[], &[0.0]);
    n.w.init_f32(&format!("{clip}_hi"), &[], &[6.0]);
    let lo_hi = [format!("{clip}_lo"), format!("{clip}_hi")];
    n.w.node("Clip", &clip, &[&p3, &lo_hi[0], &lo_hi[1]], &[&clip], &[]);
    let hs = n.fresh("hs");
    n.w.node("Mul", &hs, &[&a, &clip], &[&hs], &[]);
    let hs = binary(&mut n, "Mul", &hs, &[], &[1.0 / 6.0]);
    // a Pad in NHWC (one row and column after), then a depthwise 2x2 Conv back to h x w
    let pads = n.fresh("pads");
    n.w.init_i64(&pads, &[8], &[0, 0, 0, 0, 0, 1, 1, 0]);
    let padded = n.fresh("pad");
    n.w.node("Pad", &padded, &[&hs, &pads], &[&padded], &[]);
    let p = transpose(&mut n, &padded, &to_nchw);
    let dw = n.fresh("dw");
    let dv = n.rng.values(m * 4, 0.7);
    n.w.init_f32(&format!("{dw}.weight"), &[m, 1, 2, 2], &dv);
    n.w.node(
        "Conv",
        &dw,
        &[&p, &format!("{dw}.weight")],
        &[&dw],
        &[
            ("kernel_shape", Attr::Ints(vec![2, 2])),
            ("group", Attr::Int(m as i64)),
        ],
    );
    let d = transpose(&mut n, &dw, &to_nhwc);
    let d = n.act(&d, Act::Relu);
    // squeeze-excite: mean over H and W in NHWC, 1x1 Convs in NCHW, the gate's Mul in NHWC
    let mean = n.fresh("mean");
    n.w.node(
        "ReduceMean",
        &mean,
        &[&d],
        &[&mean],
        &[("axes", Attr::Ints(vec![1, 2])), ("keepdims", Attr::Int(1))],
    );
    let mt = transpose(&mut n, &mean, &to_nchw);
    let sq = n.conv(&mt, m, 4, 1, 1, 1, Act::Relu);
    let ex = n.conv(&sq, 4, m, 1, 1, 1, Act::None);
    let gate = n.fresh("gate");
    n.w.node("Sigmoid", &gate, &[&ex], &[&gate], &[]);
    let gate = transpose(&mut n, &gate, &to_nhwc);
    let se = n.fresh("se");
    n.w.node("Mul", &se, &[&d, &gate], &[&se], &[]);
    // a residual Add and a Concat along the channels, both in NHWC
    let res = n.fresh("residual");
    n.w.node("Add", &res, &[&se, &a], &[&res], &[]);
    let cat = n.fresh("concat");
    n.w.node(
        "Concat",
        &cat,
        &[&res, &hs],
        &[&cat],
        &[("axis", Attr::Int(3))],
    );
    let ct = transpose(&mut n, &cat, &to_nchw);
    let o = n.conv(&ct, 2 * m, 2 * m, 1, 1, 1, Act::Relu6);
    n.w.node("Transpose", "to_output", &[&o], &["y"], &to_nhwc);
    // the classifier: mean over H and W of the concat (NHWC, no kept dims), MatMul
    n.w.node(
        "ReduceMean",
        "head_mean",
        &[&cat],
        &["head"],
        &[("axes", Attr::Ints(vec![1, 2])), ("keepdims", Attr::Int(0))],
    );
    let fc = n.rng.values(2 * m * k, 0.3);
    n.w.init_f32("fc.weight", &[2 * m, k], &fc);
    n.w.node("MatMul", "fc", &["head", "fc.weight"], &["z"], &[]);
    n.w.output("y", &[1, h, wd, 2 * m]);
    n.w.output("z", &[1, k]);
    n.w.to_bytes()
}
