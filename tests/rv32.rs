//! The rv32-qemu backend end to end: NanoFlowNet-s and the shared NanoFlowNet at the deployment
//! budgets run on one emulated RV32IMAC core (qemu-system-riscv32), bit-exact with the integer
//! interpreter on every output and intermediate tensor; the instruction counts are recorded in
//! the build's report and are identical from run to run.

mod common;

use std::path::{Path, PathBuf};

fn compile(model: &Path, build: &Path, calib: &Path) {
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "--input-norm",
        "128,128",
    ]);
    assert_eq!(code, 0, "compile {}: {out}{err}", model.display());
}

fn verify_rv32(build: &Path, samples: &Path, layers: bool) -> String {
    let mut args = vec![
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        samples.to_str().unwrap(),
        "--backend",
        "rv32",
    ];
    if layers {
        args.push("--layers");
    }
    let (code, out, err) = common::nfc(&args);
    assert_eq!(
        code,
        0,
        "verify --backend rv32 {}: {out}{err}",
        build.display()
    );
    out
}

/// `nfc verify BUILD --inputs SAMPLES --backend rv32` with one environment variable set, which
/// must fail with nfc's usage exit code 2; returns what it printed on stderr.
fn failing_verify_rv32(build: &Path, samples: &Path, var: &str, value: &std::ffi::OsStr) -> String {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nfc"))
        .args(["verify", build.to_str().unwrap(), "--inputs"])
        .arg(samples)
        .args(["--backend", "rv32"])
        .env(var, value)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    err
}

/// A folder with the first two shared frame pairs (frames and ground truth only).
fn two_shared_pairs(shared: &Path) -> PathBuf {
    let two = common::temp_dir("rv32-pairs");
    for p in common::pairs(shared).into_iter().take(2) {
        let dst = two.join(p.file_name().unwrap());
        std::fs::create_dir_all(&dst).unwrap();
        for f in ["frame0.pgm", "frame1.pgm", "flow_gt.flo"] {
            std::fs::copy(p.join(f), dst.join(f)).unwrap();
        }
    }
    two
}

fn measurement(build: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(build.join("report.json")).unwrap();
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    report["rv32_instructions"].clone()
}

/// Runs `rv32/run` on one sample with --profile; returns the profile file's text.
fn profile(build: &Path, sample: &Path, out: &Path) -> String {
    let file = out.with_extension("profile");
    let run = std::process::Command::new(build.join("rv32/run"))
        .arg(sample)
        .arg(out)
        .arg("--raw")
        .arg("--profile")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::read_to_string(file).unwrap()
}

/// NanoFlowNet-s from the builder: every tensor exact on rv32 on its synthetic pair and on two
/// shared pairs, the counts in report.json and report.txt add up, and two runs of the same
/// build retire exactly the same instructions.
#[test]
fn nanoflownet_s_on_rv32_is_bit_exact_and_counted_repeatably() {
    if !common::rv32_tools() {
        return;
    }
    let root = common::root();
    let build = common::temp_dir("rv32-nfs");
    let frames = root.join("examples/frames");
    compile(&root.join("examples/nanoflownet-s.onnx"), &build, &frames);
    let out = verify_rv32(&build, &frames, true);
    assert!(out.contains("all 1 samples bit-exact"), "{out}");
    assert!(out.contains("intermediate tensors exact"), "{out}");

    let m = measurement(&build);
    let total = m["total"].as_u64().expect("rv32_instructions.total");
    let layers = m["layers"].as_array().unwrap();
    let kernels: u64 = layers.iter().map(|l| l["kernel"].as_u64().unwrap()).sum();
    let dma: u64 = layers.iter().map(|l| l["dma"].as_u64().unwrap()).sum();
    assert_eq!(kernels, m["kernels"].as_u64().unwrap());
    assert!(kernels > 0 && dma > 0 && kernels + dma <= total, "{m}");
    for l in layers {
        let cores: u64 = l["cores"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum();
        assert_eq!(cores, l["kernel"].as_u64().unwrap(), "{l}");
        // a layer with MACs did at least one instruction per MAC
        let macs = l["macs"].as_u64().unwrap();
        assert!(l["kernel"].as_u64().unwrap() >= macs, "{l}");
    }
    let text = std::fs::read_to_string(build.join("report.txt")).unwrap();
    assert!(text.contains("measured on rv32-qemu"), "{text}");
    assert!(text.contains("instr/MAC") && text.contains("not GAP8 cycles"));
    // verify again: the section is replaced, not appended, and the count is the same
    verify_rv32(&build, &frames, false);
    let text = std::fs::read_to_string(build.join("report.txt")).unwrap();
    assert_eq!(text.matches("measured on rv32-qemu").count(), 1);
    assert_eq!(measurement(&build)["total"].as_u64(), Some(total));

    // the same binary twice on the same sample: identical profiles, down to every core's share
    let work = common::temp_dir("rv32-nfs-runs");
    let a = profile(&build, &frames, &work.join("a.npy"));
    let b = profile(&build, &frames, &work.join("b.npy"));
    assert!(a.contains(&format!("total {total}")), "{a}");
    assert_eq!(
        a, b,
        "two runs of one build retired different instruction counts"
    );

    if let Some(shared) = common::shared() {
        let out = verify_rv32(&build, &two_shared_pairs(&shared), true);
        assert!(out.contains("all 2 samples bit-exact"), "{out}");
    }

    // a run that does not finish in time is stopped and reported, not waited for
    let err = failing_verify_rv32(&build, &frames, "NFC_RV32_TIMEOUT", "0.05".as_ref());
    assert!(err.contains("timed out"), "{err}");
}

/// The shared NanoFlowNet at the deployment budgets: two pairs bit-exact on rv32.
#[test]
fn shared_nanoflownet_on_rv32_is_bit_exact() {
    let Some(shared) = common::shared() else {
        return;
    };
    if !common::rv32_tools() {
        return;
    }
    let build = common::temp_dir("rv32-nfn");
    let pairs = shared.join("data/pairs");
    compile(&shared.join("models/nanoflownet.onnx"), &build, &pairs);
    let out = verify_rv32(&build, &two_shared_pairs(&shared), false);
    eprintln!("{out}");
    assert!(out.contains("all 2 samples bit-exact"), "{out}");
    let m = measurement(&build);
    assert_eq!(m["samples"].as_u64(), Some(2));
    assert!(m["per_mac"].as_f64().unwrap() > 1.0, "{m}");
}

/// Without the cross compiler on PATH, `--backend rv32` says what to install.
#[test]
fn a_missing_toolchain_is_named() {
    let root = common::root();
    let build = common::temp_dir("rv32-notools");
    let frames = root.join("examples/frames");
    compile(&root.join("examples/nanoflownet-s.onnx"), &build, &frames);
    let empty = common::temp_dir("rv32-empty-path");
    let err = failing_verify_rv32(&build, &frames, "PATH", empty.as_os_str());
    assert!(
        err.contains("riscv64-unknown-elf-gcc") && err.contains("gcc-riscv64-unknown-elf"),
        "{err}"
    );
}
