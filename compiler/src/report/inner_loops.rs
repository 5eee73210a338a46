//! Static inner-loop counts of the GAP8 kernel form, read from `objdump -d` of
//! `BUILD/gap8-bare/nfc.elf`: per kernel function, its innermost loops (a backward branch and
//! its target, containing no other), and for the hottest one the instructions it executes per
//! iteration and the MACs (4 per `pv.sdotsp.b`, `pv.sdotusp.b` and their non-accumulating
//! `pv.dotsp.b`, `pv.dotusp.b`; 1 per `mul` in a function
//! without dot products, where multiplies are the MACs) or output stores
//! it does. Instructions per MAC of the inner loop is the figure a cycle-level simulator turns
//! into MAC/cycle (RI5CY issues about one instruction per cycle), without needing one.

use std::collections::BTreeMap;

/// One decoded line of a disassembly.
#[derive(Clone, Debug, PartialEq)]
struct Insn {
    addr: u64,
    word: u32,
    mnemonic: String,
    operands: String,
}

/// The hottest innermost loop of one function.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct InnerLoop {
    /// instructions from the loop's first to its backward branch
    pub instructions: usize,
    /// multiply-accumulates one iteration does
    pub macs: usize,
    /// stores one iteration does, other than to the stack
    pub stores: usize,
    /// bytes those stores write (an elementwise kernel's GAP8 form stores 4 codes a word)
    pub stored_bytes: usize,
    /// GAP8 instructions (dot products, packs, clip) in the loop
    pub xpulp: usize,
    /// of those, the 4-way dot products (over 16-bit codes split into their bytes, two of them
    /// make 4 MACs, not 8)
    pub dots: usize,
}

impl InnerLoop {
    /// Instructions per MAC for a kernel that does MACs (`macs_kernel`), else per byte stored
    /// (an output element of 8-bit codes); None when the loop has none of the unit.
    pub fn per_unit(&self, macs_kernel: bool) -> Option<(f64, &'static str)> {
        if macs_kernel {
            (self.macs > 0).then(|| (self.instructions as f64 / self.macs as f64, "MAC"))
        } else {
            (self.stored_bytes > 0)
                .then(|| (self.instructions as f64 / self.stored_bytes as f64, "byte"))
        }
    }
}

/// The GAP8 instructions the kernels use, which objdump prints as `.4byte`: (name, opcode,
/// funct3, funct7, MACs), the encodings of `runtime/nfc_kernels.h`.
pub const XPULP: [(&str, u32, u32, u32, usize); 15] = [
    ("pv.sdotsp.b", 0x57, 1, 0x5C, 4),
    ("pv.sdotusp.b", 0x57, 1, 0x54, 4),
    ("pv.dotsp.b", 0x57, 1, 0x4C, 4),
    ("pv.dotusp.b", 0x57, 1, 0x44, 4),
    ("pv.packhi.b", 0x57, 1, 0x6C, 0),
    ("pv.packlo.b", 0x57, 1, 0x70, 0),
    ("p.clip", 0x33, 1, 0x0A, 0),  // immediate bound
    ("p.clipu", 0x33, 2, 0x0A, 0), // immediate bound
    // the byte index's low bit is funct7's
    ("pv.extract.b", 0x57, 7, 0x3C, 0),
    ("pv.extract.b", 0x57, 7, 0x3D, 0),
    ("pv.extractu.b", 0x57, 7, 0x48, 0),
    ("pv.extractu.b", 0x57, 7, 0x49, 0),
    // funct7 is the shift (bits 25..29), matched on its top bits (00)
    ("p.addRNi", 0x5B, 6, 0, 0),
    // the shift in rs2: funct7 0100000, top bits 01
    ("p.addRN", 0x5B, 6, 1, 0),
    ("p.lw (register offset)", 0x03, 7, 0x10, 0),
];

/// The entry of [`XPULP`] an instruction word is, if any.
pub fn xpulp_insn(word: u32) -> Option<(&'static str, usize)> {
    XPULP
        .iter()
        .find(|&&(_, op, f3, f7, _)| {
            let f7_word = if op == 0x5B { word >> 30 } else { word >> 25 };
            word & 0x7f == op && (word >> 12) & 7 == f3 && f7_word == f7
        })
        .map(|x| (x.0, x.4))
}

fn xpulp(word: u32) -> Option<usize> {
    xpulp_insn(word).map(|x| x.1)
}

/// Parses `objdump -d` output into functions (name -> instructions in address order).
fn functions(disassembly: &str) -> BTreeMap<String, Vec<Insn>> {
    let mut out: BTreeMap<String, Vec<Insn>> = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in disassembly.lines() {
        // "1c0015d2 <nfc_layer_3>:"
        if let Some(name) = line
            .strip_suffix(">:")
            .and_then(|l| l.split_once(" <"))
            .map(|(_, n)| n.to_string())
        {
            current = Some(name);
            continue;
        }
        let Some(name) = &current else { continue };
        // "1c0020a6:\t009683b3          \tadd\tt2,a3,s1"
        let mut parts = line.split('\t');
        let (Some(addr), Some(word), Some(mnemonic)) = (parts.next(), parts.next(), parts.next())
        else {
            continue;
        };
        let (Ok(addr), Ok(word)) = (
            u64::from_str_radix(addr.trim().trim_end_matches(':'), 16),
            u32::from_str_radix(word.trim(), 16),
        ) else {
            continue;
        };
        out.entry(name.clone()).or_default().push(Insn {
            addr,
            word,
            mnemonic: mnemonic.trim().to_string(),
            operands: parts.next().unwrap_or("").trim().to_string(),
        });
    }
    out
}

/// The target of a branch or jump (`... 1c0020a6 <nfc_layer_41+0x316>`), if it is one.
fn branch_target(i: &Insn) -> Option<u64> {
    let is_branch = i.mnemonic.starts_with('b') || i.mnemonic == "j";
    if !is_branch {
        return None;
    }
    let last = i.operands.split(',').next_back()?;
    let hex = last.split_whitespace().next()?;
    u64::from_str_radix(hex, 16).ok()
}

/// The bytes a store other than to the stack writes; None for any other instruction.
fn stored_bytes(i: &Insn) -> Option<usize> {
    if i.operands.ends_with("(sp)") {
        return None;
    }
    match i.mnemonic.as_str() {
        "sb" => Some(1),
        "sh" => Some(2),
        "sw" => Some(4),
        _ => None,
    }
}

/// A function's loops, as (first, backward branch) addresses: every backward branch or jump and
/// its target, but a backward jump over a return (a shared tail reached by a `j`).
fn loops(code: &[Insn]) -> Vec<(u64, u64)> {
    let returns = |s: u64, e: u64| {
        code.iter().any(|i| {
            i.addr >= s
                && i.addr <= e
                && (i.mnemonic == "ret" || i.operands == "ra" && i.mnemonic == "jr")
        })
    };
    code.iter()
        .filter_map(|i| {
            branch_target(i)
                .filter(|&t| t <= i.addr)
                .map(|t| (t, i.addr))
        })
        .filter(|&(s, e)| !returns(s, e))
        .collect()
}

/// The loops of `all` with no other loop inside.
fn innermost(all: &[(u64, u64)]) -> impl Iterator<Item = (u64, u64)> + '_ {
    all.iter().copied().filter(move |&(s, e)| {
        !all.iter()
            .any(|&(s2, e2)| (s2, e2) != (s, e) && s <= s2 && e2 <= e)
    })
}

/// The instructions of `code` from `s` to `e`.
fn span(code: &[Insn], (s, e): (u64, u64)) -> impl Iterator<Item = &Insn> {
    code.iter().filter(move |i| i.addr >= s && i.addr <= e)
}

/// The hottest innermost loop of a function's instructions: the one with the most MACs, else
/// the most bytes stored; None for a function without loops.
fn hottest(code: &[Insn]) -> Option<InnerLoop> {
    // in a function with 4-way dot products the multiplies are index and requantization
    // arithmetic; elsewhere they are the MACs
    let dots = code.iter().any(|i| xpulp(i.word).is_some_and(|m| m > 0));
    let loops = loops(code);
    innermost(&loops)
        .map(|l| {
            let body = span(code, l);
            let mut l = InnerLoop::default();
            for i in body {
                l.instructions += 1;
                if let Some(macs) = xpulp(i.word) {
                    l.xpulp += 1;
                    l.macs += macs;
                    l.dots += usize::from(macs > 0);
                } else if i.mnemonic == "mul" && !dots {
                    l.macs += 1;
                } else if let Some(bytes) = stored_bytes(i) {
                    l.stores += 1;
                    l.stored_bytes += bytes;
                }
            }
            l
        })
        .max_by_key(|l| (l.macs, l.stored_bytes, std::cmp::Reverse(l.instructions)))
}

/// Per function whose name `keep` accepts, what `measure` finds in its code (if anything).
fn per_function<T>(
    disassembly: &str,
    keep: impl Fn(&str) -> bool,
    measure: impl Fn(&[Insn]) -> Option<T>,
) -> BTreeMap<String, T> {
    functions(disassembly)
        .into_iter()
        .filter(|(name, _)| keep(name))
        .filter_map(|(name, code)| measure(&code).map(|m| (name, m)))
        .collect()
}

/// Per function whose name `keep` accepts, its hottest innermost loop.
pub fn inner_loops(disassembly: &str, keep: impl Fn(&str) -> bool) -> BTreeMap<String, InnerLoop> {
    per_function(disassembly, keep, hottest)
}

/// What one call of a step function through a pointer costs outside the step's own loops,
/// statically: the calling loop (the smallest loop of the caller with an indirect call,
/// `jalr`, in it, but for any loop nested in it) and that nested loop's body, which the caller
/// runs a number of times per call that the code does not say (the sums form's requantization
/// loop: once per channel of the step).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CallSite {
    /// instructions of the calling loop, outside the loop nested in it
    pub instructions: usize,
    /// instructions of one iteration of the loop nested in it (0: none)
    pub nested: usize,
    /// instructions of the loop around the calling loop, outside the calling loop (0: none):
    /// the GAP8 1x1 form's loop over pixel pairs, which calls the pack function once per pair
    pub enclosing: usize,
}

/// Per function whose name `keep` accepts, the loop that makes an indirect call (a step
/// function's caller), if it has one.
pub fn call_sites(disassembly: &str, keep: impl Fn(&str) -> bool) -> BTreeMap<String, CallSite> {
    per_function(disassembly, keep, call_site)
}

fn call_site(code: &[Insn]) -> Option<CallSite> {
    let all = loops(code);
    // `jalr a5`; a direct call too far for `jal` is `jalr 904(ra)` after an `auipc`
    let calls =
        |l: (u64, u64)| span(code, l).any(|i| i.mnemonic == "jalr" && !i.operands.contains('('));
    // the smallest loop with the call
    let (s, e) = all
        .iter()
        .copied()
        .filter(|&l| calls(l))
        .min_by_key(|&(s, e)| e - s)?;
    let nested: Vec<(u64, u64)> = all
        .iter()
        .copied()
        .filter(|&(s2, e2)| (s2, e2) != (s, e) && s <= s2 && e2 <= e)
        .collect();
    let inside = |i: &Insn| nested.iter().any(|&(s2, e2)| i.addr >= s2 && i.addr <= e2);
    // the smallest loop around it
    let enclosing = all
        .iter()
        .copied()
        .filter(|&(s2, e2)| (s2, e2) != (s, e) && s2 <= s && e <= e2)
        .min_by_key(|&(s2, e2)| e2 - s2)
        .map_or(0, |l| {
            span(code, l).filter(|i| i.addr < s || i.addr > e).count()
        });
    Some(CallSite {
        instructions: span(code, (s, e)).filter(|i| !inside(i)).count(),
        nested: innermost(&nested)
            .map(|l| span(code, l).count())
            .max()
            .unwrap_or(0),
        enclosing,
    })
}

/// Per function whose name `keep` accepts, its instructions outside any loop (what a call of a
/// step function runs once: saving registers, the epilogue, returning).
pub fn straight_line(disassembly: &str, keep: impl Fn(&str) -> bool) -> BTreeMap<String, usize> {
    per_function(disassembly, keep, |code| {
        let all = loops(code);
        Some(
            code.iter()
                .filter(|i| !all.iter().any(|&(s, e)| i.addr >= s && i.addr <= e))
                .count(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An outer loop around an inner one with two 4-way dot products (one signed, one unsigned),
    /// a pack and a store: the inner loop is found and counted, the outer one is not, nor a
    /// tail that jumps back over the return.
    #[test]
    fn the_innermost_loop_is_counted() {
        let dis = "\
1c000000 <nfc_layer_1>:
1c000000:\t00000513          \tli\ta0,0
1c000004:\t0006c283          \tlbu\tt0,0(a3)
1c000008:\td88397d7          \t.4byte\t0xd88397d7
1c00000c:\ta9079ed7          \t.4byte\t0xa9079ed7
1c000010:\tb8a79e57          \t.4byte\t0xb8a79e57
1c000014:\t00a50023          \tsb\ta0,0(a0)
1c000018:\tfeaaf6e3          \tbgeu\ts5,a0,1c000004 <nfc_layer_1+0x4>
1c00001c:\tc2a2              \tsw\ts0,68(sp)
1c00001e:\tfeaaf1e3          \tbgeu\ts5,a0,1c000000 <nfc_layer_1>
1c000022:\t8082              \tret
1c000024:\ta9079ed7          \t.4byte\t0xa9079ed7
1c000028:\ta9079ed7          \t.4byte\t0xa9079ed7
1c00002c:\ta9079ed7          \t.4byte\t0xa9079ed7
1c000030:\tbfe5              \tj\t1c00001c <nfc_layer_1+0x1c>

1c000032 <other>:
1c000032:\t8082              \tret
";
        let loops = inner_loops(dis, |n| n.starts_with("nfc_layer_"));
        assert_eq!(loops.len(), 1);
        let l = &loops["nfc_layer_1"];
        // lbu, packhi, sdotusp, sdotsp, sb, bgeu
        assert_eq!(
            *l,
            InnerLoop {
                instructions: 6,
                macs: 8,
                stores: 1,
                stored_bytes: 1,
                xpulp: 3,
                dots: 2
            }
        );
        assert_eq!(l.per_unit(true), Some((0.75, "MAC")));
        assert_eq!(l.per_unit(false), Some((6.0, "byte")));
    }

    /// A caller whose loop calls through a register and then runs a nested loop (the sums
    /// form's requantization), inside a loop of its own (the pixel pairs), and a step function
    /// with one loop: the calling loop's own instructions, the nested loop's body, the
    /// enclosing loop's own, and the step's straight-line code.
    #[test]
    fn a_step_call_is_counted_outside_its_loops() {
        let dis = "\
1c000000 <nfc_layer_2>:
1c000000:\t00000513          \tli\ta0,0
1c000004:\t000780e7          \tjalr\ta5
1c000008:\t00a50023          \tlw\ta1,0(sp)
1c00000c:\t00a50023          \tsb\ta0,0(a0)
1c000010:\t00a50023          \tadd\ta0,a0,1
1c000014:\tfeaaf6e3          \tbne\ta0,a1,1c00000c <nfc_layer_2+0xc>
1c000018:\tfeaaf6e3          \tbgeu\ts5,a0,1c000004 <nfc_layer_2+0x4>
1c00001c:\t00a50023          \tadd\ta2,a2,1
1c000020:\tfeaaf6e3          \tbne\ta2,a3,1c000000 <nfc_layer_2>
1c000024:\t8082              \tret

1c000026 <nfc_dot8x2_u8_4x4>:
1c000026:\tc2a2              \tsw\ts0,68(sp)
1c000028:\td88397d7          \t.4byte\t0xd88397d7
1c00002c:\tfeaaf6e3          \tbne\ta0,a1,1c000028 <nfc_dot8x2_u8_4x4+0x2>
1c000030:\tc2a2              \tlw\ts0,68(sp)
1c000032:\t8082              \tret
";
        let sites = call_sites(dis, |n| n.starts_with("nfc_layer_"));
        // jalr, lw and bgeu around the nested sb, add, bne; li, add and bne around them
        assert_eq!(
            sites["nfc_layer_2"],
            CallSite {
                instructions: 3,
                nested: 3,
                enclosing: 3
            }
        );
        let straight = straight_line(dis, |n| n.starts_with("nfc_dot8x2_"));
        assert_eq!(straight["nfc_dot8x2_u8_4x4"], 3);
    }
}
