//! Spatial resize of NCHW tensors in fixed point: per output row and column, two source taps
//! and the weight of the second (`quant::interp::resize_taps`, shared with the interpreter).

use super::{channelwise, dims, elements};
use crate::emit::kernel::KernelCtx;
use crate::error::Result;
use crate::ir::{CoordMode, NearestMode, ResizeMode, Tensor};
use crate::plan::tile::{Geometry, RowMap};
use crate::quant::interp::resize_taps;
use crate::quant::qgraph::{QGraph, QLayer, QOp};
use crate::quant::quantize::NodeCtx;
use crate::target::KernelClass;
use serde::Serialize;

/// Whether the kernels can resize this layer: H and W only, of a 4-D tensor.
pub fn check(q: &QGraph, layer: &QLayer) -> Result<(), String> {
    let (x, y) = (&q.tensors[layer.inputs[0]], &q.tensors[layer.output]);
    match &layer.op {
        QOp::Resize { scales, .. }
            if scales.len() == 4 && dims(&x.shape)[0] == dims(&y.shape)[0] =>
        {
            Ok(())
        }
        _ => Err("supports spatial resizing of NCHW tensors only".into()),
    }
}

/// The tiler's view: an output row reads the rows around its source row.
pub fn geometry(q: &QGraph, layer: &QLayer) -> Geometry {
    let QOp::Resize { scales, .. } = &layer.op else {
        unreachable!("classified as a resize");
    };
    let work = elements(&q.tensors[layer.output].shape);
    let factor = scales[2].round().max(1.0) as usize;
    channelwise(
        q,
        layer,
        (KernelClass::Resize, RowMap::Upsample { factor }),
        0,
        work,
    )
}

/// The kernel's constants: the taps of every output row and column.
pub fn kernel(k: &mut KernelCtx, q: &QGraph, layer: &QLayer) {
    let QOp::Resize {
        mode,
        coord,
        nearest,
        scales,
    } = &layer.op
    else {
        return;
    };
    let [_, h, w] = dims(&q.tensors[layer.inputs[0]].shape);
    let [_, oh, ow] = dims(&q.tensors[layer.output].shape);
    let taps = |s: f32, n_in: usize, n_out: usize| -> Vec<[i64; 3]> {
        resize_taps(*mode, *coord, *nearest, s, n_in, n_out)
            .into_iter()
            .map(|(a, b, w)| [a as i64, b as i64, w as i64])
            .collect()
    };
    k.kind = "resize";
    k.resize.taps_y = taps(scales[2], h, oh);
    k.resize.taps_x = taps(scales[3], w, ow);
    k.resize.periodic = periodic(&k.resize.taps_x, w);
    // 8-bit codes in and out of one type: the clamp of a blend (weights summing to 2^16) is
    // then a no-op, which the GAP8 form relies on
    let bytes = matches!(k.x.t, "u8" | "i8") && k.y.t == k.x.t;
    k.resize.dots = bytes
        .then(|| dots(&k.resize.taps_x, &k.resize.taps_y, w))
        .flatten();
}

/// The GAP8 form of a x2 upscale (bilinear or nearest) over 8-bit codes: each output row in
/// turns of four outputs from column 0, each turn from one word (four codes) of each of the
/// row's two input rows and per output one 4-way product per input row (`pv.dotusp.b` then
/// `pv.sdotusp.b`, or the signed pair) with its weights in the word's byte positions, a
/// rounding shift and one word store for the four. The first and the last turn (the edges,
/// whose taps repeat a column) have weights of their own; the turns between share theirs, the
/// word advancing two columns a turn. The outputs past the last whole turn take the taps.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dots {
    /// turns of a row (at least 3), at output columns 0, 4, ...
    pub turns: usize,
    /// the input column of the first turn's word
    pub first: usize,
    /// that of the second turn's (turn g's, up to the last but one, is `inner + 2 (g - 1)`)
    pub inner: usize,
    /// that of the last turn's
    pub last: usize,
    /// the rounding shift of the sums (16 less the weights' common power of two)
    pub shift: u32,
    /// per distinct row blend: the weight words of the first, an inner and the last turn,
    /// each of its outputs 0..4 for input row 0 then row 1 (as the kernel's uint32 constants)
    pub sets: Vec<[u32; 24]>,
    /// per output row, its set
    pub row_set: Vec<usize>,
}

/// A turn's four outputs relative to its word: per output, the byte positions of its two taps
/// and the weight of the second.
type Turn = [[i64; 3]; 4];

/// The turn at output column `ox`: the input column its word starts at (the first tap's, or
/// less where the word would leave the `w` columns) and its taps relative to it, if its four
/// outputs lie in `taps` and their taps in one word.
fn turn_at(taps: &[[i64; 3]], ox: usize, w: usize) -> Option<(i64, Turn)> {
    let t = taps.get(ox..ox + 4)?;
    let lowest = t.iter().map(|tap| tap[0].min(tap[1])).min()?;
    let c = lowest.min(w as i64 - 4);
    let mut rel = [[0; 3]; 4];
    for (r, tap) in rel.iter_mut().zip(t) {
        *r = [tap[0] - c, tap[1] - c, tap[2]];
        if !(0..4).contains(&r[0]) || !(0..4).contains(&r[1]) {
            return None;
        }
    }
    (c >= 0).then_some((c, rel))
}

/// The [`Dots`] form of a resize with column taps `taps_x` over `w` input columns and row taps
/// `taps_y`, if it has one: at least three whole turns, those between the first and the last
/// alike (a x2 upscale), and every weight, reduced by the common power of two, a signed byte.
pub fn dots(taps_x: &[[i64; 3]], taps_y: &[[i64; 3]], w: usize) -> Option<Dots> {
    let turns = taps_x.len() / 4;
    if turns < 3 {
        return None;
    }
    let all: Vec<(i64, Turn)> = (0..turns)
        .map(|g| turn_at(taps_x, 4 * g, w))
        .collect::<Option<_>>()?;
    let (inner, inner_turn) = all[1];
    if (1..turns - 1).any(|g| all[g] != (inner + 2 * (g as i64 - 1), inner_turn)) {
        return None;
    }
    let kinds = [all[0].1, inner_turn, all[turns - 1].1];
    // the distinct row blends (by the second row's weight), in order of first use
    let mut blends: Vec<i64> = Vec::new();
    let row_set = taps_y
        .iter()
        .map(|&[_, _, wy1]| {
            blends.iter().position(|&b| b == wy1).unwrap_or_else(|| {
                blends.push(wy1);
                blends.len() - 1
            })
        })
        .collect();
    // per blend, the 24 words' bytes at full weight (256 x 256 = 2^16)
    let full: Vec<[[i64; 4]; 24]> = blends
        .iter()
        .map(|&wy1| {
            let mut words = [[0i64; 4]; 24];
            for (t, turn) in kinds.iter().enumerate() {
                for (k, &[a, b, wx1]) in turn.iter().enumerate() {
                    for (r, wy) in [256 - wy1, wy1].into_iter().enumerate() {
                        words[8 * t + 2 * k + r][a as usize] += wy * (256 - wx1);
                        words[8 * t + 2 * k + r][b as usize] += wy * wx1;
                    }
                }
            }
            words
        })
        .collect();
    let values = || full.iter().flatten().flatten().copied();
    let zeros = values()
        .filter(|&v| v != 0)
        .map(|v| v.trailing_zeros())
        .min()
        .unwrap_or(0)
        .min(15);
    if values().any(|v| !(0..=127).contains(&(v >> zeros))) {
        return None;
    }
    let sets = full
        .iter()
        .map(|words| {
            words.map(|bytes| {
                bytes
                    .iter()
                    .enumerate()
                    .map(|(i, &v)| ((v >> zeros) as u32) << (8 * i))
                    .sum()
            })
        })
        .collect();
    Some(Dots {
        turns,
        first: all[0].0 as usize,
        inner: inner as usize,
        last: all[turns - 1].0 as usize,
        shift: 16 - zeros,
        sets,
        row_set,
    })
}

/// A run of output columns whose taps repeat with the period of an integer upscale: output
/// `lo + g * period + p` (for `g` in `0..groups`) reads input columns `first + g + phases[p][0]`
/// and `first + g + phases[p][1]` (each offset 0 or 1) with the weight `phases[p][2]` on the
/// second. The kernel then blends each input column's two rows once and uses the phases'
/// weights as constants, instead of loading three taps per output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Periodic {
    /// the first output column of the run
    pub lo: usize,
    /// one past its last (`lo + groups * period`)
    pub hi: usize,
    /// outputs per input column
    pub period: usize,
    /// the input column of the run's first group
    pub first: i64,
    /// per phase: the offsets of its two taps from the group's column, and the weight
    pub phases: Vec<[i64; 3]>,
    /// per phase, the kernel's arithmetic: the two weights and the rounding shift, reduced by
    /// their common power of two (weights 192 and 64 of 256 on both axes' 2^16 are 3 and 1
    /// with shift 10: the same rounded quotient, smaller constants)
    pub reduced: Vec<[i64; 3]>,
}

/// The weights `256 - w` and `w` of a blend whose sum is shifted right by 16 (the two axes'
/// 8 bits each), divided by their largest common power of two, and the shift less its log.
fn reduced(w: i64) -> [i64; 3] {
    let (a, b) = (256 - w, w);
    let zeros = (a | b).trailing_zeros().min(15) as i64;
    [a >> zeros, b >> zeros, 16 - zeros]
}

/// The longest periodic run of `taps` (at least two groups), if the axis, `n_in` input columns
/// to `taps.len()` outputs, is an integer upscale whose taps have one.
pub fn periodic(taps: &[[i64; 3]], n_in: usize) -> Option<Periodic> {
    let n = taps.len();
    if n_in < 2 || !n.is_multiple_of(n_in) || n / n_in < 2 {
        return None;
    }
    let period = n / n_in;
    // a run starts within the first period (n >= 2 * period, so its first group is whole)
    (0..period)
        .filter_map(|lo| {
            let first = taps[lo][0];
            let phases: Vec<[i64; 3]> = taps[lo..lo + period]
                .iter()
                .map(|t| [t[0] - first, t[1] - first, t[2]])
                .collect();
            if phases
                .iter()
                .any(|p| !(0..=1).contains(&p[0]) || !(0..=1).contains(&p[1]))
            {
                return None;
            }
            let groups = (0..)
                .take_while(|&g: &usize| {
                    let start = lo + g * period;
                    start + period <= n
                        && (0..period).all(|p| {
                            let [a, b, wt] = phases[p];
                            taps[start + p] == [first + g as i64 + a, first + g as i64 + b, wt]
                        })
                })
                .count();
            (groups >= 2).then(|| Periodic {
                lo,
                hi: lo + groups * period,
                period,
                first,
                reduced: phases.iter().map(|p| reduced(p[2])).collect(),
                phases,
            })
        })
        .max_by_key(|p| (p.hi - p.lo, std::cmp::Reverse(p.lo)))
}

/// Quantizes a Resize of H and W (same scale in and out): its per-axis scale factors.
pub fn quantize(
    c: &NodeCtx,
    mode: ResizeMode,
    coord: CoordMode,
    nearest: NearestMode,
) -> Result<QOp> {
    let xs = c.shape(c.input(0)?);
    let os = c.shape(c.out());
    if xs[..xs.len() - 2] != os[..os.len() - 2] || xs.len() != 4 {
        return Err(c.err("only Resize of H and W of a 4-D tensor can be quantized"));
    }
    let scales: Vec<f32> = (0..4).map(|a| os[a] as f32 / xs[a] as f32).collect();
    let given = c
        .constant(2)
        .map(Tensor::to_f32_vec)
        .filter(|s| s.len() == 4)
        .unwrap_or(scales);
    Ok(QOp::Resize {
        mode,
        coord,
        nearest,
        scales: given,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn taps(mode: ResizeMode, coord: CoordMode, n_in: usize, n_out: usize) -> Vec<[i64; 3]> {
        let s = n_out as f32 / n_in as f32;
        resize_taps(mode, coord, NearestMode::Floor, s, n_in, n_out)
            .into_iter()
            .map(|(a, b, w)| [a as i64, b as i64, w as i64])
            .collect()
    }

    /// Every column of a run is the taps' own: the run reproduces the table it replaces.
    fn reproduces(t: &[[i64; 3]], p: &Periodic) {
        for ox in p.lo..p.hi {
            let (g, ph) = ((ox - p.lo) / p.period, (ox - p.lo) % p.period);
            let [a, b, w] = p.phases[ph];
            let col = p.first + g as i64;
            assert_eq!(t[ox], [col + a, col + b, w], "column {ox}");
        }
    }

    /// x2 half-pixel bilinear (NanoFlowNet's): all columns but the two edges, weights 1/4, 3/4.
    #[test]
    fn half_pixel_x2_is_periodic_inside_its_edges() {
        let t = taps(ResizeMode::Linear, CoordMode::HalfPixel, 20, 40);
        let p = periodic(&t, 20).expect("periodic");
        assert_eq!((p.lo, p.hi, p.period, p.first), (1, 39, 2, 0));
        assert_eq!(p.phases, vec![[0, 1, 64], [0, 1, 192]]);
        assert_eq!(p.reduced, vec![[3, 1, 10], [1, 3, 10]]);
        reproduces(&t, &p);
    }

    /// The GAP8 turns of x2 half-pixel bilinear: the whole row (5 turns of 4 for 10 input
    /// columns), the first turn's word at column 0, the inner ones' from column 1, the last's at
    /// w - 4; weights 1, 3 (of 4) on each axis: products 1, 3, 9 of 16 inside, 4, 12 on the
    /// edge rows (whose two taps are one row), 3 row blends. Every output of every turn and row
    /// is the taps' sum, rounded alike.
    #[test]
    fn half_pixel_x2_turns() {
        let t = taps(ResizeMode::Linear, CoordMode::HalfPixel, 10, 20);
        let ty = taps(ResizeMode::Linear, CoordMode::HalfPixel, 7, 14);
        let d = dots(&t, &ty, 10).expect("x2 bilinear has turns");
        assert_eq!(
            (d.turns, d.first, d.inner, d.last, d.shift),
            (5, 0, 1, 6, 4)
        );
        assert_eq!((d.sets.len(), d.row_set.len()), (3, 14));
        // an inside row (oy = 1: rows 0 and 1 at 3/4, 1/4), an inner turn's output 0 (ox = 4:
        // columns 1, 2 at 1/4, 3/4 = bytes 0 and 1 of the word from column 1)
        let set = &d.sets[d.row_set[1]];
        assert_eq!((set[8], set[9]), (3 | 9 << 8, 1 | 3 << 8));
        let (x0, x1): (Vec<i64>, Vec<i64>) = (
            (0..10).map(|i| i * 23 % 256).collect(),
            (0..10).map(|i| 255 - i * 41 % 256).collect(),
        );
        for (oy, &[_, _, wy1]) in ty.iter().enumerate() {
            let set = &d.sets[d.row_set[oy]];
            for g in 0..d.turns {
                let (kind, c) = match g {
                    0 => (0, d.first),
                    _ if g == d.turns - 1 => (2, d.last),
                    _ => (1, d.inner + 2 * (g - 1)),
                };
                for k in 0..4 {
                    let [a, b, wx1] = t[4 * g + k];
                    let (a, b) = (a as usize, b as usize);
                    let full = (256 - wy1) * ((256 - wx1) * x0[a] + wx1 * x0[b])
                        + wy1 * ((256 - wx1) * x1[a] + wx1 * x1[b]);
                    let dot = |word: u32, x: &[i64]| -> i64 {
                        (0..4)
                            .map(|i| (word >> (8 * i) & 0xff) as i64 * x[c + i])
                            .sum()
                    };
                    let words = (set[8 * kind + 2 * k], set[8 * kind + 2 * k + 1]);
                    let sum = dot(words.0, &x0) + dot(words.1, &x1);
                    assert_eq!(
                        (sum + (1 << (d.shift - 1))) >> d.shift,
                        (full + (1 << 15)) >> 16,
                        "row {oy}, column {}",
                        4 * g + k
                    );
                    // a blend: the weights sum to 2^shift, so the clamp is a no-op
                    let bytes = |w: u32| w.to_le_bytes().iter().map(|&b| b as i64).sum::<i64>();
                    assert_eq!(bytes(words.0) + bytes(words.1), 1 << d.shift);
                }
            }
        }
    }

    /// Asymmetric bilinear and nearest x2 have turns; align-corners and x3 do not.
    #[test]
    fn which_upscales_have_turns() {
        let n = taps(ResizeMode::Nearest, CoordMode::HalfPixel, 10, 20);
        assert!(dots(&n, &n, 10).is_some(), "nearest x2: weights 0 and 1");
        let a = taps(ResizeMode::Linear, CoordMode::Asymmetric, 7, 14);
        assert!(dots(&a, &a, 7).is_some(), "asymmetric x2");
        let c = taps(ResizeMode::Linear, CoordMode::AlignCorners, 7, 14);
        assert!(dots(&c, &c, 7).is_none());
        // x3: the word would advance 3 columns every 4 outputs, not 2
        let n3 = taps(ResizeMode::Nearest, CoordMode::Asymmetric, 8, 24);
        assert!(dots(&n3, &n3, 8).is_none(), "x3");
        let narrow = taps(ResizeMode::Linear, CoordMode::HalfPixel, 5, 10);
        assert!(dots(&narrow, &narrow, 5).is_none(), "two whole turns only");
    }

    /// The reduced blend rounds every sum the kernel can see exactly as the full one does.
    #[test]
    fn reduced_weights_round_alike() {
        for w in [0, 1, 64, 96, 128, 192, 255] {
            let [a, b, s] = reduced(w);
            for (va, vb) in [
                (0, 0),
                (255 * 256, 0),
                (-128 * 256, 127 * 256),
                (37, -1000),
                (-65280, -1),
            ] {
                let full = ((256 - w) * va + w * vb + (1 << 15)) >> 16;
                assert_eq!(
                    (a * va + b * vb + (1 << (s - 1))) >> s,
                    full,
                    "w {w}, {va}, {vb}"
                );
            }
        }
        assert_eq!(reduced(0), [1, 0, 8]);
        assert_eq!(reduced(128), [1, 1, 9]);
    }

    /// Asymmetric x2 and nearest (floor) x3 are periodic from column 0; align_corners (a non-integer
    /// source step) and a downscale are not.
    #[test]
    fn other_modes() {
        let t = taps(ResizeMode::Linear, CoordMode::Asymmetric, 7, 14);
        let p = periodic(&t, 7).expect("asymmetric x2");
        assert_eq!(p.lo, 0);
        reproduces(&t, &p);
        let t = taps(ResizeMode::Nearest, CoordMode::Asymmetric, 5, 15);
        let p = periodic(&t, 5).expect("nearest x3");
        assert_eq!((p.period, p.hi - p.lo), (3, 15));
        reproduces(&t, &p);
        assert_eq!(
            periodic(&taps(ResizeMode::Linear, CoordMode::AlignCorners, 7, 14), 7),
            None
        );
        assert_eq!(
            periodic(&taps(ResizeMode::Linear, CoordMode::HalfPixel, 14, 7), 14),
            None
        );
    }
}
