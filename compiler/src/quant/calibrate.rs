//! Calibration: run the float interpreter over sample inputs, collect per-tensor statistics, and
//! choose each tensor's range (the value its largest code stands for).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::io::{self, InputNorm};
use crate::ir::{Graph, Tensor};

/// How a tensor's range is chosen from its statistics.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// the largest magnitude seen
    MinMax,
    /// the given percentile of magnitudes (e.g. 99.99)
    Percentile(f64),
    /// the clip that minimises the expected squared quantization error (clipping + rounding)
    Mse,
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Method, String> {
        match s {
            "minmax" => Ok(Method::MinMax),
            "mse" => Ok(Method::Mse),
            p if p.starts_with("percentile") => {
                let v = p
                    .trim_start_matches("percentile")
                    .trim_start_matches([':', '=']);
                let v: f64 = if v.is_empty() {
                    99.99
                } else {
                    v.parse().map_err(|_| format!("'{s}': bad percentile"))?
                };
                if !(50.0..=100.0).contains(&v) {
                    return Err(format!("'{s}': the percentile must be in [50, 100]"));
                }
                Ok(Method::Percentile(v))
            }
            _ => Err(format!(
                "'{s}' is not a calibration method (minmax, percentile[:P], mse)"
            )),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::MinMax => write!(f, "minmax"),
            Method::Percentile(p) => write!(f, "percentile:{p}"),
            Method::Mse => write!(f, "mse"),
        }
    }
}

/// Histogram bins of |x| per tensor.
const BINS: usize = 2048;

/// Statistics of one tensor over the calibration set.
#[derive(Clone, Debug)]
pub struct Stats {
    /// smallest value seen
    pub min: f32,
    /// largest value seen
    pub max: f32,
    /// histogram of |x| over [0, max |x|], BINS bins
    pub hist: Vec<u64>,
}

impl Stats {
    /// max |x|
    pub fn abs_max(&self) -> f32 {
        self.min.abs().max(self.max.abs())
    }

    /// The range for `method`, for a code type with `levels` steps on the positive side.
    pub fn range(&self, method: Method, levels: f64) -> f32 {
        let top = self.abs_max();
        if top == 0.0 {
            return 0.0;
        }
        let width = top as f64 / BINS as f64;
        let total: u64 = self.hist.iter().sum();
        match method {
            Method::MinMax => top,
            Method::Percentile(p) => {
                let want = (total as f64 * p / 100.0).ceil() as u64;
                let mut seen = 0;
                for (i, &c) in self.hist.iter().enumerate() {
                    seen += c;
                    if seen >= want {
                        return ((i + 1) as f64 * width) as f32;
                    }
                }
                top
            }
            Method::Mse => {
                let mut best = (f64::INFINITY, top as f64);
                for k in 1..=200 {
                    let clip = top as f64 * (0.2 + 0.8 * k as f64 / 200.0);
                    let step = clip / levels;
                    let mut err = 0.0;
                    for (i, &c) in self.hist.iter().enumerate() {
                        if c == 0 {
                            continue;
                        }
                        let x = (i as f64 + 0.5) * width;
                        err += c as f64
                            * if x > clip {
                                (x - clip).powi(2)
                            } else {
                                step * step / 12.0
                            };
                    }
                    if err < best.0 {
                        best = (err, clip);
                    }
                }
                best.1 as f32
            }
        }
    }
}

/// One calibration or evaluation sample: its folder and one tensor per graph input, read from
/// the folder each time a pass needs them (so memory does not grow with the number of samples)
/// or held in memory.
pub struct Sample {
    /// the sample folder
    pub dir: PathBuf,
    inputs: SampleInputs,
}

/// Where a sample's input tensors are.
enum SampleInputs {
    /// in memory, in graph-input order
    Held(Vec<Tensor>),
    /// in the folder: read with these (name, shape) per graph input and this normalisation
    InFolder(Arc<InputSpec>),
}

/// How the input files of a sample folder are read: (name, shape) per graph input, in order, and
/// the normalisation.
struct InputSpec {
    inputs: Vec<(String, Vec<usize>)>,
    norm: InputNorm,
}

impl InputSpec {
    fn read(&self, dir: &Path) -> Result<Vec<Tensor>> {
        self.inputs
            .iter()
            .map(|(name, shape)| io::read_input(&io::sample_file(dir, name)?, shape, self.norm))
            .collect()
    }
}

impl Sample {
    /// A sample held in memory: one tensor per graph input, in order.
    pub fn new(dir: PathBuf, inputs: Vec<Tensor>) -> Sample {
        Sample {
            dir,
            inputs: SampleInputs::Held(inputs),
        }
    }

    /// The input tensors, in graph-input order (read from the folder unless held).
    pub fn inputs(&self) -> Result<std::borrow::Cow<'_, [Tensor]>> {
        Ok(match &self.inputs {
            SampleInputs::Held(t) => std::borrow::Cow::Borrowed(t),
            SampleInputs::InFolder(spec) => std::borrow::Cow::Owned(spec.read(&self.dir)?),
        })
    }
}

/// The sample folders of `dir`: every sub-folder (sorted by name), or `dir` itself when it holds
/// the file of the first graph input `first`.
pub fn sample_dirs(dir: &Path, first: &str) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut subdirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    if io::sample_file(dir, first).is_ok() {
        subdirs = vec![dir.to_path_buf()];
    }
    if subdirs.is_empty() {
        return Err(Error::Data {
            path: dir.into(),
            msg: format!(
                "no samples: expected sub-folders each holding one file per graph input ({first}.pgm, ...)"
            ),
        });
    }
    Ok(subdirs)
}

/// The samples of `dir` (see [`sample_dirs`]), each read from its folder when a pass needs it;
/// every file is read once here, in order, so a missing or malformed one is reported now, by
/// name.
pub fn load_samples(dir: &Path, g: &Graph, norm: InputNorm) -> Result<Vec<Sample>> {
    let first = g
        .inputs
        .first()
        .map(|&i| g.value(i).name.clone())
        .unwrap_or_default();
    let spec = Arc::new(InputSpec {
        inputs: g
            .inputs
            .iter()
            .map(|&i| (g.value(i).name.clone(), g.value(i).shape.clone()))
            .collect(),
        norm,
    });
    sample_dirs(dir, &first)?
        .into_iter()
        .map(|d| {
            spec.read(&d)?;
            Ok(Sample {
                dir: d,
                inputs: SampleInputs::InFolder(spec.clone()),
            })
        })
        .collect()
}

/// Runs the float graph on every sample and returns the statistics of every value (indexed by
/// value id; None for values no sample computed, such as constants).
pub fn collect(g: &Graph, samples: &[Sample]) -> Result<Vec<Option<Stats>>> {
    Ok(collect_with_patches(g, samples, false)?.0)
}

/// [`collect`], and with `patches` also the patch statistics of every Conv (by node index: the
/// Gram matrix and mean of its input patches, for data-aware rounding), in two passes over the
/// samples (the patch moments are gathered in the first, beside the ranges, from the same runs).
pub fn collect_with_patches(
    g: &Graph,
    samples: &[Sample],
    patches: bool,
) -> Result<(Vec<Option<Stats>>, ConvStats)> {
    let n = g.values.len();
    // pass 1: ranges (min and max merge exactly in any order) and patch moments (added in
    // sample order), a round of samples at a time, one sample per task
    let bar = crate::progress::stage("calibration: ranges", samples.len());
    let mut moments = PatchMoments::new(g, patches);
    let mut bounds: Vec<Option<(f32, f32)>> = vec![None; n];
    for round in samples.chunks(SAMPLES_PER_ROUND) {
        let partials = round
            .par_iter()
            .map(|s| {
                let r = sample_minmax(g, s, &moments);
                bar.step();
                r
            })
            .collect::<Result<Vec<_>>>()?;
        for (minmax, part) in partials {
            bounds = merge_minmax(bounds, minmax);
            moments.add(part);
        }
    }
    drop(bar);
    let conv_stats = moments.finish();
    // pass 2: histograms over those ranges; integer counts add exactly in any order
    let bar = crate::progress::stage("calibration: histograms", samples.len());
    let hists = samples
        .par_iter()
        .map(|s| {
            let h = sample_hist(g, s, &bounds);
            bar.step();
            h
        })
        .try_reduce(
            || vec![Vec::new(); n],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    if x.is_empty() {
                        *x = y;
                    } else {
                        for (u, v) in x.iter_mut().zip(y) {
                            *u += v;
                        }
                    }
                }
                Ok(a)
            },
        )?;
    let stats = bounds
        .into_iter()
        .zip(hists)
        .map(|(m, h)| {
            m.map(|(min, max)| Stats {
                min,
                max,
                hist: if h.is_empty() { vec![0; BINS] } else { h },
            })
        })
        .collect();
    Ok((stats, conv_stats))
}

/// Every value's (min, max) over one sample (graph inputs included), and the sample's patch
/// sums of `moments`' convolutions.
fn sample_minmax(g: &Graph, s: &Sample, moments: &PatchMoments) -> Result<(Vec<Range>, ConvStats)> {
    let mut minmax: Vec<Range> = vec![None; g.values.len()];
    let mut part = moments.empty.clone();
    let mut record = |id: crate::ir::ValueId, t: &Tensor| {
        moments.see(&mut part, id, t);
        let v = t.f32_data();
        let (lo, hi) = v
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let e = minmax[id.0].get_or_insert((lo, hi));
        *e = (e.0.min(lo), e.1.max(hi));
    };
    let inputs = s.inputs()?;
    for (&id, t) in g.inputs.iter().zip(inputs.iter()) {
        record(id, t);
    }
    crate::interp::run_observed(g, &inputs, &mut record)?;
    Ok((minmax, part))
}

/// A value's (min, max) seen so far; None before any.
type Range = Option<(f32, f32)>;

fn merge_minmax(a: Vec<Range>, b: Vec<Range>) -> Vec<Range> {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| match (x, y) {
            (Some(x), Some(y)) => Some((x.0.min(y.0), x.1.max(y.1))),
            (x, y) => x.or(y),
        })
        .collect()
}

/// Every value's histogram of |x| over one sample, on the ranges of all samples (empty for a
/// value with no range).
fn sample_hist(g: &Graph, s: &Sample, bounds: &[Option<(f32, f32)>]) -> Result<Vec<Vec<u64>>> {
    let mut hist: Vec<Vec<u64>> = vec![Vec::new(); g.values.len()];
    let mut record = |id: crate::ir::ValueId, t: &Tensor| {
        let Some((min, max)) = bounds[id.0] else {
            return;
        };
        let h = &mut hist[id.0];
        if h.is_empty() {
            *h = vec![0; BINS];
        }
        let top = min.abs().max(max.abs());
        if top > 0.0 {
            let k = BINS as f32 / top;
            for x in t.to_f32_vec() {
                let b = ((x.abs() * k) as usize).min(BINS - 1);
                h[b] += 1;
            }
        }
    };
    let inputs = s.inputs()?;
    for (&id, t) in g.inputs.iter().zip(inputs.iter()) {
        record(id, t);
    }
    crate::interp::run_observed(g, &inputs, &mut record)?;
    Ok(hist)
}

/// Second-order statistics of the input patches of one convolution, per group: the Gram matrix
/// G = E[p p^T] and the mean E\[p\] of the patch vectors p (length cg*kh*kw, zero padding included)
/// that each output channel of the group sees. Data-aware weight rounding minimises
/// (w - w_q)^T G (w - w_q), the output error under these inputs.
#[derive(Clone, Debug)]
pub struct ConvInputStats {
    /// patch length P
    pub len: usize,
    /// per group, P*P row-major; empty when P is over [`MAX_GRAM_LEN`]
    pub gram: Vec<Vec<f64>>,
    /// per group, P
    pub mean: Vec<Vec<f64>>,
    /// patches accumulated per group
    pub count: u64,
}

/// Output positions sampled per image and group (a regular stride over the output), which bounds
/// the cost of the Gram matrices of large layers.
const MAX_POSITIONS: usize = 1024;

/// The longest patch whose Gram matrix is gathered: its memory grows with the square of the
/// patch (a ResNet's 512-channel 3x3 convolution would need 170 MB per matrix) and data-aware
/// rounding's time with the square times the output channels. A longer patch keeps only its
/// mean (bias correction with nearest rounding). 576 is a 3x3 over 64 channels, a 1x1 over 576.
pub const MAX_GRAM_LEN: usize = 576;

fn accumulate_patches(
    st: &mut ConvInputStats,
    x: &Tensor,
    node: &crate::ir::Node,
    out_hw: [usize; 2],
) {
    let crate::ir::Op::Conv { window, group, .. } = &node.op else {
        return;
    };
    let xs = &x.shape;
    let (c, h, w) = (xs[1], xs[2] as isize, xs[3] as isize);
    let cg = c / group;
    let [kh, kw] = window.kernel;
    let p = st.len;
    let xv = x.f32_data();
    let positions = out_hw[0] * out_hw[1];
    let step = positions.div_ceil(MAX_POSITIONS).max(1);
    let mut patch = vec![0f64; p];
    for gi in 0..*group {
        let gram = &mut st.gram[gi];
        let mean = &mut st.mean[gi];
        for pos in (0..positions).step_by(step) {
            let (oy, ox) = (pos / out_hw[1], pos % out_hw[1]);
            for ci in 0..cg {
                for ky in 0..kh {
                    for kx in 0..kw {
                        let iy = (oy * window.strides[0] + ky * window.dilations[0]) as isize
                            - window.pads[0] as isize;
                        let ix = (ox * window.strides[1] + kx * window.dilations[1]) as isize
                            - window.pads[1] as isize;
                        let inside = iy >= 0 && ix >= 0 && iy < h && ix < w;
                        patch[(ci * kh + ky) * kw + kx] = if inside {
                            xv[((gi * cg + ci) as isize * h + iy) as usize * w as usize
                                + ix as usize] as f64
                        } else {
                            0.0
                        };
                    }
                }
            }
            // the upper triangle only (G is symmetric; `PatchMoments::finish` mirrors it at the
            // end): each entry still gets the same products in the same order
            for i in 0..p {
                let a = patch[i];
                mean[i] += a;
                if a != 0.0 && !gram.is_empty() {
                    for (g, &b) in gram[i * p + i..(i + 1) * p].iter_mut().zip(&patch[i..]) {
                        *g += a * b;
                    }
                }
            }
        }
    }
    st.count += positions.div_ceil(step) as u64;
}

/// Samples whose patch sums are held at once by [`collect_with_patches`] (a fixed number, so the
/// order the sums are added in, and the result, do not depend on the thread count).
const SAMPLES_PER_ROUND: usize = 8;

impl ConvInputStats {
    /// Adds another set of sums of the same convolution.
    fn add(&mut self, other: &ConvInputStats) {
        for (a, b) in self.gram.iter_mut().zip(&other.gram) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        for (a, b) in self.mean.iter_mut().zip(&other.mean) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.count += other.count;
    }
}

/// Patch statistics of every Conv, by node index.
pub type ConvStats = std::collections::BTreeMap<usize, ConvInputStats>;

/// The patch sums of a calibration run in progress: which values feed which convolutions, the
/// zero sums a sample starts from, and the totals so far (added in sample order: f64 sums are
/// not associative, and a fixed order gives the same matrices for any number of threads).
struct PatchMoments<'g> {
    g: &'g Graph,
    readers: std::collections::HashMap<usize, Vec<usize>>,
    empty: ConvStats,
    total: ConvStats,
}

impl<'g> PatchMoments<'g> {
    /// Sums for every Conv of `g` (none unless `wanted`).
    fn new(g: &'g Graph, wanted: bool) -> PatchMoments<'g> {
        let mut empty = ConvStats::new();
        let mut readers: std::collections::HashMap<usize, Vec<usize>> =
            std::collections::HashMap::new();
        for (i, n) in g.nodes.iter().enumerate().filter(|_| wanted) {
            if let (crate::ir::Op::Conv { group, .. }, Some(x), Some(w)) =
                (&n.op, n.input(0), n.input(1))
            {
                let ws = &g.value(w).shape;
                let len = ws[1] * ws[2] * ws[3];
                let gram = if len <= MAX_GRAM_LEN {
                    vec![0.0; len * len]
                } else {
                    Vec::new()
                };
                empty.insert(
                    i,
                    ConvInputStats {
                        len,
                        gram: vec![gram; *group],
                        mean: vec![vec![0.0; len]; *group],
                        count: 0,
                    },
                );
                readers.entry(x.0).or_default().push(i);
            }
        }
        PatchMoments {
            g,
            readers,
            total: empty.clone(),
            empty,
        }
    }

    /// Adds value `id` (`t`, one sample's) to the sums `part` of the convolutions it feeds.
    fn see(&self, part: &mut ConvStats, id: crate::ir::ValueId, t: &Tensor) {
        for &ni in self.readers.get(&id.0).into_iter().flatten() {
            let node = &self.g.nodes[ni];
            let out = &self.g.value(node.outputs[0]).shape;
            if let Some(st) = part.get_mut(&ni) {
                accumulate_patches(st, t, node, [out[2], out[3]]);
            }
        }
    }

    /// Adds one sample's sums to the totals (call in sample order).
    fn add(&mut self, part: ConvStats) {
        for (ni, p) in part {
            if let Some(st) = self.total.get_mut(&ni) {
                st.add(&p);
            }
        }
    }

    /// The totals as means, with each Gram matrix's lower triangle filled from its upper.
    fn finish(self) -> ConvStats {
        let mut stats = self.total;
        for st in stats.values_mut() {
            let n = st.count.max(1) as f64;
            let p = st.len;
            for gram in st.gram.iter_mut().filter(|g| !g.is_empty()) {
                for i in 0..p {
                    for j in 0..i {
                        gram[i * p + j] = gram[j * p + i];
                    }
                }
            }
            for v in st.gram.iter_mut().chain(st.mean.iter_mut()).flatten() {
                *v /= n;
            }
        }
        stats
    }
}

/// Where the tensors' ranges came from, for the report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RangeSources {
    /// tensors whose range is the model's own (its scales and zero points)
    pub from_model: usize,
    /// tensors calibrated from the samples
    pub from_samples: usize,
}

/// Statistics that make every quantization method take exactly `[min, max]`: the histogram
/// holds its one count at the top.
fn stats_of_range(min: f32, max: f32) -> Stats {
    let mut hist = vec![0; BINS];
    hist[BINS - 1] = 1;
    Stats { min, max, hist }
}

/// The statistics of every runtime value: the model's own range where it has one
/// (`Graph::ranges`), else the samples' (`sampled`, when there are samples), else none (a value
/// tied to one with a range, such as a reshape's input, shares that range; quantization stops
/// with the tensor's name where no tied value has one).
pub fn with_model_ranges(
    g: &Graph,
    sampled: Option<Vec<Option<Stats>>>,
) -> Result<(Vec<Option<Stats>>, RangeSources)> {
    let have_samples = sampled.is_some();
    let mut stats = sampled.unwrap_or_else(|| vec![None; g.values.len()]);
    let mut sources = RangeSources::default();
    let produced: std::collections::BTreeSet<usize> = g
        .nodes
        .iter()
        .flat_map(|n| n.outputs.iter().map(|o| o.0))
        .chain(g.inputs.iter().map(|i| i.0))
        .collect();
    for v in produced {
        let value = &g.values[v];
        if let Some(r) = g.ranges.get(&value.name) {
            stats[v] = Some(stats_of_range(r.min, r.max));
            sources.from_model += 1;
        } else if have_samples {
            sources.from_samples += 1;
        }
    }
    Ok((stats, sources))
}
