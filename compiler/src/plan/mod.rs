//! The GAP8 plan: per-layer L1 tiles, the L2 arena with what spills to L3, and the cost estimate.
//!
//! Planning runs in four steps. (1) Every layer gets its geometry from the quantized graph.
//! (2) Tensors are grouped into buffers (a Concat and its inputs are one buffer, so producers
//! write straight into their slice; a Reshape aliases its input), each alive from its first
//! producer to its last consumer; graph inputs and outputs are the caller's buffers and not part
//! of the L2 budget. (3) L2 holds the staging buffers L3 streams pass through plus an arena for
//! the buffers that stay; buffers are spilled to L3 cheapest traffic first until the arena fits.
//! (4) Every layer is tiled for L1 with its operands' homes known, and the costs are summed.
//! Weights live in L3 (the flash image) and are streamed.

pub mod access;
pub mod arena;
pub mod chain;
pub mod core_split;
pub mod fit;
pub mod fuse;
pub mod layout;
pub mod prefetch;
pub mod races;
pub mod release;
pub mod replay;
pub mod schedule;
pub mod simulate;
pub mod tile;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::quant::{QGraph, QOp};
use crate::target::{KernelClass, Target};
use arena::Lifetime;
use tile::{Binding, Geometry, Homes, Tile};

/// Why a plan cannot be made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PlanError {
    /// a layer's smallest tile does not fit L1
    L1 {
        /// the layer
        layer: String,
        /// the smallest L1 budget that fits it
        needed: usize,
    },
    /// a graph structure the planner does not handle yet
    Unsupported(String),
    /// the L2 budget cannot hold the staging buffers
    L2 {
        /// the layer needing the most staging
        layer: String,
        /// the smallest L2 budget that works
        needed: usize,
    },
    /// L3 cannot hold the weight image and the spilled activations
    L3 {
        /// bytes of the weight image
        weights: usize,
        /// bytes of activations spilled to L3
        spilled: usize,
    },
}

impl PlanError {
    /// The user-facing error for a plan of `file` at `budgets`.
    pub fn into_error(self, file: &str, budgets: &crate::target::Budgets) -> crate::Error {
        let file = file.to_string();
        match self {
            PlanError::L1 { layer, needed } => crate::Error::L1Budget {
                file,
                layer,
                l1: budgets.l1,
                needed,
            },
            PlanError::L2 { layer, needed } => crate::Error::L2Budget {
                file,
                layer,
                l2: budgets.l2,
                needed,
            },
            PlanError::L3 { weights, spilled } => crate::Error::L3Budget {
                file,
                l3: budgets.l3,
                weights,
                spilled,
                needed: weights + spilled,
                hint: if spilled > 0 {
                    " (or a larger --l2, so that fewer activations spill)"
                } else {
                    ""
                },
            },
            PlanError::Unsupported(msg) => crate::Error::Unplannable { file, msg },
        }
    }
}

/// The plan of one layer.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LayerPlan {
    /// layer name
    pub name: String,
    /// operator
    pub op: String,
    /// cost class
    pub class: KernelClass,
    /// input shape (C, H, W)
    pub input: [usize; 3],
    /// output shape (C, H, W)
    pub output: [usize; 3],
    /// MACs (0 for non-MAC kernels)
    pub macs: u64,
    /// the chosen tile (None for concat and reshape, which are aliasing)
    pub tile: Option<Tile>,
    /// number of tiles
    pub tiles: usize,
    /// L1 bytes of the tile's buffers
    pub l1_bytes: usize,
    /// L2 arena bytes alive during this layer
    pub l2_bytes: usize,
    /// L3 activation bytes (spilled buffers) alive during this layer
    pub l3_live_bytes: usize,
    /// bytes moved L2 <-> L1
    pub l2_l1_traffic_bytes: u64,
    /// bytes moved L3 <-> L2
    pub l3_traffic_bytes: u64,
    /// where the input and output live
    pub homes: Homes,
    /// compute-only cycles (no launch, no memory)
    pub compute_bound_cycles: f64,
    /// estimated cycles (the per-layer formula, the tiler's objective)
    pub cycles_est: f64,
    /// simulated cycles of the layer's emitted steps, overlapped as the runtime overlaps them
    #[serde(default)]
    pub cycles_sim: f64,
    /// the layer's steps one after another, nothing overlapped
    #[serde(default)]
    pub cycles_serial: f64,
    /// what bound the tile choice
    pub binding: Option<Binding>,
    /// fusion: for a depthwise layer, the index of the pointwise layer it is computed with; for
    /// that pointwise layer, the index of the depthwise layer computed on its tiles
    pub fused_with: Option<usize>,
    /// the fused tile (on the pointwise layer of a fused pair)
    pub fused_tile: Option<fuse::FusedTile>,
    /// cycles the fusion saves against the two layers planned separately (pointwise layer)
    pub fusion_saved_cycles: f64,
}

impl LayerPlan {
    /// Takes the layer-by-layer tile `c` of geometry `g` (a plain layer's, or an elementwise
    /// chain's): its tile, counts, traffic and cycles; returns the L2 staging its tiles need.
    fn take_tile(
        &mut self,
        g: &Geometry,
        c: &tile::Choice,
        cm: &crate::target::CostModel,
    ) -> usize {
        self.tile = Some(c.tile);
        self.tiles = c.cost.tiles;
        self.l1_bytes = c.cost.l1_bytes;
        self.l2_l1_traffic_bytes = c.cost.l2_l1_bytes;
        self.l3_traffic_bytes = c.cost.l3_bytes;
        self.compute_bound_cycles = g.compute_cycles(cm);
        self.cycles_est = c.cost.cycles;
        self.binding = Some(c.binding);
        layout::plain(g, &c.tile).staging.bytes
    }
}

/// A caller-owned buffer (graph input or output).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IoBuffer {
    /// tensor name
    pub name: String,
    /// bytes
    pub bytes: usize,
}

/// Whole-network figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Totals {
    /// the largest L1 footprint of any layer
    pub l1_peak_bytes: usize,
    /// L2 used: arena plus staging
    pub l2_peak_bytes: usize,
    /// L2 arena bytes
    pub l2_arena_bytes: usize,
    /// live-set lower bound of the arena's buffers
    pub l2_lower_bound_bytes: usize,
    /// L2 staging for L3 streams
    pub l2_staging_bytes: usize,
    /// L3 footprint: spilled activations and the weight image
    pub l3_bytes: usize,
    /// L3 <-> L2 traffic per inference
    pub l3_traffic_bytes: u64,
    /// the emitted schedule's micro-DMA transfers per inference
    #[serde(default)]
    pub l3_transfers: u64,
    /// the same as the GAP8 driver runs them: a 2-D transfer line by line
    #[serde(default)]
    pub l3_line_transfers: u64,
    /// multiply-accumulates per inference
    pub macs: u64,
    /// sum over layers of MACs or elements over the cost model's rates, no memory cost at all
    pub compute_bound_cycles: f64,
    /// estimated cycles per inference: the per-layer formula summed (the tiler's objective)
    pub cycles_est: f64,
    /// the simulated makespan of the emitted schedule ([`simulate`]): the time nfc reports
    #[serde(default)]
    pub cycles_sim: f64,
    /// the emitted schedule's steps one after another, nothing overlapped
    #[serde(default)]
    pub cycles_serial: f64,
    /// the emitted schedule simulated at other L3 rates: (bytes per cycle, cycles), for
    /// `target::L3_REPORT_RATES`
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cycles_sim_at_l3: Vec<(f64, f64)>,
    /// frames per second at the cluster clock (a cost-model estimate, not a measurement)
    pub fps_est: f64,
    /// cost model version
    pub cost_model: String,
    /// caller-owned input and output bytes (not in the L2 budget)
    pub io_bytes: usize,
    /// depthwise -> pointwise pairs computed on one L1 tile
    pub fused_pairs: usize,
    /// cycles saved by fusion against planning those pairs layer by layer
    pub fusion_saved_cycles: f64,
}

/// Planning choices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanOptions {
    /// fuse depthwise -> pointwise pairs where the cost model says it pays
    pub fusion: bool,
}

impl Default for PlanOptions {
    fn default() -> PlanOptions {
        PlanOptions { fusion: true }
    }
}

/// The plan.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Plan {
    /// the target with its budgets
    pub target: Target,
    /// per layer
    pub layers: Vec<LayerPlan>,
    /// buffers spilled to L3 (tensor names)
    pub spilled: Vec<String>,
    /// graph inputs and outputs
    pub io: Vec<IoBuffer>,
    /// totals
    pub totals: Totals,
    /// where every tensor of the quantized graph lives (indexed by tensor id)
    pub homes: Vec<TensorHome>,
    /// each resident L2 buffer: byte range and the steps it is alive
    pub l2_buffers: Vec<(usize, Lifetime)>,
    /// where the arena and the staging area lie in L2
    pub l2: layout::L2Layout,
}

impl Plan {
    /// Records the simulated and serial cycles of the plan's emitted schedule, per layer and
    /// in total.
    pub fn set_timing(&mut self, t: &simulate::Timing) {
        for (l, (sim, serial)) in self
            .layers
            .iter_mut()
            .zip(t.layer_sim.iter().zip(&t.layer_serial))
        {
            l.cycles_sim = *sim;
            l.cycles_serial = *serial;
        }
        self.totals.cycles_sim = t.cycles_sim;
        self.totals.cycles_serial = t.cycles_serial;
    }
}

/// `report.json`: the plan, and the measurements added to it later (`nfc verify --backend rv32`
/// adds `rv32_instructions`, `--backend gap8` `gap8_cycles`). Written and read back through these types, so a report this nfc
/// cannot read is an error, not a silently missing field.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    /// the plan
    #[serde(flatten)]
    pub plan: Plan,
    /// the rv32 instruction profile of one inference (`report::rv32`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rv32_instructions: Option<serde_json::Value>,
    /// the GAP8 ELF's cycles on the cluster simulator (`report::gap8`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap8_cycles: Option<serde_json::Value>,
}

/// Where a tensor lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TensorHome {
    /// a constant, part of the weight image (or folded into a layer's constants)
    Constant,
    /// in a caller buffer (graph input or output `index` of `Plan::io`) at this byte offset:
    /// the output itself, or a slice of it when the output is a concat
    Caller {
        /// index into `Plan::io`
        index: usize,
        /// byte offset inside the caller's buffer
        offset: usize,
    },
    /// in the L2 arena at this byte offset
    L2 {
        /// byte offset
        offset: usize,
    },
    /// in L3 HyperRAM at this byte offset
    L3 {
        /// byte offset
        offset: usize,
    },
    /// only ever in L1 (the intermediate of a fused pair)
    L1,
}

fn chw(shape: &[usize]) -> [usize; 3] {
    match *shape {
        [_, c, h, w] => [c, h, w],
        [_, c] => [c, 1, 1],
        [c] => [c, 1, 1],
        _ => [shape.iter().product(), 1, 1],
    }
}

/// Every layer's family ([`crate::ops::classify`]) and the tiler's view of it (None for aliasing
/// layers); a layer the kernels cannot compute is `PlanError::Unsupported`.
pub fn geometries(
    q: &QGraph,
) -> Result<(Vec<crate::ops::Family>, Vec<Option<Geometry>>), PlanError> {
    let families =
        crate::ops::classify_all(q).map_err(|e| PlanError::Unsupported(e.to_string()))?;
    let geos = q
        .layers
        .iter()
        .zip(&families)
        .map(|(l, f)| crate::ops::geometry(q, l, f))
        .collect();
    Ok((families, geos))
}

struct Buffers {
    /// buffer index of each tensor (None: caller-owned or constant)
    of_tensor: Vec<Option<usize>>,
    lifetimes: Vec<Lifetime>,
    names: Vec<String>,
    readers: Vec<usize>,
}

/// Groups tensors into L2 buffers with their lifetimes over the layer steps.
/// `fused_next\[i\]`: the layer a fused depthwise layer i runs in, so its inputs live until then.
fn buffers(q: &QGraph, skip: &[bool], fused_next: &[Option<usize>]) -> Buffers {
    let n = q.tensors.len();
    let split = crate::ops::alias::split_concats(q);
    let group = crate::ops::alias::groups(q, &split);
    // caller-owned buffers, constants and fused intermediates (which never leave L1) are not in L2
    let caller: Vec<bool> = (0..n)
        .map(|t| {
            skip[t]
                || split[t]
                || q.inputs.contains(&t)
                || q.outputs.contains(&t)
                || q.tensors[t].data.is_some()
        })
        .collect();
    let mut group_caller = vec![false; n];
    for t in 0..n {
        if caller[t] {
            group_caller[group[t]] = true;
        }
    }
    let mut index: Vec<Option<usize>> = vec![None; n];
    let mut b = Buffers {
        of_tensor: vec![None; n],
        lifetimes: vec![],
        names: vec![],
        readers: vec![],
    };
    for (index_of_layer, l) in q.layers.iter().enumerate() {
        // a fused depthwise layer executes in its pointwise layer's step
        let step = fused_next
            .get(index_of_layer)
            .copied()
            .flatten()
            .unwrap_or(index_of_layer);
        // reading a concat that is read piece by piece reads each of its pieces
        let touched: Vec<usize> = l
            .inputs
            .iter()
            .flat_map(|&t| crate::ops::alias::pieces(q, &split, t))
            .chain(std::iter::once(l.output))
            .collect();
        for t in touched {
            let r = group[t];
            if group_caller[r] {
                continue;
            }
            let bi = *index[r].get_or_insert_with(|| {
                b.lifetimes.push(Lifetime {
                    size: 0,
                    start: step,
                    end: step,
                });
                b.names.push(q.tensors[r].name.clone());
                b.readers.push(0);
                b.lifetimes.len() - 1
            });
            b.of_tensor[t] = Some(bi);
            let lt = &mut b.lifetimes[bi];
            lt.size = lt
                .size
                .max(q.tensors[t].shape.iter().product::<usize>() * q.tensors[t].qtype.bytes());
            lt.start = lt.start.min(step);
            lt.end = lt.end.max(step);
            if t != l.output {
                b.readers[bi] += 1;
            }
        }
    }
    b
}

/// Byte offset of each tensor inside its buffer: a Concat input sits at its slice of the
/// concat's buffer (channels are outermost in NCHW, so a slice is contiguous), a Reshape shares
/// its input's bytes.
fn slice_offsets(q: &QGraph) -> Vec<usize> {
    let mut off = vec![0usize; q.tensors.len()];
    let split = crate::ops::alias::split_concats(q);
    // outer concats come later in layer order: walk backwards so a concat's own offset is known
    for l in q.layers.iter().rev() {
        if let QOp::Concat { axis } = l.op
            && !split[l.output]
        {
            let base = off[l.output];
            let mut acc = 0;
            for &i in &l.inputs {
                let t = &q.tensors[i];
                off[i] = base + acc;
                let inner: usize = t.shape[axis..].iter().product();
                let outer: usize = t.shape[..axis].iter().product();
                acc += if outer == 1 {
                    inner * t.qtype.bytes()
                } else {
                    0
                };
            }
        }
    }
    for l in &q.layers {
        if matches!(l.op, QOp::Reshape) {
            off[l.output] = off[l.inputs[0]];
        }
    }
    off
}

fn tensor_homes(
    q: &QGraph,
    bufs: &Buffers,
    in_l3: &[bool],
    arena: &arena::Arena,
    skip: &[bool],
) -> Vec<TensorHome> {
    let slices = slice_offsets(q);
    // spilled buffers get consecutive L3 ranges in buffer order
    let mut l3_base = vec![0usize; bufs.lifetimes.len()];
    let mut next = 0;
    for b in 0..bufs.lifetimes.len() {
        if in_l3[b] {
            l3_base[b] = next;
            next += bufs.lifetimes[b].size.div_ceil(arena::ALIGN) * arena::ALIGN;
        }
    }
    let io: Vec<usize> = q.inputs.iter().chain(&q.outputs).copied().collect();
    // the caller output (and offset in it) a tensor is a slice of, through concats and reshapes
    let split = crate::ops::alias::split_concats(q);
    let group = crate::ops::alias::groups(q, &split);
    let in_output = |t: usize| -> Option<(usize, usize)> {
        let o = crate::ops::alias::in_graph_output(q, &group, t)?;
        let index = q.outputs.iter().position(|&x| x == o)?;
        Some((q.inputs.len() + index, slices[t] - slices[o]))
    };
    (0..q.tensors.len())
        .map(|t| {
            if let Some(index) = io.iter().position(|&i| i == t) {
                TensorHome::Caller { index, offset: 0 }
            } else if let Some((index, offset)) =
                in_output(t).filter(|_| bufs.of_tensor[t].is_none() && !skip[t])
            {
                TensorHome::Caller { index, offset }
            } else if skip[t] {
                TensorHome::L1
            } else if let Some(b) = bufs.of_tensor[t] {
                if in_l3[b] {
                    TensorHome::L3 {
                        offset: l3_base[b] + slices[t],
                    }
                } else {
                    TensorHome::L2 {
                        offset: arena.offsets[b] + slices[t],
                    }
                }
            } else {
                TensorHome::Constant
            }
        })
        .collect()
}

/// The order in which buffers that cause an overflow are spilled to L3.
#[derive(Clone, Copy)]
enum Spill {
    /// least traffic per byte freed (written once, read by each reader), largest among equals
    LeastTrafficPerByte,
    /// largest first
    Largest,
    /// longest-lived bytes first
    LongestLived,
}

fn resident_of(bufs: &Buffers, in_l3: &[bool]) -> Vec<Lifetime> {
    bufs.lifetimes
        .iter()
        .zip(in_l3)
        .map(|(lt, &s)| if s { Lifetime { size: 0, ..*lt } } else { *lt })
        .collect()
}

/// Which buffers go to L3 so the rest fit `budget`: spill one buffer at a time among those that
/// cause the overflow (alive at the busiest step, or placed beyond the budget when fragmentation
/// is the cause), then bring back spilled buffers, most traffic saved first, wherever the arena
/// (with the full placement search) still fits.
fn choose_spills(bufs: &Buffers, steps: usize, budget: usize, order: Spill) -> Vec<bool> {
    let n = bufs.lifetimes.len();
    let mut in_l3 = vec![false; n];
    loop {
        let resident = resident_of(bufs, &in_l3);
        let a = arena::place_with(&resident, 0);
        if a.size <= budget {
            break;
        }
        let live_at = |t: usize| {
            resident
                .iter()
                .filter(|b| b.start <= t && t <= b.end)
                .map(|b| b.size)
                .sum::<usize>()
        };
        let peak = (0..steps)
            .max_by_key(|&t| (live_at(t), std::cmp::Reverse(t)))
            .unwrap_or(0);
        let over = live_at(peak) > budget;
        let causes = |i: usize| {
            let b = &resident[i];
            if over {
                b.start <= peak && peak <= b.end
            } else {
                a.offsets[i] + b.size > budget
            }
        };
        let key = |i: usize| {
            let lt = &bufs.lifetimes[i];
            match order {
                Spill::LeastTrafficPerByte => (1 + bufs.readers[i], usize::MAX - lt.size),
                Spill::Largest => (usize::MAX - lt.size, bufs.readers[i]),
                Spill::LongestLived => (
                    usize::MAX - lt.size * (lt.end - lt.start + 1),
                    bufs.readers[i],
                ),
            }
        };
        match (0..n)
            .filter(|&i| !in_l3[i] && bufs.lifetimes[i].size > 0 && causes(i))
            .min_by_key(|&i| (key(i), i))
        {
            Some(i) => in_l3[i] = true,
            None => break,
        }
    }
    let mut back: Vec<usize> = (0..n).filter(|&i| in_l3[i]).collect();
    back.sort_by_key(|&i| {
        (
            std::cmp::Reverse(bufs.lifetimes[i].size * (1 + bufs.readers[i])),
            i,
        )
    });
    for i in back {
        in_l3[i] = false;
        let r = resident_of(bufs, &in_l3);
        // no placement beats the live-set bound, so only search when the bound fits
        let fits = arena::lower_bound(&r) <= budget
            && (arena::place_with(&r, 0).size <= budget || arena::place(&r).size <= budget);
        if !fits {
            in_l3[i] = true;
        }
    }
    in_l3
}

/// Rejects a concat or reshape whose bytes cannot be aliased without a copy
/// ([`crate::ops::alias::first_misplaced`]): the quantizer inserts those copies, so only a graph
/// that did not come from it (a hand-edited model.nfc.json) can have one.
fn check_aliasing(q: &QGraph) -> Result<(), PlanError> {
    match crate::ops::alias::first_misplaced(q) {
        None => Ok(()),
        Some((li, k)) => {
            let l = &q.layers[li];
            Err(PlanError::Unsupported(format!(
                "layer '{}' ({}) places '{}' in a graph output's bytes, where something else places it too; it needs a copy, which `nfc compile` inserts: rebuild model.nfc.json with it",
                l.name,
                l.op.name(),
                q.tensors[l.inputs[k]].name
            )))
        }
    }
}

/// Plans the quantized graph for the target.
pub fn plan(q: &QGraph, target: &Target, opts: PlanOptions) -> Result<Plan, PlanError> {
    plan_with(q, target, opts, &tile::Memo::default())
}

/// [`plan`] with the layers' tiles remembered in `memo` (shared with the layer-by-layer plan that
/// fusion is judged against).
fn plan_with(
    q: &QGraph,
    target: &Target,
    opts: PlanOptions,
    memo: &tile::Memo,
) -> Result<Plan, PlanError> {
    check_aliasing(q)?;
    let cm = &target.cost;
    let budgets = target.budgets;
    let (families, geos) = geometries(q)?;
    // fusion: a depthwise layer i whose output only the pointwise layer j reads is fused where
    // that beats planning the two apart, judged with the homes the layer-by-layer plan gives
    // (so a fused pair is credited with the L3 traffic of an intermediate that would spill)
    let mut fused_next: Vec<Option<usize>> = vec![None; q.layers.len()];
    let mut chained: Vec<Option<Geometry>> = vec![None; q.layers.len()];
    let mut skip = vec![false; q.tensors.len()];
    let mut apart: Option<Plan> = None;
    if opts.fusion {
        let apart_plan = plan_with(q, target, PlanOptions { fusion: false }, memo)?;
        apart = Some(apart_plan.clone());
        for (i, l) in q.layers.iter().enumerate() {
            let t = l.output;
            let readers: Vec<usize> = (0..q.layers.len())
                .filter(|&j| q.layers[j].inputs.contains(&t))
                .collect();
            let (Some(dw), [j]) = (&geos[i], readers.as_slice()) else {
                continue;
            };
            let Some(pw) = &geos[*j] else { continue };
            if q.outputs.contains(&t) {
                continue;
            }
            let apart = apart_plan.layers[i].cycles_est + apart_plan.layers[*j].cycles_est;
            let homes = Homes {
                input_l3: apart_plan.layers[i].homes.input_l3,
                output_l3: apart_plan.layers[*j].homes.output_l3,
            };
            let gains = if q.layers[*j].inputs.len() == 1
                && crate::ops::conv::fusable(&families[i], &families[*j])
                && fuse::fusable(dw, pw)
            {
                fuse::solve(
                    dw,
                    pw,
                    cm,
                    homes,
                    budgets.l1,
                    apart_plan.totals.l2_staging_bytes,
                )
                .is_some_and(|(_, c)| c.cycles < apart)
            } else if let Some(g) = chain::geometry(q, &families, &geos, i, *j)
                // (a chain's tail is not also the head of another: layers are in order, so a
                // chain ending at i was decided already)
                && !fused_next.contains(&Some(i))
            {
                // (the tail's other operand in L3 counts as the chain's input in L3)
                let homes = Homes {
                    input_l3: homes.input_l3 || apart_plan.layers[*j].homes.input_l3,
                    ..homes
                };
                let gains = memo.solve(&g, cm, homes, budgets.l1).is_ok_and(|c| {
                    c.cost.cycles < apart
                        && layout::plain(&g, &c.tile).staging.bytes
                            <= apart_plan.totals.l2_staging_bytes
                });
                if gains {
                    chained[*j] = Some(g);
                }
                gains
            } else {
                false
            };
            if gains {
                fused_next[i] = Some(*j);
                skip[t] = true;
            }
        }
    }
    let fused_prev: Vec<Option<usize>> = (0..q.layers.len())
        .map(|j| fused_next.iter().position(|&n| n == Some(j)))
        .collect();
    // (1) all-L2 tiling, for the staging size
    let mut staging = 0;
    let mut staging_layer = String::new();
    for (l, g) in q.layers.iter().zip(&geos) {
        if let Some(g) = g {
            let c = memo
                .solve(
                    g,
                    cm,
                    Homes {
                        input_l3: true,
                        output_l3: true,
                    },
                    budgets.l1,
                )
                .map_err(|needed| PlanError::L1 {
                    layer: l.name.clone(),
                    needed,
                })?;
            let s = layout::plain(g, &c.tile).staging.bytes;
            if s > staging {
                staging = s;
                staging_layer = l.name.clone();
            }
        }
    }
    // the final tiles may stream more than the all-L2 ones: grow the staging until it holds
    // every layer's tiles
    for _ in 0..8 {
        let planner = Planner {
            q,
            target,
            memo,
            geos: &geos,
            fusion: Fusion {
                next: &fused_next,
                prev: &fused_prev,
                chained: &chained,
                skip: &skip,
            },
        };
        let (p, need, layer) = planner.at(staging, &staging_layer)?;
        if need <= staging {
            // fusion is kept only where the whole plan gains (spilling is a heuristic, and fusing
            // changes what spills)
            return Ok(match apart {
                Some(a) if a.totals.cycles_est <= p.totals.cycles_est => a,
                _ => p,
            });
        }
        staging = need;
        staging_layer = layer;
    }
    Err(PlanError::L2 {
        layer: staging_layer,
        needed: staging,
    })
}

/// Which layers are fused: `next[i]` is the layer that layer i is computed in (a depthwise
/// layer's pointwise layer, or an elementwise chain's tail), `prev[j]` the layer computed on layer
/// j's tiles, `chained[j]` the geometry of the chain whose tail is j (None for a depthwise ->
/// pointwise pair), `skip[t]` the tensors that only ever live in L1 (fused intermediates).
#[derive(Clone, Copy)]
struct Fusion<'a> {
    next: &'a [Option<usize>],
    prev: &'a [Option<usize>],
    chained: &'a [Option<Geometry>],
    skip: &'a [bool],
}

/// Steps (2) and (3) of planning: the graph, the target, every layer's geometry and the fusion
/// decisions.
struct Planner<'a> {
    q: &'a QGraph,
    target: &'a Target,
    memo: &'a tile::Memo,
    geos: &'a [Option<Geometry>],
    fusion: Fusion<'a>,
}

/// Where the buffers went: which spilled to L3 and the L2 arena of the rest.
struct Residency {
    bufs: Buffers,
    in_l3: Vec<bool>,
    resident: Vec<Lifetime>,
    arena: arena::Arena,
}

impl Planner<'_> {
    /// The plan for a given L2 staging size; also the staging the final tiles need and the layer
    /// needing the most.
    fn at(&self, staging: usize, staging_layer: &str) -> Result<(Plan, usize, String), PlanError> {
        if staging > self.target.budgets.l2 {
            return Err(PlanError::L2 {
                layer: staging_layer.to_string(),
                needed: staging,
            });
        }
        let res = self.residency(self.target.budgets.l2 - staging);
        let (mut need, mut need_layer) = (0, String::new());
        let mut layers = Vec::new();
        let bar = crate::progress::stage("planning: tiles", self.q.layers.len());
        // every layer's tile is independent of the others' once the homes are known
        let planned = (0..self.q.layers.len())
            .into_par_iter()
            .map(|step| {
                let r = self.layer(step, &res, staging);
                bar.step();
                r
            })
            .collect::<Result<Vec<_>, PlanError>>()?;
        for (lp, sb) in planned {
            if sb > need {
                need = sb;
                need_layer = lp.name.clone();
            }
            layers.push(lp);
        }
        Ok((self.assemble(layers, res, staging)?, need, need_layer))
    }

    /// Step (2): the arena, spilling to L3 until it fits `arena_budget`.
    fn residency(&self, arena_budget: usize) -> Residency {
        let q = self.q;
        let bufs = buffers(q, self.fusion.skip, self.fusion.next);
        // several spill orders; keep the one that moves the fewest bytes through L3
        let traffic = |in_l3: &[bool]| -> usize {
            (0..in_l3.len())
                .filter(|&i| in_l3[i])
                .map(|i| bufs.lifetimes[i].size * (1 + bufs.readers[i]))
                .sum()
        };
        let in_l3 = [
            Spill::LeastTrafficPerByte,
            Spill::Largest,
            Spill::LongestLived,
        ]
        .into_iter()
        .map(|s| choose_spills(&bufs, q.layers.len(), arena_budget, s))
        .min_by_key(|v| traffic(v))
        .unwrap_or_default();
        let resident = resident_of(&bufs, &in_l3);
        // the final offsets get the full search (never larger than the greedy arena that fitted)
        let arena = arena::place(&resident);
        Residency {
            bufs,
            in_l3,
            resident,
            arena,
        }
    }

    /// Step (3) for one layer: its tile with its operands' homes known, and the L2 staging its
    /// tiles stream through.
    fn layer(
        &self,
        step: usize,
        res: &Residency,
        staging: usize,
    ) -> Result<(LayerPlan, usize), PlanError> {
        let (q, geos) = (self.q, self.geos);
        let (fused_next, fused_prev) = (self.fusion.next, self.fusion.prev);
        let (bufs, in_l3, resident) = (&res.bufs, &res.in_l3, &res.resident);
        let cm = &self.target.cost;
        let mut need = 0;
        let (l, g) = (&q.layers[step], &geos[step]);
        let home = |t: usize| bufs.of_tensor[t].is_some_and(|b| in_l3[b]);
        let homes = Homes {
            input_l3: l.inputs.iter().any(|&t| home(t)),
            output_l3: home(l.output),
        };
        let live: usize = resident
            .iter()
            .filter(|lt| lt.start <= step && step <= lt.end)
            .map(|lt| lt.size)
            .sum();
        let x = &q.tensors[l.inputs[0]];
        let y = &q.tensors[l.output];
        let mut lp = LayerPlan {
            name: l.name.clone(),
            op: l.op.name().to_string(),
            class: g.as_ref().map_or(KernelClass::Free, |g| g.class),
            input: chw(&x.shape),
            output: chw(&y.shape),
            macs: 0,
            tile: None,
            tiles: 0,
            l1_bytes: 0,
            l2_bytes: live,
            l3_live_bytes: (0..in_l3.len())
                .filter(|&b| {
                    in_l3[b] && bufs.lifetimes[b].start <= step && step <= bufs.lifetimes[b].end
                })
                .map(|b| bufs.lifetimes[b].size)
                .sum(),
            l2_l1_traffic_bytes: 0,
            l3_traffic_bytes: 0,
            homes,
            compute_bound_cycles: 0.0,
            cycles_est: 0.0,
            cycles_sim: 0.0,
            cycles_serial: 0.0,
            binding: None,
            fused_with: None,
            fused_tile: None,
            fusion_saved_cycles: 0.0,
        };
        if let Some(j) = fused_next[step] {
            // computed on the tiles of layer j
            lp.fused_with = Some(j);
            lp.macs = g
                .as_ref()
                .map_or(0, |g| if g.class.counts_elements() { 0 } else { g.work });
            lp.compute_bound_cycles = g.as_ref().map_or(0.0, |g| g.compute_cycles(cm));
        } else if let (Some(i), Some(cg)) = (fused_prev[step], &self.fusion.chained[step]) {
            need = self.chain_tail(&mut lp, step, i, cg, &home)?;
        } else if let (Some(i), Some(pw)) = (fused_prev[step], g) {
            need = self.fused_pair(&mut lp, step, i, pw, staging, &home)?;
        } else if let Some(g) = g {
            let c = self.solve_in_l1(g, homes, &l.name)?;
            lp.macs = if g.class.counts_elements() { 0 } else { g.work };
            need = lp.take_tile(g, &c, cm);
        }
        Ok((lp, need))
    }

    /// The best tile of `g` within the L1 budget; none fits is `PlanError::L1` naming `layer`
    /// and the L1 the smallest tile needs.
    fn solve_in_l1(
        &self,
        g: &Geometry,
        homes: Homes,
        layer: &str,
    ) -> Result<tile::Choice, PlanError> {
        let (cm, l1) = (&self.target.cost, self.target.budgets.l1);
        self.memo
            .solve(g, cm, homes, l1)
            .map_err(|needed| PlanError::L1 {
                layer: layer.to_string(),
                needed,
            })
    }

    /// The tail `step` of an elementwise chain headed by layer `i`: one tile for both kernels
    /// (`cg`, the chain's geometry) into `lp`; the staging it needs.
    fn chain_tail(
        &self,
        lp: &mut LayerPlan,
        step: usize,
        i: usize,
        cg: &Geometry,
        home: &impl Fn(usize) -> bool,
    ) -> Result<usize, PlanError> {
        let (q, geos) = (self.q, self.geos);
        let cm = &self.target.cost;
        let budgets = self.target.budgets;
        let (l, homes) = (&q.layers[step], lp.homes);
        // the tail of an elementwise chain: one tile for both kernels
        let hl = &q.layers[i];
        let ch = Homes {
            input_l3: homes.input_l3 || hl.inputs.iter().any(|&t| home(t)),
            output_l3: homes.output_l3,
        };
        let c = self.solve_in_l1(cg, ch, &l.name)?;
        let apart = [(i, false), (step, true)]
            .into_iter()
            .map(|(n, tail)| {
                let g = geos[n].as_ref()?;
                let h = Homes {
                    input_l3: if tail { homes.input_l3 } else { ch.input_l3 },
                    output_l3: tail && ch.output_l3,
                };
                self.memo
                    .solve(g, cm, h, budgets.l1)
                    .ok()
                    .map(|c| c.cost.cycles)
            })
            .sum::<Option<f64>>()
            .unwrap_or(c.cost.cycles);
        lp.homes = ch;
        lp.input = cg.input;
        lp.fused_with = Some(i);
        let need = lp.take_tile(cg, &c, cm);
        lp.fusion_saved_cycles = apart - c.cost.cycles;
        Ok(need)
    }

    /// Pointwise layer `step` computed with the depthwise layer `i` on one L1 tile into `lp`;
    /// the staging it needs.
    fn fused_pair(
        &self,
        lp: &mut LayerPlan,
        step: usize,
        i: usize,
        pw: &Geometry,
        staging: usize,
        home: &impl Fn(usize) -> bool,
    ) -> Result<usize, PlanError> {
        let (q, geos) = (self.q, self.geos);
        let cm = &self.target.cost;
        let budgets = self.target.budgets;
        let l = &q.layers[step];
        let dw = geos[i]
            .as_ref()
            .expect("a fused depthwise layer has a geometry");
        let dl = &q.layers[i];
        let fh = Homes {
            input_l3: dl.inputs.iter().any(|&t| home(t)),
            output_l3: home(l.output),
        };
        let (t, c) =
            fuse::solve(dw, pw, cm, fh, budgets.l1, staging).ok_or_else(|| PlanError::L1 {
                layer: l.name.clone(),
                needed: budgets.l1 + 1,
            })?;
        let apart = self
            .memo
            .solve(
                dw,
                cm,
                Homes {
                    input_l3: fh.input_l3,
                    output_l3: false,
                },
                budgets.l1,
            )
            .and_then(|a| {
                self.memo
                    .solve(
                        pw,
                        cm,
                        Homes {
                            input_l3: false,
                            output_l3: fh.output_l3,
                        },
                        budgets.l1,
                    )
                    .map(|b| a.cost.cycles + b.cost.cycles)
            })
            .unwrap_or(c.cycles);
        lp.homes = fh;
        lp.input = dw.input;
        lp.macs = pw.work;
        lp.tiles = c.tiles;
        lp.l1_bytes = c.l1_bytes;
        lp.l2_l1_traffic_bytes = c.l2_l1_bytes;
        lp.l3_traffic_bytes = c.l3_bytes;
        lp.compute_bound_cycles = pw.compute_cycles(cm);
        lp.cycles_est = c.cycles;
        lp.binding = Some(if c.compute >= c.dma && c.compute >= c.l3 {
            Binding::Compute
        } else if c.dma >= c.l3 {
            Binding::ClusterDma
        } else {
            Binding::L3Traffic
        });
        lp.fused_with = Some(i);
        lp.fused_tile = Some(t);
        lp.fusion_saved_cycles = apart - c.cycles;
        Ok(layout::fused(dw, pw, &t).staging.bytes)
    }

    /// The whole-network figures and the plan, from every layer's plan; an L3 that cannot hold
    /// the weights and the spills is `PlanError::L3`.
    fn assemble(
        &self,
        layers: Vec<LayerPlan>,
        res: Residency,
        staging: usize,
    ) -> Result<Plan, PlanError> {
        let (q, target) = (self.q, self.target);
        let cm = &target.cost;
        let budgets = target.budgets;
        let fused_next = self.fusion.next;
        let Residency {
            bufs,
            in_l3,
            resident,
            arena,
        } = res;
        let homes_of_tensors = tensor_homes(q, &bufs, &in_l3, &arena, self.fusion.skip);
        let io: Vec<IoBuffer> = q
            .inputs
            .iter()
            .chain(&q.outputs)
            .map(|&t| IoBuffer {
                name: q.tensors[t].name.clone(),
                bytes: q.tensors[t].shape.iter().product::<usize>() * q.tensors[t].qtype.bytes(),
            })
            .collect();
        let weight_bytes: usize = q
            .layers
            .iter()
            .map(|l| crate::ops::conv::image_bytes(&l.op))
            .sum();
        let spilled_bytes: usize = (0..in_l3.len())
            .filter(|&i| in_l3[i])
            .map(|i| bufs.lifetimes[i].size)
            .sum();
        let cycles: f64 = layers.iter().map(|l| l.cycles_est).sum();
        let totals = Totals {
            l1_peak_bytes: layers.iter().map(|l| l.l1_bytes).max().unwrap_or(0),
            l2_peak_bytes: arena.size + staging,
            l2_arena_bytes: arena.size,
            l2_lower_bound_bytes: arena::lower_bound(&resident),
            l2_staging_bytes: staging,
            l3_bytes: spilled_bytes + weight_bytes,
            l3_traffic_bytes: layers.iter().map(|l| l.l3_traffic_bytes).sum(),
            // from the emitted schedule (`Schedule::l3_transfers`), once it exists
            l3_transfers: 0,
            l3_line_transfers: 0,
            macs: layers.iter().map(|l| l.macs).sum(),
            compute_bound_cycles: layers.iter().map(|l| l.compute_bound_cycles).sum(),
            cycles_est: cycles,
            cycles_sim: 0.0,
            cycles_serial: 0.0,
            cycles_sim_at_l3: Vec::new(),
            fps_est: cm.fps(cycles),
            cost_model: cm.version.to_string(),
            io_bytes: io.iter().map(|b| b.bytes).sum(),
            fused_pairs: fused_next.iter().flatten().count(),
            fusion_saved_cycles: layers.iter().map(|l| l.fusion_saved_cycles).sum(),
        };
        if totals.l3_bytes > budgets.l3 {
            return Err(PlanError::L3 {
                weights: weight_bytes,
                spilled: spilled_bytes,
            });
        }
        let spilled = (0..in_l3.len())
            .filter(|&i| in_l3[i])
            .map(|i| bufs.names[i].clone())
            .collect();
        let l2_buffers = resident
            .iter()
            .zip(&arena.offsets)
            .filter(|(b, _)| b.size > 0)
            .map(|(b, &o)| (o, *b))
            .collect();
        let plan = Plan {
            target: target.clone(),
            layers,
            spilled,
            io,
            totals,
            homes: homes_of_tensors,
            l2_buffers,
            l2: layout::L2Layout::new(arena.size, staging),
        };
        Ok(plan)
    }
}
