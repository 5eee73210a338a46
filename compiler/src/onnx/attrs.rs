//! Typed access to a node's attributes, with errors that say which attribute is wrong.

use std::collections::HashMap;

use crate::ir::Tensor;
use crate::onnx::proto::{AttributeProto, attribute_proto::AttributeType};

/// A node's attributes by name.
pub struct Attrs<'a> {
    map: HashMap<&'a str, &'a AttributeProto>,
}

type R<T> = Result<T, String>;

impl<'a> Attrs<'a> {
    /// Indexes the attributes of a node.
    pub fn new(list: &'a [AttributeProto]) -> Attrs<'a> {
        Attrs {
            map: list.iter().map(|a| (a.name.as_str(), a)).collect(),
        }
    }

    fn get(&self, name: &str, ty: AttributeType) -> R<Option<&'a AttributeProto>> {
        match self.map.get(name) {
            None => Ok(None),
            Some(a) if a.r#type == ty as i32 || a.r#type == AttributeType::Undefined as i32 => {
                Ok(Some(a))
            }
            Some(a) => Err(format!(
                "attribute '{name}' has type {:?}, expected {ty:?}",
                AttributeType::try_from(a.r#type).unwrap_or(AttributeType::Undefined)
            )),
        }
    }

    /// True if the attribute is present.
    pub fn has(&self, name: &str) -> bool {
        self.map.contains_key(name)
    }

    /// An INT attribute.
    pub fn int(&self, name: &str) -> R<Option<i64>> {
        Ok(self.get(name, AttributeType::Int)?.map(|a| a.i))
    }

    /// An INT attribute with a default.
    pub fn int_or(&self, name: &str, default: i64) -> R<i64> {
        Ok(self.int(name)?.unwrap_or(default))
    }

    /// A FLOAT attribute with a default.
    pub fn float_or(&self, name: &str, default: f32) -> R<f32> {
        Ok(self
            .get(name, AttributeType::Float)?
            .map_or(default, |a| a.f))
    }

    /// A FLOAT attribute.
    pub fn float(&self, name: &str) -> R<Option<f32>> {
        Ok(self.get(name, AttributeType::Float)?.map(|a| a.f))
    }

    /// An INTS attribute.
    pub fn ints(&self, name: &str) -> R<Option<Vec<i64>>> {
        Ok(self.get(name, AttributeType::Ints)?.map(|a| a.ints.clone()))
    }

    /// A FLOATS attribute.
    pub fn floats(&self, name: &str) -> R<Option<Vec<f32>>> {
        Ok(self
            .get(name, AttributeType::Floats)?
            .map(|a| a.floats.clone()))
    }

    /// A STRING attribute (UTF-8) with a default.
    pub fn string_or(&self, name: &str, default: &str) -> R<String> {
        match self.get(name, AttributeType::String)? {
            None => Ok(default.to_string()),
            Some(a) => String::from_utf8(a.s.clone())
                .map_err(|_| format!("attribute '{name}' is not UTF-8")),
        }
    }

    /// A TENSOR attribute, decoded.
    pub fn tensor(&self, name: &str) -> R<Option<Tensor>> {
        match self.get(name, AttributeType::Tensor)? {
            None => Ok(None),
            Some(a) => {
                let t =
                    a.t.as_ref()
                        .ok_or(format!("attribute '{name}' has no tensor"))?;
                Ok(Some(crate::onnx::tensor::decode(t)?))
            }
        }
    }

    /// A non-negative INTS attribute as usize, checked to have `len` entries when given.
    pub fn usizes(&self, name: &str, len: usize) -> R<Option<Vec<usize>>> {
        match self.ints(name)? {
            None => Ok(None),
            Some(v) => {
                if v.len() != len || v.iter().any(|&x| !(0..=1 << 20).contains(&x)) {
                    return Err(format!(
                        "attribute '{name}' = {v:?} must have {len} non-negative entries"
                    ));
                }
                Ok(Some(v.iter().map(|&x| x as usize).collect()))
            }
        }
    }
}
