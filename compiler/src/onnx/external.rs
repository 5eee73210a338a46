//! ONNX external data: initializers whose bytes live in a file beside the model, as
//! torch.onnx's dynamo exporter writes every model (`model.onnx` and `model.onnx.data`) and as
//! `onnx.save(..., save_as_external_data=True)` does. A tensor names its file (`location`,
//! relative to the model's folder) and the byte range in it (`offset`, `length`).
//!
//! Only the range a tensor needs is read, after its size is checked against the element limit,
//! so a malformed entry cannot make nfc read or allocate without bound; a location that leaves
//! the model's folder (absolute, or with `..`) is refused, as onnx's own checker does.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Component, Path};

use crate::onnx::proto::TensorProto;
use crate::onnx::proto::tensor_proto::DataLocation;

/// The widest element an initializer can have (double, int64, uint64), in bytes.
const MAX_ELEMENT_BYTES: u64 = 8;

/// Where an external tensor's bytes are.
#[derive(Debug, PartialEq)]
struct Entry<'a> {
    location: &'a str,
    offset: u64,
    length: Option<u64>,
}

/// Whether `t` keeps its data in an external file.
pub fn is_external(t: &TensorProto) -> bool {
    t.data_location == DataLocation::External as i32 || !t.external_data.is_empty()
}

fn entry(t: &TensorProto) -> Result<Entry<'_>, String> {
    let name = &t.name;
    let mut location = None;
    let (mut offset, mut length) = (0, None);
    let number = |key: &str, v: &str| {
        v.parse::<u64>()
            .map_err(|_| format!("tensor '{name}': external_data {key} '{v}' is not a byte count"))
    };
    for kv in &t.external_data {
        match kv.key.as_str() {
            "location" => location = Some(kv.value.as_str()),
            "offset" => offset = number("offset", &kv.value)?,
            "length" => length = Some(number("length", &kv.value)?),
            // "checksum" and keys of later versions do not change where the bytes are
            _ => {}
        }
    }
    let location = location.ok_or_else(|| {
        format!("tensor '{name}' is marked external but its external_data gives no location")
    })?;
    Ok(Entry {
        location,
        offset,
        length,
    })
}

/// `t` with its external bytes read into `raw_data` from the folder `dir` (the model's), for
/// [`super::tensor::decode`] to check and decode like any other raw tensor. `dir` is None for a
/// model given as bytes alone, which then cannot have external tensors.
pub fn inline(t: &TensorProto, dir: Option<&Path>) -> Result<TensorProto, String> {
    let name = &t.name;
    let e = entry(t)?;
    let dir = dir.ok_or_else(|| {
        format!(
            "tensor '{name}' stores its data in the external file '{}', and this model was given without its folder",
            e.location
        )
    })?;
    let rel = Path::new(e.location);
    if e.location.is_empty()
        || rel
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(format!(
            "tensor '{name}': external data location '{}' is not a file name inside the model's folder",
            e.location
        ));
    }
    let limit = super::tensor::shape_of(t)?.iter().product::<usize>() as u64 * MAX_ELEMENT_BYTES;
    let path = dir.join(rel);
    let cannot = |why: String| {
        format!(
            "tensor '{name}' stores its data in '{}', which cannot be read: {why}; keep the data file beside the model",
            path.display()
        )
    };
    let mut file = std::fs::File::open(&path).map_err(|err| cannot(err.to_string()))?;
    let size = file
        .metadata()
        .map_err(|err| cannot(err.to_string()))?
        .len();
    let length = match e.length {
        Some(l) => l,
        None => size.checked_sub(e.offset).ok_or_else(|| {
            cannot(format!(
                "its offset {} is past the end ({size} bytes)",
                e.offset
            ))
        })?,
    };
    if length > limit {
        return Err(format!(
            "tensor '{name}' with dims {:?} claims {length} bytes of external data, more than {limit} its elements can hold",
            t.dims
        ));
    }
    if e.offset.checked_add(length).is_none_or(|end| end > size) {
        return Err(cannot(format!(
            "bytes {}..{} are past the end of the file ({size} bytes)",
            e.offset,
            e.offset.saturating_add(length)
        )));
    }
    let mut raw = vec![0u8; length as usize];
    file.seek(SeekFrom::Start(e.offset))
        .and_then(|_| file.read_exact(&mut raw))
        .map_err(|err| cannot(err.to_string()))?;
    Ok(TensorProto {
        raw_data: raw,
        external_data: Vec::new(),
        data_location: DataLocation::Default as i32,
        ..t.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::proto::StringStringEntryProto;

    fn external(entries: &[(&str, &str)]) -> TensorProto {
        TensorProto {
            name: "w".into(),
            dims: vec![2, 3],
            data_type: 1,
            data_location: DataLocation::External as i32,
            external_data: entries
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: k.to_string(),
                    value: v.to_string(),
                })
                .collect(),
            ..Default::default()
        }
    }

    #[test]
    fn entries_are_read_with_their_defaults() {
        let t = external(&[("location", "m.data"), ("checksum", "x")]);
        assert_eq!(
            entry(&t).unwrap(),
            Entry {
                location: "m.data",
                offset: 0,
                length: None
            }
        );
        let t = external(&[("location", "m.data"), ("offset", "16"), ("length", "24")]);
        assert_eq!(entry(&t).unwrap().offset, 16);
        assert_eq!(entry(&t).unwrap().length, Some(24));
        assert!(entry(&external(&[("offset", "0")])).is_err());
        assert!(entry(&external(&[("location", "a"), ("length", "-1")])).is_err());
    }

    #[test]
    fn locations_outside_the_folder_are_refused() {
        let dir = Path::new("/nonexistent");
        for bad in ["../m.data", "/etc/passwd", "a/../../b", ""] {
            let err = inline(&external(&[("location", bad)]), Some(dir)).unwrap_err();
            assert!(err.contains("not a file name inside"), "{bad}: {err}");
        }
    }
}
