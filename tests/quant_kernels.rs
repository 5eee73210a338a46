//! Property tests: every integer kernel against the float operator it implements, on random
//! shapes and data. Each one-layer graph is calibrated on its own input (minmax, plain rounding,
//! so the bounds below are rigorous) and the dequantized integer result must stay within the
//! error that input, weight and output quantization can explain.

use nfc::io::npy::{NpyType, encode};
use nfc::onnx::write::{Attr, ModelWriter};
use nfc::quant::{self, QOp, calibrate, interp};
use proptest::prelude::*;

struct Case {
    bytes: Vec<u8>,
    inputs: Vec<(String, Vec<usize>, Vec<f32>)>,
}

/// Quantizes the one-layer graph on its own inputs; returns (float out, dequantized out, qgraph).
fn run_case(case: &Case) -> (Vec<f32>, Vec<f32>, quant::QGraph) {
    run_output(case, 0)
}

/// As `run_case`, for graph output `k`.
fn run_output(case: &Case, k: usize) -> (Vec<f32>, Vec<f32>, quant::QGraph) {
    let dir = std::env::temp_dir().join(format!(
        "nfc-qk-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    let sample = dir.join("s0");
    std::fs::create_dir_all(&sample).unwrap();
    for (name, shape, data) in &case.inputs {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(
            sample.join(format!("{name}.npy")),
            encode(shape, NpyType::F32, &bytes),
        )
        .unwrap();
    }
    let mut g = nfc::onnx::import_bytes(&case.bytes, "case", &Default::default()).unwrap();
    nfc::passes::canonicalize(&mut g).unwrap();
    let samples = calibrate::load_samples(&dir, &g, Default::default()).unwrap();
    let stats = calibrate::collect(&g, &samples).unwrap();
    let opts = quant::QuantOptions {
        method: quant::Method::MinMax,
        input_norm: None,
        int16: Default::default(),
    };
    let (q, _) = quant::quantize(&g, &stats, &Default::default(), &opts).unwrap();
    let f = nfc::interp::run(&g, &samples[0].inputs().unwrap())
        .unwrap()
        .remove(k)
        .to_f32_vec();
    let c = interp::run(&q, &samples[0].inputs().unwrap())
        .unwrap()
        .remove(k);
    let d = interp::dequantize(&q, q.outputs[k], &c).to_f32_vec();
    let _ = std::fs::remove_dir_all(&dir);
    (f, d, q)
}

fn max_err(f: &[f32], d: &[f32]) -> f64 {
    f.iter()
        .zip(d)
        .map(|(&a, &b)| (a as f64 - b as f64).abs())
        .fold(0.0, f64::max)
}

fn scale_of(q: &quant::QGraph, name: &str) -> f64 {
    q.tensors.iter().find(|t| t.name == name).unwrap().scale
}

fn data(n: usize, seed: u64, lo: f32, hi: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            lo + (hi - lo) * ((s >> 40) as f32 / (1u64 << 24) as f32)
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]

    /// Conv (dense, grouped, depthwise; strides; asymmetric pads; ReLU): the error is bounded by
    /// input and weight rounding over the taps, bias rounding and output rounding.
    #[test]
    fn conv(c in 1usize..5, m_mul in 1usize..4, depthwise in any::<bool>(), k in 1usize..4, stride in 1usize..3,
            pads in prop::array::uniform4(0usize..2), h in 3usize..9, w in 3usize..9, relu in any::<bool>(), seed in any::<u64>()) {
        let (group, m) = if depthwise { (c, c * m_mul) } else { (1, m_mul * 2) };
        let cg = c / group;
        let mut wr = ModelWriter::new("conv", 13, "test");
        wr.input("x", &[1, c, h, w]);
        let wts = data(m * cg * k * k, seed, -1.0, 1.0);
        wr.init_f32("w", &[m, cg, k, k], &wts);
        wr.init_f32("b", &[m], &data(m, seed ^ 1, -0.5, 0.5));
        let out = if relu { "c" } else { "y" };
        wr.node("Conv", "conv", &["x", "w", "b"], &[out], &[
            ("kernel_shape", Attr::Ints(vec![k as i64; 2])),
            ("strides", Attr::Ints(vec![stride as i64; 2])),
            ("pads", Attr::Ints(pads.iter().map(|&p| p as i64).collect())),
            ("group", Attr::Int(group as i64)),
        ]);
        if relu {
            wr.node("Relu", "relu", &["c"], &["y"], &[]);
        }
        wr.output("y", &[]);
        let x = data(c * h * w, seed ^ 2, -2.0, 2.0);
        let (f, d, q) = run_case(&Case { bytes: wr.to_bytes(), inputs: vec![("x".into(), vec![1, c, h, w], x)] });
        // (a depthwise convolution with a channel multiplier is a gather, then the convolution)
        let weight_scales = q.layers.iter().find_map(|l| match &l.op {
            QOp::Conv { weight_scales, .. } => Some(weight_scales),
            _ => None,
        }).expect("a conv");
        let sw = weight_scales.iter().cloned().fold(0.0, f64::max);
        let (si, so) = (scale_of(&q, "x"), scale_of(&q, "y"));
        let taps = (cg * k * k) as f64;
        let bound = 0.5 * so + taps * (1.0 * si / 2.0 + 2.0 * sw / 2.0 + si * sw / 4.0) + si * sw + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "error {} > bound {bound}", max_err(&f, &d));
    }

    /// AveragePool with border divisors (count_include_pad 0 and 1) and MaxPool: input and output
    /// share one scale, so the error is at most one step.
    #[test]
    fn pool(avg in any::<bool>(), include in any::<bool>(), k in 2usize..4, stride in 1usize..3, pads in prop::array::uniform4(0usize..2),
            h in 4usize..10, w in 4usize..10, seed in any::<u64>()) {
        let mut wr = ModelWriter::new("pool", 13, "test");
        wr.input("x", &[1, 3, h, w]);
        let mut attrs = vec![
            ("kernel_shape", Attr::Ints(vec![k as i64; 2])),
            ("strides", Attr::Ints(vec![stride as i64; 2])),
            ("pads", Attr::Ints(pads.iter().map(|&p| p.min(k - 1) as i64).collect())),
        ];
        if avg {
            attrs.push(("count_include_pad", Attr::Int(include as i64)));
        }
        wr.node(if avg { "AveragePool" } else { "MaxPool" }, "pool", &["x"], &["y"], &attrs);
        wr.output("y", &[]);
        let (f, d, q) = run_case(&Case { bytes: wr.to_bytes(), inputs: vec![("x".into(), vec![1, 3, h, w], data(3 * h * w, seed, 0.5, 3.0))] });
        // (offset data: with zero-mean inputs a wrong divisor would hide in small averages)
        let s = scale_of(&q, "y");
        prop_assert!(max_err(&f, &d) <= 1.0001 * s, "error {} > one step {s}", max_err(&f, &d));
    }

    /// Resize linear half_pixel x2 (exact fixed-point weights) and nearest: one step.
    #[test]
    fn resize(linear in any::<bool>(), h in 2usize..8, w in 2usize..8, seed in any::<u64>()) {
        let mut wr = ModelWriter::new("resize", 13, "test");
        wr.input("x", &[1, 2, h, w]);
        wr.init_f32("scales", &[4], &[1.0, 1.0, 2.0, 2.0]);
        wr.node("Resize", "resize", &["x", "", "scales"], &["y"], &[
            ("mode", Attr::Str(if linear { "linear" } else { "nearest" }.into())),
            ("coordinate_transformation_mode", Attr::Str("half_pixel".into())),
        ]);
        wr.output("y", &[]);
        let (f, d, q) = run_case(&Case { bytes: wr.to_bytes(), inputs: vec![("x".into(), vec![1, 2, h, w], data(2 * h * w, seed, -1.0, 4.0))] });
        let s = scale_of(&q, "y");
        prop_assert!(max_err(&f, &d) <= 1.0001 * s, "error {} > one step {s}", max_err(&f, &d));
    }

    /// Add and Mul with per-channel broadcasting.
    #[test]
    fn elementwise(mul in any::<bool>(), c in 1usize..6, h in 1usize..6, w in 1usize..6, seed in any::<u64>()) {
        let mut wr = ModelWriter::new("ew", 13, "test");
        wr.input("a", &[1, c, h, w]);
        wr.input("b", &[1, c, 1, 1]);
        wr.node(if mul { "Mul" } else { "Add" }, "op", &["a", "b"], &["y"], &[]);
        wr.output("y", &[]);
        let a = data(c * h * w, seed, -2.0, 2.0);
        let b = data(c, seed ^ 5, -1.5, 1.5);
        let amax = a.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
        let bmax = b.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
        let (f, d, q) = run_case(&Case { bytes: wr.to_bytes(), inputs: vec![("a".into(), vec![1, c, h, w], a), ("b".into(), vec![1, c, 1, 1], b)] });
        let (sa, sb, sy) = (scale_of(&q, "a"), scale_of(&q, "b"), scale_of(&q, "y"));
        let bound = if mul { amax * sb / 2.0 + bmax * sa / 2.0 + sa * sb / 4.0 + sy / 2.0 } else { sa / 2.0 + sb / 2.0 + sy / 2.0 } + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "error {} > bound {bound}", max_err(&f, &d));
    }

    /// The readers of a one-sided tensor with a zero point: HardSwish's output (`[-0.375, 4]`,
    /// uint8 with a zero point) read by a padded convolution (dense or depthwise; its padded taps
    /// must read the zero point, its bias holds the folded sums), the global average pool and a
    /// Mul by a per-channel operand. Each stays within the error the HardSwish's codes (at most
    /// 1.5 x half an input step plus half its own step) explain.
    #[test]
    fn zero_point_readers(c in 1usize..5, depthwise in any::<bool>(), k in prop::sample::select(vec![1usize, 3]), stride in 1usize..3,
                          pads in prop::array::uniform4(0usize..2), h in 3usize..9, w in 3usize..9, seed in any::<u64>()) {
        let (group, m) = if depthwise { (c, c) } else { (1, 3) };
        let cg = c / group;
        let mut wr = ModelWriter::new("zp", 14, "test");
        wr.input("x", &[1, c, h, w]);
        wr.input("b", &[1, c, 1, 1]);
        wr.node("HardSwish", "hs", &["x"], &["hs"], &[]);
        wr.init_f32("w", &[m, cg, k, k], &data(m * cg * k * k, seed, -1.0, 1.0));
        wr.init_f32("bias", &[m], &data(m, seed ^ 1, -0.5, 0.5));
        wr.node("Conv", "conv", &["hs", "w", "bias"], &["conv"], &[
            ("kernel_shape", Attr::Ints(vec![k as i64; 2])),
            ("strides", Attr::Ints(vec![stride as i64; 2])),
            ("pads", Attr::Ints(pads.iter().map(|&p| p.min(k - 1) as i64).collect())),
            ("group", Attr::Int(group as i64)),
        ]);
        wr.node("GlobalAveragePool", "gap", &["hs"], &["gap"], &[]);
        wr.node("Mul", "mul", &["hs", "b"], &["mul"], &[]);
        for o in ["conv", "gap", "mul"] {
            wr.output(o, &[]);
        }
        let b = data(c, seed ^ 5, -1.5, 1.5);
        let bmax = b.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
        // the HardSwish output spans [-0.375, 4] whatever the draw (with few elements all of
        // them could be negative, and the tensor then rightly takes no zero point)
        let mut x = data(c * h * w, seed ^ 2, -4.0, 4.0);
        x[0] = 4.0;
        x[1] = -1.5;
        let case = Case {
            bytes: wr.to_bytes(),
            inputs: vec![("x".into(), vec![1, c, h, w], x), ("b".into(), vec![1, c, 1, 1], b)],
        };
        let (f, d, q) = run_output(&case, 0);
        let t = q.tensors.iter().find(|t| t.name == "hs").unwrap();
        prop_assert!(t.zero_point > 0 && t.qtype == quant::QType::U8, "hs: {t:?}");
        let (si, sh, hmax) = (scale_of(&q, "x"), t.scale, 4.0);
        let eh = 1.5 * si / 2.0 + sh / 2.0;
        let QOp::Conv { weight_scales, .. } = &q.layers[1].op else { panic!("not a conv") };
        let sw = weight_scales.iter().cloned().fold(0.0, f64::max);
        let taps = (cg * k * k) as f64;
        let bound = scale_of(&q, "conv") / 2.0 + taps * (eh + hmax * sw / 2.0 + eh * sw / 2.0) + sh * sw + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "conv: error {} > bound {bound}", max_err(&f, &d));
        let (f, d, q) = run_output(&case, 1);
        let bound = eh + scale_of(&q, "gap") / 2.0 + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "gap: error {} > bound {bound}", max_err(&f, &d));
        let (f, d, q) = run_output(&case, 2);
        let sb = scale_of(&q, "b");
        let bound = hmax * sb / 2.0 + bmax * eh + eh * sb / 2.0 + scale_of(&q, "mul") / 2.0 + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "mul: error {} > bound {bound}", max_err(&f, &d));
    }

    /// GlobalAveragePool then Sigmoid (a 256-entry table).
    #[test]
    fn mean_and_sigmoid(c in 1usize..6, h in 1usize..7, w in 1usize..7, seed in any::<u64>()) {
        let mut wr = ModelWriter::new("gs", 13, "test");
        wr.input("x", &[1, c, h, w]);
        wr.node("GlobalAveragePool", "gap", &["x"], &["m"], &[]);
        wr.node("Sigmoid", "sig", &["m"], &["z"], &[]);
        wr.output("m", &[]);
        wr.output("z", &[]);
        let case = Case { bytes: wr.to_bytes(), inputs: vec![("x".into(), vec![1, c, h, w], data(c * h * w, seed, -6.0, 6.0))] };
        let (f, d, q) = run_output(&case, 0);
        let (sx, sm) = (scale_of(&q, "x"), scale_of(&q, "m"));
        prop_assert!(max_err(&f, &d) <= sx / 2.0 + sm / 2.0 + 1e-6, "mean: error {}", max_err(&f, &d));
        let (f, d, q) = run_output(&case, 1);
        let sz = scale_of(&q, "z");
        let bound = (sx / 2.0 + sm / 2.0 + sm / 2.0) / 4.0 + sz / 2.0 + 1e-6;
        prop_assert!(max_err(&f, &d) <= bound, "sigmoid: error {} > {bound}", max_err(&f, &d));
    }
}
