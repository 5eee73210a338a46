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
    /// elementwise, pooling, resize, requantization: elements per cycle, counting the larger of
    /// all input and all output elements (8 cores, ~2 cycles per element)
    pub elements_per_cycle: f64,
    /// cluster fork + barrier per tile, cycles
    pub launch_cycles: f64,
    /// cluster DMA L2 <-> L1, bytes per cycle (DORY's GAP8 description)
    pub dma_bytes_per_cycle: f64,
    /// cluster DMA set-up per transfer, cycles (DORY's GAP8 description)
    pub dma_setup_cycles: f64,
    /// micro-DMA L3 HyperRAM <-> L2, bytes per cycle (200 MB/s: HyperBus 8-bit DDR, ~150 MHz max, derated)
    pub l3_bytes_per_cycle: f64,
    /// micro-DMA set-up per transfer, cycles
    pub l3_setup_cycles: f64,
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
    launch_cycles: 200.0,
    dma_bytes_per_cycle: 8.0,
    dma_setup_cycles: 50.0,
    l3_bytes_per_cycle: 0.87,
    l3_setup_cycles: 300.0,
};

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
        Target {
            name: Cow::Borrowed("gap8"),
            budgets,
            cost: COST_MODEL_V1,
        }
    }
}

/// A compute kernel's class in the cost model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum KernelClass {
    /// 1x1 convolution or matrix product
    Pointwise,
    /// 3x3 depthwise convolution
    Depthwise,
    /// any other convolution
    Conv,
    /// elementwise, pooling, resize, requantization
    Elementwise,
    /// no kernel: concat (aliasing) and reshape
    Free,
}

impl CostModel {
    /// Compute cycles of `work` (MACs, or elements for elementwise) of a class, with no memory
    /// cost and no launch overhead.
    pub fn compute_cycles(&self, class: KernelClass, work: u64) -> f64 {
        let rate = match class {
            KernelClass::Pointwise => self.macs_per_cycle_pointwise,
            KernelClass::Depthwise => self.macs_per_cycle_depthwise,
            KernelClass::Conv => self.macs_per_cycle_conv,
            KernelClass::Elementwise => self.elements_per_cycle,
            KernelClass::Free => return 0.0,
        };
        work as f64 / rate
    }

    /// Cycles of `transfers` cluster-DMA transfers moving `bytes` between L2 and L1.
    pub fn dma_cycles(&self, bytes: u64, transfers: u64) -> f64 {
        bytes as f64 / self.dma_bytes_per_cycle + transfers as f64 * self.dma_setup_cycles
    }

    /// Cycles of `transfers` micro-DMA transfers moving `bytes` between L3 and L2.
    pub fn l3_cycles(&self, bytes: u64, transfers: u64) -> f64 {
        bytes as f64 / self.l3_bytes_per_cycle + transfers as f64 * self.l3_setup_cycles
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
