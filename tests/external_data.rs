//! ONNX models whose initializers live in an external data file (what torch.onnx's dynamo
//! exporter writes: `model.onnx` beside `model.onnx.data`): they import as the same graph as
//! their inline form, and every malformed entry is a one-line error naming the file and the
//! tensor, never a read outside the model's folder.

mod common;

use std::path::{Path, PathBuf};

use nfc::onnx::proto::{ModelProto, StringStringEntryProto, TensorProto};
use nfc::onnx::write::{Attr, ModelWriter};
use prost::Message;

/// x -> Conv 3x3 (weights and bias) -> Relu -> Conv 1x1 -> y.
fn model() -> ModelWriter {
    let mut w = ModelWriter::new("ext", 17, "test");
    w.input("x", &[1, 2, 6, 6]);
    let w1: Vec<f32> = (0..4 * 2 * 9)
        .map(|i| ((i * 37 % 23) as f32 - 11.0) / 16.0)
        .collect();
    w.init_f32("w1", &[4, 2, 3, 3], &w1);
    w.init_f32("b1", &[4], &[0.25, -0.5, 0.125, 0.0]);
    let w2: Vec<f32> = (0..3 * 4)
        .map(|i| ((i * 5 % 7) as f32 - 3.0) / 4.0)
        .collect();
    w.init_f32("w2", &[3, 4, 1, 1], &w2);
    w.node(
        "Conv",
        "conv1",
        &["x", "w1", "b1"],
        &["c1"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("pads", Attr::Ints(vec![1, 1, 1, 1])),
        ],
    );
    w.node("Relu", "relu", &["c1"], &["r"], &[]);
    w.node(
        "Conv",
        "conv2",
        &["r", "w2"],
        &["y"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.output("y", &[1, 3, 6, 6]);
    w
}

fn entry(key: &str, value: impl ToString) -> StringStringEntryProto {
    StringStringEntryProto {
        key: key.into(),
        value: value.to_string(),
    }
}

/// Moves every initializer's bytes into `dir/model.onnx.data` (each at a 64-byte aligned
/// offset, the last without a length, as the format allows) and writes `dir/model.onnx`;
/// `edit` may then damage the model before it is written. Returns the model's path.
fn externalized(dir: &Path, edit: impl FnOnce(&mut ModelProto)) -> PathBuf {
    let mut m = model().model();
    let inits = &mut m.graph.as_mut().unwrap().initializer;
    let mut data = Vec::new();
    let last = inits.len() - 1;
    for (i, t) in inits.iter_mut().enumerate() {
        data.resize(data.len().next_multiple_of(64), 0);
        let mut e = vec![
            entry("location", "model.onnx.data"),
            entry("offset", data.len()),
        ];
        if i != last {
            e.push(entry("length", t.raw_data.len()));
        }
        data.extend_from_slice(&std::mem::take(&mut t.raw_data));
        t.external_data = e;
        t.data_location = 1;
    }
    std::fs::write(dir.join("model.onnx.data"), data).unwrap();
    edit(&mut m);
    let path = dir.join("model.onnx");
    std::fs::write(&path, m.encode_to_vec()).unwrap();
    path
}

fn constants(g: &nfc::ir::Graph) -> Vec<(String, Vec<f32>)> {
    g.values
        .iter()
        .filter_map(|v| Some((v.name.clone(), v.constant.as_ref()?.to_f32_vec())))
        .collect()
}

#[test]
fn external_initializers_import_as_inline_ones() {
    let dir = common::temp_dir("external-ok");
    let inline = dir.join("inline.onnx");
    std::fs::write(&inline, model().to_bytes()).unwrap();
    let ext_dir = dir.join("ext");
    std::fs::create_dir_all(&ext_dir).unwrap();
    let ext = externalized(&ext_dir, |_| {});
    let a = nfc::import_model(&inline, &Default::default()).unwrap();
    let b = nfc::import_model(&ext, &Default::default()).unwrap();
    assert_eq!(constants(&a).len(), 3);
    assert_eq!(constants(&a), constants(&b));
    // the same model as bytes alone cannot find its data, and says so
    let bytes = std::fs::read(&ext).unwrap();
    let err = nfc::onnx::import_bytes(&bytes, "given.onnx", &Default::default()).unwrap_err();
    assert!(err.to_string().contains("without its folder"), "{err}");

    // the command line finds the data beside the model and computes what the inline form does
    let x: Vec<f32> = (0..72)
        .map(|i| ((i * 13 % 17) as f32 - 8.0) / 8.0)
        .collect();
    let xpath = dir.join("x.npy");
    nfc::io::npy::write_f32(&xpath, &nfc::ir::Tensor::f32(vec![1, 2, 6, 6], x)).unwrap();
    let input = format!("x={}", xpath.display());
    let mut outs = Vec::new();
    for (m, out) in [(&inline, "a.npy"), (&ext, "b.npy")] {
        let o = dir.join(out);
        let (code, _, err) = common::nfc(&[
            "run",
            m.to_str().unwrap(),
            "--input",
            &input,
            "-o",
            o.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{err}");
        outs.push(std::fs::read(o).unwrap());
    }
    assert_eq!(outs[0], outs[1]);
}

/// Writes the externalized model with `edit` applied in a folder of its own and asserts that
/// `nfc inspect` rejects it with one line naming the model and containing `needles`.
fn rejects(label: &str, edit: impl FnOnce(&mut ModelProto), needles: &[&str]) {
    let dir = common::temp_dir(&format!("external-{label}")).join("model");
    std::fs::create_dir_all(&dir).unwrap();
    let path = externalized(&dir, edit);
    let (code, out, err) = common::nfc(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{label}: exit {code}\nstdout {out}\nstderr {err}");
    assert_eq!(err.lines().count(), 1, "{label}: {err}");
    assert!(err.contains("model.onnx"), "{label}: {err}");
    for n in needles {
        assert!(err.contains(n), "{label}: error lacks '{n}': {err}");
    }
}

fn set(m: &mut ModelProto, tensor: usize, key: &str, value: &str) {
    let t: &mut TensorProto = &mut m.graph.as_mut().unwrap().initializer[tensor];
    match t.external_data.iter_mut().find(|e| e.key == key) {
        Some(e) => e.value = value.into(),
        None => t.external_data.push(entry(key, value)),
    }
}

#[test]
fn malformed_external_entries_are_errors() {
    // a readable file outside the model's folder is never read
    let outside = common::temp_dir("external-outside").join("secret.data");
    std::fs::write(&outside, vec![0u8; 4096]).unwrap();
    let absolute = outside.to_str().unwrap().to_string();
    rejects(
        "escape",
        |m| set(m, 0, "location", "../../external-outside/secret.data"),
        &["'w1'", "not a file name inside"],
    );
    rejects(
        "absolute",
        |m| set(m, 0, "location", &absolute),
        &["'w1'", "not a file name inside"],
    );
    rejects(
        "missing_file",
        |m| set(m, 1, "location", "other.data"),
        &["'b1'", "other.data", "cannot be read"],
    );
    rejects(
        "past_the_end",
        |m| set(m, 1, "offset", "100000"),
        &["'b1'", "past the end"],
    );
    rejects(
        "offset_past_the_end_without_length",
        |m| set(m, 2, "offset", "100000"),
        &["'w2'", "past the end"],
    );
    rejects(
        "huge_length",
        |m| set(m, 0, "length", "1000000000000"),
        &["'w1'", "claims 1000000000000 bytes"],
    );
    rejects(
        "short_length",
        |m| set(m, 0, "length", "12"),
        &["'w1'", "raw_data"],
    );
    rejects(
        "not_a_number",
        |m| set(m, 0, "offset", "-8"),
        &["'w1'", "not a byte count"],
    );
    rejects(
        "no_location",
        |m| {
            let t = &mut m.graph.as_mut().unwrap().initializer[0];
            t.external_data.retain(|e| e.key != "location");
        },
        &["'w1'", "no location"],
    );
}
