//! Cycles of the GAP8 ELF (`make gap8-bare`) as nfc's cluster simulator measured them
//! (`nfc verify --backend gap8`): `gap8_cycles` in `report.json` and a table beside the cost
//! model's estimate in `report.txt`. The ELF reads the cluster timer after every layer and times
//! apart what core 0 spends on the micro-DMA (queueing transfers for the fabric controller,
//! which runs them on the HyperBus while the cluster computes, and waiting for them), so each
//! layer's figure comes with the time L3 held the cluster up.

use std::path::Path;

use serde::Serialize;

use super::inspect::{grouped, name_width};
use crate::error::{Error, Result};

/// What the figures are.
pub const WHAT: &str = "cluster cycles of make gap8-bare's ELF on nfc's cycle-level simulator of the \
GAP8 cluster (gap8-sim: 8 RI5CY cores with Xpulpv2, TCDM banks, shared icache, event unit, mchan, the \
HyperBus micro-DMA and HyperRAM), read from the cluster timer after every layer; L3 = cycles core 0 spent queueing micro-DMA transfers and waiting for them";

const SECTION: &str = "simulated on the GAP8 cluster (gap8-sim)";

/// One layer's simulated cycles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LayerCycles {
    /// from the end of the previous layer (or the inference's start) to the end of this one
    pub cycles: u64,
    /// of them, core 0 held up by the micro-DMA (L3): queueing and waiting
    pub l3: u64,
}

/// One inference as the simulator timed it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Profile {
    /// the inference, from the ELF's clock
    pub total: u64,
    /// per layer
    pub layers: Vec<LayerCycles>,
}

impl Profile {
    /// Cycles core 0 was held up by L3.
    pub fn l3(&self) -> u64 {
        self.layers.iter().map(|l| l.l3).sum()
    }
}

#[derive(Debug, Serialize)]
struct LayerJson<'a> {
    layer: usize,
    name: &'a str,
    class: &'a str,
    cycles_est: f64,
    cycles: u64,
    l3: u64,
    without_l3: u64,
}

#[derive(Debug, Serialize)]
struct MeasurementJson<'a> {
    what: &'static str,
    sample: &'a str,
    samples: usize,
    total: u64,
    total_min: u64,
    total_max: u64,
    l3: u64,
    without_l3: u64,
    l3_share: f64,
    estimate: f64,
    frames_per_s_230mhz: f64,
    layers: Vec<LayerJson<'a>>,
}

/// Writes `profile` (of `sample`; `totals` every sample's) into the build's report.json and
/// report.txt, with each layer's kernel class; returns the report.txt section.
pub fn record(
    build: &Path,
    profile: &Profile,
    sample: &str,
    totals: &[u64],
    classes: &[String],
) -> Result<String> {
    let (json_path, mut report) = super::read_build_report(build)?;
    let plan = &report.plan.layers;
    if plan.len() != profile.layers.len() || classes.len() != plan.len() {
        return Err(Error::Data {
            path: json_path,
            msg: format!(
                "the plan has {} layers, the simulated ELF {}: recompile the build",
                plan.len(),
                profile.layers.len()
            ),
        });
    }
    let l3 = profile.l3();
    let m = MeasurementJson {
        what: WHAT,
        sample,
        samples: totals.len(),
        total: profile.total,
        total_min: totals.iter().copied().min().unwrap_or(profile.total),
        total_max: totals.iter().copied().max().unwrap_or(profile.total),
        l3,
        without_l3: profile.total.saturating_sub(l3),
        l3_share: l3 as f64 / profile.total.max(1) as f64,
        estimate: report.plan.totals.cycles_est,
        frames_per_s_230mhz: 230e6 / profile.total.max(1) as f64,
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
                cycles_est: p.cycles_est,
                cycles: c.cycles,
                l3: c.l3,
                without_l3: c.cycles.saturating_sub(c.l3),
            })
            .collect(),
    };
    let table = to_text(&m);
    report.gap8_cycles = Some(serde_json::to_value(&m).map_err(|e| Error::Usage(e.to_string()))?);
    super::write_build_report(build, &report, SECTION, &table)?;
    Ok(table)
}

/// The simulated section of `report.txt`.
fn to_text(m: &MeasurementJson) -> String {
    let w = name_width(m.layers.iter().map(|l| l.name));
    let mut s = format!(
        "{SECTION} (sample {}; {} samples ran, totals {}..{}): {WHAT}\n\
         total {} cycles, {:.2} frames/s at 230 MHz; waiting on L3 {} ({:.1} %), without it {}; cost-model estimate {}\n\n",
        m.sample,
        m.samples,
        grouped(m.total_min),
        grouped(m.total_max),
        grouped(m.total),
        m.frames_per_s_230mhz,
        grouped(m.l3),
        100.0 * m.l3_share,
        grouped(m.without_l3),
        grouped(m.estimate.round() as u64),
    );
    s.push_str(&format!(
        "{:>3}  {:<w$}  {:<14} {:>12} {:>12} {:>12} {:>12} {:>9}\n",
        "#", "layer", "class", "estimate", "simulated", "L3 waits", "without L3", "sim/est"
    ));
    for l in &m.layers {
        s.push_str(&format!(
            "{:>3}  {:<w$}  {:<14} {:>12} {:>12} {:>12} {:>12} {:>9}\n",
            l.layer,
            l.name,
            l.class,
            grouped(l.cycles_est.round() as u64),
            grouped(l.cycles),
            grouped(l.l3),
            grouped(l.without_l3),
            if l.cycles_est >= 1.0 {
                format!("{:.2}", l.cycles as f64 / l.cycles_est)
            } else {
                "-".into()
            }
        ));
    }
    s
}

/// A build with a simulated inference recorded: what `plan::fit` fits the cost model to.
pub struct MeasuredBuild {
    /// the kernels' geometries by layer
    pub geos: Vec<Option<crate::plan::tile::Geometry>>,
    /// the schedule the ELF ran (`schedule.json`)
    pub schedule: crate::plan::schedule::Schedule,
    /// per layer: the simulated cycles (`gap8_cycles` in `report.json`)
    pub layers: Vec<u64>,
}

impl MeasuredBuild {
    /// Reads `build` after `nfc verify --backend gap8` ran on it.
    pub fn read(build: &Path) -> Result<MeasuredBuild> {
        let q = crate::quant::QGraph::load(&build.join("model.nfc.json"))?;
        let (_, geos) = crate::plan::geometries(&q).map_err(|e| Error::Usage(format!("{e:?}")))?;
        let path = build.join("schedule.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let schedule = serde_json::from_str(&text).map_err(|e| Error::Data {
            path: path.clone(),
            msg: format!("not a schedule of this nfc ({e}): recompile the build"),
        })?;
        let (json_path, report) = super::read_build_report(build)?;
        let missing = || Error::Data {
            path: json_path.clone(),
            msg: "no simulated cycles: run nfc verify --backend gap8 on the build first".into(),
        };
        let layers = report
            .gap8_cycles
            .as_ref()
            .and_then(|g| g["layers"].as_array())
            .ok_or_else(missing)?
            .iter()
            .map(|l| l["cycles"].as_u64().ok_or_else(missing))
            .collect::<Result<Vec<u64>>>()?;
        Ok(MeasuredBuild {
            geos,
            schedule,
            layers,
        })
    }

    /// The build as `plan::fit` takes it.
    pub fn measured(&self) -> crate::plan::fit::Measured<'_> {
        crate::plan::fit::Measured {
            geos: &self.geos,
            schedule: &self.schedule,
            layers: &self.layers,
        }
    }
}
