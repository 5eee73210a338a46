//! The GAP8 target: memory levels and their budgets, cores, clocks, DMA engines, and the cost
//! model nfc plans against. Every constant is here, once, with its source.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

/// Cost model constants. Change them only with a source, and bump `version`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostModel {
    /// version string reported with every estimate
    pub version: Cow<'static, str>,
    /// cluster clock, Hz (NanoFlowNet deployment Makefile)
    pub cluster_hz: f64,
    /// fabric-controller clock, Hz (NanoFlowNet deployment Makefile)
    pub fc_hz: f64,
    /// cluster cores (GAP8 datasheet)
    pub cores: usize,
    /// 1x1 convolution / matrix product, MAC per cycle for the whole cluster (between CNN_Lib SQ8
    /// measurements, 2.9-6.3, and PULP-NN, 15.5)
    pub macs_per_cycle_pointwise: f64,
    /// 3x3 depthwise convolution, MAC per cycle (CNN_Lib SQ8 measurements 2.3-3.1, gap_sdk issue 150)
    pub macs_per_cycle_depthwise: f64,
    /// other k x k convolutions, MAC per cycle (PULP-NN-class kernels)
    pub macs_per_cycle_conv: f64,
    /// tables, clamps, requantizing copies: elements per cycle, counting the larger of all input
    /// and all output elements (v1: every elementwise, pooling and resize kernel)
    pub elements_per_cycle: f64,
    /// windowed pooling (average and max): elements per cycle, counted as above
    pub pool_elements_per_cycle: f64,
    /// global average pool: input elements per cycle
    pub global_pool_elements_per_cycle: f64,
    /// Mul of two operands: elements per cycle
    pub mul_elements_per_cycle: f64,
    /// Add/Sub of two operands (two requantizations): elements per cycle
    pub add_elements_per_cycle: f64,
    /// resize: output elements per cycle
    pub resize_elements_per_cycle: f64,
    /// channel gathers (code copies): elements per cycle
    pub copy_elements_per_cycle: f64,
    /// per kernel (tile): starting and ending it on the cluster, cycles (v1: a fork and its
    /// barrier; v2: the barrier that ends it, the executor forking once per layer)
    pub launch_cycles: f64,
    /// per layer with kernels: the one fork its walk runs in, cycles
    #[serde(default)]
    pub fork_cycles: f64,
    /// per kernel that core 0 must issue or wait for something before: the barrier that
    /// releases the cores into it, cycles
    #[serde(default)]
    pub release_cycles: f64,
    /// the executor walking one schedule step (decoding it, issuing its transfer, its waits)
    /// on core 0, cycles
    pub step_cycles: f64,
    /// cluster DMA L2 <-> L1, bytes per cycle (DORY's GAP8 description)
    pub dma_bytes_per_cycle: f64,
    /// cluster DMA set-up per transfer, cycles (DORY's GAP8 description)
    pub dma_setup_cycles: f64,
    /// micro-DMA L3 HyperRAM <-> L2, bytes per cycle (200 MB/s: HyperBus 8-bit DDR, ~150 MHz max, derated)
    pub l3_bytes_per_cycle: f64,
    /// micro-DMA set-up per transfer, cycles
    pub l3_setup_cycles: f64,
    /// each further line of a 2-D L3 transfer, cycles: GAP8's HyperRAM driver (micro-DMA
    /// HyperBus v1) runs `pi_cl_ram_copy_2d` as one transfer per line, each started from the
    /// previous one's end (0: not modelled)
    #[serde(default)]
    pub l3_line_cycles: f64,
    /// how many times the cycles of its int8 form a kernel with 16-bit operands or output takes
    /// (the classes without a factor of their own below)
    #[serde(default = "one")]
    pub int16_cycle_factor: f64,
    /// the same for a 1x1 convolution over 16-bit codes, where the model has its own
    #[serde(default)]
    pub int16_pointwise_cycle_factor: Option<f64>,
    /// the same for a 3x3 depthwise convolution over 16-bit codes, where the model has its own
    #[serde(default)]
    pub int16_depthwise_cycle_factor: Option<f64>,
    /// the GAP8 1x1 form's split of a tile between the cores, where the model prices it: the
    /// cycles of an output channel outside whole groups of 8 relative to one inside (None: a
    /// 1x1 layer costs its MACs at the rate whatever its tiles, as v1 has it)
    #[serde(default)]
    pub pointwise_partial_group_cost: Option<f64>,
    /// a 1x1 kernel's cycles per output element beside its MACs (its requantization and store;
    /// 0: in the rate)
    #[serde(default)]
    pub pointwise_output_cycles: f64,
    /// a depthwise kernel's cycles per output row of one channel beside its MACs (the row's
    /// set-up and edges; 0: in the rate)
    #[serde(default)]
    pub depthwise_line_cycles: f64,
}

/// The int16 factor of a cost model written before it had one.
fn one() -> f64 {
    1.0
}

/// GAP8 cost model v1, exactly as `../shared/DESIGN.md` gives it.
pub const COST_MODEL_V1: CostModel = CostModel {
    version: Cow::Borrowed("gap8-cost-model-v1"),
    cluster_hz: 230e6,
    fc_hz: 250e6,
    cores: 8,
    macs_per_cycle_pointwise: 8.0,
    macs_per_cycle_depthwise: 2.5,
    macs_per_cycle_conv: 6.0,
    elements_per_cycle: 4.0,
    pool_elements_per_cycle: 4.0,
    global_pool_elements_per_cycle: 4.0,
    mul_elements_per_cycle: 4.0,
    add_elements_per_cycle: 4.0,
    resize_elements_per_cycle: 4.0,
    copy_elements_per_cycle: 4.0,
    launch_cycles: 200.0,
    // v1 costs a tile's launch only (its fork and barrier)
    fork_cycles: 0.0,
    release_cycles: 0.0,
    step_cycles: 0.0,
    dma_bytes_per_cycle: 8.0,
    dma_setup_cycles: 50.0,
    l3_bytes_per_cycle: 0.87,
    l3_setup_cycles: 300.0,
    l3_line_cycles: 0.0,
    // the design card's v1 has no int16 rates: 16-bit kernels are costed as 8-bit ones
    int16_cycle_factor: 1.0,
    int16_pointwise_cycle_factor: None,
    int16_depthwise_cycle_factor: None,
    pointwise_partial_group_cost: None,
    pointwise_output_cycles: 0.0,
    depthwise_line_cycles: 0.0,
};

/// GAP8 cost model v2: the rates of nfc's own kernels (their GAP8 form) and runtime measured on a
/// cycle-level simulator of the GAP8 cluster (8 RI5CY cores, L1 TCDM, mchan), as issue 17
/// reports them for the generated NanoFlowNet; where a range was measured, its middle. What was
/// not measured says so and keeps a stated assumption.
pub const COST_MODEL_V2: CostModel = CostModel {
    version: Cow::Borrowed("gap8-cost-model-v2.4"),
    cluster_hz: 230e6,
    fc_hz: 250e6,
    cores: 8,
    // measured: 1x1 conv, 2.5 MAC/cycle (CHW tiles, 4 channels gathered per 4-way dot product),
    // over tiles whose busiest core had 1.127 times the even share (the static balance of that
    // form's split, whole rows of 4 channels, `benches/gap8_form.rs` at commit 981f6a5): 2.82
    // at an even share, the rate `pointwise_partial_group_cost`'s tile factor multiplies. The
    // kernel has changed since (issue 17's GAP8 form: step functions over packed input); the
    // rate is not re-measured, and v2.2's factor prices a tile against the current form's
    // least overhead for its layer (`plan::core_split::pointwise_factor`)
    macs_per_cycle_pointwise: 2.82,
    // measured: 3x3 depthwise, 0.8-0.96 MAC/cycle
    macs_per_cycle_depthwise: 0.88,
    // not measured: the dense k x k path is the portable loop; assumed no faster than the 1x1
    macs_per_cycle_conv: 2.5,
    // not measured: tables and clamps are one load, one lookup and one store per element;
    // assumed the measured Add rate
    elements_per_cycle: 0.2,
    // measured: average pool 3x3, 0.12-0.16 output elements/cycle (max pool assumed the same)
    pool_elements_per_cycle: 0.14,
    // measured: global average pool, 0.85 input elements/cycle
    global_pool_elements_per_cycle: 0.85,
    // measured: Mul (the channel gate), 0.28 elements/cycle
    mul_elements_per_cycle: 0.28,
    // measured: Add, 0.20 output elements/cycle; the model counts both operands of a
    // same-shape Add (twice the output elements), so per counted element it is 0.40
    add_elements_per_cycle: 0.4,
    // measured: bilinear x2 resize, 0.09-0.12 elements/cycle
    resize_elements_per_cycle: 0.105,
    // not measured: a gather copies one code per element with no arithmetic; assumed the Mul rate
    copy_elements_per_cycle: 0.28,
    // not measured: the executor forks once per layer and ends every kernel at the event
    // unit's hardware barrier; a fork of one empty kernel (measured below) is a release
    // barrier, a call and an end barrier, so a barrier is taken at half of it
    launch_cycles: 35.0,
    // measured: fork of one empty kernel on 8 cores, 67-71 cycles
    fork_cycles: 70.0,
    // not measured: a barrier, as launch_cycles
    release_cycles: 35.0,
    // measured: walking one schedule step on core 0, about 300 cycles (the walk that forked
    // per kernel; the walk per layer decodes a step the same way and was not re-measured)
    step_cycles: 300.0,
    // measured: cluster DMA, large 2-D transfers, about 7.6 B/cycle; set-up not measured (v1's)
    dma_bytes_per_cycle: 7.6,
    dma_setup_cycles: 50.0,
    // measured elsewhere: HyperRAM with blocking 2 KB pi_ram_copy, about 38 MB/s (0.17 B/cycle
    // at 230 MHz) and 5 us per transfer (1,150 cycles); `--l3-rate` sets another rate
    l3_bytes_per_cycle: 0.17,
    l3_setup_cycles: 1150.0,
    // measured on GVSoC's GAP8 (../shared/measurements/gap8-hyperram-2026-12-25): a 2-D copy
    // of 32 lines of 40 B took 4,476 SoC cycles against 1,386 for the same 1,280 B in one run,
    // about 100 SoC cycles for each further line (the peripheral's fixed delay and the
    // fabric controller programming the next line); at the FC's 250 MHz that is 92 cluster
    // cycles. The end-of-transfer interrupt that starts the next line on a chip is not in it
    l3_line_cycles: 92.0,
    // not measured on a cluster model; static counts of the GAP8 form (`cargo bench --bench
    // gap8_form`, its mixed-precision build, every code of a 16-bit input split into its bytes
    // for the 4-way products: one over the low bytes, one over the high): a 1x1 convolution
    // over 16-bit codes runs 1.02 instructions per MAC (its step functions over packed low and
    // high bytes), 1.88 times today's packed int8 form (0.54); a 3x3 depthwise one 4.02 (one
    // MAC per multiply: the byte split, two outputs a turn, ran 4.34, its packing costing what
    // the products save), 2.52 times today's (1.59). The int8 rates above were measured on
    // older int8 forms (3.75 and 4.15) and are not re-measured, so the 16-bit kernels are taken
    // at those ratios to their int8 form (a convolution only for a 16-bit input: its MAC loop
    // does not depend on the output's type); the other classes, not counted, at twice; the
    // 2-byte transfers are counted by their bytes
    int16_cycle_factor: 2.0,
    int16_pointwise_cycle_factor: Some(1.88),
    int16_depthwise_cycle_factor: Some(2.52),
    // static counts of the GAP8 form (`cargo bench --bench gap8_form`; `plan::core_split`'s
    // STEP_COUNTS_8): the 8x2 step functions' loop over packed input runs 29 instructions
    // per 64 MACs, the general 4x2 step 41 per 32, so a channel outside whole groups of 8
    // costs 2.8 times one inside; with it the planner prices a 1x1 tile by its busiest core
    // and the packing it repeats (`plan::core_split`)
    pointwise_partial_group_cost: Some(2.8),
    pointwise_output_cycles: 0.0,
    depthwise_line_cycles: 0.0,
};

/// GAP8 cost model v3: the mechanisms as nfc's GAP8 cluster simulator models them (each from
/// its source in `sim/`), the kernel classes' rates and the step walk's cost fitted to the
/// simulator by `plan::fit` on NanoFlowNet-s at 30 KB and 256 KB of L2 (v2.4 plans; the
/// procedure and the check that it reproduces these: `tests/gap8_sim.rs`
/// `cost_model_v3_is_the_simulators_fit`). A class the fit's networks do not have keeps v2's
/// rate (said below).
pub const COST_MODEL_V3: CostModel = CostModel {
    version: Cow::Borrowed("gap8-cost-model-v3"),
    // fitted (plan::fit): the rates of the GAP8 form's kernels over whole tiles, with their
    // per-output costs, the per-tile and the per-step costs taken apart
    macs_per_cycle_pointwise: 11.0,
    macs_per_cycle_depthwise: 3.25,
    pool_elements_per_cycle: 0.929,
    global_pool_elements_per_cycle: 2.44,
    mul_elements_per_cycle: 1.6,
    add_elements_per_cycle: 1.47,
    resize_elements_per_cycle: 0.553,
    // fitted: a 1x1's cycles per output element (its requantization and store) and a
    // depthwise's per output row of a channel (the row's set-up and edges)
    pointwise_output_cycles: 2.91,
    depthwise_line_cycles: 69.9,
    // fitted: a kernel's fixed cost per tile on the cluster (its end barrier, and mostly its
    // set-up on every core: pointers, the 1x1 form's packing of its input), and core 0's walk
    // of one step (decoding it, queueing its transfer, its waits; v2 measured about 300)
    launch_cycles: 1581.0,
    step_cycles: 289.0,
    // under 1 % of the fit's compute (the Sigmoid tables) or absent (dense k x k, gathers):
    // v2's assumptions
    elements_per_cycle: 0.2,
    macs_per_cycle_conv: 2.5,
    copy_elements_per_cycle: 0.28,
    // mchan as the simulator models it (sim/src/timing.rs, measured on GVSoC's GAP8): L2 -> L1
    // 8 B/cycle after 13 cycles, L1 -> L2 7.76 B/cycle after 15
    dma_bytes_per_cycle: 8.0,
    dma_setup_cycles: 14.0,
    // the micro-DMA as the simulator models it (sim/src/hyper.rs, measured on GVSoC's GAP8): a
    // byte per SoC cycle, 25/23 B per cluster cycle at 250 / 230 MHz, after 83 SoC cycles (77
    // cluster cycles) per transfer, plus the fabric controller serving the ring of
    // runtime/gap8-bare (counted on its compiled code: about 55 instructions, some 60 cycles, to
    // take a request, start its line and poll its end; about 40, some 45 cycles, for each
    // further line of a 2-D transfer)
    l3_bytes_per_cycle: 25.0 / 23.0,
    l3_setup_cycles: 137.0,
    l3_line_cycles: 122.0,
    ..COST_MODEL_V2
};

/// The L3 rates the report gives frames/s at: the measured blocking HyperRAM copies (0.17
/// B/cycle) and cost model v1's derated HyperBus figure (0.87 B/cycle).
pub const L3_REPORT_RATES: [f64; 2] = [0.17, 0.87];

impl CostModel {
    /// The cost model named `name` (`v1` or `v2`).
    pub fn named(name: &str) -> Option<CostModel> {
        match name {
            "v1" => Some(COST_MODEL_V1),
            "v2" => Some(COST_MODEL_V2),
            "v3" => Some(COST_MODEL_V3),
            // v2 before it priced a 2-D L3 transfer's lines: the plans the GAP8 cluster model
            // was measured on (`../shared/measurements/gap8-cluster-2026-12-25`) are its plans
            "v2.3" => Some(CostModel {
                version: Cow::Borrowed("gap8-cost-model-v2.3"),
                l3_line_cycles: 0.0,
                ..COST_MODEL_V2
            }),
            _ => None,
        }
    }

    /// The same model with the micro-DMA moving `bytes_per_cycle` between L3 and L2 (the
    /// version string says so).
    pub fn with_l3_rate(&self, bytes_per_cycle: f64) -> CostModel {
        let mut cm = self.clone();
        if bytes_per_cycle != self.l3_bytes_per_cycle {
            cm.l3_bytes_per_cycle = bytes_per_cycle;
            cm.version = Cow::Owned(format!("{}, L3 {bytes_per_cycle} B/cycle", self.version));
        }
        cm
    }
}

/// Transfers the GAP8 runtime keeps in flight per DMA engine (`NFC_DMA_QUEUE` in
/// `runtime-c/nfc_runtime.h`): issuing one more first waits for the engine's oldest. A property
/// of nfc's runtime, chosen below mchan's transfer counters; the timing simulation models it.
pub const DMA_QUEUE: usize = 8;

/// Memory budgets, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Budgets {
    /// cluster L1 (TCDM) for tiles
    pub l1: usize,
    /// L2: the network's own working memory (graph inputs and outputs are the caller's and are
    /// not counted, as with AutoTiler)
    pub l2: usize,
    /// L3 HyperRAM for activations that do not fit L2
    pub l3: usize,
}

impl Budgets {
    /// The NanoFlowNet deployment on the Bitcraze AI-deck: L1 24,544 B (44,000 minus the stacks,
    /// 12,288 + 7 x 1,024), L2 30,000 B, L3 8,000,000 B.
    pub const DEPLOYMENT: Budgets = Budgets {
        l1: 24_544,
        l2: 30_000,
        l3: 8_000_000,
    };
}

impl Default for Budgets {
    fn default() -> Budgets {
        Budgets::DEPLOYMENT
    }
}

/// The cluster's stacks the GAP8 application sets in its task (`gap8.mk` passes them to
/// `runtime/gap8/nfc_gap8.c`), bytes. They come out of L1 beside the budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClusterStacks {
    /// core 0: the executor, a layer's walk and its kernels
    pub master: u32,
    /// each other core: a layer's walk and its kernels
    pub other: u32,
}

/// GAP8's cluster stacks. The deepest call chains of the GAP8 form, from Debian's cross gcc's
/// `-fstack-usage` and call graph (`tests/codegen.rs`
/// `assert_cluster_stacks_cover_the_deepest_call_chain`, which holds these to those chains plus a
/// quarter and 128 B for the OS's fork): 1,152 B on core 0 and 1,024 B on the others for
/// NanoFlowNet-s (a fused 1x1's layer into its step function). pulp-os's defaults when a task
/// sets none, 2 KB and 1 KB, leave the other cores nothing for the OS.
pub const CLUSTER_STACKS: ClusterStacks = ClusterStacks {
    master: 2048,
    other: 1536,
};

/// A target: its budgets and cost model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// target name
    pub name: Cow<'static, str>,
    /// memory budgets
    pub budgets: Budgets,
    /// the cost model
    pub cost: CostModel,
}

impl Target {
    /// GAP8 with the given budgets and cost model v1.
    pub fn gap8(budgets: Budgets) -> Target {
        Target::gap8_with(budgets, COST_MODEL_V1)
    }

    /// GAP8 with the given budgets and cost model.
    pub fn gap8_with(budgets: Budgets, cost: CostModel) -> Target {
        Target {
            name: Cow::Borrowed("gap8"),
            budgets,
            cost,
        }
    }
}

impl KernelClass {
    /// Every class with a rate (all but `Free`).
    pub const RATED: [KernelClass; 10] = [
        KernelClass::Pointwise,
        KernelClass::Depthwise,
        KernelClass::Conv,
        KernelClass::Elementwise,
        KernelClass::Pool,
        KernelClass::GlobalPool,
        KernelClass::Mul,
        KernelClass::Add,
        KernelClass::Resize,
        KernelClass::Copy,
    ];

    /// Whether the class counts elements (not MACs) as its work.
    pub fn counts_elements(self) -> bool {
        !matches!(
            self,
            KernelClass::Pointwise | KernelClass::Depthwise | KernelClass::Conv | KernelClass::Free
        )
    }
}

/// A compute kernel's class in the cost model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum KernelClass {
    /// 1x1 convolution or matrix product
    Pointwise,
    /// 3x3 depthwise convolution
    Depthwise,
    /// any other convolution
    Conv,
    /// tables, clamps, requantizing copies
    Elementwise,
    /// average and max pooling over a window
    Pool,
    /// global average pool
    GlobalPool,
    /// Mul of two operands
    Mul,
    /// Add or Sub of two operands
    Add,
    /// resize
    Resize,
    /// channel gather (a copy)
    Copy,
    /// no kernel: concat (aliasing) and reshape
    Free,
}

impl CostModel {
    /// [`CostModel::compute_cycles`] for a kernel with 16-bit operands or output (`wide`) at the
    /// int16 rate.
    pub fn kernel_cycles(&self, class: KernelClass, work: u64, wide: bool) -> f64 {
        self.compute_cycles(class, work) * if wide { self.int16_factor(class) } else { 1.0 }
    }

    /// How many times the cycles of its int8 form a kernel of `class` over 16-bit codes takes.
    pub fn int16_factor(&self, class: KernelClass) -> f64 {
        let own = match class {
            KernelClass::Pointwise => self.int16_pointwise_cycle_factor,
            KernelClass::Depthwise => self.int16_depthwise_cycle_factor,
            _ => None,
        };
        own.unwrap_or(self.int16_cycle_factor)
    }

    /// Compute cycles of `work` (MACs, or elements for elementwise) of a class, with no memory
    /// cost and no launch overhead.
    pub fn compute_cycles(&self, class: KernelClass, work: u64) -> f64 {
        let rate = match class {
            KernelClass::Pointwise => self.macs_per_cycle_pointwise,
            KernelClass::Depthwise => self.macs_per_cycle_depthwise,
            KernelClass::Conv => self.macs_per_cycle_conv,
            KernelClass::Elementwise => self.elements_per_cycle,
            KernelClass::Pool => self.pool_elements_per_cycle,
            KernelClass::GlobalPool => self.global_pool_elements_per_cycle,
            KernelClass::Mul => self.mul_elements_per_cycle,
            KernelClass::Add => self.add_elements_per_cycle,
            KernelClass::Resize => self.resize_elements_per_cycle,
            KernelClass::Copy => self.copy_elements_per_cycle,
            KernelClass::Free => return 0.0,
        };
        work as f64 / rate
    }

    /// The rate of `class` (MACs or elements per cycle), to change; None for `Free`.
    pub fn rate_mut(&mut self, class: KernelClass) -> Option<&mut f64> {
        Some(match class {
            KernelClass::Pointwise => &mut self.macs_per_cycle_pointwise,
            KernelClass::Depthwise => &mut self.macs_per_cycle_depthwise,
            KernelClass::Conv => &mut self.macs_per_cycle_conv,
            KernelClass::Elementwise => &mut self.elements_per_cycle,
            KernelClass::Pool => &mut self.pool_elements_per_cycle,
            KernelClass::GlobalPool => &mut self.global_pool_elements_per_cycle,
            KernelClass::Mul => &mut self.mul_elements_per_cycle,
            KernelClass::Add => &mut self.add_elements_per_cycle,
            KernelClass::Resize => &mut self.resize_elements_per_cycle,
            KernelClass::Copy => &mut self.copy_elements_per_cycle,
            KernelClass::Free => return None,
        })
    }

    /// The cycles a kernel of `class` pays per unit of its outputs beside its work: per output
    /// element of a 1x1, per output row of one channel of a depthwise ([`Self::pointwise_output_cycles`],
    /// [`Self::depthwise_line_cycles`]).
    pub fn unit_cycles(&self, class: KernelClass) -> f64 {
        match class {
            KernelClass::Pointwise => self.pointwise_output_cycles,
            KernelClass::Depthwise => self.depthwise_line_cycles,
            _ => 0.0,
        }
    }

    /// The same, to change; None for the classes without one.
    pub fn unit_cycles_mut(&mut self, class: KernelClass) -> Option<&mut f64> {
        match class {
            KernelClass::Pointwise => Some(&mut self.pointwise_output_cycles),
            KernelClass::Depthwise => Some(&mut self.depthwise_line_cycles),
            _ => None,
        }
    }

    /// Cycles of `transfers` cluster-DMA transfers moving `bytes` between L2 and L1.
    pub fn dma_cycles(&self, bytes: u64, transfers: u64) -> f64 {
        bytes as f64 / self.dma_bytes_per_cycle + transfers as f64 * self.dma_setup_cycles
    }

    /// Cycles of `transfers` micro-DMA transfers moving `bytes` between L3 and L2 in `lines`
    /// runs in all (a contiguous transfer is one run; a 2-D one pays each further run).
    pub fn l3_cycles(&self, bytes: u64, transfers: u64, lines: u64) -> f64 {
        bytes as f64 / self.l3_bytes_per_cycle
            + transfers as f64 * self.l3_setup_cycles
            + lines.saturating_sub(transfers) as f64 * self.l3_line_cycles
    }

    /// Frames per second for `cycles` per frame at the cluster clock.
    pub fn fps(&self, cycles: f64) -> f64 {
        if cycles > 0.0 {
            self.cluster_hz / cycles
        } else {
            0.0
        }
    }
}
