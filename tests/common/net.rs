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
