/*
 * Arithmetic helpers of the generated kernels. Each is the C form of one formula of nfc's
 * integer interpreter (compiler/src/quant/arith.rs) and must compute exactly the same result.
 *
 * On GAP8 (NFC_GAP8) the SIMD builtins of the cluster cores are used (4-way int8 dot products,
 * clip); everywhere else a portable fallback computes the identical value.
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
static inline void nfc_st_i8(uint8_t *p, uint32_t i, int32_t v) { p[i] = (uint8_t)(int8_t)v; }
static inline void nfc_st_u8(uint8_t *p, uint32_t i, int32_t v) { p[i] = (uint8_t)v; }
static inline void nfc_st_i16(uint8_t *p, uint32_t i, int32_t v)
{
    int16_t s = (int16_t)v;
    memcpy(p + 2 * (size_t)i, &s, 2);
}
static inline void nfc_st_i32(uint8_t *p, uint32_t i, int32_t v) { memcpy(p + 4 * (size_t)i, &v, 4); }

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

/* Saturation of a 32-bit value to [lo, hi]; the int8 range uses GAP8's clip instruction. */
static inline int32_t nfc_clamp(int32_t x, int32_t lo, int32_t hi)
{
#ifdef NFC_GAP8
    if (lo == -128 && hi == 127)
        return __builtin_pulp_clip(x, -128, 127);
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

/* acc + x0*w[0] + x1*w[1] + x2*w[2] + x3*w[3] as four multiply-adds, wrapping like the
 * interpreter: the portable form of every 4-way product below. */
static inline uint32_t nfc_dot4_plain(uint32_t acc, int32_t x0, int32_t x1, int32_t x2,
                                      int32_t x3, const uint8_t *w)
{
    acc += (uint32_t)(x0 * (int8_t)w[0]);
    acc += (uint32_t)(x1 * (int8_t)w[1]);
    acc += (uint32_t)(x2 * (int8_t)w[2]);
    acc += (uint32_t)(x3 * (int8_t)w[3]);
    return acc;
}

/* acc + x0*w[0] + x1*w[1] + x2*w[2] + x3*w[3] for int8 weights w (wrapping like the
 * interpreter): one sdotsp4 on GAP8. x* are int8 codes. */
static inline uint32_t nfc_dot4_i8(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                   const uint8_t *w)
{
#ifdef NFC_GAP8
    typedef signed char v4s __attribute__((vector_size(4)));
    v4s wv;
    memcpy(&wv, w, 4);
    return (uint32_t)__builtin_pulp_sdotsp4(
        __builtin_pulp_pack4((signed char)x0, (signed char)x1, (signed char)x2, (signed char)x3),
        wv, (int32_t)acc);
#else
    return nfc_dot4_plain(acc, x0, x1, x2, x3, w);
#endif
}

/* The same for uint8 codes x* (0..255): one sdotusp4 (unsigned x signed) on GAP8. */
static inline uint32_t nfc_dot4_u8(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                   const uint8_t *w)
{
#ifdef NFC_GAP8
    typedef signed char v4s __attribute__((vector_size(4)));
    typedef unsigned char v4u __attribute__((vector_size(4)));
    v4s wv;
    v4u xv;
    xv[0] = (unsigned char)x0;
    xv[1] = (unsigned char)x1;
    xv[2] = (unsigned char)x2;
    xv[3] = (unsigned char)x3;
    memcpy(&wv, w, 4);
    return (uint32_t)__builtin_pulp_sdotusp4(xv, wv, (int32_t)acc);
#else
    return nfc_dot4_i8(acc, x0, x1, x2, x3, w);
#endif
}

/* int16 codes have no 4-way product: four plain multiply-adds. */
static inline uint32_t nfc_dot4_i16(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
                                    const uint8_t *w)
{
    return nfc_dot4_plain(acc, x0, x1, x2, x3, w);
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

/* This core's share [*start, *end) of n work items, in contiguous blocks. */
static inline void nfc_share(uint32_t n, uint32_t *start, uint32_t *end)
{
    uint32_t per = (n + NFC_CORES - 1) / NFC_CORES;
    uint32_t core = (uint32_t)nfc_core_id();
    *start = core * per < n ? core * per : n;
    *end = *start + per < n ? *start + per : n;
}

#endif
