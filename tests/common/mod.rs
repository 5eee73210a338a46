//! Helpers shared by the integration tests: finding `../shared`, the Python reference
//! environment, and running the `nfc` binary.
#![allow(dead_code)]

pub mod net;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The crate root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn in_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// `../shared` (or `$NFC_SHARED`). In CI its absence fails the test; elsewhere the test is
/// skipped with a notice (returns None).
pub fn shared() -> Option<PathBuf> {
    let p = std::env::var_os("NFC_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared"));
    if p.join("models/nanoflownet.onnx").is_file() {
        return Some(p);
    }
    assert!(
        !in_ci(),
        "shared data not found at {} (set NFC_SHARED)",
        p.display()
    );
    eprintln!("notice: shared data not found at {}; skipping", p.display());
    None
}

/// A Python with numpy, onnx, onnxruntime and the TFLite packages (flatbuffers, tflite,
/// ai-edge-litert): `$NFC_PYTHON`, else `.venv/bin/python` in the crate
/// root (what `.ci/run` creates). In CI its absence fails the test; elsewhere it is skipped.
pub fn python() -> Option<PathBuf> {
    let p = std::env::var_os("NFC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    let ok = Command::new(&p)
        .args([
            "-c",
            "import numpy, onnx, onnxruntime, flatbuffers, tflite, ai_edge_litert",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(p);
    }
    assert!(
        !in_ci(),
        "no Python with numpy/onnx/onnxruntime at {} (set NFC_PYTHON or run .ci/run)",
        p.display()
    );
    eprintln!(
        "notice: no Python with onnx/onnxruntime at {}; skipping",
        p.display()
    );
    None
}

/// The frame-pair folders in shared/data/pairs, sorted.
pub fn pairs(shared: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(shared.join("data/pairs"))
        .expect("pairs dir")
        .map(|e| e.expect("entry").path())
        .collect();
    v.sort();
    v
}

/// Runs the nfc binary with `args`; returns (exit code, stdout, stderr).
pub fn nfc(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nfc"))
        .args(args)
        .output()
        .expect("run nfc");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// A fresh, empty temporary directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("nfc-test-{}-{name}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Whether the rv32-qemu backend's tools are installed (riscv64-unknown-elf-gcc with picolibc,
/// qemu-system-riscv32). In CI their absence fails the test; elsewhere it is skipped.
pub fn rv32_tools() -> bool {
    let have = |tool: &str| {
        Command::new(tool)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let ok = have("riscv64-unknown-elf-gcc") && have("qemu-system-riscv32");
    assert!(
        ok || !in_ci(),
        "riscv64-unknown-elf-gcc or qemu-system-riscv32 missing (scripts/test installs them)"
    );
    if !ok {
        eprintln!("notice: no riscv64-unknown-elf-gcc / qemu-system-riscv32; skipping");
    }
    ok
}

/// The shared NanoFlowNet quantized from its first pair (percentile ranges, camera-byte input),
/// or None when `../shared` is absent outside CI.
pub fn nanoflownet_q() -> Option<nfc::quant::QGraph> {
    let shared = shared()?;
    let g = nfc::load_model(&shared.join("models/nanoflownet.onnx"), &Default::default()).unwrap();
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let samples = nfc::quant::calibrate::load_samples(&pairs(&shared)[0], &g, norm).unwrap();
    let stats = nfc::quant::calibrate::collect(&g, &samples).unwrap();
    let opts = nfc::quant::QuantOptions {
        method: nfc::quant::Method::Percentile(99.99),
        input_norm: Some(norm),
        int16: Default::default(),
    };
    Some(
        nfc::quant::quantize(&g, &stats, &Default::default(), &opts)
            .unwrap()
            .0,
    )
}

/// What the importer fuzz targets do with a graph that imported: the passes, then, when every
/// tensor is small, the float interpreter on zero inputs. Errors are fine; a panic is the bug.
pub fn canonicalize_and_run_small(mut g: nfc::ir::Graph) {
    if nfc::passes::canonicalize(&mut g).is_ok()
        && g.values.iter().all(|v| nfc::ir::numel(&v.shape) <= 1 << 16)
    {
        let inputs: Vec<_> = g
            .inputs
            .iter()
            .map(|&i| nfc::ir::Tensor::zeros(g.value(i).shape.clone()))
            .collect();
        let _ = nfc::interp::run(&g, &inputs);
    }
}

/// Quantizes `g` on `samples` with and without range equalization (the pipeline's defaults
/// otherwise), prints what it did, and asserts that the equalized float graph's outputs are the
/// original's (1e-4 of their largest value) and that the mean output SQNR per sample is at least
/// `min_gain` dB above the plain one's minus 0.2 dB.
#[allow(dead_code)]
pub fn assert_equalization(
    name: &str,
    g: &nfc::ir::Graph,
    samples: &[nfc::quant::calibrate::Sample],
    input_norm: Option<nfc::io::InputNorm>,
    min_gain: f64,
) {
    let quantize = |equalize: bool| {
        let req = nfc::pipeline::QuantRequest {
            options: nfc::quant::QuantOptions {
                method: nfc::quant::Method::Percentile(99.99),
                input_norm,
                int16: Default::default(),
            },
            int16_auto: None,
            target_sqnr: 35.0,
            data_aware: true,
            model_ranges: false,
            equalize,
            max_cycles: None,
        };
        nfc::pipeline::quantize(g, samples, &req).unwrap()
    };
    let (plain, eq) = (quantize(false), quantize(true));
    let mut float_change = 0f32;
    for s in samples {
        let x = s.inputs().unwrap();
        let a = nfc::interp::run(g, &x).unwrap().remove(0).to_f32_vec();
        let b = nfc::interp::run(&eq.graph, &x)
            .unwrap()
            .remove(0)
            .to_f32_vec();
        let top = a
            .iter()
            .fold(0f32, |m, v| m.max(v.abs()))
            .max(f32::MIN_POSITIVE);
        let d = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        float_change = float_change.max(d / top);
    }
    // the mean over samples of each sample's output SQNR, the figure equalization maximises
    let db = |q: &nfc::pipeline::Quantized| {
        samples
            .iter()
            .map(|s| {
                nfc::quant::report::output_sqnr(&q.graph, &q.qgraph, std::slice::from_ref(s))
                    .unwrap()
                    .min(100.0)
            })
            .sum::<f64>()
            / samples.len() as f64
    };
    let (plain_db, equalized_db) = (db(&plain), db(&eq));
    let alpha = eq.equalization.as_ref().map_or(0.0, |e| e.alpha);
    eprintln!(
        "{name}: mean output SQNR {plain_db:.2} dB plain, {equalized_db:.2} dB equalized (alpha {alpha}); float outputs moved {float_change:.1e} of their largest"
    );
    assert!(
        float_change <= 1e-4,
        "{name}: float output changed by {float_change}"
    );
    assert!(
        equalized_db >= plain_db - 0.2 + min_gain,
        "{name}: {equalized_db:.2} dB equalized, {plain_db:.2} dB plain"
    );
}

/// Builds and runs a build's GAP8 bare-metal host twin (`make gap8-bare-twin`, with `cflags`
/// added) in the build folder; returns its exit code and what it printed.
pub fn gap8_bare_twin(build: &Path, cflags: &str) -> (i32, String) {
    let make = Command::new("make")
        .arg("-C")
        .arg(build)
        .arg("gap8-bare-twin")
        .arg(format!("EXTRA_CFLAGS={cflags}"))
        .output()
        .expect("make");
    assert!(
        make.status.success(),
        "make gap8-bare-twin: {}{}",
        String::from_utf8_lossy(&make.stdout),
        String::from_utf8_lossy(&make.stderr)
    );
    let run = Command::new(build.join("gap8-bare/twin"))
        .current_dir(build)
        .output()
        .expect("gap8-bare/twin");
    (
        run.status.code().unwrap_or(-1),
        format!(
            "{}{}",
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        ),
    )
}

/// `make gap8-bare` links `BUILD/gap8-bare/nfc.elf` for GAP8's memory map: a 32-bit RISC-V ELF
/// entered at L2's start, every allocated section inside L1 (0x10000000, 64 KB), L2
/// (0x1C000000, 512 KB) or the region past L2 that holds L3 and the weight image, and the
/// kernels' Xpulp instructions (4-way dot products, packs, clip; with `elementwise`, a network
/// with 8-bit Add or Mul layers, the byte extracts and the rounding add) in its code. Skipped
/// (failed in CI) without the RISC-V tools.
pub fn assert_gap8_bare_elf(build: &Path, elementwise: bool) {
    if !rv32_tools() {
        return;
    }
    let make = Command::new("make")
        .arg("-C")
        .arg(build)
        .arg("gap8-bare")
        .output()
        .expect("make");
    assert!(
        make.status.success(),
        "make gap8-bare: {}{}",
        String::from_utf8_lossy(&make.stdout),
        String::from_utf8_lossy(&make.stderr)
    );
    let elf = build.join("gap8-bare/nfc.elf");
    let tool = |name: &str, args: &[&str]| -> String {
        let o = Command::new(name)
            .args(args)
            .arg(&elf)
            .output()
            .expect(name);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let header = tool("riscv64-unknown-elf-readelf", &["-h"]);
    assert!(
        header.contains("ELF32") && header.contains("RISC-V"),
        "{header}"
    );
    // the fabric controller enters in L2 (after the cluster cores' 256-byte vector table)
    let entry = header
        .lines()
        .find_map(|l| l.trim().strip_prefix("Entry point address:"))
        .and_then(|v| u64::from_str_radix(v.trim().trim_start_matches("0x"), 16).ok())
        .expect("an entry point");
    assert!(
        (0x1C00_0100..0x1C08_0000).contains(&entry),
        "entry 0x{entry:x}: {header}"
    );
    // every allocated section in one of the three regions
    let sections = tool("riscv64-unknown-elf-objdump", &["-h", "-w"]);
    for line in sections.lines().filter(|l| l.contains("ALLOC")) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (name, size, addr) = (
            f[1],
            u64::from_str_radix(f[2], 16).unwrap(),
            u64::from_str_radix(f[3], 16).unwrap(),
        );
        let inside = |base: u64, len: u64| addr >= base && addr + size <= base + len;
        assert!(
            inside(0x1000_0000, 64 << 10)
                || inside(0x1C00_0000, 512 << 10)
                || (name.starts_with(".ext") && addr >= 0x1C08_0000),
            "section {name} at {addr:#x} + {size} is outside GAP8's L1, L2 and the L3/image region"
        );
    }
    // the GAP8 instructions, which objdump does not know, by their encodings
    let code = tool("riscv64-unknown-elf-objdump", &["-d", "--section=.text"]);
    let count = |name: &str| {
        code.lines()
            .filter_map(|l| l.split('\t').nth(1))
            .filter_map(|w| u32::from_str_radix(w.trim(), 16).ok())
            .filter(|&w| nfc::report::inner_loops::xpulp_insn(w).is_some_and(|x| x.0 == name))
            .count()
    };
    let counts: Vec<(&str, usize)> = nfc::report::inner_loops::XPULP
        .iter()
        .map(|x| (x.0, count(x.0)))
        .collect();
    let n = |name: &str| counts.iter().find(|c| c.0 == name).map_or(0, |c| c.1);
    assert!(
        n("pv.sdotsp.b") + n("pv.sdotusp.b") > 0
            && (!elementwise
                || (n("pv.extract.b") + n("pv.extractu.b") > 0
                    && n("p.addRNi") > 0
                    && n("p.lw (register offset)") > 0))
            && ["pv.packhi.b", "pv.packlo.b", "p.clip", "p.clipu"]
                .iter()
                .all(|&i| n(i) > 0),
        "Xpulp instructions in nfc.elf: {counts:?}"
    );
    let (code, out) = gap8_sim_run(&elf);
    assert_eq!(code, 0, "nfc.elf on the GAP8 cluster simulator: {out}");
    assert!(out.contains("PASS: output checksum"), "{out}");
}

/// Runs an ELF on nfc's GAP8 cluster simulator; its exit code and what it printed (with the
/// simulator's error, if any, as code -1).
pub fn gap8_sim_run(elf: &Path) -> (i64, String) {
    let bytes = std::fs::read(elf).expect("the ELF");
    let mut m = match gap8_sim::Machine::load(&elf.display().to_string(), &bytes) {
        Ok(m) => m,
        Err(e) => return (-1, e.to_string()),
    };
    let code = loop {
        match m.run(4_000_000_000) {
            Ok(gap8_sim::Stop::Exit { code }) => break code as i64,
            Ok(gap8_sim::Stop::Break { .. }) => {}
            Err(e) => {
                return (-1, format!("{}{e}", String::from_utf8_lossy(m.stdout())));
            }
        }
    };
    (code, String::from_utf8_lossy(m.stdout()).into_owned())
}
