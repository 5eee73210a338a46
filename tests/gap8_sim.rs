//! nfc's GAP8 cluster simulator (gap8-sim) against the GAP8 cluster model measured from outside
//! (`../shared/measurements/gap8-cluster-timing-2026-12-25/`): micro-benchmarks written as those
//! were (tests/gap8_sim/*.c, built with runtime/gap8-bare's start code), each figure held to the
//! measured one; what stops a run (a fault, an unknown instruction, a hang, a deadlock, bad ELFs)
//! as a clear message; the three defects of the bare ELF that running it found; and
//! `nfc verify --backend gap8` bit-exact on both NanoFlowNets at 30 KB and 256 KB of L2.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use gap8_sim::{Machine, SimError, Stop};

/// Builds `tests/gap8_sim/NAME.c` (with `defines`) and the bare start code into an ELF; None
/// without the cross compiler (outside CI).
fn build(name: &str, defines: &[&str], crt0: Option<&Path>) -> Option<PathBuf> {
    if !common::rv32_tools() {
        return None;
    }
    let root = common::root();
    let dir = common::temp_dir(&format!("sim-{name}"));
    let elf = dir.join(format!("{name}.elf"));
    let crt0 = crt0.map_or_else(
        || root.join("runtime-c/gap8-bare/gap8_bare_crt0.S"),
        Path::to_path_buf,
    );
    let o = Command::new("riscv64-unknown-elf-gcc")
        .args([
            "-std=gnu99",
            "-O2",
            "-march=rv32imc",
            "-mabi=ilp32",
            "-nostdlib",
        ])
        .args(["-nostartfiles", "-ffreestanding", "-Wall", "-Werror", "-T"])
        .arg(root.join("runtime-c/gap8-bare/gap8_bare.ld"))
        .arg("-Wl,--no-warn-rwx-segments")
        .args(defines)
        .arg("-o")
        .arg(&elf)
        .arg(root.join(format!("tests/gap8_sim/{name}.c")))
        .arg(crt0)
        .output()
        .expect("riscv64-unknown-elf-gcc");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    Some(elf)
}

fn load(elf: &Path) -> Machine {
    Machine::load(&elf.display().to_string(), &std::fs::read(elf).unwrap()).unwrap()
}

/// Runs an ELF to its exit; the figures it reported ("key value" lines) and the cycles.
fn figures(elf: &Path) -> (Vec<(String, u64)>, u64) {
    let mut m = load(elf);
    match m.run(50_000_000) {
        Ok(Stop::Exit { code: 0 }) => {}
        other => panic!(
            "{}: {other:?}\n{}",
            elf.display(),
            String::from_utf8_lossy(m.stdout())
        ),
    }
    let text = String::from_utf8_lossy(m.stdout()).into_owned();
    let f = text
        .lines()
        .filter_map(|l| {
            let (k, v) = l.split_once(' ')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect();
    (f, m.cycle)
}

fn get(f: &[(String, u64)], key: &str) -> u64 {
    f.iter()
        .find(|(k, _)| k == key)
        .unwrap_or_else(|| panic!("{key} in {f:?}"))
        .1
}

fn all(f: &[(String, u64)], key: &str) -> Vec<u64> {
    f.iter()
        .filter(|(k, _)| k == key)
        .map(|(_, v)| *v)
        .collect()
}

fn within(got: u64, want: f64, tolerance: f64, what: &str) {
    let ratio = got as f64 / want;
    assert!(
        (1.0 - tolerance..=1.0 + tolerance).contains(&ratio),
        "{what}: simulated {got}, measured {want} ({ratio:.3})"
    );
}

/// RI5CY's pipeline, warm with data in L1: each figure as measured (results.csv section s1).
#[test]
fn the_core_pipeline_matches_the_measured_latencies() {
    let Some(elf) = build("pipeline", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    for (key, want) in [
        ("nop64", 64),        // one instruction a cycle
        ("load_use32", 96),   // a load and its use: +1 stall
        ("load_indep32", 64), // an independent instruction hides it
        ("taken32", 96),      // a taken branch: 3
        ("not_taken32", 32),  // not taken: 1
        ("mul_use32", 98),    // mul, result latency 2 (and the two li)
        ("mulh16", 82),       // mulh: 5, blocking
        ("div_by_one8", 274), // div: 3 + clz(1) = 34
        ("jal32", 64),        // jal: 2
        ("hwloop64", 67),     // lp.setupi: 1 + 64 x 1 (and li, sw)
    ] {
        assert_eq!(get(&f, key), want, "{key}: {f:?}");
    }
    // the hardware loop ran its body 64 times; the post-increment loads walked the buffer
    assert_eq!(get(&f, "hwloop_result"), 64);
    assert_eq!(get(&f, "postinc_sum"), 120);
    assert_eq!(get(&f, "postinc_end"), 64);
}

/// The TCDM's 16 word-interleaved banks: 8 cores 4 bytes apart load without conflict (measured
/// 639 cycles for 512 loads and the loop); 16 B apart two cores share a bank (1019-1023); all on
/// one address, the 8 cores take turns (4088-4092).
#[test]
fn tcdm_bank_conflicts_cost_what_was_measured() {
    for (stride, measured) in [(4, 639.0), (16, 1021.0), (0, 4090.0)] {
        let Some(elf) = build("tcdm", &[&format!("-DSTRIDE={stride}")], None) else {
            return;
        };
        let (f, _) = figures(&elf);
        let cycles = all(&f, "cycles");
        assert_eq!(cycles.len(), 8);
        for c in cycles {
            within(c, measured, 0.10, &format!("8 cores {stride} B apart"));
        }
    }
}

/// The shared instruction cache: a cold 16-byte line costs about 12 cycles, refills are shared
/// by the cores that wait on them (8 cores cold: 1025-1028 each, one core 1030), and 8 cores in
/// warm straight-line code contend for it (295-308 each against 261 alone; here 304-331, the
/// cores' arrival at the block staggered by their code before it).
#[test]
fn the_shared_icache_refills_and_contention_match_the_measurements() {
    let Some(elf) = build("icache", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    for c in all(&f, "cold") {
        within(c, 1027.0, 0.03, "8 cores, cold 1 KiB block");
    }
    for c in all(&f, "warm") {
        within(c, 301.0, 0.12, "8 cores, warm 1 KiB block");
    }
    within(get(&f, "alone_cold"), 1030.0, 0.03, "core 0 alone, cold");
}

/// A cluster core's L2 load: 9 cycles alone (16 loads: 147 with the counter reads), 11.3 each
/// with 8 cores loading at once (the cluster's L2 port).
#[test]
fn l2_loads_take_9_cycles_and_contend_on_8_cores() {
    let Some(elf) = build("l2", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    within(
        get(&f, "alone"),
        16.0 * 9.0,
        0.05,
        "16 L2 loads on one core",
    );
    let eight = all(&f, "eight");
    let mean = eight.iter().sum::<u64>() as f64 / eight.len() as f64;
    within(
        mean.round() as u64,
        16.0 * 11.3,
        0.10,
        "16 L2 loads on each of 8 cores",
    );
}

/// The event unit: a barrier of 8 cores in a C loop takes about 13.3 cycles (measured); the
/// cluster timer runs while core 0 sleeps at it and PCCR0 does not, which is why the ELF's
/// figures read the timer.
#[test]
fn barriers_take_their_measured_time_and_pccr0_stops_while_asleep() {
    let Some(elf) = build("barrier", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    within(
        get(&f, "timer_x32") / 32,
        13.3,
        0.15,
        "a barrier in a C loop",
    );
    assert!(get(&f, "pccr0_x32") < get(&f, "timer_x32") / 2, "{f:?}");
    // core 7 spins 2000 iterations: core 0 sleeps through most of them
    let (late, asleep) = (get(&f, "late_timer"), get(&f, "late_pccr0"));
    assert!(late > 6000 && asleep < late / 5, "{f:?}");
}

/// mchan v6: 1-D and 2-D transfers copy the right bytes, and take what was measured (L2 -> L1
/// 1 KiB: 141 from the command push; 32 lines of 40 B at stride 160: 191; L1 -> L2 4 KiB: 543),
/// here with the counter allocation and the polling around them.
#[test]
fn mchan_transfers_copy_their_bytes_in_their_measured_time() {
    let Some(elf) = build("mchan", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    for bad in ["in_1024_bad", "in_2d_bad", "out_4096_bad"] {
        assert_eq!(get(&f, bad), 0, "{bad}: {f:?}");
    }
    within(get(&f, "in_1024"), 141.0, 0.25, "1 KiB L2 -> L1");
    within(get(&f, "in_2d"), 191.0, 0.25, "2-D L2 -> L1");
    within(get(&f, "out_4096"), 543.0, 0.15, "4 KiB L1 -> L2");
}

/// The micro-DMA's HyperBus channel programmed from the fabric controller takes the time
/// measured on the GAP8 model (`../shared/measurements/gap8-hyperram-2026-12-25/summary.csv`, SoC
/// cycles from the FC's PCCR0), converted to the cluster's clock at which the simulator steps
/// the FC (230 / 250), and moves its bytes.
#[test]
fn hyperbus_transfers_take_their_measured_time() {
    let Some(elf) = build("hyper", &[], None) else {
        return;
    };
    let (f, _) = figures(&elf);
    assert_eq!(get(&f, "contiguous_bad"), 0, "{f:?}");
    assert_eq!(get(&f, "read_2d_bad"), 0, "{f:?}");
    let soc = |cycles: f64| cycles * 230.0 / 250.0;
    let (writes, reads) = (all(&f, "write"), all(&f, "read"));
    for (k, (w, r)) in [(159.0, 161.0), (1119.0, 1121.0), (4191.0, 4193.0)]
        .into_iter()
        .enumerate()
    {
        within(writes[k], soc(w), 0.05, "contiguous write");
        within(reads[k], soc(r), 0.05, "contiguous read");
    }
    // polled line by line: each line pays the set-up again (measured 4,476 against 1,386 for
    // the same bytes in one transfer); the model's FC polls faster than GVSoC's
    within(get(&f, "read_2d"), soc(4476.0), 0.12, "2-D read, 32 lines");
    within(
        get(&f, "queued_2"),
        soc(2255.0),
        0.05,
        "two queued 1 KiB reads",
    );
}

fn failure(mode: u32, limit: u64) -> String {
    let Some(elf) = build("failures", &[&format!("-DMODE={mode}")], None) else {
        return String::new();
    };
    let mut m = load(&elf);
    match m.run(limit) {
        Err(e) => e.to_string(),
        Ok(stop) => panic!("mode {mode} ran to {stop:?}"),
    }
}

/// What stops a run says which core, where, and what: an access outside every memory, an
/// instruction the model does not know, a run that does not end (every core's state), a
/// deadlock.
#[test]
fn faults_unknown_instructions_and_hangs_are_named() {
    if !common::rv32_tools() {
        return;
    }
    let e = failure(1, 1_000_000);
    for needle in [
        "core 3",
        "pc 0x1c",
        "(nfc_bare_core_main+0x",
        "load of 4 bytes at 0x30000000",
        "no memory",
    ] {
        assert!(e.contains(needle), "lacks '{needle}': {e}");
    }
    let e = failure(2, 1_000_000);
    for needle in [
        "core 0",
        "unknown instruction 0xffffffff",
        "nfc_bare_core_main",
    ] {
        assert!(e.contains(needle), "lacks '{needle}': {e}");
    }
    let e = failure(3, 200_000);
    for needle in [
        "no exit within the limit of 200000 cycles",
        "core  7: pc 0x1c",
        "running",
        "core  0: pc",
        "asleep at hardware barrier 0 (arrived 0x7f of trigger mask 0xff)",
        "core fc:",
        "asleep in wfi",
    ] {
        assert!(e.contains(needle), "lacks '{needle}': {e}");
    }
    let e = failure(4, 1_000_000);
    assert!(
        e.contains("deadlock") && e.contains("trigger mask 0x1ff"),
        "{e}"
    );
}

/// Bad ELFs are errors naming the file and what is wrong, never a panic: truncated, another
/// machine's, a segment outside GAP8's memories, random bytes; `nfc sim` exits 2 with the
/// message.
#[test]
fn bad_elfs_are_refused_by_name() {
    let Some(elf) = build("failures", &["-DMODE=0"], None) else {
        return;
    };
    let good = std::fs::read(&elf).unwrap();
    let dir = common::temp_dir("sim-bad");
    let refused = |bytes: &[u8], needle: &str| {
        let e = Machine::load("bad.elf", bytes).err().expect("refused");
        assert!(matches!(e, SimError::Elf { .. }), "{e}");
        assert!(e.to_string().contains(needle), "lacks '{needle}': {e}");
    };
    refused(&good[..100], "malformed");
    let mut x86 = good.clone();
    x86[18..20].copy_from_slice(&3u16.to_le_bytes());
    refused(&x86, "machine 3, not RISC-V");
    let mut outside = good.clone();
    let phoff = u32::from_le_bytes(good[28..32].try_into().unwrap()) as usize;
    outside[phoff + 12..phoff + 16].copy_from_slice(&0x3000_0000u32.to_le_bytes());
    refused(&outside, "outside GAP8's memories");
    refused(b"\x7fELF\x02\x01\x01\x00", "not a 32-bit ELF");
    let mut rng = 0x1234_5678u64;
    for len in [0usize, 3, 52, 400, 5000] {
        let noise: Vec<u8> = (0..len)
            .map(|_| {
                rng = rng
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (rng >> 56) as u8
            })
            .collect();
        assert!(Machine::load("noise.elf", &noise).is_err());
        // and the ELF's own header with noise behind it
        let mut mixed = good[..52.min(good.len())].to_vec();
        mixed.extend(&noise);
        let _ = Machine::load("mixed.elf", &mixed);
    }
    // a real ELF with bytes changed here and there loads and runs a little, or is refused:
    // never a panic
    for k in 0..300u64 {
        let mut mutated = good.clone();
        for _ in 0..1 + k % 8 {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let at = (rng >> 33) as usize % mutated.len();
            mutated[at] ^= (rng >> 13) as u8 | 1;
        }
        if let Ok(mut m) = Machine::load("mutated.elf", &mutated) {
            let _ = m.run(20_000);
        }
    }
    let path = dir.join("truncated.elf");
    std::fs::write(&path, &good[..200]).unwrap();
    let (code, _, err) = common::nfc(&["sim", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("truncated.elf") && err.contains("malformed"),
        "{err}"
    );
}

/// `nfc sim` runs an ELF and prints what it printed, its exit code and the cycles.
#[test]
fn nfc_sim_prints_the_programs_output_exit_code_and_cycles() {
    let Some(elf) = build("pipeline", &[], None) else {
        return;
    };
    let (code, out, err) = common::nfc(&["sim", elf.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for needle in [
        "nop64 64",
        "nfc sim: exit code 0 after ",
        " cycles",
        "simulated MIPS",
    ] {
        assert!(out.contains(needle), "lacks '{needle}': {out}");
    }
    let elf = build("failures", &["-DMODE=3"], None).unwrap();
    let (code, _, err) = common::nfc(&["sim", elf.to_str().unwrap(), "--limit", "100000"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("no exit within the limit of 100000 cycles"),
        "{err}"
    );
}

/// The start code as it was: the fabric controller wrote `_start` as the cluster cores' boot
/// address, but a RI5CY core starts at boot address + 0x80 (the reset vector of the 256-byte
/// table the boot address is the base of), so the cores began 128 bytes into the code.
const OLD_CRT0: &str = r#"
    .section .text.start, "ax"
    .global _start
_start:
    .option push
    .option norelax
    .option arch, +zicsr
    csrr    t0, mhartid
    srli    t1, t0, 5
    andi    t1, t1, 0x3f
    bnez    t1, fabric_controller
    andi    t0, t0, 0x1f
    la      sp, __cluster_stack_top
    slli    t0, t0, 11
    sub     sp, sp, t0
    call    nfc_bare_core_main
1:  wfi
    j       1b
fabric_controller:
    li      t0, 0x10200040
    la      t1, _start
    li      t2, 8
2:  sw      t1, 0(t0)
    addi    t0, t0, 4
    addi    t2, t2, -1
    bnez    t2, 2b
    li      t0, 0x10200008
    li      t1, 0xff
    sw      t1, 0(t0)
3:  wfi
    j       3b
    .option pop
"#;

/// Defect 1: with the old start code the cluster cores start inside whatever function lies 128
/// bytes into the code, with the reset pattern in their registers, and fault (the message names
/// the core, its pc and the address); with the vector table the same program runs.
#[test]
fn the_old_boot_address_faults_and_the_vector_table_boots() {
    if !common::rv32_tools() {
        return;
    }
    let dir = common::temp_dir("sim-oldcrt0");
    let old = dir.join("old_crt0.S");
    std::fs::write(&old, OLD_CRT0).unwrap();
    let elf = build("pipeline", &[], Some(&old)).unwrap();
    let mut m = load(&elf);
    let e = m
        .run(10_000_000)
        .expect_err("the old start code cannot run")
        .to_string();
    assert!(e.contains("core ") && e.contains("at pc 0x1c0000"), "{e}");
    assert!(
        e.contains("0x5757") || e.contains("unknown instruction"),
        "{e}"
    );
    let elf = build("pipeline", &[], None).unwrap();
    assert_eq!(load(&elf).run(10_000_000).unwrap(), Stop::Exit { code: 0 });
}

fn compile(model: &Path, build: &Path, calib: &Path, extra: &[&str]) {
    let mut args = vec![
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "--input-norm",
        "128,128",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = common::nfc(&args);
    assert_eq!(code, 0, "{err}");
}

fn verify_gap8(build: &Path, inputs: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        inputs.to_str().unwrap(),
        "--backend",
        "gap8",
    ];
    args.extend_from_slice(extra);
    let (code, out, err) = common::nfc(&args);
    assert_eq!(code, 0, "{out}{err}");
    out
}

/// NanoFlowNet-s compiled into temp dir `name` with `extra` flags, calibrated on the shipped
/// frames: the build and the frames (None without the cross compiler).
fn nanoflownet_s(name: &str, extra: &[&str]) -> Option<(PathBuf, PathBuf)> {
    if !common::rv32_tools() {
        return None;
    }
    let root = common::root();
    let frames = root.join("examples/frames");
    let build = common::temp_dir(name);
    compile(
        &root.join("examples/nanoflownet-s.onnx"),
        &build,
        &frames,
        extra,
    );
    Some((build, frames))
}

/// The simulated cycles recorded in report.json: a total, an L3 share and every layer.
fn recorded_cycles(build: &Path) -> serde_json::Value {
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(build.join("report.json")).unwrap()).unwrap();
    let g = report["gap8_cycles"].clone();
    assert!(g["total"].as_u64().unwrap() > 0, "{g}");
    let layers = g["layers"].as_array().unwrap();
    let sum: u64 = layers.iter().map(|l| l["cycles"].as_u64().unwrap()).sum();
    assert!(sum <= g["total"].as_u64().unwrap(), "{g}");
    assert!(g["l3"].as_u64().unwrap() <= g["total"].as_u64().unwrap());
    let txt = std::fs::read_to_string(build.join("report.txt")).unwrap();
    assert!(
        txt.contains("simulated on the GAP8 cluster (gap8-sim)"),
        "{txt}"
    );
    g
}

/// Defects 2 and 3 and the backend: NanoFlowNet-s at the deployment budgets (30 KB of L2, every
/// intermediate tensor compared) and at 256 KB runs bit-exact on the simulator (the ELF's memory
/// check passes: it compared the budgets with regions sized at the plan's peaks and always exited
/// 2), and without the icache enable the same ELF is more than twice as slow.
#[test]
fn verify_backend_gap8_is_bit_exact_on_nanoflownet_s_at_30_and_256_kb() {
    let Some((build, frames)) = nanoflownet_s("sim-nfs30", &[]) else {
        return;
    };
    let model = common::root().join("examples/nanoflownet-s.onnx");
    let out = verify_gap8(&build, &frames, &["--layers"]);
    assert!(
        out.contains("all 1 samples bit-exact") && out.contains("intermediate tensors exact"),
        "{out}"
    );
    let at_30 = recorded_cycles(&build);
    let with_icache = at_30["total"].as_u64().unwrap();
    let build256 = common::temp_dir("sim-nfs256");
    compile(&model, &build256, &frames, &["--l2", "256000"]);
    let out = verify_gap8(&build256, &frames, &[]);
    assert!(out.contains("all 1 samples bit-exact"), "{out}");
    let at_256 = recorded_cycles(&build256);
    assert!(
        at_256["l3"].as_u64().unwrap() < at_30["l3"].as_u64().unwrap(),
        "more L2, less L3 traffic: {} against {}",
        at_256["l3"],
        at_30["l3"]
    );
    // defect 3: the same ELF without the fabric controller's icache enable
    let crt0 = build.join("runtime/gap8-bare/gap8_bare_crt0.S");
    let text = std::fs::read_to_string(&crt0).unwrap();
    let cut = text.replace(
        "li      t0, 0x10201400\n    li      t1, -1\n    sw      t1, 0(t0)\n",
        "",
    );
    assert_ne!(cut, text, "the start code enables the icache");
    std::fs::write(&crt0, cut).unwrap();
    std::fs::remove_file(build.join("gap8-bare/nfc.elf")).unwrap();
    let out = verify_gap8(&build, &frames, &[]);
    assert!(out.contains("all 1 samples bit-exact"), "{out}");
    let without = recorded_cycles(&build)["total"].as_u64().unwrap();
    assert!(
        without > 2 * with_icache,
        "icache off {without}, on {with_icache}"
    );
}

/// The shared NanoFlowNet on the simulator, bit-exact at the deployment budgets (every kept
/// tensor compared) and at 256 KB of L2, on two of the real pairs, its L3 in flight on the
/// micro-DMA; and its cycles without L3 (the inference less what core 0 spent on the micro-DMA)
/// within 10 % of the cluster model's measured 10,691,761 (the cluster timer's figure less the
/// byte-loop copies of commit 60ef396's ELF, whose plan this nfc's matches under `--cost-model
/// v2.3`, the model it was planned with).
#[test]
fn verify_backend_gap8_is_bit_exact_on_the_shared_nanoflownet() {
    let Some(shared) = common::shared() else {
        return;
    };
    if !common::rv32_tools() {
        return;
    }
    let pairs = common::temp_dir("sim-pairs");
    for p in common::pairs(&shared).iter().take(2) {
        std::os::unix::fs::symlink(p, pairs.join(p.file_name().unwrap())).unwrap();
    }
    let model = shared.join("models/nanoflownet.onnx");
    let build = common::temp_dir("sim-nfn30");
    compile(
        &model,
        &build,
        &shared.join("data/pairs"),
        &["--cost-model", "v2.3"],
    );
    let out = verify_gap8(&build, &pairs, &["--layers"]);
    assert!(out.contains("all 2 samples bit-exact"), "{out}");
    let g = recorded_cycles(&build);
    within(
        g["without_l3"].as_u64().unwrap(),
        10_691_761.0,
        0.10,
        "NanoFlowNet at 30 KB without L3",
    );
    let build256 = common::temp_dir("sim-nfn256");
    compile(
        &model,
        &build256,
        &shared.join("data/pairs"),
        &["--l2", "256000"],
    );
    let out = verify_gap8(&build256, &pairs, &[]);
    assert!(out.contains("all 2 samples bit-exact"), "{out}");
    recorded_cycles(&build256);
    // cost model v3, fitted on NanoFlowNet-s, holds on the shared NanoFlowNet's schedules
    for (b, what) in [(&build, "30 KB (v2.3 plan)"), (&build256, "256 KB")] {
        let (est, sim) = v3_estimate(b);
        within(
            est,
            sim as f64,
            0.10,
            &format!("v3 on NanoFlowNet at {what}"),
        );
    }
}

/// Cost model v3's simulated time of a build's schedule, and the cluster simulator's total over
/// its layers (after `verify --backend gap8`).
fn v3_estimate(build: &Path) -> (u64, u64) {
    let m = nfc::report::gap8::MeasuredBuild::read(build).unwrap();
    let t = nfc::plan::simulate::run(&nfc::target::COST_MODEL_V3, &m.geos, &m.schedule);
    (t.cycles_sim.round() as u64, m.layers.iter().sum())
}

/// Cost model v3 is what `plan::fit` makes of NanoFlowNet-s at 30 KB and 256 KB on the cluster
/// simulator, starting from v2's rates: the procedure reproduces the checked-in constants (to
/// their rounding), and v3 times both schedules within 10 % of the simulator, with at most 6 of
/// the layers above 1 % of the total outside 20 % (the issue's target is none).
#[test]
fn cost_model_v3_is_the_simulators_fit() {
    let mut builds = Vec::new();
    // the plans of cost model v2 (v2.4), which the fit was made on
    for (name, extra) in [
        ("sim-fit30", &["--cost-model", "v2"][..]),
        ("sim-fit256", &["--cost-model", "v2", "--l2", "256000"]),
    ] {
        let Some((build, frames)) = nanoflownet_s(name, extra) else {
            return;
        };
        let out = verify_gap8(&build, &frames, &[]);
        assert!(out.contains("bit-exact"), "{out}");
        builds.push(nfc::report::gap8::MeasuredBuild::read(&build).unwrap());
    }
    let runs: Vec<_> = builds.iter().map(|b| b.measured()).collect();
    let v3 = nfc::target::COST_MODEL_V3;
    let start = nfc::plan::fit::start(&v3, &nfc::target::COST_MODEL_V2);
    let mut got = nfc::plan::fit::fit(&start, &runs);
    let mut want = v3.clone();
    for c in nfc::target::KernelClass::RATED {
        let (g, w) = (*got.rate_mut(c).unwrap(), *want.rate_mut(c).unwrap());
        // equal to their three digits, or one unit of the last apart
        assert!(
            (g - w).abs() <= 1.01e-2 * w.abs(),
            "{c:?}: the fit gives {g}, v3 has {w}; the fit: {got:?}"
        );
        let (g, w) = (got.unit_cycles(c), want.unit_cycles(c));
        assert!(
            (g - w).abs() <= 1.01e-2 * w.abs(),
            "{c:?} per output unit: the fit gives {g}, v3 has {w}; the fit: {got:?}"
        );
    }
    for (g, w, what) in [
        (got.step_cycles, want.step_cycles, "step"),
        (got.launch_cycles, want.launch_cycles, "launch"),
    ] {
        assert!(
            (g - w).abs() <= 1.0 + 1e-3 * w,
            "{what}: the fit gives {g}, v3 has {w}"
        );
    }
    for b in &builds {
        let t = nfc::plan::simulate::run(&v3, &b.geos, &b.schedule);
        let sim: u64 = b.layers.iter().sum();
        within(
            t.cycles_sim.round() as u64,
            sim as f64,
            0.10,
            "v3 on NanoFlowNet-s",
        );
        let outside = t
            .layer_sim
            .iter()
            .zip(&b.layers)
            .filter(|&(&e, &g)| g * 100 >= sim && (e / g as f64 - 1.0).abs() > 0.2)
            .count();
        assert!(outside <= 6, "{outside} large layers outside 20 %");
    }
}

/// The micro-DMA really is in flight: NanoFlowNet-s at 30 KB with one wait removed, the wait of
/// the first step that waits for an L3 read issued just before it, gives a wrong output on the
/// simulator (the transfer has not landed when its bytes are used), as it does under the host's
/// adversarial DMA (`--async-check`), while the unmutated build is bit-exact. (With the old
/// runtime's copies by core 0 every L3 transfer was complete when issued: no wait could show.)
#[test]
fn a_removed_wait_for_an_l3_read_gives_a_wrong_output_on_the_simulator() {
    let Some((build, frames)) = nanoflownet_s("sim-nfs-mutated", &[]) else {
        return;
    };
    let c = build.join("nanoflownet_s.c");
    let text = std::fs::read_to_string(&c).unwrap();
    // the step table: one `{.kind = ...}` line per step, in order
    let steps: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with("{.kind = NFC_STEP_"))
        .collect();
    let field = |l: &str, name: &str| -> u32 {
        let at = l.find(name).unwrap() + name.len();
        l[at..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let l3_read = |l: &str| l.contains("NFC_MICRO_DMA") && field(l, ".src_space = ") == 2;
    let (n, line) = steps
        .iter()
        .enumerate()
        .find(|(n, l)| {
            // `.wait = {cluster, micro}`: the micro-DMA token is the step index + 1 of the
            // transfer waited for, here the step just before
            let micro = l
                .split(".wait = {")
                .nth(1)
                .and_then(|w| w.split(['}', ',']).nth(1))
                .map_or(0, |m| m.trim().parse::<usize>().unwrap());
            micro > 0 && micro == *n && l3_read(steps[micro - 1])
        })
        .expect("a step that waits for the L3 read just before it");
    let micro_wait = format!(", {n}}}");
    assert!(line.contains(&micro_wait), "{line}");
    let mutated = line.replacen(&micro_wait, ", 0}", 1);
    assert!(verify_gap8(&build, &frames, &[]).contains("bit-exact"));
    std::fs::write(&c, text.replacen(line, &mutated, 1)).unwrap();
    std::fs::remove_file(build.join("gap8-bare/nfc.elf")).unwrap();
    for backend in [&["--backend", "gap8"][..], &["--async-check"]] {
        let mut args = vec![
            "verify",
            build.to_str().unwrap(),
            "--inputs",
            frames.to_str().unwrap(),
        ];
        args.extend_from_slice(backend);
        let (code, out, err) = common::nfc(&args);
        assert_ne!(code, 0, "step {n}'s wait removed, {backend:?}: {out}{err}");
        assert!(
            err.contains("differ from the integer interpreter"),
            "{out}{err}"
        );
    }
}
