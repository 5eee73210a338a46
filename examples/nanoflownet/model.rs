//! The NanoFlowNet architecture (Bouwmeester, Paredes-Vallés, de Croon, ICRA 2023) as an ONNX
//! graph with seeded, deterministic weights. Layer for layer it is the network of the paper's
//! published Keras model, exported the way the shared trained model was: TF "SAME" padding as
//! explicit (bottom/right) pads, separable convolutions as a depthwise Conv without bias followed
//! by a pointwise Conv with bias, bilinear upsampling as Resize(linear, half_pixel), global average
//! pooling as ReduceMean(keepdims=0) + Reshape to [-1, C, 1, 1].
//!
//! `filter_factor` 2 is NanoFlowNet (167,548 parameters; 170,881 with the training heads), 1 is
//! NanoFlowNet-s (45,592; 46,749).

use nfc::onnx::write::{Attr, ModelWriter};

/// Input frame size (height, width) of the deployed network.
pub const FRAME_HW: [usize; 2] = [112, 160];

/// SplitMix64: a tiny, well-known generator, so weights are the same on every machine.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-a, a).
    fn uniform(&mut self, a: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        (2.0 * u - 1.0) * a
    }
}

/// A tensor in the graph being built: its name, channels and spatial size.
#[derive(Clone)]
struct T {
    name: String,
    c: usize,
    hw: [usize; 2],
}

struct Net {
    w: ModelWriter,
    rng: Rng,
    n: usize,
}

/// TF "SAME" padding for one axis: (begin, end).
fn same_pad(size: usize, k: usize, s: usize) -> (usize, usize) {
    let out = size.div_ceil(s);
    let total = ((out - 1) * s + k).saturating_sub(size);
    (total / 2, total - total / 2)
}

impl Net {
    fn fresh(&mut self, what: &str) -> String {
        self.n += 1;
        format!("{what}_{}", self.n)
    }

    fn weights(&mut self, name: &str, shape: &[usize], fan_in: usize) -> String {
        let a = (6.0 / fan_in as f32).sqrt();
        let data: Vec<f32> = (0..shape.iter().product::<usize>())
            .map(|_| self.rng.uniform(a))
            .collect();
        self.w.init_f32(name, shape, &data);
        name.to_string()
    }

    fn bias(&mut self, name: &str, n: usize) -> String {
        let data: Vec<f32> = (0..n).map(|_| self.rng.uniform(0.05)).collect();
        self.w.init_f32(name, &[n], &data);
        name.to_string()
    }

    /// A Conv; `depthwise` means groups = channels and no bias.
    fn conv(
        &mut self,
        x: &T,
        out_c: usize,
        k: usize,
        s: usize,
        depthwise: bool,
        out_name: Option<&str>,
    ) -> T {
        let id = self.fresh("conv");
        let (ph, ph2) = same_pad(x.hw[0], k, s);
        let (pw, pw2) = same_pad(x.hw[1], k, s);
        let hw = [x.hw[0].div_ceil(s), x.hw[1].div_ceil(s)];
        let y = out_name.map_or_else(|| format!("{id}_out"), str::to_string);
        let (group, cin) = if depthwise { (x.c, 1) } else { (1, x.c) };
        let w = self.weights(&format!("{id}_w"), &[out_c, cin, k, k], cin * k * k);
        let mut inputs = vec![x.name.clone(), w];
        if !depthwise {
            inputs.push(self.bias(&format!("{id}_b"), out_c));
        }
        let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        self.w.node(
            "Conv",
            &id,
            &inputs,
            &[&y],
            &[
                ("dilations", Attr::Ints(vec![1, 1])),
                ("group", Attr::Int(group as i64)),
                ("kernel_shape", Attr::Ints(vec![k as i64, k as i64])),
                (
                    "pads",
                    Attr::Ints(vec![ph as i64, pw as i64, ph2 as i64, pw2 as i64]),
                ),
                ("strides", Attr::Ints(vec![s as i64, s as i64])),
            ],
        );
        T {
            name: y,
            c: out_c,
            hw,
        }
    }

    fn unary(&mut self, op: &str, x: &T) -> T {
        let id = self.fresh(&op.to_lowercase());
        let y = format!("{id}_out");
        self.w.node(op, &id, &[&x.name], &[&y], &[]);
        T {
            name: y,
            ..x.clone()
        }
    }

    fn binary(&mut self, op: &str, a: &T, b: &T) -> T {
        let id = self.fresh(&op.to_lowercase());
        let y = format!("{id}_out");
        self.w.node(op, &id, &[&a.name, &b.name], &[&y], &[]);
        T {
            name: y,
            c: a.c.max(b.c),
            hw: [a.hw[0].max(b.hw[0]), a.hw[1].max(b.hw[1])],
        }
    }

    fn relu_conv(&mut self, x: &T, out_c: usize) -> T {
        let y = self.conv(x, out_c, 1, 1, false, None);
        self.unary("Relu", &y)
    }

    /// Keras SeparableConv2D with ReLU: depthwise 3x3 (stride s), pointwise with bias, ReLU.
    fn separable(&mut self, x: &T, out_c: usize, s: usize) -> T {
        let d = self.conv(x, x.c, 3, s, true, None);
        self.relu_conv(&d, out_c)
    }

    fn concat(&mut self, parts: &[T]) -> T {
        let id = self.fresh("concat");
        let y = format!("{id}_out");
        let names: Vec<&str> = parts.iter().map(|p| p.name.as_str()).collect();
        self.w
            .node("Concat", &id, &names, &[&y], &[("axis", Attr::Int(1))]);
        T {
            name: y,
            c: parts.iter().map(|p| p.c).sum(),
            hw: parts[0].hw,
        }
    }

    fn avg_pool(&mut self, x: &T) -> T {
        let id = self.fresh("avgpool");
        let y = format!("{id}_out");
        let (ph, ph2) = same_pad(x.hw[0], 3, 2);
        let (pw, pw2) = same_pad(x.hw[1], 3, 2);
        self.w.node(
            "AveragePool",
            &id,
            &[&x.name],
            &[&y],
            &[
                ("count_include_pad", Attr::Int(0)),
                ("kernel_shape", Attr::Ints(vec![3, 3])),
                (
                    "pads",
                    Attr::Ints(vec![ph as i64, pw as i64, ph2 as i64, pw2 as i64]),
                ),
                ("strides", Attr::Ints(vec![2, 2])),
            ],
        );
        T {
            name: y,
            c: x.c,
            hw: [x.hw[0].div_ceil(2), x.hw[1].div_ceil(2)],
        }
    }

    /// Global average pooling as the TF export writes it: ReduceMean(H, W) then Reshape to NC11.
    fn global_pool(&mut self, x: &T) -> T {
        let id = self.fresh("reducemean");
        let mean = format!("{id}_out");
        self.w.node(
            "ReduceMean",
            &id,
            &[&x.name],
            &[&mean],
            &[("axes", Attr::Ints(vec![2, 3])), ("keepdims", Attr::Int(0))],
        );
        let rid = self.fresh("reshape");
        let shape = format!("{rid}_shape");
        self.w.init_i64(&shape, &[4], &[-1, x.c as i64, 1, 1]);
        let y = format!("{rid}_out");
        self.w.node("Reshape", &rid, &[&mean, &shape], &[&y], &[]);
        T {
            name: y,
            c: x.c,
            hw: [1, 1],
        }
    }

    fn upsample(&mut self, x: &T, factor: usize, out_name: Option<&str>) -> T {
        let id = self.fresh("resize");
        let scales = format!("{id}_scales");
        self.w
            .init_f32(&scales, &[4], &[1.0, 1.0, factor as f32, factor as f32]);
        let y = out_name.map_or_else(|| format!("{id}_out"), str::to_string);
        self.w.node(
            "Resize",
            &id,
            &[&x.name, "", &scales],
            &[&y],
            &[
                (
                    "coordinate_transformation_mode",
                    Attr::Str("half_pixel".into()),
                ),
                ("mode", Attr::Str("linear".into())),
            ],
        );
        T {
            name: y,
            c: x.c,
            hw: [x.hw[0] * factor, x.hw[1] * factor],
        }
    }

    /// The strided STDC module of NanoFlowNet (pooled shortcut, two separable convs).
    fn strided_stdc(&mut self, x: &T, f: usize) -> T {
        let pooled = self.avg_pool(x);
        let pooled = self.relu_conv(&pooled, f / 2);
        let x1 = self.separable(x, f / 2, 2);
        let x2 = self.separable(&x1, f / 4, 1);
        let x3 = self.separable(&x2, f / 4, 1);
        self.concat(&[pooled, x2, x3])
    }

    /// The STDC module: 1x1, then three separable convs, all concatenated.
    fn stdc(&mut self, x: &T, f: usize) -> T {
        let c1 = self.relu_conv(x, f / 2);
        let c2 = self.separable(&c1, f / 4, 1);
        let c3 = self.separable(&c2, f / 8, 1);
        let c4 = self.separable(&c3, f / 8, 1);
        self.concat(&[c1, c2, c3, c4])
    }

    fn stage(&mut self, x: &T, f: usize) -> T {
        let m = self.strided_stdc(x, f);
        self.stdc(&m, f)
    }

    /// Attention refinement module: separable conv, then channel attention from its global mean.
    fn arm(&mut self, x: &T, f: usize) -> T {
        let conv = self.separable(x, f, 1);
        let g = self.global_pool(&conv);
        let att = self.conv(&g, f, 1, 1, false, None);
        let att = self.unary("Sigmoid", &att);
        self.binary("Mul", &conv, &att)
    }

    /// Feature fusion module.
    fn ffm(&mut self, context: &T, spatial: &T, f: usize) -> T {
        let cat = self.concat(&[context.clone(), spatial.clone()]);
        let features = self.relu_conv(&cat, f);
        let g = self.global_pool(&features);
        let a = self.relu_conv(&g, f / 4);
        let a = self.conv(&a, f, 1, 1, false, None);
        let a = self.unary("Sigmoid", &a);
        let weighted = self.binary("Mul", &features, &a);
        self.binary("Add", &weighted, &features)
    }

    fn flow_head(&mut self, x: &T, f: usize, out_c: usize, out_name: &str) -> T {
        let h = self.separable(x, f, 1);
        self.conv(&h, out_c, 1, 1, false, Some(out_name))
    }
}

/// Builds NanoFlowNet (`filter_factor` 2) or NanoFlowNet-s (1), with or without the three
/// training-only flow heads, and returns the serialized ONNX model.
pub fn build(filter_factor: usize, training_heads: bool, seed: u64) -> Vec<u8> {
    let name = if filter_factor == 1 {
        "nanoflownet-s"
    } else {
        "nanoflownet"
    };
    let mut net = Net {
        w: ModelWriter::new(name, 13, "nfc examples/nanoflownet"),
        rng: Rng(seed),
        n: 0,
    };
    let ff = filter_factor;
    let frame = [1, 1, FRAME_HW[0], FRAME_HW[1]];
    net.w.input("frame0", &frame);
    net.w.input("frame1", &frame);
    let f0 = T {
        name: "frame0".into(),
        c: 1,
        hw: FRAME_HW,
    };
    let f1 = T {
        name: "frame1".into(),
        c: 1,
        hw: FRAME_HW,
    };
    let x = net.concat(&[f0, f1]);
    let conv2 = net.separable(&x, 8 * ff, 2);
    let stage3 = net.stage(&conv2, 32 * ff);
    let stage3_out = training_heads.then(|| {
        let h = net.flow_head(&stage3, 8 * ff, 1, "stage3");
        net.upsample(&h, 4, Some("stage3_out"))
    });
    let stage4 = net.stage(&stage3, 64 * ff);
    let stage5 = net.stage(&stage4, 128 * ff);
    let avg = net.global_pool(&stage5);
    let avg = net.relu_conv(&avg, 16 * ff);
    let stage5_arm = net.arm(&stage5, 16 * ff);
    let stage5_sum = net.binary("Mul", &stage5_arm, &avg);
    let up5 = net.upsample(&stage5_sum, 2, None);
    let stage5_up = net.separable(&up5, 16 * ff, 1);
    let stage5_out = training_heads.then(|| net.flow_head(&stage5_up, 8 * ff, 2, "stage5_out"));
    let stage4_arm = net.arm(&stage4, 16 * ff);
    let stage4_sum = net.binary("Add", &stage4_arm, &stage5_up);
    let up4 = net.upsample(&stage4_sum, 2, None);
    let stage4_up = net.separable(&up4, 16 * ff, 1);
    let stage4_out = training_heads.then(|| net.flow_head(&stage4_up, 8 * ff, 2, "stage4_out"));
    let fused = net.ffm(&stage4_up, &stage3, 32 * ff);
    let flow = net.flow_head(&fused, 32 * ff, 2, "flow");
    net.w.output("flow", &[1, 2, flow.hw[0], flow.hw[1]]);
    for head in [stage4_out, stage5_out, stage3_out].into_iter().flatten() {
        net.w
            .output(&head.name, &[1, head.c, head.hw[0], head.hw[1]]);
    }
    net.w.to_bytes()
}

/// A synthetic frame pair (frame0, frame1) of the network's input size: a smooth, textured
/// pattern and the same pattern moved by (dx, dy) = (3, 2) pixels, so the example runs on a fresh
/// clone without any shared data.
pub fn synthetic_frames() -> [Vec<u8>; 2] {
    let [h, w] = FRAME_HW;
    let pattern = |x: f32, y: f32| {
        let v = 128.0
            + 60.0 * (x * 0.11).sin() * (y * 0.07).cos()
            + 40.0 * ((x + 2.0 * y) * 0.045).sin()
            + 20.0 * ((x * y) * 0.002).cos();
        v.clamp(0.0, 255.0) as u8
    };
    let frame = |dx: f32, dy: f32| {
        (0..h * w)
            .map(|i| pattern((i % w) as f32 - dx, (i / w) as f32 - dy))
            .collect()
    };
    [frame(0.0, 0.0), frame(3.0, 2.0)]
}
