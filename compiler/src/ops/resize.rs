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
