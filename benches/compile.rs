//! Compile-time benchmark (issue 15): `nfc compile` wall time, as a user runs it, of
//! - the shared NanoFlowNet with its 16 pairs (median of 5), and with `--jobs 1` beside it;
//! - NanoFlowNet calibrated on 100 and on 1,000 frame pairs made from the shared ones
//!   (`benches/make_frames.py`: shifted and mirrored), with the peak memory of each
//!   (`/usr/bin/time -v`), which must not grow with the number of frames;
//! - a MobileNetV2-1.0 at 128x128 and a ResNet-18 at 64x64 (torchvision's layer lists, written
//!   as `torch.onnx` exports them, random weights, 4 random samples; the ResNet's 11.7 M int8
//!   weights need `--l3 16000000`).
//!
//! `cargo bench --bench compile` (needs ../shared or NFC_SHARED, and python3 for the frames);
//! with `NFC_BENCH_KEEP=1` the two networks' folders (model, samples, build) are kept.

mod common;
#[path = "../tests/common/net.rs"]
mod net;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use net::{Act, Net};
use nfc::onnx::write::Attr;

/// A fresh scratch folder.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nfc-bench-compile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

/// `nfc ARGS...`: the wall time in seconds and the peak resident memory in KB (when
/// `/usr/bin/time` is there to measure it); exits on failure with nfc's output.
fn nfc(args: &[&str]) -> (f64, Option<u64>) {
    let time = Path::new("/usr/bin/time");
    let mut cmd = if time.is_file() {
        let mut c = Command::new(time);
        c.arg("-v").arg(env!("CARGO_BIN_EXE_nfc"));
        c
    } else {
        Command::new(env!("CARGO_BIN_EXE_nfc"))
    };
    let t = Instant::now();
    let out = cmd.arg("--quiet").args(args).output().expect("nfc runs");
    let secs = t.elapsed().as_secs_f64();
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        eprintln!("nfc {}:\n{err}", args.join(" "));
        std::process::exit(1);
    }
    let rss = err
        .lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("Maximum resident set size (kbytes): ")
        })
        .and_then(|v| v.trim().parse().ok());
    (secs, rss)
}

/// Writes `model.onnx` and 4 random samples of input `x` (`shape`) into `dir`.
fn write_case(dir: &Path, n: &Net, shape: [usize; 4]) -> (PathBuf, PathBuf) {
    let model = dir.join("model.onnx");
    std::fs::write(&model, n.w.to_bytes()).expect("model");
    let mut rng = net::Rng(7);
    for s in 0..4 {
        let d = dir.join(format!("samples/s{s}"));
        std::fs::create_dir_all(&d).expect("sample folder");
        let t = nfc::ir::Tensor::f32(shape.to_vec(), rng.values(shape.iter().product(), 1.0));
        nfc::io::npy::write_f32(&d.join("x.npy"), &t).expect("sample");
    }
    (model, dir.join("samples"))
}

/// GlobalAveragePool, Flatten and a Gemm to 1,000 classes, as torchvision's heads export.
fn classifier(n: &mut Net, x: &str, c: usize) {
    n.w.node("GlobalAveragePool", "pool", &[x], &["pooled"], &[]);
    n.w.node("Flatten", "flatten", &["pooled"], &["flat"], &[]);
    let wv = n.rng.values(1000 * c, (1.0 / c as f32).sqrt());
    n.w.init_f32("fc.weight", &[1000, c], &wv);
    let bv = n.rng.values(1000, 0.01);
    n.w.init_f32("fc.bias", &[1000], &bv);
    n.w.node(
        "Gemm",
        "fc",
        &["flat", "fc.weight", "fc.bias"],
        &["y"],
        &[("transB", Attr::Int(1))],
    );
    n.w.output("y", &[1, 1000]);
}

/// torchvision's MobileNetV2 (width 1.0) on `[1, 3, side, side]`.
fn mobilenet_v2(side: usize) -> Net {
    let mut n = Net::new("mobilenet_v2", 13, 11, [1, 3, side, side]);
    let mut x = n.conv("x", 3, 32, 3, 2, 1, Act::Relu6);
    let mut c = 32;
    for (t, out, repeats, stride) in [
        (1, 16, 1, 1),
        (6, 24, 2, 2),
        (6, 32, 3, 2),
        (6, 64, 4, 2),
        (6, 96, 3, 1),
        (6, 160, 3, 2),
        (6, 320, 1, 1),
    ] {
        for r in 0..repeats {
            let s = if r == 0 { stride } else { 1 };
            let hidden = c * t;
            let e = if t == 1 {
                x.clone()
            } else {
                n.conv(&x, c, hidden, 1, 1, 1, Act::Relu6)
            };
            let d = n.conv(&e, hidden, hidden, 3, s, hidden, Act::Relu6);
            let p = n.conv(&d, hidden, out, 1, 1, 1, Act::None);
            x = if s == 1 && c == out {
                let y = n.fresh("residual");
                n.w.node("Add", &y, &[&p, &x], &[&y], &[]);
                y
            } else {
                p
            };
            c = out;
        }
    }
    let last = n.conv(&x, c, 1280, 1, 1, 1, Act::Relu6);
    classifier(&mut n, &last, 1280);
    n
}

/// torchvision's ResNet-18 on `[1, 3, side, side]`.
fn resnet18(side: usize) -> Net {
    let mut n = Net::new("resnet18", 13, 12, [1, 3, side, side]);
    let stem = n.conv("x", 3, 64, 7, 2, 1, Act::Relu);
    n.w.node(
        "MaxPool",
        "maxpool",
        &[&stem],
        &["pooled0"],
        &[
            ("kernel_shape", Attr::Ints(vec![3, 3])),
            ("strides", Attr::Ints(vec![2, 2])),
            ("pads", Attr::Ints(vec![1, 1, 1, 1])),
        ],
    );
    let (mut x, mut c) = ("pooled0".to_string(), 64);
    for (out, stride) in [(64, 1), (128, 2), (256, 2), (512, 2)] {
        for b in 0..2 {
            let s = if b == 0 { stride } else { 1 };
            let a = n.conv(&x, c, out, 3, s, 1, Act::Relu);
            let m = n.conv(&a, out, out, 3, 1, 1, Act::None);
            let skip = if s != 1 || c != out {
                n.conv(&x, c, out, 1, s, 1, Act::None)
            } else {
                x.clone()
            };
            let sum = n.fresh("sum");
            n.w.node("Add", &sum, &[&m, &skip], &[&sum], &[]);
            x = n.act(&sum, Act::Relu);
            c = out;
        }
    }
    classifier(&mut n, &x, 512);
    n
}

fn main() {
    let shared = common::shared();
    let onnx = shared.join("models/nanoflownet.onnx");
    let (m, pairs) = (
        onnx.to_str().unwrap().to_string(),
        shared.join("data/pairs"),
    );
    let out = scratch("out");
    let o = out.to_str().unwrap();
    let nanoflownet = |calib: &Path, jobs: Option<&str>| {
        let mut args = vec![];
        if let Some(j) = jobs {
            args.extend(["--jobs", j]);
        }
        args.extend([
            "compile",
            &m,
            "-o",
            o,
            "--calib",
            calib.to_str().unwrap(),
            "--input-norm",
            "128,128",
        ]);
        nfc(&args)
    };
    let times: Vec<f64> = (0..5).map(|_| nanoflownet(&pairs, None).0).collect();
    let one: Vec<f64> = (0..3).map(|_| nanoflownet(&pairs, Some("1")).0).collect();
    let (all_cores, one_core) = (common::median(times), common::median(one));
    println!(
        "nanoflownet, 16 pairs              {all_cores:6.2} s (median of 5, every core); --jobs 1 {one_core:.2} s ({:.2}x)",
        one_core / all_cores
    );
    // calibration on many frames: time, and peak memory that must not grow with them
    let frames = scratch("frames");
    let mut peak = Vec::new();
    for count in [100usize, 1000] {
        let dir = frames.join(count.to_string());
        let made = Command::new("python3")
            .arg(common::root().join("benches/make_frames.py"))
            .arg(&pairs)
            .arg(&dir)
            .arg(count.to_string())
            .status()
            .expect("python3");
        assert!(made.success(), "make_frames.py failed");
        let (secs, rss) = nanoflownet(&dir, None);
        let rss_mb = rss.map_or("?".to_string(), |k| format!("{:.1}", k as f64 / 1024.0));
        println!("nanoflownet, {count:>5} frame pairs      {secs:6.2} s, peak memory {rss_mb} MB");
        peak.push(rss);
    }
    if let [Some(a), Some(b)] = peak[..] {
        println!(
            "peak memory, 1,000 / 100 pairs    {:6.2}x",
            b as f64 / a as f64
        );
    }
    let _ = std::fs::remove_dir_all(&frames);
    for (name, model, side, extra) in [
        ("MobileNetV2-1.0, 128x128", mobilenet_v2(128), 128, vec![]),
        (
            "ResNet-18, 64x64",
            resnet18(64),
            64,
            vec!["--l3", "16000000"],
        ),
    ] {
        let dir = scratch(&name.replace([',', ' ', '.'], ""));
        let (model_path, samples) = write_case(&dir, &model, [1, 3, side, side]);
        let build = dir.join("build");
        let mut args = vec![
            "compile",
            model_path.to_str().unwrap(),
            "-o",
            build.to_str().unwrap(),
            "--calib",
            samples.to_str().unwrap(),
        ];
        args.extend(extra);
        let (secs, rss) = nfc(&args);
        let inspect = Command::new(env!("CARGO_BIN_EXE_nfc"))
            .args(["inspect", model_path.to_str().unwrap(), "--json"])
            .output()
            .expect("inspect");
        let summary: serde_json::Value =
            serde_json::from_slice(&inspect.stdout).unwrap_or_default();
        println!(
            "{name:<34} {secs:6.2} s, peak memory {:.1} MB, {} MACs, {} parameters",
            rss.unwrap_or(0) as f64 / 1024.0,
            summary["total_macs"],
            summary["total_params"]
        );
        if std::env::var_os("NFC_BENCH_KEEP").is_some() {
            println!("  (kept {})", dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}
