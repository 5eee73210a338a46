//! Quantization of the trained NanoFlowNet on held-out pairs, the `nfc compile` / `nfc run BUILD`
//! command line, determinism, and bad calibration input.

mod common;

use std::path::{Path, PathBuf};

use nfc::io::InputNorm;
use nfc::quant::{self, calibrate, interp};
use nfc::report::flow;

const NORM: InputNorm = InputNorm {
    mean: 128.0,
    scale: 128.0,
};

/// A folder of symlinks to the given pairs (a calibration or evaluation set).
fn subset(pairs: &[PathBuf], name: &str) -> PathBuf {
    let d = common::temp_dir(name);
    for p in pairs {
        std::os::unix::fs::symlink(p.canonicalize().unwrap(), d.join(p.file_name().unwrap()))
            .unwrap();
    }
    d
}

fn sqnr(f: &[f32], q: &[f32]) -> f64 {
    let s: f64 = f.iter().map(|&a| (a as f64).powi(2)).sum();
    let n: f64 = f
        .iter()
        .zip(q)
        .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
        .sum();
    10.0 * (s / n).log10()
}

/// One way of quantizing, measured on one split.
struct Measured {
    /// mean output SQNR against the float model over the evaluation pairs
    db: f64,
    /// mean EPE of the quantized output
    epe: f64,
    /// tensors kept in int16
    int16: usize,
    /// the plan's estimate at the deployment budgets (cost model v2, int16 kernels at their
    /// rate)
    cycles: f64,
    /// the quantized graph's compute bound (cost model v2)
    bound: f64,
}

/// Cost model v2's compute bound of `q`: every kernel at its rate (int16 ones at theirs).
fn compute_bound(q: &quant::QGraph) -> f64 {
    let (_, geos) = nfc::plan::geometries(q).unwrap();
    geos.iter()
        .flatten()
        .map(|g| g.compute_cycles(&nfc::target::COST_MODEL_V2))
        .sum()
}

/// The methods compared: plain int8, equalized int8, automatic int16 (which the pipeline does
/// not equalize), and automatic int16 within a cycle budget of 1.35x the int8 plan's compute
/// bound: (name, equalize, automatic int16, cycle budget).
const METHODS: [(&str, bool, bool, Option<f64>); 4] = [
    ("int8", false, false, None),
    ("equalized int8", true, false, None),
    ("mixed", true, true, None),
    ("mixed <= 1.35x", true, true, Some(MAX_RATIO)),
];

/// The cycle budget of the last method, times the int8 plan's compute bound.
const MAX_RATIO: f64 = 1.35;

/// Calibrates on `calib`, evaluates on `eval`: per method, the float model's mean EPE, and the mean
/// SQNR with every tensor `--int16 auto` may promote in int16.
fn held_out(
    model: &Path,
    calib: &[PathBuf],
    eval: &[PathBuf],
    tag: &str,
) -> (Vec<Measured>, f64, f64) {
    let g = nfc::load_model(model, &Default::default()).unwrap();
    let cal = calibrate::load_samples(&subset(calib, &format!("{tag}-cal")), &g, NORM).unwrap();
    let ev = calibrate::load_samples(&subset(eval, &format!("{tag}-eval")), &g, NORM).unwrap();
    let floats: Vec<_> = ev
        .iter()
        .map(|s| {
            nfc::interp::run(&g, &s.inputs().unwrap())
                .unwrap()
                .remove(0)
        })
        .collect();
    let truths: Vec<_> = eval
        .iter()
        .map(|d| flow::read_flo(&d.join("flow_gt.flo")).unwrap())
        .collect();
    let epe = |t: &nfc::ir::Tensor, truth| {
        flow::epe(&flow::to_pixels(t, 160, 112).unwrap(), truth).unwrap()
    };
    let n = ev.len() as f64;
    let float_epe = floats
        .iter()
        .zip(&truths)
        .map(|(f, t)| epe(f, t))
        .sum::<f64>()
        / n;
    let target = nfc::target::Target::gap8_with(
        nfc::target::Budgets::DEPLOYMENT,
        nfc::target::COST_MODEL_V2.clone(),
    );
    // the ceiling of mixed precision: every tensor `--int16 auto` may promote in int16 (the
    // weights, the graph inputs and the tables' operands stay 8-bit)
    let ceiling = {
        let mut options = quant::QuantOptions {
            method: quant::Method::Percentile(99.99),
            input_norm: Some(NORM),
            int16: Default::default(),
        };
        for group in quant::mixed::eligible_groups(&g, &Default::default()) {
            options.int16.extend(group);
        }
        let (stats, patches) = calibrate::collect_with_patches(&g, &cal, true).unwrap();
        let (q, _) = quant::quantize(&g, &stats, &patches, &options).unwrap();
        ev.iter()
            .zip(&floats)
            .map(|(s, f)| {
                let codes = interp::run(&q, &s.inputs().unwrap()).unwrap();
                let d = interp::dequantize(&q, q.outputs[0], &codes[0]);
                sqnr(&f.to_f32_vec(), &d.to_f32_vec())
            })
            .sum::<f64>()
            / n
    };
    let measured = METHODS
        .iter()
        .map(|&(_, equalize, mixed, max_ratio)| {
            let req = nfc::pipeline::QuantRequest {
                options: quant::QuantOptions {
                    method: quant::Method::Percentile(99.99),
                    input_norm: Some(NORM),
                    int16: Default::default(),
                },
                int16_auto: mixed.then_some(None),
                target_sqnr: 31.0,
                data_aware: true,
                model_ranges: false,
                equalize,
                max_cycles: max_ratio.map(|r| nfc::pipeline::CycleLimit {
                    target: target.clone(),
                    plan: Default::default(),
                    max: nfc::pipeline::MaxCycles::TimesComputeBound(r),
                }),
            };
            let quantized = nfc::pipeline::quantize(&g, &cal, &req).unwrap();
            if let Some(c) = quantized.mixed.as_ref().and_then(|m| m.cycles.as_ref()) {
                eprintln!(
                    "  cycle budget {:.0} ({:.2}x the bound {:.0}): int8 {:.0}, all int16 {:.0}, chosen estimated {:.0}, planned {:.0}",
                    c.max, c.max / c.int8_compute_bound, c.int8_compute_bound, c.int8, c.all_int16, c.estimated, c.planned
                );
            }
            let q = quantized.qgraph;
            let (mut db, mut e) = (0.0, 0.0);
            for ((s, f), truth) in ev.iter().zip(&floats).zip(&truths) {
                let codes = interp::run(&q, &s.inputs().unwrap()).unwrap();
                let d = interp::dequantize(&q, q.outputs[0], &codes[0]);
                db += sqnr(&f.to_f32_vec(), &d.to_f32_vec());
                e += epe(&d, truth);
            }
            let plan = nfc::plan::plan(&q, &target, Default::default()).unwrap();
            Measured {
                db: db / n,
                epe: e / n,
                int16: q
                    .tensors
                    .iter()
                    .filter(|t| t.qtype == quant::QType::I16)
                    .count(),
                cycles: plan.totals.cycles_est,
                bound: compute_bound(&q),
            }
        })
        .collect::<Vec<_>>();
    (measured, float_epe, ceiling)
}

/// Calibrate on pairs 00-07 and evaluate on 08-15, and the other way round, with plain int8,
/// equalized int8, automatic int16, and automatic int16 within 1.35x the compute bound: mean
/// output SQNR against the float model, flow EPE against the float model's, and the plan's cycles
/// at the deployment budgets. Equalization must gain at least 1 dB on held-out pairs (it gains 1.9
/// and 1.5) and reach what 8-bit activations allow with float weights and a scale per channel
/// (21.99 / 24.48 against 20.53 / 23.74 dB); the budgeted choice's plan must hold the budget and
/// beat plain int8.
#[test]
fn held_out_sqnr_and_epe() {
    let Some(shared) = common::shared() else {
        return;
    };
    let model = shared.join("models/nanoflownet.onnx");
    let pairs = common::pairs(&shared);
    let (a, b) = pairs.split_at(8);
    for (tag, cal, ev) in [("a", a, b), ("b", b, a)] {
        let (m, float_epe, ceiling) = held_out(&model, cal, ev, tag);
        eprintln!(
            "calibrate on {} pairs from {}, evaluate on {} from {} (float EPE {float_epe:.3} px):",
            cal.len(),
            cal[0].file_name().unwrap().to_string_lossy(),
            ev.len(),
            ev[0].file_name().unwrap().to_string_lossy(),
        );
        for ((name, ..), r) in METHODS.iter().zip(&m) {
            eprintln!(
                "  {name:18} SQNR {:.2} dB, EPE {:.3} px, {} int16 tensors, {:.0} cycles ({:.2}x the int8 graph's compute bound, {:.2}x its plan)",
                r.db,
                r.epe,
                r.int16,
                r.cycles,
                r.cycles / m[0].bound,
                r.cycles / m[0].cycles
            );
        }
        assert!(
            m[1].db >= m[0].db + 1.0,
            "split {tag}: equalized {:.2} dB, plain {:.2} dB",
            m[1].db,
            m[0].db
        );
        // automatic int16 gets near what int16 can give at all
        eprintln!("  every eligible tensor in int16: {ceiling:.2} dB");
        assert!(
            m[2].db >= ceiling - 1.5,
            "split {tag}: automatic int16 {:.2} dB, every eligible tensor in int16 {ceiling:.2} dB",
            m[2].db
        );
        // what 8-bit activations at static scales allow at all, with float weights, in
        // onnxruntime: nfc's equalized int8, int8 weights included, is at least that bound with
        // one scale per channel
        if let Some(bound) = static_int8_bound(&model, cal, ev, tag) {
            eprintln!(
                "  8-bit activations, float weights (onnxruntime): {:.2} dB per tensor, {:.2} dB per channel",
                bound.0, bound.1
            );
            assert!(
                m[1].db >= bound.1,
                "split {tag}: equalized int8 {:.2} dB below the per-channel bound {:.2} dB",
                m[1].db,
                bound.1
            );
        }
        assert!(
            m[2].db >= 25.0,
            "split {tag}: mean output SQNR {:.2} dB < 25 dB",
            m[2].db
        );
        assert!(
            m[2].epe <= float_epe + 0.05,
            "split {tag}: EPE {:.3} vs float {float_epe:.3}",
            m[2].epe,
        );
        // the cycle budget holds for the plan, or the int8 plan is over it already and no
        // tensor is bought (the compile warns); the int16 it buys is worth its cycles: at least
        // the plain int8 SQNR
        let budget = MAX_RATIO * m[0].bound * (1.0 + 1e-9);
        assert!(
            m[3].cycles <= budget || (m[3].int16 == 0 && m[1].cycles > budget),
            "split {tag}: {:.0} cycles over {MAX_RATIO}x the bound {:.0} with {} int16 tensors",
            m[3].cycles,
            m[0].bound,
            m[3].int16
        );
        assert!(
            m[3].db >= m[0].db,
            "split {tag}: within the budget {:.2} dB, plain int8 {:.2} dB",
            m[3].db,
            m[0].db
        );
    }
}

/// `tests/quantization/static_int8_bound.py` on one split: the mean output SQNR of the float
/// model with every activation rounded to 8 bits at static scales from `calib`, over `eval`, with
/// one scale per tensor and one per channel (None where there is no Python reference).
fn static_int8_bound(
    model: &Path,
    calib: &[PathBuf],
    eval: &[PathBuf],
    tag: &str,
) -> Option<(f64, f64)> {
    let py = common::python()?;
    let run = std::process::Command::new(py)
        .arg(common::root().join("tests/quantization/static_int8_bound.py"))
        .arg(model)
        .arg(subset(calib, &format!("{tag}-bound-cal")))
        .arg(subset(eval, &format!("{tag}-bound-eval")))
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "static_int8_bound.py: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let db = |what: &str| -> f64 {
        out.lines()
            .find_map(|l| l.strip_prefix(what))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("static_int8_bound.py printed no '{what}' line: {out}"))
    };
    Some((db("per-tensor "), db("per-channel ")))
}

/// A small model and a one-sample calibration set that ship with the repo.
fn example() -> (PathBuf, PathBuf) {
    (
        common::root().join("examples/nanoflownet-s.onnx"),
        common::root().join("examples/frames"),
    )
}

/// Range equalization leaves the float graph's outputs as they were (up to f32 rounding) and
/// never lowers the output SQNR by more than 0.2 dB: on NanoFlowNet-s (random weights, its one
/// shipped sample) and on the trained NanoFlowNet (16 shared pairs), where it must gain 0.8 dB
/// (it gains 0.95: the exponent is chosen on the first 8 pairs).
#[test]
fn equalization_keeps_the_float_outputs_and_gains() {
    let (model, frames) = example();
    let mut cases = vec![("NanoFlowNet-s", model, frames, 0.0)];
    if let Some(shared) = common::shared() {
        cases.push((
            "NanoFlowNet",
            shared.join("models/nanoflownet.onnx"),
            shared.join("data/pairs"),
            0.8,
        ));
    }
    for (name, model, frames, min_gain) in cases {
        let g = nfc::load_model(&model, &Default::default()).unwrap();
        let samples = calibrate::load_samples(&frames, &g, NORM).unwrap();
        common::assert_equalization(name, &g, &samples, Some(NORM), min_gain);
    }
}

#[test]
fn compile_is_deterministic_and_run_build_matches_the_interpreter() {
    let (model, frames) = example();
    let dir = common::temp_dir("determinism");
    let (b1, b2) = (dir.join("b1"), dir.join("b2"));
    for b in [&b1, &b2] {
        let (code, out, err) = common::nfc(&[
            "compile",
            model.to_str().unwrap(),
            "-o",
            b.to_str().unwrap(),
            "--calib",
            frames.to_str().unwrap(),
            "--input-norm",
            "128,128",
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("output SQNR"), "{out}");
    }
    let j1 = std::fs::read(b1.join("model.nfc.json")).unwrap();
    assert!(
        j1 == std::fs::read(b2.join("model.nfc.json")).unwrap(),
        "model.nfc.json differs between two runs"
    );
    assert!(
        std::fs::read(b1.join("quant.txt")).unwrap()
            == std::fs::read(b2.join("quant.txt")).unwrap()
    );
    // nfc run BUILD (the build remembers --input-norm) equals the library's integer interpreter
    let out = dir.join("q.npy");
    let raw = dir.join("raw.npy");
    let f0 = format!("frame0={}", frames.join("frame0.pgm").display());
    let f1 = format!("frame1={}", frames.join("frame1.pgm").display());
    let (raw_dump, float_dump) = (dir.join("raw-dump"), dir.join("float-dump"));
    let runs = [
        (b1.as_path(), &out, None),
        (
            b1.as_path(),
            &raw,
            Some(["--raw", "--dump", raw_dump.to_str().unwrap()]),
        ),
    ];
    for (m, o, extra) in runs {
        let mut args = vec![
            "run",
            m.to_str().unwrap(),
            "--input",
            &f0,
            "--input",
            &f1,
            "-o",
            o.to_str().unwrap(),
        ];
        args.extend(extra.iter().flatten());
        let (code, _, err) = common::nfc(&args);
        assert_eq!(code, 0, "{err}");
    }
    // a build's inputs are fixed: the model's import options are an error, not ignored
    let (code, _, err) = common::nfc(&[
        "run",
        b1.to_str().unwrap(),
        "--input",
        &f0,
        "--input",
        &f1,
        "-o",
        out.to_str().unwrap(),
        "--input-names",
        "a,b",
    ]);
    assert_ne!(code, 0);
    assert!(
        err.contains("--input-names apply to a model file") && err.contains("nfc compile"),
        "{err}"
    );
    let float_out = dir.join("f.npy");
    let (code, _, err) = common::nfc(&[
        "run",
        model.to_str().unwrap(),
        "--input",
        &f0,
        "--input",
        &f1,
        "--input-norm",
        "128,128",
        "-o",
        float_out.to_str().unwrap(),
        "--dump",
        float_dump.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let q = quant::QGraph::load(&b1.join("model.nfc.json")).unwrap();
    let g = nfc::load_model(&model, &Default::default()).unwrap();
    let sample = calibrate::load_samples(&frames, &g, NORM).unwrap();
    let codes = interp::run(&q, &sample[0].inputs().unwrap())
        .unwrap()
        .remove(0);
    let raw_t = nfc::io::npy::read(&raw).unwrap();
    assert_eq!(
        raw_t.to_i64_vec(),
        codes.iter().map(|&c| c as i64).collect::<Vec<_>>()
    );
    // the build's dump: every layer's output codes, under the file name the float model's
    // dump gives the same value
    let names = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    };
    let dumped = names(&raw_dump);
    assert_eq!(dumped.len(), q.layers.len(), "{dumped:?}");
    let float_names = names(&float_dump);
    assert!(
        dumped.iter().all(|n| float_names.contains(n)),
        "{dumped:?} against {float_names:?}"
    );
    let mut every = Vec::new();
    interp::run_codes(
        &q,
        (0..q.inputs.len())
            .map(|k| interp::quantize_input(&q, k, &sample[0].inputs().unwrap()[k]).unwrap())
            .collect(),
        |id, y| every.push((id, y.to_vec())),
    )
    .unwrap();
    for (id, y) in every {
        let file = raw_dump.join(format!("{}.npy", q.tensors[id].name));
        assert_eq!(
            nfc::io::npy::read(&file).unwrap().to_i64_vec(),
            y.iter().map(|&c| c as i64).collect::<Vec<_>>(),
            "{}",
            file.display()
        );
    }
    let deq = nfc::io::npy::read(&out).unwrap();
    assert_eq!(
        deq.to_f32_vec(),
        interp::dequantize(&q, q.outputs[0], &codes).to_f32_vec()
    );
    // and it is close to the float model
    let f = nfc::interp::run(&g, &sample[0].inputs().unwrap())
        .unwrap()
        .remove(0);
    let db = sqnr(&f.to_f32_vec(), &deq.to_f32_vec());
    assert!(
        db > 12.0,
        "NanoFlowNet-s (random weights) calibrated on its own sample: {db:.1} dB"
    );
}

/// The compile summary gives an evaluation set's output SQNR both ways, pooled and as the mean
/// of the samples' own, and the mean is the figure `nfc verify` prints for the same samples (on
/// three shared pairs of unlike signal, where the two differ).
#[test]
fn the_summary_and_verify_agree_on_the_mean_sqnr() {
    let Some(shared) = common::shared() else {
        return;
    };
    let (model, frames) = example();
    let pairs = common::pairs(&shared);
    let chosen = [pairs[0].clone(), pairs[4].clone(), pairs[8].clone()];
    let eval = subset(&chosen, "summary-eval");
    let build = common::temp_dir("summary").join("b");
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        frames.to_str().unwrap(),
        "--eval",
        eval.to_str().unwrap(),
        "--input-norm",
        "128,128",
    ]);
    assert_eq!(code, 0, "{err}");
    let figure = |text: &str, before: &str, after: &str| -> String {
        let at = text
            .find(before)
            .unwrap_or_else(|| panic!("no '{before}' in {text}"))
            + before.len();
        text[at..].split(after).next().unwrap().to_string()
    };
    let eval_part = figure(&out, "on the calibration set", "\n");
    let pooled = figure(&eval_part, ", ", " dB on the evaluation set");
    let mean = figure(&eval_part, "evaluation set (mean per sample ", " dB)");
    let (code, verified, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        eval.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{verified}{err}");
    assert_eq!(
        figure(&verified, "mean SQNR ", " dB"),
        mean,
        "{out}{verified}"
    );
    assert_ne!(pooled, mean, "{out}");
}

#[test]
fn bad_calibration_input() {
    let (model, frames) = example();
    let m = model.to_str().unwrap();
    let dir = common::temp_dir("badcal");
    let build = dir.join("b");
    let b = build.to_str().unwrap();
    let compile = |calib: &Path| {
        common::nfc(&[
            "compile",
            m,
            "-o",
            b,
            "--calib",
            calib.to_str().unwrap(),
            "--input-norm",
            "128,128",
        ])
    };
    // missing folder
    let (code, _, err) = compile(&dir.join("nope"));
    assert_eq!(code, 2);
    assert!(err.contains("nope"), "{err}");
    // empty folder
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, _, err) = compile(&empty);
    assert_eq!(code, 2);
    assert!(err.contains("no samples"), "{err}");
    // a sample missing an input
    let partial = dir.join("partial/s0");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::copy(frames.join("frame0.pgm"), partial.join("frame0.pgm")).unwrap();
    let (code, _, err) = compile(&dir.join("partial"));
    assert_eq!(code, 2);
    assert!(err.contains("frame1"), "{err}");
    // wrong image size
    let small = dir.join("small/s0");
    std::fs::create_dir_all(&small).unwrap();
    for f in ["frame0", "frame1"] {
        std::fs::write(small.join(format!("{f}.pgm")), b"P5\n4 2\n255\n01234567").unwrap();
    }
    let (code, _, err) = compile(&dir.join("small"));
    assert_eq!(code, 2);
    assert!(err.contains("4x2") && err.contains("160x112"), "{err}");
    assert!(
        !build.join("model.nfc.json").exists(),
        "a failed compile left a build behind"
    );
    // unknown --int16 name
    let (code, _, err) = common::nfc(&[
        "compile",
        m,
        "-o",
        b,
        "--calib",
        frames.to_str().unwrap(),
        "--int16",
        "nosuch",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("nosuch"), "{err}");
    // a damaged build
    std::fs::create_dir_all(&build).unwrap();
    std::fs::write(build.join("model.nfc.json"), b"{\"format\": 1}").unwrap();
    let (code, _, err) = common::nfc(&["run", b, "--input", "frame0=x.pgm", "-o", "o.npy"]);
    assert_eq!(code, 2);
    assert!(err.contains("model.nfc.json"), "{err}");
}

#[test]
fn a_tensor_that_is_constant_zero_warns_and_falls_back() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("zero", 13, "test");
    w.input("x", &[1, 1, 4, 4]);
    w.init_f32("w", &[2, 1, 1, 1], &[1.0, -1.0]);
    w.init_f32("zero", &[1], &[0.0]);
    w.node(
        "Conv",
        "conv",
        &["x", "w"],
        &["c"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node("Mul", "mul", &["c", "zero"], &["z"], &[]);
    w.node("Add", "add", &["c", "z"], &["y"], &[]);
    w.output("y", &[1, 2, 4, 4]);
    let dir = common::temp_dir("zero");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    let sample = dir.join("cal/s0");
    std::fs::create_dir_all(&sample).unwrap();
    let data: Vec<u8> = (0..16)
        .flat_map(|i| (i as f32 / 4.0 - 2.0).to_le_bytes())
        .collect();
    std::fs::write(
        sample.join("x.npy"),
        nfc::io::npy::encode(&[1, 1, 4, 4], nfc::io::npy::NpyType::F32, &data),
    )
    .unwrap();
    let (code, _, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        dir.join("b").to_str().unwrap(),
        "--calib",
        dir.join("cal").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("warning") && err.contains("constant zero"),
        "{err}"
    );
    let q = quant::QGraph::load(&dir.join("b/model.nfc.json")).unwrap();
    assert!(
        q.tensors
            .iter()
            .all(|t| t.scale > 0.0 && t.scale.is_finite())
    );
}

/// A convolution whose input all but vanishes on the calibration set (an untrained network's
/// activations can: torchvision's GoogLeNet, Inception v3 and LR-ASPP with random weights reach
/// 1e-9 to 1e-11): its output is its bias, which at the input's step would be more codes than
/// the int32 bias holds (it was clamped, and Inception v3's classifier computed -0.03 dB). The
/// weights take a coarser step instead, the output is the bias, bit-exact, and a warning names
/// the layer, the vanishing input and what to check.
#[test]
fn a_vanishing_input_keeps_the_bias_and_is_named() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("vanishing", 13, "test");
    w.input("x", &[1, 1, 4, 4]);
    w.init_f32("tiny", &[1], &[1e-12]);
    w.init_f32("w", &[2, 1, 1, 1], &[0.5, -0.5]);
    w.init_f32("b", &[2], &[0.25, -0.125]);
    w.node("Mul", "fade", &["x", "tiny"], &["t"], &[]);
    w.node(
        "Conv",
        "head",
        &["t", "w", "b"],
        &["y"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.output("y", &[1, 2, 4, 4]);
    let dir = common::temp_dir("vanishing");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    let sample = dir.join("cal/s0");
    std::fs::create_dir_all(&sample).unwrap();
    let x = nfc::ir::Tensor::f32(
        vec![1, 1, 4, 4],
        (0..16).map(|i| i as f32 / 8.0 - 1.0).collect(),
    );
    nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
    let build = dir.join("b");
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        dir.join("cal").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    for needle in [
        "warning",
        "layer 'head'",
        "input 't'",
        "all but zero",
        "2 of 2 output channels",
        "check that the samples",
    ] {
        assert!(err.contains(needle), "lacks '{needle}': {err}");
    }
    // the output is the bias, to the output's step (0.25 / 127): 0.25 and -0.125 exactly
    assert!(
        out.contains("output SQNR") && !out.contains("output SQNR -"),
        "{out}"
    );
    let q = quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let codes = quant::interp::run(&q, std::slice::from_ref(&x)).unwrap();
    let y = quant::interp::dequantize(&q, q.outputs[0], &codes[0]);
    let step = q.tensors[q.outputs[0]].scale as f32;
    for (i, v) in y.to_f32_vec().iter().enumerate() {
        let want = if i < 16 { 0.25 } else { -0.125 };
        assert!((v - want).abs() <= step, "element {i}: {v} against {want}");
    }
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        dir.join("cal").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("bit-exact"), "{out}");
}

/// A tensor may be int16 only where every reader's int32 sums hold int16 codes: into a 1x1
/// convolution over 1024 channels of equal weights (1024 x 127 x 2^15 > 2^31) it may not, so
/// `--int16 auto` leaves it in 8 bits and takes the one before it, and asking for it by name
/// is an error naming the layer, the tensor and what to do (one rule, `ops::int16_input_fits`).
#[test]
fn int16_only_where_the_sums_hold_it() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("wide", 13, "test");
    w.input("x", &[1, 4, 4, 4]);
    let spread: Vec<f32> = (0..1024 * 4)
        .map(|i| ((i * 37 % 17) as f32 - 8.0) / 8.0)
        .collect();
    w.init_f32("w1", &[1024, 4, 1, 1], &spread);
    w.init_f32("w2", &[2, 1024, 1, 1], &vec![0.01; 2 * 1024]);
    let pw = [("kernel_shape", Attr::Ints(vec![1, 1]))];
    w.node("Conv", "expand", &["x", "w1"], &["e"], &pw);
    w.node("Conv", "reduce", &["e", "w2"], &["y0"], &pw);
    w.node("Conv", "head", &["y0", "w2_head"], &["y"], &pw);
    w.init_f32("w2_head", &[2, 2, 1, 1], &[1.0, -0.5, 0.25, 1.0]);
    w.output("y", &[1, 2, 4, 4]);
    let dir = common::temp_dir("wide");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    for s in 0..2 {
        let sample = dir.join(format!("cal/s{s}"));
        std::fs::create_dir_all(&sample).unwrap();
        let x = nfc::ir::Tensor::f32(
            vec![1, 4, 4, 4],
            (0..64)
                .map(|i| ((i * 7 + s * 3) % 13) as f32 / 6.0 - 1.0)
                .collect(),
        );
        nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
    }
    let calib = dir.join("cal");
    let compile = |extra: &[&str]| {
        let build = dir.join(format!("b{}", extra.len()));
        let mut args = vec![
            "compile",
            model.to_str().unwrap(),
            "-o",
            build.to_str().unwrap(),
            "--calib",
            calib.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        (common::nfc(&args), build)
    };
    let ((code, _, err), _) = compile(&["--int16", "e"]);
    assert_eq!(code, 2, "{err}");
    for needle in [
        "'reduce'",
        "input 'e' cannot be int16",
        "keep 'e' in 8 bits",
    ] {
        assert!(err.contains(needle), "lacks '{needle}': {err}");
    }
    let ((code, _, err), build) = compile(&["--int16", "auto", "--target-sqnr", "90"]);
    assert_eq!(code, 0, "{err}");
    let q = quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let qtype = |name: &str| {
        q.tensors
            .iter()
            .find(|t| t.name == name)
            .map(|t| t.qtype)
            .unwrap()
    };
    assert_eq!(
        qtype("e"),
        quant::QType::I8,
        "the wide sums' input stays 8-bit"
    );
    assert_eq!(qtype("y0"), quant::QType::I16, "the narrow one is promoted");
}

/// A fully connected layer over a large flattened image (262,144 taps of equal weights, an
/// input of ones): at its weights' fine step its int32 sums reach 2^32 and wrapped (the output
/// was -0.14 dB, and `nfc compile` exit 0). The weights take the coarser step at which the sums
/// hold every input, the layer warns, and the output is right and bit-exact.
#[test]
fn long_sums_take_a_coarser_weight_step() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let n = 256 * 32 * 32;
    let mut w = ModelWriter::new("longfc", 13, "test");
    w.input("x", &[1, 256, 32, 32]);
    let weights: Vec<f32> = (0..2 * n)
        .map(|i| if i >= n && i % 2 == 0 { -0.01 } else { 0.01 })
        .collect();
    w.init_f32("w", &[2, n], &weights);
    w.node("Flatten", "flat", &["x"], &["f"], &[]);
    w.node(
        "Gemm",
        "fc",
        &["f", "w"],
        &["y"],
        &[("transB", Attr::Int(1))],
    );
    w.output("y", &[1, 2]);
    let dir = common::temp_dir("longfc");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    for (s, fill) in [(0, 1.0f32), (1, -0.5)] {
        let sample = dir.join(format!("cal/s{s}"));
        std::fs::create_dir_all(&sample).unwrap();
        let x = nfc::ir::Tensor::f32(vec![1, 256, 32, 32], vec![fill; n]);
        nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
    }
    let (build, calib) = (dir.join("b"), dir.join("cal"));
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    for needle in [
        "warning",
        "layer 'fc'",
        "262144 taps",
        "coarser weight steps",
    ] {
        assert!(err.contains(needle), "lacks '{needle}': {err}");
    }
    let q = quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let x = nfc::ir::Tensor::f32(vec![1, 256, 32, 32], vec![1.0; n]);
    let codes = quant::interp::run(&q, std::slice::from_ref(&x)).unwrap();
    let y = quant::interp::dequantize(&q, q.outputs[0], &codes[0]).to_f32_vec();
    let step = q.tensors[q.outputs[0]].scale as f32;
    // 262,144 x 0.01, and the alternating row's 0
    for (got, want) in y.iter().zip([2621.44f32, 0.0]) {
        assert!((got - want).abs() <= step, "{got} against {want}: {out}");
    }
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        calib.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("bit-exact"), "{out}");
}

/// Calibration runs its samples in parallel and gives bit-identical statistics (ranges,
/// histograms, the Gram matrices data-aware rounding uses) for any number of threads.
#[test]
fn calibration_is_the_same_on_any_number_of_threads() {
    let g = nfc::load_model(
        &common::root().join("examples/nanoflownet-s.onnx"),
        &Default::default(),
    )
    .unwrap();
    let frame = |k: usize| {
        let n = 112 * 160;
        nfc::ir::Tensor::f32(
            vec![1, 1, 112, 160],
            (0..n)
                .map(|i| (((i * (7 + k) + k * 31) % 251) as f32 - 125.0) / 128.0)
                .collect(),
        )
    };
    let samples: Vec<calibrate::Sample> = (0..11)
        .map(|k| {
            calibrate::Sample::new(format!("s{k}").into(), vec![frame(2 * k), frame(2 * k + 1)])
        })
        .collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (stats, convs) = calibrate::collect_with_patches(&g, &samples, true).unwrap();
            let ranges: Vec<Option<(u32, u32, Vec<u64>)>> = stats
                .into_iter()
                .map(|s| s.map(|s| (s.min.to_bits(), s.max.to_bits(), s.hist)))
                .collect();
            let grams: Vec<(usize, Vec<u64>, u64)> = convs
                .into_iter()
                .map(|(i, c)| {
                    let bits = c.gram.iter().chain(&c.mean).flatten().map(|v| v.to_bits());
                    (i, bits.collect(), c.count)
                })
                .collect();
            (ranges, grams)
        })
    };
    let one = run(1);
    assert!(one.0.iter().flatten().count() > 50 && one.1.len() > 20);
    for threads in [2, 3] {
        assert!(run(threads) == one, "{threads} threads differ from one");
    }
}

/// `--max-cycles` on NanoFlowNet-s: the plan stays within the budget and the int16 it buys
/// raises the output SQNR over int8 alone; a budget below the int8 plan warns and keeps every
/// tensor 8-bit; without `--int16 auto`, or as `0x`, it is an error that says what to give.
#[test]
fn max_cycles_holds_the_plan_within_the_budget() {
    let (model, frames) = example();
    let dir = common::temp_dir("max-cycles");
    let compile = |out: &str, extra: &[&str]| {
        let b = dir.join(out);
        let mut args = vec![
            "compile",
            model.to_str().unwrap(),
            "-o",
            b.to_str().unwrap(),
            "--calib",
            frames.to_str().unwrap(),
            "--input-norm",
            "128,128",
        ];
        args.extend(extra);
        (common::nfc(&args), b)
    };
    let sqnr = |out: &str| -> f64 {
        let at = out
            .find("output SQNR ")
            .expect("output SQNR in the summary")
            + 12;
        out[at..].split(' ').next().unwrap().parse().unwrap()
    };
    let ((code, int8_out, err), _) = compile("int8", &[]);
    assert_eq!(code, 0, "{err}");
    // (cost model v2.4 prices NanoFlowNet-s's int8 plan at 1.60x the compute bound, 1.53x
    // before it paid each line of a 2-D L3 transfer, so 1.7x leaves room to buy int16)
    let ((code, out, err), b) = compile("budget", &["--int16", "auto", "--max-cycles", "1.7x"]);
    assert_eq!(code, 0, "{err}");
    let quant = std::fs::read_to_string(b.join("quant.txt")).unwrap();
    let line = quant
        .lines()
        .find(|l| l.starts_with("cycle budget (--max-cycles) "))
        .unwrap_or_else(|| panic!("{quant}"));
    let max: f64 = line["cycle budget (--max-cycles) ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("report.json")).unwrap()).unwrap();
    let cycles = report["totals"]["cycles_est"].as_f64().unwrap();
    assert!(cycles <= max, "planned {cycles} over the budget {max}");
    let q = quant::QGraph::load(&b.join("model.nfc.json")).unwrap();
    assert!(
        q.tensors.iter().any(|t| t.qtype == quant::QType::I16),
        "1.7x buys some int16: {quant}"
    );
    // a group that widens a convolution is never free: the price of a tensor that a fused
    // depthwise layer reads is carried by the row of the layer it is fused into (it was 0, and
    // NanoFlowNet-s's choice has such a tensor: relu_60_out, read by conv_61)
    let mut priced = 0;
    for l in quant.lines().filter(|l| l.starts_with("  int16 ")) {
        let names: Vec<&str> = l["  int16 ".len()..]
            .split_whitespace()
            .next()
            .unwrap()
            .split(',')
            .collect();
        let cycles: f64 = l
            .rsplit("bytes, ")
            .next()
            .and_then(|c| c.split(' ').next())
            .and_then(|c| c.parse().ok())
            .unwrap_or_else(|| panic!("no cycles in: {l}"));
        let widens_a_conv = q.layers.iter().any(|layer| {
            matches!(layer.op, quant::QOp::Conv { .. })
                && layer
                    .inputs
                    .iter()
                    .any(|&i| names.contains(&q.tensors[i].name.as_str()))
        });
        if widens_a_conv {
            assert!(cycles > 0.0, "priced at no cycles: {l}");
            priced += 1;
        }
    }
    assert!(priced > 0, "no chosen group widens a convolution: {quant}");
    assert!(
        sqnr(&out) > sqnr(&int8_out),
        "within the budget {out}; int8 {int8_out}"
    );
    // below what the int8 plan needs: a warning, and int8
    let ((code, _, err), b) = compile("tight", &["--int16", "auto", "--max-cycles", "1.0x"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("is below what the plan needs"), "{err}");
    let q = quant::QGraph::load(&b.join("model.nfc.json")).unwrap();
    assert!(q.tensors.iter().all(|t| t.qtype != quant::QType::I16));
    let ((code, _, err), _) = compile("no-auto", &["--max-cycles", "1.6x"]);
    assert_ne!(code, 0);
    assert!(err.contains("give --int16 auto too"), "{err}");
    let ((code, _, err), _) = compile("zero", &["--int16", "auto", "--max-cycles", "0x"]);
    assert_ne!(code, 0);
    assert!(err.contains("not a positive ratio"), "{err}");
}

/// A detection head as YOLOX writes it: box regressions (a 1x1 convolution, about [-2.6, 3.4])
/// concatenated with a score (a Sigmoid). Compiled with `extra` flags on samples in [-1, 1];
/// returns the output SQNR of the integer interpreter against the float model over the
/// calibration samples and `nfc compile`'s stderr.
fn concat_head_sqnr(score_op: &str, input_in_concat: bool, extra: &[&str]) -> (f64, String) {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("head", 13, "test");
    w.input("x", &[1, 1, 8, 8]);
    w.init_f32("wb", &[2, 1, 1, 1], &[3.0, -2.0]);
    w.init_f32("bb", &[2], &[0.4, 0.6]);
    w.init_f32("ws", &[1, 1, 1, 1], &[4.0]);
    w.init_f32("bs", &[1], &[0.0]);
    let k = [("kernel_shape", Attr::Ints(vec![1, 1]))];
    w.node("Conv", "box", &["x", "wb", "bb"], &["box"], &k);
    w.node("Conv", "logit", &["x", "ws", "bs"], &["logit"], &k);
    w.node(score_op, "score", &["logit"], &["score"], &[]);
    let mut parts = vec!["box", "score"];
    if input_in_concat {
        parts.push("x");
    }
    w.node("Concat", "cat", &parts, &["y"], &[("axis", Attr::Int(1))]);
    w.output("y", &[1, parts.len() + 1, 8, 8]);
    let dir = common::temp_dir(&format!("head-{score_op}-{input_in_concat}"));
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    let mut samples = Vec::new();
    for s in 0..4 {
        let sample = dir.join(format!("cal/s{s}"));
        std::fs::create_dir_all(&sample).unwrap();
        let x = nfc::ir::Tensor::f32(
            vec![1, 1, 8, 8],
            (0..64)
                .map(|i| ((i * 37 + s * 11) % 64) as f32 / 32.0 - 1.0)
                .collect(),
        );
        nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
        samples.push(x);
    }
    let (build, cal) = (dir.join("b"), dir.join("cal"));
    let mut args = vec![
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        cal.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = common::nfc(&args);
    assert_eq!(code, 0, "{err}");
    let g = nfc::load_model(&model, &Default::default()).unwrap();
    let q = quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let (mut f, mut d) = (Vec::new(), Vec::new());
    for x in &samples {
        let codes = quant::interp::run(&q, std::slice::from_ref(x)).unwrap();
        d.extend(quant::interp::dequantize(&q, q.outputs[0], &codes[0]).to_f32_vec());
        f.extend(nfc::interp::run(&g, std::slice::from_ref(x)).unwrap()[0].to_f32_vec());
    }
    let (code, out, verr) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{verr}");
    assert!(out.contains("bit-exact"), "{out}");
    (sqnr(&f, &d), err)
}

/// The clipping class (issue 40): a fixed scale (a Sigmoid's 1/255, uint8) was imposed on its
/// whole tie group, so a Concat of a Sigmoid and box regressions clipped the boxes to [0, 1]
/// (1.2 dB, exit 0, verify bit-exact). The group now takes its members' ranges and the Sigmoid's
/// table writes its codes at the group's scale.
#[test]
fn a_sigmoid_in_a_concat_does_not_clip_the_other_inputs() {
    let (db, err) = concat_head_sqnr("Sigmoid", false, &[]);
    eprintln!("sigmoid-in-concat SQNR {db:.2} dB");
    assert!(db > 30.0, "Sigmoid in a Concat: {db:.1} dB\n{err}");
    // the same graph with a table that never had a fixed scale (HardSigmoid) is as good
    let (hard, _) = concat_head_sqnr("HardSigmoid", false, &[]);
    eprintln!("hardsigmoid-in-concat SQNR {hard:.2} dB");
    assert!(
        hard > 30.0 && (db - hard).abs() < 6.0,
        "{db:.1} against {hard:.1} dB"
    );
}

/// The same class through a graph input: under `--input-norm 128,128` an input's codes are the
/// camera bytes (scale 1/128), and a Concat of that input with wider tensors clipped them to
/// [-1, 1]. The input is quantized from calibration instead, with a warning that names it.
#[test]
fn an_input_at_a_fixed_scale_in_a_concat_does_not_clip_the_other_inputs() {
    let (db, err) = concat_head_sqnr("Sigmoid", true, &["--input-norm", "128,128"]);
    eprintln!("input-in-concat SQNR {db:.2} dB");
    assert!(db > 30.0, "input in a Concat: {db:.1} dB\n{err}");
    for needle in ["warning", "input 'x'", "quantized from calibration"] {
        assert!(err.contains(needle), "lacks '{needle}': {err}");
    }
}

/// The reported error covers every output (issue 40: a hand-landmark model reported output 0's
/// 26.6 dB while its others were at 8.8 to 18.2): on a graph with two outputs of different
/// error, the compile summary, quant.txt and `nfc verify` give each output's SQNR and all outputs
/// pooled (which lies between them), so no output hides behind output 0.
#[test]
fn every_output_is_reported_and_pooled() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("two_heads", 13, "test");
    w.input("x", &[1, 1, 8, 8]);
    w.init_f32("wa", &[2, 1, 1, 1], &[1.0, -0.5]);
    w.init_f32("ba", &[2], &[0.0, 0.1]);
    w.init_f32("wb", &[1, 1, 1, 1], &[40.0]);
    w.init_f32("bb", &[1], &[0.0]);
    let k = [("kernel_shape", Attr::Ints(vec![1, 1]))];
    w.node("Conv", "clean", &["x", "wa", "ba"], &["clean"], &k);
    w.node("Conv", "steep", &["x", "wb", "bb"], &["logit"], &k);
    w.node("Sigmoid", "gate", &["logit"], &["gate"], &[]);
    w.output("clean", &[1, 2, 8, 8]);
    w.output("gate", &[1, 1, 8, 8]);
    let dir = common::temp_dir("two-heads");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    for s in 0..3 {
        let sample = dir.join(format!("cal/s{s}"));
        std::fs::create_dir_all(&sample).unwrap();
        let x = nfc::ir::Tensor::f32(
            vec![1, 1, 8, 8],
            (0..64)
                .map(|i| ((i * 13 + s * 7) % 64) as f32 / 32.0 - 1.0)
                .collect(),
        );
        nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
    }
    let (build, cal) = (dir.join("b"), dir.join("cal"));
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let figure = |text: &str, name: &str| -> f64 {
        let at = text
            .find(&format!("'{name}' "))
            .unwrap_or_else(|| panic!("'{name}' in {text}"));
        text[at + name.len() + 3..]
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches([',', ')', ';'])
            .parse()
            .unwrap()
    };
    assert!(
        out.contains("over all 2 outputs on the calibration set"),
        "{out}"
    );
    let (clean, gate) = (figure(&out, "clean"), figure(&out, "gate"));
    let pooled: f64 = out
        .split("output SQNR ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("the pooled figure");
    assert!(
        (clean - gate).abs() > 3.0,
        "clean {clean} dB, gate {gate} dB: {out}"
    );
    assert!(
        pooled >= clean.min(gate) && pooled <= clean.max(gate),
        "pooled {pooled} dB outside {clean}..{gate}: {out}"
    );
    let quant = std::fs::read_to_string(build.join("quant.txt")).unwrap();
    assert!(quant.contains("per output 'clean'"), "{quant}");
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("over all outputs (per output 'clean'"),
        "{out}"
    );
    assert!(out.contains("'gate' "), "{out}");
}

/// A channel whose weights all but vanish (1.2e-34 in a shipped OCR model; 3.7e-18 after a
/// BatchNorm fold) made its rescale factor underflow and stopped the compile; such a channel
/// cannot move an output code, so it is compiled as a zero-weight channel (its output the bias
/// alone) with a warning naming the layer and the count, bit-exact, and the other channels keep
/// their weights.
#[test]
fn near_dead_channels_compile_as_zero_weight_channels() {
    use nfc::onnx::write::{Attr, ModelWriter};
    let mut w = ModelWriter::new("dead", 13, "test");
    w.input("x", &[1, 2, 4, 4]);
    w.init_f32(
        "w",
        &[3, 2, 1, 1],
        &[0.5, -0.25, 1.2e-34, -3.0e-35, 0.75, 0.5],
    );
    w.init_f32("b", &[3], &[0.1, 0.0, -0.2]);
    w.node(
        "Conv",
        "head",
        &["x", "w", "b"],
        &["y"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.output("y", &[1, 3, 4, 4]);
    let dir = common::temp_dir("dead-channels");
    let model = dir.join("m.onnx");
    std::fs::write(&model, w.to_bytes()).unwrap();
    let sample = dir.join("cal/s0");
    std::fs::create_dir_all(&sample).unwrap();
    let x = nfc::ir::Tensor::f32(
        vec![1, 2, 4, 4],
        (0..32).map(|i| (i as f32 / 16.0) - 1.0).collect(),
    );
    nfc::io::npy::write_f32(&sample.join("x.npy"), &x).unwrap();
    let (build, cal) = (dir.join("b"), dir.join("cal"));
    let (code, _, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    for needle in [
        "layer 'head'",
        "1 of 3 output channels",
        "zero-weight channels",
        "1.2e-34",
    ] {
        assert!(err.contains(needle), "lacks '{needle}': {err}");
    }
    let q = quant::QGraph::load(&build.join("model.nfc.json")).unwrap();
    let codes = quant::interp::run(&q, std::slice::from_ref(&x)).unwrap();
    let y = quant::interp::dequantize(&q, q.outputs[0], &codes[0]).to_f32_vec();
    let step = q.tensors[q.outputs[0]].scale as f32;
    for (i, v) in y[16..32].iter().enumerate() {
        assert!(v.abs() <= step, "channel 1, element {i}: {v}");
    }
    let f = nfc::interp::run(&nfc::load_model(&model, &Default::default()).unwrap(), &[x])
        .unwrap()
        .remove(0)
        .to_f32_vec();
    assert!(sqnr(&f, &y) > 30.0, "{}", sqnr(&f, &y));
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
}
