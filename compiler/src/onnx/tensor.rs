//! Decoding of ONNX `TensorProto` initializers in every encoding exporters use.

use crate::ir::{Tensor, shape::MAX_ELEMENTS};
use crate::onnx::proto::{TensorProto, tensor_proto::DataType};

/// The dims of `t` as a shape, refused when a dim is negative or the elements exceed nfc's
/// limit (checked before anything is allocated or read for the tensor).
pub fn shape_of(t: &TensorProto) -> Result<Vec<usize>, String> {
    let name = &t.name;
    let mut shape = Vec::with_capacity(t.dims.len());
    let mut n: usize = 1;
    for &d in &t.dims {
        if d < 0 {
            return Err(format!(
                "tensor '{name}' has a negative dimension in {:?}",
                t.dims
            ));
        }
        n = n
            .checked_mul(d as usize)
            .filter(|&n| n <= MAX_ELEMENTS)
            .ok_or_else(|| {
                format!(
                    "tensor '{name}' with dims {:?} exceeds nfc's limit of {MAX_ELEMENTS} elements in one tensor (a GAP8 board's L3 holds 8 MB of weights in all)",
                    t.dims
                )
            })?;
        shape.push(d as usize);
    }
    Ok(shape)
}

/// Decodes an initializer or attribute tensor into an IR tensor. Errors are plain messages.
pub fn decode(t: &TensorProto) -> Result<Tensor, String> {
    let name = &t.name;
    // initializers are read in by `onnx::external` first; a Constant node's tensor cannot be
    if super::external::is_external(t) {
        return Err(format!(
            "tensor '{name}' is a Constant with its data in an external file, which nfc does not read; \
             re-save the model with the data inside (onnx.save(model, path, save_as_external_data=False))"
        ));
    }
    if t.segment.is_some() {
        return Err(format!(
            "tensor '{name}' is segmented, which nfc does not support"
        ));
    }
    let shape = shape_of(t)?;
    let n: usize = shape.iter().product();
    let dt = DataType::try_from(t.data_type)
        .map_err(|_| format!("tensor '{name}' has unknown data type {}", t.data_type))?;
    let raw = &t.raw_data;
    let check = |len: usize, what: &str| {
        if len == n {
            Ok(())
        } else {
            Err(format!(
                "tensor '{name}' with dims {:?} needs {n} elements but its {what} holds {len}",
                t.dims
            ))
        }
    };
    let from_raw = |width: usize| -> Result<Vec<&[u8]>, String> {
        if raw.len() != n * width {
            return Err(format!(
                "tensor '{name}' with dims {:?} needs {} bytes of raw_data but has {}",
                t.dims,
                n * width,
                raw.len()
            ));
        }
        Ok(raw.chunks_exact(width).collect())
    };
    let use_raw = !raw.is_empty();
    let floats = |v: Vec<f32>| Ok(Tensor::f32(shape.clone(), v));
    let ints = |v: Vec<i64>| Ok(Tensor::i64(shape.clone(), v));
    match dt {
        DataType::Float => {
            if use_raw {
                floats(
                    from_raw(4)?
                        .iter()
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                )
            } else {
                check(t.float_data.len(), "float_data")?;
                floats(t.float_data.clone())
            }
        }
        DataType::Double => {
            if use_raw {
                floats(
                    from_raw(8)?
                        .iter()
                        .map(|b| f64::from_le_bytes(b[..8].try_into().unwrap_or_default()) as f32)
                        .collect(),
                )
            } else {
                check(t.double_data.len(), "double_data")?;
                floats(t.double_data.iter().map(|&v| v as f32).collect())
            }
        }
        DataType::Float16 | DataType::Bfloat16 => {
            let bits: Vec<u16> = if use_raw {
                from_raw(2)?
                    .iter()
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect()
            } else {
                check(t.int32_data.len(), "int32_data")?;
                t.int32_data.iter().map(|&v| v as u16).collect()
            };
            let conv = if dt == DataType::Float16 {
                f16_to_f32
            } else {
                |b: u16| f32::from_bits((b as u32) << 16)
            };
            floats(bits.into_iter().map(conv).collect())
        }
        DataType::Int64 => {
            if use_raw {
                ints(
                    from_raw(8)?
                        .iter()
                        .map(|b| i64::from_le_bytes(b[..8].try_into().unwrap_or_default()))
                        .collect(),
                )
            } else {
                check(t.int64_data.len(), "int64_data")?;
                ints(t.int64_data.clone())
            }
        }
        DataType::Uint64 | DataType::Uint32 => {
            let w = if dt == DataType::Uint64 { 8 } else { 4 };
            if use_raw {
                ints(
                    from_raw(w)?
                        .iter()
                        .map(|b| {
                            let mut a = [0u8; 8];
                            a[..w].copy_from_slice(b);
                            u64::from_le_bytes(a) as i64
                        })
                        .collect(),
                )
            } else {
                check(t.uint64_data.len(), "uint64_data")?;
                ints(t.uint64_data.iter().map(|&v| v as i64).collect())
            }
        }
        DataType::Int32
        | DataType::Int16
        | DataType::Int8
        | DataType::Uint16
        | DataType::Uint8
        | DataType::Bool => {
            if use_raw {
                ints(
                    from_raw(small_int_width(dt))?
                        .iter()
                        .map(|b| small_int(dt, b))
                        .collect(),
                )
            } else {
                check(t.int32_data.len(), "int32_data")?;
                ints(t.int32_data.iter().map(|&v| v as i64).collect())
            }
        }
        other => Err(format!(
            "tensor '{name}' has data type {other:?}, which nfc does not support (use float32 or integers)"
        )),
    }
}

/// The bytes of one raw element of an integer type of at most 32 bits (Bool and Uint8 one).
fn small_int_width(dt: DataType) -> usize {
    match dt {
        DataType::Int32 => 4,
        DataType::Int16 | DataType::Uint16 => 2,
        _ => 1,
    }
}

/// One little-endian raw element of such a type (`b` is [`small_int_width`] bytes long).
fn small_int(dt: DataType, b: &[u8]) -> i64 {
    match dt {
        DataType::Int32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64,
        DataType::Int16 => i16::from_le_bytes([b[0], b[1]]) as i64,
        DataType::Uint16 => u16::from_le_bytes([b[0], b[1]]) as i64,
        DataType::Int8 => b[0] as i8 as i64,
        _ => b[0] as i64,
    }
}

/// IEEE half to single precision.
fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if frac == 0 => sign,
        0 => {
            // subnormal: value = frac * 2^-24
            let v = frac as f32 * (1.0 / 16_777_216.0);
            return if sign != 0 { -v } else { v };
        }
        0x1f => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 112) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

/// Encodes an f32 tensor as a TensorProto with little-endian raw_data (how nfc writes models).
pub fn encode_f32(name: &str, shape: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: shape.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// Encodes an i64 tensor as a TensorProto with little-endian raw_data.
pub fn encode_i64(name: &str, shape: &[usize], data: &[i64]) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: shape.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Int64 as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// An int8 tensor (raw data), for quantized weights and zero points.
pub fn encode_i8(name: &str, shape: &[usize], data: &[i8]) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: shape.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Int8 as i32,
        raw_data: data.iter().map(|&v| v as u8).collect(),
        ..Default::default()
    }
}
