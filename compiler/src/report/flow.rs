//! Optical-flow accuracy: Middlebury `.flo` files and the end-point error of a network's flow
//! output, measured as `../shared/README.md` defines it for NanoFlowNet: upsample the output by 4
//! (bilinear), divide by 4.6 (the output unit in pixels), and average the end-point error over
//! pixels at least 8 px from the border.

use std::path::Path;

use crate::error::{Error, Result};
use crate::ir::{CoordMode, NearestMode, ResizeMode, Tensor};

/// Output units per pixel of NanoFlowNet's flow.
pub const FLOW_UNIT: f64 = 4.6;
/// Pixels excluded at each border.
pub const BORDER: usize = 8;

/// A dense flow field in pixels, (u, v) per pixel.
pub struct Flow {
    /// columns
    pub width: usize,
    /// rows
    pub height: usize,
    /// u, v interleaved, row-major
    pub uv: Vec<f32>,
}

/// Reads a Middlebury .flo file.
pub fn read_flo(path: &Path) -> Result<Flow> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |m: &str| Error::Data {
        path: path.into(),
        msg: m.to_string(),
    };
    if b.len() < 12 || &b[..4] != b"PIEH" {
        return Err(bad("not a .flo file (magic PIEH)"));
    }
    let w = i32::from_le_bytes([b[4], b[5], b[6], b[7]]);
    let h = i32::from_le_bytes([b[8], b[9], b[10], b[11]]);
    if !(1..=1 << 14).contains(&w) || !(1..=1 << 14).contains(&h) {
        return Err(bad("bad .flo size"));
    }
    let (w, h) = (w as usize, h as usize);
    if b.len() != 12 + w * h * 8 {
        return Err(bad("truncated .flo data"));
    }
    let uv = b[12..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Flow {
        width: w,
        height: h,
        uv,
    })
}

/// The network output `[1, 2, h, w]` as a flow field in pixels of a `width` x `height` frame.
pub fn to_pixels(out: &Tensor, width: usize, height: usize) -> Result<Flow> {
    let s = &out.shape;
    if s.len() != 4
        || s[0] != 1
        || s[1] != 2
        || !width.is_multiple_of(s[3])
        || !height.is_multiple_of(s[2])
    {
        return Err(Error::Usage(format!(
            "a flow output must be [1, 2, H, W] dividing {width}x{height}; got {s:?}"
        )));
    }
    let scales = [1.0, 1.0, (height / s[2]) as f32, (width / s[3]) as f32];
    let inputs = [Some(out), None, None, None];
    let mut up_shape = s.clone();
    up_shape[2] = height;
    up_shape[3] = width;
    let up = crate::interp::eval(
        &crate::ir::Op::Resize {
            mode: ResizeMode::Linear,
            coord: CoordMode::HalfPixel,
            nearest: NearestMode::RoundPreferFloor,
        },
        &[
            inputs[0],
            inputs[1],
            Some(&Tensor::f32(vec![4], scales.to_vec())),
            inputs[3],
        ],
    )
    .map_err(Error::Usage)?
    .remove(0);
    let v = up.to_f32_vec();
    let n = width * height;
    let uv = (0..n)
        .flat_map(|i| {
            [
                (v[i] as f64 / FLOW_UNIT) as f32,
                (v[n + i] as f64 / FLOW_UNIT) as f32,
            ]
        })
        .collect();
    Ok(Flow { width, height, uv })
}

/// Mean end-point error (pixels) of `flow` against `truth`, at least BORDER px from the border.
pub fn epe(flow: &Flow, truth: &Flow) -> Result<f64> {
    if (flow.width, flow.height) != (truth.width, truth.height) {
        return Err(Error::Usage("flow fields differ in size".into()));
    }
    let (mut sum, mut n) = (0f64, 0usize);
    for y in BORDER..flow.height.saturating_sub(BORDER) {
        for x in BORDER..flow.width.saturating_sub(BORDER) {
            let i = 2 * (y * flow.width + x);
            let du = (flow.uv[i] - truth.uv[i]) as f64;
            let dv = (flow.uv[i + 1] - truth.uv[i + 1]) as f64;
            sum += (du * du + dv * dv).sqrt();
            n += 1;
        }
    }
    Ok(sum / n.max(1) as f64)
}
