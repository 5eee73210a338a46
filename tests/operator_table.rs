//! The supported-operator table (`nfc::ops::support`) cannot drift: it lists exactly the
//! operators the importer takes, the user guide (docs/operators.md) carries it verbatim, and every row's GAP8 claim is
//! what the compiler does with a small model of that operator (imported, canonicalized,
//! quantized, planned, scheduled and emitted; or stopped before calibrating, naming the node).

mod common;

use nfc::onnx::write::{Attr, ModelWriter};
use nfc::ops::support::{Gap8, TABLE};

#[test]
fn the_table_lists_every_imported_operator_once() {
    let table: Vec<&str> = TABLE.iter().map(|r| r.op).collect();
    let mut sorted = table.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(
        table, sorted,
        "the table is alphabetical, one row per operator"
    );
    let mut imported: Vec<&str> = nfc::onnx::SUPPORTED_OPS.to_vec();
    imported.sort_unstable();
    assert_eq!(table, imported, "the table and the importer's list differ");
}

#[test]
fn the_user_guide_carries_the_table() {
    let page = std::fs::read_to_string(common::root().join("docs/operators.md")).unwrap();
    assert!(
        page.contains(&nfc::ops::support::markdown()),
        "docs/operators.md's operator table is not `nfc::ops::support::markdown()`; paste its \
         output into it:\n{}",
        nfc::ops::support::markdown()
    );
}

const CHANNELS: usize = 4;

fn data(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i + seed) * 37 % 23) as f32 - 11.0) / 11.0)
        .collect()
}

/// A model exercising `op`: x `[1, 4, 8, 8]` -> 1x1 Conv "pre" -> `op` (with what it needs
/// around it) -> output(s). The opset is the one the operator form needs.
fn model_of(op: &str) -> Vec<u8> {
    let opset = match op {
        "Upsample" => 9,
        "Mish" => 18,
        "Gelu" => 20,
        _ => 13,
    };
    let mut w = ModelWriter::new(op, opset, "test");
    let c = CHANNELS;
    w.input("x", &[1, c, 8, 8]);
    w.init_f32("pre_w", &[c, c, 1, 1], &data(c * c, 1));
    w.node("Conv", "pre", &["x", "pre_w"], &["a"], &[]);
    let ints = |v: &[i64]| Attr::Ints(v.to_vec());
    let per_channel = |w: &mut ModelWriter, name: &str| {
        w.init_f32(name, &[1, c, 1, 1], &[0.5, 2.0, -1.5, 0.25]);
    };
    // (node inputs, attributes) of `op` reading `a` and writing `y`, after any set-up
    let single = |w: &mut ModelWriter, inputs: &[&str], attrs: &[(&str, Attr)]| {
        w.node(op, "the_op", inputs, &["y"], attrs);
    };
    match op {
        // after a Relu: by a constant right after the Conv they would be folded into it
        "Add" | "Sub" | "Mul" | "Div" => {
            per_channel(&mut w, "k");
            w.node("Relu", "pre_relu", &["a"], &["ar"], &[]);
            single(&mut w, &["ar", "k"], &[]);
        }
        "AveragePool" | "MaxPool" => single(
            &mut w,
            &["a"],
            &[
                ("kernel_shape", ints(&[3, 3])),
                ("pads", ints(&[1, 1, 1, 1])),
            ],
        ),
        "BatchNormalization" => {
            for (k, name) in ["s", "b", "m", "v"].into_iter().enumerate() {
                let v: Vec<f32> = data(c, k).iter().map(|x| 1.0 + 0.5 * x.abs()).collect();
                w.init_f32(name, &[c], &v);
            }
            single(&mut w, &["a", "s", "b", "m", "v"], &[]);
        }
        // after an Add of two tensors, so that they are not fused into the convolution as its
        // activation
        "Clip" | "Relu" => {
            w.node("Add", "double", &["a", "a"], &["s"], &[]);
            w.init_f32("lo", &[], &[-1.0]);
            w.init_f32("hi", &[], &[1.0]);
            let inputs: &[&str] = if op == "Clip" {
                &["s", "lo", "hi"]
            } else {
                &["s"]
            };
            single(&mut w, inputs, &[]);
        }
        "Concat" => {
            w.init_f32("pre2_w", &[c, c, 1, 1], &data(c * c, 2));
            w.node("Conv", "pre2", &["x", "pre2_w"], &["a2"], &[]);
            single(&mut w, &["a", "a2"], &[("axis", Attr::Int(1))]);
            w.output("y", &[1, 2 * c, 8, 8]);
            return w.to_bytes();
        }
        // shape plumbing as exporters write a flatten: Reshape(a, [Shape(a)[0], -1]), with the
        // batch size through Cast, Slice and Gather, and a ConstantOfShape operand (one value)
        "Shape" | "Gather" | "Cast" | "Constant" | "ConstantOfShape" => {
            w.node("Shape", "shape", &["a"], &["s"], &[]);
            w.init_i64("zero", &[], &[0]);
            w.node(
                "Gather",
                "gather",
                &["s", "zero"],
                &["n"],
                &[("axis", Attr::Int(0))],
            );
            w.init_i64("axes0", &[1], &[0]);
            w.node("Unsqueeze", "unsq", &["n", "axes0"], &["n1"], &[]);
            w.init_i64("st", &[1], &[0]);
            w.init_i64("en", &[1], &[1]);
            w.node("Slice", "slice", &["n1", "st", "en"], &["n2"], &[]);
            w.node("Cast", "cast", &["n2"], &["n3"], &[("to", Attr::Int(7))]);
            w.node(
                "Constant",
                "minus_one",
                &[],
                &["m1"],
                &[("value_ints", ints(&[-1]))],
            );
            w.node(
                "Concat",
                "dims",
                &["n3", "m1"],
                &["dims"],
                &[("axis", Attr::Int(0))],
            );
            w.node("Reshape", "flatten", &["a", "dims"], &["f"], &[]);
            w.node(
                "Constant",
                "ones_shape",
                &[],
                &["os"],
                &[("value_ints", ints(&[1]))],
            );
            w.node("ConstantOfShape", "ones", &["os"], &["ones"], &[]);
            w.node("Add", "plus_one", &["f", "ones"], &["y"], &[]);
            w.output("y", &[1, c * 64]);
            return w.to_bytes();
        }
        "Conv" => {
            w.init_f32("w", &[c, c, 3, 3], &data(c * c * 9, 3));
            single(&mut w, &["a", "w"], &[("pads", ints(&[1, 1, 1, 1]))]);
        }
        "ConvTranspose" => {
            w.init_f32("w", &[c, 2, 3, 3], &data(c * 18, 4));
            single(
                &mut w,
                &["a", "w"],
                &[
                    ("strides", ints(&[2, 2])),
                    ("pads", ints(&[1, 1, 1, 1])),
                    ("output_padding", ints(&[1, 1])),
                ],
            );
            w.output("y", &[1, 2, 16, 16]);
            return w.to_bytes();
        }
        "Dropout" | "Identity" | "HardSigmoid" | "HardSwish" | "LeakyRelu" | "Sigmoid" | "Tanh"
        | "Softmax" | "Elu" | "Selu" | "Celu" | "Softplus" | "Softsign" | "Mish" | "Gelu"
        | "Erf" => single(&mut w, &["a"], &[]),
        "PRelu" => {
            w.init_f32("slope", &[c, 1, 1], &[0.25, 0.1, 0.5, 0.05]);
            single(&mut w, &["a", "slope"], &[]);
        }
        "Flatten" | "GlobalAveragePool" | "GlobalMaxPool" | "Gemm" | "MatMul" => {
            let pool = if op == "GlobalMaxPool" {
                "GlobalMaxPool"
            } else {
                "GlobalAveragePool"
            };
            w.node(pool, "pool", &["a"], &["p"], &[]);
            w.node("Flatten", "flat", &["p"], &["f"], &[]);
            if op == "MatMul" {
                w.init_f32("fc_w", &[c, 3], &data(3 * c, 5));
                w.node("MatMul", "the_op", &["f", "fc_w"], &["y"], &[]);
            } else {
                w.init_f32("fc_w", &[3, c], &data(3 * c, 5));
                w.node(
                    "Gemm",
                    "fc",
                    &["f", "fc_w"],
                    &["y"],
                    &[("transB", Attr::Int(1))],
                );
            }
            w.output("y", &[1, 3]);
            return w.to_bytes();
        }
        "Pad" => {
            w.init_i64("pads", &[8], &[0, 0, 1, 1, 0, 0, 1, 1]);
            w.node("Pad", "the_op", &["a", "pads"], &["p"], &[]);
            w.init_f32("w", &[c, c, 3, 3], &data(c * c * 9, 6));
            w.node("Conv", "post", &["p", "w"], &["y"], &[]);
        }
        "ReduceMean" | "ReduceMax" => {
            single(
                &mut w,
                &["a"],
                &[("axes", ints(&[2, 3])), ("keepdims", Attr::Int(1))],
            );
            w.output("y", &[1, c, 1, 1]);
            return w.to_bytes();
        }
        "Reshape" | "Squeeze" | "Unsqueeze" => {
            w.init_i64("to", &[4], &[1, c as i64, 64, 1]);
            w.init_i64("axes", &[1], &[4]);
            match op {
                "Reshape" => w.node("Reshape", "the_op", &["a", "to"], &["r"], &[]),
                _ => {
                    w.node("Unsqueeze", "unsq", &["a", "axes"], &["u"], &[]);
                    w.node("Squeeze", "sq", &["u", "axes"], &["r"], &[]);
                }
            }
            w.init_f32("post_w", &[c, c, 1, 1], &data(c * c, 7));
            w.node("Conv", "post", &["r", "post_w"], &["y"], &[]);
            let shape = if op == "Reshape" {
                [1, c, 64, 1]
            } else {
                [1, c, 8, 8]
            };
            w.output("y", &shape);
            return w.to_bytes();
        }
        "Resize" | "Upsample" => {
            w.init_f32("sc", &[4], &[1.0, 1.0, 2.0, 2.0]);
            if op == "Resize" {
                w.init_f32("roi", &[0], &[]);
                single(&mut w, &["a", "roi", "sc"], &[]);
            } else {
                single(&mut w, &["a", "sc"], &[]);
            }
            w.output("y", &[1, c, 16, 16]);
            return w.to_bytes();
        }
        "Transpose" => single(&mut w, &["a"], &[("perm", ints(&[0, 1, 3, 2]))]),
        // channels 1 and 3 (a strided channel slice), and torch.chunk's halves added
        "Slice" => {
            w.init_i64("st", &[1], &[1]);
            w.init_i64("en", &[1], &[4]);
            w.init_i64("ax", &[1], &[1]);
            w.init_i64("step", &[1], &[2]);
            single(&mut w, &["a", "st", "en", "ax", "step"], &[]);
            w.output("y", &[1, 2, 8, 8]);
            return w.to_bytes();
        }
        "Split" => {
            w.node(
                "Split",
                "the_op",
                &["a"],
                &["h0", "h1"],
                &[("axis", Attr::Int(1))],
            );
            w.node("Add", "halves", &["h0", "h1"], &["y"], &[]);
            w.output("y", &[1, 2, 8, 8]);
            return w.to_bytes();
        }
        // the model's own quantization of an activation, then of a convolution's weights
        "QuantizeLinear" => {
            w.init_f32("s", &[], &[0.02]);
            w.init_i8("zp", &[], &[-3]);
            w.node("QuantizeLinear", "the_op", &["a", "s", "zp"], &["q"], &[]);
            w.node("DequantizeLinear", "dq", &["q", "s", "zp"], &["y"], &[]);
        }
        "DequantizeLinear" => {
            let codes: Vec<i8> = (0..c * c * 9).map(|i| (i * 37 % 255) as i8).collect();
            w.init_i8("wq", &[c, c, 3, 3], &codes);
            w.init_f32("ws", &[c], &[0.01, 0.02, 0.005, 0.03]);
            w.node(
                "DequantizeLinear",
                "the_op",
                &["wq", "ws"],
                &["w"],
                &[("axis", Attr::Int(0))],
            );
            w.node(
                "Conv",
                "post",
                &["a", "w"],
                &["y"],
                &[("pads", ints(&[1, 1, 1, 1]))],
            );
        }
        other => panic!("no model for {other}: add one"),
    }
    w.output("y", &[1, c, 8, 8]);
    w.to_bytes()
}

/// What compiling the model of `op` did: the families of its layers, or the error.
fn compile(op: &str) -> Result<Vec<&'static str>, String> {
    let mut g = nfc::onnx::import_bytes(&model_of(op), op, &Default::default())
        .map_err(|e| e.to_string())?;
    nfc::passes::canonicalize(&mut g).map_err(|e| e.to_string())?;
    let inputs = vec![nfc::ir::Tensor::f32(
        vec![1, CHANNELS, 8, 8],
        data(CHANNELS * 64, 9),
    )];
    let samples = vec![nfc::quant::calibrate::Sample::new("sample".into(), inputs)];
    let request = nfc::pipeline::QuantRequest {
        options: nfc::quant::QuantOptions {
            method: nfc::quant::Method::MinMax,
            input_norm: None,
            int16: Default::default(),
        },
        int16_auto: None,
        target_sqnr: 30.0,
        data_aware: true,
        model_ranges: true,
        equalize: true,
        max_cycles: None,
    };
    let q = nfc::pipeline::quantize(&g, &samples, &request)
        .map_err(|e| e.to_string())?
        .qgraph;
    let target = nfc::target::Target::gap8(nfc::target::Budgets {
        l1: 40_000,
        l2: 200_000,
        l3: 8_000_000,
    });
    let built = nfc::pipeline::plan_and_emit(&q, &target, Default::default(), "table", None)
        .map_err(|e| e.to_string())?;
    Ok(built.families.iter().map(|f| f.module()).collect())
}

#[test]
fn every_row_says_what_the_compiler_does() {
    let mut wrong = Vec::new();
    for row in TABLE {
        let outcome = compile(row.op);
        let fine = match (&row.gap8, &outcome) {
            // the operator's own family computes a layer
            (Gap8::Kernel(family), Ok(families)) => families.contains(family),
            // gone into other layers; a rewrite into a named family makes a layer of it
            (Gap8::Rewritten(into), Ok(families)) => {
                match into
                    .split("`ops::")
                    .nth(1)
                    .and_then(|r| r.split('`').next())
                {
                    Some(family) => families.contains(&family),
                    None => true,
                }
            }
            (Gap8::Folded, Ok(_)) => true,
            (Gap8::Alias, Ok(families)) => families.contains(&"alias"),
            // stopped before calibrating, naming the node and its operator
            (Gap8::No(_), Err(e)) => {
                e.contains("before calibrating") && e.contains(&format!("({})", row.op))
            }
            _ => false,
        };
        if !fine {
            wrong.push(format!(
                "{}: table says {:?}, compile gave {outcome:?}",
                row.op, row.gap8
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
