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

/* Requant::apply then clamp: round_half_up(acc * multiplier / 2^shift), saturated. */
static inline int32_t nfc_requant(int32_t acc, int32_t multiplier, uint32_t shift, int32_t lo,
                                  int32_t hi)
{
    return nfc_clamp64(nfc_round_shift((int64_t)acc * multiplier, shift), lo, hi);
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

/* acc + x0*w[0] + x1*w[1] + x2*w[2] + x3*w[3] for int8 weights w (wrapping like the
 * interpreter): one sdotsp4 on GAP8. x* are int8 codes. */
static inline uint32_t nfc_dot4_s8(uint32_t acc, int32_t x0, int32_t x1, int32_t x2, int32_t x3,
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
    acc += (uint32_t)(x0 * (int8_t)w[0]);
    acc += (uint32_t)(x1 * (int8_t)w[1]);
    acc += (uint32_t)(x2 * (int8_t)w[2]);
    acc += (uint32_t)(x3 * (int8_t)w[3]);
    return acc;
#endif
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
