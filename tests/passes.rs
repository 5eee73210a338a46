//! Every canonicalizing pass keeps the float interpreter's output: run one pass at a time and
//! compare with the graph as imported (bit for bit, except where BatchNormalization folding
//! changes the weights' rounding).

mod common;
#[path = "../examples/nanoflownet/model.rs"]
#[allow(dead_code)]
mod model;

use nfc::ir::{Graph, Op, Tensor};
use nfc::onnx::write::{Attr, ModelWriter};

/// A graph with something for every pass: Pad -> Conv -> BN -> Clip(0,6) -> Identity ->
/// ReduceMean(H,W) -> Flatten -> Gemm, a written-out hard-swish, a BatchNormalization with no
/// Conv before it, a grouped Conv, a depthwise Conv with a channel multiplier and a
/// BatchNormalization written out after it, a layer between layout Transposes, and a dead branch.
fn exporter_style() -> Vec<u8> {
    let mut w = ModelWriter::new("exporter", 13, "test");
    w.input("x", &[1, 3, 9, 8]);
    let data = |n: usize, s: f32| {
        (0..n)
            .map(|i| ((i * 37 % 17) as f32 - 8.0) * s)
            .collect::<Vec<_>>()
    };
    w.init_i64("pads", &[8], &[0, 0, 0, 0, 0, 0, 1, 1]);
    w.init_f32("w", &[4, 3, 3, 3], &data(108, 0.05));
    w.init_f32("b", &[4], &data(4, 0.1));
    w.init_f32("scale", &[4], &[1.5, 0.5, 2.0, 1.0]);
    w.init_f32("bias", &[4], &[0.1, -0.2, 0.3, 0.0]);
    w.init_f32("mean", &[4], &[0.05, 0.0, -0.1, 0.2]);
    w.init_f32("var", &[4], &[1.0, 0.5, 2.0, 0.25]);
    w.init_f32("lo", &[], &[0.0]);
    w.init_f32("hi", &[], &[6.0]);
    w.node("Pad", "pad", &["x", "pads"], &["p"], &[]);
    w.node(
        "Conv",
        "conv",
        &["p", "w", "b"],
        &["c"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("strides", Attr::Ints(vec![2, 2])),
        ],
    );
    w.node(
        "BatchNormalization",
        "bn",
        &["c", "scale", "bias", "mean", "var"],
        &["n"],
        &[],
    );
    w.node("Clip", "relu6", &["n", "lo", "hi"], &["r"], &[]);
    w.node("Identity", "id", &["r"], &["i"], &[]);
    w.node("Sigmoid", "unused", &["i"], &["dead"], &[]);
    w.node(
        "ReduceMean",
        "gap",
        &["i"],
        &["m"],
        &[("axes", Attr::Ints(vec![2, 3])), ("keepdims", Attr::Int(1))],
    );
    w.node("Flatten", "flat", &["m"], &["y"], &[]);
    w.init_f32("fc_w", &[3, 4], &data(12, 0.2));
    w.init_f32("fc_b", &[3], &data(3, 0.1));
    w.node(
        "Gemm",
        "fc",
        &["y", "fc_w", "fc_b"],
        &["z"],
        &[("transB", Attr::Int(1))],
    );
    // hard-swish as exporters before opset 14 write it: x * relu6(x + 3) / 6
    w.init_f32("three", &[], &[3.0]);
    w.init_f32("six", &[], &[6.0]);
    w.node("Add", "hs_add", &["i", "three"], &["hs_a"], &[]);
    w.node("Clip", "hs_clip", &["hs_a", "lo", "hi"], &["hs_c"], &[]);
    w.node("Mul", "hs_mul", &["i", "hs_c"], &["hs_m"], &[]);
    w.node("Div", "hs_div", &["hs_m", "six"], &["hsw"], &[]);
    // a normalisation written as a Div by per-channel constants
    w.init_f32("std", &[1, 4, 1, 1], &[0.5, 2.0, 4.0, 0.25]);
    w.node("Div", "norm", &["hsw", "std"], &["hsn"], &[]);
    // ShuffleNet's channel shuffle, then torch.chunk's Split
    w.init_i64("groups_shape", &[5], &[1, 2, 2, 4, 4]);
    w.init_i64("back_shape", &[4], &[1, 4, 4, 4]);
    w.node("Reshape", "sh_in", &["i", "groups_shape"], &["sh_r"], &[]);
    w.node(
        "Transpose",
        "sh_t",
        &["sh_r"],
        &["sh_tr"],
        &[("perm", Attr::Ints(vec![0, 2, 1, 3, 4]))],
    );
    w.node("Reshape", "sh_out", &["sh_tr", "back_shape"], &["sh"], &[]);
    w.node(
        "Split",
        "chunk",
        &["sh"],
        &["ch0", "ch1"],
        &[("axis", Attr::Int(1))],
    );
    w.node("Add", "halves", &["ch0", "ch1"], &["hh"], &[]);
    // DenseNet's pre-activation: a BatchNormalization with no Conv before it, then Relu
    w.init_f32("pre_scale", &[2], &[0.75, -1.25]);
    w.init_f32("pre_bias", &[2], &[0.5, 0.125]);
    w.init_f32("pre_mean", &[2], &[0.25, -0.5]);
    w.init_f32("pre_var", &[2], &[0.5, 3.0]);
    w.node(
        "BatchNormalization",
        "pre_bn",
        &["hh", "pre_scale", "pre_bias", "pre_mean", "pre_var"],
        &["pre_n"],
        &[],
    );
    w.node("Relu", "pre_relu", &["pre_n"], &["pre"], &[]);
    // torch's nn.PReLU(4) (a slope per channel) and GELU before opset 20 (Erf written out)
    // (between the NCHW-to-NHWC and NHWC-to-NCHW Transposes tf2onnx leaves around layers it
    // does not lay out again, its slopes in NHWC's shape)
    w.init_f32("slopes", &[1, 1, 4], &[0.25, -0.5, 0.0, 1.5]);
    w.node(
        "Transpose",
        "to_nhwc",
        &["i"],
        &["i_nhwc"],
        &[("perm", Attr::Ints(vec![0, 2, 3, 1]))],
    );
    w.node("PRelu", "prelu", &["i_nhwc", "slopes"], &["pr_nhwc"], &[]);
    w.node(
        "Transpose",
        "to_nchw",
        &["pr_nhwc"],
        &["pr"],
        &[("perm", Attr::Ints(vec![0, 3, 1, 2]))],
    );
    w.init_f32("sqrt2", &[], &[std::f32::consts::SQRT_2]);
    w.init_f32("one", &[], &[1.0]);
    w.init_f32("half", &[], &[0.5]);
    w.node("Div", "gelu_div", &["pr", "sqrt2"], &["gelu_d"], &[]);
    w.node("Erf", "gelu_erf", &["gelu_d"], &["gelu_e"], &[]);
    w.node("Add", "gelu_add", &["one", "gelu_e"], &["gelu_a"], &[]);
    w.node("Mul", "gelu_mul", &["pr", "gelu_a"], &["gelu_m"], &[]);
    w.node("Mul", "gelu", &["half", "gelu_m"], &["ge"], &[]);
    // YOLOv5's Focus, one of its four slices: every other row and column from (1, 0)
    w.init_i64("focus_start", &[2], &[1, 0]);
    w.init_i64("focus_end", &[2], &[i64::MAX, i64::MAX]);
    w.init_i64("focus_axes", &[2], &[2, 3]);
    w.init_i64("focus_steps", &[2], &[2, 2]);
    w.node(
        "Slice",
        "focus",
        &["i", "focus_start", "focus_end", "focus_axes", "focus_steps"],
        &["fo"],
        &[],
    );
    // RegNet's grouped 3x3 convolution: 4 channels in 2 groups
    w.init_f32("gw", &[4, 2, 3, 3], &data(72, 0.1));
    w.init_f32("gb", &[4], &data(4, 0.2));
    w.node(
        "Conv",
        "grouped",
        &["i", "gw", "gb"],
        &["gc"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("pads", Attr::Ints(vec![1, 1, 1, 1])),
            ("group", Attr::Int(2)),
        ],
    );
    // Keras' DepthwiseConv2D(depth_multiplier=2): 4 channels in, 8 out, 2 per input channel
    w.init_f32("mw", &[8, 1, 3, 3], &data(72, 0.1));
    // and a BatchNormalization written out after it (tf2onnx): x * s - t per channel
    w.init_f32("m_scale", &[1, 8, 1, 1], &data(8, 0.3));
    w.init_f32("m_shift", &[8, 1, 1], &data(8, 0.1));
    w.node(
        "Mul",
        "m_bn_mul",
        &["mc_raw", "m_scale"],
        &["mc_scaled"],
        &[],
    );
    w.node("Sub", "m_bn_sub", &["mc_scaled", "m_shift"], &["mc"], &[]);
    w.node(
        "Conv",
        "multiplier",
        &["i", "mw"],
        &["mc_raw"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("pads", Attr::Ints(vec![1, 1, 1, 1])),
            ("group", Attr::Int(4)),
        ],
    );
    w.output("y", &[1, 4]);
    w.output("z", &[1, 3]);
    w.output("mc", &[1, 8, 4, 4]);
    w.output("hh", &[1, 2, 4, 4]);
    w.output("hsn", &[1, 4, 4, 4]);
    w.output("i", &[1, 4, 4, 4]);
    w.output("pre", &[1, 2, 4, 4]);
    w.output("gc", &[1, 4, 4, 4]);
    w.output("ge", &[1, 4, 4, 4]);
    w.output("fo", &[1, 4, 2, 2]);
    w.to_bytes()
}

fn inputs_for(g: &Graph) -> Vec<Tensor> {
    g.inputs
        .iter()
        .map(|&i| {
            let shape = g.value(i).shape.clone();
            let n = nfc::ir::numel(&shape);
            Tensor::f32(
                shape,
                (0..n)
                    .map(|k| ((k * 7919 % 255) as f32 - 128.0) / 128.0)
                    .collect(),
            )
        })
        .collect()
}

/// The largest elementwise difference of `a` from `b`, and `b`'s largest magnitude (at least 1).
fn max_error(a: &Tensor, b: &Tensor) -> (f32, f32) {
    let (a, b) = (a.to_f32_vec(), b.to_f32_vec());
    let max_ref = b.iter().fold(1f32, |m, v| m.max(v.abs()));
    let err = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    (err, max_ref)
}

fn check_passes(label: &str, bytes: &[u8]) -> Vec<(&'static str, usize)> {
    let imported = nfc::onnx::import_bytes(bytes, label, &Default::default()).expect("import");
    let inputs = inputs_for(&imported);
    let reference = nfc::interp::run(&imported, &inputs).expect("run");
    let mut g = imported.clone();
    let mut changes = Vec::new();
    for pass in nfc::passes::PASSES {
        let n = (pass.run)(&mut g).expect(pass.name);
        changes.push((pass.name, n));
        let out = nfc::interp::run(&g, &inputs)
            .unwrap_or_else(|e| panic!("{label}: after {}: {e}", pass.name));
        for (a, b) in out.iter().zip(&reference) {
            assert_eq!(a.shape, b.shape, "{label}: {} changed a shape", pass.name);
            let (err, max_ref) = max_error(a, b);
            // the passes that refold weights change the float sums' order
            let refolds = [
                "fold-batchnorm",
                "fold-affine",
                "batchnorm-to-depthwise",
                "dense-to-conv",
                "written-out-activations",
                "div-by-constant",
                // (1 - s) x + s x where x >= 0: x up to one rounding
                "prelu",
            ];
            if refolds.contains(&pass.name)
                || changes.iter().any(|c| refolds.contains(&c.0) && c.1 > 0)
            {
                assert!(
                    err <= 1e-5 * max_ref,
                    "{label}: {} changed the output by {err}",
                    pass.name
                );
            } else {
                assert_eq!(a, b, "{label}: {} changed the output", pass.name);
            }
        }
    }
    changes
}

#[test]
fn every_pass_keeps_the_output_on_an_exporter_style_graph() {
    let changes = check_passes("exporter", &exporter_style());
    for (name, n) in &changes {
        assert!(
            *n > 0,
            "{name} did nothing on a graph made for it: {changes:?}"
        );
    }
    let mut g =
        nfc::onnx::import_bytes(&exporter_style(), "exporter", &Default::default()).unwrap();
    nfc::passes::canonicalize(&mut g).unwrap();
    let ops: Vec<&str> = g.nodes.iter().map(|n| n.op.name()).collect();
    assert_eq!(
        ops,
        [
            "Conv",
            "GlobalAveragePool",
            "Reshape",
            "Conv",
            "Reshape",
            "GatherChannels",
            "Conv",
            "GatherChannels",
            "GatherChannels",
            "Add",
            "HardSwish",
            "Mul",
            "Conv",
            "GatherChannels",
            "Conv",
            "GatherChannels",
            "Conv",
            "Concat",
            // the per-channel PRelu, then the GELU written out: one table
            "Relu",
            "Mul",
            "Mul",
            "Add",
            "Gelu",
            // the Focus slice: a depthwise Conv
            "Conv"
        ],
        "canonical graph (in canonical order: the gate's operand first)"
    );
    // the shuffle of 4 channels in 2 groups is [0, 2, 1, 3]; the chunks take its halves
    let gathers: Vec<&Vec<usize>> = g
        .nodes
        .iter()
        .filter_map(|n| match &n.op {
            Op::GatherChannels { indices } => Some(indices),
            _ => None,
        })
        .collect();
    assert_eq!(
        gathers,
        [
            &vec![0, 0, 1, 1, 2, 2, 3, 3],
            &vec![0, 2],
            &vec![1, 3],
            &vec![0, 1],
            &vec![2, 3]
        ],
        "the multiplier's repeated channels, the shuffle's halves, then the grouped Conv's two groups"
    );
    // the channel multiplier's Conv is a depthwise one over the repeated channels
    assert!(matches!(&g.nodes[6].op, Op::Conv { group: 8, .. }));
    // the BatchNormalization with no Conv before it is a depthwise 1x1 Conv with the Relu
    assert!(matches!(
        &g.nodes[12].op,
        Op::Conv { group: 2, activation: Some(nfc::ir::Activation::Relu), window, .. } if window.kernel == [1, 1]
    ));
    assert!(
        matches!(&g.nodes[0].op, Op::Conv { activation: Some(nfc::ir::Activation::Clip { .. }), window, .. } if window.pads == [0, 0, 1, 1])
    );
}

#[test]
fn every_pass_keeps_the_output_on_nanoflownet() {
    check_passes("nanoflownet-s+heads", &model::build(1, true, 5));
    if let Some(shared) = common::shared() {
        let changes = check_passes(
            "shared",
            &std::fs::read(shared.join("models/nanoflownet.onnx")).unwrap(),
        );
        let count = |name: &str| changes.iter().find(|c| c.0 == name).map_or(0, |c| c.1);
        assert_eq!(
            count("fuse-activation"),
            33,
            "every Relu of NanoFlowNet follows a Conv"
        );
        assert_eq!(count("global-pool"), 4);
    }
}

/// tf2onnx's channels-last MobileNetV3 block: its input and its image output become NCHW, and
/// every Transpose goes (moved down through the layers tf2onnx left in NHWC until it meets its
/// inverse); the canonical graph on the transposed input gives the imported graph's outputs,
/// transposed (to f32 rounding: the written-out BatchNormalization is folded into the Conv).
#[test]
fn a_channels_last_export_becomes_nchw_without_transposes() {
    let bytes = common::net::tf2onnx_block(7, [6, 5, 3], 8, 5);
    let raw = nfc::onnx::import_bytes(&bytes, "tf2onnx", &Default::default()).unwrap();
    let mut g = raw.clone();
    let changes: Vec<(&str, usize)> = nfc::passes::PASSES
        .iter()
        .map(|p| (p.name, (p.run)(&mut g).unwrap()))
        .collect();
    let ops: Vec<&str> = g.nodes.iter().map(|n| n.op.name()).collect();
    assert!(!ops.contains(&"Transpose"), "{ops:?}");
    // the written-out BatchNormalization is in the stem's weights, the rescaling Mul and Add stay
    assert!(changes.contains(&("fold-affine", 2)), "{changes:?}");
    let shape = |v: nfc::ir::ValueId| (g.value(v).name.as_str(), g.value(v).shape.clone());
    assert_eq!(shape(g.inputs[0]), ("x", vec![1, 3, 6, 5]));
    assert_eq!(shape(g.outputs[0]), ("y", vec![1, 16, 6, 5]));
    assert_eq!(shape(g.outputs[1]), ("z", vec![1, 5]));
    // and the commands say so
    let file = common::temp_dir("tf2onnx").join("model.onnx");
    std::fs::write(&file, &bytes).unwrap();
    let (_, notes) = nfc::load_model_noting_layouts(&file, &Default::default()).unwrap();
    assert_eq!(notes.len(), 2, "{notes:?}");
    assert!(
        notes[0].starts_with("input 'x' is [1, 3, 6, 5] (NCHW), not the model's [1, 6, 5, 3]"),
        "{notes:?}"
    );
    assert!(
        notes[1].starts_with("output 'y' is [1, 16, 6, 5] (NCHW), not the model's [1, 6, 5, 16]"),
        "{notes:?}"
    );
    let x = inputs_for(&raw);
    let nchw = nfc::interp::transpose(&x[0], &[0, 3, 1, 2], &[1, 3, 6, 5]);
    let want = nfc::interp::run(&raw, &x).unwrap();
    let got = nfc::interp::run(&g, &[nchw]).unwrap();
    let y_nhwc = nfc::interp::transpose(&got[0], &[0, 2, 3, 1], &[1, 6, 5, 16]);
    for (label, a, b) in [("y", &y_nhwc, &want[0]), ("z", &got[1], &want[1])] {
        assert_eq!(a.shape, b.shape, "{label}");
        let (err, max_ref) = max_error(a, b);
        assert!(err <= 1e-5 * max_ref, "{label}: {err} of {max_ref}");
    }
}
