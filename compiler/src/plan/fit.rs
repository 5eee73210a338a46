//! Fitting the cost model to measured cycles: the kernel classes' rates and the step walk's
//! cost, so that the schedule's simulated time ([`super::simulate`]) matches each layer's
//! cycles as nfc's GAP8 cluster simulator measured them (`nfc verify --backend gap8`).
//!
//! The procedure (cost model v3's, `target::COST_MODEL_V3`): start from a model whose mechanism
//! constants (DMA set-ups and rates, fork, barriers) are known; simulate every measured schedule
//! under it; for each layer take its compute by class ([`super::simulate::layer_work`]) and its
//! steps; solve the linear least-squares problem in which each class's work cycles are scaled
//! by its own factor, a 1x1's outputs and a depthwise's output rows cost a fitted amount each,
//! and every step and every kernel launch cost the same, over the relative error of every layer above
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

/// The model `start` with its rates, output-unit costs, step cost and launch cost fitted to
/// `runs`.
pub fn fit(start: &CostModel, runs: &[Measured]) -> CostModel {
    let mut cm = start.clone();
    for _ in 0..ROUNDS {
        let s = solve(&cm, runs);
        for (c, m) in s.classes.iter().zip(&s.scale) {
            if let Some(rate) = cm.rate_mut(*c) {
                *rate /= m;
            }
        }
        for (c, u) in s.unit_classes.iter().zip(&s.units) {
            if let Some(v) = cm.unit_cycles_mut(*c) {
                *v = *u;
            }
        }
        [cm.step_cycles, cm.launch_cycles] = s.fixed;
    }
    for c in KernelClass::RATED {
        if let Some(rate) = cm.rate_mut(c) {
            *rate = round3(*rate);
        }
        if let Some(u) = cm.unit_cycles_mut(c) {
            *u = round3(*u);
        }
    }
    cm.step_cycles = cm.step_cycles.round();
    cm.launch_cycles = cm.launch_cycles.round();
    cm
}

/// The model to start a fit from: `mechanisms` with the fitted quantities (every class's rate
/// and output-unit cost, the step and launch costs) taken from `rates`.
pub fn start(mechanisms: &CostModel, rates: &CostModel) -> CostModel {
    let mut cm = mechanisms.clone();
    let mut from = rates.clone();
    for c in KernelClass::RATED {
        if let (Some(to), Some(r)) = (cm.rate_mut(c), from.rate_mut(c)) {
            *to = *r;
        }
        if let (Some(to), Some(u)) = (cm.unit_cycles_mut(c), from.unit_cycles_mut(c)) {
            *to = *u;
        }
    }
    cm.step_cycles = rates.step_cycles;
    cm.launch_cycles = rates.launch_cycles;
    cm
}

/// One round's solution.
struct Solution {
    /// the classes whose rates are fitted, and the factor each one's work cycles scale by
    classes: Vec<KernelClass>,
    scale: Vec<f64>,
    /// the classes whose output-unit costs are fitted, and those costs
    unit_classes: Vec<KernelClass>,
    units: Vec<f64>,
    /// the step and launch costs
    fixed: [f64; 2],
}

/// One round: a linear least-squares problem in the unknowns x = (a scale of each fitted
/// class's work cycles, each unit cost, the step cost, the launch cost), in which a layer's
/// estimate is what the current model gives with those parts replaced.
fn solve(cm: &CostModel, runs: &[Measured]) -> Solution {
    let works: Vec<_> = runs
        .iter()
        .map(|r| layer_work(cm, r.geos, r.schedule))
        .collect();
    let sum = |f: &dyn Fn(&super::simulate::LayerWork) -> f64| -> f64 {
        works.iter().flatten().map(f).sum()
    };
    let of = |list: fn(&super::simulate::LayerWork) -> &Vec<(KernelClass, f64)>, c| {
        sum(&|w| list(w).iter().filter(|e| e.0 == c).map(|e| e.1).sum())
    };
    // a class is fitted where it has at least MIN_CLASS_SHARE of the runs' compute: a class
    // with less cannot be told from the fixed costs around it
    let all: f64 = KernelClass::RATED
        .into_iter()
        .map(|c| of(|w| &w.compute, c))
        .sum();
    let classes: Vec<KernelClass> = KernelClass::RATED
        .into_iter()
        .filter(|&c| of(|w| &w.compute, c) >= MIN_CLASS_SHARE * all)
        .collect();
    let unit_classes: Vec<KernelClass> = classes
        .iter()
        .copied()
        .filter(|&c| cm.clone().unit_cycles_mut(c).is_some() && of(|w| &w.units, c) > 0.0)
        .collect();
    let (k, u) = (classes.len(), unit_classes.len());
    let n = k + u + 2;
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
    for (r, work) in runs.iter().zip(&works) {
        let timing = run(cm, r.geos, r.schedule);
        let total: u64 = r.layers.iter().sum();
        let (mut sum_row, mut sum_target) = (vec![0.0; n], 0.0);
        for ((w, &est), &got) in work.iter().zip(&timing.layer_sim).zip(r.layers) {
            // est = rest + the parts the unknowns replace
            let mut row = vec![0.0; n];
            let mut rest =
                est - cm.step_cycles * w.steps as f64 - cm.launch_cycles * w.kernels as f64;
            for &(c, x) in &w.compute {
                let units = w.units.iter().find(|e| e.0 == c).map_or(0.0, |e| e.1);
                if let Some(i) = classes.iter().position(|&k| k == c) {
                    rest -= x;
                    match unit_classes.iter().position(|&k| k == c) {
                        Some(j) => {
                            row[i] += x - units * cm.unit_cycles(c);
                            row[k + j] += units;
                        }
                        None => row[i] += x,
                    }
                }
            }
            row[k + u] = w.steps as f64;
            row[k + u + 1] = w.kernels as f64;
            for (s, v) in sum_row.iter_mut().zip(&row) {
                *s += v;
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
    // a light pull towards the current model keeps what the layers barely see in place
    let mut x: Vec<f64> = vec![1.0; k];
    x.extend(unit_classes.iter().map(|&c| cm.unit_cycles(c)));
    x.extend([cm.step_cycles, cm.launch_cycles]);
    for i in 0..n {
        let ridge = 1e-3 * ata[i][i].max(1e-12);
        ata[i][i] += ridge;
        atb[i] += ridge * x[i];
    }
    if let Some(solved) = gauss(ata, atb) {
        x = solved;
    }
    Solution {
        scale: x[..k].iter().map(|m| m.clamp(0.05, 20.0)).collect(),
        units: x[k..k + u].iter().map(|v| v.clamp(0.0, 1000.0)).collect(),
        fixed: [x[k + u].clamp(0.0, 5000.0), x[k + u + 1].clamp(0.0, 5000.0)],
        classes,
        unit_classes,
    }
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
