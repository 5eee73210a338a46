//! The constants of one layer's kernel function, as the template prints them: geometry, types,
//! clamps, multipliers, tables. Every number the C uses comes from here (and so from the
//! quantized graph and the plan); the template only loops and prints.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::ir::numel;
use crate::quant::interp::resize_taps;
use crate::quant::qgraph::{QGraph, QLayer, QOp, QType};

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

fn comment_safe(s: &str) -> String {
    s.replace("*/", "* /").replace(['\n', '\r'], " ")
}

/// The kernel constants of layer `index`; an error names a layer form the emitter does not cover.
pub fn kernel(q: &QGraph, index: usize, file: &str) -> Result<KernelCtx> {
    let l: &QLayer = &q.layers[index];
    let x = &q.tensors[l.inputs[0]];
    let y = &q.tensors[l.output];
    let fail = |msg: &str| Error::Codegen {
        file: file.to_string(),
        layer: l.name.clone(),
        op: l.op.name().to_string(),
        msg: msg.to_string(),
    };
    let dims = |s: &[usize]| -> [usize; 3] {
        match *s {
            [1, c, h, w] => [c, h, w],
            [1, c] => [c, 1, 1],
            _ => [0, 0, 0],
        }
    };
    let ([_, h, w], [_, _, ow]) = (dims(&x.shape), dims(&y.shape));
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
    if matches!(l.op, QOp::Concat { .. } | QOp::Reshape) {
        return Ok(k);
    }
    if x.shape.first() != Some(&1) || y.shape.first() != Some(&1) || dims(&x.shape)[0] == 0 {
        return Err(fail("supports batch 1 with NCHW (or [1, C]) tensors only"));
    }
    let mut window = |win: &crate::ir::Window, kh: usize, kw: usize| {
        k.kh = kh;
        k.kw = kw;
        k.kk = kh * kw;
        [k.sy, k.sx] = win.strides;
        [k.dy, k.dx] = win.dilations;
        [k.pt, k.pl, k.pb, k.pr] = win.pads;
    };
    match &l.op {
        QOp::Conv {
            window: win,
            group,
            weight_shape,
            clamp,
            requant,
            ..
        } => {
            k.high_shift = requant.iter().all(|r| r.shift > 32);
            let [m, cg, kh, kw] = *weight_shape;
            window(win, kh, kw);
            let depthwise = *group == m && cg == 1 && *group == dims(&x.shape)[0];
            if *group != 1 && !depthwise {
                return Err(fail(
                    "supports dense and depthwise convolutions, not other groupings",
                ));
            }
            k.kind = "conv";
            k.channelwise = depthwise;
            k.pointwise =
                !depthwise && kh == 1 && kw == 1 && win.strides == [1, 1] && win.pads == [0; 4];
            // the per-channel bias, multiplier and shift live in the weight image
            [k.lo, k.hi] = *clamp;
        }
        QOp::AvgPool {
            window: win,
            count_include_pad,
            requant,
        } => {
            window(win, win.kernel[0], win.kernel[1]);
            k.kind = "pool";
            k.count_include_pad = *count_include_pad;
            k.mult = requant.iter().map(|r| r.multiplier).collect();
            k.shift = requant.iter().map(|r| r.shift).collect();
        }
        QOp::MaxPool { window: win } => {
            window(win, win.kernel[0], win.kernel[1]);
            k.kind = "pool";
            k.max = true;
        }
        QOp::GlobalAvgPool { requant, clamp } => {
            k.kind = "gap";
            k.mult = vec![requant.multiplier];
            k.shift = vec![requant.shift];
            [k.lo, k.hi] = *clamp;
        }
        QOp::Resize {
            mode,
            coord,
            nearest,
            scales,
        } => {
            let [_, oh, ow] = dims(&y.shape);
            let taps = |s: f32, n_in: usize, n_out: usize| -> Vec<[i64; 3]> {
                resize_taps(*mode, *coord, *nearest, s, n_in, n_out)
                    .into_iter()
                    .map(|(a, b, w)| [a as i64, b as i64, w as i64])
                    .collect()
            };
            if scales.len() != 4 || dims(&x.shape)[0] != dims(&y.shape)[0] {
                return Err(fail("supports spatial resizing of NCHW tensors only"));
            }
            k.kind = "resize";
            k.taps_y = taps(scales[2], h, oh);
            k.taps_x = taps(scales[3], w, ow);
        }
        QOp::Lut { table, .. } => {
            k.kind = "lut";
            k.table = table.clone();
        }
        QOp::Clamp { clamp } => {
            k.kind = "clamp";
            [k.lo, k.hi] = *clamp;
        }
        QOp::Requantize { requant, clamp } => {
            k.kind = "requant";
            k.mult = vec![requant.multiplier];
            k.shift = vec![requant.shift];
            [k.lo, k.hi] = *clamp;
        }
        QOp::Mul { clamp, .. } | QOp::Add { clamp, .. } => {
            let b = &q.tensors[l.inputs[1]];
            k.b = b.qtype.into();
            [k.lo, k.hi] = *clamp;
            if x.shape != y.shape {
                return Err(fail("needs the first operand to have the output's shape"));
            }
            let c = dims(&y.shape)[0];
            k.side = if b.shape == y.shape && b.data.is_none() {
                "full"
            } else if b.shape.len() == 4 && b.shape[..2] == [1, c] && b.shape[2..] == [1, 1] {
                "channel"
            } else if numel(&b.shape) == 1 && b.data.is_some() {
                k.scalar = b.data.as_ref().map_or(0, |d| d[0]);
                "scalar"
            } else {
                return Err(fail(
                    "supports a second operand of the output's shape, one value per channel, or one constant",
                ));
            };
            match &l.op {
                QOp::Add { rescale, .. } => {
                    k.kind = "add";
                    k.a_mul = rescale.a_mul;
                    k.b_mul = rescale.b_mul;
                    k.add_shift = rescale.shift;
                }
                QOp::Mul { requant, .. } => {
                    k.kind = "mul";
                    k.mult = vec![requant.multiplier];
                    k.shift = vec![requant.shift];
                }
                _ => {}
            }
        }
        QOp::Concat { .. } | QOp::Reshape => {}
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
    Ok(k)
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
