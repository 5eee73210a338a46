//! Import of an ONNX model into nfc's IR.
//!
//! Import checks the model's structure (names defined once, every input defined, no cycles),
//! decodes initializers, maps every node onto a canonical [`Op`] (turning attributes that later
//! opsets made inputs into constant inputs, so there is one form per operator), sorts the nodes
//! topologically and then runs shape inference with constant folding, so the graph it returns has a
//! static shape on every value.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use prost::Message;

use super::attrs::Attrs;
use super::proto::{ModelProto, NodeProto, tensor_shape_proto::dimension, type_proto};
use crate::error::{Error, Result};
use crate::ir::{
    self, AutoPad, Binary, CoordMode, DType, Graph, NearestMode, Node, Op, PadMode, PoolKind,
    ResizeMode, Tensor, Unary, Value, ValueId, Window,
};

/// Options that change how a model is imported (kept in `model.nfc.json`, so `nfc verify`
/// reloads the float model as it was compiled).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImportOptions {
    /// Static shapes for graph inputs, overriding (or pinning dynamic dimensions of) the model's.
    pub input_shapes: BTreeMap<String, Vec<usize>>,
    /// New names for the graph inputs, in order (empty: keep the model's).
    pub input_names: Vec<String>,
}

impl ImportOptions {
    /// Whether these are the defaults (the model's own shapes and names).
    pub fn is_default(&self) -> bool {
        self.input_shapes.is_empty() && self.input_names.is_empty()
    }

    /// Gives the graph inputs the names of `input_names`, if any: one per input, each new.
    pub fn rename_inputs(&self, g: &mut Graph) -> Result<()> {
        if self.input_names.is_empty() {
            return Ok(());
        }
        let old: Vec<String> = g.inputs.iter().map(|&i| g.value(i).name.clone()).collect();
        if self.input_names.len() != old.len() {
            return Err(Error::Usage(format!(
                "--input-names gives {} names but {} has {} inputs ({})",
                self.input_names.len(),
                g.source,
                old.len(),
                old.join(", ")
            )));
        }
        for (k, name) in self.input_names.iter().enumerate() {
            let clash = g
                .values
                .iter()
                .enumerate()
                .any(|(v, value)| &value.name == name && v != g.inputs[k].0);
            if name.is_empty() || clash || self.input_names[..k].contains(name) {
                return Err(Error::Usage(format!(
                    "--input-names: '{name}' is empty, repeated or already the name of another tensor of {}",
                    g.source
                )));
            }
            let id = g.inputs[k];
            g.value_mut(id).name = name.clone();
        }
        Ok(())
    }
}

/// The ONNX operators (default domain) nfc imports.
pub const SUPPORTED_OPS: &[&str] = &[
    "Add",
    "AveragePool",
    "BatchNormalization",
    "Cast",
    "Celu",
    "Clip",
    "Concat",
    "Constant",
    "ConstantOfShape",
    "Conv",
    "ConvTranspose",
    "DequantizeLinear",
    "Div",
    "Dropout",
    "Elu",
    "Erf",
    "Flatten",
    "Gather",
    "Gelu",
    "Gemm",
    "GlobalAveragePool",
    "GlobalMaxPool",
    "HardSigmoid",
    "HardSwish",
    "Identity",
    "LeakyRelu",
    "MatMul",
    "MaxPool",
    "Mish",
    "Mul",
    "PRelu",
    "Pad",
    "QuantizeLinear",
    "ReduceMax",
    "ReduceMean",
    "Relu",
    "Reshape",
    "Selu",
    "Resize",
    "Shape",
    "Sigmoid",
    "Slice",
    "Softmax",
    "Softplus",
    "Softsign",
    "Split",
    "Squeeze",
    "Sub",
    "Tanh",
    "Transpose",
    "Unsqueeze",
    "Upsample",
];

/// Oldest and newest default-domain opset nfc accepts.
pub const OPSET_RANGE: (i64, i64) = (6, 21);

/// Reads and imports a model file.
pub fn load(path: &Path, opts: &ImportOptions) -> Result<Graph> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    import_bytes_in(&bytes, &path.display().to_string(), opts, path.parent())
}

/// Imports a model from its serialized bytes; `file` names it in error messages. A model with
/// external data needs [`import_bytes_in`].
pub fn import_bytes(bytes: &[u8], file: &str, opts: &ImportOptions) -> Result<Graph> {
    import_bytes_in(bytes, file, opts, None)
}

/// [`import_bytes`] for a model read from the folder `dir`, where its external data files are
/// (the folder of the model file; `Path::new("")` for one in the working directory).
pub fn import_bytes_in(
    bytes: &[u8],
    file: &str,
    opts: &ImportOptions,
    dir: Option<&Path>,
) -> Result<Graph> {
    let malformed = |msg: String| Error::Malformed {
        file: file.to_string(),
        msg,
    };
    if bytes.is_empty() {
        return Err(malformed("the file is empty".into()));
    }
    let model =
        ModelProto::decode(bytes).map_err(|e| malformed(format!("not an ONNX protobuf ({e})")))?;
    let mut opset = None;
    for o in &model.opset_import {
        match o.domain.as_str() {
            "" | "ai.onnx" => opset = Some(o.version),
            _ => {}
        }
    }
    let opset = opset
        .ok_or_else(|| malformed("the model imports no default-domain (ai.onnx) opset".into()))?;
    if !(OPSET_RANGE.0..=OPSET_RANGE.1).contains(&opset) {
        return Err(malformed(format!(
            "opset {opset} is outside the range nfc supports ({} to {}); convert the model with onnx.version_converter",
            OPSET_RANGE.0, OPSET_RANGE.1
        )));
    }
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| malformed("the model has no graph".into()))?;
    let mut b = Builder {
        file,
        opset,
        g: Graph {
            name: graph.name.clone(),
            source: file.into(),
            opset,
            ..Default::default()
        },
        by_name: HashMap::new(),
        elem_types: graph
            .initializer
            .iter()
            .map(|t| (t.name.clone(), t.data_type))
            .collect(),
    };

    for init in &graph.initializer {
        let inlined;
        let init = if super::external::is_external(init) {
            inlined = super::external::inline(init, dir)
                .map_err(|m| malformed(format!("initializer: {m}")))?;
            &inlined
        } else {
            init
        };
        let t = super::tensor::decode(init).map_err(|m| malformed(format!("initializer: {m}")))?;
        b.define(
            &init.name,
            Value {
                name: init.name.clone(),
                shape: t.shape.clone(),
                dtype: t.dtype(),
                constant: Some(t),
            },
        )?;
    }
    let runtime_inputs: Vec<_> = graph
        .input
        .iter()
        .filter(|i| !b.by_name.contains_key(&i.name))
        .collect();
    if let Some(name) = opts
        .input_shapes
        .keys()
        .find(|k| !runtime_inputs.iter().any(|i| &i.name == *k))
    {
        let names: Vec<&str> = runtime_inputs.iter().map(|i| i.name.as_str()).collect();
        return Err(Error::Usage(format!(
            "--input-shape names '{name}', which is not an input of {file} (its inputs: {})",
            names.join(", ")
        )));
    }
    // old exporters list initializers among the inputs: those are not runtime inputs
    for input in runtime_inputs {
        let (shape, dtype) = input_type(input, opts, file)?;
        let id = b.define(
            &input.name,
            Value {
                name: input.name.clone(),
                shape,
                dtype,
                constant: None,
            },
        )?;
        b.g.inputs.push(id);
    }
    // every node output is a value; then every node input must name a value
    for node in &graph.node {
        for out in node.output.iter().filter(|o| !o.is_empty()) {
            b.define(
                out,
                Value {
                    name: out.clone(),
                    shape: vec![],
                    dtype: DType::F32,
                    constant: None,
                },
            )?;
        }
    }
    let order = topological_order(&graph.node, &b.by_name, file)?;
    let used: HashSet<&str> = graph
        .node
        .iter()
        .flat_map(|n| n.input.iter())
        .chain(graph.output.iter().map(|o| &o.name))
        .map(|s| s.as_str())
        .collect();
    for &i in &order {
        b.node(&graph.node[i], i, &used)?;
    }
    for out in &graph.output {
        let id = *b.by_name.get(&out.name).ok_or_else(|| {
            malformed(format!(
                "graph output '{}' is not produced by any node",
                out.name
            ))
        })?;
        b.g.outputs.push(id);
    }
    if b.g.outputs.is_empty() {
        return Err(malformed("the graph has no outputs".into()));
    }
    let mut g = b.g;
    crate::passes::infer::infer_and_fold(&mut g)?;
    // a QDQ model is imported as its own dequantized float graph, its pairs as ranges
    if super::qdq::fake_quant_pairs(&mut g)? > 0 {
        g.compact();
    }
    Ok(g)
}

/// Shape and type of a graph input, with `--input-shape` applied.
fn input_type(
    input: &super::proto::ValueInfoProto,
    opts: &ImportOptions,
    file: &str,
) -> Result<(Vec<usize>, DType)> {
    let name = &input.name;
    let tt = match input.r#type.as_ref().and_then(|t| t.value.as_ref()) {
        Some(type_proto::Value::TensorType(tt)) => tt,
        None => {
            return Err(Error::Malformed {
                file: file.into(),
                msg: format!("graph input '{name}' has no tensor type"),
            });
        }
    };
    let dtype = match tt.elem_type {
        1 | 10 | 11 | 16 => DType::F32,
        2..=7 | 9 | 12 | 13 => DType::I64,
        t => {
            return Err(Error::Malformed {
                file: file.into(),
                msg: format!("graph input '{name}' has unsupported element type {t}"),
            });
        }
    };
    if let Some(s) = opts.input_shapes.get(name) {
        return Ok((s.clone(), dtype));
    }
    let dims = tt.shape.as_ref().map(|s| s.dim.as_slice()).unwrap_or(&[]);
    if tt.shape.is_none() {
        return Err(Error::Usage(format!(
            "{file}: graph input '{name}' has no shape; give one with --input-shape {name}=DIMS, as the model would declare it (for example 1x3x224x224 for an NCHW image)"
        )));
    }
    // the hint for a dynamic dimension: the model's dimensions, each dynamic one by its name
    // (the batch as 1)
    let hint = dims
        .iter()
        .enumerate()
        .map(|(k, d)| match &d.value {
            Some(dimension::Value::DimValue(v)) if *v > 0 => v.to_string(),
            _ if k == 0 => "1".to_string(),
            Some(dimension::Value::DimParam(p)) if !p.is_empty() => format!("<{p}>"),
            _ => format!("<dim{k}>"),
        })
        .collect::<Vec<_>>()
        .join("x");
    let mut shape = Vec::new();
    for d in dims {
        match d.value {
            Some(dimension::Value::DimValue(v)) if (1..=1 << 20).contains(&v) => {
                shape.push(v as usize)
            }
            ref other => {
                let what = match other {
                    Some(dimension::Value::DimParam(p)) => format!("a dynamic dimension '{p}'"),
                    Some(dimension::Value::DimValue(v)) => format!("dimension {v}"),
                    None => "an unknown dimension".into(),
                };
                return Err(Error::Usage(format!(
                    "{file}: graph input '{name}' has {what}; nfc needs static shapes: pin it with --input-shape {name}={hint}, each <...> replaced by its size"
                )));
            }
        }
    }
    let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if n.is_none_or(|n| n > ir::shape::MAX_ELEMENTS) {
        return Err(Error::Malformed {
            file: file.into(),
            msg: format!("graph input '{name}' with shape {shape:?} is too large"),
        });
    }
    Ok((shape, dtype))
}

/// Node indices in an order where every producer comes before its consumers (petgraph's toposort),
/// or an error naming a node on a cycle.
fn topological_order(
    nodes: &[NodeProto],
    by_name: &HashMap<String, ValueId>,
    file: &str,
) -> Result<Vec<usize>> {
    let mut producer: HashMap<&str, usize> = HashMap::new();
    for (i, n) in nodes.iter().enumerate() {
        for o in n.output.iter().filter(|o| !o.is_empty()) {
            producer.insert(o, i);
        }
    }
    let mut dag = petgraph::graph::DiGraph::<usize, ()>::with_capacity(nodes.len(), nodes.len());
    let ids: Vec<_> = (0..nodes.len()).map(|i| dag.add_node(i)).collect();
    for (i, n) in nodes.iter().enumerate() {
        for input in n.input.iter().filter(|s| !s.is_empty()) {
            if !by_name.contains_key(input) {
                return Err(Error::Malformed {
                    file: file.into(),
                    msg: format!(
                        "node '{}' ({}) reads '{input}', which no initializer, graph input or node output defines",
                        node_name(n, i),
                        n.op_type
                    ),
                });
            }
            if let Some(&p) = producer.get(input.as_str()) {
                dag.add_edge(ids[p], ids[i], ());
            }
        }
    }
    petgraph::algo::toposort(&dag, None)
        .map(|o| o.into_iter().map(|ix| dag[ix]).collect())
        .map_err(|cycle| {
            let i = dag[cycle.node_id()];
            Error::Malformed {
                file: file.into(),
                msg: format!(
                    "the graph has a cycle through node '{}' ({})",
                    node_name(&nodes[i], i),
                    nodes[i].op_type
                ),
            }
        })
}

fn node_name(n: &NodeProto, index: usize) -> String {
    if n.name.is_empty() {
        format!("{}_{index}", n.op_type.to_lowercase())
    } else {
        n.name.clone()
    }
}

struct Builder<'f> {
    file: &'f str,
    opset: i64,
    g: Graph,
    by_name: HashMap<String, ValueId>,
    /// the ONNX element type of every initializer (the IR keeps all integers as i64; QuantizeLinear
    /// needs to know whether its zero point is int8 or uint8)
    elem_types: HashMap<String, i32>,
}

impl Builder<'_> {
    fn define(&mut self, name: &str, value: Value) -> Result<ValueId> {
        if name.is_empty() {
            return Err(Error::Malformed {
                file: self.file.into(),
                msg: "a tensor has an empty name".into(),
            });
        }
        if self.by_name.contains_key(name) {
            return Err(Error::Malformed {
                file: self.file.into(),
                msg: format!("the name '{name}' is defined twice"),
            });
        }
        let id = self.g.add_value(value);
        self.by_name.insert(name.to_string(), id);
        Ok(id)
    }

    fn constant(&mut self, hint: &str, t: Tensor) -> Option<ValueId> {
        Some(self.g.add_constant(hint, t))
    }

    fn node(&mut self, n: &NodeProto, index: usize, used: &HashSet<&str>) -> Result<()> {
        let name = node_name(n, index);
        let (file, opset) = (self.file, self.opset);
        let err = |msg: String| Error::Node {
            file: file.into(),
            node: name.clone(),
            op: n.op_type.clone(),
            msg,
        };
        let unsupported = |msg: String| Error::Unsupported {
            file: file.into(),
            node: name.clone(),
            op: n.op_type.clone(),
            domain: n.domain.clone(),
            opset,
            msg,
        };
        if !(n.domain.is_empty() || n.domain == "ai.onnx") {
            return Err(unsupported(format!(
                "only the default ONNX domain is supported; supported operators: {}",
                SUPPORTED_OPS.join(", ")
            )));
        }
        let first = match n.output.first().filter(|o| !o.is_empty()) {
            Some(o) => self.by_name[o.as_str()],
            None => return Err(err("the node has no output".into())),
        };
        if n.op_type == "Split" {
            return self.split(n, &name, opset).map_err(|e| match e {
                Convert::Bad(m) => err(m),
                Convert::Unsupported(m) => unsupported(m),
            });
        }
        for extra in n.output.iter().skip(1).filter(|o| !o.is_empty()) {
            if used.contains(extra.as_str()) {
                return Err(unsupported(format!(
                    "only the first output is supported, but '{extra}' is used"
                )));
            }
        }
        let inputs: Vec<Option<ValueId>> = n
            .input
            .iter()
            .map(|s| {
                if s.is_empty() {
                    None
                } else {
                    Some(self.by_name[s.as_str()])
                }
            })
            .collect();
        let a = Attrs::new(&n.attribute);
        if n.op_type == "Constant" {
            let t = self.constant_value(&a).map_err(err)?;
            let v = self.g.value_mut(first);
            v.shape = t.shape.clone();
            v.dtype = t.dtype();
            v.constant = Some(t);
            return Ok(());
        }
        let (op, inputs) = self.convert(n, &a, inputs, &name).map_err(|e| match e {
            Convert::Bad(m) => err(m),
            Convert::Unsupported(m) => unsupported(m),
        })?;
        self.g.nodes.push(Node {
            name,
            op,
            inputs,
            outputs: vec![first],
        });
        Ok(())
    }

    /// A Split: one `SplitPart` node per output, so every node of the IR has one output. The
    /// sizes come from the `split` attribute (opset < 13) or a constant input (13+); without
    /// them the parts are equal (`num_outputs` in opset 18, else the output count).
    fn split(&mut self, n: &NodeProto, name: &str, opset: i64) -> Result<(), Convert> {
        let a = Attrs::new(&n.attribute);
        let x = n
            .input
            .first()
            .filter(|s| !s.is_empty())
            .map(|s| self.by_name[s.as_str()])
            .ok_or_else(|| Convert::Bad("needs an input".into()))?;
        let axis = a.int_or("axis", 0)?;
        let sizes: Option<Vec<i64>> = if opset < 13 {
            a.ints("split")?
        } else {
            match n.input.get(1).filter(|s| !s.is_empty()) {
                None => None,
                Some(s) => {
                    let v = self.by_name[s.as_str()];
                    let t = self.g.value(v).constant.as_ref().ok_or_else(|| {
                        Convert::Unsupported("a split sizes input that is not constant".into())
                    })?;
                    Some(t.to_i64_vec())
                }
            }
        };
        let parts = n.output.len();
        if parts == 0 {
            return Err(Convert::Bad("the node has no output".into()));
        }
        if let Some(k) = a.int("num_outputs")?
            && k as usize != parts
        {
            return Err(Convert::Bad(format!(
                "num_outputs = {k} but the node has {parts} outputs"
            )));
        }
        let sizes = match sizes {
            Some(v) if v.len() != parts || v.iter().any(|&s| !(0..=1 << 24).contains(&s)) => {
                return Err(Convert::Bad(format!(
                    "split sizes {v:?} must be {parts} non-negative sizes"
                )));
            }
            Some(v) => Some(v.iter().map(|&s| s as usize).collect()),
            None => None,
        };
        for (index, out) in n.output.iter().enumerate() {
            if out.is_empty() {
                continue;
            }
            let id = self.by_name[out.as_str()];
            self.g.nodes.push(Node {
                name: if index == 0 {
                    name.to_string()
                } else {
                    format!("{name}:{index}")
                },
                op: Op::SplitPart {
                    axis,
                    index,
                    parts,
                    sizes: sizes.clone(),
                },
                inputs: vec![Some(x)],
                outputs: vec![id],
            });
        }
        Ok(())
    }

    fn constant_value(&self, a: &Attrs) -> Result<Tensor, String> {
        if let Some(t) = a.tensor("value")? {
            return Ok(t);
        }
        if let Some(f) = a.float("value_float")? {
            return Ok(Tensor::f32(vec![], vec![f]));
        }
        if let Some(v) = a.floats("value_floats")? {
            return Ok(Tensor::f32(vec![v.len()], v));
        }
        if let Some(i) = a.int("value_int")? {
            return Ok(Tensor::i64(vec![], vec![i]));
        }
        if let Some(v) = a.ints("value_ints")? {
            return Ok(Tensor::i64(vec![v.len()], v));
        }
        Err("Constant needs one of value, value_float(s), value_int(s) (sparse and string constants are not supported)".into())
    }

    fn window(&self, a: &Attrs, pool: bool) -> Result<Window, String> {
        let kernel = match a.ints("kernel_shape")? {
            Some(k) if k.len() != 2 => {
                return Err(format!(
                    "only 2-D windows are supported, kernel_shape is {k:?}"
                ));
            }
            Some(_) => a
                .usizes("kernel_shape", 2)?
                .map(|v| [v[0], v[1]])
                .unwrap_or([0, 0]),
            None if pool => return Err("kernel_shape is required".into()),
            None => [0, 0],
        };
        let two = |n: &str| -> Result<[usize; 2], String> {
            Ok(a.usizes(n, 2)?.map(|v| [v[0], v[1]]).unwrap_or([1, 1]))
        };
        let pads = a
            .usizes("pads", 4)?
            .map(|v| [v[0], v[1], v[2], v[3]])
            .unwrap_or([0; 4]);
        let auto_pad = match a.string_or("auto_pad", "NOTSET")?.as_str() {
            "NOTSET" | "" => AutoPad::NotSet,
            "SAME_UPPER" => AutoPad::SameUpper,
            "SAME_LOWER" => AutoPad::SameLower,
            "VALID" => AutoPad::Valid,
            other => {
                return Err(format!(
                    "auto_pad '{other}' is not one of NOTSET, SAME_UPPER, SAME_LOWER, VALID"
                ));
            }
        };
        Ok(Window {
            kernel,
            strides: two("strides")?,
            dilations: two("dilations")?,
            pads,
            auto_pad,
            ceil_mode: a.int_or("ceil_mode", 0)? != 0,
        })
    }

    fn convert(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        mut inputs: Vec<Option<ValueId>>,
        name: &str,
    ) -> Result<(Op, Vec<Option<ValueId>>), Convert> {
        let op = if let Some(op) = self.convert_windowed(n, a, &mut inputs)? {
            op
        } else if let Some(op) = self.convert_elementwise(n, a, &mut inputs, name)? {
            op
        } else if let Some(op) = self.convert_layout(n, a, &mut inputs, name)? {
            op
        } else {
            self.convert_rest(n, a, &mut inputs)?
        };
        if inputs.first().copied().flatten().is_none() {
            return Err(Convert::Bad("input 0 is missing".into()));
        }
        Ok((op, inputs))
    }

    /// Convolutions, pools, matrix products and BatchNormalization; None for other operators.
    fn convert_windowed(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        inputs: &mut [Option<ValueId>],
    ) -> Result<Option<Op>, Convert> {
        let opset = self.opset;
        Ok(Some(match n.op_type.as_str() {
            "Conv" => {
                need(2, inputs)?;
                let group = a.int_or("group", 1)?;
                if group < 1 {
                    return Err(Convert::Bad(format!("group {group} must be positive")));
                }
                Op::Conv {
                    window: self.window(a, false)?,
                    group: group as usize,
                    activation: None,
                }
            }
            "ConvTranspose" => {
                need(2, inputs)?;
                let group = a.int_or("group", 1)?;
                if group < 1 {
                    return Err(Convert::Bad(format!("group {group} must be positive")));
                }
                let pair = |name: &str| -> Result<Option<[usize; 2]>, String> {
                    Ok(a.usizes(name, 2)?.map(|v| [v[0], v[1]]))
                };
                // output_shape may also list N and C (older exporters): keep the spatial pair
                let output_shape = match a.usizes("output_shape", 2) {
                    Ok(v) => v.map(|v| [v[0], v[1]]),
                    Err(_) => a.usizes("output_shape", 4)?.map(|v| [v[2], v[3]]),
                };
                Op::ConvTranspose {
                    window: self.window(a, false)?,
                    group: group as usize,
                    output_padding: pair("output_padding")?.unwrap_or([0, 0]),
                    output_shape,
                    activation: None,
                }
            }
            "MaxPool" | "AveragePool" => {
                need(1, inputs)?;
                if n.op_type == "MaxPool" && a.int_or("storage_order", 0)? != 0 {
                    return Err(Convert::Unsupported("storage_order=1".into()));
                }
                let kind = if n.op_type == "MaxPool" {
                    PoolKind::Max
                } else {
                    PoolKind::Average {
                        count_include_pad: a.int_or("count_include_pad", 0)? != 0,
                    }
                };
                Op::Pool {
                    kind,
                    window: self.window(a, true)?,
                }
            }
            "GlobalAveragePool" => Op::GlobalAvgPool { keepdims: true },
            "GlobalMaxPool" => Op::GlobalMaxPool,
            "Gemm" => {
                need(2, inputs)?;
                Op::Gemm {
                    alpha: a.float_or("alpha", 1.0)?,
                    beta: a.float_or("beta", 1.0)?,
                    trans_a: a.int_or("transA", 0)? != 0,
                    trans_b: a.int_or("transB", 0)? != 0,
                }
            }
            "MatMul" => Op::MatMul,
            "BatchNormalization" => {
                need(5, inputs)?;
                if opset >= 14 && a.int_or("training_mode", 0)? != 0 {
                    return Err(Convert::Unsupported("training_mode=1".into()));
                }
                Op::BatchNorm {
                    epsilon: a.float_or("epsilon", 1e-5)?,
                }
            }
            _ => return Ok(None),
        }))
    }

    /// Activation functions, elementwise operators, reductions, Concat, Resize and Softmax; None
    /// for other operators.
    fn convert_elementwise(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        inputs: &mut Vec<Option<ValueId>>,
        name: &str,
    ) -> Result<Option<Op>, Convert> {
        let opset = self.opset;
        Ok(Some(match n.op_type.as_str() {
            "Relu" => Op::Unary(Unary::Relu),
            "Sigmoid" => Op::Unary(Unary::Sigmoid),
            "Tanh" => Op::Unary(Unary::Tanh),
            "LeakyRelu" => Op::Unary(Unary::LeakyRelu {
                alpha: a.float_or("alpha", 0.01)?,
            }),
            "HardSwish" => Op::Unary(Unary::HardSwish),
            "Elu" => Op::Unary(Unary::Elu {
                alpha: a.float_or("alpha", 1.0)?,
            }),
            "Selu" => Op::Unary(Unary::Selu {
                alpha: a.float_or("alpha", 1.673_263_2)?,
                gamma: a.float_or("gamma", 1.050_701)?,
            }),
            "Celu" => {
                let alpha = a.float_or("alpha", 1.0)?;
                if alpha == 0.0 {
                    return Err(Convert::Unsupported("alpha=0".into()));
                }
                Op::Unary(Unary::Celu { alpha })
            }
            "Softplus" => Op::Unary(Unary::Softplus),
            "Softsign" => Op::Unary(Unary::Softsign),
            "Mish" => Op::Unary(Unary::Mish),
            "Erf" => Op::Unary(Unary::Erf),
            "Gelu" => Op::Unary(Unary::Gelu {
                tanh: match a.string_or("approximate", "none")?.as_str() {
                    "none" => false,
                    "tanh" => true,
                    other => {
                        return Err(Convert::Unsupported(format!("approximate={other}")));
                    }
                },
            }),
            "PRelu" => {
                need(2, inputs)?;
                Op::Binary(Binary::PRelu)
            }
            "HardSigmoid" => Op::Unary(Unary::HardSigmoid {
                alpha: a.float_or("alpha", 0.2)?,
                beta: a.float_or("beta", 0.5)?,
            }),
            "Clip" => {
                if opset < 11 {
                    let lo = a.float_or("min", f32::MIN)?;
                    let hi = a.float_or("max", f32::MAX)?;
                    inputs.truncate(1);
                    let lo = self.constant(&format!("{name}_min"), Tensor::f32(vec![], vec![lo]));
                    let hi = self.constant(&format!("{name}_max"), Tensor::f32(vec![], vec![hi]));
                    inputs.extend([lo, hi]);
                }
                Op::Clip
            }
            "Add" | "Sub" | "Mul" | "Div" => {
                need(2, inputs)?;
                legacy_broadcast(opset, a)?;
                Op::Binary(match n.op_type.as_str() {
                    "Add" => Binary::Add,
                    "Sub" => Binary::Sub,
                    "Mul" => Binary::Mul,
                    _ => Binary::Div,
                })
            }
            "ReduceMean" | "ReduceMax" => {
                if opset < 18 {
                    inputs.truncate(1);
                    let axes = a.ints("axes")?.map(|v| Tensor::i64(vec![v.len()], v));
                    inputs.push(axes.and_then(|t| self.constant(&format!("{name}_axes"), t)));
                }
                let (keepdims, noop_with_empty_axes) = (
                    a.int_or("keepdims", 1)? != 0,
                    a.int_or("noop_with_empty_axes", 0)? != 0,
                );
                if n.op_type == "ReduceMean" {
                    Op::ReduceMean {
                        keepdims,
                        noop_with_empty_axes,
                    }
                } else {
                    Op::ReduceMax {
                        keepdims,
                        noop_with_empty_axes,
                    }
                }
            }
            "Concat" => Op::Concat {
                axis: a
                    .int("axis")?
                    .ok_or(Convert::Bad("axis is required".into()))?,
            },
            "Resize" | "Upsample" => self.resize(n, a, inputs, name)?,
            "Softmax" => {
                let legacy = opset < 13;
                Op::Softmax {
                    axis: a.int_or("axis", if legacy { 1 } else { -1 })?,
                    coerce_2d: legacy,
                }
            }
            _ => return Ok(None),
        }))
    }

    /// Transpose, Pad, Reshape, Flatten, Squeeze, Unsqueeze, Shape, Gather and Slice; None for
    /// other operators.
    fn convert_layout(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        inputs: &mut Vec<Option<ValueId>>,
        name: &str,
    ) -> Result<Option<Op>, Convert> {
        let opset = self.opset;
        Ok(Some(match n.op_type.as_str() {
            "Transpose" => Op::Transpose {
                perm: a
                    .ints("perm")?
                    .unwrap_or_default()
                    .iter()
                    .map(|&p| p.max(0) as usize)
                    .collect(),
            },
            "Pad" => {
                let mode = match a.string_or("mode", "constant")?.as_str() {
                    "constant" => PadMode::Constant,
                    "reflect" => PadMode::Reflect,
                    "edge" => PadMode::Edge,
                    other => {
                        return Err(Convert::Unsupported(format!(
                            "mode '{other}' (supported: constant, reflect, edge)"
                        )));
                    }
                };
                if opset < 11 {
                    let pads = a
                        .ints("pads")?
                        .ok_or(Convert::Bad("pads is required".into()))?;
                    let value = a.float_or("value", 0.0)?;
                    inputs.truncate(1);
                    let p =
                        self.constant(&format!("{name}_pads"), Tensor::i64(vec![pads.len()], pads));
                    let v =
                        self.constant(&format!("{name}_value"), Tensor::f32(vec![], vec![value]));
                    inputs.extend([p, v]);
                }
                Op::Pad { mode }
            }
            "Reshape" => {
                need(2, inputs)?;
                Op::Reshape {
                    allowzero: a.int_or("allowzero", 0)? != 0,
                }
            }
            "Flatten" => Op::Flatten {
                axis: a.int_or("axis", 1)?,
            },
            "Squeeze" | "Unsqueeze" => {
                if opset < 13 {
                    inputs.truncate(1);
                    let axes = a.ints("axes")?.map(|v| Tensor::i64(vec![v.len()], v));
                    inputs.push(axes.and_then(|t| self.constant(&format!("{name}_axes"), t)));
                }
                if n.op_type == "Squeeze" {
                    Op::Squeeze
                } else {
                    Op::Unsqueeze
                }
            }
            "Shape" => Op::Shape {
                start: a.int_or("start", 0)?,
                end: a.int("end")?,
            },
            "Gather" => {
                need(2, inputs)?;
                Op::Gather {
                    axis: a.int_or("axis", 0)?,
                }
            }
            "Slice" => {
                if opset < 10 {
                    inputs.truncate(1);
                    for key in ["starts", "ends", "axes"] {
                        let v = a.ints(key)?;
                        let c = v
                            .map(|v| Tensor::i64(vec![v.len()], v))
                            .and_then(|t| self.constant(&format!("{name}_{key}"), t));
                        inputs.push(c);
                    }
                }
                need(3, inputs)?;
                Op::Slice
            }
            _ => return Ok(None),
        }))
    }

    /// Cast, ConstantOfShape, QuantizeLinear, DequantizeLinear, Identity and Dropout; any other
    /// operator is unsupported.
    fn convert_rest(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        inputs: &mut Vec<Option<ValueId>>,
    ) -> Result<Op, Convert> {
        let opset = self.opset;
        Ok(match n.op_type.as_str() {
            "Cast" => {
                let to = a
                    .int("to")?
                    .ok_or(Convert::Bad("attribute 'to' is required".into()))?;
                Op::Cast {
                    to: match to {
                        1 | 10 | 11 | 16 => DType::F32,
                        2..=7 | 9 | 12 | 13 => DType::I64,
                        other => {
                            return Err(Convert::Unsupported(format!("cast to data type {other}")));
                        }
                    },
                }
            }
            "ConstantOfShape" => {
                let t = a
                    .tensor("value")?
                    .unwrap_or_else(|| Tensor::f32(vec![1], vec![0.0]));
                let value = t.to_f32_vec().first().copied().unwrap_or(0.0);
                Op::ConstantOfShape {
                    value,
                    dtype: t.dtype(),
                }
            }
            "QuantizeLinear" | "DequantizeLinear" => {
                if a.int_or("block_size", 0)? != 0 {
                    return Err(Convert::Unsupported(
                        "blocked quantization (block_size)".into(),
                    ));
                }
                let axis = a.int_or("axis", 1)?;
                if n.op_type == "DequantizeLinear" {
                    Op::DequantizeLinear { axis }
                } else {
                    use super::proto::tensor_proto::DataType;
                    // the code type is the zero point's (uint8 when it is absent)
                    let ty = n
                        .input
                        .get(2)
                        .and_then(|z| self.elem_types.get(z))
                        .copied()
                        .unwrap_or(a.int_or("output_dtype", DataType::Uint8 as i64)? as i32);
                    let (lo, hi) = match DataType::try_from(ty) {
                        Ok(DataType::Int8) => (-128, 127),
                        Ok(DataType::Uint8) => (0, 255),
                        Ok(DataType::Int16) => (-32768, 32767),
                        Ok(DataType::Uint16) => (0, 65535),
                        _ => {
                            return Err(Convert::Unsupported(format!(
                                "codes of ONNX type {ty} (supported: int8, uint8, int16, uint16)"
                            )));
                        }
                    };
                    Op::QuantizeLinear { axis, lo, hi }
                }
            }
            "Identity" | "Dropout" => {
                if n.op_type == "Dropout" && opset < 7 && a.int_or("is_test", 1)? == 0 {
                    return Err(Convert::Unsupported(
                        "Dropout in training mode (is_test=0)".into(),
                    ));
                }
                inputs.truncate(1);
                Op::Identity
            }
            other => {
                return Err(Convert::Unsupported(format!(
                    "'{other}' is not implemented; supported operators: {}",
                    SUPPORTED_OPS.join(", ")
                )));
            }
        })
    }

    fn resize(
        &mut self,
        n: &NodeProto,
        a: &Attrs,
        inputs: &mut Vec<Option<ValueId>>,
        name: &str,
    ) -> Result<Op, Convert> {
        let opset = self.opset;
        let mode = match a.string_or("mode", "nearest")?.as_str() {
            "nearest" => ResizeMode::Nearest,
            "linear" | "bilinear" => ResizeMode::Linear,
            other => {
                return Err(Convert::Unsupported(format!(
                    "mode '{other}' (supported: nearest, linear)"
                )));
            }
        };
        if n.op_type == "Upsample" || opset < 11 {
            // Upsample (7-9) and Resize-10: scales only, asymmetric coordinates, floor for nearest.
            let scales = if n.op_type == "Upsample" && opset < 9 {
                let s = a
                    .floats("scales")?
                    .ok_or(Convert::Bad("scales is required".into()))?;
                self.constant(&format!("{name}_scales"), Tensor::f32(vec![s.len()], s))
            } else {
                inputs.get(1).copied().flatten()
            };
            *inputs = vec![inputs.first().copied().flatten(), None, scales, None];
            return Ok(Op::Resize {
                mode,
                coord: CoordMode::Asymmetric,
                nearest: NearestMode::Floor,
            });
        }
        let coord = match a
            .string_or("coordinate_transformation_mode", "half_pixel")?
            .as_str()
        {
            "half_pixel" => CoordMode::HalfPixel,
            "pytorch_half_pixel" => CoordMode::PytorchHalfPixel,
            "asymmetric" => CoordMode::Asymmetric,
            "align_corners" => CoordMode::AlignCorners,
            other => {
                return Err(Convert::Unsupported(format!(
                    "coordinate_transformation_mode '{other}' (supported: half_pixel, pytorch_half_pixel, asymmetric, align_corners)"
                )));
            }
        };
        let nearest = match a.string_or("nearest_mode", "round_prefer_floor")?.as_str() {
            "round_prefer_floor" => NearestMode::RoundPreferFloor,
            "round_prefer_ceil" => NearestMode::RoundPreferCeil,
            "floor" => NearestMode::Floor,
            "ceil" => NearestMode::Ceil,
            other => return Err(Convert::Unsupported(format!("nearest_mode '{other}'"))),
        };
        if a.int_or("antialias", 0)? != 0
            || a.has("axes")
            || a.string_or("keep_aspect_ratio_policy", "stretch")? != "stretch"
        {
            return Err(Convert::Unsupported(
                "antialias, axes and keep_aspect_ratio_policy other than their defaults".into(),
            ));
        }
        if a.int_or("exclude_outside", 0)? != 0 {
            return Err(Convert::Unsupported("exclude_outside=1".into()));
        }
        inputs.resize(4, None);
        Ok(Op::Resize {
            mode,
            coord,
            nearest,
        })
    }
}

/// Why a node could not be converted.
enum Convert {
    Bad(String),
    Unsupported(String),
}

impl From<String> for Convert {
    fn from(m: String) -> Convert {
        Convert::Bad(m)
    }
}

/// An operator's first `k` inputs must be there.
fn need(k: usize, inputs: &[Option<ValueId>]) -> Result<(), Convert> {
    if inputs.len() < k || inputs[..k].iter().any(Option::is_none) {
        return Err(Convert::Bad(format!(
            "needs at least {k} inputs, has {}",
            inputs.iter().flatten().count()
        )));
    }
    Ok(())
}

/// Opset 6's broadcasting with an explicit axis is refused.
fn legacy_broadcast(opset: i64, a: &Attrs) -> Result<(), Convert> {
    if opset < 7 && a.has("axis") {
        return Err(Convert::Unsupported(
            "opset-6 broadcasting with an explicit axis; convert the model to opset 7 or later"
                .into(),
        ));
    }
    Ok(())
}
