//! The constants of one layer's kernel function, as the template prints them: geometry, types,
//! clamps, multipliers, tables. Every number the C uses comes from here (and so from the
//! quantized graph and the plan); the template only loops and prints.

use serde::Serialize;

use crate::ir::Window;
use crate::ops::Family;
use crate::quant::qgraph::{QGraph, QLayer, QType};

/// A tensor element type as the kernel helpers name it (`nfc_ld_i8`, ...).
#[derive(Clone, Debug, Serialize)]
pub struct ElemType {
    /// helper suffix: i8, u8, i16
    pub t: &'static str,
    /// smallest code
    pub min: i32,
    /// largest code
    pub max: i32,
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
        }
    }
}

/// Everything a layer's kernel needs; fields an operator does not use are zero or empty.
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
    /// second operand element type (mul/add), else the input's
    pub b: ElemType,
    /// input width and height
    pub w: usize,
    /// input height
    pub h: usize,
    /// output width
    pub ow: usize,
    /// kernel height, width, and their product
    pub kh: usize,
    /// kernel width
    pub kw: usize,
    /// kh * kw
    pub kk: usize,
    /// strides
    pub sy: usize,
    /// stride along W
    pub sx: usize,
    /// dilations
    pub dy: usize,
    /// dilation along W
    pub dx: usize,
    /// pads: top, left, bottom, right
    pub pt: usize,
    /// left pad
    pub pl: usize,
    /// bottom pad
    pub pb: usize,
    /// right pad
    pub pr: usize,
    /// conv: one input channel per output channel (depthwise)
    pub channelwise: bool,
    /// conv: dense 1x1, stride 1, no padding (a dot product over the input channels per pixel;
    /// int8 and uint8 inputs use the 4-way dot product)
    pub pointwise: bool,
    /// max pool (else average)
    pub max: bool,
    /// average pool divides by the padded window
    pub count_include_pad: bool,
    /// output clamp
    pub lo: i32,
    /// output clamp upper bound
    pub hi: i32,
    /// one multiplier and shift (gap, requant, mul), or the per-count tables (avg pool)
    pub mult: Vec<i32>,
    /// shifts matching `mult`
    pub shift: Vec<u32>,
    /// add: factors and shift
    pub a_mul: i32,
    /// add: factor of the second operand
    pub b_mul: i32,
    /// add: common shift
    pub add_shift: u32,
    /// mul/add second operand: "full" (same shape, next to the input), "channel" (one per
    /// channel, with the constants) or "scalar" (one constant)
    pub side: &'static str,
    /// the scalar second operand
    pub scalar: i32,
    /// lut: the table, indexed by code - x.min
    pub table: Vec<i32>,
    /// resize: per output row (y0, y1, weight of y1), per output column likewise
    pub taps_y: Vec<[i64; 3]>,
    /// resize taps along W
    pub taps_x: Vec<[i64; 3]>,
    /// conv/pool: the output columns [ox_lo, ox_hi) whose window lies inside the input's width
    /// (the kernels run them without bounds checks)
    pub ox_lo: usize,
    /// end of the inside columns
    pub ox_hi: usize,
    /// conv/pool: the window is small enough (at most 25 taps) to be written out tap by tap
    pub unroll: bool,
    /// resize/add: the arithmetic fits 32 bits for these element types and factors
    pub narrow: bool,
    /// conv: every channel's requantization shift is above 32 (the high word of the product is
    /// all it needs)
    pub high_shift: bool,
    /// conv: no tile of the schedule splits the input channels, so no partial sums are kept
    /// (set by the emitter from the schedule)
    pub single_pass: bool,
}

impl KernelCtx {
    /// The kernel class measurements are grouped by: "1x1 conv", "3x3 depthwise", "3x3 conv",
    /// "3x3 avg pool", "2x2 max pool", "global avg pool", "resize", "requant", "table", "mul",
    /// "add", or "none" (aliasing layers).
    pub fn class(&self) -> String {
        match self.kind {
            "conv" if self.pointwise => "1x1 conv".into(),
            "conv" if self.channelwise => format!("{}x{} depthwise", self.kh, self.kw),
            "conv" => format!("{}x{} conv", self.kh, self.kw),
            "pool" if self.max => format!("{}x{} max pool", self.kh, self.kw),
            "pool" => format!("{}x{} avg pool", self.kh, self.kw),
            "gap" => "global avg pool".into(),
            "requant" | "clamp" => "requant".into(),
            "lut" => "table".into(),
            other => other.into(),
        }
    }
}

impl KernelCtx {
    /// Sets the window fields: kernel size, strides, dilations and pads.
    pub fn set_window(&mut self, win: &Window, kh: usize, kw: usize) {
        self.kh = kh;
        self.kw = kw;
        self.kk = kh * kw;
        [self.sy, self.sx] = win.strides;
        [self.dy, self.dx] = win.dilations;
        [self.pt, self.pl, self.pb, self.pr] = win.pads;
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
        x: x.qtype.into(),
        y: y.qtype.into(),
        b: x.qtype.into(),
        w,
        h,
        ow,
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
        channelwise: false,
        pointwise: false,
        max: false,
        count_include_pad: false,
        lo: y.qtype.min(),
        hi: y.qtype.max(),
        mult: vec![],
        shift: vec![],
        a_mul: 0,
        b_mul: 0,
        add_shift: 1,
        side: "none",
        scalar: 0,
        table: vec![],
        taps_y: vec![],
        taps_x: vec![],
        ox_lo: 0,
        ox_hi: 0,
        unroll: false,
        narrow: false,
        high_shift: false,
        single_pass: false,
    };
    match *family {
        Family::Conv(form) => crate::ops::conv::kernel(&mut k, &l.op, form),
        Family::Pool(_) | Family::GlobalAvgPool => crate::ops::pool::kernel(&mut k, &l.op),
        Family::Unary(_) => crate::ops::unary::kernel(&mut k, &l.op),
        Family::Binary(form) => crate::ops::binary::kernel(&mut k, q, l, form),
        Family::Resize => crate::ops::resize::kernel(&mut k, q, l),
        Family::Alias(_) => return k,
    }
    if matches!(k.kind, "conv" | "pool") {
        [k.ox_lo, k.ox_hi] = inside_columns(&k);
        k.unroll = k.kk <= 25;
    }
    let magnitude = |e: &ElemType| e.min.unsigned_abs().max(e.max.unsigned_abs()) as u64;
    k.narrow = match k.kind {
        // 256 * 256 * |value| with weights 0..256 summing to 256 on each axis
        "resize" => magnitude(&k.x) << 16 < 1 << 31,
        // |a * a_mul| + |b * b_mul| + 2^(shift - 1), with b a code or the scalar
        "add" => {
            let b = if k.side == "scalar" {
                k.scalar.unsigned_abs() as u64
            } else {
                magnitude(&k.b)
            };
            let bound = magnitude(&k.x) * k.a_mul.unsigned_abs() as u64
                + b * k.b_mul.unsigned_abs() as u64
                + (1u64 << k.add_shift.saturating_sub(1).min(40));
            k.add_shift <= 31 && bound < 1 << 31
        }
        _ => false,
    };
    k
}

/// The output columns whose whole window (kw taps, dilated) lies inside [0, w): from the first
/// with ox * sx >= pl to the last with ox * sx - pl + (kw - 1) * dx <= w - 1; empty as [0, 0).
fn inside_columns(k: &KernelCtx) -> [usize; 2] {
    let lo = k.pl.div_ceil(k.sx);
    let reach = (k.kw - 1) * k.dx;
    if k.w + k.pl < reach + 1 {
        return [0, 0];
    }
    let hi = ((k.w - 1 + k.pl - reach) / k.sx + 1).min(k.ow);
    if hi <= lo { [0, 0] } else { [lo, hi] }
}
