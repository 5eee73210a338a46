//! Human- and machine-readable reports about a graph.

pub mod flow;
pub mod gap8;
pub mod inner_loops;
pub mod inspect;
pub mod plan;
pub mod rv32;
pub mod svg;
