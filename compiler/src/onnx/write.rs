//! A small builder for ONNX models, used by the NanoFlowNet example and by tests that construct
//! graphs. It writes float32 NCHW models in the default domain with raw_data initializers.

use prost::Message;

use super::proto::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, TensorShapeProto,
    TypeProto, ValueInfoProto, attribute_proto::AttributeType, tensor_shape_proto, type_proto,
};
use super::tensor::{encode_f32, encode_i64};

/// An attribute value for [`ModelWriter::node`].
#[derive(Clone, Debug)]
pub enum Attr {
    /// INT
    Int(i64),
    /// INTS
    Ints(Vec<i64>),
    /// FLOAT
    Float(f32),
    /// FLOATS
    Floats(Vec<f32>),
    /// STRING
    Str(String),
}

fn attribute(name: &str, value: &Attr) -> AttributeProto {
    let mut a = AttributeProto {
        name: name.to_string(),
        ..Default::default()
    };
    match value {
        Attr::Int(i) => {
            a.r#type = AttributeType::Int as i32;
            a.i = *i;
        }
        Attr::Ints(v) => {
            a.r#type = AttributeType::Ints as i32;
            a.ints = v.clone();
        }
        Attr::Float(f) => {
            a.r#type = AttributeType::Float as i32;
            a.f = *f;
        }
        Attr::Floats(v) => {
            a.r#type = AttributeType::Floats as i32;
            a.floats = v.clone();
        }
        Attr::Str(s) => {
            a.r#type = AttributeType::String as i32;
            a.s = s.as_bytes().to_vec();
        }
    }
    a
}

fn value_info(name: &str, shape: &[usize]) -> ValueInfoProto {
    let dim = shape
        .iter()
        .map(|&d| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimValue(d as i64)),
            ..Default::default()
        })
        .collect();
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: 1,
                shape: Some(TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// Accumulates a graph and serializes it as an ONNX model.
#[derive(Clone, Debug)]
pub struct ModelWriter {
    graph: GraphProto,
    opset: i64,
    producer: String,
}

impl ModelWriter {
    /// A new, empty model for the given default-domain opset.
    pub fn new(name: &str, opset: i64, producer: &str) -> ModelWriter {
        ModelWriter {
            graph: GraphProto {
                name: name.to_string(),
                ..Default::default()
            },
            opset,
            producer: producer.to_string(),
        }
    }

    /// Declares a float graph input.
    pub fn input(&mut self, name: &str, shape: &[usize]) {
        self.graph.input.push(value_info(name, shape));
    }

    /// Declares a float graph output (its shape as given).
    pub fn output(&mut self, name: &str, shape: &[usize]) {
        self.graph.output.push(value_info(name, shape));
    }

    /// Adds a float32 initializer.
    pub fn init_f32(&mut self, name: &str, shape: &[usize], data: &[f32]) {
        self.graph.initializer.push(encode_f32(name, shape, data));
    }

    /// Adds an int8 initializer (quantized weights, zero points).
    pub fn init_i8(&mut self, name: &str, shape: &[usize], data: &[i8]) {
        self.graph
            .initializer
            .push(super::tensor::encode_i8(name, shape, data));
    }

    /// Adds an int64 initializer.
    pub fn init_i64(&mut self, name: &str, shape: &[usize], data: &[i64]) {
        self.graph.initializer.push(encode_i64(name, shape, data));
    }

    /// Adds a node; an empty input name is an omitted optional input.
    pub fn node(
        &mut self,
        op: &str,
        name: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: &[(&str, Attr)],
    ) {
        self.graph.node.push(NodeProto {
            op_type: op.to_string(),
            name: name.to_string(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            attribute: attrs.iter().map(|(n, v)| attribute(n, v)).collect(),
            ..Default::default()
        });
    }

    /// The model as a protobuf message.
    pub fn model(&self) -> ModelProto {
        ModelProto {
            ir_version: 8,
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: self.opset,
            }],
            producer_name: self.producer.clone(),
            graph: Some(self.graph.clone()),
            ..Default::default()
        }
    }

    /// The serialized model.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.model().encode_to_vec()
    }
}
