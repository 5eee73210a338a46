//! Quantization benchmark on the shared NanoFlowNet: calibration time over the 16 shared pairs
//! (on one thread and on every core, the ratio measured in the same run)
//! (statistics + Gram matrices for data-aware rounding + quantization), and integer-interpreter
//! inference time against the float interpreter's, in the same run.
//!
//! `cargo bench --bench quant` (needs ../shared or NFC_SHARED).

mod common;

use std::time::Instant;

use nfc::quant::{self, calibrate};

fn main() {
    let shared = common::shared();
    let model = shared.join("models/nanoflownet.onnx");
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let g = nfc::load_model(&model, &Default::default()).expect("load");
    let samples = calibrate::load_samples(&shared.join("data/pairs"), &g, norm).expect("samples");
    // the same statistics on one thread and on every core, timed in the same run
    let calibrate_on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let t = Instant::now();
            let (stats, convs) =
                calibrate::collect_with_patches(&g, &samples, true).expect("statistics");
            (stats, convs, t.elapsed().as_secs_f64())
        })
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (_, _, one) = calibrate_on(1);
    let (stats, convs, all) = calibrate_on(cores);
    println!(
        "calibration statistics + Gram matrices: {one:.2} s on 1 thread, {all:.2} s on {cores} ({:.2}x)",
        one / all
    );
    let opts = quant::QuantOptions {
        method: quant::Method::Percentile(99.99),
        input_norm: Some(norm),
        int16: Default::default(),
    };
    let t = Instant::now();
    let (q, _) = quant::quantize(&g, &stats, &convs, &opts).expect("quantize");
    let t_quant = t.elapsed().as_secs_f64();
    println!(
        "calibration over {} pairs: statistics with the input Gram matrices {:.2} s (one pass for both), quantization {:.2} s, total {:.2} s",
        samples.len(),
        all,
        t_quant,
        all + t_quant
    );
    let repeats = 15;
    let inputs = &samples[0].inputs().expect("sample");
    let float = common::median(
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(nfc::interp::run(&g, inputs).expect("float"));
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    let int = common::median(
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(quant::interp::run(&q, inputs).expect("int"));
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    println!(
        "float interpreter    {:8.2} ms per inference (median of {repeats})",
        float * 1e3
    );
    println!(
        "integer interpreter  {:8.2} ms per inference (median of {repeats})",
        int * 1e3
    );
    println!("integer / float      {:8.2}x", int / float);
}
