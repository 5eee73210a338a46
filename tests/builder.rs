//! The NanoFlowNet builder of examples/: the paper's parameter counts, and the committed
//! NanoFlowNet-s model is exactly what the builder writes.

mod common;
#[path = "../examples/nanoflownet/model.rs"]
mod model;

fn params_and_macs(bytes: &[u8]) -> (usize, u64) {
    let mut g = nfc::onnx::import_bytes(bytes, "built", &Default::default()).expect("import");
    nfc::passes::canonicalize(&mut g).expect("passes");
    let ins = nfc::report::inspect::inspect(&g);
    (ins.total_params, ins.total_macs)
}

#[test]
fn parameter_counts_are_the_papers() {
    assert_eq!(
        params_and_macs(&model::build(2, false, 2023)),
        (167_548, 36_333_888)
    );
    assert_eq!(params_and_macs(&model::build(2, true, 2023)).0, 170_881);
    assert_eq!(params_and_macs(&model::build(1, false, 2023)).0, 45_592);
    assert_eq!(params_and_macs(&model::build(1, true, 2023)).0, 46_749);
}

#[test]
fn committed_example_is_reproduced_byte_for_byte() {
    let committed = std::fs::read(common::root().join("examples/nanoflownet-s.onnx"))
        .expect("examples/nanoflownet-s.onnx");
    assert!(
        model::build(1, false, 2023) == committed,
        "examples/nanoflownet-s.onnx differs from the builder's output; regenerate it"
    );
    let [f0, f1] = model::synthetic_frames();
    for (i, f) in [f0, f1].iter().enumerate() {
        let img =
            nfc::io::image::read_pgm(&common::root().join(format!("examples/frames/frame{i}.pgm")))
                .expect("frame");
        assert!(
            &img.pixels == f,
            "examples/frames/frame{i}.pgm differs from the builder's"
        );
    }
}

#[test]
fn builder_is_deterministic_and_seeded() {
    assert_eq!(model::build(1, false, 7), model::build(1, false, 7));
    assert_ne!(model::build(1, false, 7), model::build(1, false, 8));
}

#[test]
fn the_shipped_example_runs() {
    let g = nfc::load_model(
        &common::root().join("examples/nanoflownet-s.onnx"),
        &Default::default(),
    )
    .expect("import");
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let inputs: Vec<_> = (0..2)
        .map(|i| {
            nfc::io::read_input(
                &common::root().join(format!("examples/frames/frame{i}.pgm")),
                &[1, 1, 112, 160],
                norm,
            )
            .unwrap()
        })
        .collect();
    let out = nfc::interp::run(&g, &inputs).expect("run");
    assert_eq!(out[0].shape, vec![1, 2, 28, 40]);
    assert!(out[0].to_f32_vec().iter().all(|v| v.is_finite()));
}
