/* RI5CY's pipeline on core 0, warm, data in L1 (as measured: s1 in results.csv): each sequence
 * timed with PCCR0 on its second run, an empty sequence's cycles subtracted. */
#include "harness.h"

static volatile uint32_t word __attribute__((section(".l1")));
static volatile uint32_t buf[64];

#define SEQ(name, body)                                                                           \
    __attribute__((noinline)) static uint32_t name(void)                                          \
    {                                                                                             \
        uint32_t t = pccr0();                                                                     \
        __asm__ volatile(".option push\n.option norvc\n" body "\n.option pop" ::"r"(&word)     \
                         : "t0", "t1", "t2", "t3", "a0", "memory");                               \
        return pccr0() - t;                                                                       \
    }

SEQ(empty, "")
SEQ(nop64, ".rept 64\naddi x0, x0, 0\n.endr")
SEQ(load_use32, ".rept 32\nlw t0, 0(%0)\naddi t1, t0, 1\n.endr")
SEQ(load_indep32, ".rept 32\nlw t0, 0(%0)\naddi t1, t2, 1\n.endr")
SEQ(taken32, ".rept 32\nbeq x0, x0, 1f\n1:\n.endr")
SEQ(not_taken32, ".rept 32\nbne x0, x0, 1f\n1:\n.endr")
SEQ(mul_use32, "li t1, 3\nli t2, 5\n.rept 32\nmul t0, t1, t2\naddi t3, t0, 1\n.endr")
SEQ(mulh16, "li t1, 3\nli t2, 5\n.rept 16\nmulh t0, t1, t2\n.endr")
SEQ(div_by_one8, "li t1, 3\nli t2, 1\n.rept 8\ndiv t0, t1, t2\n.endr")
SEQ(jal32, ".rept 32\njal x0, 1f\n1:\n.endr")
/* lp.setupi 0, 64, body end (the 12-bit count in bits 31..20, the end offset in halfwords in
 * bits 19..15): a one-instruction body run 64 times */
SEQ(hwloop64, "li t0, 0\n.word 0x0401507B\naddi t0, t0, 1\nsw t0, 0(%0)")

/* the fewest cycles of three back-to-back calls (warm), less the empty sequence's */
static uint32_t warm(uint32_t (*f)(void))
{
    uint32_t best = ~0u, base = ~0u, k, c;
    for (k = 0; k < 3; k++) {
        c = empty();
        base = c < base ? c : base;
    }
    for (k = 0; k < 3; k++) {
        c = f();
        best = c < best ? c : best;
    }
    return best - base;
}

void nfc_bare_core_main(void)
{
    uint32_t k, sum = 0;
    if (core_id() != 0)
        for (;;)
            __asm__ volatile("wfi");
    pccr0_start();
    report("nop64", warm(nop64));
    report("load_use32", warm(load_use32));
    report("load_indep32", warm(load_indep32));
    report("taken32", warm(taken32));
    report("not_taken32", warm(not_taken32));
    report("mul_use32", warm(mul_use32));
    report("mulh16", warm(mulh16));
    report("div_by_one8", warm(div_by_one8));
    report("jal32", warm(jal32));
    report("hwloop64", warm(hwloop64));
    report("hwloop_result", word);
    /* p.lw t0, 4(a0!): post-increment loads over buf, summed (0 + 1 + ... + 15) */
    for (k = 0; k < 16; k++)
        buf[k] = k;
    {
        uint32_t p = (uint32_t)(uintptr_t)buf, v;
        for (k = 0; k < 16; k++) {
            __asm__ volatile("mv a0, %1\n.word 0x0045228B\nmv %0, t0\nmv %1, a0"
                             : "=r"(v), "+r"(p)
                             :
                             : "t0", "a0", "memory");
            sum += v;
        }
        report("postinc_sum", sum);
        report("postinc_end", p - (uint32_t)(uintptr_t)buf);
    }
    finish(0);
}
