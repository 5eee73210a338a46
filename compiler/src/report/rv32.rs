//! Instruction counts measured on the rv32-qemu backend: the profile the emulated program writes
//! (`rv32/run --profile FILE`), and how it joins the plan's report (`rv32_instructions` in
//! `report.json`, a table beside the cost model's cycles in `report.txt`).

use std::path::Path;

use serde::Serialize;

use super::inspect::{grouped, name_width};
use crate::error::{Error, Result};

/// Cluster cores the profile counts separately.
pub const CORES: usize = 8;

/// What the numbers are, stated wherever they are shown.
pub const WHAT: &str = "instructions retired on one emulated RV32IMAC core \
(qemu-system-riscv32 -icount shift=0), plain code without GAP8's Xpulp extensions (hardware loops, \
post-increment loads, 4-way dot product): an upper bound on GAP8 core work, not GAP8 cycles";

/// The heading of the measured section of `report.txt` (it replaces everything after it).
const SECTION: &str = "measured on rv32-qemu";

/// One layer's counts.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LayerCounts {
    /// instructions of the DMA copies this layer's steps issue
    pub dma: u64,
    /// instructions of each core's share of the layer's kernel calls
    pub cores: [u64; CORES],
}

impl LayerCounts {
    /// The layer's kernel work, all cores together.
    pub fn kernel(&self) -> u64 {
        self.cores.iter().sum()
    }
}

/// A profile of one inference.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Profile {
    /// the whole inference (kernels, copies and the executor walking the step table)
    pub total: u64,
    /// per layer, in graph order
    pub layers: Vec<LayerCounts>,
}

impl Profile {
    /// All kernel work.
    pub fn kernels(&self) -> u64 {
        self.layers.iter().map(LayerCounts::kernel).sum()
    }
    /// All DMA copies.
    pub fn dma(&self) -> u64 {
        self.layers.iter().map(|l| l.dma).sum()
    }
}

/// Reads the profile file the rv32 program wrote for a network of `n_layers` layers.
pub fn read(path: &Path, n_layers: usize) -> Result<Profile> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |msg: String| Error::Data {
        path: path.to_path_buf(),
        msg: format!("not an nfc rv32 profile: {msg}"),
    };
    let mut total = None;
    let mut layers = vec![None; n_layers];
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let num = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| bad(format!("line {}: '{s}' is not a count", n + 1)))
        };
        match fields.as_slice() {
            ["total", t] => total = Some(num(t)?),
            [layer, rest @ ..] if rest.len() == 1 + CORES => {
                let i = num(layer)? as usize;
                let slot = layers
                    .get_mut(i)
                    .ok_or_else(|| bad(format!("line {}: layer {i} of {n_layers}", n + 1)))?;
                let mut c = LayerCounts {
                    dma: num(rest[0])?,
                    ..Default::default()
                };
                for (k, f) in rest[1..].iter().enumerate() {
                    c.cores[k] = num(f)?;
                }
                *slot = Some(c);
            }
            _ => return Err(bad(format!("line {}: '{line}'", n + 1))),
        }
    }
    let total = total.ok_or_else(|| bad("no total".into()))?;
    let layers = layers
        .into_iter()
        .enumerate()
        .map(|(i, l)| l.ok_or_else(|| bad(format!("layer {i} missing"))))
        .collect::<Result<Vec<_>>>()?;
    Ok(Profile { total, layers })
}

/// One layer of the measurement as `report.json` holds it.
#[derive(Debug, Serialize)]
struct LayerJson<'a> {
    layer: usize,
    name: &'a str,
    class: &'a str,
    macs: u64,
    cycles_est: f64,
    kernel: u64,
    cores: [u64; CORES],
    busiest_core: u64,
    dma: u64,
    /// kernel instructions per MAC (null for layers without MACs)
    per_mac: Option<f64>,
}

/// The measurement as `report.json` holds it.
#[derive(Debug, Serialize)]
struct MeasurementJson<'a> {
    what: &'a str,
    sample: &'a str,
    samples: usize,
    total: u64,
    total_min: u64,
    total_max: u64,
    kernels: u64,
    dma: u64,
    executor: u64,
    macs: u64,
    per_mac: f64,
    layers: Vec<LayerJson<'a>>,
}

/// Adds the measurement of `profile` (from sample `sample`; `totals` are every sample's totals)
/// to the build's `report.json` and `report.txt`. `classes` gives each layer's kernel class.
/// Returns the network's MACs, as the plan counts them.
pub fn record(
    build: &Path,
    profile: &Profile,
    sample: &str,
    totals: &[u64],
    classes: &[String],
) -> Result<u64> {
    let (json_path, mut report) = super::read_build_report(build)?;
    let plan = &report.plan.layers;
    if plan.len() != profile.layers.len() || classes.len() != profile.layers.len() {
        return Err(Error::Data {
            path: json_path,
            msg: format!(
                "the plan has {} layers, the profile {}: recompile the build",
                plan.len(),
                profile.layers.len()
            ),
        });
    }
    let macs: u64 = plan.iter().map(|l| l.macs).sum();
    let per_mac = |n: u64, m: u64| (m > 0).then(|| n as f64 / m as f64);
    let m = MeasurementJson {
        what: WHAT,
        sample,
        samples: totals.len(),
        total: profile.total,
        total_min: totals.iter().copied().min().unwrap_or(profile.total),
        total_max: totals.iter().copied().max().unwrap_or(profile.total),
        kernels: profile.kernels(),
        dma: profile.dma(),
        executor: profile
            .total
            .saturating_sub(profile.kernels() + profile.dma()),
        macs,
        per_mac: profile.total as f64 / macs.max(1) as f64,
        layers: profile
            .layers
            .iter()
            .zip(plan)
            .zip(classes)
            .enumerate()
            .map(|(i, ((c, p), class))| LayerJson {
                layer: i,
                name: &p.name,
                class,
                macs: p.macs,
                cycles_est: p.cycles_est,
                kernel: c.kernel(),
                cores: c.cores,
                busiest_core: c.cores.iter().copied().max().unwrap_or(0),
                dma: c.dma,
                per_mac: per_mac(c.kernel(), p.macs),
            })
            .collect(),
    };
    let table = to_text(&m);
    report.rv32_instructions =
        Some(serde_json::to_value(&m).map_err(|e| Error::Usage(e.to_string()))?);
    super::write_build_report(build, &report, SECTION, &table)?;
    Ok(macs)
}

/// The measured section of `report.txt`.
fn to_text(m: &MeasurementJson) -> String {
    let w = name_width(m.layers.iter().map(|l| l.name));
    let mut s = format!(
        "{SECTION} (sample {}; {} samples ran, totals {}..{}): {WHAT}\n\n",
        m.sample,
        m.samples,
        grouped(m.total_min),
        grouped(m.total_max)
    );
    s.push_str(&format!(
        "{:>3}  {:<w$}  {:<14} {:>11} {:>12} {:>13} {:>9} {:>12} {:>7} {:>11}\n",
        "#",
        "layer",
        "class",
        "MACs",
        "model cycles",
        "instructions",
        "instr/MAC",
        "busiest core",
        "balance",
        "DMA instr"
    ));
    for l in &m.layers {
        if l.kernel == 0 && l.dma == 0 {
            continue;
        }
        let mean = l.kernel as f64 / CORES as f64;
        s.push_str(&format!(
            "{:>3}  {:<w$}  {:<14} {:>11} {:>12} {:>13} {:>9} {:>12} {:>7} {:>11}\n",
            l.layer,
            l.name,
            l.class,
            grouped(l.macs),
            grouped(l.cycles_est.round() as u64),
            grouped(l.kernel),
            l.per_mac.map_or("-".to_string(), |v| format!("{v:.2}")),
            grouped(l.busiest_core),
            if mean > 0.0 {
                format!("{:.2}", l.busiest_core as f64 / mean)
            } else {
                "-".into()
            },
            grouped(l.dma),
        ));
    }
    s.push_str(&format!(
        "\ninstructions: the layer's kernel calls, all 8 cores' shares together (the cores run one after\n\
         another on the emulated hart); busiest core: the largest share; balance: busiest / mean share;\n\
         model cycles: the cost model's estimate for the layer on GAP8 (a fused pair's first layer is in\n\
         the second's). Layers without kernels or copies are left out.\n\n\
         total           {} instructions per inference: kernels {}, DMA copies {}, executor {}\n\
         per MAC         {:.2} instructions ({} MACs)\n",
        grouped(m.total),
        grouped(m.kernels),
        grouped(m.dma),
        grouped(m.executor),
        m.per_mac,
        grouped(m.macs)
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_profile_and_rejects_a_truncated_one() {
        let dir = std::env::temp_dir().join(format!("nfc-rv32-profile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("p.txt");
        std::fs::write(
            &f,
            "# x\ntotal 100\n0 1 2 3 4 5 6 7 8 9\n1 0 0 0 0 0 0 0 0 0\n",
        )
        .unwrap();
        let p = read(&f, 2).unwrap();
        assert_eq!(p.total, 100);
        assert_eq!(p.kernels(), 2 + 3 + 4 + 5 + 6 + 7 + 8 + 9);
        assert_eq!(p.dma(), 1);
        std::fs::write(&f, "total 100\n0 1 2 3\n").unwrap();
        assert!(read(&f, 2).is_err());
        std::fs::write(&f, "total 100\n0 1 2 3 4 5 6 7 8 9\n").unwrap();
        let e = read(&f, 2).unwrap_err().to_string();
        assert!(e.contains("layer 1 missing"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
