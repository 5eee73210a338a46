//! Progress bars: drawn on stderr when it is a terminal, never into a pipe or a log, never with
//! --quiet.

mod common;

use std::process::Command;

fn compile_args(out: &std::path::Path) -> Vec<String> {
    let root = common::root();
    [
        "compile",
        root.join("examples/nanoflownet-s.onnx").to_str().unwrap(),
        "--calib",
        root.join("examples/frames").to_str().unwrap(),
        "--input-norm",
        "128,128",
        "-o",
        out.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

#[test]
fn piped_output_has_no_progress_lines() {
    let out = common::temp_dir("progress-pipe");
    let args = compile_args(&out);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, stdout, stderr) = common::nfc(&args);
    assert_eq!(code, 0, "{stderr}");
    for text in [&stdout, &stderr] {
        assert!(
            !text.contains("calibration: ranges") && !text.contains('\r'),
            "a progress line in piped output: {text}"
        );
    }
}

/// Under a pseudo-terminal (util-linux `script`) the stages draw their bars; `--quiet` hides them.
#[test]
fn a_terminal_gets_progress_unless_quiet() {
    let have_script = Command::new("script")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_script {
        eprintln!("notice: no `script` (util-linux) to make a terminal; skipping");
        return;
    }
    let run = |quiet: bool| {
        let out = common::temp_dir("progress-tty");
        let mut cmd = vec![env!("CARGO_BIN_EXE_nfc").to_string()];
        if quiet {
            cmd.push("--quiet".into());
        }
        cmd.extend(compile_args(&out));
        let log = out.join("typescript");
        let status = Command::new("script")
            .args(["-qec", &cmd.join(" "), log.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(status.status.success(), "{status:?}");
        std::fs::read_to_string(&log).unwrap()
    };
    let drawn = run(false);
    assert!(drawn.contains("calibration: ranges"), "{drawn}");
    assert!(drawn.contains("error report"), "{drawn}");
    let quiet = run(true);
    assert!(!quiet.contains("calibration: ranges"), "{quiet}");
}
