//! nfc's own graph IR: nodes with ordered inputs, and first-class values that carry their shape,
//! element type and (for constants) their data.
//!
//! Nodes are kept in a topological order at all times: import sorts them and every pass preserves
//! it, so walking `nodes` front to back is a valid schedule.

mod op;
pub mod shape;
pub mod sign;
mod tensor;

pub use op::*;
pub use tensor::{DType, Tensor, TensorData, numel, strides};

/// Index of a value in `Graph::values`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ValueId(pub usize);

/// A tensor flowing through the graph: a graph input, a constant or a node output.
#[derive(Clone, Debug)]
pub struct Value {
    /// The ONNX name (unique within the graph).
    pub name: String,
    /// Static shape; known for every value once import has run shape inference.
    pub shape: Vec<usize>,
    /// Element type.
    pub dtype: DType,
    /// The data of a constant (initializer, Constant node or folded subgraph).
    pub constant: Option<Tensor>,
}

/// One operator application.
#[derive(Clone, Debug)]
pub struct Node {
    /// The ONNX node name, or a generated `op_index` name when the model gave none.
    pub name: String,
    /// The operator with its attributes.
    pub op: Op,
    /// Ordered inputs; `None` is an omitted optional input.
    pub inputs: Vec<Option<ValueId>>,
    /// Ordered outputs.
    pub outputs: Vec<ValueId>,
}

impl Node {
    /// The value of input `i` if present.
    pub fn input(&self, i: usize) -> Option<ValueId> {
        self.inputs.get(i).copied().flatten()
    }
}

/// A dataflow graph with static shapes.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    /// Graph name from the model.
    pub name: String,
    /// Where the graph came from (the model file), for error messages.
    pub source: String,
    /// Every value; a `ValueId` indexes this list.
    pub values: Vec<Value>,
    /// Nodes in topological order.
    pub nodes: Vec<Node>,
    /// Runtime inputs, in the model's order.
    pub inputs: Vec<ValueId>,
    /// Graph outputs, in the model's order.
    pub outputs: Vec<ValueId>,
    /// The default-domain opset the model was written for (0: not ONNX, a TFLite model).
    pub opset: i64,
    /// The activation ranges a pre-quantized model carries (an int8 TFLite's tensor scales and
    /// zero points, a QDQ ONNX's QuantizeLinear parameters), by value name: the real interval
    /// `[min, max]` the model's integer codes span. Quantization takes them as its calibration.
    pub ranges: std::collections::BTreeMap<String, ModelRange>,
}

/// The real interval a pre-quantized model's integer codes span for one tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelRange {
    /// the real value of the smallest code: scale * (code_min - zero_point)
    pub min: f32,
    /// the real value of the largest code
    pub max: f32,
    /// how many codes (256 for 8 bits)
    pub codes: u32,
}

impl ModelRange {
    /// The range of `codes` codes from `lo` at `scale` and `zero_point`.
    pub fn of_codes(scale: f32, zero_point: f32, lo: f32, codes: u32) -> ModelRange {
        ModelRange {
            min: scale * (lo - zero_point),
            max: scale * (lo + (codes - 1) as f32 - zero_point),
            codes,
        }
    }

    /// The real step between two codes.
    pub fn step(&self) -> f32 {
        (self.max - self.min) / (self.codes - 1) as f32
    }
}

impl Graph {
    /// The value behind an id.
    pub fn value(&self, id: ValueId) -> &Value {
        &self.values[id.0]
    }

    /// Mutable access to a value.
    pub fn value_mut(&mut self, id: ValueId) -> &mut Value {
        &mut self.values[id.0]
    }

    /// Adds a value and returns its id.
    pub fn add_value(&mut self, value: Value) -> ValueId {
        self.values.push(value);
        ValueId(self.values.len() - 1)
    }

    /// Adds a constant value with a fresh name derived from `hint`.
    pub fn add_constant(&mut self, hint: &str, tensor: Tensor) -> ValueId {
        let name = self.fresh_name(hint);
        self.add_value(Value {
            name,
            shape: tensor.shape.clone(),
            dtype: tensor.dtype(),
            constant: Some(tensor),
        })
    }

    /// A value name not used yet, starting from `hint`.
    pub fn fresh_name(&self, hint: &str) -> String {
        first_free(hint, |n| self.values.iter().any(|v| v.name == n))
    }

    /// A node name not used yet, starting from `hint` (node names name the kernels and the
    /// report's rows).
    pub fn fresh_node_name(&self, hint: &str) -> String {
        first_free(hint, |n| self.nodes.iter().any(|m| m.name == n))
    }

    /// The constant data of a value, if it is a constant.
    pub fn constant(&self, id: ValueId) -> Option<&Tensor> {
        self.values[id.0].constant.as_ref()
    }

    /// Index of the node producing `id`, if any.
    pub fn producer(&self, id: ValueId) -> Option<usize> {
        self.nodes.iter().position(|n| n.outputs.contains(&id))
    }

    /// Indices of the nodes reading `id`.
    pub fn consumers(&self, id: ValueId) -> Vec<usize> {
        self.nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| n.inputs.contains(&Some(id)))
            .map(|(i, _)| i)
            .collect()
    }

    /// True if `id` is a graph output.
    pub fn is_output(&self, id: ValueId) -> bool {
        self.outputs.contains(&id)
    }

    /// Replaces every use of `from` (node inputs and graph outputs) by `to`; `to` takes over the
    /// model's range of `from` when it has none of its own (a folded requantization or
    /// activation leaves its range on the value that replaces it).
    pub fn replace_uses(&mut self, from: ValueId, to: ValueId) {
        let (f, t) = (&self.values[from.0].name, &self.values[to.0].name);
        if let Some(&r) = self.ranges.get(f)
            && !self.ranges.contains_key(t)
        {
            self.ranges.insert(t.clone(), r);
        }
        for node in &mut self.nodes {
            for input in node.inputs.iter_mut().flatten() {
                if *input == from {
                    *input = to;
                }
            }
        }
        for out in &mut self.outputs {
            if *out == from {
                *out = to;
            }
        }
    }

    /// Drops values no node, input or output refers to, renumbering the rest in their old order,
    /// so that listings of the graph never show dead constants.
    pub fn compact(&mut self) {
        let mut used = vec![false; self.values.len()];
        for id in self.inputs.iter().chain(&self.outputs) {
            used[id.0] = true;
        }
        for node in &self.nodes {
            for id in node.inputs.iter().flatten().chain(&node.outputs) {
                used[id.0] = true;
            }
        }
        let mut remap = vec![usize::MAX; self.values.len()];
        let mut kept = Vec::new();
        for (i, value) in std::mem::take(&mut self.values).into_iter().enumerate() {
            if used[i] {
                remap[i] = kept.len();
                kept.push(value);
            }
        }
        self.values = kept;
        let map = |id: &mut ValueId| id.0 = remap[id.0];
        self.inputs.iter_mut().for_each(map);
        self.outputs.iter_mut().for_each(map);
        for node in &mut self.nodes {
            node.inputs.iter_mut().flatten().for_each(map);
            node.outputs.iter_mut().for_each(map);
        }
    }
}

/// `hint`, or the first of `hint_1`, `hint_2`, ... that is not `taken`.
fn first_free(hint: &str, taken: impl Fn(&str) -> bool) -> String {
    if !taken(hint) {
        return hint.to_string();
    }
    (1..)
        .map(|i| format!("{hint}_{i}"))
        .find(|n| !taken(n))
        .unwrap_or_default()
}
