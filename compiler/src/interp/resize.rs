//! Resize (and Upsample, which import maps onto it) in f32, following the ONNX specification:
//! each output coordinate is mapped back to the input by the coordinate mode, then read by nearest
//! rounding or by linear interpolation between the two neighbours (clamped at the borders).
//! Multilinear interpolation is done one axis at a time, which is the same computation.

use crate::ir::{CoordMode, NearestMode, ResizeMode, Tensor, numel};

/// The input coordinate an output coordinate maps to along one axis.
pub fn source_coord(
    coord: CoordMode,
    out_pos: usize,
    scale: f32,
    len_in: usize,
    len_out: usize,
) -> f32 {
    let x = out_pos as f32;
    match coord {
        CoordMode::HalfPixel => (x + 0.5) / scale - 0.5,
        CoordMode::PytorchHalfPixel => {
            if len_out > 1 {
                (x + 0.5) / scale - 0.5
            } else {
                0.0
            }
        }
        CoordMode::Asymmetric => x / scale,
        CoordMode::AlignCorners => {
            if len_out == 1 {
                0.0
            } else {
                x * (len_in as f32 - 1.0) / (len_out as f32 - 1.0)
            }
        }
    }
}

fn nearest_index(mode: NearestMode, x: f32, len_in: usize) -> usize {
    let r = match mode {
        NearestMode::RoundPreferFloor => {
            if x.fract() == 0.5 {
                x.floor()
            } else {
                x.round()
            }
        }
        NearestMode::RoundPreferCeil => {
            if x.fract() == 0.5 {
                x.ceil()
            } else {
                x.round()
            }
        }
        NearestMode::Floor => x.floor(),
        NearestMode::Ceil => x.ceil(),
    };
    r.clamp(0.0, len_in as f32 - 1.0) as usize
}

/// The taps (input index, weight) output position `o` on an axis combines.
pub fn tap(
    mode: ResizeMode,
    coord: CoordMode,
    nearest: NearestMode,
    scale: f32,
    len_in: usize,
    len_out: usize,
    o: usize,
) -> [(usize, f32); 2] {
    let x = source_coord(coord, o, scale, len_in, len_out);
    match mode {
        ResizeMode::Nearest => [(nearest_index(nearest, x, len_in), 1.0), (0, 0.0)],
        ResizeMode::Linear => {
            let x = x.clamp(0.0, len_in as f32 - 1.0);
            let i0 = x.floor() as usize;
            let i1 = (i0 + 1).min(len_in - 1);
            let w = x - i0 as f32;
            [(i0, 1.0 - w), (i1, w)]
        }
    }
}

/// Resizes `x` to `out_shape` with per-axis `scales` (from shape inference).
pub fn resize(
    x: &Tensor,
    mode: ResizeMode,
    coord: CoordMode,
    nearest: NearestMode,
    scales: &[f32],
    out_shape: &[usize],
) -> Tensor {
    let mut cur = x.to_f32_vec();
    if cur.is_empty() || crate::ir::numel(out_shape) == 0 {
        return Tensor::f32(out_shape.to_vec(), vec![0.0; numel(out_shape)]);
    }
    let mut shape = x.shape.clone();
    for axis in 0..shape.len() {
        if shape[axis] == out_shape[axis] && (scales[axis] - 1.0).abs() < f32::EPSILON {
            continue;
        }
        let (len_in, len_out) = (shape[axis], out_shape[axis]);
        let outer = numel(&shape[..axis]);
        let inner = numel(&shape[axis + 1..]);
        let mut next = vec![0f32; outer * len_out * inner];
        // the taps of every output position along the axis, computed once
        let taps: Vec<[(usize, f32); 2]> = (0..len_out)
            .map(|p| tap(mode, coord, nearest, scales[axis], len_in, len_out, p))
            .collect();
        for o in 0..outer {
            let src = &cur[o * len_in * inner..][..len_in * inner];
            let dst = &mut next[o * len_out * inner..][..len_out * inner];
            for (p, t) in taps.iter().enumerate() {
                let d = &mut dst[p * inner..][..inner];
                let (a, b) = (
                    &src[t[0].0 * inner..][..inner],
                    &src[t[1].0 * inner..][..inner],
                );
                for j in 0..inner {
                    d[j] = if t[1].1 == 0.0 {
                        a[j] * t[0].1
                    } else {
                        a[j] * t[0].1 + b[j] * t[1].1
                    };
                }
            }
        }
        cur = next;
        shape[axis] = len_out;
    }
    Tensor::f32(out_shape.to_vec(), cur)
}
