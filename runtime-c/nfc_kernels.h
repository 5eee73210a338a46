/*
 * Arithmetic helpers of the generated kernels. Each is the C form of one formula of nfc's
 * integer interpreter (compiler/src/quant/arith.rs) and must compute exactly the same result.
 *
 * On GAP8 (NFC_GAP8) the SIMD instructions of the cluster cores are used (4-way int8 dot
 * products, pack, clip); everywhere else a portable fallback computes the identical value. The
 * GAP8 instructions come in three spellings, chosen at compile time:
 *
 *   NFC_GAP8                      the GAP SDK compiler's __builtin_pulp_* (make gap8)
 *   NFC_GAP8 + NFC_GAP8_INSN      `.insn` encodings of the Xpulpv2 instructions, for a plain
 *                                 RISC-V gcc without the builtins (make gap8-bare)
 *   NFC_GAP8 + NFC_GAP8_PORTABLE  C with the instructions' semantics, so the GAP8 form of the
 *                                 kernels runs and is checked on the host (make gap8-bare-twin)
 */
#ifndef NFC_KERNELS_H
#define NFC_KERNELS_H

#include <stdint.h>
#include <string.h>

#include "nfc_runtime.h"

/* Element loads and stores in L1. Multi-byte elements go through memcpy because tile buffers are
 * packed at byte offsets the plan chose; compilers turn it into plain loads where aligned. */
static inline int32_t nfc_ld_i8(const uint8_t *p, uint32_t i) { return (int8_t)p[i]; }
static inline int32_t nfc_ld_u8(const uint8_t *p, uint32_t i) { return p[i]; }
static inline void nfc_st_i8(uint8_t *p, uint32_t i, int32_t v) { p[i] = (uint8_t)(int8_t)v; }
static inline void nfc_st_u8(uint8_t *p, uint32_t i, int32_t v) { p[i] = (uint8_t)v; }
#if defined(NFC_GAP8) && defined(NFC_GAP8_INSN)
/* The cluster cores load and store misaligned halves and words in hardware, but a plain RISC-V
 * gcc assumes they are slow and expands memcpy into byte loads and stores through the stack
 * (every per-channel constant, partial sum and int16 code): the accesses are spelled out, with
 * memory operands of the element's size so that the compiler knows what they touch. */
static inline int32_t nfc_ld_i16(const uint8_t *p, uint32_t i)
{
    int32_t v;
    __asm__("lh %0, %1" : "=r"(v) : "m"(*(const uint8_t(*)[2])(p + 2 * (size_t)i)));
    return v;
}
static inline int32_t nfc_ld_i32(const uint8_t *p, uint32_t i)
{
    int32_t v;
    __asm__("lw %0, %1" : "=r"(v) : "m"(*(const uint8_t(*)[4])(p + 4 * (size_t)i)));
    return v;
}
static inline void nfc_st_i16(uint8_t *p, uint32_t i, int32_t v)
{
    __asm__("sh %1, %0" : "=m"(*(uint8_t(*)[2])(p + 2 * (size_t)i)) : "r"(v));
}
static inline void nfc_st_i32(uint8_t *p, uint32_t i, int32_t v)
{
    __asm__("sw %1, %0" : "=m"(*(uint8_t(*)[4])(p + 4 * (size_t)i)) : "r"(v));
}
#else
static inline int32_t nfc_ld_i16(const uint8_t *p, uint32_t i)
{
    int16_t v;
    memcpy(&v, p + 2 * (size_t)i, 2);
    return v;
}
static inline int32_t nfc_ld_i32(const uint8_t *p, uint32_t i)
{
    int32_t v;
    memcpy(&v, p + 4 * (size_t)i, 4);
    return v;
}
static inline void nfc_st_i16(uint8_t *p, uint32_t i, int32_t v)
{
    int16_t s = (int16_t)v;
    memcpy(p + 2 * (size_t)i, &s, 2);
}
static inline void nfc_st_i32(uint8_t *p, uint32_t i, int32_t v) { memcpy(p + 4 * (size_t)i, &v, 4); }
#endif

/* Two's-complement wrap of a 32-bit sum (the interpreter's wrapping_add), without signed overflow. */
static inline int32_t nfc_wrap(uint32_t v) { return (int32_t)v; }

/* floor(x / 2^shift + 1/2): arith::round_shift (arithmetic shift of a signed value). */
static inline int64_t nfc_round_shift(int64_t x, uint32_t shift)
{
    return (x + ((int64_t)1 << (shift - 1))) >> shift;
}

/* arith::clamp: saturate a 64-bit value to [lo, hi]. */
static inline int32_t nfc_clamp64(int64_t x, int32_t lo, int32_t hi)
{
    return x < lo ? lo : (x > hi ? hi : (int32_t)x);
}

/* round_shift for a 32-bit value (1 <= shift <= 31): the same floor(x / 2^shift + 1/2). The
 * caller guarantees x + 2^(shift - 1) does not overflow. */
static inline int32_t nfc_round_shift32(int32_t x, uint32_t shift)
{
    return (x + (int32_t)(1u << (shift - 1))) >> shift;
}

#ifdef NFC_GAP8
/* The GAP8 instructions the kernels use, on 32-bit words holding 4 bytes (byte 0 lowest):
 *   clip8(x)            p.clip x, 8: x saturated to [-128, 127]
 *   clipu8(x)           p.clipu x, 9: x saturated to [0, 255]
 *   clip16(x)           p.clip x, 16: x saturated to [-32768, 32767] (the int16 codes)
 *   clipu16(x)          p.clipu x, 16: x saturated to [0, 32767] (non-negative int16 codes)
 *   pack4(a, b, c, d)   pv.packhi.b then pv.packlo.b: the low bytes of a, b, c, d as bytes 0..3
 *   sdotsp4(acc, x, w)  pv.sdotsp.b: acc + sum of x[i] * w[i], signed bytes, wrapping
 *   sdotusp4(acc, x, w) pv.sdotusp.b: the same with unsigned bytes x[i]
 *   dotsp4(x, w)        pv.dotsp.b: sum of x[i] * w[i], signed bytes (no accumulator)
 *   dotusp4(x, w)       pv.dotusp.b: the same with unsigned bytes x[i]
 * The .insn encodings (funct7, funct3 and opcode of each) are those of the GAP8 ISS's
 * isa_pulpv2.py: sdotsp.b 1011100/001/1010111, sdotusp.b 1010100/001/1010111, dotsp.b
 * 1001100/001/1010111, dotusp.b 1000100/001/1010111, packhi.b
 * 1101100/001/1010111, packlo.b 1110000/001/1010111, clip (immediate bound n in the rs2 field:
 * [-2^(n-1), 2^(n-1) - 1], n = 8 or 16) 0001010/001/0110011, clipu (bound n: [0, 2^(n-1) - 1],
 * n = 9 or 16) 0001010/010/0110011. The three accumulating ones read their destination. */
#if defined(NFC_GAP8_INSN)
/* Four weight bytes as one word. The cluster cores load misaligned words in hardware, but a
 * plain RISC-V gcc assumes they are slow and would expand memcpy into byte loads through the
 * stack: the load is spelled out. */
static inline uint32_t nfc_pulp_ld4(const uint8_t *p)
{
    uint32_t v;
    /* a memory operand, so the compiler folds a constant offset into the load */
    __asm__("lw %0, %1" : "=r"(v) : "m"(*(const uint8_t(*)[4])p));
    return v;
}
/* A word store (the elementwise kernels store 4 codes at a word boundary), spelled out for the
 * same reason. */
static inline void nfc_pulp_st4(uint8_t *p, uint32_t v)
{
    __asm__("sw %1, %0" : "=m"(*(uint8_t(*)[4])p) : "r"(v));
}
/* The word at p + off with off in a register: GAP8's register-offset load p.lw rd, rs2(rs1)
 * (isa_pulpv2.py LW_RR 0010000/111/0000011, the address rs1 + rs2), so that a loop over
 * several operands steps one pointer. `region` is where the operands lie (the tile's L1): the
 * asm reads memory of unknown size from there, so no store to it moves across the load. */
#define nfc_pulp_ld4_rr(p, off, region)                                                           \
    __extension__({                                                                               \
        uint32_t nfc_v_;                                                                          \
        __asm__(".insn r 0x03, 7, 0x10, %0, %1, %2"                                              \
                : "=r"(nfc_v_)                                                                    \
                : "r"(p), "r"(off), "m"(*(const uint8_t(*)[])(region)));                          \
        nfc_v_;                                                                                   \
    })
static inline int32_t nfc_pulp_clip8(int32_t x)
{
    int32_t r;
    __asm__(".insn r 0x33, 1, 0x0A, %0, %1, x8" : "=r"(r) : "r"(x));
    return r;
}
static inline int32_t nfc_pulp_clipu8(int32_t x)
{
    int32_t r;
    __asm__(".insn r 0x33, 2, 0x0A, %0, %1, x9" : "=r"(r) : "r"(x));
    return r;
}
static inline int32_t nfc_pulp_clip16(int32_t x)
{
    int32_t r;
    __asm__(".insn r 0x33, 1, 0x0A, %0, %1, x16" : "=r"(r) : "r"(x));
    return r;
}
static inline int32_t nfc_pulp_clipu16(int32_t x)
{
    int32_t r;
    __asm__(".insn r 0x33, 2, 0x0A, %0, %1, x16" : "=r"(r) : "r"(x));
    return r;
}
static inline uint32_t nfc_pulp_pack4(int32_t a, int32_t b, int32_t c, int32_t d)
{
    uint32_t v;
    /* packhi keeps the low half of its destination, which packlo then writes: whatever the
     * register held before does not reach the result, so it is an output only */
    __asm__(".insn r 0x57, 1, 0x6C, %0, %1, %2" : "=r"(v) : "r"(d), "r"(c));
    __asm__(".insn r 0x57, 1, 0x70, %0, %1, %2" : "+r"(v) : "r"(b), "r"(a));
    return v;
}
static inline uint32_t nfc_pulp_sdotsp4(uint32_t acc, uint32_t x, uint32_t w)
{
    __asm__(".insn r 0x57, 1, 0x5C, %0, %1, %2" : "+r"(acc) : "r"(x), "r"(w));
    return acc;
}
static inline uint32_t nfc_pulp_sdotusp4(uint32_t acc, uint32_t x, uint32_t w)
{
    __asm__(".insn r 0x57, 1, 0x54, %0, %1, %2" : "+r"(acc) : "r"(x), "r"(w));
    return acc;
}
static inline uint32_t nfc_pulp_dotsp4(uint32_t x, uint32_t w)
{
    uint32_t r;
    __asm__(".insn r 0x57, 1, 0x4C, %0, %1, %2" : "=r"(r) : "r"(x), "r"(w));
    return r;
}
static inline uint32_t nfc_pulp_dotusp4(uint32_t x, uint32_t w)
{
    uint32_t r;
    __asm__(".insn r 0x57, 1, 0x44, %0, %1, %2" : "=r"(r) : "r"(x), "r"(w));
    return r;
}
#elif defined(NFC_GAP8_PORTABLE)
static inline uint32_t nfc_pulp_ld4(const uint8_t *p)
{
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}
static inline void nfc_pulp_st4(uint8_t *p, uint32_t v) { memcpy(p, &v, 4); }
#define nfc_pulp_ld4_rr(p, off, region) ((void)(region), nfc_pulp_ld4((p) + (off)))
static inline int32_t nfc_pulp_clip8(int32_t x) { return x < -128 ? -128 : (x > 127 ? 127 : x); }
static inline int32_t nfc_pulp_clipu8(int32_t x) { return x < 0 ? 0 : (x > 255 ? 255 : x); }
static inline int32_t nfc_pulp_clip16(int32_t x)
{
    return x < -32768 ? -32768 : (x > 32767 ? 32767 : x);
}
static inline int32_t nfc_pulp_clipu16(int32_t x) { return x < 0 ? 0 : (x > 32767 ? 32767 : x); }
static inline uint32_t nfc_pulp_pack4(int32_t a, int32_t b, int32_t c, int32_t d)
{
    return ((uint32_t)a & 0xffu) | ((uint32_t)b & 0xffu) << 8 | ((uint32_t)c & 0xffu) << 16 |
           ((uint32_t)d & 0xffu) << 24;
}
static inline uint32_t nfc_pulp_sdotsp4(uint32_t acc, uint32_t x, uint32_t w)
{
    int i;
    for (i = 0; i < 4; i++)
        acc += (uint32_t)((int32_t)(int8_t)(x >> (8 * i)) * (int32_t)(int8_t)(w >> (8 * i)));
    return acc;
}
static inline uint32_t nfc_pulp_sdotusp4(uint32_t acc, uint32_t x, uint32_t w)
{
    int i;
    for (i = 0; i < 4; i++)
        acc += (uint32_t)((int32_t)(uint8_t)(x >> (8 * i)) * (int32_t)(int8_t)(w >> (8 * i)));
    return acc;
}
static inline uint32_t nfc_pulp_dotsp4(uint32_t x, uint32_t w) { return nfc_pulp_sdotsp4(0, x, w); }
static inline uint32_t nfc_pulp_dotusp4(uint32_t x, uint32_t w) { return nfc_pulp_sdotusp4(0, x, w); }
#else
typedef signed char nfc_v4s __attribute__((vector_size(4)));
/* the GAP SDK's gcc knows the cores load misaligned words */
static inline uint32_t nfc_pulp_ld4(const uint8_t *p)
{
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}
static inline void nfc_pulp_st4(uint8_t *p, uint32_t v) { memcpy(p, &v, 4); }
/* the GAP SDK's gcc chooses register-offset loads itself */
#define nfc_pulp_ld4_rr(p, off, region) ((void)(region), nfc_pulp_ld4((p) + (off)))
typedef unsigned char nfc_v4u __attribute__((vector_size(4)));
static inline int32_t nfc_pulp_clip8(int32_t x) { return __builtin_pulp_clip(x, -128, 127); }
static inline int32_t nfc_pulp_clipu8(int32_t x) { return __builtin_pulp_clipu(x, 0, 255); }
static inline int32_t nfc_pulp_clip16(int32_t x) { return __builtin_pulp_clip(x, -32768, 32767); }
static inline int32_t nfc_pulp_clipu16(int32_t x) { return __builtin_pulp_clipu(x, 0, 32767); }
static inline uint32_t nfc_pulp_pack4(int32_t a, int32_t b, int32_t c, int32_t d)
{
    nfc_v4s v = __builtin_pulp_pack4((signed char)a, (signed char)b, (signed char)c, (signed char)d);
    uint32_t r;
    memcpy(&r, &v, 4);
    return r;
}
static inline uint32_t nfc_pulp_sdotsp4(uint32_t acc, uint32_t x, uint32_t w)
{
    nfc_v4s xv, wv;
    memcpy(&xv, &x, 4);
    memcpy(&wv, &w, 4);
    return (uint32_t)__builtin_pulp_sdotsp4(xv, wv, (int32_t)acc);
}
static inline uint32_t nfc_pulp_sdotusp4(uint32_t acc, uint32_t x, uint32_t w)
{
    nfc_v4u xv;
    nfc_v4s wv;
    memcpy(&xv, &x, 4);
    memcpy(&wv, &w, 4);
    return (uint32_t)__builtin_pulp_sdotusp4(xv, wv, (int32_t)acc);
}
static inline uint32_t nfc_pulp_dotsp4(uint32_t x, uint32_t w)
{
    nfc_v4s xv, wv;
    memcpy(&xv, &x, 4);
    memcpy(&wv, &w, 4);
    return (uint32_t)__builtin_pulp_dotsp4(xv, wv);
}
static inline uint32_t nfc_pulp_dotusp4(uint32_t x, uint32_t w)
{
    nfc_v4u xv;
    nfc_v4s wv;
    memcpy(&xv, &x, 4);
    memcpy(&wv, &w, 4);
    return (uint32_t)__builtin_pulp_dotusp4(xv, wv);
}
#endif
/* Byte k (a constant, 0 lowest) of a word of 4 codes, as an int8 or a uint8 code: with .insn,
 * pv.extract.b / pv.extractu.b (isa_pulpv2.py: 011110-/111/1010111 and 100100-/111/1010111,
 * the byte index in bit 25 and the rs2 field; the ISS's lib_VEC_EXT_8 sign-extends the byte),
 * elsewhere shifts. */
#if defined(NFC_GAP8_INSN)
static inline int32_t nfc_byte_i8(uint32_t w, uint32_t k)
{
    int32_t r;
    if (k == 0)
        __asm__(".insn r 0x57, 7, 0x3C, %0, %1, x0" : "=r"(r) : "r"(w));
    else if (k == 1)
        __asm__(".insn r 0x57, 7, 0x3D, %0, %1, x0" : "=r"(r) : "r"(w));
    else if (k == 2)
        __asm__(".insn r 0x57, 7, 0x3C, %0, %1, x1" : "=r"(r) : "r"(w));
    else
        __asm__(".insn r 0x57, 7, 0x3D, %0, %1, x1" : "=r"(r) : "r"(w));
    return r;
}
static inline int32_t nfc_byte_u8(uint32_t w, uint32_t k)
{
    int32_t r;
    if (k == 0)
        __asm__(".insn r 0x57, 7, 0x48, %0, %1, x0" : "=r"(r) : "r"(w));
    else if (k == 1)
        __asm__(".insn r 0x57, 7, 0x49, %0, %1, x0" : "=r"(r) : "r"(w));
    else if (k == 2)
        __asm__(".insn r 0x57, 7, 0x48, %0, %1, x1" : "=r"(r) : "r"(w));
    else
        __asm__(".insn r 0x57, 7, 0x49, %0, %1, x1" : "=r"(r) : "r"(w));
    return r;
}
#else
static inline int32_t nfc_byte_i8(uint32_t w, uint32_t k) { return (int8_t)(uint8_t)(w >> (8 * k)); }
static inline int32_t nfc_byte_u8(uint32_t w, uint32_t k) { return (uint8_t)(w >> (8 * k)); }
#endif
#endif

/* (x + y + 2^(s - 1)) >> s for a constant s in 1..31, where x + y + 2^(s - 1) fits 32 bits:
 * with .insn GAP8's p.addRNi (isa_pulpv2.py 00-----/110/1011011, s in bits 25..29; the ISS's
 * lib_ADD_NR_R: the 32-bit sum and rounding constant, shifted arithmetically), else the same
 * in C. A macro, so that s reaches the instruction as an immediate. */
#if defined(NFC_GAP8) && defined(NFC_GAP8_INSN)
#define nfc_add_rn(x, y, s)                                                                       \
    __extension__({                                                                               \
        int32_t nfc_r_;                                                                           \
        __asm__(".insn r 0x5B, 6, %3, %0, %1, %2"                                                \
                : "=r"(nfc_r_)                                                                    \
                : "r"((int32_t)(x)), "r"((int32_t)(y)), "i"(s));                                  \
        nfc_r_;                                                                                   \
    })
#else
#define nfc_add_rn(x, y, s) nfc_round_shift32((int32_t)(x) + (int32_t)(y), (s))
#endif

/* Saturation of a 32-bit value to [lo, hi]; the int8, uint8, int16 and non-negative int16
 * ranges use GAP8's clip instructions. */
static inline int32_t nfc_clamp(int32_t x, int32_t lo, int32_t hi)
{
#ifdef NFC_GAP8
    if (lo == -128 && hi == 127)
        return nfc_pulp_clip8(x);
    if (lo == 0 && hi == 255)
        return nfc_pulp_clipu8(x);
    if (lo == -32768 && hi == 32767)
        return nfc_pulp_clip16(x);
    if (lo == 0 && hi == 32767)
        return nfc_pulp_clipu16(x);
#endif
    return x < lo ? lo : (x > hi ? hi : x);
}

/* nfc_requant for a shift known to be above 32 (33..62): only the high word of the product. */
static inline int32_t nfc_requant_high(int32_t acc, int32_t multiplier, uint32_t shift, int32_t lo,
                                       int32_t hi)
{
    const int32_t high = (int32_t)(((int64_t)acc * multiplier) >> 32);
    return nfc_clamp((high + (int32_t)(1u << (shift - 33))) >> (shift - 32), lo, hi);
}

/* The same, for the 1x1 step functions' outputs (one channel's shift for two of them): with
 * .insn the rounding add and the shift by a register are GAP8's p.addRN rd, rs1, rs2
 * (isa_pulpv2.py 0100000/110/1011011, Format_RRRR2: the ISS's lib_ADD_NR_R(rd, rs1, rs2),
 * (rd + rs1 + 2^(rs2 - 1)) >> rs2 arithmetic for a shift of 1..31), so no rounding constant is
 * built from the shift. (In the other kernels, whose shift is hoisted out of their loops with
 * its rounding constant, the register form only moves registers around.) */
static inline int32_t nfc_requant_high_step(int32_t acc, int32_t multiplier, uint32_t shift,
                                            int32_t lo, int32_t hi)
{
#if defined(NFC_GAP8) && defined(NFC_GAP8_INSN)
    int32_t r = (int32_t)(((int64_t)acc * multiplier) >> 32);
    __asm__(".insn r 0x5B, 6, 0x20, %0, %z1, %2" : "+r"(r) : "rJ"(0), "r"(shift - 32));
    return nfc_clamp(r, lo, hi);
#else
    return nfc_requant_high(acc, multiplier, shift, lo, hi);
#endif
}

/* nfc_requant_high for a constant shift (33..62) the elementwise kernels have: the rounding
 * add and the shift as one nfc_add_rn. */
#define nfc_requant_high_c(acc, multiplier, shift, lo, hi)                                        \
    nfc_clamp(nfc_add_rn((int32_t)(((int64_t)(acc) * (multiplier)) >> 32), 0, (shift) - 32), lo, hi)

/* The larger of two codes (max pool). */
static inline int32_t nfc_max(int32_t a, int32_t b) { return a > b ? a : b; }

/* Requant::apply then clamp: round_half_up(acc * multiplier / 2^shift), saturated.
 *
 * With shift > 32 only the high word of the 64-bit product matters: for x = H * 2^32 + L with
 * 0 <= L < 2^32, floor((x + 2^(s-1)) / 2^s) = (H + 2^(s-33)) >> (s - 32). That is one mulh and
 * 32-bit arithmetic on a 32-bit core (|H| < 2^30, so the sum cannot overflow), where the general
 * form needs a 64-bit add and a 64-bit variable shift. */
static inline int32_t nfc_requant(int32_t acc, int32_t multiplier, uint32_t shift, int32_t lo,
                                  int32_t hi)
{
    if (shift > 32)
        return nfc_requant_high(acc, multiplier, shift, lo, hi);
    return nfc_clamp64(nfc_round_shift((int64_t)acc * multiplier, shift), lo, hi);
}

/* Keeps a loop rolled where a constant trip count would let the compiler copy its body: the
 * GAP8 1x1 loop of a layer's usual tile, whose code lives in L2 next to the data. */
#if defined(__GNUC__) && !defined(__clang__)
#define NFC_NO_UNROLL _Pragma("GCC unroll 1")
#else
#define NFC_NO_UNROLL
#endif

/* Keeps a kernel's innermost loop in a function of its own, whose registers then hold only that
 * loop's values (the GAP8 1x1 form's 16 sums would otherwise spill beside the outer loops'); with
 * gcc also without the scheduling before register allocation, which would hoist all 8 weight
 * loads of a step to its top and spill the sums for them (the code orders the loads itself). */
#if defined(__GNUC__) && !defined(__clang__)
#define NFC_STEP_FUNCTION __attribute__((noinline, optimize("no-schedule-insns")))
#elif defined(__GNUC__)
#define NFC_STEP_FUNCTION __attribute__((noinline))
#else
#define NFC_STEP_FUNCTION
#endif

/* Four bytes as one word (byte i is w[i]), for the 4-way products: one load on GAP8, which
 * loads misaligned words. Kernels load each weight word once for every pixel it serves, and a
 * 3x3 window row as the four input bytes at its start. */
static inline uint32_t nfc_w4(const uint8_t *w)
{
#ifdef NFC_GAP8
    return nfc_pulp_ld4(w);
#else
    uint32_t v;
    memcpy(&v, w, 4);
    return v;
#endif
}

/* Signed weight i (0..3) of a word of four. */
static inline int32_t nfc_w4_at(uint32_t w, int i) { return (int8_t)(uint8_t)(w >> (8 * i)); }

/* acc + x0*w0 + x1*w1 + x2*w2 + x3*w3 for the four weights of the word w, as four
 * multiply-adds wrapping like the interpreter: the portable form of every 4-way product below. */
static inline uint32_t nfc_dot4_plain(uint32_t acc, int32_t x0, int32_t x1, int32_t x2,
                                      int32_t x3, uint32_t w)
{
    acc += (uint32_t)(x0 * nfc_w4_at(w, 0));
    acc += (uint32_t)(x1 * nfc_w4_at(w, 1));
    acc += (uint32_t)(x2 * nfc_w4_at(w, 2));
    acc += (uint32_t)(x3 * nfc_w4_at(w, 3));
    return acc;
}

/* The 4-way product for int8 codes x* (wrapping like the interpreter): one sdotsp4 on GAP8. */
static inline uint32_t nfc_dot4_i8(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                   uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_sdotsp4(acc, nfc_pulp_pack4(x0, x1, x2, x3), w);
#else
    return nfc_dot4_plain(acc, x0, x1, x2, x3, w);
#endif
}

/* The same for uint8 codes x* (0..255): one sdotusp4 (unsigned x signed) on GAP8. */
static inline uint32_t nfc_dot4_u8(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                   uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_sdotusp4(acc, nfc_pulp_pack4(x0, x1, x2, x3), w);
#else
    return nfc_dot4_plain(acc, x0, x1, x2, x3, w);
#endif
}

/* Four 8-bit codes as the bytes of one word (x0 lowest), an operand of the 4-way products
 * below: one pack (pv.packhi.b, pv.packlo.b) on GAP8. */
static inline uint32_t nfc_pack4_i8(int32_t x0, int32_t x1, int32_t x2, int32_t x3)
{
#ifdef NFC_GAP8
    return nfc_pulp_pack4(x0, x1, x2, x3);
#else
    return ((uint32_t)x0 & 0xffu) | ((uint32_t)x1 & 0xffu) << 8 | ((uint32_t)x2 & 0xffu) << 16 |
           ((uint32_t)x3 & 0xffu) << 24;
#endif
}
static inline uint32_t nfc_pack4_u8(int32_t x0, int32_t x1, int32_t x2, int32_t x3)
{
    return nfc_pack4_i8(x0, x1, x2, x3);
}

/* acc + the 4-way product of the int8 codes in the bytes of x with the weights of w: one
 * sdotsp4 on GAP8 (a row of a 3x3 window: the fourth weight is zero). */
static inline uint32_t nfc_sdot4_i8(uint32_t acc, uint32_t x, uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_sdotsp4(acc, x, w);
#else
    return nfc_dot4_plain(acc, nfc_w4_at(x, 0), nfc_w4_at(x, 1), nfc_w4_at(x, 2), nfc_w4_at(x, 3), w);
#endif
}

/* The same for uint8 codes in the bytes of x: one sdotusp4 on GAP8. */
static inline uint32_t nfc_sdot4_u8(uint32_t acc, uint32_t x, uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_sdotusp4(acc, x, w);
#else
    return nfc_dot4_plain(acc, (int32_t)(x & 0xffu), (int32_t)(x >> 8 & 0xffu),
                          (int32_t)(x >> 16 & 0xffu), (int32_t)(x >> 24), w);
#endif
}

/* The 4-way product of the int8 codes in the bytes of x with the weights of w, without an
 * accumulator: one dotsp4 on GAP8. */
static inline uint32_t nfc_dotp4_i8(uint32_t x, uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_dotsp4(x, w);
#else
    return nfc_sdot4_i8(0, x, w);
#endif
}

/* The same for uint8 codes: one dotusp4 on GAP8. */
static inline uint32_t nfc_dotp4_u8(uint32_t x, uint32_t w)
{
#ifdef NFC_GAP8
    return nfc_pulp_dotusp4(x, w);
#else
    return nfc_sdot4_u8(0, x, w);
#endif
}

/* The same for int16 codes x*. On GAP8 each code is split into its bytes, x = 256 hi + lo with
 * hi signed (bits 8..15, the low byte of x >> 8) and lo unsigned (bits 0..7): the sum is one
 * sdotusp4 over the low bytes plus 256 times one dotsp4 over the high bytes, exact in the
 * wrapping 32-bit arithmetic. The two packs depend on x only, so a kernel that multiplies the
 * same four codes by several weight words packs them once (the asm is not volatile). */
static inline uint32_t nfc_dot4_i16(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                    uint32_t w)
{
#ifdef NFC_GAP8
    const uint32_t lo = nfc_pulp_pack4(x0, x1, x2, x3);
    const uint32_t hi = nfc_pulp_pack4((int32_t)((uint32_t)x0 >> 8), (int32_t)((uint32_t)x1 >> 8),
                                       (int32_t)((uint32_t)x2 >> 8), (int32_t)((uint32_t)x3 >> 8));
    return nfc_pulp_sdotusp4(acc, lo, w) + (nfc_pulp_dotsp4(hi, w) << 8);
#else
    return nfc_dot4_plain(acc, x0, x1, x2, x3, w);
#endif
}

/* One output channel's requantization constants, read once per work item. */
typedef struct {
    uint32_t b; /* bias, added to the wrapping sum */
    int32_t q;  /* multiplier */
    uint32_t s; /* shift */
} nfc_channel;

/* The constants of channel m of a tile of nc channels: after the tile's weights come nc int32
 * biases, nc int32 multipliers and nc uint8 shifts. */
static inline nfc_channel nfc_channel_at(const uint8_t *consts, uint32_t nc, uint32_t m)
{
    nfc_channel c;
    c.b = (uint32_t)nfc_ld_i32(consts, m);
    c.q = nfc_ld_i32(consts + 4 * nc, m);
    c.s = consts[8 * nc + m];
    return c;
}

/* How many column segments (1, 2, 4 or 8, each at least 2 columns wide) to split each of
 * `items` rows of `width` columns into, so that the 8 cores' largest share of columns is
 * smallest; the fewest segments among equals. */
static inline uint32_t nfc_column_split(uint32_t items, uint32_t width)
{
    uint32_t cs, best = 1, best_cost = (items + NFC_CORES - 1) / NFC_CORES * width;
    for (cs = 2; cs <= 8 && width / cs >= 2; cs *= 2) {
        const uint32_t cost = (items * cs + NFC_CORES - 1) / NFC_CORES * ((width + cs - 1) / cs);
        if (cost < best_cost) {
            best = cs;
            best_cost = cost;
        }
    }
    return best;
}

/* This core's share [*start, *end) of n work items, in contiguous blocks. Core 0 takes the last
 * block, the smallest (or none) when n is not a multiple of the cores: it is the core that
 * issues a kernel's deferred transfers while the others compute (nfc_exec.c). */
static inline void nfc_share(uint32_t n, uint32_t *start, uint32_t *end)
{
    uint32_t per = (n + NFC_CORES - 1) / NFC_CORES;
    uint32_t core = ((uint32_t)nfc_core_id() + NFC_CORES - 1) % NFC_CORES;
    *start = core * per < n ? core * per : n;
    *end = *start + per < n ? *start + per : n;
}

#endif
