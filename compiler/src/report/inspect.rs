//! `nfc inspect`: per layer, the operator, shapes, parameters, MACs and activation size.

use serde::Serialize;

use crate::ir::{Graph, Node, Op, numel};

/// One row of the inspection table.
#[derive(Clone, Debug, Serialize)]
pub struct Layer {
    /// node name
    pub name: String,
    /// operator (canonical name; a fused activation is appended, e.g. `Conv+Relu`)
    pub op: String,
    /// shapes of the non-constant inputs
    pub inputs: Vec<Vec<usize>>,
    /// output shape
    pub output: Vec<usize>,
    /// trained parameters (weights, biases, BN statistics, constant operands)
    pub params: usize,
    /// multiply-accumulates of one inference
    pub macs: u64,
    /// size of the output at 8 bits per element, as it deploys
    pub act_bytes: usize,
}

/// The whole inspection: layers and totals.
#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    /// the model file
    pub model: String,
    /// opset of the default domain (0 for a TFLite model)
    pub opset: i64,
    /// graph inputs: name and shape
    pub inputs: Vec<(String, Vec<usize>)>,
    /// graph outputs: name and shape
    pub outputs: Vec<(String, Vec<usize>)>,
    /// the layers in execution order
    pub layers: Vec<Layer>,
    /// sum of `params`
    pub total_params: usize,
    /// sum of `macs`
    pub total_macs: u64,
    /// sum of `act_bytes`
    pub total_act_bytes: usize,
    /// the largest single activation, in bytes at 8 bits
    pub max_act_bytes: usize,
}

/// Which inputs of an op are trained parameters.
fn param_inputs(op: &Op) -> &'static [usize] {
    match op {
        Op::Conv { .. } | Op::ConvTranspose { .. } => &[1, 2],
        Op::Gemm { .. } => &[1, 2],
        Op::MatMul => &[1],
        Op::BatchNorm { .. } => &[1, 2, 3, 4],
        Op::Binary(_) => &[0, 1],
        _ => &[],
    }
}

fn macs(g: &Graph, n: &Node) -> u64 {
    let out = &g.value(n.outputs[0]).shape;
    let input = |i: usize| {
        n.input(i)
            .map(|v| g.value(v).shape.clone())
            .unwrap_or_default()
    };
    match n.op {
        Op::Conv { .. } => {
            let w = input(1);
            (numel(out) * w.iter().skip(1).product::<usize>()) as u64
        }
        Op::ConvTranspose { .. } => {
            // every input pixel meets every tap of its group's output channels once
            let w = input(1);
            (numel(&input(0)) * w.iter().skip(1).product::<usize>()) as u64
        }
        Op::Gemm { trans_a, .. } => {
            let a = input(0);
            let k = if trans_a { a[0] } else { a[1] };
            (numel(out) * k) as u64
        }
        Op::MatMul => {
            let a = input(0);
            (numel(out) * a.last().copied().unwrap_or(1)) as u64
        }
        _ => 0,
    }
}

/// Inspects a graph.
pub fn inspect(g: &Graph) -> Inspection {
    let mut layers = Vec::new();
    for n in &g.nodes {
        let params = param_inputs(&n.op)
            .iter()
            .filter_map(|&i| n.input(i))
            .filter_map(|v| g.constant(v))
            .filter(|t| t.dtype() == crate::ir::DType::F32)
            .map(|t| t.len())
            .sum();
        let output = g.value(n.outputs[0]).shape.clone();
        let op = match &n.op {
            Op::Conv {
                activation: Some(a),
                ..
            } => {
                format!(
                    "Conv+{}",
                    match a {
                        crate::ir::Activation::Relu => "Relu",
                        crate::ir::Activation::Clip { .. } => "Clip",
                    }
                )
            }
            Op::Conv { group, .. }
                if *group > 1 && g.value(n.outputs[0]).shape.get(1) == Some(group) =>
            {
                "Conv(depthwise)".to_string()
            }
            other => other.name().to_string(),
        };
        layers.push(Layer {
            name: n.name.clone(),
            op,
            inputs: n
                .inputs
                .iter()
                .flatten()
                .filter(|&&v| g.constant(v).is_none())
                .map(|&v| g.value(v).shape.clone())
                .collect(),
            act_bytes: numel(&output),
            output,
            params,
            macs: macs(g, n),
        });
    }
    let io = |ids: &[crate::ir::ValueId]| {
        ids.iter()
            .map(|&v| (g.value(v).name.clone(), g.value(v).shape.clone()))
            .collect()
    };
    Inspection {
        model: g.source.clone(),
        opset: g.opset,
        inputs: io(&g.inputs),
        outputs: io(&g.outputs),
        total_params: layers.iter().map(|l| l.params).sum(),
        total_macs: layers.iter().map(|l| l.macs).sum(),
        total_act_bytes: layers.iter().map(|l| l.act_bytes).sum(),
        max_act_bytes: layers.iter().map(|l| l.act_bytes).max().unwrap_or(0),
        layers,
    }
}

fn dims(s: &[usize]) -> String {
    s.iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join("x")
}

/// The width of a table's layer-name column: the longest name, at least "layer".
pub fn name_width<'a>(names: impl Iterator<Item = &'a str>) -> usize {
    names.map(str::len).max().unwrap_or(5).max(5)
}

/// Thousands separators for readability.
pub fn grouped(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// The inspection as a text table.
pub fn to_text(ins: &Inspection) -> String {
    let mut s = String::new();
    let io = |v: &[(String, Vec<usize>)]| {
        v.iter()
            .map(|(n, sh)| format!("{n} {}", dims(sh)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    s.push_str(&format!(
        "model   {} ({})\ninputs  {}\noutputs {}\n\n",
        ins.model,
        if ins.opset > 0 {
            format!("opset {}", ins.opset)
        } else {
            "TFLite".to_string()
        },
        io(&ins.inputs),
        io(&ins.outputs)
    ));
    let w = ins
        .layers
        .iter()
        .map(|l| l.name.len())
        .max()
        .unwrap_or(4)
        .max(5);
    s.push_str(&format!(
        "{:>3}  {:<w$}  {:<16} {:<24} {:<14} {:>9} {:>12} {:>10}\n",
        "#", "layer", "op", "input", "output", "params", "MACs", "act bytes"
    ));
    for (i, l) in ins.layers.iter().enumerate() {
        let inputs = l
            .inputs
            .iter()
            .map(|x| dims(x))
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!(
            "{:>3}  {:<w$}  {:<16} {:<24} {:<14} {:>9} {:>12} {:>10}\n",
            i,
            l.name,
            l.op,
            inputs,
            dims(&l.output),
            grouped(l.params as u64),
            grouped(l.macs),
            grouped(l.act_bytes as u64)
        ));
    }
    s.push_str(&format!(
        "\n{} layers, {} parameters, {} MACs, {} activation bytes in all (int8), largest activation {} bytes\n",
        ins.layers.len(),
        grouped(ins.total_params as u64),
        grouped(ins.total_macs),
        grouped(ins.total_act_bytes as u64),
        grouped(ins.max_act_bytes as u64)
    ));
    s
}
