//! Fitting the cost model to measured cycles: the kernel classes' rates and the step walk's
//! cost, so that the schedule's simulated time ([`super::simulate`]) matches each layer's
//! cycles as nfc's GAP8 cluster simulator measured them (`nfc verify --backend gap8`).
//!
//! The procedure (cost model v3's, `target::COST_MODEL_V3`): start from a model whose mechanism
//! constants (DMA set-ups and rates, fork, barriers) are known; simulate every measured schedule
//! under it; for each layer take its compute by class ([`super::simulate::layer_work`]) and its
//! steps; solve the linear least-squares problem in which each class's compute is scaled by its
//! own factor and every step costs the same, over the relative error of every layer above
//! [`MIN_SHARE`] of its run and of each run's total; apply it and repeat [`ROUNDS`] times (the
//! overlap of compute and transfers moves as the rates do). Rates come out rounded to three
//! significant digits, the step cost to a cycle, so the result is reproducible to rounding.

use super::schedule::Schedule;
use super::simulate::{layer_work, run};
use super::tile::Geometry;
use crate::target::{CostModel, KernelClass};

/// Layers below this share of their run's measured total are not fitted (their cycles are the
/// walk's noise).
pub const MIN_SHARE: f64 = 0.005;
/// A class is fitted where it has this share of the measured runs' compute.
pub const MIN_CLASS_SHARE: f64 = 0.01;
/// Rounds of the fit.
pub const ROUNDS: usize = 8;
/// Weight of a run's total against one layer's error.
const TOTAL_WEIGHT: f64 = 4.0;

/// One measured inference: the schedule that ran, its kernels' geometries and each layer's
/// measured cycles.
pub struct Measured<'a> {
    /// the kernels' geometries by layer (`plan::geometries`)
    pub geos: &'a [Option<Geometry>],
    /// the schedule the ELF ran
    pub schedule: &'a Schedule,
    /// per layer: cycles from the previous layer's end to its own
    pub layers: &'a [u64],
}

/// The model `start` with its rates, step cost and launch cost fitted to `runs`.
pub fn fit(start: &CostModel, runs: &[Measured]) -> CostModel {
    let mut cm = start.clone();
    for _ in 0..ROUNDS {
        let (classes, scale, [step, launch]) = solve(&cm, runs);
        for (c, m) in classes.iter().zip(scale) {
            if let Some(rate) = cm.rate_mut(*c) {
                *rate /= m;
            }
        }
        cm.step_cycles = step;
        cm.launch_cycles = launch;
    }
    for c in KernelClass::RATED {
        if let Some(rate) = cm.rate_mut(c) {
            *rate = round3(*rate);
        }
    }
    cm.step_cycles = cm.step_cycles.round();
    cm.launch_cycles = cm.launch_cycles.round();
    cm
}

/// The model to start a fit from: `mechanisms` with the fitted quantities (every class's rate,
/// the step and launch costs) taken from `rates`.
pub fn start(mechanisms: &CostModel, rates: &CostModel) -> CostModel {
    let mut cm = mechanisms.clone();
    let mut from = rates.clone();
    for c in KernelClass::RATED {
        if let (Some(to), Some(r)) = (cm.rate_mut(c), from.rate_mut(c)) {
            *to = *r;
        }
    }
    cm.step_cycles = rates.step_cycles;
    cm.launch_cycles = rates.launch_cycles;
    cm
}

/// One round: the classes fitted, the factor to scale each one's compute by, and the step and
/// launch costs.
fn solve(cm: &CostModel, runs: &[Measured]) -> (Vec<KernelClass>, Vec<f64>, [f64; 2]) {
    // a class is fitted where it has at least MIN_CLASS_SHARE of the runs' compute: a class
    // with less cannot be told from the fixed costs around it
    let works: Vec<_> = runs
        .iter()
        .map(|r| layer_work(cm, r.geos, r.schedule))
        .collect();
    let of = |c: KernelClass| -> f64 {
        works
            .iter()
            .flatten()
            .flat_map(|w| &w.compute)
            .filter(|&&(k, _)| k == c)
            .map(|&(_, x)| x)
            .sum()
    };
    let all: f64 = KernelClass::RATED.into_iter().map(of).sum();
    let classes: Vec<KernelClass> = KernelClass::RATED
        .into_iter()
        .filter(|&c| of(c) >= MIN_CLASS_SHARE * all)
        .collect();
    let k = classes.len();
    let n = k + 2;
    // normal equations of the weighted rows: x = (scale per class, step cost)
    let mut ata = vec![vec![0.0; n]; n];
    let mut atb = vec![0.0; n];
    let mut add = |row: &[f64], target: f64, weight: f64| {
        for i in 0..n {
            for j in 0..n {
                ata[i][j] += weight * row[i] * row[j];
            }
            atb[i] += weight * row[i] * target;
        }
    };
    for r in runs {
        let timing = run(cm, r.geos, r.schedule);
        let work = layer_work(cm, r.geos, r.schedule);
        let total: u64 = r.layers.iter().sum();
        let mut sum_row = vec![0.0; n];
        let mut sum_target = 0.0;
        for ((w, &est), &got) in work.iter().zip(&timing.layer_sim).zip(r.layers) {
            // est = rest + sum_c compute_c + step_cycles * steps: the row of the unknowns and
            // what they must make up, relative to the measured cycles
            let mut row = vec![0.0; n];
            let mut rest =
                est - cm.step_cycles * w.steps as f64 - cm.launch_cycles * w.kernels as f64;
            for &(c, x) in &w.compute {
                if let Some(i) = classes.iter().position(|&k| k == c) {
                    row[i] += x;
                    rest -= x;
                }
            }
            row[k] = w.steps as f64;
            row[k + 1] = w.kernels as f64;
            for i in 0..n {
                sum_row[i] += row[i];
            }
            sum_target += got as f64 - rest;
            if (got as f64) < MIN_SHARE * total as f64 {
                continue;
            }
            let g = got as f64;
            let scaled: Vec<f64> = row.iter().map(|v| v / g).collect();
            add(&scaled, (g - rest) / g, 1.0);
        }
        let t = total.max(1) as f64;
        let scaled: Vec<f64> = sum_row.iter().map(|v| v / t).collect();
        add(&scaled, sum_target / t, TOTAL_WEIGHT);
    }
    // a light pull towards the current model keeps a class the layers barely see in place
    let mut x: Vec<f64> = vec![1.0; k];
    x.extend([cm.step_cycles, cm.launch_cycles]);
    for i in 0..n {
        let ridge = 1e-3 * ata[i][i].max(1e-12);
        ata[i][i] += ridge;
        atb[i] += ridge * x[i];
    }
    if let Some(solved) = gauss(ata, atb) {
        x = solved;
    }
    let fixed = [x[k].clamp(0.0, 5000.0), x[k + 1].clamp(0.0, 5000.0)];
    let scale = x[..k].iter().map(|m| m.clamp(0.05, 20.0)).collect();
    (classes, scale, fixed)
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting; None if singular.
fn gauss(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for k in col..n {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

/// `v` to three significant digits.
pub fn round3(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let digits = 2 - v.abs().log10().floor() as i32;
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_solves_and_round3_rounds() {
        let x = gauss(vec![vec![2.0, 1.0], vec![1.0, 3.0]], vec![3.0, 5.0]).unwrap();
        assert!(
            (x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12,
            "{x:?}"
        );
        assert_eq!(round3(5.3449), 5.34);
        assert_eq!(round3(0.0012345), 0.00123);
        assert_eq!(round3(1234.5), 1230.0);
    }
}
