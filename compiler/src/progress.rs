//! Progress of the stages that can take more than a second: calibration, the error report,
//! mixed precision, planning, verify. The library reports every step; whether anything is drawn
//! is the command line's decision ([`show`]): a bar on stderr only when stderr is a terminal and
//! `--quiet` is not given, so tests, CI logs and piped output never see a progress line.

use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

static SHOWN: AtomicBool = AtomicBool::new(false);

/// Draws progress bars (on stderr) from now on, or stops drawing them.
pub fn show(on: bool) {
    SHOWN.store(on, Ordering::Relaxed);
}

/// One running stage of `total` steps. Steps may be counted from any thread (rayon tasks); the
/// bar is cleared when the stage is dropped.
pub struct Stage(ProgressBar);

/// Starts a stage called `what` with `total` steps.
pub fn stage(what: &str, total: usize) -> Stage {
    if !SHOWN.load(Ordering::Relaxed) {
        return Stage(ProgressBar::hidden());
    }
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template("{msg:<28} [{bar:30}] {pos}/{len} {elapsed}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    Stage(bar)
}

impl Stage {
    /// Counts one step done.
    pub fn step(&self) {
        self.0.inc(1);
    }

    /// Prints a line on stdout with the bar out of the way (so the two do not garble each other
    /// on a terminal).
    pub fn println(&self, line: &str) {
        self.0.suspend(|| println!("{line}"));
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}
