//! Human- and machine-readable reports about a graph.

pub mod inspect;
