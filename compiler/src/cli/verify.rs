//! `nfc verify`: builds the generated program for a backend (the host, with the machine's C
//! compiler, or one emulated RV32 core under qemu), runs it on every sample and compares its
//! integer outputs (and, with `--layers`, every dumped intermediate tensor) with the integer
//! interpreter, bit for bit; then reports accuracy against the float model. On rv32 it also
//! records the instructions every layer retired in the build's report.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, bail};

use crate::io;
use crate::quant::{QGraph, interp};

/// Where the generated program runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// this machine (memcpy DMA, the 8 cores in turn)
    Host,
    /// one emulated RV32IMAC core: qemu-system-riscv32 -machine virt, counting instructions
    Rv32,
    /// the GAP8 ELF (make gap8-bare) on nfc's cycle-level simulator of the GAP8 cluster,
    /// timing every layer
    Gap8,
}

/// What `nfc verify` is asked to do.
pub struct VerifyArgs<'a> {
    /// the build directory
    pub build: &'a Path,
    /// a sample folder or a folder of them
    pub inputs: &'a Path,
    /// compare intermediate tensors too
    pub layers: bool,
    /// the C compiler
    pub cc: String,
    /// extra C flags
    pub extra_cflags: &'a str,
    /// where the program runs
    pub backend: Backend,
    /// run the host program with the adversarial asynchronous DMA (`make host-async`)
    pub async_check: bool,
    /// run the host program's cores as threads at once, with the adversarial DMA
    /// (`make host-threads`)
    pub threads: bool,
}

/// The network name of a build: the prefix of its `<name>_L3_Flash_Const.dat`.
pub fn network_name(build: &Path) -> anyhow::Result<String> {
    let mut names: Vec<String> = std::fs::read_dir(build)
        .with_context(|| format!("reading {}", build.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|f| f.strip_suffix("_L3_Flash_Const.dat").map(String::from))
        .collect();
    names.sort();
    match names.as_slice() {
        [one] => Ok(one.clone()),
        [] => bail!(
            "{}: no generated C (no *_L3_Flash_Const.dat); compile it with this nfc",
            build.display()
        ),
        _ => bail!(
            "{}: several networks ({}); give each its own build directory",
            build.display(),
            names.join(", ")
        ),
    }
}

/// Runs `make -C build TARGET` with the compiler and flags; the compiler's output on failure.
/// For the rv32 target the flags go to the cross compiler (RV32_EXTRA_CFLAGS).
pub fn make(build: &Path, target: &str, cc: &str, extra_cflags: &str) -> anyhow::Result<()> {
    let flags = if target == "rv32" {
        format!("RV32_EXTRA_CFLAGS={extra_cflags}")
    } else {
        format!("EXTRA_CFLAGS={extra_cflags}")
    };
    let out = Command::new("make")
        .arg("-B")
        .arg("-s")
        .arg("-C")
        .arg(build)
        .arg(target)
        .arg(format!("CC={cc}"))
        .arg(flags)
        .output()
        .context("running make (is it installed?)")?;
    if !out.status.success() {
        bail!(
            "building the {target} program failed (make -C {} {target}):\n{}{}",
            build.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

/// Fails with what to install when a tool the rv32 backend (or, with `qemu` false, the gap8
/// backend) needs is missing.
fn check_rv32_tools(qemu: bool) -> anyhow::Result<()> {
    let backend = if qemu { "rv32" } else { "gap8" };
    let mut tools = vec![(
        "riscv64-unknown-elf-gcc",
        "gcc-riscv64-unknown-elf and picolibc-riscv64-unknown-elf",
    )];
    if qemu {
        tools.push(("qemu-system-riscv32", "qemu-system-misc"));
    }
    for (tool, package) in tools {
        let found = Command::new(tool)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            bail!(
                "--backend {backend} needs {tool}, which is not installed (Debian: apt-get install {package})"
            );
        }
    }
    // gcc names a spec file it cannot find by its bare name
    let specs = Command::new("riscv64-unknown-elf-gcc")
        .arg("-print-file-name=picolibc.specs")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    if !specs.contains('/') {
        bail!(
            "--backend {backend} needs picolibc for riscv64-unknown-elf-gcc, which is not installed (Debian: apt-get install picolibc-riscv64-unknown-elf)"
        );
    }
    Ok(())
}

/// Integer codes from a .npy the host program wrote.
fn read_codes(path: &Path) -> anyhow::Result<Vec<i32>> {
    let t = io::npy::read(path)?;
    Ok(t.to_f32_vec().iter().map(|&v| v as i32).collect())
}

/// Codes of a raw dump (`<tensor>.bin`) of a tensor of type `q`.
fn read_dump(path: &Path, q: crate::quant::QType) -> anyhow::Result<Vec<i32>> {
    let b = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(match q {
        crate::quant::QType::I8 => b.iter().map(|&v| v as i8 as i32).collect(),
        crate::quant::QType::U8 => b.iter().map(|&v| v as i32).collect(),
        crate::quant::QType::I16 => b
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]) as i32)
            .collect(),
    })
}

/// The first index where two code vectors differ, with both values.
pub(super) fn first_difference(got: &[i32], want: &[i32]) -> Option<(usize, i32, i32)> {
    if got.len() != want.len() {
        return Some((got.len().min(want.len()), -1, -1));
    }
    got.iter()
        .zip(want)
        .position(|(a, b)| a != b)
        .map(|i| (i, got[i], want[i]))
}

/// The built programs of one backend and where they run.
struct Programs<'a> {
    /// the build directory as given (for messages)
    build: &'a Path,
    /// the build directory, absolute
    run_dir: std::path::PathBuf,
    /// `host`, `rv32` or `gap8-bare`
    folder: &'static str,
    /// the program for the outputs
    program: &'static str,
    /// the program that dumps intermediate tensors
    debug_program: &'static str,
    /// the rv32 backend (instruction profile, qemu time-outs)
    rv32: bool,
}

impl Programs<'_> {
    /// Builds the programs `a` asks for.
    fn build<'a>(a: &VerifyArgs<'a>) -> anyhow::Result<Programs<'a>> {
        let (folder, program, debug_program) = match a.backend {
            Backend::Host => {
                let (target, program) = if a.threads {
                    ("host-threads", "run-threads")
                } else if a.async_check {
                    ("host-async", "run-async")
                } else {
                    ("host", "run")
                };
                make(a.build, target, &a.cc, a.extra_cflags)?;
                if a.layers {
                    make(a.build, "host-debug", &a.cc, a.extra_cflags)?;
                }
                ("host", program, "run-debug")
            }
            Backend::Rv32 | Backend::Gap8 if a.async_check || a.threads => bail!(
                "--async-check and --threads run the host program (an adversarial DMA, the cores \
                 as threads); use --backend host with them (on --backend gap8 the cluster DMA is \
                 asynchronous as on the chip, and the cores run at once)"
            ),
            Backend::Gap8 => {
                check_rv32_tools(false)?;
                make(a.build, "gap8-bare", &a.cc, a.extra_cflags)?;
                ("gap8-bare", "nfc.elf", "nfc.elf")
            }
            Backend::Rv32 => {
                check_rv32_tools(true)?;
                make(a.build, "rv32", &a.cc, a.extra_cflags)?;
                // one program for both; the dumps get a run of their own so that their file
                // writes stay out of the measured instructions
                ("rv32", "run", "run")
            }
        };
        Ok(Programs {
            build: a.build,
            run_dir: std::fs::canonicalize(a.build)?,
            folder,
            program,
            debug_program,
            rv32: a.backend == Backend::Rv32,
        })
    }

    /// Runs `program` on sample `dir`, writing raw output codes to `out`; the program's output
    /// and why it failed when it does.
    fn run(&self, program: &str, dir: &Path, out: &Path, extra: &[&str]) -> anyhow::Result<()> {
        let folder = self.folder;
        let o = Command::new(self.run_dir.join(folder).join(program))
            .arg(dir)
            .arg(out)
            .arg("--raw")
            .args(extra)
            .output()
            .with_context(|| format!("running {}/{folder}/{program}", self.build.display()))?;
        if !o.status.success() {
            let why = match (self.rv32, o.status.code()) {
                (true, Some(124)) => " (timed out: NFC_RV32_TIMEOUT, default 600 s)".to_string(),
                (_, Some(c)) => format!(" (exit status {c})"),
                (_, None) => " (killed by a signal)".to_string(),
            };
            bail!(
                "{}/{folder}/{program} failed on {}{why}:\n{}{}",
                self.build.display(),
                dir.display(),
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
        }
        Ok(())
    }
}

/// Compares the program's output codes (in `out`) with the interpreter's `want`; the C's codes
/// and what differs, if anything.
fn compare_outputs(
    q: &QGraph,
    out: &Path,
    want: &[Vec<i32>],
) -> anyhow::Result<(Vec<Vec<i32>>, Option<String>)> {
    let mut got_all = Vec::new();
    let mut line = String::new();
    for (k, &o) in q.outputs.iter().enumerate() {
        let path = if q.outputs.len() == 1 {
            out.to_path_buf()
        } else {
            out.join(format!("{}.npy", crate::emit::c_ident(&q.tensors[o].name)))
        };
        let got = read_codes(&path)?;
        if let Some((i, g, w)) = first_difference(&got, &want[k]) {
            line.push_str(&format!(
                " output '{}' differs at index {i}: C {g}, interpreter {w};",
                q.tensors[o].name
            ));
        }
        got_all.push(got);
    }
    Ok((got_all, (!line.is_empty()).then_some(line)))
}

/// Compares every intermediate tensor the debug program dumped into `dump` with the
/// interpreter's (`observed`, by tensor id); whether all agree, and the line saying so or naming
/// the first layer that differs.
fn compare_layers(
    q: &QGraph,
    dump: &Path,
    observed: &[Option<Vec<i32>>],
) -> anyhow::Result<(bool, String)> {
    let (mut compared, mut first_bad) = (0, None);
    for (li, l) in q.layers.iter().enumerate() {
        let f = dump.join(format!("{}.bin", l.output));
        if !f.is_file() {
            continue;
        }
        compared += 1;
        let got = read_dump(&f, q.tensors[l.output].qtype)?;
        let want = observed[l.output].as_deref().unwrap_or(&[]);
        if first_bad.is_none()
            && let Some(d) = first_difference(&got, want)
        {
            first_bad = Some((li, d));
        }
    }
    Ok(match first_bad {
        Some((li, (i, g, w))) => (
            false,
            format!(
                " first differing layer {li} '{}' ({}) at index {i}: C {g}, interpreter {w};",
                q.layers[li].name,
                q.layers[li].op.name()
            ),
        ),
        None => (true, format!(" {compared} intermediate tensors exact;")),
    })
}

/// Accuracy of the samples against the float model: SQNR (all outputs pooled, and per output
/// where there are several) and, with ground truth, EPE.
#[derive(Default)]
struct Accuracy {
    sqnr: Vec<f64>,
    per_output: Vec<Vec<f64>>,
    epe_float: Vec<f64>,
    epe_quant: Vec<f64>,
}

impl Accuracy {
    /// Adds the figures of `codes` (what the C produced, every output) on sample `dir` with
    /// float inputs `tensors`; the text for the sample's line.
    fn add(
        &mut self,
        g: &crate::ir::Graph,
        q: &QGraph,
        tensors: &[crate::ir::Tensor],
        codes: &[Vec<i32>],
        dir: &Path,
    ) -> anyhow::Result<String> {
        let f = crate::interp::run(g, tensors)?;
        let mut pooled = crate::quant::report::ErrorAcc::default();
        let mut each = Vec::new();
        for (k, (&o, c)) in q.outputs.iter().zip(codes).enumerate() {
            let mut acc = crate::quant::report::ErrorAcc::default();
            acc.add(
                &f[k].to_f32_vec(),
                &interp::dequantize(q, o, c).to_f32_vec(),
            );
            pooled.merge(&acc);
            each.push(acc.sqnr());
        }
        let s = pooled.sqnr();
        self.sqnr.push(s);
        let mut figures = format!(" SQNR {s:.2} dB vs float;");
        if each.len() > 1 {
            let named: Vec<String> = q
                .outputs
                .iter()
                .zip(&each)
                .map(|(&o, db)| format!("'{}' {db:.2}", q.tensors[o].name))
                .collect();
            figures = format!(
                " SQNR {s:.2} dB vs float over all outputs ({} dB);",
                named.join(", ")
            );
        }
        self.per_output.resize(each.len(), Vec::new());
        for (k, db) in each.into_iter().enumerate() {
            self.per_output[k].push(db);
        }
        let deq = interp::dequantize(q, q.outputs[0], &codes[0]);
        let gt = dir.join("flow_gt.flo");
        if gt.is_file() && deq.shape.len() == 4 && deq.shape[1] == 2 {
            use crate::report::flow;
            let truth = flow::read_flo(&gt)?;
            let ef = flow::epe(&flow::to_pixels(&f[0], truth.width, truth.height)?, &truth)?;
            let eq = flow::epe(&flow::to_pixels(&deq, truth.width, truth.height)?, &truth)?;
            self.epe_float.push(ef);
            self.epe_quant.push(eq);
            figures.push_str(&format!(" EPE {eq:.3} px (float {ef:.3} px);"));
        }
        Ok(figures)
    }

    /// The closing line: mean SQNR (with several outputs: pooled, and each output's) and EPE.
    fn summary(&self, q: &QGraph) -> String {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let mut s = format!(
            "mean SQNR {:.2} dB against the float model",
            mean(&self.sqnr)
        );
        if self.per_output.len() > 1 {
            let each: Vec<String> = q
                .outputs
                .iter()
                .zip(&self.per_output)
                .map(|(&o, v)| format!("'{}' {:.2} dB", q.tensors[o].name, mean(v)))
                .collect();
            s.push_str(&format!(
                " over all outputs (per output {})",
                each.join(", ")
            ));
        }
        if !self.epe_quant.is_empty() {
            s.push_str(&format!(
                ", mean EPE {:.3} px (float model {:.3} px)",
                mean(&self.epe_quant),
                mean(&self.epe_float)
            ));
        }
        s
    }
}

/// Runs the verify command: builds the programs, then per sample runs the program and the integer
/// interpreter and compares them (every output; with `--layers` every dumped tensor), and reports
/// the accuracy of what the C produced against the float model.
pub fn verify(a: &VerifyArgs) -> anyhow::Result<()> {
    let q = QGraph::load(&super::compile::build_model_file(a.build))?;
    let name = network_name(a.build)?;
    let programs = Programs::build(a)?;
    let norm = q.input_norm.unwrap_or_default();
    let names: Vec<String> = q
        .inputs
        .iter()
        .map(|&i| q.tensors[i].name.clone())
        .collect();
    let samples =
        crate::quant::calibrate::sample_dirs(a.inputs, names.first().map_or("", |s| s.as_str()))?;
    let (float, float_missing) = float_model(&q);
    let work = std::env::temp_dir().join(format!("nfc-verify-{}", std::process::id()));
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    print_header(a, &name, samples.len());
    let gap8 = (a.backend == Backend::Gap8)
        .then(|| super::gap8::Gap8Elf::read(a.build, &name))
        .transpose()?;
    let mut gap8_profiles: Vec<(String, crate::report::gap8::Profile)> = Vec::new();
    let mut failures = 0;
    let mut profiles: Vec<(String, crate::report::rv32::Profile)> = Vec::new();
    let mut accuracy = Accuracy::default();
    let bar = crate::progress::stage("verify", samples.len());
    for dir in &samples {
        bar.step();
        let label = dir
            .file_name()
            .map_or(dir.display().to_string(), |f| f.to_string_lossy().into());
        let tensors = q
            .inputs
            .iter()
            .zip(&names)
            .map(|(&i, n)| io::read_input(&io::sample_file(dir, n)?, &q.tensors[i].shape, norm))
            .collect::<crate::Result<Vec<_>>>()?;
        let codes = (0..q.inputs.len())
            .map(|k| interp::quantize_input(&q, k, &tensors[k]))
            .collect::<crate::Result<Vec<_>>>()?;
        let mut observed: Vec<Option<Vec<i32>>> = vec![None; q.tensors.len()];
        let want = interp::run_codes(&q, codes.clone(), |t, y| observed[t] = Some(y.to_vec()))?;
        let out = if q.outputs.len() == 1 {
            work.join("out.npy")
        } else {
            work.join("out")
        };
        if q.outputs.len() > 1 {
            std::fs::create_dir_all(&out)?;
        }
        let profile_file = work.join("profile.txt");
        let (got, mut exact, mut line) = if let Some(elf) = &gap8 {
            let r = elf.run(&q, &codes, &want, a.layers.then_some(&observed[..]))?;
            let (exact, line) = gap8_verdict(&q, &r, &want);
            gap8_profiles.push((label.clone(), r.profile));
            (r.outputs, exact, line)
        } else {
            if programs.rv32 {
                let profile = profile_file.to_string_lossy();
                programs.run(programs.program, dir, &out, &["--profile", &profile])?;
            } else {
                programs.run(programs.program, dir, &out, &[])?;
            }
            let (got, differs) = compare_outputs(&q, &out, &want)?;
            (got, differs.is_none(), differs.unwrap_or_default())
        };
        if a.layers && gap8.is_none() {
            let dump = work.join("dump");
            let _ = std::fs::remove_dir_all(&dump);
            std::fs::create_dir_all(&dump)?;
            let dump_arg = dump.to_str().unwrap_or(".");
            programs.run(programs.debug_program, dir, &out, &["--dump", dump_arg])?;
            let (layers_exact, text) = compare_layers(&q, &dump, &observed)?;
            exact &= layers_exact;
            line.push_str(&text);
        }
        if !exact {
            failures += 1;
        }
        // the figures are those of what the C produced, bit-exact or not
        let mut figures = match &float {
            Some(g) => accuracy.add(g, &q, &tensors, &got, dir)?,
            None => String::new(),
        };
        if programs.rv32 {
            let p = crate::report::rv32::read(&profile_file, q.layers.len())?;
            figures.push_str(&format!(
                " {} instructions;",
                crate::report::inspect::grouped(p.total)
            ));
            profiles.push((label.clone(), p));
        }
        bar.println(&format!(
            "{label:<16} {}{line}{figures}",
            if exact { "exact" } else { "DIFFERS" }
        ));
    }
    drop(bar);
    let _ = std::fs::remove_dir_all(&work);
    if accuracy.sqnr.is_empty() {
        println!("({float_missing}: no accuracy figures)");
    } else {
        println!("{}", accuracy.summary(&q));
    }
    if let Some((sample, p)) = profiles.first()
        && failures == 0
    {
        record_profile(a.build, &q, sample, p, &profiles)?;
    }
    if !gap8_profiles.is_empty() && failures == 0 {
        record_gap8(a.build, &q, &gap8_profiles)?;
    }
    if failures > 0 {
        bail!(
            "{failures} of {} samples differ from the integer interpreter",
            samples.len()
        );
    }
    println!(
        "all {} samples bit-exact with the integer interpreter",
        samples.len()
    );
    Ok(())
}

/// The first line of `nfc verify`: the build, the program it runs and how it was built.
fn print_header(a: &VerifyArgs, name: &str, samples: usize) {
    match a.backend {
        Backend::Host => println!(
            "verify {} ({name}): host build with {} -std=c99 -Wall -Wextra -Werror -O2 {}{}; {} samples",
            a.build.display(),
            a.cc,
            a.extra_cflags,
            if a.threads {
                " -DNFC_ASYNC_CHECK -DNFC_HOST_THREADS -DNFC_TEAM (adversarial asynchronous DMA, the 8 cores as threads)"
            } else if a.async_check {
                " -DNFC_ASYNC_CHECK (adversarial asynchronous DMA)"
            } else {
                ""
            },
            samples
        ),
        Backend::Rv32 => println!(
            "verify {} ({name}): rv32 build (riscv64-unknown-elf-gcc -march=rv32imac -mabi=ilp32 -O2 {}) on qemu-system-riscv32 -icount shift=0; {} samples",
            a.build.display(),
            a.extra_cflags,
            samples
        ),
        Backend::Gap8 => println!(
            "verify {} ({name}): make gap8-bare (riscv64-unknown-elf-gcc -march=rv32imc -O3, Xpulpv2 as .insn {}) on nfc's cycle-level GAP8 cluster simulator; {} samples",
            a.build.display(),
            a.extra_cflags,
            samples
        ),
    }
}

/// A simulated run's verdict: exact or not, and its line (the first difference of every output,
/// the layers' comparison, the cycles and the simulator's speed).
fn gap8_verdict(q: &QGraph, r: &super::gap8::Gap8Sample, want: &[Vec<i32>]) -> (bool, String) {
    let mut line = String::new();
    for (k, (g, w)) in r.outputs.iter().zip(want).enumerate() {
        if let Some((i, gv, wv)) = first_difference(g, w) {
            line.push_str(&format!(
                " output '{}' differs at index {i}: simulated {gv}, interpreter {wv};",
                q.tensors[q.outputs[k]].name
            ));
        }
    }
    let mut exact = line.is_empty();
    if let Some((layers_exact, text)) = &r.layers {
        exact &= layers_exact;
        line.push_str(text);
    }
    line.push_str(&format!(
        " {} cycles ({} waiting on L3; simulated in {:.1} s, {:.1} MIPS);",
        crate::report::inspect::grouped(r.profile.total),
        crate::report::inspect::grouped(r.profile.l3()),
        r.seconds,
        r.instructions as f64 / r.seconds.max(1e-9) / 1e6
    ));
    (exact, line)
}

/// Records the first sample's simulated cycles per layer (and every sample's total) in the
/// build's report, and says so.
fn record_gap8(
    build: &Path,
    q: &QGraph,
    profiles: &[(String, crate::report::gap8::Profile)],
) -> anyhow::Result<()> {
    let (sample, p) = &profiles[0];
    let families = crate::ops::classify_all(q)?;
    let classes: Vec<String> = (0..q.layers.len())
        .map(|i| crate::emit::kernel::kernel(q, i, &families[i]).class())
        .collect();
    let totals: Vec<u64> = profiles.iter().map(|(_, p)| p.total).collect();
    crate::report::gap8::record(build, p, sample, &totals, &classes)?;
    println!(
        "gap8: {} cycles per inference on {sample} ({:.2} frames/s at 230 MHz; waiting on L3 {}, without it {}); per layer in {}/report.txt and report.json",
        crate::report::inspect::grouped(p.total),
        230e6 / p.total.max(1) as f64,
        crate::report::inspect::grouped(p.l3()),
        crate::report::inspect::grouped(p.total.saturating_sub(p.l3())),
        build.display()
    );
    Ok(())
}

/// The float model, when it is still where the build was compiled from, imported as it was
/// then; else None and what to say instead of the accuracy figures.
fn float_model(q: &QGraph) -> (Option<crate::ir::Graph>, String) {
    let source = Path::new(&q.source);
    if !source.is_file() {
        return (None, format!("float model {} not found", q.source));
    }
    match crate::load_model(source, &q.import) {
        Ok(g) => (
            Some(g),
            format!("float model {} compared on no sample", q.source),
        ),
        Err(e) => (
            None,
            format!("float model {} does not load ({e})", q.source),
        ),
    }
}

/// Records the rv32 instruction profile of `sample` (and every sample's total) in the build's
/// report, and says so.
fn record_profile(
    build: &Path,
    q: &QGraph,
    sample: &str,
    p: &crate::report::rv32::Profile,
    profiles: &[(String, crate::report::rv32::Profile)],
) -> anyhow::Result<()> {
    let families = crate::ops::classify_all(q)?;
    let classes: Vec<String> = (0..q.layers.len())
        .map(|i| crate::emit::kernel::kernel(q, i, &families[i]).class())
        .collect();
    let totals: Vec<u64> = profiles.iter().map(|(_, p)| p.total).collect();
    let macs = crate::report::rv32::record(build, p, sample, &totals, &classes)?;
    println!(
        "rv32: {} instructions per inference on {sample} ({:.2} per MAC; kernels {}, DMA copies {}); per layer in {}/report.txt and report.json",
        crate::report::inspect::grouped(p.total),
        p.total as f64 / macs.max(1) as f64,
        crate::report::inspect::grouped(p.kernels()),
        crate::report::inspect::grouped(p.dma()),
        build.display()
    );
    Ok(())
}
