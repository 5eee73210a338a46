//! The generated C, end to end: `nfc compile` then `nfc verify` (host C compiler, every output
//! and every intermediate tensor bit-exact with the integer interpreter, under AddressSanitizer
//! and UndefinedBehaviorSanitizer) on small generated graphs covering every operator, stride,
//! padding and remainder tile, on NanoFlowNet-s and on the shared NanoFlowNet; the guards; the
//! snapshots of the generated C; and the GAP8 sources cross-compiled for a 32-bit RISC-V core.

mod common;

use std::path::{Path, PathBuf};

use nfc::onnx::write::{Attr, ModelWriter};

const SANITIZE: &str = "-fsanitize=address,undefined -fno-sanitize-recover=all";
/// ThreadSanitizer, for the host program with its cores as threads (`verify --threads`).
const TSAN: &str = "-fsanitize=thread";

/// Deterministic pseudo-random values in about [-2, 2].
fn values(n: usize, seed: usize) -> Vec<f32> {
    let mut s = (seed as u64)
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32) * 4.0 - 2.0
        })
        .collect()
}

/// Writes `model.onnx` and three sample folders (one .npy per input) into a fresh folder.
fn write_case(name: &str, w: &ModelWriter, inputs: &[(&str, Vec<usize>)]) -> PathBuf {
    write_model_case(name, &w.to_bytes(), inputs)
}

/// [`write_case`] for a model already written.
fn write_model_case(name: &str, model: &[u8], inputs: &[(&str, Vec<usize>)]) -> PathBuf {
    let dir = common::temp_dir(&format!("codegen-{name}"));
    std::fs::write(dir.join("model.onnx"), model).unwrap();
    for s in 0..3 {
        let sd = dir.join(format!("samples/s{s}"));
        std::fs::create_dir_all(&sd).unwrap();
        for (k, (input, shape)) in inputs.iter().enumerate() {
            let n = shape.iter().product();
            let t = nfc::ir::Tensor::f32(shape.clone(), values(n, s * 10 + k));
            nfc::io::npy::write_f32(&sd.join(format!("{input}.npy")), &t).unwrap();
        }
    }
    dir
}

/// `nfc compile MODEL -o BUILD --calib CALIB EXTRA...`; fails the test with nfc's output.
fn compile(model: &Path, build: &Path, calib: &Path, extra: &[&str]) {
    let mut args = vec![
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (code, out, err) = common::nfc(&args);
    assert_eq!(code, 0, "compile {}: {out}{err}", model.display());
}

/// `nfc verify BUILD --inputs SAMPLES EXTRA...`: (exit code, everything it printed).
fn verify(build: &Path, samples: &Path, extra: &[&str]) -> (i32, String) {
    let mut args = vec![
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        samples.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (code, out, err) = common::nfc(&args);
    (code, format!("{out}{err}"))
}

/// [`compile_and_verify`] planned under cost model v2: these cases' shapes and budgets were
/// chosen to make v2's tiler pick the tiles they exercise (step functions that keep partial
/// sums, remainder groups, chains, a deferred transfer, the snapshots' fused pair); v3, the
/// default, tiles them otherwise (the snapshot's depthwise and pointwise layers apart).
fn compile_and_verify_v2(dir: &Path, extra: &[&str]) -> PathBuf {
    let mut args = extra.to_vec();
    args.extend(["--cost-model", "v2"]);
    compile_and_verify(dir, &args)
}

/// Compiles a case at the given budgets and verifies it (layers, sanitizers); returns the build.
fn compile_and_verify(dir: &Path, extra: &[&str]) -> PathBuf {
    let build = dir.join("build");
    let (model, samples) = (dir.join("model.onnx"), dir.join("samples"));
    let mut args = vec!["--calib-method", "minmax"];
    args.extend_from_slice(extra);
    compile(&model, &build, &samples, &args);
    let (code, out) = verify(&build, &samples, &["--layers", "--extra-cflags", SANITIZE]);
    assert_eq!(code, 0, "verify {}: {out}", dir.display());
    assert!(out.contains("all 3 samples bit-exact"), "{out}");
    // the same with the adversarial asynchronous DMA: every transfer completes only when a step
    // waits for it, so a missing wait would give a wrong output
    let (code, out) = verify(
        &build,
        &samples,
        &["--async-check", "--extra-cflags", SANITIZE],
    );
    assert_eq!(code, 0, "verify --async-check {}: {out}", dir.display());
    assert!(out.contains("all 3 samples bit-exact"), "{out}");
    // the executor's GAP8 walk with the 8 cores as threads at once (one fork per layer, core 0
    // issuing transfers while the others compute) and the adversarial DMA, under
    // ThreadSanitizer: a kernel and a transfer touching the same bytes at once fails the run
    let (code, out) = verify(&build, &samples, &["--threads", "--extra-cflags", TSAN]);
    assert_eq!(code, 0, "verify --threads {}: {out}", dir.display());
    assert!(out.contains("all 3 samples bit-exact"), "{out}");
    // the GAP8 forms of the kernels (4-way dot products, clip), with the GAP8 compiler's
    // builtins in portable C, compute the same as the portable forms
    let gap8 = format!(
        "-D_POSIX_C_SOURCE=200112L -DNFC_GAP8 -include {}",
        common::root()
            .join("tests/gap8_stub/gap8_builtins.h")
            .display()
    );
    let (code, out) = verify(&build, &samples, &["--layers", "--extra-cflags", &gap8]);
    assert_eq!(
        code,
        0,
        "verify with the GAP8 kernels {}: {out}",
        dir.display()
    );
    assert!(out.contains("all 3 samples bit-exact"), "{out}");
    // the same on the emulated 32-bit core: its integer widths, alignment and memory map
    if common::rv32_tools() {
        let (code, out) = verify(&build, &samples, &["--layers", "--backend", "rv32"]);
        assert_eq!(code, 0, "verify --backend rv32 {}: {out}", dir.display());
        assert!(out.contains("all 3 samples bit-exact"), "{out}");
    }
    build
}

/// A Gemm node with transB = 1 (PyTorch's Linear): `y = a * b^T + c`.
fn gemm_t(w: &mut ModelWriter, name: &str, inputs: &[&str], y: &str) {
    w.node("Gemm", name, inputs, &[y], &[("transB", Attr::Int(1))]);
}

/// A x2 spatial Resize node (`linear` is half-pixel bilinear, `nearest` the default rounding);
/// the graph needs the initializers `roi` (empty) and `sc` (1, 1, 2, 2).
fn resize_x2(w: &mut ModelWriter, name: &str, x: &str, y: &str, mode: &str) {
    let mut attrs = vec![("mode", Attr::Str(mode.into()))];
    if mode == "linear" {
        attrs.push((
            "coordinate_transformation_mode",
            Attr::Str("half_pixel".into()),
        ));
    }
    w.node("Resize", name, &[x, "roi", "sc"], &[y], &attrs);
}

fn conv(
    w: &mut ModelWriter,
    name: &str,
    x: &str,
    y: &str,
    shape: [usize; 4],
    attrs: &[(&str, Attr)],
) {
    let n = shape.iter().product();
    w.init_f32(
        &format!("{name}_w"),
        &shape,
        &values(n, n).iter().map(|v| v * 0.3).collect::<Vec<_>>(),
    );
    w.init_f32(&format!("{name}_b"), &[shape[0]], &values(shape[0], 7));
    w.node(
        "Conv",
        name,
        &[x, &format!("{name}_w"), &format!("{name}_b")],
        &[y],
        attrs,
    );
}

fn ints(v: &[i64]) -> Attr {
    Attr::Ints(v.to_vec())
}

/// Dense 3x3 convolutions: stride 1 and 2, symmetric and TF-style asymmetric padding, a dilated
/// 3x3, with an L1 so small that rows, output channels and input channels are all split with
/// remainders.
#[test]
fn dense_convolutions_with_remainder_tiles() {
    let mut w = ModelWriter::new("dense", 13, "test");
    w.input("x", &[1, 12, 19, 23]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [20, 12, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    conv(
        &mut w,
        "c2",
        "ar",
        "b",
        [13, 20, 3, 3],
        &[("strides", ints(&[2, 2])), ("pads", ints(&[0, 0, 1, 1]))],
    );
    conv(
        &mut w,
        "c3",
        "b",
        "c",
        [9, 13, 3, 3],
        &[("dilations", ints(&[2, 2])), ("pads", ints(&[2, 2, 2, 2]))],
    );
    w.output("c", &[1, 9, 9, 11]);
    let dir = write_case("dense", &w, &[("x", vec![1, 12, 19, 23])]);
    compile_and_verify(&dir, &["--l1", "3000", "--l2", "6000"]);
}

/// Depthwise (stride 1 and 2) and pointwise convolutions, fused and layer by layer.
#[test]
fn depthwise_and_pointwise_fused_and_not() {
    let mut w = ModelWriter::new("separable", 13, "test");
    w.input("x", &[1, 10, 17, 21]);
    conv(
        &mut w,
        "dw1",
        "x",
        "a",
        [10, 1, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("group", Attr::Int(10))],
    );
    conv(&mut w, "pw1", "a", "b", [14, 10, 1, 1], &[]);
    w.node("Relu", "r", &["b"], &["br"], &[]);
    conv(
        &mut w,
        "dw2",
        "br",
        "c",
        [14, 1, 3, 3],
        &[
            ("strides", ints(&[2, 2])),
            ("pads", ints(&[0, 0, 1, 1])),
            ("group", Attr::Int(14)),
        ],
    );
    conv(&mut w, "pw2", "c", "d", [6, 14, 1, 1], &[]);
    w.output("d", &[1, 6, 8, 10]);
    let dir = write_case("separable", &w, &[("x", vec![1, 10, 17, 21])]);
    compile_and_verify(&dir, &["--l1", "4000", "--l2", "8000"]);
    compile_and_verify(&dir, &["--l1", "4000", "--l2", "8000", "--no-fusion"]);
}

/// Max and average pools (padding, both count_include_pad), global average pool, and the
/// squeeze-excite pattern: a per-channel Sigmoid gate multiplied into the feature map.
#[test]
fn pools_and_channel_gate() {
    let mut w = ModelWriter::new("pools", 13, "test");
    w.input("x", &[1, 6, 15, 17]);
    w.node(
        "MaxPool",
        "mp",
        &["x"],
        &["a"],
        &[
            ("kernel_shape", ints(&[3, 3])),
            ("strides", ints(&[2, 2])),
            ("pads", ints(&[1, 1, 1, 1])),
        ],
    );
    w.node(
        "AveragePool",
        "ap",
        &["a"],
        &["b"],
        &[
            ("kernel_shape", ints(&[3, 3])),
            ("pads", ints(&[1, 1, 1, 1])),
        ],
    );
    w.node(
        "AveragePool",
        "ap2",
        &["b"],
        &["c"],
        &[
            ("kernel_shape", ints(&[2, 2])),
            ("strides", ints(&[2, 2])),
            ("pads", ints(&[0, 0, 1, 1])),
            ("count_include_pad", Attr::Int(1)),
        ],
    );
    w.node(
        "MaxPool",
        "mp2",
        &["c"],
        &["c2"],
        &[("kernel_shape", ints(&[2, 2])), ("strides", ints(&[1, 1]))],
    );
    w.node("GlobalAveragePool", "gap", &["c2"], &["g"], &[]);
    conv(&mut w, "fc", "g", "gf", [6, 6, 1, 1], &[]);
    w.node("Sigmoid", "sig", &["gf"], &["gs"], &[]);
    w.node("Mul", "gate", &["c2", "gs"], &["y"], &[]);
    w.output("y", &[1, 6, 3, 4]);
    let dir = write_case("pools", &w, &[("x", vec![1, 6, 15, 17])]);
    compile_and_verify(&dir, &["--l1", "1500", "--l2", "4000"]);
}

/// Elementwise chains (`plan::chain`): the squeeze-excitation gate then the residual Add that
/// rereads the gated tensor (`x * gate + x`, NanoFlowNet's tail), an Add then a Mul by a constant
/// per-channel vector, a table then a Mul by another tensor. Each head is computed on its tail's
/// tiles (its output never leaves L1), at budgets that put the feature maps in L3; bit-exact,
/// every layer, also in the adversarial DMA mode.
#[test]
fn elementwise_chains() {
    let mut w = ModelWriter::new("chains", 13, "test");
    w.input("x", &[1, 8, 20, 24]);
    conv(&mut w, "c1", "x", "x1", [16, 8, 1, 1], &[]);
    w.node("Relu", "r1", &["x1"], &["r"], &[]);
    w.node("GlobalAveragePool", "gap", &["r"], &["g"], &[]);
    conv(&mut w, "fc", "g", "gf", [16, 16, 1, 1], &[]);
    w.node("Sigmoid", "sig", &["gf"], &["gs"], &[]);
    w.node("Mul", "gate", &["r", "gs"], &["m"], &[]);
    w.node("Add", "residual", &["m", "r"], &["a"], &[]);
    conv(&mut w, "c2", "x", "x2", [16, 8, 1, 1], &[]);
    w.node("Add", "sum", &["a", "x2"], &["s"], &[]);
    w.init_f32("scale", &[1, 16, 1, 1], &values(16, 3));
    w.node("Mul", "scaled", &["s", "scale"], &["y1"], &[]);
    w.node("Tanh", "tanh", &["x2"], &["t"], &[]);
    w.node("Mul", "masked", &["t", "r"], &["y2"], &[]);
    w.output("y1", &[1, 16, 20, 24]);
    w.output("y2", &[1, 16, 20, 24]);
    let dir = write_case("chains", &w, &[("x", vec![1, 8, 20, 24])]);
    let build = compile_and_verify_v2(&dir, &["--l1", "6000", "--l2", "12000"]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(build.join("report.json")).unwrap()).unwrap();
    let layers = report["layers"].as_array().unwrap();
    let by_name = |n: &str| layers.iter().find(|l| l["name"] == n).unwrap();
    let index = |n: &str| layers.iter().position(|l| l["name"] == n).unwrap();
    for (head, tail) in [("gate", "residual"), ("tanh", "masked")] {
        let (h, t) = (by_name(head), by_name(tail));
        assert_eq!(h["fused_with"], index(tail), "{head} is computed in {tail}");
        assert!(h["tile"].is_null(), "{head} has no tiles of its own");
        assert_eq!(t["fused_with"], index(head));
        assert!(!t["tile"].is_null(), "{tail} is tiled");
    }
    // the residual (a tail) is not also the head of a chain with its reader `sum`
    assert!(by_name("sum")["fused_with"] != index("residual"));
    // the gated tensor never leaves L1: no transfer moves `m`
    let schedule: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(build.join("schedule.json")).unwrap())
            .unwrap();
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(build.join("model.nfc.json")).unwrap())
            .unwrap();
    let tensor = |n: &str| {
        model["tensors"]
            .as_array()
            .unwrap()
            .iter()
            .position(|t| t["name"] == n)
            .unwrap()
    };
    let m = tensor("m");
    let touches_m = schedule["steps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["Dma"]["tensor"] == m)
        .count();
    assert_eq!(touches_m, 0, "the chain's intermediate is moved by DMA");
}

/// A Mul of two same-shape `[1, C, 1, 1]` vectors: SiLU on a squeeze-excitation vector,
/// `v * sigmoid(v + 1)` after global pooling. Regression: the planner took the second operand
/// for a per-channel one (H = W = 1) and the emitter for a same-shape one, so the C computed
/// `v * v`; both now read one classification (`ops::binary`).
#[test]
fn mul_of_two_channel_vectors() {
    let mut w = ModelWriter::new("silu_se", 13, "test");
    w.input("x", &[1, 4, 9, 11]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [16, 4, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.node("GlobalAveragePool", "gap", &["ar"], &["g"], &[]);
    conv(&mut w, "fc", "g", "v", [16, 16, 1, 1], &[]);
    w.init_f32("one", &[1], &[1.0]);
    w.node("Add", "shift", &["v", "one"], &["v1"], &[]);
    w.node("Sigmoid", "sig", &["v1"], &["s"], &[]);
    w.node("Mul", "silu", &["v", "s"], &["m"], &[]);
    conv(&mut w, "fc2", "m", "y", [8, 16, 1, 1], &[]);
    w.output("y", &[1, 8, 1, 1]);
    let dir = write_case("silu-se", &w, &[("x", vec![1, 4, 9, 11])]);
    compile_and_verify(&dir, &["--l1", "3000", "--l2", "6000"]);
}

/// Squeeze-excitation with the gate first, as torchvision writes it (`gate * x`), and an Add
/// and a Sub whose broadcast operand comes first. Regression: the planner assumed the second
/// input was the broadcast one and the schedule replay failed; the quantizer now puts the
/// operands in canonical order once (`ops::binary::canonical_order`).
#[test]
fn broadcast_operand_first() {
    let mut w = ModelWriter::new("gate_first", 13, "test");
    w.input("x", &[1, 6, 10, 13]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [8, 6, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.node("GlobalAveragePool", "gap", &["ar"], &["g"], &[]);
    conv(&mut w, "fc", "g", "gf", [8, 8, 1, 1], &[]);
    w.node("Sigmoid", "sig", &["gf"], &["gate"], &[]);
    w.node("Mul", "excite", &["gate", "ar"], &["e"], &[]);
    w.node("Add", "bias", &["gf", "e"], &["b"], &[]);
    w.node("Sub", "diff", &["gf", "b"], &["d"], &[]);
    conv(&mut w, "out", "d", "y", [5, 8, 1, 1], &[]);
    w.output("y", &[1, 5, 10, 13]);
    let dir = write_case("gate-first", &w, &[("x", vec![1, 6, 10, 13])]);
    compile_and_verify(&dir, &["--l1", "3000", "--l2", "8000"]);
    compile_and_verify(&dir, &[]);
}

/// HardSwish (opset 14, MobileNetV3's activation) after a convolution and in a
/// squeeze-excitation gate: a table like every one-input activation, so it is one case in the
/// importer and the float interpreter and nothing else.
#[test]
fn hardswish_block() {
    let mut w = ModelWriter::new("hardswish", 14, "test");
    w.input("x", &[1, 3, 10, 12]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [8, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("HardSwish", "hs1", &["a"], &["ah"], &[]);
    w.node("GlobalAveragePool", "gap", &["ah"], &["g"], &[]);
    conv(&mut w, "fc", "g", "gf", [8, 8, 1, 1], &[]);
    w.node(
        "HardSigmoid",
        "gate",
        &["gf"],
        &["gs"],
        &[("alpha", Attr::Float(1.0 / 6.0))],
    );
    w.node("Mul", "excite", &["gs", "ah"], &["e"], &[]);
    conv(&mut w, "pw", "e", "p", [6, 8, 1, 1], &[]);
    w.node("HardSwish", "hs2", &["p"], &["y"], &[]);
    w.output("y", &[1, 6, 10, 12]);
    let dir = write_case("hardswish", &w, &[("x", vec![1, 3, 10, 12])]);
    let build = compile_and_verify(&dir, &["--l1", "3000", "--l2", "8000"]);
    // the HardSwish read by the pool and the gate, and the gate's product, are one-sided: uint8
    // with a zero point (the last HardSwish is the graph output, zero point 0)
    assert_eq!(zero_points(&build), ["ah", "e"]);
}

/// The tensors of a build that have a zero point.
fn zero_points(build: &Path) -> Vec<String> {
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    q.tensors
        .iter()
        .filter(|t| t.zero_point != 0)
        .map(|t| t.name.clone())
        .collect()
}

/// HardSwish and HardSigmoid as exporters before opset 14 write them: `x * relu6(x + 3) / 6`,
/// `x * HardSigmoid(x)` (torch's opset-13 Hardswish) and `relu6(3 + x) * (1/6)` as a gate on x.
/// Each becomes one table (no Add, Clip, Mul or Div layer is left); bit-exact, every layer.
#[test]
fn hard_activations_written_out() {
    let mut w = ModelWriter::new("hardforms", 13, "test");
    w.input("x", &[1, 3, 8, 8]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [6, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.init_f32("three", &[], &[3.0]);
    w.init_f32("six", &[], &[6.0]);
    w.init_f32("zero", &[], &[0.0]);
    w.init_f32("sixth", &[], &[1.0 / 6.0]);
    w.node("Add", "a3", &["a", "three"], &["a3"], &[]);
    w.node("Clip", "a6", &["a3", "zero", "six"], &["a6"], &[]);
    w.node("Mul", "am", &["a", "a6"], &["am"], &[]);
    w.node("Div", "hs1", &["am", "six"], &["h1"], &[]);
    conv(&mut w, "c2", "h1", "b", [6, 6, 1, 1], &[]);
    w.node(
        "HardSigmoid",
        "bs",
        &["b"],
        &["bs"],
        &[("alpha", Attr::Float(1.0 / 6.0))],
    );
    w.node("Mul", "hs2", &["b", "bs"], &["h2"], &[]);
    w.node("Add", "g3", &["three", "h2"], &["g3"], &[]);
    w.node("Clip", "g6", &["g3", "zero", "six"], &["g6"], &[]);
    w.node("Mul", "gate", &["g6", "sixth"], &["gate"], &[]);
    w.node("Mul", "hs3", &["gate", "h2"], &["y"], &[]);
    w.output("y", &[1, 6, 8, 8]);
    let dir = write_case("hardforms", &w, &[("x", vec![1, 3, 8, 8])]);
    let build = compile_and_verify(&dir, &["--l1", "3000", "--l2", "8000"]);
    let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
    let ops: Vec<&str> = report
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("#  layer"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().nth(2))
        .collect();
    assert_eq!(
        ops,
        ["Conv", "HardSwish", "Conv", "HardSwish", "HardSwish"],
        "{report}"
    );
}

/// GELU as torch.onnx writes it before opset 20 (`x / sqrt 2`, Erf, `+ 1`, `* x`, `* 0.5`), a
/// per-channel PRelu (torch's `nn.PReLU(C)`), a one-slope PRelu (`nn.PReLU()`), Elu, Mish and
/// Softplus: GELU, the one-slope PRelu and the others are one table each, the per-channel PRelu
/// a clamp, two per-channel Muls and an Add; bit-exact, every layer.
#[test]
fn more_activations_and_prelu() {
    let mut w = ModelWriter::new("activations", 18, "test");
    w.input("x", &[1, 3, 8, 8]);
    let same = [("pads", ints(&[1, 1, 1, 1]))];
    conv(&mut w, "c1", "x", "a", [4, 3, 3, 3], &same);
    w.init_f32("sqrt2", &[], &[std::f32::consts::SQRT_2]);
    w.init_f32("one", &[], &[1.0]);
    w.init_f32("half", &[], &[0.5]);
    w.node("Div", "g_div", &["a", "sqrt2"], &["gd"], &[]);
    w.node("Erf", "g_erf", &["gd"], &["ge"], &[]);
    w.node("Add", "g_add", &["ge", "one"], &["ga"], &[]);
    w.node("Mul", "g_mul", &["a", "ga"], &["gm"], &[]);
    w.node("Mul", "gelu", &["gm", "half"], &["g"], &[]);
    conv(&mut w, "c2", "g", "b", [4, 4, 1, 1], &[]);
    w.init_f32("slopes", &[4, 1, 1], &[0.25, -0.1, 0.5, 0.02]);
    w.node("PRelu", "prelu_c", &["b", "slopes"], &["p"], &[]);
    conv(&mut w, "c3", "p", "c", [4, 4, 3, 3], &same);
    w.init_f32("slope", &[1], &[0.2]);
    w.node("PRelu", "prelu_1", &["c", "slope"], &["q"], &[]);
    w.node("Elu", "elu", &["q"], &["e"], &[("alpha", Attr::Float(0.5))]);
    conv(&mut w, "c4", "e", "d", [4, 4, 1, 1], &[]);
    w.node("Mish", "mish", &["d"], &["m"], &[]);
    w.node("Softplus", "softplus", &["m"], &["y"], &[]);
    w.output("y", &[1, 4, 8, 8]);
    let dir = write_case("activations", &w, &[("x", vec![1, 3, 8, 8])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let ops: Vec<String> = q
        .layers
        .iter()
        .map(|l| match &l.op {
            nfc::quant::QOp::Lut { op, .. } => op.clone(),
            other => other.name().to_string(),
        })
        .collect();
    assert_eq!(
        ops,
        [
            "Conv",
            "Gelu",
            "Conv",
            "Clamp",
            "Mul",
            "Mul",
            "Add",
            "Conv",
            "LeakyRelu",
            "Elu",
            "Conv",
            "Mish",
            "Softplus"
        ],
        "{:?}",
        q.layers.iter().map(|l| &l.name).collect::<Vec<_>>()
    );
}

/// CBAM's channel attention (the max and the mean over H and W through one shared MLP, added,
/// a sigmoid gate on the image) and a classifier head on a ReduceMax without keepdims: each
/// ReduceMax is a MaxPool over the whole image (the head's a Reshape after it, then the Gemm a
/// convolution); bit-exact, every layer.
#[test]
fn reduce_max_attention_and_head() {
    let mut w = ModelWriter::new("reducemax", 13, "test");
    w.input("x", &[1, 3, 8, 8]);
    let same = [("pads", ints(&[1, 1, 1, 1]))];
    conv(&mut w, "c1", "x", "a", [8, 3, 3, 3], &same);
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    let hw = [("axes", ints(&[2, 3])), ("keepdims", Attr::Int(1))];
    w.node("ReduceMax", "max", &["ar"], &["mx"], &hw);
    w.node("ReduceMean", "mean", &["ar"], &["mn"], &hw);
    w.init_f32("fc1", &[2, 8, 1, 1], &values(16, 3));
    w.init_f32("fc2", &[8, 2, 1, 1], &values(16, 4));
    for (branch, v) in [("max", "mx"), ("mean", "mn")] {
        w.node(
            "Conv",
            &format!("{branch}_fc1"),
            &[v, "fc1"],
            &[&format!("{branch}_h")],
            &[],
        );
        w.node(
            "Relu",
            &format!("{branch}_relu"),
            &[&format!("{branch}_h")],
            &[&format!("{branch}_hr")],
            &[],
        );
        w.node(
            "Conv",
            &format!("{branch}_fc2"),
            &[&format!("{branch}_hr"), "fc2"],
            &[&format!("{branch}_o")],
            &[],
        );
    }
    w.node("Add", "both", &["max_o", "mean_o"], &["s"], &[]);
    w.node("Sigmoid", "gate", &["s"], &["gs"], &[]);
    w.node("Mul", "attend", &["ar", "gs"], &["y"], &[]);
    w.node(
        "ReduceMax",
        "head_max",
        &["y"],
        &["hm"],
        &[("axes", ints(&[2, 3])), ("keepdims", Attr::Int(0))],
    );
    w.init_f32("head_w", &[4, 8], &values(32, 5));
    w.init_f32("head_b", &[4], &values(4, 6));
    w.node(
        "Gemm",
        "head",
        &["hm", "head_w", "head_b"],
        &["logits"],
        &[("transB", Attr::Int(1))],
    );
    w.output("y", &[1, 8, 8, 8]);
    w.output("logits", &[1, 4]);
    let dir = write_case("reducemax", &w, &[("x", vec![1, 3, 8, 8])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let ops: Vec<&str> = q.layers.iter().map(|l| l.op.name()).collect();
    assert_eq!(
        ops.iter().filter(|&&o| o == "MaxPool").count(),
        2,
        "{ops:?}"
    );
    assert!(!ops.contains(&"Gemm"), "{ops:?}");
}

/// YOLOv5's Focus (`x[..., ::2, ::2]` and its three shifts, concatenated, then a Conv), and a
/// crop of the result's rows and columns (a U-Net skip cropped to its decoder): each Slice is a
/// depthwise convolution with a one-hot window (2x2 at stride 2; 3x3 for the crop); bit-exact,
/// every layer.
#[test]
fn channels_last_export() {
    // tf2onnx's NHWC MobileNetV3 block: nfc takes its input and gives its image output NCHW
    let model = common::net::tf2onnx_block(11, [10, 8, 3], 8, 6);
    let dir = write_model_case("tf2onnx", &model, &[("x", vec![1, 3, 10, 8])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let ops: Vec<&str> = q.layers.iter().map(|l| l.op.name()).collect();
    assert!(!ops.contains(&"Transpose"), "{ops:?}");
    let header = std::fs::read_to_string(build.join("model.h")).unwrap();
    assert!(
        header.contains("input 'x': int8_t[240], shape [1, 3, 10, 8]"),
        "{header}"
    );
    assert!(
        header.contains("output 'y': uint8_t[1280], shape [1, 16, 10, 8]"),
        "{header}"
    );
}

#[test]
fn zero_pads_before_max_pools() {
    // Keras' ZeroPadding2D then MaxPool: after a ReLU (ResNet's and DenseNet's stems) the Pad is
    // the pool's own padding; before values of either sign (NASNet) a depthwise 1x1 Conv
    let mut w = ModelWriter::new("pads", 13, "test");
    w.input("x", &[1, 3, 11, 12]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [6, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.init_i64("pads1", &[8], &[0, 0, 1, 1, 0, 0, 1, 1]);
    w.node("Pad", "pad_relu", &["ar", "pads1"], &["ap"], &[]);
    let pool = [("kernel_shape", ints(&[3, 3])), ("strides", ints(&[2, 2]))];
    w.node("MaxPool", "pool_relu", &["ap"], &["y"], &pool);
    conv(&mut w, "c2", "x", "b", [4, 3, 3, 3], &[]);
    w.init_i64("pads2", &[8], &[0, 0, 0, 0, 0, 0, 1, 1]);
    w.node("Pad", "pad_signed", &["b", "pads2"], &["bp"], &[]);
    w.node("MaxPool", "pool_signed", &["bp"], &["z"], &pool);
    w.output("y", &[1, 6, 6, 6]);
    w.output("z", &[1, 4, 4, 5]);
    let dir = write_case("pads", &w, &[("x", vec![1, 3, 11, 12])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let layers: Vec<(&str, &str)> = q
        .layers
        .iter()
        .map(|l| (l.name.as_str(), l.op.name()))
        .collect();
    assert_eq!(
        layers,
        [
            ("c1", "Conv"),
            ("pool_relu", "MaxPool"),
            ("c2", "Conv"),
            ("pad_signed", "DwConv"),
            ("pool_signed", "MaxPool"),
        ],
    );
}

#[test]
fn focus_slices_and_crop() {
    let mut w = ModelWriter::new("focus", 13, "test");
    w.input("x", &[1, 3, 12, 16]);
    w.init_i64("ends", &[2], &[i64::MAX, i64::MAX]);
    w.init_i64("hw", &[2], &[2, 3]);
    w.init_i64("two", &[2], &[2, 2]);
    let mut parts = Vec::new();
    for (k, (dy, dx)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
        let (start, out) = (format!("start{k}"), format!("s{k}"));
        w.init_i64(&start, &[2], &[dy, dx]);
        w.node(
            "Slice",
            &format!("focus{k}"),
            &["x", &start, "ends", "hw", "two"],
            &[&out],
            &[],
        );
        parts.push(out);
    }
    let parts: Vec<&str> = parts.iter().map(String::as_str).collect();
    w.node(
        "Concat",
        "space_to_depth",
        &parts,
        &["f"],
        &[("axis", Attr::Int(1))],
    );
    conv(
        &mut w,
        "c1",
        "f",
        "a",
        [8, 12, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.init_i64("crop_start", &[2], &[1, 1]);
    w.init_i64("crop_end", &[2], &[-1, 7]);
    w.node(
        "Slice",
        "crop",
        &["ar", "crop_start", "crop_end", "hw"],
        &["y"],
        &[],
    );
    w.output("y", &[1, 8, 4, 6]);
    let dir = write_case("focus", &w, &[("x", vec![1, 3, 12, 16])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let windows: Vec<(String, [usize; 4], [usize; 2])> = q
        .layers
        .iter()
        .filter_map(|l| match &l.op {
            nfc::quant::QOp::Conv {
                weight_shape,
                window,
                group,
                ..
            } if *group > 1 => Some((l.name.clone(), *weight_shape, window.strides)),
            _ => None,
        })
        .collect();
    assert_eq!(windows.len(), 5, "{windows:?}");
    for (name, shape, strides) in &windows {
        let want = if name == "crop" {
            ([8, 1, 3, 3], [1, 1])
        } else {
            ([3, 1, 2, 2], [2, 2])
        };
        assert_eq!((*shape, *strides), want, "{name}");
    }
}

/// A Split along H (two bands of rows, uneven), one along W (equal halves, added back), and a
/// Slice of the channels and H and W at once (a crop of a few channels, every other row): each
/// part is a depthwise convolution with a one-hot window, the channel crop a gather before its
/// window; bit-exact, every layer.
#[test]
fn spatial_splits_and_channel_crops() {
    let mut w = ModelWriter::new("splits", 13, "test");
    w.input("x", &[1, 3, 10, 12]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [6, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.init_i64("bands", &[2], &[4, 6]);
    w.node(
        "Split",
        "rows",
        &["ar", "bands"],
        &["top", "bottom"],
        &[("axis", Attr::Int(2))],
    );
    conv(&mut w, "top_conv", "top", "t", [4, 6, 1, 1], &[]);
    w.node(
        "Split",
        "cols",
        &["bottom"],
        &["left", "right"],
        &[("axis", Attr::Int(3))],
    );
    w.node("Add", "halves", &["left", "right"], &["h"], &[]);
    w.init_i64("crop_start", &[3], &[2, 0, 1]);
    w.init_i64("crop_end", &[3], &[5, i64::MAX, -1]);
    w.init_i64("crop_axes", &[3], &[1, 2, 3]);
    w.init_i64("crop_steps", &[3], &[1, 2, 1]);
    w.node(
        "Slice",
        "crop",
        &["ar", "crop_start", "crop_end", "crop_axes", "crop_steps"],
        &["c"],
        &[],
    );
    w.output("t", &[1, 4, 4, 12]);
    w.output("h", &[1, 6, 6, 6]);
    w.output("c", &[1, 3, 5, 10]);
    let dir = write_case("splits", &w, &[("x", vec![1, 3, 10, 12])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let windows: Vec<(String, [usize; 4], [usize; 2])> = q
        .layers
        .iter()
        .filter_map(|l| match &l.op {
            nfc::quant::QOp::Conv {
                weight_shape,
                window,
                group,
                ..
            } if *group > 1 => Some((l.name.clone(), *weight_shape, window.strides)),
            _ => None,
        })
        .collect();
    // a window of H - (n - 1) rows (W - (n - 1) columns) at stride 1; the crop's rows at step 2
    let mut windows = windows;
    windows.sort();
    let want = [
        ("cols", [6, 1, 1, 7], [1, 1]),
        ("cols:1", [6, 1, 1, 7], [1, 1]),
        ("crop", [3, 1, 2, 3], [2, 1]),
        ("rows", [6, 1, 7, 1], [1, 1]),
        ("rows:1", [6, 1, 5, 1], [1, 1]),
    ];
    let want: Vec<(String, [usize; 4], [usize; 2])> = want
        .into_iter()
        .map(|(n, s, t)| (n.to_string(), s, t))
        .collect();
    assert_eq!(windows, want);
    let gathers: Vec<&str> = q
        .layers
        .iter()
        .filter(|l| l.op.name() == "GatherChannels")
        .map(|l| l.name.as_str())
        .collect();
    assert_eq!(gathers, ["crop_channels"], "{gathers:?}");
}

/// Inception v3's input transform as torch.onnx writes it: each channel of the input taken
/// with `x[:, k]` (a Gather of one index, which drops the axis), unsqueezed, scaled and
/// shifted, concatenated back; and a list of channels (`x[:, [2, 0]]`) of a computed tensor. The
/// Gathers are channel gathers; bit-exact, every layer.
#[test]
fn gathers_of_channels() {
    let mut w = ModelWriter::new("gathers", 13, "test");
    w.input("x", &[1, 3, 8, 8]);
    w.init_i64("axis1", &[1], &[1]);
    let mut parts = Vec::new();
    for k in 0..3 {
        let (idx, g, u, m, a) = (
            format!("k{k}"),
            format!("g{k}"),
            format!("u{k}"),
            format!("m{k}"),
            format!("t{k}"),
        );
        w.init_i64(&idx, &[], &[k as i64]);
        w.node(
            "Gather",
            &format!("channel{k}"),
            &["x", &idx],
            &[&g],
            &[("axis", Attr::Int(1))],
        );
        w.node(
            "Unsqueeze",
            &format!("unsqueeze{k}"),
            &[&g, "axis1"],
            &[&u],
            &[],
        );
        let (scale, shift) = (format!("scale{k}"), format!("shift{k}"));
        w.init_f32(&scale, &[], &[0.45 + 0.01 * k as f32]);
        w.init_f32(&shift, &[], &[-0.03 * k as f32]);
        w.node("Mul", &format!("mul{k}"), &[&u, &scale], &[&m], &[]);
        w.node("Add", &format!("add{k}"), &[&m, &shift], &[&a], &[]);
        parts.push(a);
    }
    let parts: Vec<&str> = parts.iter().map(String::as_str).collect();
    w.node("Concat", "cat", &parts, &["xt"], &[("axis", Attr::Int(1))]);
    conv(
        &mut w,
        "c1",
        "xt",
        "a",
        [6, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.init_i64("pick", &[2], &[2, 0]);
    w.node(
        "Gather",
        "pick_channels",
        &["a", "pick"],
        &["y"],
        &[("axis", Attr::Int(1))],
    );
    w.output("y", &[1, 2, 8, 8]);
    let dir = write_case("gathers", &w, &[("x", vec![1, 3, 8, 8])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let gathers: Vec<&str> = q
        .layers
        .iter()
        .filter(|l| l.op.name() == "GatherChannels")
        .map(|l| l.name.as_str())
        .collect();
    assert_eq!(gathers.len(), 4, "{gathers:?}");
    assert!(!q.layers.iter().any(|l| l.op.name() == "Gather"));
}

/// An EfficientNet MBConv block as torchvision exports it: SiLU written as `x * sigmoid(x)`
/// (in both operand orders) after the expansion, the depthwise and inside the squeeze-excitation,
/// a sigmoid gate (`x * gate`, not SiLU: the operands differ), the projection and the residual
/// Add. Each SiLU becomes one table; bit-exact, every layer.
#[test]
fn silu_mbconv_block() {
    let mut w = ModelWriter::new("mbconv", 13, "test");
    w.input("x", &[1, 4, 10, 10]);
    conv(&mut w, "expand", "x", "e", [12, 4, 1, 1], &[]);
    w.node("Sigmoid", "e_sig", &["e"], &["es"], &[]);
    w.node("Mul", "e_silu", &["e", "es"], &["ea"], &[]);
    conv(
        &mut w,
        "dw",
        "ea",
        "d",
        [12, 1, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("group", Attr::Int(12))],
    );
    w.node("Sigmoid", "d_sig", &["d"], &["ds"], &[]);
    w.node("Mul", "d_silu", &["ds", "d"], &["da"], &[]);
    w.node("GlobalAveragePool", "se_pool", &["da"], &["sp"], &[]);
    conv(&mut w, "se_reduce", "sp", "sr", [3, 12, 1, 1], &[]);
    w.node("Sigmoid", "sr_sig", &["sr"], &["srs"], &[]);
    w.node("Mul", "sr_silu", &["sr", "srs"], &["sra"], &[]);
    conv(&mut w, "se_expand", "sra", "se", [12, 3, 1, 1], &[]);
    w.node("Sigmoid", "se_gate", &["se"], &["gate"], &[]);
    w.node("Mul", "excite", &["da", "gate"], &["ex"], &[]);
    conv(&mut w, "project", "ex", "p", [4, 12, 1, 1], &[]);
    w.node("Add", "residual", &["p", "x"], &["y"], &[]);
    w.output("y", &[1, 4, 10, 10]);
    let dir = write_case("mbconv", &w, &[("x", vec![1, 4, 10, 10])]);
    let build = compile_and_verify(&dir, &["--l1", "4000", "--l2", "12000"]);
    let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
    let silu = report
        .lines()
        .filter(|l| l.split_whitespace().nth(2) == Some("SiLU"))
        .count();
    assert_eq!(silu, 3, "{report}");
    // the SiLU outputs and the gated product have zero points (the padded depthwise reads the
    // first: its border taps read the zero point, bit-exact above)
    let zp = zero_points(&build);
    assert!(zp.len() >= 3 && zp.contains(&"ex".to_string()), "{zp:?}");
    // a build where a layer that cannot read a zero point (the residual Add) would get one is
    // refused when it is loaded
    let path = build.join("model.nfc.json");
    let mut q = nfc::quant::QGraph::load(&path).unwrap();
    let p = q.tensors.iter().position(|t| t.name == "p").unwrap();
    q.tensors[p].zero_point = 3;
    let err = q.validate().unwrap_err();
    assert!(
        err.contains("cannot read tensor 'p' with a zero point"),
        "{err}"
    );
}

/// A ConvTranspose node with weights `[C_in, C_out / group, kH, kW]` and a bias, as
/// `nn.ConvTranspose2d` exports it.
fn conv_t(
    w: &mut ModelWriter,
    name: &str,
    x: &str,
    y: &str,
    shape: [usize; 4],
    group: usize,
    attrs: &[(&str, Attr)],
) {
    let n = shape.iter().product();
    w.init_f32(
        &format!("{name}_w"),
        &shape,
        &values(n, n + 3).iter().map(|v| v * 0.3).collect::<Vec<_>>(),
    );
    let m = shape[1] * group;
    w.init_f32(&format!("{name}_b"), &[m], &values(m, 5));
    let mut attrs = attrs.to_vec();
    attrs.push(("group", Attr::Int(group as i64)));
    w.node(
        "ConvTranspose",
        name,
        &[x, &format!("{name}_w"), &format!("{name}_b")],
        &[y],
        &attrs,
    );
}

/// A U-Net decoder step as torchvision-style code exports it: the bottleneck upsampled by a
/// stride-2 ConvTranspose (kernel 2), concatenated with the skip connection, then a 3x3 conv
/// with ReLU; beside it the other transposed forms decoders use: kernel 3 with pads and
/// output_padding followed by BatchNorm and ReLU (folded and fused into it), and a depthwise
/// kernel-4 upsampling. Budgets small enough that rows and input channels are split into tiles.
/// Bit-exact, every layer, host (sanitizers, asynchronous DMA, GAP8 forms) and rv32.
#[test]
fn unet_decoder_with_transposed_convolutions() {
    let mut w = ModelWriter::new("unet", 13, "test");
    w.input("x", &[1, 3, 16, 16]);
    conv(
        &mut w,
        "enc1",
        "x",
        "e1",
        [8, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "enc1_relu", &["e1"], &["e1r"], &[]);
    conv(
        &mut w,
        "enc2",
        "e1r",
        "e2",
        [32, 8, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("strides", ints(&[2, 2]))],
    );
    w.node("Relu", "enc2_relu", &["e2"], &["e2r"], &[]);
    conv_t(
        &mut w,
        "up",
        "e2r",
        "u",
        [32, 8, 2, 2],
        1,
        &[("strides", ints(&[2, 2]))],
    );
    w.node(
        "Concat",
        "skip",
        &["u", "e1r"],
        &["cat"],
        &[("axis", Attr::Int(1))],
    );
    conv(
        &mut w,
        "dec",
        "cat",
        "d",
        [6, 16, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "dec_relu", &["d"], &["y"], &[]);
    w.output("y", &[1, 6, 16, 16]);
    // kernel 3, stride 2, pads 1, output_padding 1 (PyTorch's "exact x2"), BatchNorm, ReLU
    conv_t(
        &mut w,
        "up3",
        "e2r",
        "v",
        [32, 4, 3, 3],
        1,
        &[
            ("strides", ints(&[2, 2])),
            ("pads", ints(&[1, 1, 1, 1])),
            ("output_padding", ints(&[1, 1])),
        ],
    );
    for (k, (name, base)) in [("s", 1.0), ("bb", 0.1), ("mean", 0.05), ("var", 1.5)]
        .into_iter()
        .enumerate()
    {
        let v: Vec<f32> = values(4, 20 + k)
            .iter()
            .map(|x| base + 0.2 * x.abs())
            .collect();
        w.init_f32(&format!("bn_{name}"), &[4], &v);
    }
    w.node(
        "BatchNormalization",
        "up3_bn",
        &["v", "bn_s", "bn_bb", "bn_mean", "bn_var"],
        &["vb"],
        &[],
    );
    w.node("Relu", "up3_relu", &["vb"], &["y2"], &[]);
    w.output("y2", &[1, 4, 16, 16]);
    // depthwise, kernel 4, stride 2, pads 1 (bilinear-like learned upsampling)
    conv_t(
        &mut w,
        "up_dw",
        "e2r",
        "y3",
        [32, 1, 4, 4],
        32,
        &[("strides", ints(&[2, 2])), ("pads", ints(&[1, 1, 1, 1]))],
    );
    w.output("y3", &[1, 32, 16, 16]);
    let dir = write_case("unet", &w, &[("x", vec![1, 3, 16, 16])]);
    // (cost model v1: the tiles these budgets give under it split rows and input channels)
    let build = compile_and_verify(
        &dir,
        &["--l1", "1600", "--l2", "60000", "--cost-model", "v1"],
    );
    let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
    let transposed = report
        .lines()
        .filter(|l| l.split_whitespace().nth(2) == Some("ConvTranspose"))
        .count();
    assert_eq!(transposed, 3, "{report}");
    // the budgets split the dense transposed layers into row tiles and input-channel tiles, so
    // the kernels' row mapping and partial sums are what is verified
    let schedule: serde_json::Value =
        serde_json::from_slice(&std::fs::read(build.join("schedule.json")).unwrap()).unwrap();
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(build.join("model.nfc.json")).unwrap()).unwrap();
    let layers = model["layers"].as_array().unwrap();
    let index = |n: &str| layers.iter().position(|l| l["name"] == n).unwrap();
    let tiles = |layer: usize| -> Vec<serde_json::Value> {
        schedule["steps"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|s| s.get("Kernel"))
            .filter(|k| k["layer"] == layer)
            .map(|k| k["tile"].clone())
            .collect()
    };
    for n in ["up3", "up"] {
        let t = tiles(index(n));
        assert!(t.iter().any(|t| t["rows"][0] != 0), "{n}: no row tiles");
    }
    for n in ["up3", "up"] {
        assert!(
            tiles(index(n)).iter().any(|t| t["first"] == false),
            "{n}: no input-channel tiles"
        );
    }
}

/// ShuffleNet's channel shuffle as torchvision exports it: Reshape to `[1, 2, C/2, H, W]`,
/// Transpose `[0, 2, 1, 3, 4]`, Reshape back.
fn channel_shuffle(w: &mut ModelWriter, name: &str, x: &str, y: &str, [c, h, wd]: [usize; 3]) {
    let dims = |v: &[usize]| v.iter().map(|&d| d as i64).collect::<Vec<_>>();
    w.init_i64(
        &format!("{name}_groups"),
        &[5],
        &dims(&[1, 2, c / 2, h, wd]),
    );
    w.init_i64(&format!("{name}_back"), &[4], &dims(&[1, c, h, wd]));
    let (r, t) = (format!("{name}_r"), format!("{name}_t"));
    w.node(
        "Reshape",
        &format!("{name}_in"),
        &[x, &format!("{name}_groups")],
        &[&r],
        &[],
    );
    w.node(
        "Transpose",
        &format!("{name}_swap"),
        &[&r],
        &[&t],
        &[("perm", ints(&[0, 2, 1, 3, 4]))],
    );
    w.node(
        "Reshape",
        &format!("{name}_out"),
        &[&t, &format!("{name}_back")],
        &[y],
        &[],
    );
}

/// Two ShuffleNetV2 units as torchvision writes them: a stride-2 unit (both branches read the
/// whole input, concatenated, shuffled) and a stride-1 unit (torch.chunk's Split, the second half
/// through the branch, concatenated with the first, shuffled). The split halves and shuffles are
/// channel gathers; bit-exact at budgets that split their rows and channels into tiles.
#[test]
fn shufflenet_v2_units() {
    let mut w = ModelWriter::new("shufflenet", 13, "test");
    w.input("x", &[1, 8, 16, 16]);
    let dw = |w: &mut ModelWriter, name: &str, x: &str, y: &str, c: usize, s: i64| {
        conv(
            w,
            name,
            x,
            y,
            [c, 1, 3, 3],
            &[
                ("pads", ints(&[1, 1, 1, 1])),
                ("strides", ints(&[s, s])),
                ("group", Attr::Int(c as i64)),
            ],
        )
    };
    // stride-2 unit: 8 -> 16 channels, 16x16 -> 8x8
    dw(&mut w, "b1_dw", "x", "b1d", 8, 2);
    conv(&mut w, "b1_pw", "b1d", "b1p", [8, 8, 1, 1], &[]);
    w.node("Relu", "b1_relu", &["b1p"], &["b1"], &[]);
    conv(&mut w, "b2_pw1", "x", "b2a", [8, 8, 1, 1], &[]);
    w.node("Relu", "b2_relu1", &["b2a"], &["b2ar"], &[]);
    dw(&mut w, "b2_dw", "b2ar", "b2d", 8, 2);
    conv(&mut w, "b2_pw2", "b2d", "b2p", [8, 8, 1, 1], &[]);
    w.node("Relu", "b2_relu2", &["b2p"], &["b2"], &[]);
    w.node(
        "Concat",
        "cat1",
        &["b1", "b2"],
        &["c1"],
        &[("axis", Attr::Int(1))],
    );
    channel_shuffle(&mut w, "shuffle1", "c1", "u1", [16, 8, 8]);
    // stride-1 unit: chunk, branch on the second half, concat, shuffle
    w.node(
        "Split",
        "chunk",
        &["u1"],
        &["h0", "h1"],
        &[("axis", Attr::Int(1))],
    );
    conv(&mut w, "u2_pw1", "h1", "u2a", [8, 8, 1, 1], &[]);
    w.node("Relu", "u2_relu1", &["u2a"], &["u2ar"], &[]);
    dw(&mut w, "u2_dw", "u2ar", "u2d", 8, 1);
    conv(&mut w, "u2_pw2", "u2d", "u2p", [8, 8, 1, 1], &[]);
    w.node("Relu", "u2_relu2", &["u2p"], &["u2"], &[]);
    w.node(
        "Concat",
        "cat2",
        &["h0", "u2"],
        &["c2"],
        &[("axis", Attr::Int(1))],
    );
    channel_shuffle(&mut w, "shuffle2", "c2", "u3", [16, 8, 8]);
    conv(&mut w, "head", "u3", "y", [4, 16, 1, 1], &[]);
    w.output("y", &[1, 4, 8, 8]);
    let dir = write_case("shufflenet", &w, &[("x", vec![1, 8, 16, 16])]);
    for budgets in [&["--l1", "1200", "--l2", "20000"][..], &[]] {
        let build = compile_and_verify(&dir, budgets);
        let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
        let gathers = report
            .lines()
            .filter(|l| l.split_whitespace().nth(2) == Some("GatherChannels"))
            .count();
        // shuffle1 (read by the two halves of the chunk: composed into them), the chunk's two
        // halves, shuffle2
        assert_eq!(gathers, 3, "{report}");
    }
}

/// Classifier heads as PyTorch and TensorFlow export them, each a fully connected layer that
/// nfc compiles as a convolution over the flattened image: global pool -> Flatten -> Gemm ->
/// Relu -> Gemm; ReduceMean without keepdims -> Gemm (weights not transposed); and Flatten of a
/// whole 4x6x6 feature map -> MatMul -> Add (a 6x6 kernel); GlobalMaxPool -> Flatten -> Gemm
/// without bias (a whole-image max pool); Gemm -> PRelu with one slope per unit (a `[1, C]`
/// tensor's per-channel operand is `[1, C]`, MediaPipe's landmark heads). Bit-exact, every layer.
#[test]
fn classifier_heads() {
    let mut w = ModelWriter::new("heads", 13, "test");
    w.input("x", &[1, 3, 12, 12]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [8, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("strides", ints(&[2, 2]))],
    );
    w.node("Relu", "r1", &["a"], &["ar"], &[]);
    w.node("GlobalAveragePool", "gap", &["ar"], &["g"], &[]);
    w.node("Flatten", "flat", &["g"], &["f"], &[]);
    w.init_f32("fc1_w", &[16, 8], &values(128, 5));
    w.init_f32("fc1_b", &[16], &values(16, 6));
    gemm_t(&mut w, "fc1", &["f", "fc1_w", "fc1_b"], "h");
    w.node("Relu", "r2", &["h"], &["hr"], &[]);
    w.init_f32("fc2_w", &[10, 16], &values(160, 8));
    w.init_f32("fc2_b", &[10], &values(10, 9));
    gemm_t(&mut w, "fc2", &["hr", "fc2_w", "fc2_b"], "y1");
    w.output("y1", &[1, 10]);
    w.node(
        "ReduceMean",
        "mean",
        &["ar"],
        &["m"],
        &[("axes", ints(&[2, 3])), ("keepdims", Attr::Int(0))],
    );
    w.init_f32("fc3_w", &[8, 4], &values(32, 10));
    w.node("Gemm", "fc3", &["m", "fc3_w"], &["y2"], &[]);
    w.output("y2", &[1, 4]);
    conv(&mut w, "c2", "ar", "b", [4, 8, 1, 1], &[]);
    w.node("Flatten", "flat2", &["b"], &["bf"], &[]);
    w.init_f32("mm_w", &[144, 5], &values(720, 11));
    w.init_f32("mm_b", &[5], &values(5, 12));
    w.node("MatMul", "mm", &["bf", "mm_w"], &["mmy"], &[]);
    w.node("Add", "mm_bias", &["mmy", "mm_b"], &["y3"], &[]);
    w.output("y3", &[1, 5]);
    w.node("GlobalMaxPool", "gmp", &["ar"], &["gm"], &[]);
    w.node("Flatten", "flat3", &["gm"], &["gmf"], &[]);
    w.init_f32("fc4_w", &[3, 8], &values(24, 13));
    gemm_t(&mut w, "fc4", &["gmf", "fc4_w"], "y4");
    w.output("y4", &[1, 3]);
    w.init_f32("fc5_w", &[6, 16], &values(96, 14));
    w.init_f32("fc5_b", &[6], &values(6, 15));
    gemm_t(&mut w, "fc5", &["hr", "fc5_w", "fc5_b"], "h5");
    w.init_f32("fc5_slope", &[6], &[0.1, 0.25, 0.0, 0.5, 0.05, 0.3]);
    w.node("PRelu", "fc5_prelu", &["h5", "fc5_slope"], &["y5"], &[]);
    w.output("y5", &[1, 6]);
    let dir = write_case("classifier", &w, &[("x", vec![1, 3, 12, 12])]);
    compile_and_verify(&dir, &["--l1", "4000", "--l2", "8000"]);
    compile_and_verify(&dir, &[]);
}

/// A detector's output head: a 1x1 conv to 6 values per position, Reshape to `[1, 6, N]`, and
/// the Transpose to `[1, N, 6]` that ends the graph. nfc gives the output channels first,
/// `[1, 6, N]`, and says so (as for a channels-last export's 4-D output); bit-exact in every
/// verify mode.
#[test]
fn a_detector_heads_final_transpose_gives_the_output_channels_first() {
    let mut w = ModelWriter::new("head", 13, "test");
    w.input("x", &[1, 8, 4, 5]);
    conv(&mut w, "c1", "x", "a", [6, 8, 1, 1], &[]);
    w.init_i64("flat_shape", &[3], &[1, 6, -1]);
    w.node("Reshape", "flat", &["a", "flat_shape"], &["f"], &[]);
    w.node(
        "Transpose",
        "last",
        &["f"],
        &["y"],
        &[("perm", ints(&[0, 2, 1]))],
    );
    w.output("y", &[1, 20, 6]);
    let dir = write_case("detector_head", &w, &[("x", vec![1, 8, 4, 5])]);
    let (_, notes) =
        nfc::load_model_noting_layouts(&dir.join("model.onnx"), &Default::default()).unwrap();
    assert_eq!(
        notes,
        [
            "output 'y' is [1, 6, 20] (channels first), not the model's [1, 20, 6]: nfc takes and gives tensors channels first, 4-D ones NCHW (a channels-last model's Transposes are gone)"
        ]
    );
    compile_and_verify(&dir, &[]);
}

/// A depthwise convolution with a channel multiplier (Keras' `DepthwiseConv2D(depth_multiplier=3)`,
/// strided, with its ReLU6) compiles as a gather that repeats each channel and a depthwise
/// convolution, and the C is bit-exact in every verify mode.
#[test]
fn depthwise_channel_multipliers_compile() {
    let mut w = ModelWriter::new("multiplier", 13, "test");
    w.input("x", &[1, 3, 12, 12]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [4, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(
        &mut w,
        "dm",
        "a",
        "b",
        [12, 1, 3, 3],
        &[
            ("pads", ints(&[1, 1, 1, 1])),
            ("strides", ints(&[2, 2])),
            ("group", Attr::Int(4)),
        ],
    );
    w.init_f32("lo", &[], &[0.0]);
    w.init_f32("hi", &[], &[6.0]);
    w.node("Clip", "relu6", &["b", "lo", "hi"], &["br"], &[]);
    conv(&mut w, "pw", "br", "y", [8, 12, 1, 1], &[]);
    w.output("y", &[1, 8, 6, 6]);
    let dir = write_case("multiplier", &w, &[("x", vec![1, 3, 12, 12])]);
    let build = compile_and_verify(&dir, &[]);
    let plan = std::fs::read_to_string(build.join("report.txt")).unwrap();
    assert!(plan.contains("dm_repeat"), "the gather is a layer: {plan}");
    compile_and_verify(&dir, &["--l1", "2000", "--l2", "6000"]);
}

/// What the back end cannot compile is listed, every node at once, before calibration starts
/// (a depthwise convolution with a channel multiplier by weights that are not constant, a
/// Transpose, a Gemm by weights that are not constant, a final Softmax), and nothing is written.
#[test]
fn unsupported_nodes_are_listed_before_calibrating() {
    let mut w = ModelWriter::new("heads", 13, "test");
    w.input("x", &[1, 4, 6, 6]);
    // weights that are an input: the channel multiplier cannot become a gather and a depthwise
    // convolution
    w.input("mw_in", &[8, 1, 3, 3]);
    w.node(
        "Conv",
        "multiplier",
        &["x", "mw_in"],
        &["a"],
        &[
            ("kernel_shape", ints(&[3, 3])),
            ("pads", ints(&[1, 1, 1, 1])),
            ("group", Attr::Int(4)),
        ],
    );
    w.node(
        "Transpose",
        "swap_hw",
        &["a"],
        &["t"],
        &[("perm", ints(&[0, 1, 3, 2]))],
    );
    w.node("GlobalAveragePool", "gap", &["t"], &["g"], &[]);
    w.node("Flatten", "flat", &["g"], &["f"], &[]);
    w.init_f32("fc_b", &[3], &values(3, 4));
    // a Gemm whose weights are an input, not a constant: no fully connected layer
    w.input("fc_w_in", &[3, 8]);
    gemm_t(&mut w, "fc", &["f", "fc_w_in", "fc_b"], "logits");
    w.node(
        "Softmax",
        "probs",
        &["logits"],
        &["y"],
        &[("axis", Attr::Int(1))],
    );
    w.output("y", &[1, 3]);
    let dir = write_case(
        "heads",
        &w,
        &[
            ("x", vec![1, 4, 6, 6]),
            ("mw_in", vec![8, 1, 3, 3]),
            ("fc_w_in", vec![3, 8]),
        ],
    );
    let build = dir.join("build");
    let (code, out, err) = common::nfc(&[
        "compile",
        dir.join("model.onnx").to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        dir.join("samples").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains("4 node(s) cannot be compiled") && err.contains("before calibrating"),
        "{err}"
    );
    for what in [
        "node 'multiplier' (Conv): needs constant 4-D weights",
        "node 'swap_hw' (Transpose): nfc cannot quantize Transpose yet",
        "(Gemm): nfc cannot quantize Gemm yet",
        "node 'probs' (Softmax): nfc leaves Softmax to the application",
    ] {
        assert!(err.contains(what), "{what}: {err}");
    }
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(
        !build.exists(),
        "a failed compile wrote {}",
        build.display()
    );
}

/// A weight image larger than the L3 budget is an error that names L3, the bytes the weights
/// need and the flag that fixes it (not advice to grow L2).
#[test]
fn weights_larger_than_l3_name_l3_and_the_bytes() {
    let mut w = ModelWriter::new("big", 13, "test");
    w.input("x", &[1, 16, 8, 8]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [64, 16, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(
        &mut w,
        "c2",
        "a",
        "y",
        [16, 64, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.output("y", &[1, 16, 8, 8]);
    let dir = write_case("big", &w, &[("x", vec![1, 16, 8, 8])]);
    let build = dir.join("build");
    let (code, out, err) = common::nfc(&[
        "compile",
        dir.join("model.onnx").to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        dir.join("samples").to_str().unwrap(),
        "--l3",
        "10000",
    ]);
    assert_eq!(code, 2, "{out}{err}");
    // 2 x 9216 weights + 80 channels x 9 bytes of per-channel constants, at least
    let needed: usize = err
        .split("--l3 ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no --l3 figure: {err}"));
    assert!(
        err.contains("L3 = 10000 B cannot hold the weight image") && needed >= 2 * 9216 + 80 * 9,
        "{err}"
    );
    assert!(!err.contains("--l2"), "{err}");
    let (code, out, err) = common::nfc(&[
        "compile",
        dir.join("model.onnx").to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        dir.join("samples").to_str().unwrap(),
        "--l3",
        &needed.to_string(),
    ]);
    assert_eq!(code, 0, "the figure the error gives is enough: {out}{err}");
}

/// Tensors that more than one concat reads: DenseNet's pattern (the first features in every
/// later concat, also at L2 = 20,000 B, where the concats' pieces come from L3), a concat of one tensor
/// twice, and a reshape's output in two concats in both orders. Regression: the planner put a
/// tensor in the buffer of the first concat that reads it while the schedule replay judged it
/// by the first aliasing layer, so `nfc compile` stopped with an internal error on DenseNet;
/// such a concat is now read piece by piece (`ops::alias::split_concats`), one decision the
/// buffers, offsets, homes and the replay all follow (`ops::alias::groups`).
#[test]
fn tensors_shared_between_concats() {
    let mut w = ModelWriter::new("shared_concats", 13, "test");
    w.input("x", &[1, 3, 16, 16]);
    let same = [
        ("kernel_shape", ints(&[3, 3])),
        ("pads", ints(&[1, 1, 1, 1])),
    ];
    let one = [("kernel_shape", ints(&[1, 1]))];
    conv(&mut w, "c0", "x", "x0", [8, 3, 3, 3], &same);
    conv(&mut w, "c1", "x0", "f1", [8, 8, 3, 3], &same);
    w.node(
        "Concat",
        "cat1",
        &["x0", "f1"],
        &["k1"],
        &[("axis", Attr::Int(1))],
    );
    conv(&mut w, "c2", "k1", "f2", [8, 16, 3, 3], &same);
    w.node(
        "Concat",
        "cat2",
        &["x0", "f1", "f2"],
        &["k2"],
        &[("axis", Attr::Int(1))],
    );
    conv(&mut w, "c3", "k2", "f3", [8, 24, 1, 1], &one);
    w.node(
        "Concat",
        "twice",
        &["f3", "f3"],
        &["k3"],
        &[("axis", Attr::Int(1))],
    );
    conv(&mut w, "c4", "k3", "y1", [4, 16, 1, 1], &one);
    w.node("GlobalAveragePool", "gap", &["x"], &["g"], &[]);
    conv(&mut w, "cb", "g", "b", [8, 3, 1, 1], &one);
    conv(
        &mut w,
        "ca",
        "x",
        "a",
        [4, 3, 3, 3],
        &[
            ("kernel_shape", ints(&[3, 3])),
            ("strides", ints(&[4, 4])),
            ("pads", ints(&[1, 1, 1, 1])),
        ],
    );
    w.init_i64("flat", &[4], &[1, 64, 1, 1]);
    w.node("Reshape", "ra", &["a", "flat"], &["r"], &[]);
    w.node(
        "Concat",
        "br",
        &["b", "r"],
        &["k4"],
        &[("axis", Attr::Int(1))],
    );
    w.node(
        "Concat",
        "rb",
        &["r", "b"],
        &["k5"],
        &[("axis", Attr::Int(1))],
    );
    w.node("Add", "both", &["k4", "k5"], &["s"], &[]);
    conv(&mut w, "c5", "s", "y2", [5, 72, 1, 1], &one);
    w.output("y1", &[1, 4, 16, 16]);
    w.output("y2", &[1, 5, 1, 1]);
    let dir = write_case("shared-concats", &w, &[("x", vec![1, 3, 16, 16])]);
    compile_and_verify(&dir, &[]);
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    std::fs::copy(dir.join("model.onnx"), small.join("model.onnx")).unwrap();
    copy_dir(&dir.join("samples"), &small.join("samples"));
    let build = compile_and_verify(&small, &["--l2", "20000"]);
    // the homes column (input, output; 3 = L3) of the layer that reads the first concat
    let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
    let row = report
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some("c2"))
        .unwrap_or_else(|| panic!("no row for c2:\n{report}"));
    let fields: Vec<&str> = row.split_whitespace().collect();
    assert!(
        fields[fields.len() - 2].contains('3'),
        "c2 does not touch L3: {row}"
    );
}

/// Graph outputs that would have to hold tensors placed elsewhere: one concatenates the graph
/// input (the caller's buffer) with a convolution of it, one concatenates a tensor twice, one
/// takes a tensor another graph output's concat also takes, and one reshapes a concat of the
/// graph input (read piece by piece). The quantizer gives each a copy of what it cannot alias;
/// all are bit-exact in every form `compile_and_verify` runs, and the copies are in the build.
#[test]
fn graph_outputs_get_copies_of_tensors_placed_elsewhere() {
    let mut w = ModelWriter::new("output_copies", 13, "test");
    w.input("x", &[1, 2, 8, 8]);
    let same = [
        ("kernel_shape", ints(&[3, 3])),
        ("pads", ints(&[1, 1, 1, 1])),
    ];
    let cat = [("axis", Attr::Int(1))];
    conv(&mut w, "c0", "x", "a", [3, 2, 3, 3], &same);
    conv(&mut w, "c1", "a", "b", [2, 3, 3, 3], &same);
    w.node("Concat", "with_input", &["x", "b"], &["y_in"], &cat);
    w.node("Concat", "twice", &["a", "a"], &["y_twice"], &cat);
    w.node("Concat", "shared1", &["b", "a"], &["y_s1"], &cat);
    w.node("Concat", "shared2", &["a", "b"], &["y_s2"], &cat);
    w.node("Concat", "inner", &["x", "a"], &["k"], &cat);
    w.init_i64("flat", &[2], &[1, 320]);
    w.node("Reshape", "flat_k", &["k", "flat"], &["y_flat"], &[]);
    w.output("y_in", &[1, 4, 8, 8]);
    w.output("y_twice", &[1, 6, 8, 8]);
    w.output("y_s1", &[1, 5, 8, 8]);
    w.output("y_s2", &[1, 5, 8, 8]);
    w.output("y_flat", &[1, 320]);
    let dir = write_case("output-copies", &w, &[("x", vec![1, 2, 8, 8])]);
    let build = compile_and_verify(&dir, &[]);
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let copies: Vec<String> = q
        .layers
        .iter()
        .filter(|l| l.name.contains("_copy"))
        .map(|l| format!("{} <- {}", l.name, q.tensors[l.inputs[0]].name))
        .collect();
    // the input (for the output and for the reshaped concat), one of the two a's, and the
    // tensors the second output concat shares with the first
    assert!(copies.contains(&"x_copy <- x".to_string()), "{copies:?}");
    assert!(copies.iter().any(|c| c.ends_with("<- a")), "{copies:?}");
    assert!(copies.iter().any(|c| c.ends_with("<- b")), "{copies:?}");
    assert!(nfc::ops::alias::first_misplaced(&q).is_none());
}

/// Copies the sample folders of a case.
fn copy_dir(from: &Path, to: &Path) {
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            std::fs::create_dir_all(&dest).unwrap();
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

/// Bilinear (half-pixel) and nearest x2 resizes (of int8 codes, and bilinear of uint8 ones
/// after a Relu), a same-shape Add of two branches, a Sub, a standalone Relu, a Tanh table,
/// and a Concat of the two graph inputs (as NanoFlowNet does). The three resizes take the GAP8
/// turns (rows of 22 outputs: 5 turns and two columns of taps where a row starts at a word
/// boundary, every other row; the rest all taps).
#[test]
fn resize_add_concat_and_tables() {
    let mut w = ModelWriter::new("mixed", 13, "test");
    w.input("f0", &[1, 1, 9, 11]);
    w.input("f1", &[1, 1, 9, 11]);
    w.init_f32("roi", &[0], &[]);
    w.init_f32("sc", &[4], &[1.0, 1.0, 2.0, 2.0]);
    w.node(
        "Concat",
        "cat",
        &["f0", "f1"],
        &["x"],
        &[("axis", Attr::Int(1))],
    );
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [5, 2, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    resize_x2(&mut w, "up", "a", "u", "linear");
    resize_x2(&mut w, "upn", "a", "un", "nearest");
    // a convolution with its Relu fused: uint8 codes
    conv(
        &mut w,
        "c2",
        "x",
        "ac",
        [5, 2, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    w.node("Relu", "ra", &["ac"], &["ar"], &[]);
    resize_x2(&mut w, "upr", "ar", "ur", "linear");
    w.node("Add", "add", &["u", "un"], &["s"], &[]);
    w.node("Sub", "sub", &["s", "u"], &["d"], &[]);
    w.node("Relu", "relu", &["d"], &["dc"], &[]);
    w.node("Tanh", "tanh", &["dc"], &["t"], &[]);
    w.node(
        "Concat",
        "cat2",
        &["t", "u"],
        &["y"],
        &[("axis", Attr::Int(1))],
    );
    w.output("y", &[1, 10, 18, 22]);
    // an output of its own (in the Concat it would share the signed branches' int8 codes)
    w.output("ur", &[1, 5, 18, 22]);
    let dir = write_case(
        "mixed",
        &w,
        &[("f0", vec![1, 1, 9, 11]), ("f1", vec![1, 1, 9, 11])],
    );
    let build = compile_and_verify(&dir, &["--l1", "2500", "--l2", "5000"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert_eq!(c.matches("turns of four outputs").count(), 3, "{c}");
    assert!(c.contains("nfc_dotp4_i8(r0") && c.contains("nfc_dotp4_u8(r0"));
}

/// Integer upscales in the other coordinate modes, whose columns the kernels blend from a
/// periodic pattern (asymmetric bilinear x2: from column 0; nearest x3) and whose edges take
/// the taps: chained, tiled small, bit-exact with the interpreter.
#[test]
fn periodic_resizes_of_other_modes() {
    let mut w = ModelWriter::new("upscales", 13, "test");
    w.input("x", &[1, 2, 5, 7]);
    w.init_f32("roi", &[0], &[]);
    w.init_f32("sc2", &[4], &[1.0, 1.0, 2.0, 2.0]);
    w.init_f32("sc3", &[4], &[1.0, 1.0, 3.0, 3.0]);
    let asymmetric = Attr::Str("asymmetric".into());
    w.node(
        "Resize",
        "up2",
        &["x", "roi", "sc2"],
        &["a"],
        &[
            ("mode", Attr::Str("linear".into())),
            ("coordinate_transformation_mode", asymmetric.clone()),
        ],
    );
    w.node(
        "Resize",
        "up3",
        &["a", "roi", "sc3"],
        &["y"],
        &[
            ("mode", Attr::Str("nearest".into())),
            ("coordinate_transformation_mode", asymmetric),
            ("nearest_mode", Attr::Str("floor".into())),
        ],
    );
    w.output("y", &[1, 2, 30, 42]);
    let dir = write_case("upscales", &w, &[("x", vec![1, 2, 5, 7])]);
    let build = compile_and_verify(&dir, &["--l1", "3000", "--l2", "12000"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert_eq!(
        c.matches("each input column j's two rows blended once")
            .count(),
        2,
        "both resizes take the periodic form"
    );
    // asymmetric x2 has GAP8 turns (three: a row of 14); nearest x3 not
    assert_eq!(c.matches("turns of four outputs").count(), 1);
}

/// Pointwise convolutions whose tile shapes take the shared GAP8 8x2 step functions, with
/// everything around them, bit-exact in the GAP8 form (`compile_and_verify`): at L1 = 5000 B
/// tiles of 10 and 13 output channels (8 in the step over packed input, the rest in the
/// 4-channel and single-channel steps) over an odd width (7: each segment's last pixel in the
/// 4-channel step); at 600 B the input channels split into partial sums, and tiles of several
/// shapes (remainders; of 4 channels, which no step function runs). The step functions run at
/// least 95% of the MACs in groups of 8 channels, each called by its shape, in the finishing
/// form (requantizing in the step) at 5000 B; `pointwise_steps_carry_partial_sums_through_many_tiles`
/// has the forms for partial sums. (Cost model v2 prices the cores' split of a 1x1 tile and what
/// it repeats, and the packing buffers take L1 (16 bytes per input channel): at 4000 B it splits
/// the first layer's input channels; at 5000 B both layers keep all theirs and have
/// remainders.)
#[test]
fn pointwise_eight_by_two_with_remainders() {
    let mut w = ModelWriter::new("pw8x2", 13, "test");
    w.input("x", &[1, 48, 3, 7]);
    conv(&mut w, "pw1", "x", "t", [20, 48, 1, 1], &[]);
    w.node("Relu", "relu", &["t"], &["u"], &[]);
    conv(&mut w, "pw2", "u", "y", [13, 20, 1, 1], &[]);
    w.output("y", &[1, 13, 3, 7]);
    let dir = write_case("pw8x2", &w, &[("x", vec![1, 48, 3, 7])]);
    for l1 in ["600", "5000"] {
        let build = compile_and_verify_v2(&dir, &["--l1", l1, "--l2", "20000"]);
        let c = std::fs::read_to_string(build.join("model.c")).unwrap();
        // at 600 B every tile has 4 channels: no step function
        assert_eq!(
            c.contains("static NFC_STEP_FUNCTION void nfc_dot8x2_"),
            l1 == "5000",
            "a layer has the 8x2 step function (L1 {l1})"
        );
        let tiles = kernel_tiles(&build);
        let channels = |t: &nfc::plan::schedule::KernelTile| t.channels.1 - t.channels.0;
        // the tiles whose shape (input channels, plane) has a step function in the C, by MACs
        let (mut stepped, mut all) = (0, 0);
        for t in &tiles {
            let (nk, rows) = (t.in_channels.1 - t.in_channels.0, t.in_rows.1 - t.in_rows.0);
            // the MACs a step function can run: the tile's groups of 8 channels
            let macs = channels(t) / 8 * 8 * nk * (t.rows.1 - t.rows.0) * 7;
            all += macs;
            // the step function of the tile's form (`emit::steps::step_name`) and the lookup
            // that picks it: a single-pass tile finishes its outputs, a split's tiles but the
            // last keep their partial sums, its last finishes after them
            // (a function that reads no input channel in place serves every plane)
            let shape = if nk % 4 == 0 {
                format!("_{nk}_")
            } else {
                format!("_{nk}x{}_", rows * 7)
            };
            let (form, when) = match (t.first, t.last) {
                (true, true) => ("_to_", ""),
                (_, false) => ("_keep", " && !last"),
                (false, true) => ("_after_partial", " && last"),
            };
            let function = c.lines().find_map(|l| {
                let name = l
                    .strip_prefix("static NFC_STEP_FUNCTION void ")?
                    .split('(')
                    .next()?;
                (name.contains(&shape) && name.contains(form)).then_some(name)
            });
            if let Some(function) = function {
                stepped += macs;
                assert!(
                    c.contains(&format!(
                        "nk == {nk}u && plane == {}u{when} ? {function} :",
                        rows * 7
                    )),
                    "the kernels look up the step function {function} (L1 {l1})"
                );
            }
        }
        assert!(
            100 * stepped >= 95 * all && (l1 == "600" || all > 0),
            "step functions run {stepped} of {all} MACs (L1 {l1})"
        );
        // with partial sums (L1 600) the split's tiles keep them and its last tiles finish
        // after them; without, every tile finishes its outputs
        let steps: Vec<&str> = c
            .lines()
            .filter(|l| l.starts_with("static NFC_STEP_FUNCTION void nfc_dot8x2_"))
            .collect();
        let has = |form: &str| steps.iter().any(|l| l.contains(form));
        assert!(
            l1 == "600" || has("_to_") && !has("_keep(") && !has("_sums("),
            "L1 {l1}: the step functions' forms: {steps:?}"
        );
        if l1 == "600" {
            assert!(
                tiles.iter().any(|t| !(t.first && t.last)),
                "L1 600 splits the input channels into partial sums"
            );
        } else {
            assert!(
                tiles.iter().any(|t| channels(t) > 8) && tiles.iter().all(|t| channels(t) < 16),
                "L1 5000 gives tiles of 8 channels and a remainder"
            );
        }
    }
}

/// A 1x1 convolution over 96 input channels at L1 = 1500 B: tiles of 8 output channels whose
/// input channels split 8 ways, so the GAP8 step functions keep partial sums on the first
/// tile, add to them on the middle ones and finish after them on the last, bit-exact.
#[test]
fn pointwise_steps_carry_partial_sums_through_many_tiles() {
    let mut w = ModelWriter::new("pwsplit", 13, "test");
    w.input("x", &[1, 96, 4, 16]);
    conv(&mut w, "pw", "x", "t", [16, 96, 1, 1], &[]);
    w.node("Relu", "relu", &["t"], &["y"], &[]);
    w.output("y", &[1, 16, 4, 16]);
    let dir = write_case("pwsplit", &w, &[("x", vec![1, 96, 4, 16])]);
    let build = compile_and_verify_v2(&dir, &["--l1", "1500", "--l2", "40000"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert!(
        c.contains("_keep(const uint8_t *pk") && c.contains("_after_partial(const uint8_t *pk"),
        "the keeping and the finishing-after-partial-sums step functions"
    );
    assert!(
        kernel_tiles(&build)
            .iter()
            .any(|t| !t.first && !t.last && t.channels.1 - t.channels.0 >= 8),
        "a middle tile of 8 channels or more"
    );
}

/// The tiles of a build's kernel steps, in schedule order.
fn kernel_tiles(build: &Path) -> Vec<nfc::plan::schedule::KernelTile> {
    let schedule: nfc::plan::schedule::Schedule =
        serde_json::from_slice(&std::fs::read(build.join("schedule.json")).unwrap()).unwrap();
    schedule
        .steps
        .into_iter()
        .filter_map(|st| match st {
            nfc::plan::schedule::Step::Kernel { tile, .. } => Some(tile),
            _ => None,
        })
        .collect()
}

/// A convolution whose weights nearly cancel, so its requantization shift is 32 or less. With
/// weights 1 and -0.99 (an output range a hundredth of the input's, a shift of about 31) the
/// sums shifted left by `ops::conv::pre_shift` cannot overflow: the kernel shifts them and takes
/// the high-word requantization. With 1 and -0.9999 (a shift of about 24) they could: it takes
/// the 64-bit form. Both bit-exact in every verify mode.
#[test]
fn requantization_with_a_small_shift() {
    for (tag, cancel, pre_shifted) in [("gain", -0.99f32, true), ("gain2", -0.9999, false)] {
        let mut w = ModelWriter::new(tag, 13, "test");
        w.input("x", &[1, 1, 6, 8]);
        w.node(
            "Concat",
            "twice",
            &["x", "x"],
            &["xx"],
            &[("axis", Attr::Int(1))],
        );
        w.init_f32("k_w", &[1, 2, 1, 1], &[1.0, cancel]);
        w.init_f32("k_b", &[1], &[0.0]);
        w.node("Conv", "k", &["xx", "k_w", "k_b"], &["y"], &[]);
        w.output("y", &[1, 1, 6, 8]);
        let dir = write_case(tag, &w, &[("x", vec![1, 1, 6, 8])]);
        let build = compile_and_verify(&dir, &[]);
        let c = std::fs::read_to_string(build.join("model.c")).unwrap();
        if pre_shifted {
            assert!(
                c.contains("nfc_requant_high(nfc_wrap((acc + bias) << "),
                "{tag}: the sums should be shifted into the high-word requantization"
            );
        } else {
            assert!(
                c.contains("nfc_requant(nfc_wrap") && !c.contains("nfc_requant_high(nfc_wrap"),
                "{tag}: the convolution should need the general requantization"
            );
        }
    }
}

/// int16 tensors (mixed precision) through convolutions, a pool, a resize and an add, a 1x1
/// convolution over int16 codes through its step function; and a 1x1 convolution from int8 to
/// int16 codes.
#[test]
fn int16_tensors() {
    let mut w = ModelWriter::new("wide", 13, "test");
    w.input("x", &[1, 4, 12, 14]);
    w.init_f32("roi", &[0], &[]);
    w.init_f32("sc", &[4], &[1.0, 1.0, 2.0, 2.0]);
    conv(
        &mut w,
        "c1",
        "x",
        "a",
        [8, 4, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(
        &mut w,
        "dw",
        "a",
        "b",
        [8, 1, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("group", Attr::Int(8))],
    );
    conv(&mut w, "pw", "b", "c", [8, 8, 1, 1], &[]);
    w.node(
        "MaxPool",
        "mp",
        &["c"],
        &["p"],
        &[("kernel_shape", ints(&[2, 2])), ("strides", ints(&[2, 2]))],
    );
    resize_x2(&mut w, "up", "p", "u", "linear");
    w.node("Add", "add", &["u", "a"], &["y"], &[]);
    w.output("y", &[1, 8, 12, 14]);
    let dir = write_case("wide", &w, &[("x", vec![1, 4, 12, 14])]);
    let build = compile_and_verify(
        &dir,
        &["--l1", "3000", "--l2", "8000", "--int16", "a,b,c,p,u"],
    );
    // 16-bit codes into the 1x1 convolution: its step function splits them into their bytes,
    // its pack function lays out both
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert!(
        c.contains("static NFC_STEP_FUNCTION void nfc_dot8x2_i16_")
            && c.contains("static NFC_STEP_FUNCTION void nfc_pack2_16_"),
        "the 1x1 convolution over int16 codes has a step function"
    );
    // 8-bit codes into the 1x1 convolution, 16-bit out of it: it takes a GAP8 step function
    // (this 16-bit output's requantization has shifts below 33: the finishing form after the
    // pre-shift where it is exact, else the sums form)
    let build = compile_and_verify(&dir, &["--l1", "3000", "--l2", "8000", "--int16", "c,p,u"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert!(
        c.contains("static NFC_STEP_FUNCTION void nfc_dot8x2_i8_"),
        "the 1x1 convolution from int8 to int16 has a step function"
    );
}

/// 1x1 convolutions over int16 codes of 6 and of 3 input channels (a multiple of 4 and the
/// rest, and the rest alone, which the step functions read in place) take 16-bit step
/// functions, and the GAP8 form stays bit-exact (`compile_and_verify` runs it).
#[test]
fn int16_pointwise_step_functions_read_the_rest_in_place() {
    let mut w = ModelWriter::new("wide_pw", 13, "test");
    w.input("x", &[1, 3, 6, 10]);
    conv(
        &mut w,
        "c6",
        "x",
        "a",
        [6, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(&mut w, "pw6", "a", "b", [16, 6, 1, 1], &[]);
    conv(
        &mut w,
        "c3",
        "x",
        "d",
        [3, 3, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(&mut w, "pw3", "d", "e", [16, 3, 1, 1], &[]);
    w.node("Add", "add", &["b", "e"], &["y"], &[]);
    w.output("y", &[1, 16, 6, 10]);
    let dir = write_case("wide_pw", &w, &[("x", vec![1, 3, 6, 10])]);
    let build = compile_and_verify(&dir, &["--int16", "a,d"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    for nk in [6, 3] {
        assert!(
            c.contains(&format!(
                "static NFC_STEP_FUNCTION void nfc_dot8x2_i16_{nk}x"
            )),
            "the 1x1 convolution over {nk} int16 channels has a step function"
        );
    }
}

/// A 1x1 convolution over int16 codes of 64 input channels in an L1 that splits them: its tiles
/// take the 16-bit step functions that keep partial sums and that finish after them, and the
/// GAP8 form stays bit-exact (`compile_and_verify` runs it).
#[test]
fn int16_pointwise_steps_keep_partial_sums_across_an_input_split() {
    let mut w = ModelWriter::new("wide_split", 13, "test");
    w.input("x", &[1, 8, 6, 10]);
    conv(
        &mut w,
        "c",
        "x",
        "a",
        [64, 8, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1]))],
    );
    conv(&mut w, "pw", "a", "y", [16, 64, 1, 1], &[]);
    w.output("y", &[1, 16, 6, 10]);
    let dir = write_case("wide_split", &w, &[("x", vec![1, 8, 6, 10])]);
    let build = compile_and_verify(&dir, &["--l1", "1500", "--l2", "8000", "--int16", "a"]);
    let c = std::fs::read_to_string(build.join("model.c")).unwrap();
    assert!(
        c.contains("static NFC_STEP_FUNCTION void nfc_dot8x2_i16_")
            && c.contains("_keep(")
            && c.contains("_after_partial("),
        "the split 1x1 over int16 codes keeps and then finishes its partial sums in step functions"
    );
}

/// A small separable block, used for the snapshots, the guard test and the mutation test.
fn small_block() -> (ModelWriter, Vec<(&'static str, Vec<usize>)>) {
    let mut w = ModelWriter::new("small", 13, "test");
    w.input("x", &[1, 3, 6, 8]);
    conv(
        &mut w,
        "dw",
        "x",
        "a",
        [3, 1, 3, 3],
        &[("pads", ints(&[1, 1, 1, 1])), ("group", Attr::Int(3))],
    );
    conv(&mut w, "pw", "a", "b", [4, 3, 1, 1], &[]);
    w.node("Relu", "r", &["b"], &["br"], &[]);
    w.node(
        "MaxPool",
        "mp",
        &["br"],
        &["y"],
        &[("kernel_shape", ints(&[2, 2])), ("strides", ints(&[2, 2]))],
    );
    w.output("y", &[1, 4, 3, 4]);
    (w, vec![("x", vec![1, 3, 6, 8])])
}

/// A generated file with the (temporary) model path replaced, for a stable snapshot.
fn generated(build: &Path, file: &str, dir: &Path) -> String {
    std::fs::read_to_string(build.join(file))
        .unwrap()
        .replace(dir.to_str().unwrap(), "CASE")
}

/// The generated C of two small graphs, reviewed like code (`cargo insta review`).
#[test]
fn generated_c_snapshots() {
    let (w, inputs) = small_block();
    let dir = write_case("snap-small", &w, &inputs);
    let build = compile_and_verify_v2(&dir, &["--l1", "600", "--l2", "2000", "--name", "small"]);
    insta::assert_snapshot!("small_c", generated(&build, "small.c", &dir));
    insta::assert_snapshot!("small_h", generated(&build, "small.h", &dir));

    let mut w = ModelWriter::new("gate", 13, "test");
    w.input("x", &[1, 2, 4, 4]);
    w.init_f32("roi", &[0], &[]);
    w.init_f32("sc", &[4], &[1.0, 1.0, 2.0, 2.0]);
    w.node("GlobalAveragePool", "gap", &["x"], &["g"], &[]);
    w.node("Sigmoid", "sig", &["g"], &["gs"], &[]);
    w.node("Mul", "gate", &["x", "gs"], &["m"], &[]);
    resize_x2(&mut w, "up", "m", "u", "linear");
    w.node("Add", "add", &["u", "u"], &["y"], &[]);
    w.output("y", &[1, 2, 8, 8]);
    let dir = write_case("snap-gate", &w, &[("x", vec![1, 2, 4, 4])]);
    let build = compile_and_verify_v2(&dir, &["--name", "gate"]);
    insta::assert_snapshot!("gate_c", generated(&build, "gate.c", &dir));
}

/// A runtime whose L1 is smaller than the plan's (a plan/runtime mismatch) fails loudly, naming
/// L1, instead of writing past its buffer.
#[test]
fn shrunken_l1_is_caught() {
    let (w, inputs) = small_block();
    let dir = write_case("guard", &w, &inputs);
    let build = compile_and_verify(&dir, &["--l1", "600", "--l2", "2000"]);
    let h = std::fs::read_to_string(build.join("model.h")).unwrap();
    let used: usize = h
        .lines()
        .find_map(|l| l.strip_prefix("#define MODEL_L1_BYTES "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let flags = format!("{SANITIZE} -DNFC_HOST_L1_BYTES={}", used / 2);
    nfc::cli::verify_make(&build, "host", "cc", &flags).unwrap();
    let out = std::process::Command::new(build.join("host/run"))
        .arg(dir.join("samples/s0"))
        .arg(dir.join("out.npy"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains("L1") && err.contains("the plan and the runtime disagree"),
        "{err}"
    );
}

/// A one-character change to the rounding of the generated kernels is caught by verify, which
/// names the first layer that differs.
#[test]
fn a_wrong_kernel_is_caught() {
    let (w, inputs) = small_block();
    let dir = write_case("mutant", &w, &inputs);
    let build = compile_and_verify(&dir, &["--l1", "600", "--l2", "2000"]);
    // the SQNR verify prints for a sample is that of the C's output, not the interpreter's
    let sqnr_of = |out: &str, sample: &str| -> Option<String> {
        let line = out.lines().find(|l| l.starts_with(sample))?;
        let at = line.find("SQNR ")?;
        Some(line[at..].split(" dB").next()?.to_string())
    };
    let (_, exact) = verify(&build, &dir.join("samples"), &[]);
    let k = build.join("runtime/nfc_kernels.h");
    let src = std::fs::read_to_string(&k).unwrap();
    // the rounding term of the requantization the int8 kernels use (shift > 32), one bit off
    let mutated = src.replace("(1u << (shift - 33))", "(1u << (shift - 32))");
    assert_ne!(src, mutated);
    std::fs::write(&k, mutated).unwrap();
    let (code, out) = verify(&build, &dir.join("samples"), &["--layers"]);
    assert_ne!(code, 0, "{out}");
    assert!(
        out.contains("DIFFERS") && out.contains("first differing layer"),
        "{out}"
    );
    let s0 = out.lines().find(|l| l.starts_with("s0")).unwrap_or("");
    if s0.contains("output 'y' differs") {
        assert_ne!(sqnr_of(&out, "s0"), sqnr_of(&exact, "s0"), "{exact}\n{out}");
    }
}

/// The step table is checked once, when the network is constructed: a corrupted step (a kernel
/// naming a layer the network does not have, a wait for a later transfer, a cluster-DMA transfer
/// from L2 to L2, a transfer past its space) stops the program before the first inference with a
/// message naming the step.
#[test]
fn a_corrupted_step_table_is_caught_at_construct() {
    let (w, inputs) = small_block();
    let dir = write_case("corrupt", &w, &inputs);
    let build = compile_and_verify(&dir, &["--l1", "600", "--l2", "2000"]);
    let c = build.join("model.c");
    let src = std::fs::read_to_string(&c).unwrap();
    let kernel = src
        .lines()
        .find(|l| l.contains(".kind = NFC_STEP_KERNEL"))
        .unwrap()
        .to_string();
    let layer = kernel
        .split(".layer = ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap();
    let dma = src
        .lines()
        .find(|l| l.contains(".kind = NFC_STEP_DMA") && l.contains(".dst_space = 0"))
        .unwrap()
        .to_string();
    let chunks = dma
        .split(".chunks = ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap();
    for (what, from, to, message) in [
        (
            "layer",
            kernel.clone(),
            kernel.replacen(&format!(".layer = {layer},"), ".layer = 60000,", 1),
            "a step names a layer the network does not have",
        ),
        (
            "wait",
            kernel.clone(),
            kernel.replacen(".wait = {", ".wait = {100000 + ", 1),
            "a step waits for a transfer that is not before it",
        ),
        (
            "engine",
            dma.clone(),
            dma.replacen(".dst_space = 0,", ".dst_space = 1,", 1),
            "a cluster-DMA transfer without L1 on exactly one side",
        ),
        (
            "range",
            dma.clone(),
            dma.replacen(&format!(".chunks = {chunks},"), ".chunks = 4000000000u,", 1),
            "the plan and the runtime disagree",
        ),
    ] {
        assert_ne!(from, to, "{what}");
        std::fs::write(&c, src.replacen(&from, &to, 1)).unwrap();
        nfc::cli::verify_make(&build, "host", "cc", SANITIZE).unwrap();
        let out = std::process::Command::new(build.join("host/run"))
            .arg(dir.join("samples/s0"))
            .arg(dir.join("out.npy"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{what}: {err}");
        assert!(
            err.contains(message) && err.contains("step "),
            "{what}: {err}"
        );
    }
}

/// One wait dropped from the generated step table (the first kernel's wait for its input) goes
/// unnoticed by the synchronous host program, and is caught by `verify --async-check`.
#[test]
fn a_missing_wait_is_caught_by_the_async_check() {
    let (w, inputs) = small_block();
    let dir = write_case("nowait", &w, &inputs);
    let build = compile_and_verify(&dir, &["--l1", "600", "--l2", "2000"]);
    let c = build.join("model.c");
    let src = std::fs::read_to_string(&c).unwrap();
    let line = src
        .lines()
        .find(|l| l.contains("NFC_STEP_KERNEL") && !l.contains(".wait = {0, 0}"))
        .expect("a kernel that waits");
    let at = line.find(".wait = {").unwrap();
    let end = at + line[at..].find('}').unwrap() + 1;
    let dropped = format!("{}.wait = {{0, 0}}{}", &line[..at], &line[end..]);
    std::fs::write(&c, src.replacen(line, &dropped, 1)).unwrap();
    let (code, out) = verify(&build, &dir.join("samples"), &[]);
    assert_eq!(
        code, 0,
        "the synchronous copies hide the missing wait: {out}"
    );
    let (code, out) = verify(&build, &dir.join("samples"), &["--async-check"]);
    assert_ne!(code, 0, "{out}");
    assert!(out.contains("DIFFERS"), "{out}");
}

/// A team walk that releases the cores into a kernel without core 0 waiting for the transfers
/// the kernel reads goes unnoticed by the host program whose cores run one after another, and
/// is caught by `verify --threads`: the adversarial DMA's poison in the output (and, when its
/// history holds both, ThreadSanitizer's report of the copy and the kernel's reads). A step table that defers a transfer its kernel waits for is refused
/// when the network is constructed.
#[test]
fn a_kernel_released_too_early_is_caught() {
    let (w, inputs) = small_block();
    let dir = write_case("early", &w, &inputs);
    let build = compile_and_verify_v2(&dir, &["--l1", "600", "--l2", "2000"]);
    let samples = dir.join("samples");
    let exec = build.join("runtime/nfc_exec.c");
    let good = std::fs::read_to_string(&exec).unwrap();
    let rule =
        "            if (master)\n                wait_tokens(s);\n            nfc_barrier();\n";
    assert!(
        good.contains(rule),
        "the team walk's release moved: update this test"
    );
    let early = "            nfc_barrier();\n";
    std::fs::write(&exec, good.replace(rule, early)).unwrap();
    let (code, out) = verify(&build, &samples, &["--async-check"]);
    assert_eq!(
        code, 0,
        "the cores one after another never run the team walk: {out}"
    );
    // the kernel reads its input before core 0 waits for it: the adversarial DMA has poisoned
    // it (a wrong output whatever the threads' timing), and ThreadSanitizer reports the copy
    // and the reads unordered when its history still holds both
    let (code, out) = verify(&build, &samples, &["--threads", "--extra-cflags", TSAN]);
    assert_ne!(code, 0, "{out}");
    assert!(
        out.contains("ThreadSanitizer: data race") || out.contains("DIFFERS"),
        "{out}"
    );
    std::fs::write(&exec, good).unwrap();

    // a kernel's input load, which it waits for, marked deferred
    let c = build.join("model.c");
    let src = std::fs::read_to_string(&c).unwrap();
    let lines: Vec<&str> = src.lines().collect();
    let k = (1..lines.len())
        .find(|&i| {
            lines[i].contains("NFC_STEP_KERNEL")
                && lines[i - 1].contains("NFC_STEP_DMA, .deferred = 0,")
        })
        .expect("a kernel after a transfer it waits for");
    let corrupt = lines[k - 1].replace(".deferred = 0,", ".deferred = 1,");
    std::fs::write(&c, src.replacen(lines[k - 1], &corrupt, 1)).unwrap();
    let (code, out) = verify(&build, &samples, &[]);
    assert_ne!(code, 0, "{out}");
    assert!(
        out.contains("a kernel defers a transfer it waits for"),
        "{out}"
    );
}

/// The GAP8 backend and the generated sources compile against the GAP SDK stub (tests/gap8_stub,
/// split as the SDK is) with the host gcc, and cross-compile for a 32-bit RISC-V core (GAP8's
/// integer widths and alignment), a missing include an error.
#[test]
fn gap8_sources_compile_for_rv32() {
    let (w, inputs) = small_block();
    let dir = write_case("gap8", &w, &inputs);
    let build = compile_and_verify(&dir, &["--l1", "600", "--l2", "2000"]);
    // the application mounts the read-only filesystem on the opened HyperFlash, as every GAP SDK
    // example does (a null flash device would fail the mount on the board), and the Makefile
    // puts the weight image in it
    let main = std::fs::read_to_string(build.join("gap8_main.c")).unwrap();
    assert!(
        main.contains("pi_flash_open(&flash)") && main.contains("fs_conf.fs.flash = &flash;"),
        "{main}"
    );
    let mk = std::fs::read_to_string(build.join("gap8.mk")).unwrap();
    // the image by its absolute path, the SDK's own build directory, libm for round()
    assert!(
        mk.contains("READFS_FILES = $(abspath model_L3_Flash_Const.dat)")
            && !mk.contains("BUILDDIR =")
            && mk.contains("APP_LDFLAGS += -lm"),
        "{mk}"
    );
    // the application checks the chip against the embedded sample's checksum
    assert!(
        main.contains("#include \"model_selftest.h\"")
            && main.contains("sum != MODEL_SELFTEST_CHECKSUM")
            && main.contains("nfc_gap8_print_layer_cycles();"),
        "{main}"
    );
    assert!(mk.contains("runtime/nfc_control.c"), "{mk}");
    // the report names the stacks the task sets
    let report = std::fs::read_to_string(build.join("report.txt")).unwrap();
    assert!(
        report.contains("cluster stacks  2,048 B on core 0 and 1,536 B on each other core"),
        "{report}"
    );
    selftest_matches_the_host_build(&build, "model", false);
    gap8_board_sources_compile(&build, "model", &dir.join("out.o"));
    // a BSP header left out is an error, not an implicit declaration: nfc_gap8.c without
    // bsp/ram.h or bsp/fs.h does not compile
    let runtime = build.join("runtime/gap8/nfc_gap8.c");
    let source = std::fs::read_to_string(&runtime).unwrap();
    for header in ["#include \"bsp/ram.h\"", "#include \"bsp/fs.h\""] {
        assert!(source.contains(header), "{header}");
        let cut = build.join(format!("runtime/gap8/without_{}.c", header.len()));
        std::fs::write(&cut, source.replace(header, "")).unwrap();
        let (ok, stderr) = compile_against_the_pmsis_stub(
            ("gcc", &[]),
            &build,
            cut.strip_prefix(&build).unwrap().to_str().unwrap(),
            &dir.join("out.o"),
        );
        assert!(!ok, "nfc_gap8.c compiled without {header}");
        assert!(
            stderr.contains("pi_cl_ram_req_t")
                || stderr.contains("pi_fs_file_t")
                || stderr.contains("implicit declaration"),
            "{stderr}"
        );
    }
    // a cluster task that cannot start (its stacks do not fit L1) is an error exit, after a
    // construct that loaded the image through the filesystem and HyperRAM
    let (code, out) = run_board_app_whose_launch_fails(&build, "model");
    assert_eq!(code, 3, "{out}");
    assert!(
        out.contains(
            "nfc runtime: the cluster task did not start (stacks of 2048 + 7 x 1536 bytes"
        ) && out.contains("model: the inference did not run"),
        "{out}"
    );
    // the image on the filesystem must be the plan's: shorter or longer stops the construct
    let image = build.join("model_L3_Flash_Const.dat");
    let bytes = std::fs::read(&image).unwrap();
    for (changed, says) in [
        (bytes[..bytes.len() - 1].to_vec(), "ends after"),
        (
            [&bytes[..], &[0u8]].concat(),
            "is longer than the plan's image",
        ),
    ] {
        std::fs::write(&image, &changed).unwrap();
        let (code, out) = run_board_app_whose_launch_fails(&build, "model");
        assert_eq!(code, 2, "{out}");
        assert!(out.contains(says), "{out}");
    }
    std::fs::write(&image, &bytes).unwrap();
}

/// The board application of `build` (network `name`), linked on the host against
/// tests/gap8_stub/launch_fails.c (an SDK whose cluster cannot start a task): its exit code and
/// what it printed, run in `build` (the filesystem's directory).
fn run_board_app_whose_launch_fails(build: &Path, name: &str) -> (i32, String) {
    let stub = common::root().join("tests/gap8_stub");
    let app = build.join("launch_fails");
    let link = std::process::Command::new("gcc")
        .args([
            "-std=gnu99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-O1",
            "-DNFC_GAP8",
            "-DNFC_TEAM",
        ])
        .args(gap8_mk_defines(build))
        .args(SANITIZE.split_whitespace())
        .arg("-include")
        .arg(stub.join("gap8_builtins.h"))
        .arg("-I")
        .arg(&stub)
        .arg("-I")
        .arg(build)
        .arg("-o")
        .arg(&app)
        .args([
            format!("{name}.c"),
            "gap8_main.c".into(),
            "runtime/nfc_exec.c".into(),
            "runtime/nfc_control.c".into(),
            "runtime/gap8/nfc_gap8.c".into(),
        ])
        .arg(stub.join("launch_fails.c"))
        .arg("-lm")
        .current_dir(build)
        .output()
        .unwrap();
    assert!(
        link.status.success(),
        "{}",
        String::from_utf8_lossy(&link.stderr)
    );
    let run = std::process::Command::new(&app)
        .current_dir(build)
        .output()
        .unwrap();
    (
        run.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&run.stdout).to_string() + &String::from_utf8_lossy(&run.stderr),
    )
}

/// Every GAP8 application source of `build` (network `name`) compiles, warnings and implicit
/// declarations as errors, against the split SDK stub with the host gcc and with Debian's
/// RISC-V cross compiler for a 32-bit core (required under CI).
fn gap8_board_sources_compile(build: &Path, name: &str, out: &Path) {
    let network = format!("{name}.c");
    let sources = [
        network.as_str(),
        "gap8_main.c",
        "runtime/nfc_exec.c",
        "runtime/nfc_control.c",
        "runtime/gap8/nfc_gap8.c",
    ];
    for (cc, arch) in gap8_compilers() {
        for src in sources {
            let (ok, stderr) = compile_against_the_pmsis_stub((cc, &arch), build, src, out);
            assert!(ok, "{cc} {src}:\n{stderr}");
        }
    }
}

/// The compilers the GAP8 sources are checked with: the host gcc and, where installed (always
/// under CI), Debian's RISC-V cross compiler with a 32-bit core's flags.
fn gap8_compilers() -> Vec<(&'static str, Vec<&'static str>)> {
    let mut v = vec![("gcc", vec![])];
    if cross_compiler() {
        v.push((
            "riscv64-unknown-elf-gcc",
            vec!["-march=rv32imc", "-mabi=ilp32", "--specs=picolibc.specs"],
        ));
    }
    v
}

/// Whether Debian's RISC-V cross compiler is installed (a test failure under CI if not).
fn cross_compiler() -> bool {
    let have = std::process::Command::new("riscv64-unknown-elf-gcc")
        .arg("--version")
        .output()
        .is_ok();
    if !have {
        assert!(
            std::env::var_os("CI").is_none(),
            "riscv64-unknown-elf-gcc is missing (.ci/run installs it)"
        );
        eprintln!("notice: riscv64-unknown-elf-gcc not installed; skipping the cross compile");
    }
    have
}

/// The `-D` flags `gap8.mk` adds for the runtime (the cluster stacks).
fn gap8_mk_defines(build: &Path) -> Vec<String> {
    let mk = std::fs::read_to_string(build.join("gap8.mk")).unwrap();
    mk.lines()
        .filter(|l| l.starts_with("APP_CFLAGS"))
        .flat_map(|l| l.split_whitespace())
        .filter(|w| w.starts_with("-DNFC_GAP8_"))
        .map(String::from)
        .collect()
}

/// Compiles `src` of `build` (`-c`, warnings and implicit declarations as errors, `NFC_GAP8`,
/// gap8.mk's defines) against the split SDK stub with compiler `cc` and its architecture flags,
/// the GAP8 compiler's builtins force-included as the GAP toolchain has them built in; whether
/// it compiled, and the compiler's messages.
fn compile_against_the_pmsis_stub(
    (cc, arch): (&str, &[&str]),
    build: &Path,
    src: &str,
    out: &Path,
) -> (bool, String) {
    compile_gap8_source((cc, arch), build, src, out, &[])
}

/// As `compile_against_the_pmsis_stub`, with `extra` flags.
fn compile_gap8_source(
    (cc, arch): (&str, &[&str]),
    build: &Path,
    src: &str,
    out: &Path,
    extra: &[&str],
) -> (bool, String) {
    let stub = common::root().join("tests/gap8_stub");
    let result = std::process::Command::new(cc)
        .args(arch)
        .args([
            "-std=gnu99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-Werror=implicit-function-declaration",
            "-O3",
            "-c",
            "-DNFC_GAP8",
            "-DNFC_TEAM",
        ])
        .args(gap8_mk_defines(build))
        .args(extra)
        .arg("-include")
        .arg(stub.join("gap8_builtins.h"))
        .arg("-I")
        .arg(&stub)
        .arg("-I")
        .arg(build)
        .arg(build.join(src))
        .arg("-o")
        .arg(out)
        .current_dir(build)
        .output()
        .unwrap();
    (
        result.status.success(),
        String::from_utf8_lossy(&result.stderr).to_string(),
    )
}

/// The cluster stacks the task sets (gap8.mk's `NFC_GAP8_STACK`, `NFC_GAP8_SLAVE_STACK`) cover
/// the deepest call chain of `build`'s GAP8 form, from Debian's cross gcc at -O3 with
/// `-fcallgraph-info=su` (each function's frame and its calls), plus a quarter and 128 B for the
/// OS's fork and interrupt frames. Core 0 runs `cluster_entry` (the executor) into the SDK's
/// team fork, which runs a layer's walk or a layer; the other cores run the walk or a layer.
/// Indirect calls are resolved by what they can reach: the walk calls the network's layers
/// through their table, a layer its step and pack functions (the network's `nfc_*` functions
/// other than layers); an indirect call anywhere else fails the test, as the rule would not
/// cover it. Returns the two chains' bytes.
fn assert_cluster_stacks_cover_the_deepest_call_chain(build: &Path, name: &str) -> (u64, u64) {
    use std::collections::{BTreeMap, BTreeSet};
    let out = build.join("stack-usage");
    std::fs::create_dir_all(&out).unwrap();
    let cc = (
        "riscv64-unknown-elf-gcc",
        &["-march=rv32imc", "-mabi=ilp32", "--specs=picolibc.specs"][..],
    );
    let network = format!("{name}.c");
    let mut frames: BTreeMap<String, u64> = BTreeMap::new();
    let mut calls: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut in_network = BTreeSet::new();
    for src in [
        network.as_str(),
        "runtime/nfc_exec.c",
        "runtime/nfc_control.c",
        "runtime/gap8/nfc_gap8.c",
    ] {
        let stem = Path::new(src).file_stem().unwrap().to_str().unwrap();
        let object = out.join(format!("{stem}.o"));
        let (ok, stderr) = compile_gap8_source(cc, build, src, &object, &["-fcallgraph-info=su"]);
        assert!(ok, "{src}: {stderr}");
        let graph = std::fs::read_to_string(out.join(format!("{stem}.ci"))).unwrap();
        // a node's title is `file:function` for static functions, its label gives the frame
        let function = |title: &str| title.rsplit(':').next().unwrap().to_string();
        let quoted = |line: &str, key: &str| -> Option<String> {
            let at = line.find(key)? + key.len();
            Some(line[at..].split('"').next()?.to_string())
        };
        for line in graph.lines() {
            if line.starts_with("node:") {
                let f = function(&quoted(line, "title: \"").unwrap());
                let label = quoted(line, "label: \"").unwrap();
                if let Some(bytes) = label
                    .split("\\n")
                    .find_map(|p| p.strip_suffix(" (static)").or(p.strip_suffix(" (dynamic)")))
                {
                    assert!(
                        !label.contains("(dynamic)"),
                        "{f}: a dynamic frame: {label}"
                    );
                    let b: u64 = bytes.trim_end_matches(" bytes").parse().unwrap();
                    frames.insert(f.clone(), b);
                    if src == network {
                        in_network.insert(f);
                    }
                }
            } else if line.starts_with("edge:") {
                let from = function(&quoted(line, "sourcename: \"").unwrap());
                let to = function(&quoted(line, "targetname: \"").unwrap());
                calls.entry(from).or_default().insert(to);
            }
        }
    }
    let layers: BTreeSet<String> = in_network
        .iter()
        .filter(|f| f.starts_with("nfc_layer_"))
        .cloned()
        .collect();
    let kernels: BTreeSet<String> = in_network
        .iter()
        .filter(|f| f.starts_with("nfc_") && !layers.contains(*f))
        .cloned()
        .collect();
    assert!(!layers.is_empty() && !kernels.is_empty(), "{in_network:?}");
    // what the SDK's team fork runs: the walk or a layer
    let mut forked = layers.clone();
    forked.insert("team_walk".to_string());
    calls
        .entry("pi_cl_team_fork".into())
        .or_default()
        .extend(forked);
    fn deepest(
        f: &str,
        frames: &BTreeMap<String, u64>,
        calls: &BTreeMap<String, BTreeSet<String>>,
        (layers, kernels): (&BTreeSet<String>, &BTreeSet<String>),
        path: &mut Vec<String>,
    ) -> u64 {
        assert!(!path.iter().any(|p| p == f), "recursion: {path:?} -> {f}");
        path.push(f.to_string());
        let mut most = 0;
        for c in calls.get(f).into_iter().flatten() {
            let targets: Vec<&String> = if c == "__indirect_call" {
                if layers.contains(f) {
                    kernels.iter().collect()
                } else if f == "team_walk" || f == "run_kernel" {
                    layers.iter().collect()
                } else {
                    panic!("an indirect call in {f} ({path:?}): the rule does not cover it")
                }
            } else {
                vec![c]
            };
            for t in targets {
                most = most.max(deepest(t, frames, calls, (layers, kernels), path));
            }
        }
        path.pop();
        frames.get(f).copied().unwrap_or(0) + most
    }
    let master = deepest(
        "cluster_entry",
        &frames,
        &calls,
        (&layers, &kernels),
        &mut Vec::new(),
    );
    let other = deepest(
        "team_walk",
        &frames,
        &calls,
        (&layers, &kernels),
        &mut Vec::new(),
    )
    .max(
        layers
            .iter()
            .map(|l| deepest(l, &frames, &calls, (&layers, &kernels), &mut Vec::new()))
            .max()
            .unwrap(),
    );
    let set = |flag: &str| -> u64 {
        gap8_mk_defines(build)
            .iter()
            .find_map(|d| d.strip_prefix(flag))
            .unwrap_or_else(|| panic!("gap8.mk gives no {flag}"))
            .parse()
            .unwrap()
    };
    let need = |chain: u64| chain + chain / 4 + 128;
    assert!(
        set("-DNFC_GAP8_STACK=") >= need(master),
        "core 0's stack does not cover its deepest chain of {master} B with the margin"
    );
    assert!(
        set("-DNFC_GAP8_SLAVE_STACK=") >= need(other),
        "the other cores' stack does not cover their deepest chain of {other} B with the margin"
    );
    // the chains are real: they go through a layer into a kernel
    assert!(master > other && other > 256, "{master} {other}");
    (master, other)
}

/// The self-test's host twin (`make gap8-bare-twin`: the self-test application and the kernels'
/// GAP8 form with the instructions in portable C, on the host backend, under the sanitizers)
/// prints PASS with the checksum the self-test header holds, and the GAP8 bare-metal ELF of the
/// same sources links for the GAP8 memory map with the Xpulp instructions in its kernels.
fn selftest_matches_the_host_build(build: &Path, name: &str, elementwise: bool) {
    let header = std::fs::read_to_string(build.join(format!("{name}_selftest.h"))).unwrap();
    let define = format!("#define {}_SELFTEST_CHECKSUM ", name.to_ascii_uppercase());
    let checksum = header
        .lines()
        .find_map(|l| l.strip_prefix(define.as_str()))
        .expect("the checksum in the self-test header")
        .trim_end_matches('u')
        .to_string();
    let (code, out) = common::gap8_bare_twin(build, SANITIZE);
    assert_eq!(code, 0, "the twin's checksum is not the self-test's: {out}");
    assert!(
        out.contains(&format!("PASS: output checksum {checksum} is nfc's")),
        "{out}"
    );
    common::assert_gap8_bare_elf(build, elementwise);
}

/// `make gap8-bare` links the GAP8 bare-metal self-test for NanoFlowNet-s and the shared
/// NanoFlowNet at the deployment budgets, and its host twin prints the self-test's checksum
/// (under the sanitizers for NanoFlowNet-s); every source of the board application compiles
/// against the split SDK stub, and the cluster stacks cover the deepest call chains.
#[test]
fn gap8_bare_builds_for_both_nanoflownets() {
    let root = common::root();
    let norm = ["--input-norm", "128,128"];
    let build = common::temp_dir("nfs-bare");
    compile(
        &root.join("examples/nanoflownet-s.onnx"),
        &build,
        &root.join("examples/frames"),
        &norm,
    );
    selftest_matches_the_host_build(&build, "nanoflownet_s", true);
    gap8_board_sources_compile(&build, "nanoflownet_s", &build.join("out.o"));
    if cross_compiler() {
        let (master, other) =
            assert_cluster_stacks_cover_the_deepest_call_chain(&build, "nanoflownet_s");
        eprintln!(
            "NanoFlowNet-s: deepest cluster call chains {master} B (core 0), {other} B (others)"
        );
    }
    let Some(shared) = common::shared() else {
        return;
    };
    let build = common::temp_dir("nfn-bare");
    compile(
        &shared.join("models/nanoflownet.onnx"),
        &build,
        &shared.join("data/pairs"),
        &norm,
    );
    selftest_matches_the_host_build(&build, "nanoflownet", true);
    gap8_board_sources_compile(&build, "nanoflownet", &build.join("out.o"));
    if cross_compiler() {
        let (master, other) =
            assert_cluster_stacks_cover_the_deepest_call_chain(&build, "nanoflownet");
        eprintln!(
            "NanoFlowNet: deepest cluster call chains {master} B (core 0), {other} B (others)"
        );
    }
}

/// NanoFlowNet-s from the builder at the deployment budgets: bit-exact, every layer, sanitizers.
#[test]
fn nanoflownet_s_is_bit_exact() {
    let root = common::root();
    let build = common::temp_dir("nfs-build");
    let model = root.join("examples/nanoflownet-s.onnx");
    let frames = root.join("examples/frames");
    let norm = ["--input-norm", "128,128"];
    compile(&model, &build, &frames, &norm);
    let (code, out) = verify(&build, &frames, &["--layers", "--extra-cflags", SANITIZE]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("all 1 samples bit-exact"), "{out}");
    let (code, out) = verify(
        &build,
        &frames,
        &["--async-check", "--extra-cflags", SANITIZE],
    );
    assert_eq!(code, 0, "--async-check: {out}");
    assert!(out.contains("all 1 samples bit-exact"), "{out}");
    // deterministic: a second compile gives a byte-identical build directory
    let again = common::temp_dir("nfs-build-again");
    compile(&model, &again, &frames, &norm);
    let files = |d: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut v = Vec::new();
        let mut stack = vec![d.to_path_buf()];
        while let Some(p) = stack.pop() {
            for e in std::fs::read_dir(&p).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    if !p.ends_with("host") {
                        stack.push(p);
                    }
                } else {
                    v.push((
                        p.strip_prefix(d).unwrap().to_path_buf(),
                        std::fs::read(&p).unwrap(),
                    ));
                }
            }
        }
        v.sort();
        v
    };
    // the demo turns two frames into a flow picture
    let demo = common::temp_dir("nfs-demo");
    let make = std::process::Command::new("make")
        .arg("-s")
        .arg("-B")
        .arg("-C")
        .arg(root.join("examples/flow_demo"))
        .arg(format!("BUILD={}", build.display()))
        .arg("NET=nanoflownet_s")
        .arg(format!("OUT={}", demo.join("flow_demo").display()))
        .arg(format!("EXTRA_CFLAGS={SANITIZE}"))
        .output()
        .unwrap();
    assert!(
        make.status.success(),
        "{}{}",
        String::from_utf8_lossy(&make.stdout),
        String::from_utf8_lossy(&make.stderr)
    );
    for f in ["frame0.pgm", "frame1.pgm"] {
        std::fs::copy(frames.join(f), demo.join(f)).unwrap();
    }
    let run = std::process::Command::new(demo.join("flow_demo"))
        .arg(&build)
        .arg(&demo)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(demo.join("flow.png")).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!((info.width, info.height), (160, 112));
    assert!(pixels.iter().any(|&p| p != pixels[0]), "a uniform picture");
    // over a sequence (a third frame: the second shifted 3 pixels right), the balance error of
    // every pair and the yaw-rate command are the integer interpreter's flow's
    let image = std::fs::read(frames.join("frame1.pgm")).unwrap();
    let header = image.len() - 160 * 112;
    let mut shifted = image.clone();
    for y in 0..112 {
        for x in 0..160 {
            shifted[header + y * 160 + x] = image[header + y * 160 + x.saturating_sub(3)];
        }
    }
    std::fs::write(demo.join("frame2.pgm"), shifted).unwrap();
    let run = std::process::Command::new(demo.join("flow_demo"))
        .arg(&build)
        .arg(&demo)
        .arg("0.25")
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&run.stdout).to_string();
    assert!(
        run.status.success(),
        "{printed}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let frame = |n: usize| {
        nfc::io::read_input(&demo.join(format!("frame{n}.pgm")), &[1, 1, 112, 160], norm).unwrap()
    };
    let scale = q.tensors[q.outputs[0]].scale;
    let balance = |a: usize, b: usize| {
        let flow = nfc::quant::interp::run(&q, &[frame(a), frame(b)])
            .unwrap()
            .remove(0);
        let (h, w) = (28, 40);
        let mut e = 0.0;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (flow[y * w + x] as f64, flow[h * w + y * w + x] as f64);
                e += (u * u + v * v).sqrt() * if x < w / 2 { 1.0 } else { -1.0 };
            }
        }
        e * scale
    };
    // the GAP8 application of a flow network prints the balance error too, and compiles
    let main = std::fs::read_to_string(build.join("gap8_main.c")).unwrap();
    assert!(main.contains("nfc_balance_error(flow"), "{main}");
    compile_against_the_pmsis_stub(
        ("gcc", &[]),
        &build,
        "gap8_main.c",
        &demo.join("gap8_main.o"),
    );
    let (e0, e1) = (balance(0, 1), balance(1, 2));
    let want = [
        (e0, 0.0126 * e0),
        (e1, 0.0126 * e1 + 0.0018 * (e1 - e0) / 0.25),
    ];
    let lines: Vec<&str> = printed.lines().filter(|l| l.starts_with("pair ")).collect();
    assert_eq!(lines.len(), 2, "{printed}");
    for (line, (e, rate)) in lines.iter().zip(want) {
        let number = |after: &str| -> f64 {
            let rest = &line[line.find(after).unwrap() + after.len()..];
            rest.split([',', ' '])
                .find(|t| !t.is_empty())
                .unwrap()
                .parse()
                .unwrap()
        };
        let (got_e, got_rate) = (number("balance error "), number("yaw-rate command "));
        assert!(
            (got_e - e).abs() <= 1e-4 * e.abs().max(1.0),
            "{line}: balance error {e}"
        );
        assert!(
            (got_rate - rate).abs() <= 1e-4 * rate.abs().max(1e-2),
            "{line}: yaw rate {rate}"
        );
    }

    let (a, b) = (files(&build), files(&again));
    assert_eq!(a.len(), b.len());
    for ((pa, da), (pb, db)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(da == db, "{} differs between two compiles", pa.display());
    }
}

/// The shared NanoFlowNet at the deployment budgets and at L2 = 256 KB, int8 and with int16
/// tensors: all 16 pairs bit-exact, with synchronous and with adversarial asynchronous copies,
/// and with the cores as threads under ThreadSanitizer (the deployment build also under the
/// address and undefined-behaviour sanitizers).
#[test]
fn shared_nanoflownet_is_bit_exact_on_all_pairs() {
    let Some(shared) = common::shared() else {
        return;
    };
    let model = shared.join("models/nanoflownet.onnx");
    let pairs = shared.join("data/pairs");
    let int16 = "t145,t147,t149,t151,t152,t153,t150,t155,t174,mean_174";
    for (label, extra, flags) in [
        ("deployment", vec![], SANITIZE),
        ("l2-256k", vec!["--l2", "262144"], ""),
        ("int16", vec!["--int16", int16], ""),
    ] {
        let build = common::temp_dir(&format!("nfn-{label}"));
        let mut args = vec!["--input-norm", "128,128"];
        args.extend(extra.iter().copied());
        compile(&model, &build, &pairs, &args);
        let (code, out) = verify(&build, &pairs, &["--extra-cflags", flags]);
        eprintln!("{label}:\n{out}");
        assert_eq!(code, 0, "{label}: {out}");
        assert!(out.contains("all 16 samples bit-exact"), "{out}");
        // and with the adversarial asynchronous DMA, which needs every wait of the schedule
        let (code, out) = verify(&build, &pairs, &["--async-check", "--extra-cflags", flags]);
        assert_eq!(code, 0, "{label} --async-check: {out}");
        assert!(out.contains("all 16 samples bit-exact"), "{out}");
        // and with the cores as threads at once (the GAP8 walk) under ThreadSanitizer
        let (code, out) = verify(&build, &pairs, &["--threads", "--extra-cflags", TSAN]);
        assert_eq!(code, 0, "{label} --threads: {out}");
        assert!(out.contains("all 16 samples bit-exact"), "{out}");
    }
}
