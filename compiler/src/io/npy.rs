//! NumPy `.npy` files (format 1.0/2.0/3.0, little-endian, C order): float32 and the integer types
//! nfc reads, float32/int8/uint8/int16/int32 it writes.

use std::path::Path;

use crate::error::{Error, Result};
use crate::ir::{Tensor, shape::MAX_ELEMENTS};

const MAGIC: &[u8] = b"\x93NUMPY";

/// Element types nfc writes to .npy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NpyType {
    /// `<f4`
    F32,
    /// `|i1`
    I8,
    /// `|u1`
    U8,
    /// `<i2`
    I16,
    /// `<i4`
    I32,
}

impl NpyType {
    fn descr(self) -> &'static str {
        match self {
            NpyType::F32 => "<f4",
            NpyType::I8 => "|i1",
            NpyType::U8 => "|u1",
            NpyType::I16 => "<i2",
            NpyType::I32 => "<i4",
        }
    }
}

/// Reads a .npy file as a tensor (float types become f32, integer types i64).
pub fn read(path: &Path) -> Result<Tensor> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse(&bytes).map_err(|msg| Error::Data {
        path: path.into(),
        msg,
    })
}

/// Parses .npy bytes.
pub fn parse(bytes: &[u8]) -> Result<Tensor, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a .npy file (bad magic)".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + hlen)
        .ok_or("truncated .npy header")?;
    let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
    let field = |key: &str| -> Result<&str, String> {
        let at = header
            .find(&format!("'{key}'"))
            .ok_or(format!("the .npy header has no '{key}'"))?;
        Ok(header[at + key.len() + 2..]
            .trim_start()
            .trim_start_matches(':')
            .trim_start())
    };
    let descr = field("descr")?;
    let descr = descr
        .get(1..)
        .and_then(|d| d.split('\'').next())
        .ok_or("bad descr")?;
    if field("fortran_order")?.starts_with("True") {
        return Err(
            "Fortran-order arrays are not supported; save with np.ascontiguousarray".into(),
        );
    }
    let shape_txt = field("shape")?;
    let inner = shape_txt
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or("bad shape")?;
    let mut shape = Vec::new();
    for part in inner.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        shape.push(
            part.parse::<usize>()
                .map_err(|_| format!("bad dimension '{part}' in shape"))?,
        );
    }
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= MAX_ELEMENTS)
        .ok_or("the array is too large")?;
    let data = &bytes[start + hlen..];
    let width = match &descr[1..] {
        "f4" | "i4" | "u4" => 4,
        "f8" | "i8" | "u8" => 8,
        "i2" | "u2" => 2,
        "i1" | "u1" | "b1" => 1,
        _ => {
            return Err(format!(
                "unsupported dtype '{descr}' (use float32 or an integer type)"
            ));
        }
    };
    if descr.starts_with('>') && width > 1 {
        return Err("big-endian arrays are not supported".into());
    }
    if data.len() != n * width {
        return Err(format!(
            "the data holds {} bytes, the shape {shape:?} needs {}",
            data.len(),
            n * width
        ));
    }
    let c = data.chunks_exact(width);
    Ok(match &descr[1..] {
        "f4" => Tensor::f32(
            shape,
            c.map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        ),
        "f8" => Tensor::f32(
            shape,
            c.map(|b| f64::from_le_bytes(b.try_into().unwrap_or_default()) as f32)
                .collect(),
        ),
        "i4" => Tensor::i64(
            shape,
            c.map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64)
                .collect(),
        ),
        "u4" => Tensor::i64(
            shape,
            c.map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64)
                .collect(),
        ),
        "i8" => Tensor::i64(
            shape,
            c.map(|b| i64::from_le_bytes(b.try_into().unwrap_or_default()))
                .collect(),
        ),
        "u8" => Tensor::i64(
            shape,
            c.map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()) as i64)
                .collect(),
        ),
        "i2" => Tensor::i64(
            shape,
            c.map(|b| i16::from_le_bytes([b[0], b[1]]) as i64).collect(),
        ),
        "u2" => Tensor::i64(
            shape,
            c.map(|b| u16::from_le_bytes([b[0], b[1]]) as i64).collect(),
        ),
        "i1" => Tensor::i64(shape, c.map(|b| b[0] as i8 as i64).collect()),
        _ => Tensor::i64(shape, c.map(|b| b[0] as i64).collect()),
    })
}

/// Serializes elements (already converted to little-endian bytes) as .npy version 1.0.
pub fn encode(shape: &[usize], ty: NpyType, data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {shape_txt}, }}",
        ty.descr()
    );
    // pad so that the data starts on a 64-byte boundary, header ends with '\n'
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Writes an f32 tensor (integer tensors are converted) as a float32 .npy file.
pub fn write_f32(path: &Path, t: &Tensor) -> Result<()> {
    let bytes: Vec<u8> = t
        .to_f32_vec()
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(path, encode(&t.shape, NpyType::F32, &bytes)).map_err(|e| Error::io(path, e))
}

/// Writes integer codes as .npy of their own type (int8, uint8 or int16).
pub fn write_codes(
    path: &Path,
    shape: &[usize],
    q: crate::quant::QType,
    codes: &[i32],
) -> Result<()> {
    let (ty, bytes): (NpyType, Vec<u8>) = match q {
        crate::quant::QType::I8 => (NpyType::I8, codes.iter().map(|&c| c as i8 as u8).collect()),
        crate::quant::QType::U8 => (NpyType::U8, codes.iter().map(|&c| c as u8).collect()),
        crate::quant::QType::I16 => (
            NpyType::I16,
            codes
                .iter()
                .flat_map(|&c| (c as i16).to_le_bytes())
                .collect(),
        ),
    };
    std::fs::write(path, encode(shape, ty, &bytes)).map_err(|e| Error::io(path, e))
}
