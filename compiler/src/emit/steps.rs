//! The GAP8 1x1 step functions: which tile shapes of the pointwise convolutions get one
//! (over the whole network, by MACs), in which form (returning the sums, or finishing the
//! outputs), and what each layer's kernel may call. `emit::kernel_contexts` is the one place
//! that applies the choice to the kernels; the templates print the functions and the lookups.

use serde::Serialize;

use super::kernel;
use crate::plan::schedule::{Schedule, Step};

/// A tile shape with a GAP8 1x1 step function: 8 output channels x 2 pixels over `nk` input
/// channels of `plane` elements, both constants (every input and weight load at a fixed offset
/// from one pointer), for inputs of element type `t` (8-bit, or 16-bit codes split into their
/// bytes), ending as `form` says. Shared by
/// every layer with tiles of that shape (and that form); shapes that differ in the plane alone
/// share the function where it does not read the plane ([`step_name`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PointwiseStep {
    /// the input element type ("u8", "i8" or "i16")
    pub t: &'static str,
    /// input channels of the tile
    pub nk: usize,
    /// elements per input-channel plane of the tile (input rows x width)
    pub plane: usize,
    /// what it does with its 16 sums
    pub form: StepForm,
    /// the C function's name (`nfc_dot8x2_u8_64x40_to_u8_0_255`, `..._keep`, `..._sums`)
    pub name: String,
    /// the pack function of its shape, which lays out the pixel pairs it reads
    pub pack: String,
}

/// A GAP8 1x1 pack function: a pixel pair of a tile of `nk` input channels of `plane` elements
/// (both constants) as words of 4 channels, the layout the step functions of that shape read.
/// One per shape and code width among the step functions, whatever their form and the 8-bit
/// codes' signedness (it moves bytes; 16-bit codes go as a word of their low bytes and one of
/// their high bytes).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PackFn {
    /// bytes per input code (1 or 2)
    pub code_bytes: usize,
    /// input channels of the tile
    pub nk: usize,
    /// elements per input-channel plane of the tile
    pub plane: usize,
    /// the C function's name (`nfc_pack2_64x40`)
    pub name: String,
}

/// The step functions to define: one per name (shapes whose function does not depend on the
/// plane share it), in the order of `steps`.
pub fn pointwise_step_functions(steps: &[PointwiseStep]) -> Vec<PointwiseStep> {
    let mut seen = std::collections::BTreeSet::new();
    steps
        .iter()
        .filter(|p| seen.insert(p.name.clone()))
        .cloned()
        .collect()
}

/// The pack functions the step functions need, one per shape, in shape order.
pub fn pointwise_packs(steps: &[PointwiseStep]) -> Vec<PackFn> {
    let shapes: std::collections::BTreeSet<(usize, usize, usize)> = steps
        .iter()
        .map(|p| (code_bytes(p.t), p.nk, p.plane))
        .collect();
    shapes
        .into_iter()
        .map(|(code_bytes, nk, plane)| PackFn {
            code_bytes,
            nk,
            plane,
            name: pack_name(code_bytes, nk, plane),
        })
        .collect()
}

/// Bytes per code of an input element type.
fn code_bytes(t: &str) -> usize {
    if t.ends_with("16") { 2 } else { 1 }
}

/// The C name of a pack function (`nfc_pack2_64x40`; over 16-bit codes `nfc_pack2_16_64x40`).
fn pack_name(code_bytes: usize, nk: usize, plane: usize) -> String {
    if code_bytes > 1 {
        format!("nfc_pack2_16_{nk}x{plane}")
    } else {
        format!("nfc_pack2_{nk}x{plane}")
    }
}

/// What a step function does with its 16 sums: the layer's `nfc_layer_K_out` for its tile, in
/// registers (but the sums form).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(tag = "kind")]
pub enum StepForm {
    /// requantize (every shift above 32) and store as `t` clamped to [lo, hi]; with `partial`,
    /// after adding the partial sums of the earlier input-channel tiles (the split's last tile)
    Finish {
        /// the output element type
        t: &'static str,
        /// output clamp
        lo: i32,
        /// output clamp upper bound
        hi: i32,
        /// the tile is the last of an input-channel split
        partial: bool,
        /// the left shift of the sums before the requantization (`ops::conv::pre_shift`)
        pre_shift: u32,
    },
    /// add the earlier tiles' partial sums unless the tile is the first, and keep them for the
    /// next (a tile of an input-channel split but its last)
    Keep,
    /// return the sums; the caller requantizes them in a loop (a shift of 32 or less: the
    /// 64-bit requantization written out 16 times is 3 KB of code)
    Sums,
}

impl StepForm {
    /// Whether the function takes the outputs' place (`nfc_dot8x2_out_fn`) rather than
    /// returning the sums.
    pub fn finishes(&self) -> bool {
        *self != StepForm::Sums
    }
}

/// A layer's view of a step function it may call: the tiles it is for and its name.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StepRef {
    /// input channels of the tile
    pub nk: usize,
    /// elements per input-channel plane
    pub plane: usize,
    /// for the split's last tile only (Some(true)), for the others (Some(false)), or any
    pub last: Option<bool>,
    /// what it does with the sums
    pub form: StepForm,
    /// the C function
    pub name: String,
    /// the pack function of its shape
    pub pack: String,
}

/// The step form of a 1x1 layer's tile (`last`: the last of its input-channel split): None for
/// a layer that cannot take one (not a pointwise convolution of 8-bit or 16-bit inputs), else its input
/// type and form. Every shift above 32 (the one-multiply requantization, every NanoFlowNet layer
/// but one): the tile finishes its outputs, or keeps partial sums where it is not the last of a
/// split; otherwise the sums form.
pub(super) fn step_key(k: &kernel::KernelCtx, last: bool) -> Option<(&'static str, StepForm)> {
    let t = pointwise_step_type(k)?;
    let form = if !k.conv.high_shift {
        StepForm::Sums
    } else if !last {
        StepForm::Keep
    } else {
        StepForm::Finish {
            t: k.y.t,
            lo: k.lo,
            hi: k.hi,
            partial: !k.conv.single_pass,
            pre_shift: k.conv.pre_shift,
        }
    };
    Some((t, form))
}

/// The C name of a step function. Its code depends on the plane only through the input channels
/// beyond a multiple of 4, which it reads in place: with none, tiles of every plane share one
/// function (`nfc_dot8x2_u8_64_to_u8_0_255`), else the name has the plane (`..._3x16_...`).
fn step_name(t: &str, nk: usize, plane: usize, form: StepForm) -> String {
    let code = |v: i32| {
        if v < 0 {
            format!("m{}", -(v as i64))
        } else {
            v.to_string()
        }
    };
    let base = if nk.is_multiple_of(4) {
        format!("nfc_dot8x2_{t}_{nk}")
    } else {
        format!("nfc_dot8x2_{t}_{nk}x{plane}")
    };
    match form {
        StepForm::Finish {
            t,
            lo,
            hi,
            partial,
            pre_shift,
        } => format!(
            "{base}_to_{t}_{}_{}{}{}",
            code(lo),
            code(hi),
            if pre_shift > 0 {
                format!("_shl{pre_shift}")
            } else {
                String::new()
            },
            if partial { "_after_partial" } else { "" }
        ),
        StepForm::Keep => format!("{base}_keep"),
        StepForm::Sums => format!("{base}_sums"),
    }
}

/// Share of the pointwise MACs, in percent, that the step functions cover at least.
const STEP_COVERAGE_PERCENT: usize = 95;

/// At most this many step functions (0.3 KB of L2 code each).
const MAX_STEPS: usize = 32;

/// The tile shapes of pointwise convolutions that get a GAP8 8x2 step function:
/// over the whole network, the (input type, form, shape) keys whose tiles do the most MACs in
/// groups of 8 channels ([`step_macs`]), largest first, until they cover 95% of those MACs (at
/// most 32). `kernels` need
/// `single_pass` set. A function is shared by every layer with tiles of its key, and every
/// layer's kernel looks its tile up among all of its input type and forms, so layers with the
/// same constants still compile to the same code (which gcc folds). Ties go to the smaller key,
/// so the choice depends on the schedule alone.
pub(super) fn pointwise_steps(s: &Schedule, kernels: &[kernel::KernelCtx]) -> Vec<PointwiseStep> {
    use std::collections::BTreeMap;
    type Key = (&'static str, StepForm, usize, usize);
    let mut by_shape: BTreeMap<Key, usize> = BTreeMap::new();
    let mut all = 0usize;
    for st in &s.steps {
        if let Step::Kernel { layer, tile, .. } = st {
            let k = &kernels[*layer];
            if let Some((t, form)) = step_key(k, tile.last) {
                let nk = tile.in_channels.1 - tile.in_channels.0;
                let plane = (tile.in_rows.1 - tile.in_rows.0) * k.w;
                let macs = step_macs(tile, k.ow);
                if macs > 0 {
                    *by_shape.entry((t, form, nk, plane)).or_default() += macs;
                    all += macs;
                }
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
        .map(|((t, form, nk, plane), _)| PointwiseStep {
            t,
            nk,
            plane,
            form,
            name: step_name(t, nk, plane, form),
            pack: pack_name(code_bytes(t), nk, plane),
        })
        .collect()
}

/// The MACs of a 1x1 tile that a step function can run: those of its groups of 8 output
/// channels (a tile's other channels take the general 4-channel step).
pub fn step_macs(tile: &crate::plan::schedule::KernelTile, ow: usize) -> usize {
    let span = |r: (usize, usize)| r.1 - r.0;
    span(tile.channels) / 8 * 8 * span(tile.in_channels) * span(tile.rows) * ow
}

/// The step functions a layer's kernel may call: those of its input type and of the forms its
/// tiles take (both of a split: `Keep` for all but the last tile, `Finish` for it), with the
/// tiles each is for.
pub(super) fn layer_steps(k: &kernel::KernelCtx, steps: &[PointwiseStep]) -> Vec<StepRef> {
    let forms: Vec<(Option<bool>, (&'static str, StepForm))> = if k.conv.single_pass {
        step_key(k, true)
            .map(|key| (None, key))
            .into_iter()
            .collect()
    } else {
        [false, true]
            .into_iter()
            .filter_map(|last| step_key(k, last).map(|key| (Some(last), key)))
            .collect()
    };
    let mut refs = Vec::new();
    for p in steps {
        for &(last, (t, form)) in &forms {
            if p.t == t && p.form == form {
                // a sums-form split takes the same function for every tile
                let last = if form == StepForm::Sums { None } else { last };
                refs.push(StepRef {
                    nk: p.nk,
                    plane: p.plane,
                    last,
                    form,
                    name: p.name.clone(),
                    pack: p.pack.clone(),
                });
            }
        }
    }
    refs.dedup();
    refs
}

/// How the GAP8 form of layer `k` splits `tile` between the cores where it runs the tile's
/// whole groups of 8 channels through step functions: (column segments per row, chunks of the
/// groups), from [`crate::plan::core_split::packed_split`], the rule the planner prices; (0, 0)
/// where the layer takes no step function or the tile has no whole group. The emitter writes it
/// into the tile's table entry; the kernel uses it only with a step function for the tile.
pub fn tile_split(
    k: &kernel::KernelCtx,
    tile: &crate::plan::schedule::KernelTile,
) -> (usize, usize) {
    let groups = (tile.channels.1 - tile.channels.0) / 8;
    let Some(t) = pointwise_step_type(k).filter(|_| groups > 0) else {
        return (0, 0);
    };
    let counts = crate::plan::core_split::StepCounts::of(code_bytes(t));
    crate::plan::core_split::packed_split(groups, tile.rows.1 - tile.rows.0, k.ow, counts)
}

/// L1 bytes of a core's packing buffer per input channel for layer `k`'s tiles (the stride
/// between the cores' buffers), from the counts the planner reserves them by; 0 for a layer
/// without step functions.
pub(super) fn pack_bytes_per_channel(k: &kernel::KernelCtx) -> usize {
    pointwise_step_type(k).map_or(0, |t| {
        crate::plan::core_split::StepCounts::of(code_bytes(t)).pack_bytes_per_channel
    })
}

/// The input type of a pointwise convolution that can take the 8x2 step (8-bit or 16-bit
/// codes).
fn pointwise_step_type(k: &kernel::KernelCtx) -> Option<&'static str> {
    (k.kind == "conv" && k.conv.pointwise)
        .then_some(k.x.t)
        .filter(|t| matches!(*t, "u8" | "i8" | "i16"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are C identifiers: a negative clamp bound is spelled with an `m`.
    #[test]
    fn step_names_are_identifiers() {
        let finish = StepForm::Finish {
            t: "i8",
            lo: -128,
            hi: 127,
            partial: true,
            pre_shift: 0,
        };
        assert_eq!(
            step_name("i8", 64, 40, finish),
            "nfc_dot8x2_i8_64_to_i8_m128_127_after_partial"
        );
        assert_eq!(
            step_name("u8", 3, 16, StepForm::Sums),
            "nfc_dot8x2_u8_3x16_sums"
        );
    }
}
