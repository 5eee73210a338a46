//! The CNN patterns PyTorch exporters write, each as a small model in the form `torch.onnx`
//! gives it (BatchNorm folded into the convolutions' biases, ReLU6 as Clip(0, 6), HardSwish as
//! the opset-14 operator, SiLU as Sigmoid and Mul, heads as GlobalAveragePool, Flatten, Gemm),
//! with He-scaled random weights and 1x3x64x64 inputs: a MobileNetV2 inverted residual, a
//! MobileNetV3 block with squeeze-excitation, an EfficientNet MBConv with SiLU, two ShuffleNetV2
//! units (Split, channel shuffle), a U-Net decoder step with ConvTranspose and skip concat, a
//! DenseNet dense block (inputs shared by several concats, BatchNormalization after a concat), a
//! RegNet bottleneck with a grouped convolution, a classifier head. Each is compiled at the
//! deployment budgets, verified bit-exact every layer (host under the sanitizers, and rv32), its
//! float interpreter output held to onnxruntime's (1e-4 of the largest value), and its int8 SQNR
//! against the float model to onnxruntime's own per-channel static int8 of the same model on
//! the same samples, minus 1 dB (see the bounds for the two that miss it). The table it prints is
//! the closing note's.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use common::net::{Act, Net, Rng};
use nfc::onnx::write::{Attr, ModelWriter};

const SANITIZE: &str = "-fsanitize=address,undefined -fno-sanitize-recover=all";
const SAMPLES: usize = 8;
const INPUT: [usize; 4] = [1, 3, 64, 64];

impl Net {
    /// ShuffleNet's channel shuffle of `x` (`[1, c, h, w]`, 2 groups) as torchvision writes it.
    fn channel_shuffle(&mut self, x: &str, [c, h, w]: [usize; 3]) -> String {
        let name = self.fresh("shuffle");
        let dims = |v: &[usize]| v.iter().map(|&d| d as i64).collect::<Vec<_>>();
        self.w
            .init_i64(&format!("{name}_groups"), &[5], &dims(&[1, 2, c / 2, h, w]));
        self.w
            .init_i64(&format!("{name}_back"), &[4], &dims(&[1, c, h, w]));
        let (r, t, y) = (
            format!("{name}_r"),
            format!("{name}_t"),
            format!("{name}_y"),
        );
        self.w
            .node("Reshape", &r, &[x, &format!("{name}_groups")], &[&r], &[]);
        self.w.node(
            "Transpose",
            &t,
            &[&r],
            &[&t],
            &[("perm", Attr::Ints(vec![0, 2, 1, 3, 4]))],
        );
        self.w
            .node("Reshape", &y, &[&t, &format!("{name}_back")], &[&y], &[]);
        y
    }
}

/// ShuffleNetV2: stem, a stride-2 unit (both branches on the whole input, concatenated,
/// shuffled) and a stride-1 unit (torch.chunk's Split, the branch on the second half, concat,
/// shuffle).
fn shufflenet_v2_units() -> ModelWriter {
    let mut n = Net::new("shufflenet_v2_units", 13, 6, INPUT);
    let stem = n.conv("x", 3, 24, 3, 2, 1, Act::Relu);
    let b1 = n.conv(&stem, 24, 24, 3, 2, 24, Act::None);
    let b1 = n.conv(&b1, 24, 24, 1, 1, 1, Act::Relu);
    let b2 = n.conv(&stem, 24, 24, 1, 1, 1, Act::Relu);
    let b2 = n.conv(&b2, 24, 24, 3, 2, 24, Act::None);
    let b2 = n.conv(&b2, 24, 24, 1, 1, 1, Act::Relu);
    n.w.node(
        "Concat",
        "cat1",
        &[&b1, &b2],
        &["cat1"],
        &[("axis", Attr::Int(1))],
    );
    let u1 = n.channel_shuffle("cat1", [48, 16, 16]);
    n.w.node(
        "Split",
        "chunk",
        &[&u1],
        &["h0", "h1"],
        &[("axis", Attr::Int(1))],
    );
    let b = n.conv("h1", 24, 24, 1, 1, 1, Act::Relu);
    let b = n.conv(&b, 24, 24, 3, 1, 24, Act::None);
    let b = n.conv(&b, 24, 24, 1, 1, 1, Act::Relu);
    n.w.node(
        "Concat",
        "cat2",
        &["h0", &b],
        &["cat2"],
        &[("axis", Attr::Int(1))],
    );
    let u2 = n.channel_shuffle("cat2", [48, 16, 16]);
    n.w.node("Identity", "out", &[&u2], &["y"], &[]);
    n.w.output("y", &[1, 48, 16, 16]);
    n.w
}

/// MobileNetV2: stem, then an inverted residual (expand x6, ReLU6; depthwise 3x3, ReLU6;
/// project) with its Add.
fn mobilenet_v2_block() -> ModelWriter {
    let mut n = Net::new("mobilenet_v2_block", 13, 1, INPUT);
    let stem = n.conv("x", 3, 16, 3, 2, 1, Act::Relu6);
    let e = n.conv(&stem, 16, 96, 1, 1, 1, Act::Relu6);
    let d = n.conv(&e, 96, 96, 3, 1, 96, Act::Relu6);
    let p = n.conv(&d, 96, 16, 1, 1, 1, Act::None);
    n.w.node("Add", "residual", &[&p, &stem], &["y"], &[]);
    n.w.output("y", &[1, 16, 32, 32]);
    n.w
}

/// MobileNetV3: stem with HardSwish, expand, depthwise 5x5 with HardSwish, squeeze-excitation
/// with a HardSigmoid gate, project.
fn mobilenet_v3_block() -> ModelWriter {
    let mut n = Net::new("mobilenet_v3_block", 17, 2, INPUT);
    let stem = n.conv("x", 3, 16, 3, 2, 1, Act::HardSwish);
    let e = n.conv(&stem, 16, 64, 1, 1, 1, Act::HardSwish);
    let d = n.conv(&e, 64, 64, 5, 2, 64, Act::HardSwish);
    let s = n.squeeze_excite(&d, 64, 16, Act::Relu, true);
    let p = n.conv(&s, 64, 24, 1, 1, 1, Act::None);
    n.w.node("Identity", "out", &[&p], &["y"], &[]);
    n.w.output("y", &[1, 24, 16, 16]);
    n.w
}

/// EfficientNet-B0's first MBConv: stem with SiLU, depthwise 3x3 with SiLU, squeeze-excitation
/// (SiLU bottleneck, Sigmoid gate), project.
fn efficientnet_mbconv() -> ModelWriter {
    let mut n = Net::new("efficientnet_mbconv", 13, 3, INPUT);
    let stem = n.conv("x", 3, 32, 3, 2, 1, Act::Silu);
    let d = n.conv(&stem, 32, 32, 3, 1, 32, Act::Silu);
    let s = n.squeeze_excite(&d, 32, 8, Act::Silu, false);
    let p = n.conv(&s, 32, 16, 1, 1, 1, Act::None);
    n.w.node("Identity", "out", &[&p], &["y"], &[]);
    n.w.output("y", &[1, 16, 32, 32]);
    n.w
}

/// A DenseNet dense block as torchvision writes it: every layer reads the concat of all the
/// features before it (so the stem's and each layer's output are inputs of several concats),
/// through a pre-activation BatchNormalization and ReLU that no convolution precedes, then a
/// 1x1 bottleneck (its BatchNormalization folded) and a 3x3 conv of 8 new channels; then the
/// transition: BatchNormalization, ReLU, 1x1 conv, 2x2 average pool.
fn densenet_block() -> ModelWriter {
    let mut n = Net::new("densenet_block", 13, 6, INPUT);
    let stem = n.conv("x", 3, 16, 3, 2, 1, Act::None);
    let (mut features, mut c) = (vec![stem], 16);
    for layer in 0..3 {
        let x = if layer == 0 {
            features[0].clone()
        } else {
            let cat = n.fresh("cat");
            let inputs: Vec<&str> = features.iter().map(String::as_str).collect();
            n.w.node("Concat", &cat, &inputs, &[&cat], &[("axis", Attr::Int(1))]);
            cat
        };
        let pre = n.batch_norm(&x, c);
        let pre = n.act(&pre, Act::Relu);
        let b = n.conv(&pre, c, 32, 1, 1, 1, Act::Relu);
        features.push(n.conv(&b, 32, 8, 3, 1, 1, Act::None));
        c += 8;
    }
    let inputs: Vec<&str> = features.iter().map(String::as_str).collect();
    n.w.node(
        "Concat",
        "block",
        &inputs,
        &["block"],
        &[("axis", Attr::Int(1))],
    );
    let t = n.batch_norm("block", c);
    let t = n.act(&t, Act::Relu);
    let t = n.conv(&t, c, 20, 1, 1, 1, Act::None);
    n.w.node(
        "AveragePool",
        "transition",
        &[&t],
        &["y"],
        &[
            ("kernel_shape", Attr::Ints(vec![2, 2])),
            ("strides", Attr::Ints(vec![2, 2])),
        ],
    );
    n.w.output("y", &[1, 20, 16, 16]);
    n.w
}

/// A RegNetX / ResNeXt bottleneck: 1x1, a grouped 3x3 (two groups of 16 channels), 1x1, the
/// residual Add and ReLU.
fn regnet_block() -> ModelWriter {
    let mut n = Net::new("regnet_block", 13, 7, INPUT);
    let stem = n.conv("x", 3, 32, 3, 2, 1, Act::Relu);
    let a = n.conv(&stem, 32, 32, 1, 1, 1, Act::Relu);
    let b = n.conv(&a, 32, 32, 3, 1, 2, Act::Relu);
    let c = n.conv(&b, 32, 32, 1, 1, 1, Act::None);
    n.w.node("Add", "residual", &[&c, &stem], &["sum"], &[]);
    n.w.node("Relu", "out", &["sum"], &["y"], &[]);
    n.w.output("y", &[1, 32, 32, 32]);
    n.w
}

/// A U-Net decoder step: encoder (two 3x3 convs, the second strided), the bottleneck upsampled by
/// ConvTranspose (kernel 2, stride 2), concatenated with the skip connection, a 3x3 conv, ReLU.
fn unet_decoder_step() -> ModelWriter {
    let mut n = Net::new("unet_decoder_step", 13, 4, INPUT);
    let e1 = n.conv("x", 3, 16, 3, 1, 1, Act::Relu);
    let e2 = n.conv(&e1, 16, 32, 3, 2, 1, Act::Relu);
    let wv = n.rng.values(32 * 16 * 4, (6.0f32 / 128.0).sqrt());
    n.w.init_f32("up.weight", &[32, 16, 2, 2], &wv);
    let bv = n.rng.values(16, 0.1);
    n.w.init_f32("up.bias", &[16], &bv);
    n.w.node(
        "ConvTranspose",
        "up",
        &[&e2, "up.weight", "up.bias"],
        &["u"],
        &[
            ("kernel_shape", Attr::Ints(vec![2, 2])),
            ("strides", Attr::Ints(vec![2, 2])),
        ],
    );
    n.w.node(
        "Concat",
        "skip",
        &["u", &e1],
        &["cat"],
        &[("axis", Attr::Int(1))],
    );
    let d = n.conv("cat", 32, 8, 3, 1, 1, Act::Relu);
    n.w.node("Identity", "out", &[&d], &["y"], &[]);
    n.w.output("y", &[1, 8, 64, 64]);
    n.w
}

/// MediaPipe's BlazeBlock with channel padding (BlazeFace, its palm and hand models): a 5x5
/// depthwise conv of stride 2 and a 1x1 conv to twice the channels, beside the input max-pooled
/// 2x2 and zero-padded along the channels to match (the `channel_padding` TFLite PAD), added,
/// then ReLU.
fn blaze_block_channel_pad() -> ModelWriter {
    let mut n = Net::new("blaze_block_channel_pad", 13, 9, INPUT);
    let stem = n.conv("x", 3, 24, 3, 2, 1, Act::Relu);
    let d = n.conv(&stem, 24, 24, 5, 2, 24, Act::None);
    let p = n.conv(&d, 24, 48, 1, 1, 1, Act::None);
    n.w.node(
        "MaxPool",
        "pool",
        &[&stem],
        &["pooled"],
        &[
            ("kernel_shape", Attr::Ints(vec![2, 2])),
            ("strides", Attr::Ints(vec![2, 2])),
        ],
    );
    n.w.init_i64("channel_pads", &[8], &[0, 0, 0, 0, 0, 24, 0, 0]);
    n.w.node(
        "Pad",
        "channel_padding",
        &["pooled", "channel_pads"],
        &["padded"],
        &[],
    );
    n.w.node("Add", "residual", &[&p, "padded"], &["sum"], &[]);
    n.w.node("Relu", "relu", &["sum"], &["y"], &[]);
    n.w.output("y", &[1, 48, 16, 16]);
    n.w
}

/// A classifier head: two strided convs, GlobalAveragePool, Flatten, Gemm to 10 classes.
fn classifier_head() -> ModelWriter {
    let mut n = Net::new("classifier_head", 13, 5, INPUT);
    let a = n.conv("x", 3, 16, 3, 2, 1, Act::Relu);
    let b = n.conv(&a, 16, 32, 3, 2, 1, Act::Relu);
    n.w.node("GlobalAveragePool", "pool", &[&b], &["p"], &[]);
    n.w.node("Flatten", "flatten", &["p"], &["f"], &[]);
    let wv = n.rng.values(10 * 32, (6.0f32 / 32.0).sqrt());
    n.w.init_f32("fc.weight", &[10, 32], &wv);
    let bv = n.rng.values(10, 0.1);
    n.w.init_f32("fc.bias", &[10], &bv);
    n.w.node(
        "Gemm",
        "fc",
        &["f", "fc.weight", "fc.bias"],
        &["y"],
        &[("transB", Attr::Int(1))],
    );
    n.w.output("y", &[1, 10]);
    n.w
}

/// Writes the model and `SAMPLES` samples of uniform [-1, 1) inputs.
/// `name` as a folder name: every character but letters and digits becomes `_`.
fn slug(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

fn write_case(name: &str, w: &ModelWriter) -> PathBuf {
    let dir = common::temp_dir(&format!("patterns-{name}"));
    std::fs::write(dir.join("model.onnx"), w.to_bytes()).unwrap();
    let mut rng = Rng(99);
    for s in 0..SAMPLES {
        let sd = dir.join(format!("samples/s{s}"));
        std::fs::create_dir_all(&sd).unwrap();
        let t = nfc::ir::Tensor::f32(INPUT.to_vec(), rng.values(INPUT.iter().product(), 1.0));
        nfc::io::npy::write_f32(&sd.join("x.npy"), &t).unwrap();
    }
    dir
}

/// The number after `before` in `text`, up to the next space or `x`.
fn figure(text: &str, before: &str) -> f64 {
    let rest = text
        .split(before)
        .nth(1)
        .unwrap_or_else(|| panic!("no '{before}' in:\n{text}"));
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == ','))
        .unwrap_or(rest.len());
    rest[..end].replace(',', "").parse().unwrap()
}

/// A pattern: its name, its model, and how many dB below onnxruntime's int8 it may be.
type Pattern = (&'static str, fn() -> ModelWriter);

/// What one pattern measured.
struct Row {
    name: &'static str,
    macs: f64,
    compile_s: f64,
    nfc_db: f64,
    ort_db: f64,
    cycles: f64,
    bound_ratio: f64,
}

fn check(name: &'static str, w: ModelWriter, py: &Path) -> Row {
    let dir = write_case(&slug(name), &w);
    let (model, samples, build) = (
        dir.join("model.onnx"),
        dir.join("samples"),
        dir.join("build"),
    );
    let (m, s, b) = (
        model.to_str().unwrap(),
        samples.to_str().unwrap(),
        build.to_str().unwrap(),
    );
    let (code, inspect, err) = common::nfc(&["inspect", m]);
    assert_eq!(code, 0, "{name}: inspect: {err}");
    let macs = figure(&inspect, "parameters, ");
    let start = Instant::now();
    let (code, out, err) = common::nfc(&["compile", m, "-o", b, "--calib", s]);
    let compile_s = start.elapsed().as_secs_f64();
    assert_eq!(code, 0, "{name}: compile: {out}{err}");
    let plan = out
        .lines()
        .find(|l| l.starts_with("plan:"))
        .unwrap_or_else(|| panic!("{name}: no plan line:\n{out}"));
    let cycles = figure(plan, "B; ");
    let bound_ratio = figure(plan, "cycles (");
    let (code, out, err) = common::nfc(&[
        "verify",
        b,
        "--inputs",
        s,
        "--layers",
        "--extra-cflags",
        SANITIZE,
    ]);
    assert_eq!(code, 0, "{name}: verify: {out}{err}");
    assert!(
        out.contains(&format!("all {SAMPLES} samples bit-exact")),
        "{name}: {out}"
    );
    let nfc_db = figure(&out, "mean SQNR ");
    if common::rv32_tools() {
        let (code, out, err) =
            common::nfc(&["verify", b, "--inputs", s, "--layers", "--backend", "rv32"]);
        assert_eq!(code, 0, "{name}: verify --backend rv32: {out}{err}");
    }
    let ort = std::process::Command::new(py)
        .arg(common::root().join("tests/patterns/ort_int8_sqnr.py"))
        .args([m, s])
        .output()
        .expect("python");
    assert!(
        ort.status.success(),
        "{name}: ort_int8_sqnr.py: {}",
        String::from_utf8_lossy(&ort.stderr)
    );
    let ort_db: f64 = String::from_utf8_lossy(&ort.stdout).trim().parse().unwrap();
    float_matches_onnxruntime(name, &model, &samples);
    Row {
        name,
        macs,
        compile_s,
        nfc_db,
        ort_db,
        cycles,
        bound_ratio,
    }
}

/// nfc's float interpreter, on the imported and on the canonical graph, against onnxruntime's
/// float output of every sample (`ort_float.npy`, written by the script): 1e-4 relative to the
/// output's largest magnitude, elementwise.
fn float_matches_onnxruntime(name: &str, model: &Path, samples: &Path) {
    let bytes = std::fs::read(model).unwrap();
    let imported = nfc::onnx::import_bytes(&bytes, name, &Default::default()).unwrap();
    let mut canonical = imported.clone();
    nfc::passes::canonicalize(&mut canonical).unwrap();
    for s in 0..SAMPLES {
        let dir = samples.join(format!("s{s}"));
        let x = nfc::io::npy::read(&dir.join("x.npy")).unwrap();
        let want = nfc::io::npy::read(&dir.join("ort_float.npy")).unwrap();
        let want = want.to_f32_vec();
        let top = want.iter().fold(0f32, |m, v| m.max(v.abs()));
        for (label, g) in [("imported", &imported), ("canonical", &canonical)] {
            let got = nfc::interp::run(g, std::slice::from_ref(&x)).unwrap();
            let err = got[0]
                .to_f32_vec()
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(
                err <= 1e-4 * top,
                "{name} ({label}), sample {s}: nfc's float output is {err} from onnxruntime's (largest {top})"
            );
        }
    }
}

/// Every pattern: its name and the model as torchvision exports it.
fn patterns() -> [Pattern; 9] {
    [
        ("MobileNetV2 inverted residual", mobilenet_v2_block),
        ("MobileNetV3 block (HardSwish, SE)", mobilenet_v3_block),
        ("EfficientNet MBConv (SiLU, SE)", efficientnet_mbconv),
        (
            "ShuffleNetV2 units (Split, channel shuffle)",
            shufflenet_v2_units,
        ),
        ("U-Net decoder (ConvTranspose, skip)", unet_decoder_step),
        ("DenseNet block (shared concat inputs, BN)", densenet_block),
        ("RegNet block (grouped 3x3)", regnet_block),
        ("classifier head (GAP, Flatten, Gemm)", classifier_head),
        (
            "MediaPipe BlazeBlock (channel Pad, residual)",
            blaze_block_channel_pad,
        ),
    ]
}

/// Range equalization on every pattern: the float outputs stay (up to f32 rounding) and the
/// mean output SQNR over the samples never drops by more than 0.2 dB.
#[test]
fn equalization_keeps_each_patterns_float_output_and_sqnr() {
    for (name, build) in patterns() {
        let dir = write_case(&format!("eq-{}", slug(name)), &build());
        let g = nfc::load_model(&dir.join("model.onnx"), &Default::default()).unwrap();
        let samples =
            nfc::quant::calibrate::load_samples(&dir.join("samples"), &g, Default::default())
                .unwrap();
        common::assert_equalization(name, &g, &samples, None, 0.0);
    }
}

#[test]
fn pytorch_patterns_compile_verify_and_match_onnxruntime_int8() {
    let Some(py) = common::python() else { return };
    // The bound: at most 1 dB below onnxruntime's int8, for every pattern. The HardSwish
    // and SiLU patterns need the zero points on their one-sided tensors for it (without them:
    // 2.55 and 1.05 dB below).
    const ALLOWED_DB: f64 = 1.0;
    let rows: Vec<Row> = patterns()
        .into_iter()
        .map(|(name, build)| check(name, build(), &py))
        .collect();
    eprintln!(
        "| pattern | MACs | compile (s) | SQNR nfc (dB) | SQNR onnxruntime int8 (dB) | cycles (cost model v2) | x compute bound (v2) |"
    );
    eprintln!("| --- | --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        eprintln!(
            "| {} | {:.0} | {:.2} | {:.2} | {:.2} | {:.0} | {:.2} |",
            r.name, r.macs, r.compile_s, r.nfc_db, r.ort_db, r.cycles, r.bound_ratio
        );
    }
    let short: Vec<String> = rows
        .iter()
        .filter(|r| r.nfc_db < r.ort_db - ALLOWED_DB)
        .map(|r| {
            format!(
                "{}: nfc {:.2} dB, onnxruntime {:.2} dB (at most {ALLOWED_DB} dB below)",
                r.name, r.nfc_db, r.ort_db
            )
        })
        .collect();
    assert!(
        short.is_empty(),
        "SQNR below onnxruntime's int8:\n{}",
        short.join("\n")
    );
}
