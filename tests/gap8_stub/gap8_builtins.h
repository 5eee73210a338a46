/*
 * The GAP8 compiler's builtins (GreenWaves' riscv32 gcc provides them; Debian's does not), for
 * tests only: portable C with the instructions' semantics, force-included (-include) where the
 * GAP toolchain would have them built in, so host gcc and Debian's cross gcc can compile and run
 * the GAP8 kernel forms. Not part of the PMSIS stub: the SDK's pmsis.h does not declare them.
 */
#ifndef NFC_TEST_GAP8_BUILTINS_H
#define NFC_TEST_GAP8_BUILTINS_H

typedef signed char v4s __attribute__((vector_size(4)));
typedef unsigned char v4u __attribute__((vector_size(4)));
static inline int __builtin_pulp_clip(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline int __builtin_pulp_clipu(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline v4s __builtin_pulp_pack4(signed char a, signed char b, signed char c, signed char d)
{
    v4s v = {a, b, c, d};
    return v;
}
static inline int __builtin_pulp_sdotusp4(v4u a, v4s b, int acc)
{
    return (int)((unsigned)acc + (unsigned)(a[0] * b[0]) + (unsigned)(a[1] * b[1]) +
                 (unsigned)(a[2] * b[2]) + (unsigned)(a[3] * b[3]));
}
static inline int __builtin_pulp_sdotsp4(v4s a, v4s b, int acc)
{
    return (int)((unsigned)acc + (unsigned)(a[0] * b[0]) + (unsigned)(a[1] * b[1]) +
                 (unsigned)(a[2] * b[2]) + (unsigned)(a[3] * b[3]));
}
static inline int __builtin_pulp_dotusp4(v4u a, v4s b) { return __builtin_pulp_sdotusp4(a, b, 0); }
static inline int __builtin_pulp_dotsp4(v4s a, v4s b) { return __builtin_pulp_sdotsp4(a, b, 0); }

#endif
