//! TFLite: a bounds-checked FlatBuffers reader, the subset of TFLite's schema nfc reads, and
//! import of a model (float, float16 or int8) into nfc's NCHW IR.

mod flatbuf;
mod import;
pub mod opcodes;
mod operators;
pub mod schema;

pub use import::{NHWC_AXIS, SUPPORTED_OPS, import_bytes, is_tflite};
