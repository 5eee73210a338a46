//! The `nfc` command line (clap). This is the only place that uses `anyhow`: library errors are
//! turned into one-line messages and exit code 2 here.

mod compile;
mod gap8;
mod inspect;
mod run;
mod sim;
mod verify;

pub use verify::make as verify_make;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::io::InputNorm;

/// nfc compiles float ONNX CNNs into int8 C code with a static schedule for the GAP8
/// microcontroller, and checks the C bit for bit against its own integer interpreter.
#[derive(Parser, Debug)]
#[command(name = "nfc", version, about, long_about = None)]
pub struct Cli {
    /// Threads for the work that runs per sample (calibration statistics); default: every core.
    /// The results are the same for any number.
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    jobs: Option<u16>,
    /// No progress bars. (They are drawn on stderr only when it is a terminal, so logs and
    /// pipes never get them anyway.)
    #[arg(long, short = 'q', global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

/// Options shared by commands that read a model.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ModelArgs {
    /// Pin a graph input's shape, e.g. `frame0=1x1x112x160` (needed for dynamic dimensions).
    /// May be repeated.
    #[arg(long = "input-shape", value_name = "NAME=DIMS", value_parser = parse_input_shape)]
    pub input_shape: Vec<(String, Vec<usize>)>,
    /// Rename the graph inputs in order, e.g. `frame0,frame1`, so that calibration and sample
    /// files (`frame0.pgm`) match a model whose inputs are named otherwise (TFLite's `input_1`).
    /// `--input-shape` takes the model's own names.
    #[arg(long = "input-names", value_name = "NAMES", value_delimiter = ',')]
    pub input_names: Vec<String>,
}

impl ModelArgs {
    fn import_options(&self) -> crate::onnx::ImportOptions {
        crate::onnx::ImportOptions {
            input_shapes: self.input_shape.iter().cloned().collect::<BTreeMap<_, _>>(),
            input_names: self.input_names.clone(),
        }
    }
}

/// Which GAP8 cost model plans and times the network.
#[derive(clap::Args, Debug, Clone)]
pub struct CostArgs {
    /// The cost model: v3 (the default) is fitted to nfc's GAP8 cluster simulator (its kernel
    /// rates, a 1x1's cost per output and a depthwise's per output row, per-tile and per-step
    /// costs; mchan and the micro-DMA as the simulator models them, HyperRAM at GVSoC's rate,
    /// 1.09 B/cycle), within 10 % of it on NanoFlowNet's schedules; v2 has the rates of nfc's
    /// kernels and runtime as first measured (fork, per-step executor cost, HyperRAM at 0.17
    /// B/cycle, as a board's PMSIS driver gave) and prices a 1x1 tile by its busiest core, about
    /// twice the simulated cycles; v2.3 is v2 before it priced each line of a 2-D L3 transfer (the
    /// plans measured on GVSoC's GAP8); v1 is the design card's first model (faster kernels, no
    /// executor cost, a 1x1 layer by its MACs whatever its tiles).
    #[arg(long = "cost-model", value_name = "MODEL", default_value = "v3", value_parser = ["v1", "v2", "v2.3", "v3"])]
    pub cost_model: String,
    /// L3 (HyperRAM) rate in bytes per cluster cycle, instead of the model's (v2 0.17, v1 0.87,
    /// v3 1.09).
    #[arg(long = "l3-rate", value_name = "B/CYCLE", value_parser = parse_rate)]
    pub l3_rate: Option<f64>,
}

impl CostArgs {
    /// The cost model these options choose.
    pub fn model(&self) -> crate::target::CostModel {
        let cm = crate::target::CostModel::named(&self.cost_model)
            .unwrap_or(crate::target::COST_MODEL_V3);
        match self.l3_rate {
            Some(r) => cm.with_l3_rate(r),
            None => cm,
        }
    }
}

fn parse_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() && v <= 1000.0 => Ok(v),
        _ => Err(format!(
            "'{s}' is not a rate in bytes per cycle (a number above 0)"
        )),
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the layers of a model: operator, shapes, parameters, MACs and activation sizes.
    Inspect {
        /// The model: ONNX or TFLite, told apart by content.
        model: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        model_args: ModelArgs,
    },
    /// Run a model (float interpreter) or a build (integer interpreter) and write its output as .npy.
    Run {
        /// The model (ONNX or TFLite), or a build directory made by `nfc compile`.
        model: PathBuf,
        /// An input as NAME=FILE (.npy, .pgm or .png); repeat for each graph input.
        #[arg(long = "input", value_name = "NAME=FILE", value_parser = parse_input, required = true)]
        inputs: Vec<(String, PathBuf)>,
        /// Output file (.npy), or a directory that receives one NAME.npy per output.
        #[arg(short = 'o', long = "output", value_name = "OUT")]
        output: PathBuf,
        /// Image normalisation M,S: an image pixel p becomes (p - M) / S. Default 0,1 (raw
        /// pixel values); a build remembers the value it was compiled with. NanoFlowNet was
        /// trained with 128,128.
        #[arg(long = "input-norm", value_name = "M,S")]
        input_norm: Option<InputNorm>,
        /// Also write every intermediate tensor as DIR/NAME.npy, named after the model's values
        /// (for a build: each layer's output, dequantized, or its codes with --raw), so that a
        /// model's dump and its build's compare file by file.
        #[arg(long = "dump", value_name = "DIR")]
        dump: Option<PathBuf>,
        /// With a build: write the integer codes (output and --dump) instead of dequantized float32.
        #[arg(long)]
        raw: bool,
        #[command(flatten)]
        model_args: ModelArgs,
    },
    /// Estimated frames/s against the L2 budget: quantize once, plan at every budget of a range,
    /// and write the curve as an SVG and a table.
    Sweep {
        /// The model: ONNX or TFLite, told apart by content.
        model: PathBuf,
        /// Calibration samples (as for `compile`).
        #[arg(long, value_name = "DIR")]
        calib: PathBuf,
        /// L2 budgets FROM:TO:STEPS, e.g. 30000:400000:10 (STEPS points, evenly spaced).
        #[arg(long, value_name = "FROM:TO:STEPS", value_parser = parse_sweep)]
        l2: (usize, usize, usize),
        /// Image normalisation M,S as for `compile`.
        #[arg(long = "input-norm", value_name = "M,S")]
        input_norm: Option<InputNorm>,
        /// Where to write the SVG.
        #[arg(
            short = 'o',
            long = "output",
            value_name = "SVG",
            default_value = "sweep.svg"
        )]
        output: PathBuf,
        /// L1 budget in bytes.
        #[arg(long, value_name = "BYTES", default_value_t = crate::target::Budgets::DEPLOYMENT.l1)]
        l1: usize,
        #[command(flatten)]
        cost: CostArgs,
        #[command(flatten)]
        model_args: ModelArgs,
    },
    /// Run a GAP8 ELF (e.g. BUILD/gap8-bare/nfc.elf from `make gap8-bare`) on nfc's cycle-level
    /// simulator of the GAP8 cluster: the fabric controller starts at the entry point, the
    /// cluster's cores when it sets their fetch enable. Prints the program's output, its exit
    /// code and the cycles; an unknown instruction, an access outside every memory and
    /// peripheral, or a run past the limit stops it with a message naming the core, pc and what
    /// every core was doing.
    Sim {
        /// the ELF
        elf: PathBuf,
        /// Stop the run after this many cluster cycles.
        #[arg(long, value_name = "CYCLES", default_value_t = sim::DEFAULT_LIMIT)]
        limit: u64,
    },
    /// Print the memory-budget report of a build.
    Report {
        /// The build directory.
        build: PathBuf,
    },
    /// Quantize a model to int8 from calibration samples (or, for an int8 TFLite or QDQ ONNX,
    /// from its own ranges), plan it for GAP8 and write the build directory.
    Compile {
        /// The model: ONNX (float or QDQ) or TFLite (float or int8), told apart by content.
        model: PathBuf,
        /// The build directory to write (model.nfc.json, quant.txt).
        #[arg(short = 'o', long = "output", value_name = "BUILD")]
        output: PathBuf,
        /// Calibration samples: a folder of sample folders, each with one file per graph input
        /// named after it (frame0.pgm, frame1.pgm, or .png/.npy). Optional for a pre-quantized
        /// model (int8 TFLite, QDQ ONNX), whose own ranges are the calibration; samples then fill
        /// the tensors it gives no range for and measure the error.
        #[arg(long, value_name = "DIR")]
        calib: Option<PathBuf>,
        /// With a pre-quantized model: calibrate every tensor from --calib instead of taking the
        /// model's own ranges.
        #[arg(long)]
        ignore_model_ranges: bool,
        /// Evaluation samples (same layout) for the error report.
        #[arg(long, value_name = "DIR")]
        eval: Option<PathBuf>,
        /// How activation ranges are chosen: minmax, percentile[:P] (default P 99.99) or mse.
        #[arg(
            long = "calib-method",
            value_name = "METHOD",
            default_value = "percentile"
        )]
        calib_method: crate::quant::Method,
        /// Image normalisation M,S as for `run`. With M = 128 (or 0) the camera bytes feed the
        /// network directly: the input code is pixel - 128 at scale 1/S.
        #[arg(long = "input-norm", value_name = "M,S")]
        input_norm: Option<InputNorm>,
        /// Keep these tensors (comma-separated names) in int16, or `auto[:BYTES]`: promote the
        /// tensors whose int16 codes raise the output SQNR most per byte, within BYTES of extra
        /// activation memory, until --target-sqnr is reached.
        #[arg(long, value_name = "NAMES|auto[:BYTES]", value_parser = compile::parse_int16)]
        int16: Option<compile::Int16>,
        /// Output SQNR that `--int16 auto` stops at: dB over the calibration set, pooled (signal
        /// and error summed over the samples; the first figure of the compile summary, not the
        /// mean per sample).
        #[arg(long = "target-sqnr", value_name = "DB", default_value_t = 35.0)]
        target_sqnr: f64,
        /// With `--int16 auto`: a cycle budget per inference, N cycles or Rx (R times the compute
        /// bound of the all-int8 plan, the figure the plan line reports as "1.30x the compute
        /// bound"). int16 tensors are then chosen by output SQNR per estimated cycle, and the
        /// plan is held within the budget; quant.txt gives the cycles of the choice.
        #[arg(long = "max-cycles", value_name = "N|Rx", value_parser = compile::parse_max_cycles)]
        max_cycles: Option<crate::pipeline::MaxCycles>,
        /// Round weights to nearest, without data-aware rounding and bias correction.
        #[arg(long)]
        plain_rounding: bool,
        /// Quantize the graph as it is: no range equalization (by default, per-channel scales
        /// are moved between convolutions so that narrow channels of a tensor, and narrow
        /// branches of a concat, use the range their per-tensor scale gives them; quant.txt
        /// reports the SQNR with and without).
        #[arg(long)]
        no_equalize: bool,
        /// L1 budget in bytes (default: the NanoFlowNet deployment's 24,544).
        #[arg(long, value_name = "BYTES", default_value_t = crate::target::Budgets::DEPLOYMENT.l1)]
        l1: usize,
        /// L2 budget in bytes: the network's working memory, without the caller's input and
        /// output buffers (default 30,000).
        #[arg(long, value_name = "BYTES", default_value_t = crate::target::Budgets::DEPLOYMENT.l2)]
        l2: usize,
        /// L3 HyperRAM budget in bytes (default 8,000,000).
        #[arg(long, value_name = "BYTES", default_value_t = crate::target::Budgets::DEPLOYMENT.l3)]
        l3: usize,
        /// Plan layer by layer: no depthwise -> pointwise fusion (to measure what fusion gains).
        #[arg(long)]
        no_fusion: bool,
        #[command(flatten)]
        cost: CostArgs,
        /// Name of the generated network: file names and C prefix (default: the model file's
        /// name as a C identifier, e.g. nanoflownet).
        #[arg(long, value_name = "NAME")]
        name: Option<String>,
        #[command(flatten)]
        model_args: ModelArgs,
    },
    /// Build a compiled network's host program with the machine's C compiler, run it on every
    /// sample and check its outputs bit for bit against the integer interpreter; then report
    /// SQNR (and end-point error where a sample has flow_gt.flo) against the float model.
    /// Exits 0 only if every sample is exact.
    Verify {
        /// The build directory made by `nfc compile`.
        build: PathBuf,
        /// A sample folder, or a folder of sample folders (one file per graph input each).
        #[arg(long, value_name = "DIR")]
        inputs: PathBuf,
        /// Also compare every intermediate tensor the schedule keeps in L2 or L3 (dumped by the
        /// debug build), and name the first layer that differs.
        #[arg(long)]
        layers: bool,
        /// C compiler (default: $CC, else cc).
        #[arg(long, value_name = "CC")]
        cc: Option<String>,
        /// Extra C flags for the host build, e.g. "-fsanitize=address,undefined".
        #[arg(
            long = "extra-cflags",
            value_name = "FLAGS",
            default_value = "",
            allow_hyphen_values = true
        )]
        extra_cflags: String,
        /// Where the program runs: host (this machine), rv32 (one emulated RV32IMAC core on
        /// qemu-system-riscv32, which also writes the instructions every layer retired into
        /// BUILD/report.json and report.txt) or gap8 (make gap8-bare's ELF on nfc's cycle-level
        /// simulator of the GAP8 cluster, which writes every layer's simulated cycles, with their
        /// L3 share, into BUILD/report.json (gap8_cycles) and report.txt). With rv32 and gap8,
        /// --extra-cflags go to the cross compiler.
        #[arg(long, value_enum, default_value_t = verify::Backend::Host)]
        backend: verify::Backend,
        /// Run the host program with an adversarial asynchronous DMA: every transfer fills its
        /// destination with a poison pattern when it starts and copies only when a step waits
        /// for it, so a wait missing from the schedule shows up as a wrong output (host only).
        #[arg(long = "async-check")]
        async_check: bool,
        /// Run the host program's 8 cluster cores as threads at once, with the adversarial DMA
        /// of --async-check: the executor's GAP8 walk (one fork per layer, a barrier between its
        /// kernels, transfers issued by core 0 while the others compute). With
        /// --extra-cflags=-fsanitize=thread, ThreadSanitizer names any kernel and transfer that
        /// touch the same bytes at once (host only).
        #[arg(long)]
        threads: bool,
    },
}

fn parse_sweep(s: &str) -> Result<(usize, usize, usize), String> {
    let parts: Vec<&str> = s.split(':').collect();
    let nums: Result<Vec<usize>, _> = parts.iter().map(|p| p.trim().parse::<usize>()).collect();
    match nums.as_deref() {
        Ok([a, b, n]) if a < b && *n >= 2 && *n <= 1000 => Ok((*a, *b, *n)),
        _ => Err(format!(
            "'{s}' is not FROM:TO:STEPS with FROM < TO and 2 <= STEPS <= 1000"
        )),
    }
}

fn parse_input(s: &str) -> Result<(String, PathBuf), String> {
    let (name, file) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}' is not NAME=FILE"))?;
    if name.is_empty() || file.is_empty() {
        return Err(format!("'{s}' is not NAME=FILE"));
    }
    Ok((name.to_string(), PathBuf::from(file)))
}

fn parse_input_shape(s: &str) -> Result<(String, Vec<usize>), String> {
    let (name, dims) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}' is not NAME=DIMS (for example frame0=1x1x112x160)"))?;
    let dims: Result<Vec<usize>, _> = dims.split('x').map(|d| d.trim().parse::<usize>()).collect();
    match dims {
        Ok(d) if !d.is_empty() && d.iter().all(|&v| (1..=1 << 20).contains(&v)) => {
            Ok((name.to_string(), d))
        }
        _ => Err(format!(
            "'{s}': dimensions must be positive integers joined by 'x', e.g. 1x1x112x160"
        )),
    }
}

/// Runs the command line; returns exit code 0 on success, 2 on any error (after printing it).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    use std::io::IsTerminal;
    crate::progress::show(!cli.quiet && std::io::stderr().is_terminal());
    if let Some(n) = cli.jobs {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.into())
            .build_global()
            .map_err(|e| anyhow::anyhow!("--jobs {n}: {e}"))?;
    }
    match cli.command {
        Command::Inspect {
            model,
            json,
            model_args,
        } => inspect::inspect(&model, json, &model_args),
        Command::Run {
            model,
            inputs,
            output,
            input_norm,
            dump,
            raw,
            model_args,
        } => {
            if model.is_dir() {
                if !model_args.input_shape.is_empty() || !model_args.input_names.is_empty() {
                    anyhow::bail!(
                        "--input-shape and --input-names apply to a model file; the build {} keeps the names and shapes it was compiled with (give them to `nfc compile`)",
                        model.display()
                    );
                }
                run::run_build(&model, &inputs, &output, input_norm, raw, dump.as_deref())
            } else {
                if raw {
                    anyhow::bail!(
                        "--raw needs a build directory (integer codes); {} is a float model",
                        model.display()
                    );
                }
                run::run(
                    &model,
                    &inputs,
                    &output,
                    input_norm.unwrap_or_default(),
                    dump.as_deref(),
                    &model_args,
                )
            }
        }
        Command::Compile {
            model,
            output,
            calib,
            ignore_model_ranges,
            eval,
            calib_method,
            input_norm,
            int16,
            target_sqnr,
            max_cycles,
            plain_rounding,
            no_equalize,
            l1,
            l2,
            l3,
            no_fusion,
            cost,
            name,
            model_args,
        } => compile::compile(&compile::CompileArgs {
            model: &model,
            out: &output,
            calib: calib.as_deref(),
            model_ranges: !ignore_model_ranges,
            eval: eval.as_deref(),
            method: calib_method,
            input_norm,
            int16: int16.unwrap_or_default(),
            target_sqnr,
            max_cycles,
            plain_rounding,
            equalize: !no_equalize,
            budgets: crate::target::Budgets { l1, l2, l3 },
            no_fusion,
            cost: cost.model(),
            name,
            model_args: &model_args,
        }),
        Command::Verify {
            build,
            inputs,
            layers,
            cc,
            extra_cflags,
            backend,
            async_check,
            threads,
        } => verify::verify(&verify::VerifyArgs {
            build: &build,
            inputs: &inputs,
            layers,
            cc: cc
                .or_else(|| std::env::var("CC").ok().filter(|c| !c.is_empty()))
                .unwrap_or_else(|| "cc".into()),
            extra_cflags: &extra_cflags,
            backend,
            async_check,
            threads,
        }),
        Command::Sweep {
            model,
            calib,
            l2,
            input_norm,
            output,
            l1,
            cost,
            model_args,
        } => compile::sweep(
            &model,
            &calib,
            l2,
            input_norm,
            &output,
            (l1, cost.model()),
            &model_args,
        ),
        Command::Sim { elf, limit } => sim::sim(&elf, limit),
        Command::Report { build } => {
            let path = build.join("report.txt");
            let text = std::fs::read_to_string(&path).map_err(|e| crate::Error::io(&path, e))?;
            print!("{text}");
            Ok(())
        }
    }
}
