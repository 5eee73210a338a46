//! int8 quantization: calibration, the quantized graph, the integer interpreter (the golden
//! model of the generated C) and the per-layer error report.

pub mod arith;
pub mod calibrate;
pub mod equalize;
pub mod interp;
pub mod mixed;
pub mod qgraph;
pub mod quantize;
pub mod report;

pub use calibrate::Method;
pub use qgraph::{QGraph, QOp, QTensor, QType};
pub use quantize::{QuantOptions, quantize};
