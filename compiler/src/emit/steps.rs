//! The GAP8 1x1 step functions: which tile shapes of the 8-bit pointwise convolutions get one
//! (over the whole network, by MACs), in which form (returning the sums, or finishing the
//! outputs), and what each layer's kernel may call. `emit::kernel_contexts` is the one place
//! that applies the choice to the kernels; the templates print the functions and the lookups.

use serde::Serialize;

use super::kernel;
use crate::plan::schedule::{Schedule, Step};

/// A GAP8 1x1 step function: 8 output channels x 2 pixels over `nk` input channels of `plane`
/// elements, both constants (every input and weight load at a fixed offset from one pointer),
/// for 8-bit inputs of element type `t`; with `out`, it also requantizes and stores its 16
/// outputs (for layers that keep no partial sums), else it returns the sums. Shared by every
/// layer with tiles of that shape (and that output).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PointwiseStep {
    /// the input element type ("u8" or "i8")
    pub t: &'static str,
    /// input channels of the tile
    pub nk: usize,
    /// elements per input-channel plane of the tile (input rows x width)
    pub plane: usize,
    /// the requantization it ends with, None for the sums
    pub out: Option<StepOutput>,
    /// the C function's name (`nfc_dot8x2_u8_64x40`, `nfc_dot8x2_u8_64x40_to_u8_0_255`)
    pub name: String,
}

/// How a step function that finishes its outputs requantizes them (the layer's
/// `nfc_layer_K_out` without partial sums, every shift above 32): the output type and clamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub struct StepOutput {
    /// the output element type
    pub t: &'static str,
    /// output clamp
    pub lo: i32,
    /// output clamp upper bound
    pub hi: i32,
}

/// A layer's view of a step function it may call: the tile shape it is for and its name.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StepRef {
    /// input channels of the tile
    pub nk: usize,
    /// elements per input-channel plane
    pub plane: usize,
    /// the C function
    pub name: String,
}

/// The step functions a 1x1 layer can call are those of its input type and its output: None
/// for a layer that cannot take one (not a pointwise convolution of 8-bit inputs). A layer
/// without partial sums whose every shift is above 32 (the one-multiply requantization, every
/// NanoFlowNet layer but one) takes the finishing form; the others the sums form, whose caller
/// requantizes in a loop (the 64-bit requantization written out 16 times is 3 KB of code).
pub(super) fn step_key(k: &kernel::KernelCtx) -> Option<(&'static str, Option<StepOutput>)> {
    let t = pointwise_step_type(k)?;
    let out = (k.conv.single_pass && k.conv.high_shift).then_some(StepOutput {
        t: k.y.t,
        lo: k.lo,
        hi: k.hi,
    });
    Some((t, out))
}

/// The C name of a step function.
fn step_name(t: &str, nk: usize, plane: usize, out: Option<StepOutput>) -> String {
    let code = |v: i32| {
        if v < 0 {
            format!("m{}", -(v as i64))
        } else {
            v.to_string()
        }
    };
    let mut name = format!("nfc_dot8x2_{t}_{nk}x{plane}");
    if let Some(o) = out {
        name += &format!("_to_{}_{}_{}", o.t, code(o.lo), code(o.hi));
    }
    name
}

/// Share of the 8-bit pointwise MACs, in percent, that the step functions cover at least.
const STEP_COVERAGE_PERCENT: usize = 95;

/// At most this many step functions (0.3 KB of L2 code each).
const MAX_STEPS: usize = 32;

/// The tile shapes of 8-bit-input pointwise convolutions that get a GAP8 8x2 step function:
/// over the whole network, the (input type, output, shape) keys whose tiles do the most MACs,
/// largest first, until they cover 95% of those MACs (at most 32). `kernels` need
/// `single_pass` set (a layer with partial sums takes the sums form). A function is shared by
/// every layer with tiles of its key, and every layer's kernel looks its tile up among all of
/// its input type and output, so layers with the same constants still compile to the same code
/// (which gcc folds). Ties go to the smaller key, so the choice depends on the schedule alone.
pub fn pointwise_steps(s: &Schedule, kernels: &[kernel::KernelCtx]) -> Vec<PointwiseStep> {
    use std::collections::BTreeMap;
    type Key = (&'static str, Option<StepOutput>, usize, usize);
    let mut by_shape: BTreeMap<Key, usize> = BTreeMap::new();
    let mut all = 0usize;
    for st in &s.steps {
        if let Step::Kernel { layer, tile, .. } = st {
            let k = &kernels[*layer];
            if let Some((t, out)) = step_key(k) {
                let nk = tile.in_channels.1 - tile.in_channels.0;
                let plane = (tile.in_rows.1 - tile.in_rows.0) * k.w;
                let macs =
                    (tile.channels.1 - tile.channels.0) * nk * (tile.rows.1 - tile.rows.0) * k.ow;
                *by_shape.entry((t, out, nk, plane)).or_default() += macs;
                all += macs;
            }
        }
    }
    let mut ranked: Vec<_> = by_shape.into_iter().collect();
    ranked.sort_by_key(|&(key, macs)| (std::cmp::Reverse(macs), key));
    let mut covered = 0;
    ranked
        .into_iter()
        .take(MAX_STEPS)
        .take_while(|&(_, macs)| {
            let take = 100 * covered < STEP_COVERAGE_PERCENT * all;
            covered += macs;
            take
        })
        .map(|((t, out, nk, plane), _)| PointwiseStep {
            t,
            nk,
            plane,
            out,
            name: step_name(t, nk, plane, out),
        })
        .collect()
}

/// The input type of a pointwise convolution that can take the 8x2 step (8-bit inputs).
fn pointwise_step_type(k: &kernel::KernelCtx) -> Option<&'static str> {
    (k.kind == "conv" && k.conv.pointwise)
        .then_some(k.x.t)
        .filter(|t| matches!(*t, "u8" | "i8"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are C identifiers: a negative clamp bound is spelled with an `m`.
    #[test]
    fn step_names_are_identifiers() {
        let out = StepOutput {
            t: "i8",
            lo: -128,
            hi: 127,
        };
        assert_eq!(
            step_name("i8", 64, 40, Some(out)),
            "nfc_dot8x2_i8_64x40_to_i8_m128_127"
        );
        assert_eq!(step_name("u8", 3, 16, None), "nfc_dot8x2_u8_3x16");
    }
}
