//! What nfc does with each ONNX operator it imports, per stage: the float interpreter, the int8
//! quantizer and the GAP8 C. The user guide's operator table (docs/operators.md) is [`markdown`] of [`TABLE`];
//! `tests/operator_table.rs` holds the page to it, the table to the importer's
//! [`crate::onnx::SUPPORTED_OPS`], and every row's claim to what `nfc compile` does with a model
//! of that operator.

/// How the int8 GAP8 back end treats an operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gap8 {
    /// a kernel of this family computes it (the family's module in `ops/`)
    Kernel(&'static str),
    /// a canonicalizing pass rewrites it into the named form before quantization
    Rewritten(&'static str),
    /// no kernel: its output shares its input's bytes (concat, reshape)
    Alias,
    /// evaluated at compile time: shape plumbing on static shapes and constants
    Folded,
    /// not compiled; `nfc compile` stops before calibrating and says so
    No(&'static str),
}

/// One row of the operator table.
#[derive(Clone, Copy, Debug)]
pub struct OpSupport {
    /// the ONNX operator (default domain)
    pub op: &'static str,
    /// what the importer and float interpreter cover
    pub float: &'static str,
    /// what the int8 GAP8 back end does with it
    pub gap8: Gap8,
    /// the forms and limits of the GAP8 treatment
    pub note: &'static str,
}

const fn row(op: &'static str, float: &'static str, gap8: Gap8, note: &'static str) -> OpSupport {
    OpSupport {
        op,
        float,
        gap8,
        note,
    }
}

/// Every imported operator, alphabetically.
pub const TABLE: &[OpSupport] = &[
    row(
        "Add",
        "numpy broadcasting",
        Gap8::Kernel("binary"),
        "second operand computed with the output's shape, one value per channel, or a single constant (either order); a constant after a Conv is folded into its bias",
    ),
    row(
        "AveragePool",
        "pads, count_include_pad, ceil_mode, dilations",
        Gap8::Kernel("pool"),
        "",
    ),
    row(
        "BatchNormalization",
        "inference mode",
        Gap8::Rewritten(
            "folded into the Conv or ConvTranspose before it; otherwise a depthwise 1x1 Conv",
        ),
        "",
    ),
    row(
        "Cast",
        "all numeric types",
        Gap8::Folded,
        "on shapes and constants (on activations: not compiled)",
    ),
    row("Celu", "alpha", Gap8::Kernel("unary"), "a table"),
    row(
        "Clip",
        "attribute (opset < 11) and input bounds",
        Gap8::Kernel("unary"),
        "a clamp, or the producing convolution's activation",
    ),
    row(
        "Concat",
        "any axis",
        Gap8::Alias,
        "channels of computed tensors and graph inputs; on shapes folded",
    ),
    row(
        "Constant",
        "value, value_float(s), value_int(s)",
        Gap8::Folded,
        "",
    ),
    row("ConstantOfShape", "", Gap8::Folded, ""),
    row(
        "Conv",
        "groups, strides, dilations, pads, auto_pad",
        Gap8::Kernel("conv"),
        "dense and depthwise; other groupings as one dense Conv per group (a channel gather each, then a Concat); a channel multiplier as a gather that repeats each channel, then a depthwise Conv",
    ),
    row(
        "ConvTranspose",
        "groups, strides, dilations, pads, output_padding, output_shape, auto_pad",
        Gap8::Kernel("conv"),
        "dense and depthwise, no dilation",
    ),
    row(
        "DequantizeLinear",
        "per tensor and per axis, int8/uint8/int16/int32 codes",
        Gap8::Folded,
        "on weights; after a QuantizeLinear on an activation: the pair is the model's range for it",
    ),
    row(
        "Div",
        "numpy broadcasting",
        Gap8::Rewritten("Mul by the reciprocal, when the divisor is a constant"),
        "by a computed tensor: not compiled",
    ),
    row("Dropout", "inference mode", Gap8::Rewritten("removed"), ""),
    row("Elu", "alpha", Gap8::Kernel("unary"), "a table"),
    row(
        "Erf",
        "yes",
        Gap8::Kernel("unary"),
        "a table (GELU as older exporters write it: the Erf table, Muls and an Add)",
    ),
    row("Flatten", "any axis", Gap8::Alias, "a reshape"),
    row(
        "Gather",
        "any axis",
        Gap8::Folded,
        "on shapes and constants; on an image's channels by constant indices (`x[:, 0]`, `x[:, [2, 0]]`) a channel gather (`ops::gather`); other axes of activations: not compiled",
    ),
    row(
        "Gelu",
        "opset 20, approximate none and tanh",
        Gap8::Kernel("unary"),
        "a table",
    ),
    row(
        "Gemm",
        "alpha, beta, transposes",
        Gap8::Rewritten("a Conv over the image the row was flattened or pooled from"),
        "one row by constant weights",
    ),
    row("GlobalAveragePool", "", Gap8::Kernel("pool"), ""),
    row(
        "GlobalMaxPool",
        "",
        Gap8::Rewritten("a MaxPool whose window is the whole image"),
        "",
    ),
    row(
        "HardSigmoid",
        "alpha, beta",
        Gap8::Kernel("unary"),
        "a table",
    ),
    row(
        "HardSwish",
        "opset 14; the forms older exporters write",
        Gap8::Kernel("unary"),
        "a table",
    ),
    row("Identity", "", Gap8::Rewritten("removed"), ""),
    row("LeakyRelu", "alpha", Gap8::Kernel("unary"), "a table"),
    row(
        "MatMul",
        "numpy semantics",
        Gap8::Rewritten("a Conv over the image the row was flattened or pooled from"),
        "one row by constant weights",
    ),
    row(
        "MaxPool",
        "pads, ceil_mode, dilations",
        Gap8::Kernel("pool"),
        "",
    ),
    row("Mish", "opset 18", Gap8::Kernel("unary"), "a table"),
    row(
        "Mul",
        "numpy broadcasting",
        Gap8::Kernel("binary"),
        "as Add; `x * sigmoid(x)` is SiLU, a table; by a constant after a Conv (one per channel or one): folded into its weights",
    ),
    row(
        "PRelu",
        "slope broadcast to the input",
        Gap8::Rewritten("a LeakyRelu (one slope), or Relu(x) * (1 - s) + x * s (one per channel)"),
        "a constant slope, one value or one per channel",
    ),
    row(
        "Pad",
        "constant, reflect, edge, negative pads, axes",
        Gap8::Rewritten(
            "folded into the Conv or AveragePool after it, or a MaxPool of values that cannot be negative; otherwise a depthwise 1x1 Conv with the pads; a pad of the channels a 1x1 Conv copying the channels into place",
        ),
        "zero pads of C, H and W only",
    ),
    row(
        "QuantizeLinear",
        "per tensor and per axis, int8/uint8/int16/uint16 codes",
        Gap8::Rewritten(
            "with its DequantizeLinear: the model's range for the tensor (a Clip after a Conv, a Relu where the range starts at 0)",
        ),
        "QDQ models compile without samples",
    ),
    row(
        "ReduceMax",
        "axes as attribute or input",
        Gap8::Rewritten("a MaxPool whose window is the whole image"),
        "over H and W",
    ),
    row(
        "ReduceMean",
        "axes as attribute or input",
        Gap8::Rewritten("GlobalAveragePool"),
        "over H and W",
    ),
    row(
        "Relu",
        "",
        Gap8::Kernel("unary"),
        "a clamp, or the producing convolution's activation",
    ),
    row("Reshape", "allowzero", Gap8::Alias, ""),
    row(
        "Resize",
        "nearest (four roundings), linear; every coordinate mode; scales or sizes",
        Gap8::Kernel("resize"),
        "spatial, integer factors",
    ),
    row("Selu", "alpha, gamma", Gap8::Kernel("unary"), "a table"),
    row("Shape", "start, end", Gap8::Folded, ""),
    row("Sigmoid", "", Gap8::Kernel("unary"), "a table"),
    row(
        "Slice",
        "starts, ends, axes, steps",
        Gap8::Rewritten(
            "a channel gather (`ops::gather`) when it slices the channels; a depthwise Conv with a one-hot window when it slices H and W (after a gather when it slices the channels too)",
        ),
        "on shapes and constants folded; backwards along H or W: not compiled",
    ),
    row(
        "Softmax",
        "any axis; opset < 13 2-D coercion",
        Gap8::No("left to the application: export without the final Softmax"),
        "",
    ),
    row("Softplus", "yes", Gap8::Kernel("unary"), "a table"),
    row("Softsign", "yes", Gap8::Kernel("unary"), "a table"),
    row(
        "Split",
        "sizes as attribute or input, equal parts, num_outputs",
        Gap8::Rewritten(
            "one channel gather (`ops::gather`) per part along the channels; along H or W one depthwise Conv with a one-hot window per part",
        ),
        "along the channels (torch.chunk), H or W",
    ),
    row(
        "Squeeze",
        "axes as attribute or input",
        Gap8::Alias,
        "a reshape",
    ),
    row(
        "Sub",
        "numpy broadcasting",
        Gap8::Kernel("binary"),
        "as Add",
    ),
    row("Tanh", "", Gap8::Kernel("unary"), "a table"),
    row(
        "Transpose",
        "any permutation",
        Gap8::No("except layout Transposes and ShuffleNet's channel shuffle"),
        "NHWC/NCHW Transposes moved through elementwise layers, Pad, reductions and Concat until they cancel (a channels-last graph input or output becomes NCHW, a graph output [1, C, N] -> [1, N, C] stays [1, C, N]); one that moves only axes of size 1 is a Reshape; Reshape to [N, g, C/g, H, W], Transpose [0, 2, 1, 3, 4], Reshape back: a channel gather",
    ),
    row(
        "Unsqueeze",
        "axes as attribute or input",
        Gap8::Alias,
        "a reshape",
    ),
    row(
        "Upsample",
        "opsets 7 to 9",
        Gap8::Kernel("resize"),
        "as Resize",
    ),
];

/// The operator table as Markdown, the form docs/operators.md carries.
pub fn markdown() -> String {
    let mut s = String::from(
        "| ONNX operator | float (import, interpreter) | int8 GAP8 code | forms and limits |\n\
         | --- | --- | --- | --- |\n",
    );
    for r in TABLE {
        let gap8 = match r.gap8 {
            Gap8::Kernel(family) => format!("kernel (`ops::{family}`)"),
            Gap8::Rewritten(into) => format!("rewritten: {into}"),
            Gap8::Alias => "no kernel: shares its input's bytes".to_string(),
            Gap8::Folded => "folded at compile time".to_string(),
            Gap8::No(why) => format!("no: {why}"),
        };
        let float = if r.float.is_empty() { "yes" } else { r.float };
        s.push_str(&format!("| {} | {float} | {gap8} | {} |\n", r.op, r.note));
    }
    s
}
