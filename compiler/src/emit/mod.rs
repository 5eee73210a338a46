//! The C emitter: turns a quantized graph, its plan and its schedule into a build directory a
//! user can compile. It makes no decisions: every tile, offset, stride, shift and multiplier comes
//! from the plan, the schedule or the quantized graph; this module only gathers them into the
//! templates' context, and the templates (in `templates/`) loop, print and branch on the values
//! they are given; they compute no sizes or offsets.
//!
//! Files: `<name>.h` (API and every memory size), `<name>.c` (kernels, schedule table, entry
//! points), `<name>_L3_Flash_Const.dat` (the weight image), `main.c` (the host and rv32 program),
//! `rv32_run.sh` (its qemu wrapper), `gap8_main.c`, `gap8_bare_main.c`, `Makefile`, `gap8.mk`, `README.md` and the
//! runtime sources under `runtime/`.

pub mod image;
pub mod kernel;
pub mod selftest;
pub mod steps;

use minijinja::{Environment, UndefinedBehavior};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::plan::schedule::{Engine, Schedule, Space, Step, Waits};
use crate::plan::{Plan, TensorHome};
use crate::quant::qgraph::QGraph;
pub use steps::{PointwiseStep, StepForm, StepRef, step_macs};

/// The templates, compiled into nfc so a build never depends on files next to the binary.
const TEMPLATES: &[(&str, &str)] = &[
    ("network.h", include_str!("../../../templates/network.h.j2")),
    ("network.c", include_str!("../../../templates/network.c.j2")),
    ("kernels.c", include_str!("../../../templates/kernels.c.j2")),
    ("main.c", include_str!("../../../templates/main.c.j2")),
    (
        "rv32_run.sh",
        include_str!("../../../templates/rv32_run.sh.j2"),
    ),
    (
        "gap8_main.c",
        include_str!("../../../templates/gap8_main.c.j2"),
    ),
    (
        "gap8_bare_main.c",
        include_str!("../../../templates/gap8_bare_main.c.j2"),
    ),
    ("Makefile", include_str!("../../../templates/Makefile.j2")),
    ("gap8.mk", include_str!("../../../templates/gap8.mk.j2")),
    ("README.md", include_str!("../../../templates/README.md.j2")),
];

/// The runtime sources copied into every build, by their path under `runtime/`.
pub const RUNTIME: &[(&str, &str)] = &[
    (
        "nfc_runtime.h",
        include_str!("../../../runtime-c/nfc_runtime.h"),
    ),
    (
        "nfc_kernels.h",
        include_str!("../../../runtime-c/nfc_kernels.h"),
    ),
    ("nfc_exec.c", include_str!("../../../runtime-c/nfc_exec.c")),
    (
        "nfc_control.h",
        include_str!("../../../runtime-c/nfc_control.h"),
    ),
    (
        "nfc_control.c",
        include_str!("../../../runtime-c/nfc_control.c"),
    ),
    (
        "host/nfc_host.c",
        include_str!("../../../runtime-c/host/nfc_host.c"),
    ),
    (
        "host/nfc_files.c",
        include_str!("../../../runtime-c/host/nfc_files.c"),
    ),
    (
        "host/nfc_io.h",
        include_str!("../../../runtime-c/host/nfc_io.h"),
    ),
    (
        "host/nfc_io.c",
        include_str!("../../../runtime-c/host/nfc_io.c"),
    ),
    (
        "gap8/nfc_gap8.c",
        include_str!("../../../runtime-c/gap8/nfc_gap8.c"),
    ),
    (
        "rv32/nfc_rv32.c",
        include_str!("../../../runtime-c/rv32/nfc_rv32.c"),
    ),
    (
        "gap8-bare/nfc_gap8_bare.c",
        include_str!("../../../runtime-c/gap8-bare/nfc_gap8_bare.c"),
    ),
    (
        "gap8-bare/nfc_bare_twin.c",
        include_str!("../../../runtime-c/gap8-bare/nfc_bare_twin.c"),
    ),
    (
        "gap8-bare/gap8_bare_crt0.S",
        include_str!("../../../runtime-c/gap8-bare/gap8_bare_crt0.S"),
    ),
    (
        "gap8-bare/gap8_bare_image.S",
        include_str!("../../../runtime-c/gap8-bare/gap8_bare_image.S"),
    ),
    (
        "gap8-bare/gap8_bare.ld",
        include_str!("../../../runtime-c/gap8-bare/gap8_bare.ld"),
    ),
];

/// A graph input or output as the API sees it.
#[derive(Debug, Serialize)]
struct IoCtx {
    /// C identifier
    ident: String,
    /// the tensor name
    name: String,
    /// C element type
    ctype: &'static str,
    /// helper suffix (i8, u8, i16)
    t: &'static str,
    /// element count
    elements: usize,
    /// bytes
    bytes: usize,
    /// shape, for the .npy header
    shape: Vec<usize>,
    /// real value of one code, printed exactly
    scale: String,
    /// code range
    min: i32,
    /// code range
    max: i32,
}

/// One line of the step table, already in C initializer form.
#[derive(Debug, Serialize)]
struct StepCtx {
    /// the initializer
    init: String,
}

/// A dumpable layer output.
#[derive(Debug, Serialize)]
struct DumpCtx {
    layer: usize,
    tensor: usize,
    space: usize,
    offset: usize,
    bytes: usize,
}

/// Sizes stated in the header.
#[derive(Debug, Serialize)]
struct Sizes {
    l1_budget: usize,
    l2_budget: usize,
    l3_budget: usize,
    l1_used: usize,
    l2_arena: usize,
    l2_staging: usize,
    l2_used: usize,
    l3_used: usize,
    flash: usize,
    io: usize,
    steps: usize,
    tables: usize,
}

/// The emulated RISC-V machine's memory map for the rv32 build (linker symbols and qemu's RAM).
#[derive(Debug, Serialize)]
struct Rv32Layout {
    /// bytes for code and constants from 0x80000000, in hex
    code_hex: String,
    /// where the RAM region starts, in hex
    ram_base_hex: String,
    /// bytes of RAM, in hex
    ram_hex: String,
    /// the RAM region in MiB, for the comment
    ram_mib: usize,
    /// the machine's memory for `qemu -m`, in MiB
    qemu_mib: usize,
}

const MIB: usize = 1 << 20;

/// `sizeof(nfc_step)` in `runtime-c/nfc_runtime.h` on every target nfc builds for (a 1-byte kind,
/// a 2-byte layer, then the 40-byte union at 4-byte alignment; no pointers, so the same on the
/// 32-bit and 64-bit ABIs).
pub const STEP_BYTES: usize = 52;

/// Code and constants get the step table (`sizeof(nfc_step)`, [`STEP_BYTES`], a step), the kernels' tables and
/// 8 MiB for code; RAM gets the three memories at their budgets, the weight image, the program's
/// float and code copies of every input and output (reading a sample holds one more), and 8 MiB
/// for the stack, stdio and the profile.
fn rv32_layout(sizes: &Sizes, io_elements: usize) -> Rv32Layout {
    let code = (sizes.steps * STEP_BYTES + sizes.tables + 8 * MIB).div_ceil(MIB) * MIB;
    let ram = (sizes.l1_budget
        + sizes.l2_budget
        + sizes.l3_budget
        + sizes.flash
        + 3 * 4 * io_elements
        + 2 * sizes.io
        + 8 * MIB)
        .div_ceil(MIB)
        * MIB;
    let base = 0x8000_0000usize + code;
    Rv32Layout {
        code_hex: format!("{code:x}"),
        ram_base_hex: format!("{base:x}"),
        ram_hex: format!("{ram:x}"),
        ram_mib: ram / MIB,
        qemu_mib: (code + ram) / MIB + 1,
    }
}

/// The cluster stacks as the templates read them.
#[derive(Debug, Serialize)]
struct Stacks {
    master: u32,
    other: u32,
}

#[derive(Debug, Serialize)]
struct Context {
    name: String,
    upper: String,
    source: String,
    cost_model: String,
    /// the GAP8 cluster task's stacks (`gap8.mk`)
    stacks: Stacks,
    sizes: Sizes,
    rv32: Rv32Layout,
    inputs: Vec<IoCtx>,
    outputs: Vec<IoCtx>,
    kernels: Vec<kernel::KernelCtx>,
    /// the GAP8 1x1 step functions to define, one per name (`steps::pointwise_step_functions`)
    pointwise_steps: Vec<PointwiseStep>,
    /// their pack functions, one per shape (`steps::pointwise_packs`)
    pointwise_packs: Vec<steps::PackFn>,
    /// the L1 offset of the pack functions' buffers in every layout (`plan::layout::PACK_OFFSET`)
    pack_offset: usize,
    layer_names: Vec<String>,
    layer_start: Vec<usize>,
    steps: Vec<StepCtx>,
    dumps: Vec<DumpCtx>,
    norm_mean: String,
    norm_scale: String,
    cycles_est: String,
    macs: u64,
    /// one `[1, 2, h, w]` output: a flow field, for which the self-test applications also print
    /// the balance error and yaw-rate command
    flow: bool,
}

/// A C identifier from a name: letters, digits and `_`, not starting with a digit.
pub fn c_ident(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, 'n');
    }
    out
}

/// A double as a C literal that reads back as exactly the same value.
fn c_double(v: f64) -> String {
    let s = format!("{v:e}");
    if v.is_finite() { s } else { "0.0".into() }
}

/// An f32 as a C float literal that reads back as exactly the same value.
fn c_float(v: f32) -> String {
    format!("{:e}f", v)
}

fn space_index(s: Space) -> usize {
    match s {
        Space::L1 => 0,
        Space::L2 => 1,
        Space::L3 => 2,
        Space::Flash => 3,
        Space::Caller(n) => 4 + n,
    }
}

/// One step as a C99 designated initializer, every field named (so a reordered `nfc_step` cannot
/// silently shift values between fields); a transfer's `deferred` is [`crate::plan::release`]'s.
fn step_init(s: &Step, w: &Waits, deferred: bool, kernels: &[kernel::KernelCtx]) -> String {
    // a token is the transfer's step index + 1; 0 waits for nothing
    let token = |t: Option<usize>| t.map_or(0, |n| n + 1);
    let wait = format!(".wait = {{{}, {}}}", token(w.cluster), token(w.micro));
    match s {
        Step::Dma {
            engine,
            from,
            to,
            strides,
            ..
        } => {
            let e = match engine {
                Engine::Cluster => "NFC_CLUSTER_DMA",
                Engine::Micro => "NFC_MICRO_DMA",
            };
            format!(
                "{{.kind = NFC_STEP_DMA, .deferred = {}, .layer = 0, {wait}, .u.dma = {{.engine = {e}, .src_space = {}, .dst_space = {}, .src = {}, .dst = {}, .chunks = {}, .chunk = {}, .src_stride = {}, .dst_stride = {}}}}}",
                u8::from(deferred),
                space_index(from.space),
                space_index(to.space),
                from.offset,
                to.offset,
                strides.chunks,
                strides.chunk,
                strides.from_stride,
                strides.to_stride
            )
        }
        Step::Kernel { layer, tile: t, .. } => {
            let (cs, gs) = steps::tile_split(&kernels[*layer], t);
            format!(
                "{{.kind = NFC_STEP_KERNEL, .deferred = 0, .layer = {layer}, {wait}, .u.tile = {{.o0 = {}, .o1 = {}, .c0 = {}, .c1 = {}, .k0 = {}, .k1 = {}, .i0 = {}, .i1 = {}, .first = {}, .last = {}, .cs = {cs}, .gs = {gs}, .in = {}, .in2 = {}, .w = {}, .out = {}, .acc = {}}}}}",
                t.rows.0,
                t.rows.1,
                t.channels.0,
                t.channels.1,
                t.in_channels.0,
                t.in_channels.1,
                t.in_rows.0,
                t.in_rows.1,
                t.first as u8,
                t.last as u8,
                t.input,
                t.input2.unwrap_or(0),
                t.weights,
                t.output,
                t.acc.unwrap_or(0)
            )
        }
    }
}

fn io_ctx(q: &QGraph, t: usize) -> IoCtx {
    let qt = &q.tensors[t];
    let k: kernel::ElemType = qt.qtype.into();
    let elements = crate::ir::numel(&qt.shape);
    IoCtx {
        ident: c_ident(&qt.name),
        name: qt.name.replace(['"', '\\', '\n'], "_"),
        ctype: qt.qtype.c_type(),
        t: k.t,
        elements,
        bytes: elements * qt.qtype.bytes(),
        shape: qt.shape.clone(),
        scale: c_double(qt.scale),
        min: k.min,
        max: k.max,
    }
}

/// Checks what the kernels assume of the plan, beyond what the schedule checker replays: a
/// tile's loaded input rows hold every row its output rows read, and tile coordinates fit the
/// table's 16-bit fields.
fn check_tiles(q: &QGraph, s: &Schedule, kernels: &[kernel::KernelCtx], file: &str) -> Result<()> {
    for st in &s.steps {
        let Step::Kernel { layer, tile, .. } = st else {
            continue;
        };
        let k = &kernels[*layer];
        let l = &q.layers[*layer];
        let fail = |msg: String| Error::Codegen {
            file: file.to_string(),
            layer: l.name.clone(),
            op: l.op.name().to_string(),
            msg,
        };
        let (o0, o1) = tile.rows;
        let (i0, i1) = tile.in_rows;
        let needed: Option<(usize, usize)> = match k.kind {
            "conv" if k.conv.transposed => {
                // input row iy reaches output row iy * sy - pt + ky
                let w = &k.window;
                let rows = (0..k.h).filter(|&iy| {
                    (0..w.kh).any(|ky| {
                        (iy * w.sy + ky)
                            .checked_sub(w.pt)
                            .is_some_and(|oy| (o0..o1).contains(&oy))
                    })
                });
                rows.clone().min().zip(rows.max())
            }
            "conv" | "pool" => {
                let rows = (o0..o1).flat_map(|oy| {
                    (0..k.window.kh).filter_map(move |ky| {
                        (oy * k.window.sy + ky * k.window.dy)
                            .checked_sub(k.window.pt)
                            .filter(|&iy| iy < k.h)
                    })
                });
                rows.clone().min().zip(rows.max())
            }
            "resize" => {
                let taps = &k.resize.taps_y[o0..o1];
                let lo = taps.iter().map(|t| t[0].min(t[1])).min();
                let hi = taps.iter().map(|t| t[0].max(t[1])).max();
                lo.zip(hi).map(|(a, b)| (a as usize, b as usize))
            }
            "gap" => Some((0, k.h - 1)),
            _ => Some((o0, o1 - 1)),
        };
        if let Some((lo, hi)) = needed
            && (lo < i0 || hi >= i1)
        {
            return Err(fail(format!(
                "found a tile whose output rows {o0}..{o1} read input rows {lo}..={hi} but only rows {i0}..{i1} are loaded (internal error, please report)"
            )));
        }
        if [o1, tile.channels.1, tile.in_channels.1, i1]
            .iter()
            .any(|&v| v > u16::MAX as usize)
        {
            return Err(fail(
                "supports tensors of at most 65535 rows and channels".into(),
            ));
        }
    }
    Ok(())
}

/// Every layer output the schedule keeps in L2 or L3, where it is: what the debug build dumps.
fn dump_contexts(q: &QGraph, plan: &Plan) -> Vec<DumpCtx> {
    q.layers
        .iter()
        .enumerate()
        .filter_map(|(li, l)| {
            let t = &q.tensors[l.output];
            let bytes = crate::ir::numel(&t.shape) * t.qtype.bytes();
            let (space, offset) = match plan.homes[l.output] {
                TensorHome::L2 { offset } => (1, offset),
                TensorHome::L3 { offset } => (2, offset),
                _ => return None,
            };
            Some(DumpCtx {
                layer: li,
                tensor: l.output,
                space,
                offset,
                bytes,
            })
        })
        .collect()
}

/// The bytes of the kernels' constant tables (lookup tables, rescales, resize taps).
fn table_bytes(kernels: &[kernel::KernelCtx]) -> usize {
    kernels
        .iter()
        .map(|k| {
            4 * (k.lut.table.len() + k.rescale.mult.len() + k.rescale.shift.len())
                + 12 * (k.resize.taps_x.len() + k.resize.taps_y.len())
        })
        .sum()
}

/// The template environment: strict about undefined values, every template of the build added.
fn environment() -> Result<Environment<'static>> {
    let mut env = Environment::new();
    env.set_undefined_behavior(UndefinedBehavior::Strict);
    env.set_trim_blocks(true);
    env.set_lstrip_blocks(true);
    for (n, src) in TEMPLATES {
        env.add_template(n, src).map_err(template_error)?;
    }
    Ok(env)
}

/// The files of a build directory, as (relative path, contents), in a fixed order; `selftest`
/// is the input codes the GAP8 application's self-test runs (None: zero codes).
pub fn emit(
    q: &QGraph,
    plan: &Plan,
    s: &Schedule,
    name: &str,
    selftest: Option<Vec<Vec<i32>>>,
) -> Result<Vec<(String, Vec<u8>)>> {
    let file = q.source.clone();
    let families = crate::ops::classify_all(q)?;
    let (kernels, pointwise_steps) = kernel_contexts(q, s, &families);
    check_tiles(q, s, &kernels, &file)?;
    if s.waits.len() != s.steps.len() {
        return Err(crate::Error::Verify {
            file,
            stage: "emit",
            problems: vec![format!(
                "the schedule has {} steps but {} wait entries",
                s.steps.len(),
                s.waits.len()
            )],
        });
    }
    let image = image::image(q, s, &families, &file)?;
    let mut layer_start = s.layer_start.clone();
    layer_start.push(s.steps.len());
    let dumps = dump_contexts(q, plan);
    let t = &plan.totals;
    let b = &plan.target.budgets;
    let tables = table_bytes(&kernels);
    let norm = q.input_norm.unwrap_or_default();
    let sizes = Sizes {
        l1_budget: b.l1,
        l2_budget: b.l2,
        l3_budget: b.l3,
        l1_used: t.l1_peak_bytes,
        l2_arena: plan.l2.arena.bytes,
        l2_staging: plan.l2.staging.bytes,
        l2_used: plan.l2.bytes(),
        l3_used: t.l3_bytes,
        flash: image.len(),
        io: t.io_bytes,
        steps: s.steps.len(),
        tables,
    };
    let io_elements = q
        .inputs
        .iter()
        .chain(&q.outputs)
        .map(|&i| crate::ir::numel(&q.tensors[i].shape))
        .sum();
    let steps = s
        .steps
        .iter()
        .zip(&s.waits)
        .zip(crate::plan::release::deferred_flags(s))
        .map(|((st, w), deferred)| StepCtx {
            init: step_init(st, w, deferred, &kernels),
        })
        .collect();
    let ctx = Context {
        name: name.to_string(),
        upper: name.to_ascii_uppercase(),
        source: file.replace("*/", "* /"),
        cost_model: t.cost_model.clone(),
        stacks: Stacks {
            master: crate::target::CLUSTER_STACKS.master,
            other: crate::target::CLUSTER_STACKS.other,
        },
        rv32: rv32_layout(&sizes, io_elements),
        sizes,
        inputs: q.inputs.iter().map(|&i| io_ctx(q, i)).collect(),
        outputs: q.outputs.iter().map(|&i| io_ctx(q, i)).collect(),
        pointwise_packs: steps::pointwise_packs(&pointwise_steps),
        pack_offset: crate::plan::layout::PACK_OFFSET,
        pointwise_steps: steps::pointwise_step_functions(&pointwise_steps),
        layer_names: q
            .layers
            .iter()
            .map(|l| l.name.replace(['"', '\\', '\n', '\r'], "_"))
            .collect(),
        kernels,
        layer_start,
        steps,
        dumps,
        norm_mean: c_float(norm.mean),
        norm_scale: c_float(norm.scale),
        cycles_est: format!("{:.0}", t.cycles_est),
        macs: t.macs,
        flow: q.outputs.len() == 1 && {
            let shape = &q.tensors[q.outputs[0]].shape;
            shape.len() == 4 && shape[1] == 2
        },
    };
    let env = environment()?;
    let render = |n: &str| -> Result<Vec<u8>> {
        env.get_template(n)
            .and_then(|t| t.render(&ctx))
            .map(String::into_bytes)
            .map_err(template_error)
    };
    let mut files = vec![
        (format!("{name}.h"), render("network.h")?),
        (format!("{name}.c"), render("network.c")?),
        (format!("{name}_L3_Flash_Const.dat"), image),
        ("main.c".to_string(), render("main.c")?),
        ("rv32_run.sh".to_string(), render("rv32_run.sh")?),
        ("gap8_main.c".to_string(), render("gap8_main.c")?),
        ("gap8_bare_main.c".to_string(), render("gap8_bare_main.c")?),
        (
            format!("{name}_selftest.h"),
            selftest::header(
                q,
                name,
                selftest.unwrap_or_else(|| selftest::zero_inputs(q)),
            )?
            .into_bytes(),
        ),
        ("Makefile".to_string(), render("Makefile")?),
        ("gap8.mk".to_string(), render("gap8.mk")?),
        ("README.md".to_string(), render("README.md")?),
    ];
    for (path, src) in RUNTIME {
        files.push((format!("runtime/{path}"), src.as_bytes().to_vec()));
    }
    Ok(files)
}

fn template_error(e: minijinja::Error) -> Error {
    // an include's error is the cause of the outer one: give the whole chain (template, line)
    let mut msg = format!("{e:#}");
    let mut cause = std::error::Error::source(&e);
    while let Some(c) = cause {
        msg.push_str(&format!(": {c:#}"));
        cause = c.source();
    }
    Error::Usage(format!(
        "internal error in the C templates (please report): {msg}"
    ))
}

/// Every layer's kernel context as the templates get it: `kernel::kernel`'s, and what the
/// emitter derives from the schedule (which layers skip partial sums, which tile shapes of the
/// 1x1 layers have a step function); and the step functions themselves. The benches read the
/// same.
pub fn kernel_contexts(
    q: &QGraph,
    s: &Schedule,
    families: &[crate::ops::Family],
) -> (Vec<kernel::KernelCtx>, Vec<PointwiseStep>) {
    let mut kernels: Vec<kernel::KernelCtx> = (0..q.layers.len())
        .map(|i| kernel::kernel(q, i, &families[i]))
        .collect();
    // a layer whose every tile is both the first and the last over its input channels needs no
    // partial sums: its kernel skips the accumulator buffer
    let mut split = vec![false; kernels.len()];
    for st in &s.steps {
        if let Step::Kernel { layer, tile, .. } = st {
            split[*layer] |= !(tile.first && tile.last);
        }
    }
    for (k, split) in kernels.iter_mut().zip(split) {
        k.conv.single_pass = !split;
    }
    let steps = steps::pointwise_steps(s, &kernels);
    for k in &mut kernels {
        k.conv.steps = steps::layer_steps(k, &steps);
        k.conv.finishing_steps = k.conv.steps.iter().any(|s| s.form.finishes());
        k.conv.pack_bytes_per_channel = steps::pack_bytes_per_channel(k);
    }
    (kernels, steps)
}
