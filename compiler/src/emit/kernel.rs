//! The constants of one layer's kernel function, as the template prints them: geometry, types,
//! clamps, multipliers, tables. Every number the C uses comes from here (and so from the
//! quantized graph and the plan); the template only loops and prints.

use serde::Serialize;

use crate::ir::Window;
use crate::ops::Family;
use crate::quant::qgraph::{QGraph, QLayer, QTensor, QType};

/// A tensor element type as the kernel helpers name it (`nfc_ld_i8`, ...).
#[derive(Clone, Debug, Serialize)]
pub struct ElemType {
    /// helper suffix: i8, u8, i16
    pub t: &'static str,
    /// smallest code
    pub min: i32,
    /// largest code
    pub max: i32,
    /// the code of real 0 (0 but on one-sided uint8 tensors)
    pub zp: i32,
}

impl From<QType> for ElemType {
    fn from(q: QType) -> ElemType {
        ElemType {
            t: match q {
                QType::I8 => "i8",
                QType::U8 => "u8",
                QType::I16 => "i16",
            },
            min: q.min(),
            max: q.max(),
            zp: 0,
        }
    }
}

impl From<&QTensor> for ElemType {
    fn from(t: &QTensor) -> ElemType {
        ElemType {
            zp: t.zero_point,
            ..t.qtype.into()
        }
    }
}

/// Everything a layer's kernel needs: what every kernel has, then one group of fields per family
/// (flattened, so the template reads `k.window.kh`, `k.binary.side`, ...; a family's group is at its defaults
/// in other families' kernels).
#[derive(Clone, Debug, Serialize)]
pub struct KernelCtx {
    /// layer index
    pub index: usize,
    /// layer name, safe inside a C comment
    pub name: String,
    /// operator name for the comment
    pub op: String,
    /// template kind: conv, pool, gap, resize, lut, clamp, requant, mul, add, none
    pub kind: &'static str,
    /// input element type
    pub x: ElemType,
    /// output element type
    pub y: ElemType,
    /// input width
    pub w: usize,
    /// input height
    pub h: usize,
    /// output width
    pub ow: usize,
    /// output clamp
    pub lo: i32,
    /// output clamp upper bound
    pub hi: i32,
    /// resize/add: the arithmetic fits 32 bits for these element types and factors
    pub narrow: bool,
    /// the window of convolutions and pools
    #[serde(flatten)]
    pub window: WindowCtx,
    /// convolutions
    #[serde(flatten)]
    pub conv: ConvCtx,
    /// pools
    #[serde(flatten)]
    pub pool: PoolCtx,
    /// one multiplier and shift (gap, requant, mul), or the per-count tables (average pool)
    #[serde(flatten)]
    pub rescale: RescaleCtx,
    /// Mul and Add
    #[serde(flatten)]
    pub binary: BinaryCtx,
    /// tables
    #[serde(flatten)]
    pub lut: LutCtx,
    /// resize
    #[serde(flatten)]
    pub resize: ResizeCtx,
}

/// A window's geometry, and which output columns run without bounds checks.
#[derive(Clone, Debug, Serialize)]
pub struct WindowCtx {
    /// kernel height
    pub kh: usize,
    /// kernel width
    pub kw: usize,
    /// kh * kw
    pub kk: usize,
    /// stride along H
    pub sy: usize,
    /// stride along W
    pub sx: usize,
    /// dilation along H
    pub dy: usize,
    /// dilation along W
    pub dx: usize,
    /// top pad
    pub pt: usize,
    /// left pad
    pub pl: usize,
    /// bottom pad
    pub pb: usize,
    /// right pad
    pub pr: usize,
    /// the output columns [ox_lo, ox_hi) whose window lies inside the input's width (the kernels
    /// run them without bounds checks)
    pub ox_lo: usize,
    /// end of the inside columns
    pub ox_hi: usize,
    /// the window is small enough (at most 25 taps) to be written out tap by tap
    pub unroll: bool,
}

impl Default for WindowCtx {
    fn default() -> WindowCtx {
        WindowCtx {
            kh: 1,
            kw: 1,
            kk: 1,
            sy: 1,
            sx: 1,
            dy: 1,
            dx: 1,
            pt: 0,
            pl: 0,
            pb: 0,
            pr: 0,
            ox_lo: 0,
            ox_hi: 0,
            unroll: false,
        }
    }
}

/// A convolution's kernel form.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ConvCtx {
    /// one input channel per output channel (depthwise)
    pub channelwise: bool,
    /// dense 1x1, stride 1, no padding (a dot product over the input channels per pixel; int8
    /// and uint8 inputs use the 4-way dot product)
    pub pointwise: bool,
    /// a transposed convolution: output `o = i * stride - pad + k` takes input `i` times tap `k`
    pub transposed: bool,
    /// every channel's requantization shift is above 32 (the high word of the product is all it
    /// needs), after the pre-shift
    pub high_shift: bool,
    /// the left shift of the sums before they are requantized, by each channel's shift plus it
    /// (`ops::conv::pre_shift`; 0 for most layers)
    pub pre_shift: u32,
    /// no tile of the schedule splits the input channels, so no partial sums are kept (set by
    /// the emitter from the schedule)
    pub single_pass: bool,
    /// the shared GAP8 8x2 step functions the GAP8 form of a pointwise layer with 8-bit or 16-bit inputs
    /// can call, by tile shape (`emit::steps::pointwise_steps`: those of its input type and
    /// forms, the same list for every such layer; set by the emitter from the schedule)
    pub steps: Vec<super::StepRef>,
    /// those step functions take the outputs' place (requantize and store them, or keep the
    /// partial sums: `nfc_dot8x2_out_fn`); else they return the sums (from `steps`' forms)
    pub finishing_steps: bool,
    /// L1 bytes of a core's packing buffer per input channel of the tile, for its input's code
    /// width (`plan::core_split::StepCounts`, the planner's reservation; 0 without steps)
    pub pack_bytes_per_channel: usize,
}

/// A pool's kind.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PoolCtx {
    /// max pool (else average)
    pub max: bool,
    /// an average pool divides by the padded window
    pub count_include_pad: bool,
}

/// Requantization factors held in the kernel.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RescaleCtx {
    /// multipliers
    pub mult: Vec<i32>,
    /// shifts matching `mult`
    pub shift: Vec<u32>,
}

/// A Mul's or Add's second operand and an Add's factors.
#[derive(Clone, Debug, Serialize)]
pub struct BinaryCtx {
    /// the second operand's element type
    pub b: ElemType,
    /// "full" (same shape, next to the input), "channel" (one per channel, with the constants),
    /// "scalar" (one constant) or "none"
    pub side: &'static str,
    /// the scalar second operand
    pub scalar: i32,
    /// add: factor of the first operand
    pub a_mul: i32,
    /// add: factor of the second operand
    pub b_mul: i32,
    /// add: common shift
    pub add_shift: u32,
}

/// A table's entries.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LutCtx {
    /// the table, indexed by code - x.min
    pub table: Vec<i32>,
}

/// A resize's taps.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ResizeCtx {
    /// per output row (y0, y1, weight of y1)
    pub taps_y: Vec<[i64; 3]>,
    /// per output column likewise
    pub taps_x: Vec<[i64; 3]>,
    /// the columns where `taps_x` repeats with an integer scale's period, if it does
    pub periodic: Option<crate::ops::resize::Periodic>,
    /// the GAP8 form's turns of four outputs, where the resize has them
    pub dots: Option<crate::ops::resize::Dots>,
}

impl KernelCtx {
    /// The kernel class measurements are grouped by: "1x1 conv", "3x3 depthwise", "3x3 conv",
    /// "3x3 avg pool", "2x2 max pool", "global avg pool", "resize", "requant", "table", "mul",
    /// "add", or "none" (aliasing layers).
    pub fn class(&self) -> String {
        match self.kind {
            "conv" if self.conv.pointwise => "1x1 conv".into(),
            "conv" if self.conv.channelwise => {
                format!("{}x{} depthwise", self.window.kh, self.window.kw)
            }
            "conv" => format!("{}x{} conv", self.window.kh, self.window.kw),
            "pool" if self.pool.max => format!("{}x{} max pool", self.window.kh, self.window.kw),
            "pool" => format!("{}x{} avg pool", self.window.kh, self.window.kw),
            "gap" => "global avg pool".into(),
            "requant" | "clamp" => "requant".into(),
            "lut" => "table".into(),
            other => other.into(),
        }
    }
}

impl KernelCtx {
    /// Sets one requantization factor (global pool, requantize, Mul) and the output clamp.
    pub fn set_requant(&mut self, requant: &crate::quant::arith::Requant, clamp: [i32; 2]) {
        self.rescale.mult = vec![requant.multiplier];
        self.rescale.shift = vec![requant.shift];
        [self.lo, self.hi] = clamp;
    }

    /// Sets the window fields: kernel size, strides, dilations and pads.
    pub fn set_window(&mut self, win: &Window, kh: usize, kw: usize) {
        self.window.kh = kh;
        self.window.kw = kw;
        self.window.kk = kh * kw;
        [self.window.sy, self.window.sx] = win.strides;
        [self.window.dy, self.window.dx] = win.dilations;
        [
            self.window.pt,
            self.window.pl,
            self.window.pb,
            self.window.pr,
        ] = win.pads;
    }
}

fn comment_safe(s: &str) -> String {
    s.replace("*/", "* /").replace(['\n', '\r'], " ")
}

/// The kernel constants of layer `index`, of family `family` (from [`crate::ops::classify`]).
pub fn kernel(q: &QGraph, index: usize, family: &Family) -> KernelCtx {
    let l: &QLayer = &q.layers[index];
    let x = &q.tensors[l.inputs[0]];
    let y = &q.tensors[l.output];
    let [_, h, w] = crate::ops::kernel_chw(&x.shape).unwrap_or([0, 0, 0]);
    let [_, _, ow] = crate::ops::kernel_chw(&y.shape).unwrap_or([0, 0, 0]);
    let mut k = KernelCtx {
        index,
        name: comment_safe(&l.name),
        op: l.op.name().to_string(),
        kind: "none",
        x: x.into(),
        y: y.into(),
        w,
        h,
        ow,
        lo: y.qtype.min(),
        hi: y.qtype.max(),
        narrow: false,
        window: WindowCtx::default(),
        conv: ConvCtx::default(),
        pool: PoolCtx::default(),
        rescale: RescaleCtx::default(),
        binary: BinaryCtx {
            b: x.qtype.into(),
            side: "none",
            scalar: 0,
            a_mul: 0,
            b_mul: 0,
            add_shift: 1,
        },
        lut: LutCtx::default(),
        resize: ResizeCtx::default(),
    };
    match *family {
        Family::Conv(form) => crate::ops::conv::kernel(&mut k, &l.op, form),
        Family::Pool(_) | Family::GlobalAvgPool => crate::ops::pool::kernel(&mut k, &l.op),
        Family::Unary(_) => crate::ops::unary::kernel(&mut k, &l.op),
        Family::Binary(form) => crate::ops::binary::kernel(&mut k, q, l, form),
        Family::Resize => crate::ops::resize::kernel(&mut k, q, l),
        Family::Gather => crate::ops::gather::kernel(&mut k),
        Family::Alias(_) => return k,
    }
    if matches!(k.kind, "conv" | "pool") {
        [k.window.ox_lo, k.window.ox_hi] = inside_columns(&k);
        k.window.unroll = k.window.kk <= 25;
    }
    let magnitude = |e: &ElemType| e.min.unsigned_abs().max(e.max.unsigned_abs()) as u64;
    k.narrow = match k.kind {
        // 256 * 256 * |value| with weights 0..256 summing to 256 on each axis
        "resize" => magnitude(&k.x) << 16 < 1 << 31,
        // |a * a_mul| + |b * b_mul| + 2^(shift - 1), with b a code or the scalar
        "add" => {
            let b = if k.binary.side == "scalar" {
                k.binary.scalar.unsigned_abs() as u64
            } else {
                magnitude(&k.binary.b)
            };
            let bound = magnitude(&k.x) * k.binary.a_mul.unsigned_abs() as u64
                + b * k.binary.b_mul.unsigned_abs() as u64
                + (1u64 << k.binary.add_shift.saturating_sub(1).min(40));
            k.binary.add_shift <= 31 && bound < 1 << 31
        }
        _ => false,
    };
    k
}

/// The output columns whose whole window (kw taps, dilated) lies inside [0, w): from the first
/// with ox * sx >= pl to the last with ox * sx - pl + (kw - 1) * dx <= w - 1; empty as [0, 0).
fn inside_columns(k: &KernelCtx) -> [usize; 2] {
    let lo = k.window.pl.div_ceil(k.window.sx);
    let reach = (k.window.kw - 1) * k.window.dx;
    if k.w + k.window.pl < reach + 1 {
        return [0, 0];
    }
    let hi = ((k.w - 1 + k.window.pl - reach) / k.window.sx + 1).min(k.ow);
    if hi <= lo { [0, 0] } else { [lo, hi] }
}
