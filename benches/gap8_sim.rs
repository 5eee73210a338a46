//! The cluster simulator's speed on the shared NanoFlowNet at the deployment budgets: `make
//! gap8-bare`'s ELF run whole (boot, construct with the weight image copied into HyperRAM, one
//! inference with its L3 on the micro-DMA, the self-test's checksum) on gap8-sim, as simulated MIPS (instructions retired on all cores per
//! second of wall time) and wall time per inference, against the same sources run natively (the
//! host twin, `make gap8-bare-twin`) in the same run, so a noisy machine shows in both. The
//! issue's bound: at most 10 s of wall time for the inference, on one core.
//! `cargo bench --bench gap8_sim` (needs ../shared or NFC_SHARED and riscv64-unknown-elf-gcc).

mod common;

use std::process::Command;
use std::time::Instant;

fn main() {
    let shared = common::shared();
    let work = std::env::temp_dir().join(format!("nfc-bench-gap8-sim-{}", std::process::id()));
    let build = work.join("build");
    let nfc = env!("CARGO_BIN_EXE_nfc");
    let o = Command::new(nfc)
        .args([
            "compile",
            shared.join("models/nanoflownet.onnx").to_str().unwrap(),
        ])
        .args([
            "-o",
            build.to_str().unwrap(),
            "--quiet",
            "--input-norm",
            "128,128",
        ])
        .args(["--calib", shared.join("data/pairs").to_str().unwrap()])
        .output()
        .expect("nfc compile");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for target in ["gap8-bare", "gap8-bare-twin"] {
        let o = Command::new("make")
            .arg("-C")
            .arg(&build)
            .arg(target)
            .output()
            .expect("make");
        assert!(
            o.status.success(),
            "make {target}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let elf = build.join("gap8-bare/nfc.elf");
    let bytes = std::fs::read(&elf).unwrap();
    let (mut wall, mut native) = (Vec::new(), Vec::new());
    let (mut instructions, mut cycles) = (0, 0);
    for _ in 0..3 {
        let start = Instant::now();
        let mut m = gap8_sim::Machine::load(&elf.display().to_string(), &bytes).unwrap();
        let stop = m.run(4_000_000_000).unwrap();
        wall.push(start.elapsed().as_secs_f64());
        assert_eq!(
            stop,
            gap8_sim::Stop::Exit { code: 0 },
            "{}",
            String::from_utf8_lossy(m.stdout())
        );
        (instructions, cycles) = (m.instructions(), m.cycle);
        let start = Instant::now();
        let o = Command::new(build.join("gap8-bare/twin"))
            .current_dir(&build)
            .output()
            .expect("twin");
        native.push(start.elapsed().as_secs_f64());
        assert!(o.status.success());
    }
    let (w, n) = (common::median(wall), common::median(native));
    println!(
        "gap8_sim: shared NanoFlowNet, 30 KB: {cycles} cluster cycles, {instructions} instructions on all cores"
    );
    println!(
        "gap8_sim: {w:.2} s wall time per run (median of 3), {:.1} simulated MIPS, {:.1} M simulated cycles/s",
        instructions as f64 / w / 1e6,
        cycles as f64 / w / 1e6
    );
    println!(
        "gap8_sim: the host twin of the same sources natively {n:.3} s: the simulator is {:.0}x slower (bound: 10 s a run)",
        w / n
    );
    assert!(w <= 10.0, "{w:.2} s: over the 10 s bound");
    let _ = std::fs::remove_dir_all(&work);
}
