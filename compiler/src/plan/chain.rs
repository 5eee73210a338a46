//! Elementwise chains: an elementwise layer (a Mul, Add or table) whose only reader is another
//! elementwise layer is computed on that layer's tiles, so its output never leaves L1.
//!
//! The squeeze-excitation gate followed by its residual Add (`x * gate + x`) is the case that
//! matters: apart, the gate's output goes to L3 and comes back for the Add, which at the
//! deployment budgets costs more micro-DMA time than both kernels compute. Chained, every tile
//! loads the head's operands and the tail's second operand, runs the head's kernel into an L1
//! intermediate (`L1Layout::mid`) and the tail's kernel from it, and stores the tail's output.
//! The integer arithmetic is unchanged: each kernel computes what it computes on its own, so
//! the intermediate holds exactly the codes the head would have stored.
//!
//! The pair is planned as the tail's layer with one [`Geometry`] that covers both kernels
//! ([`geometry`]): the head's input rows and channels are the tail's (both map row to row and
//! channel to channel), the input tile holds the head's operands then the tail's same-shape
//! second operand (unless that is the head's first, which is loaded once), the constants slot the
//! head's constants then the tail's.

use super::tile::{ChainHead, Geometry, RowMap};
use crate::ops::Family;
use crate::quant::QGraph;

/// Whether a family's kernel maps every element to the element at the same place: the kernels
/// a chain can hold.
fn elementwise(f: &Family) -> bool {
    matches!(f, Family::Binary(_) | Family::Unary(_))
}

/// The geometry of the chain head `i` -> tail `j` (layer indices), or None when the two cannot
/// be chained: both elementwise with the same shape throughout, and `j` reading `i`'s output as
/// its streamed first operand only. (That `j` is the only reader of `i`'s output, and that the
/// output is not a graph output, the caller checks, as for every fusion.)
pub fn geometry(
    q: &QGraph,
    families: &[Family],
    geos: &[Option<Geometry>],
    i: usize,
    j: usize,
) -> Option<Geometry> {
    let (head, tail) = (geos[i].as_ref()?, geos[j].as_ref()?);
    let (li, lj) = (&q.layers[i], &q.layers[j]);
    let same_map = |g: &Geometry| g.channelwise && g.rows == RowMap::Same && g.input == g.output;
    if !elementwise(&families[i])
        || !elementwise(&families[j])
        || !same_map(head)
        || !same_map(tail)
        || head.output != tail.input
        || head.head.is_some()
        || lj.inputs.first() != Some(&li.output)
        || lj.inputs[1..].contains(&li.output)
    {
        return None;
    }
    // the tail streams its first operand (the intermediate, `head.out_bytes` per element) and a
    // same-shape second operand: what is beyond the first is loaded with the head's operands,
    // unless it is the head's own first operand, already in the tile (`x * gate + x`)
    let tail_side = if rereads_input(q, i, j) {
        0
    } else {
        tail.in_bytes.checked_sub(head.out_bytes)?
    };
    Some(Geometry {
        class: tail.class,
        input: head.input,
        in_bytes: head.in_bytes + tail_side,
        output: tail.output,
        out_bytes: tail.out_bytes,
        rows: RowMap::Same,
        channelwise: true,
        weights_per_pair: 0,
        params_per_channel: head.params_per_channel + tail.params_per_channel,
        work: tail.work,
        head: Some(ChainHead {
            class: head.class,
            work: head.work,
            mid_bytes: head.out_bytes,
            wide: head.wide,
        }),
        wide: tail.wide,
    })
}

/// Whether the chain's tail `j` takes the head `i`'s first operand as its second one (`x * gate
/// + x`): the tile holds it once and both kernels read it there.
pub fn rereads_input(q: &QGraph, i: usize, j: usize) -> bool {
    q.layers[j].inputs.get(1) == q.layers[i].inputs.first()
}
