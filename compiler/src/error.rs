//! The library's error type. Every variant names what the user needs to find the problem: the
//! file, the node and its operator, and what to do about it.

use std::path::PathBuf;

/// Result with nfc's error.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in nfc, as one user-facing message each.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// the file
        path: PathBuf,
        /// the OS error (kept out of the error chain so it is printed once)
        error: std::io::Error,
    },
    /// The file is not a well-formed model (protobuf decoding, inconsistent tensors, bad graph).
    #[error("{file}: malformed model: {msg}")]
    Malformed {
        /// the model file
        file: String,
        /// what is wrong
        msg: String,
    },
    /// A node uses an operator (or a variant of one) nfc does not implement.
    #[error(
        "{file}: node '{node}': unsupported operator {op} (domain '{domain}', opset {opset}): {msg}"
    )]
    Unsupported {
        /// the model file
        file: String,
        /// node name
        node: String,
        /// operator type
        op: String,
        /// operator domain ("" is the default ONNX domain)
        domain: String,
        /// the opset of that domain in the model
        opset: i64,
        /// what is unsupported and what is
        msg: String,
    },
    /// A node's inputs do not fit its operator (shapes, ranks, attributes, non-constant parameters).
    #[error("{file}: node '{node}' ({op}): {msg}")]
    Node {
        /// the model file
        file: String,
        /// node name
        node: String,
        /// operator type
        op: String,
        /// what is wrong
        msg: String,
    },
    /// A tensor file (.npy, .pgm, .png) could not be used.
    #[error("{}: {msg}", path.display())]
    Data {
        /// the file
        path: PathBuf,
        /// what is wrong
        msg: String,
    },
    /// A layer the C emitter cannot generate code for yet.
    #[error("{file}: layer '{layer}' ({op}): the C emitter {msg}")]
    Codegen {
        /// the model the build comes from
        file: String,
        /// layer name
        layer: String,
        /// quantized operator
        op: String,
        /// what is not supported
        msg: String,
    },
    /// A layer's smallest tile does not fit the L1 budget.
    #[error(
        "{file}: layer '{layer}' does not fit L1 = {l1} B even with its smallest tile; it needs --l1 {needed} or more"
    )]
    L1Budget {
        /// the model
        file: String,
        /// the layer
        layer: String,
        /// the L1 budget given
        l1: usize,
        /// the smallest L1 budget that fits the layer
        needed: usize,
    },
    /// The L2 budget cannot hold the staging buffers L3 streams pass through.
    #[error(
        "{file}: L2 = {l2} B cannot hold the L3 staging buffers of layer '{layer}'; it needs --l2 {needed} or more for them alone (a larger L2 changes what spills to L3, and so the staging; `nfc sweep` plans a range of budgets)"
    )]
    L2Budget {
        /// the model
        file: String,
        /// the layer needing the most staging
        layer: String,
        /// the L2 budget given
        l2: usize,
        /// the staging the plan at this budget needs: a lower bound on a budget that plans
        needed: usize,
    },
    /// L3 cannot hold the weight image and the activations spilled to it.
    #[error(
        "{file}: L3 = {l3} B cannot hold the weight image ({weights} B) and the activations spilled to L3 ({spilled} B); it needs --l3 {needed} or more{hint}"
    )]
    L3Budget {
        /// the model
        file: String,
        /// the L3 budget given
        l3: usize,
        /// bytes of the weight image
        weights: usize,
        /// bytes of spilled activations
        spilled: usize,
        /// weights + spilled
        needed: usize,
        /// what else helps ("", or that more L2 spills less)
        hint: &'static str,
    },
    /// Nodes the GAP8 back end cannot compile, all of them, found before calibration.
    #[error(
        "{file}: {} node(s) cannot be compiled for GAP8 (found before calibrating): {}",
        problems.len(),
        problems.join("; ")
    )]
    UnsupportedNodes {
        /// the model
        file: String,
        /// one "node 'NAME' (OP): what" per node
        problems: Vec<String>,
    },
    /// A graph structure the planner does not handle.
    #[error("{file}: {msg}")]
    Unplannable {
        /// the model
        file: String,
        /// what is not handled
        msg: String,
    },
    /// A stage's output failed the verifier that runs after it: a bug in nfc, never in the model.
    #[error(
        "{file}: internal error: the {stage} failed its check (please report this): {}",
        problems.join("; ")
    )]
    Verify {
        /// the model
        file: String,
        /// the stage whose output was checked ("quantized graph", "schedule", ...)
        stage: &'static str,
        /// every violation found (at most a few dozen)
        problems: Vec<String>,
    },
    /// The user's request does not fit the model (input names, shapes, flags).
    #[error("{0}")]
    Usage(String),
}

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.into(),
            error: source,
        }
    }
}
