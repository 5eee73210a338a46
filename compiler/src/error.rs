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
