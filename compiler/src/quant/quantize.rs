//! Float graph + calibration statistics -> quantized graph.
//!
//! Scales are chosen per *tie group*: tensors that must share one scale because the operator
//! between them moves codes without rescaling (Concat, so that it is pure memory aliasing;
//! Reshape; pooling; Resize; standalone clamps). A group's range is the largest of its members'
//! calibrated ranges, and its code type is u8 when every member is non-negative by construction
//! (after ReLU, Sigmoid, ...), so those tensors keep all 8 bits.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};

use super::arith::Requant;
use super::calibrate::{ConvInputStats, Method, Stats};
use super::qgraph::{FORMAT, QGraph, QLayer, QOp, QTensor, QType, TensorId};
use crate::error::{Error, Result};
use crate::io::InputNorm;
use crate::ir::sign::{data_inputs, non_negative};
use crate::ir::{Binary, Graph, Node, Op, Tensor, Unary, ValueId};
use crate::ops;

/// What the quantizer needs besides the graph.
#[derive(Clone, Debug)]
pub struct QuantOptions {
    /// range choice
    pub method: Method,
    /// image normalisation the inputs were calibrated with
    pub input_norm: Option<InputNorm>,
    /// tensors (float value names) to keep in int16
    pub int16: BTreeSet<String>,
}

/// Warnings the quantizer gives (the build goes on with a sane fallback).
pub type Warnings = Vec<String>;

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, x: usize) -> usize {
        let mut r = x;
        while self.0[r] != r {
            r = self.0[r];
        }
        let mut y = x;
        while self.0[y] != r {
            let next = self.0[y];
            self.0[y] = r;
            y = next;
        }
        r
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

fn node_err(g: &Graph, n: &Node, msg: impl Into<String>) -> Error {
    Error::Node {
        file: g.source.clone(),
        node: n.name.clone(),
        op: n.op.name().into(),
        msg: msg.into(),
    }
}

/// Ties values that must share one scale: an op that moves codes without rescaling (Concat,
/// Reshape, pooling, Resize, standalone clamps) has its inputs and output in one group.
fn tie_union_find(g: &Graph) -> UnionFind {
    let mut uf = UnionFind((0..g.values.len()).collect());
    for n in &g.nodes {
        let tied = matches!(
            n.op,
            Op::Concat { .. }
                | Op::Reshape { .. }
                | Op::GatherChannels { .. }
                | Op::Pool { .. }
                | Op::Resize { .. }
                | Op::Clip
                | Op::Unary(Unary::Relu)
        );
        if tied {
            for v in data_inputs(n) {
                uf.union(v.0, n.outputs[0].0);
            }
        }
    }
    uf
}

/// The tie group of every value, by value id: one id per group (the smallest member's).
pub fn tie_group_of(g: &Graph) -> Vec<usize> {
    let mut uf = tie_union_find(g);
    (0..g.values.len()).map(|v| uf.find(v)).collect()
}

/// The tie groups of the computed (non-constant) values, each as its value names, in value order.
pub fn tie_groups(g: &Graph) -> Vec<Vec<String>> {
    let mut uf = tie_union_find(g);
    let mut groups: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    for n in &g.nodes {
        for v in data_inputs(n).into_iter().chain(n.outputs.iter().copied()) {
            if g.value(v).constant.is_none() {
                let e = groups.entry(uf.find(v.0)).or_default();
                if !e.contains(&g.value(v).name) {
                    e.push(g.value(v).name.clone());
                }
            }
        }
    }
    groups.into_values().collect()
}

/// Quantizes a canonical float graph with the given statistics (indexed by value id).
///
/// `conv_inputs` (by node index) enables data-aware weight rounding and bias correction for the
/// convolutions it covers; an empty map gives plain round-to-nearest.
pub fn quantize(
    g: &Graph,
    stats: &[Option<Stats>],
    conv_inputs: &BTreeMap<usize, ConvInputStats>,
    opts: &QuantOptions,
) -> Result<(QGraph, Warnings)> {
    let mut warnings = Vec::new();
    let is_tensor = tensor_values(g);
    let nonneg = non_negativity(g, opts);
    let mut fixed = fixed_scales(g, opts, &mut warnings);
    let (mut scale, mut qtype) = group_scales(
        g,
        stats,
        opts,
        &is_tensor,
        &nonneg,
        &mut fixed,
        &mut warnings,
    )?;
    let zero_point = zero_points(g, stats, opts, &is_tensor, &fixed, &mut scale, &mut qtype);
    check_clipping(
        g,
        stats,
        opts,
        &is_tensor,
        &nonneg,
        (&scale, &qtype, &zero_point),
    )?;
    let (tensors, tid) = quantized_tensors(g, &is_tensor, &scale, &qtype, &zero_point);
    let t = |v: ValueId| tid[v.0].expect("every data input is a tensor");
    // --- layers: each family quantizes its own operator ------------------------------------------
    let mut layers = Vec::new();
    let layer_warnings = RefCell::new(Vec::new());
    for (index, n) in g.nodes.iter().enumerate() {
        let c = NodeCtx {
            g,
            n,
            index,
            scale: &scale,
            qtype: &qtype,
            zero_point: &zero_point,
            conv_inputs,
            warnings: &layer_warnings,
        };
        let (op, swapped) = quantize_node(&c)?;
        let mut inputs: Vec<TensorId> = data_inputs(n).into_iter().map(t).collect();
        if swapped {
            // canonical operand order (ops::binary::canonical_order)
            inputs.reverse();
        }
        layers.push(QLayer {
            name: n.name.clone(),
            op,
            inputs,
            output: t(n.outputs[0]),
        });
    }
    warnings.extend(layer_warnings.into_inner());
    let mut q = QGraph {
        format: FORMAT,
        source: g.source.clone(),
        // the caller that imported the graph records how (`nfc compile`)
        import: Default::default(),
        input_norm: opts.input_norm,
        calib_method: opts.method.to_string(),
        inputs: g.inputs.iter().map(|&i| t(i)).collect(),
        outputs: g.outputs.iter().map(|&o| t(o)).collect(),
        tensors,
        layers,
    };
    // a graph output holds its bytes itself: where it would have to hold a tensor that is placed
    // elsewhere too, it gets a copy
    ops::alias::insert_copies(&mut q);
    Ok((q, warnings))
}

/// What quantizing one node needs: the graph, the node, every value's scale and code type, and
/// the calibration statistics of convolution inputs (for data-aware weight rounding).
pub struct NodeCtx<'a> {
    /// the float graph
    pub g: &'a Graph,
    /// the node
    pub n: &'a Node,
    /// its index in `g.nodes`
    pub index: usize,
    /// every value's scale
    pub scale: &'a [f64],
    /// every value's code type
    pub qtype: &'a [QType],
    /// every value's zero point (0 but on the one-sided tensors [`zero_points`] picks)
    pub zero_point: &'a [i32],
    /// patch statistics of convolution inputs, by node index
    pub conv_inputs: &'a BTreeMap<usize, ConvInputStats>,
    /// what the families have to tell the user about their layers (see [`NodeCtx::warn`])
    pub warnings: &'a RefCell<Warnings>,
}

impl NodeCtx<'_> {
    /// An error naming the node.
    pub fn err(&self, msg: impl Into<String>) -> Error {
        node_err(self.g, self.n, msg)
    }

    /// A warning about the node's layer, printed by `nfc compile` (the build goes on).
    pub fn warn(&self, msg: impl std::fmt::Display) {
        self.warnings.borrow_mut().push(format!(
            "layer '{}' ({}): {msg}",
            self.n.name,
            self.n.op.name()
        ));
    }

    /// Input `i`, or an error naming it.
    pub fn input(&self, i: usize) -> Result<ValueId> {
        self.n
            .input(i)
            .ok_or_else(|| self.err(format!("input {i} is missing")))
    }

    /// Input `i` when it is a constant.
    pub fn constant(&self, i: usize) -> Option<&Tensor> {
        self.n.input(i).and_then(|v| self.g.constant(v))
    }

    /// The output value.
    pub fn out(&self) -> ValueId {
        self.n.outputs[0]
    }

    /// The output's scale.
    pub fn out_scale(&self) -> f64 {
        self.scale[self.out().0]
    }

    /// The zero point of value `v`.
    pub fn zp(&self, v: ValueId) -> i32 {
        self.zero_point[v.0]
    }

    /// The output type's full code range.
    pub fn full(&self) -> [i32; 2] {
        let q = self.qtype[self.out().0];
        [q.min(), q.max()]
    }

    /// The requantization of real factor `r`, or an error naming the node.
    pub fn requant(&self, r: f64) -> Result<Requant> {
        Requant::from_real(r).map_err(|m| self.err(m))
    }

    /// The shape of value `v`.
    pub fn shape(&self, v: ValueId) -> &[usize] {
        &self.g.value(v).shape
    }
}

/// Which values become quantized tensors: graph inputs and outputs, and every node's data inputs
/// and outputs (weights and biases are folded into their layers instead).
fn tensor_values(g: &Graph) -> Vec<bool> {
    let mut is_tensor = vec![false; g.values.len()];
    for &i in g.inputs.iter().chain(&g.outputs) {
        is_tensor[i.0] = true;
    }
    for n in &g.nodes {
        for v in data_inputs(n).into_iter().chain(n.outputs.iter().copied()) {
            is_tensor[v.0] = true;
        }
    }
    is_tensor
}

/// Which values are non-negative by construction (so they can be uint8): inputs under a
/// non-negative normalisation, non-negative constants, and what `non_negative` propagates.
fn non_negativity(g: &Graph, opts: &QuantOptions) -> Vec<bool> {
    let mut nonneg = crate::ir::sign::non_negative_constants(g);
    for &i in &g.inputs {
        nonneg[i.0] = opts
            .input_norm
            .is_some_and(|n| n.mean == 0.0 && n.scale > 0.0);
    }
    for n in &g.nodes {
        let nn = non_negative(g, n, &nonneg);
        for o in &n.outputs {
            nonneg[o.0] = nn;
        }
    }
    nonneg
}

/// A scale and type fixed by construction: what fixed it (for messages), and whether the
/// operator can write codes at any other scale instead (a table can: its entries are computed for
/// whatever output scale the tensor gets; a graph input under --input-norm cannot: the camera
/// bytes are its codes).
struct FixedScale {
    scale: f64,
    qtype: QType,
    what: String,
    retargetable: bool,
}

/// The fixed scales, by value id.
type Fixed = BTreeMap<usize, FixedScale>;

/// Scales fixed by construction: inputs under --input-norm with an integer mean of 0 or 128 (the
/// camera bytes are the codes), Sigmoid outputs (1/255, uint8). They are preferences: the group
/// rule ([`group_scales`]) keeps one only where it holds every member's calibrated range.
fn fixed_scales(g: &Graph, opts: &QuantOptions, warnings: &mut Warnings) -> Fixed {
    let mut fixed = Fixed::new();
    for &i in &g.inputs {
        if let Some(norm) = opts.input_norm {
            let qtype = match norm.mean {
                0.0 => Some(QType::U8),
                128.0 => Some(QType::I8),
                _ => None,
            };
            match qtype {
                Some(q) if norm.scale > 0.0 => {
                    fixed.insert(
                        i.0,
                        FixedScale {
                            scale: 1.0 / norm.scale as f64,
                            qtype: q,
                            what: format!("input '{}'", g.value(i).name),
                            retargetable: false,
                        },
                    );
                }
                _ => warnings.push(format!(
                    "--input-norm {},{}: the camera bytes cannot feed input '{}' directly (use a mean of 0 or 128 and a positive scale); it is quantized from calibration instead",
                    norm.mean,
                    norm.scale,
                    g.value(i).name
                )),
            }
        }
    }
    for n in &g.nodes {
        if n.op == Op::Unary(Unary::Sigmoid) {
            fixed.insert(
                n.outputs[0].0,
                FixedScale {
                    scale: 1.0 / 255.0,
                    qtype: QType::U8,
                    what: format!("Sigmoid '{}'", n.name),
                    retargetable: true,
                },
            );
        }
    }
    fixed
}

/// The range `[lo, hi]` that a tensor's codes must hold: its calibrated minimum and maximum, each
/// clipped to the calibration method's range for a code type with `levels` steps above zero
/// (int16 takes the whole range: it has levels to spare and clipping would only add error), and
/// nothing below zero for a tensor that is non-negative by construction (a model's own range may
/// be its pre-activation one, before a fused ReLU). The one definition the group rule and the
/// final clipping check read.
fn wanted_range(st: &Stats, method: Method, q: QType, levels: f64, nonneg: bool) -> (f64, f64) {
    let method = if q == QType::I16 {
        Method::MinMax
    } else {
        method
    };
    let m = st.range(method, levels) as f64;
    let lo = (st.min as f64).max(-m);
    (
        if nonneg { lo.max(0.0) } else { lo },
        (st.max as f64).min(m).max(0.0),
    )
}

/// The real values codes of type `q` at scale `s` and zero point `zp` hold without clipping (a
/// value within half a step of the last code rounds to it).
fn held_range(s: f64, q: QType, zp: i32) -> (f64, f64) {
    (
        s * ((q.min() - zp) as f64 - 0.5),
        s * ((q.max() - zp) as f64 + 0.5),
    )
}

/// The magnitude a constant's or a calibrated member's codes must reach, for a group of type `q`.
fn member_magnitude(
    g: &Graph,
    stats: &[Option<Stats>],
    nonneg: &[bool],
    m: usize,
    method: Method,
    q: QType,
) -> f64 {
    match (&g.values[m].constant, &stats[m]) {
        (Some(t), _) => t.to_f32_vec().iter().fold(0f32, |a, &x| a.max(x.abs())) as f64,
        (None, Some(st)) => {
            let (lo, hi) = wanted_range(st, method, q, q.levels(), nonneg[m]);
            hi.max(-lo)
        }
        (None, None) => 0.0,
    }
}

/// Whether codes at a fixed scale hold every member of the group: each constant's values and each
/// calibrated member's wanted range (a uint8 fixed scale holds nothing negative).
fn fixed_holds_group(
    g: &Graph,
    stats: &[Option<Stats>],
    nonneg: &[bool],
    members: &[usize],
    method: Method,
    f: &FixedScale,
) -> bool {
    let (lo_held, hi_held) = held_range(f.scale, f.qtype, 0);
    members.iter().all(|&m| {
        let (lo, hi) = match (&g.values[m].constant, &stats[m]) {
            (Some(t), _) => t.to_f32_vec().iter().fold((0f64, 0f64), |(lo, hi), &x| {
                (lo.min(x as f64), hi.max(x as f64))
            }),
            (None, Some(st)) => wanted_range(st, method, f.qtype, f.qtype.levels(), nonneg[m]),
            (None, None) => (0.0, 0.0),
        };
        lo >= lo_held && hi <= hi_held
    })
}

/// Every value's scale and code type, one per tie group, decided from all its members: int16
/// where asked for, uint8 where every member is non-negative, int8 otherwise, with the largest of
/// the members' calibrated ranges. A member's fixed scale is kept where it holds every member's
/// range; where it does not, the group takes the calibrated scale, a table (Sigmoid) writing its
/// codes at it, and a graph input under --input-norm is quantized from calibration with a warning
/// (its fixed scale is dropped from `fixed`, so no later step assumes it).
fn group_scales(
    g: &Graph,
    stats: &[Option<Stats>],
    opts: &QuantOptions,
    is_tensor: &[bool],
    nonneg: &[bool],
    fixed: &mut Fixed,
    warnings: &mut Warnings,
) -> Result<(Vec<f64>, Vec<QType>)> {
    let mut uf = tie_union_find(g);
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for v in 0..g.values.len() {
        if is_tensor[v] {
            groups.entry(uf.find(v)).or_default().push(v);
        }
    }
    let names = |members: &[usize]| -> String {
        let names: Vec<&str> = members.iter().map(|&m| g.values[m].name.as_str()).collect();
        names.join("', '")
    };
    let mut scale = vec![0f64; g.values.len()];
    let mut qtype = vec![QType::I8; g.values.len()];
    for members in groups.values() {
        let fixed_here: Vec<usize> = members
            .iter()
            .copied()
            .filter(|m| fixed.contains_key(m))
            .collect();
        if !fixed_here.is_empty() {
            // a member that cannot write at another scale (an input) proposes its own; tables
            // can take any
            let proposer = fixed_here
                .iter()
                .copied()
                .find(|m| !fixed[m].retargetable)
                .unwrap_or(fixed_here[0]);
            let f = &fixed[&proposer];
            let (s, q) = (f.scale, f.qtype);
            let agree = fixed_here.iter().all(|m| {
                let o = &fixed[m];
                o.retargetable || (o.scale == s && o.qtype == q)
            });
            if agree && fixed_holds_group(g, stats, nonneg, members, opts.method, f) {
                for &m in members {
                    scale[m] = s;
                    qtype[m] = q;
                }
                // a table whose own preference differs writes at the proposer's scale
                fixed.retain(|m, o| !members.contains(m) || (o.scale == s && o.qtype == q));
                continue;
            }
            for m in fixed_here {
                let f = fixed.remove(&m).expect("a fixed member");
                if !f.retargetable {
                    warnings.push(format!(
                        "{} shares its scale with '{}' (they meet in a Concat or similar), which its fixed scale 1/{} cannot hold (a calibrated range, or another input's fixed scale); it is quantized from calibration instead, so the camera bytes do not feed it directly",
                        f.what,
                        names(members),
                        (1.0 / f.scale).round()
                    ));
                }
            }
        }
        let q = if members
            .iter()
            .any(|&m| opts.int16.contains(&g.values[m].name))
        {
            QType::I16
        } else if members.iter().all(|&m| nonneg[m]) {
            QType::U8
        } else {
            QType::I8
        };
        let known = members
            .iter()
            .any(|&m| g.values[m].constant.is_some() || stats[m].is_some());
        if !known {
            return Err(Error::Usage(format!(
                "{}: no range for tensor '{}': the model gives it no quantization parameters and there are no calibration samples; give --calib DIR",
                g.source,
                names(members)
            )));
        }
        let mut range = members
            .iter()
            .map(|&m| member_magnitude(g, stats, nonneg, m, opts.method, q))
            .fold(0f64, f64::max);
        if range == 0.0 || !range.is_finite() {
            warnings.push(format!(
                "tensor '{}' is constant zero over the calibration set; it gets the range 1.0 (check the samples)",
                names(members)
            ));
            range = 1.0;
        }
        for &m in members {
            scale[m] = range / q.levels();
            qtype[m] = q;
        }
    }
    Ok((scale, qtype))
}

/// The share of a tensor's wanted range its codes may leave out (rounding aside): the group rule
/// leaves none out, so anything past this is a scale imposed from elsewhere.
const CLIP_TOLERANCE: f64 = 0.01;

/// The last word on every calibrated tensor: its codes must hold its wanted range (the method's
/// clip of its calibrated range, [`wanted_range`]) but for [`CLIP_TOLERANCE`] of it. A tensor
/// that would clip more is refused, naming it, both ranges and the group it shares a scale with,
/// rather than compiled to a silently wrong result.
fn check_clipping(
    g: &Graph,
    stats: &[Option<Stats>],
    opts: &QuantOptions,
    is_tensor: &[bool],
    nonneg: &[bool],
    (scale, qtype, zero_point): (&[f64], &[QType], &[i32]),
) -> Result<()> {
    let group = tie_group_of(g);
    for v in (0..g.values.len()).filter(|&v| is_tensor[v] && g.values[v].constant.is_none()) {
        let Some(st) = &stats[v] else { continue };
        let (q, zp) = (qtype[v], zero_point[v]);
        let (lo, hi) = wanted_range(st, opts.method, q, (q.max() - zp) as f64, nonneg[v]);
        let (lo_held, hi_held) = held_range(scale[v], q, zp);
        let clipped = (hi - hi_held).max(0.0) + (lo_held - lo).max(0.0);
        if hi > lo && clipped > CLIP_TOLERANCE * (hi - lo) {
            let tied: Vec<&str> = (0..g.values.len())
                .filter(|&u| u != v && is_tensor[u] && group[u] == group[v])
                .map(|u| g.values[u].name.as_str())
                .collect();
            return Err(Error::Usage(format!(
                "{}: tensor '{}' calibrates to [{lo:.4}, {hi:.4}] but its codes ({q:?}, scale {:.3e}, zero point {zp}) hold only [{:.4}, {:.4}]: {:.0}% of its range would be clipped{}; this is a bug in nfc's quantizer, please report it with the model",
                g.source,
                g.values[v].name,
                scale[v],
                lo_held.max(lo.min(0.0)),
                hi_held,
                100.0 * clipped / (hi - lo),
                if tied.is_empty() {
                    String::new()
                } else {
                    format!(" (it shares its scale with '{}')", tied.join("', '"))
                }
            )));
        }
    }
    Ok(())
}

/// The one-sided tensors that get a zero point, with their scales and types changed to match
/// (every other value keeps zero point 0): an activation's output whose calibrated range is
/// `[min, max]` with `-min <= max / 2` (HardSwish `[-0.375, max]`, SiLU `[-0.28, max]`, a
/// LeakyRelu), where uint8 codes over `[min, max]` have a step `2 max / (max - min)` times finer
/// than symmetric int8's, at least 1.33x. Only where nothing else depends on the codes' meaning:
/// a table's or a Mul's output (the table gives any codes, the Mul adds it) in a tie group of its own (no Concat or alias
/// shares its scale), not a graph output, not int16, every reader one whose arithmetic takes the
/// zero point (`QOp::reads_zero_point`: a convolution, the global average pool, a table, Mul).
fn zero_points(
    g: &Graph,
    stats: &[Option<Stats>],
    opts: &QuantOptions,
    is_tensor: &[bool],
    fixed: &Fixed,
    scale: &mut [f64],
    qtype: &mut [QType],
) -> Vec<i32> {
    let mut zero_point = vec![0; g.values.len()];
    let group = tie_group_of(g);
    let mut members = vec![0usize; g.values.len()];
    for v in (0..g.values.len()).filter(|&v| is_tensor[v]) {
        members[group[v]] += 1;
    }
    let mut readers: Vec<Vec<&Node>> = vec![Vec::new(); g.values.len()];
    for n in &g.nodes {
        for v in data_inputs(n) {
            readers[v.0].push(n);
        }
    }
    // the float operators of the layers `QOp::reads_zero_point` names
    let reads_zero_point = |n: &Node| {
        matches!(
            n.op,
            Op::Conv { .. } | Op::GlobalAvgPool { .. } | Op::Binary(Binary::Mul)
        ) || ops::unary::is_table(&n.op)
    };
    for n in &g.nodes {
        let v = n.outputs[0];
        // the layers that can write any code: a table, a Mul (its kernel adds the zero point)
        let writes_zero_point = ops::unary::is_table(&n.op) || n.op == Op::Binary(Binary::Mul);
        let eligible = writes_zero_point
            && qtype[v.0] == QType::I8
            && members[group[v.0]] == 1
            && !fixed.contains_key(&v.0)
            && !g.outputs.contains(&v)
            && !readers[v.0].is_empty()
            && readers[v.0].iter().all(|r| reads_zero_point(r));
        let Some(st) = stats[v.0].as_ref().filter(|_| eligible) else {
            continue;
        };
        let (lo, top) = (st.min as f64, st.max as f64);
        if !(lo < 0.0 && top > 0.0 && -lo * 2.0 <= top) {
            continue;
        }
        // the method clips the top as it would a range with this many steps above zero
        let hi = (st.range(opts.method, 255.0 * top / (top - lo)) as f64).max(-lo);
        let s = (hi - lo) / 255.0;
        scale[v.0] = s;
        qtype[v.0] = QType::U8;
        zero_point[v.0] = ((-lo / s).round() as i32).clamp(0, 255);
    }
    zero_point
}

/// The quantized tensors (constants' codes at their scale), and each value's tensor id.
fn quantized_tensors(
    g: &Graph,
    is_tensor: &[bool],
    scale: &[f64],
    qtype: &[QType],
    zero_point: &[i32],
) -> (Vec<QTensor>, Vec<Option<TensorId>>) {
    let mut tid: Vec<Option<TensorId>> = vec![None; g.values.len()];
    let mut tensors = Vec::new();
    for v in 0..g.values.len() {
        if !is_tensor[v] {
            continue;
        }
        let val = &g.values[v];
        let data = val
            .constant
            .as_ref()
            .map(|t| super::qgraph::codes(&t.to_f32_vec(), scale[v], 0, qtype[v]));
        tid[v] = Some(tensors.len());
        tensors.push(QTensor {
            name: val.name.clone(),
            shape: val.shape.clone(),
            qtype: qtype[v],
            scale: scale[v],
            zero_point: zero_point[v],
            data,
        });
    }
    (tensors, tid)
}

/// The quantized operator of one node, and whether its two operands were swapped into canonical
/// order; each family's module quantizes its own operators.
fn quantize_node(c: &NodeCtx) -> Result<(QOp, bool)> {
    let x = c.input(0)?;
    if c.qtype[x.0] == QType::I16 && !ops::int16_input_fits(c.g, c.n) {
        return Err(c.err(format!(
            "its input '{}' cannot be int16: its int32 sums (the weights' codes or the pooled taps, times int16's largest code) could overflow; keep '{}' in 8 bits (leave it out of --int16)",
            c.g.value(x).name,
            c.g.value(x).name
        )));
    }
    let op = match &c.n.op {
        Op::Conv {
            window,
            group,
            activation,
        } => ops::conv::quantize(c, window, *group, activation.as_ref())?,
        Op::ConvTranspose {
            window,
            group,
            activation,
            ..
        } => ops::conv::quantize_transposed(c, window, *group, activation.as_ref())?,
        Op::Pool { .. } | Op::GlobalAvgPool { .. } => ops::pool::quantize(c)?,
        Op::Unary(_) | Op::Clip => ops::unary::quantize(c)?,
        Op::Binary(b) => return ops::binary::quantize_node(c, *b),
        Op::Concat { axis } => QOp::Concat {
            axis: crate::ir::shape::normalize_axis(*axis, c.shape(x).len())
                .map_err(|m| c.err(m))?,
        },
        Op::Reshape { .. } => QOp::Reshape,
        Op::GatherChannels { indices } => QOp::GatherChannels {
            indices: indices.clone(),
        },
        Op::Resize {
            mode,
            coord,
            nearest,
        } => ops::resize::quantize(c, *mode, *coord, *nearest)?,
        other => {
            let why = quantizable(other).err();
            return Err(c.err(why.unwrap_or_else(|| {
                format!(
                    "internal error: no quantizer for {} (please report)",
                    other.name()
                )
            })));
        }
    };
    Ok((op, false))
}

/// Whether the quantizer has a form for `op` (what its per-node dispatch, `quantize_node`,
/// matches on), or what to say about it; checked on every node before calibration starts.
pub fn quantizable(op: &Op) -> Result<(), String> {
    match op {
        Op::Conv { .. }
        | Op::ConvTranspose { .. }
        | Op::Pool { .. }
        | Op::GlobalAvgPool { .. }
        | Op::Unary(_)
        | Op::Clip
        | Op::Binary(Binary::Mul | Binary::Add | Binary::Sub)
        | Op::Concat { .. }
        | Op::Reshape { .. }
        | Op::GatherChannels { .. }
        | Op::Resize { .. } => Ok(()),
        Op::Binary(Binary::Div) => Err("nfc cannot quantize Div yet".into()),
        Op::Binary(Binary::PRelu) => Err(ops::binary::PRELU_SLOPE.into()),
        Op::Softmax { .. } => Err(
            "nfc leaves Softmax to the application: export the model without its final \
             Softmax (the largest output stays the largest) and apply it to the dequantized \
             output"
                .into(),
        ),
        other => Err(format!(
            "nfc cannot quantize {} yet (quantizable: Conv, ConvTranspose, AveragePool, MaxPool, GlobalAveragePool, Relu, Clip, Sigmoid, Tanh, LeakyRelu, HardSigmoid, HardSwish, SiLU, Elu, Selu, Celu, Softplus, Softsign, Mish, Gelu, Erf, Add, Sub, Mul, Concat, Resize, Reshape)",
            other.name()
        )),
    }
}

/// Data-aware rounding of one output channel's weights (in units of its scale, `w / s_w`):
/// starting from round-to-nearest, flip single weights between their floor and ceiling while that
/// lowers e^T G e, the expected squared output error for inputs with Gram matrix `gram`
/// (e = w/s_w - q). Deterministic: the largest improvement wins, ties by index.
pub fn round_weights(w: &[f64], gram: &[f64]) -> Vec<i32> {
    let p = w.len();
    let mut q: Vec<i32> = w
        .iter()
        .map(|&x| x.round().clamp(-127.0, 127.0) as i32)
        .collect();
    let mut e: Vec<f64> = w.iter().zip(&q).map(|(&x, &qi)| x - qi as f64).collect();
    // ge = G e
    let mut ge: Vec<f64> = (0..p)
        .map(|i| (0..p).map(|j| gram[i * p + j] * e[j]).sum())
        .collect();
    for _ in 0..4 * p {
        let mut best = (0.0, usize::MAX, 0i32);
        for i in 0..p {
            // flip toward the other neighbour of w_i: q_i += d changes e_i by -d
            let d: i32 = if e[i] > 0.0 { 1 } else { -1 };
            let nq = q[i] + d;
            if !(-127..=127).contains(&nq) || (w[i] - nq as f64).abs() >= 1.0 {
                continue;
            }
            let delta = gram[i * p + i] - 2.0 * d as f64 * ge[i];
            if delta < best.0 - 1e-12 {
                best = (delta, i, d);
            }
        }
        let (_, i, d) = best;
        if i == usize::MAX {
            break;
        }
        q[i] += d;
        e[i] -= d as f64;
        for (k, g) in ge.iter_mut().enumerate() {
            *g -= d as f64 * gram[k * p + i];
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ir::{DType, Value};

    /// One calibrated tensor over [-1, 3] (magnitudes spread evenly), as the only value of a graph.
    fn one_tensor() -> (Graph, Vec<Option<Stats>>) {
        let mut g = Graph::default();
        g.add_value(Value {
            name: "boxes".into(),
            shape: vec![1, 4],
            dtype: DType::F32,
            constant: None,
        });
        let st = Stats {
            min: -1.0,
            max: 3.0,
            hist: vec![1; 2048],
        };
        (g, vec![Some(st)])
    }

    fn check(g: &Graph, stats: &[Option<Stats>], s: f64, q: QType) -> Result<()> {
        let opts = QuantOptions {
            method: Method::MinMax,
            input_norm: None,
            int16: BTreeSet::new(),
        };
        check_clipping(g, stats, &opts, &[true], &[false], (&[s], &[q], &[0]))
    }

    /// The last word: codes that hold the tensor's range pass; a scale imposed from elsewhere
    /// that would clip it (a Sigmoid's 1/255 uint8, or a step too fine) is refused, naming the
    /// tensor and the share clipped.
    #[test]
    fn a_scale_that_clips_the_calibrated_range_is_refused() {
        let (g, stats) = one_tensor();
        check(&g, &stats, 3.0 / 127.0, QType::I8).unwrap();
        let err = check(&g, &stats, 1.0 / 255.0, QType::U8)
            .unwrap_err()
            .to_string();
        for needle in [
            "'boxes'",
            "[-1.0000, 3.0000]",
            "clipped",
            "75% of its range",
        ] {
            assert!(err.contains(needle), "lacks {needle}: {err}");
        }
        let err = check(&g, &stats, 2.0 / 127.0, QType::I8)
            .unwrap_err()
            .to_string();
        assert!(err.contains("25% of its range"), "{err}");
        // rounding to the last code is not clipping
        check(&g, &stats, 3.0 / 127.5, QType::I8).unwrap();
    }
}
