//! Snapshots (insta) of plans: two small graphs and NanoFlowNet-s from the builder, as the
//! readable report. A changed snapshot is reviewed like code: `cargo insta review`.

mod common;

use nfc::onnx::write::{Attr, ModelWriter};
use nfc::quant::{self, calibrate};

/// Quantizes a model on one deterministic sample and returns the plan report at `l2`.
fn plan_text(bytes: &[u8], inputs: &[(&str, Vec<usize>)], l1: usize, l2: usize) -> String {
    let mut g = nfc::onnx::import_bytes(bytes, "snapshot", &Default::default()).unwrap();
    nfc::passes::canonicalize(&mut g).unwrap();
    let tensors: Vec<_> = inputs
        .iter()
        .map(|(_, shape)| {
            let n: usize = shape.iter().product();
            nfc::ir::Tensor::f32(
                shape.clone(),
                (0..n)
                    .map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0)
                    .collect(),
            )
        })
        .collect();
    let samples = vec![calibrate::Sample::new("sample".into(), tensors)];
    let stats = calibrate::collect(&g, &samples).unwrap();
    let opts = quant::QuantOptions {
        method: quant::Method::MinMax,
        input_norm: None,
        int16: Default::default(),
    };
    let (q, _) = quant::quantize(&g, &stats, &Default::default(), &opts).unwrap();
    let target = nfc::target::Target::gap8(nfc::target::Budgets {
        l1,
        l2,
        l3: 8_000_000,
    });
    // the pipeline's path: plan, schedule, replay and race check, simulated timing
    let built =
        nfc::pipeline::plan_and_emit(&q, &target, Default::default(), "snap", None).unwrap();
    nfc::report::plan::to_text(&built.plan)
}

#[test]
fn separable_block() {
    let mut w = ModelWriter::new("separable", 13, "test");
    w.input("x", &[1, 8, 20, 24]);
    w.init_f32(
        "dw",
        &[8, 1, 3, 3],
        &(0..72)
            .map(|i| (i % 7) as f32 / 7.0 - 0.4)
            .collect::<Vec<_>>(),
    );
    w.init_f32(
        "pw",
        &[16, 8, 1, 1],
        &(0..128)
            .map(|i| (i % 11) as f32 / 11.0 - 0.5)
            .collect::<Vec<_>>(),
    );
    w.init_f32("b", &[16], &[0.1; 16]);
    w.node(
        "Conv",
        "dw",
        &["x", "dw"],
        &["d"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("pads", Attr::Ints(vec![1, 1, 1, 1])),
            ("group", Attr::Int(8)),
        ],
    );
    w.node(
        "Conv",
        "pw",
        &["d", "pw", "b"],
        &["p"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node("Relu", "relu", &["p"], &["r"], &[]);
    w.node(
        "AveragePool",
        "pool",
        &["r"],
        &["y"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("strides", Attr::Ints(vec![2, 2])),
            ("pads", Attr::Ints(vec![0, 0, 1, 1])),
        ],
    );
    w.output("y", &[1, 16, 10, 12]);
    insta::assert_snapshot!(plan_text(
        &w.to_bytes(),
        &[("x", vec![1, 8, 20, 24])],
        4096,
        8192
    ));
}

#[test]
fn concat_and_attention() {
    let mut w = ModelWriter::new("attention", 13, "test");
    w.input("a", &[1, 4, 16, 16]);
    w.init_f32(
        "w1",
        &[6, 4, 1, 1],
        &(0..24)
            .map(|i| (i % 5) as f32 / 5.0 - 0.3)
            .collect::<Vec<_>>(),
    );
    w.init_f32(
        "w2",
        &[6, 6, 1, 1],
        &(0..36)
            .map(|i| (i % 3) as f32 / 3.0 - 0.2)
            .collect::<Vec<_>>(),
    );
    w.node(
        "Conv",
        "c1",
        &["a", "w1"],
        &["x1"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node("Relu", "r1", &["x1"], &["y1"], &[]);
    w.init_f32(
        "w3",
        &[3, 4, 1, 1],
        &(0..12)
            .map(|i| (i % 4) as f32 / 4.0 - 0.4)
            .collect::<Vec<_>>(),
    );
    w.node(
        "Conv",
        "c3",
        &["a", "w3"],
        &["x3"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node(
        "Concat",
        "cat",
        &["y1", "x3"],
        &["cat"],
        &[("axis", Attr::Int(1))],
    );
    w.node("GlobalAveragePool", "gap", &["y1"], &["m"], &[]);
    w.node(
        "Conv",
        "c2",
        &["m", "w2"],
        &["att"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node("Sigmoid", "sig", &["att"], &["s"], &[]);
    w.node("Mul", "mul", &["y1", "s"], &["y"], &[]);
    w.output("y", &[1, 6, 16, 16]);
    w.output("cat", &[1, 9, 16, 16]);
    insta::assert_snapshot!(plan_text(
        &w.to_bytes(),
        &[("a", vec![1, 4, 16, 16])],
        2048,
        4096
    ));
}

#[test]
fn nanoflownet_s_at_the_deployment_budgets() {
    let bytes = std::fs::read(common::root().join("examples/nanoflownet-s.onnx")).unwrap();
    let inputs = [
        ("frame0", vec![1, 1, 112, 160]),
        ("frame1", vec![1, 1, 112, 160]),
    ];
    insta::assert_snapshot!(plan_text(&bytes, &inputs, 24_544, 30_000));
}
