//! Writes NanoFlowNet or NanoFlowNet-s as ONNX with seeded deterministic weights.
//!
//! ```text
//! cargo run --example nanoflownet -- [--small] [--training-heads] [--seed N] -o model.onnx
//! cargo run --example nanoflownet -- --frames DIR     # a synthetic frame pair to run it on
//! ```

mod model;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Write the NanoFlowNet architecture as an ONNX model with seeded weights.
#[derive(Parser)]
#[command(name = "nanoflownet")]
struct Args {
    /// NanoFlowNet-s (half the filters in every layer) instead of NanoFlowNet.
    #[arg(long)]
    small: bool,
    /// Keep the three training-only flow heads as extra outputs.
    #[arg(long)]
    training_heads: bool,
    /// Seed of the weight generator.
    #[arg(long, default_value_t = 2023)]
    seed: u64,
    /// Where to write the model.
    #[arg(short = 'o', long = "output", required_unless_present = "frames")]
    output: Option<PathBuf>,
    /// Also write a synthetic frame pair (frame0.pgm, frame1.pgm) into this directory.
    #[arg(long)]
    frames: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: &Args) -> nfc::Result<()> {
    if let Some(out) = &args.output {
        let bytes = model::build(
            if args.small { 1 } else { 2 },
            args.training_heads,
            args.seed,
        );
        std::fs::write(out, bytes).map_err(|e| nfc::Error::io(out, e))?;
    }
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir).map_err(|e| nfc::Error::io(dir, e))?;
        let [h, w] = model::FRAME_HW;
        for (i, pixels) in model::synthetic_frames().into_iter().enumerate() {
            let img = nfc::io::image::Gray {
                width: w,
                height: h,
                pixels,
            };
            nfc::io::image::write_pgm(&dir.join(format!("frame{i}.pgm")), &img)?;
        }
    }
    Ok(())
}
