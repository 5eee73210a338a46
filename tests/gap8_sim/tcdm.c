/* The TCDM's banks: 8 cores each load one address 512 times (32 iterations of 16 loads), the
 * cores STRIDE bytes apart (as measured: tcdm multi_core kernel=lw); per-core PCCR0 cycles. */
#include "harness.h"

#ifndef STRIDE
#define STRIDE 4
#endif

static uint32_t data[8 * 64] __attribute__((section(".l1"), aligned(256)));
static volatile uint32_t cycles[8];

void nfc_bare_core_main(void)
{
    const uint32_t c = core_id();
    volatile uint32_t *p = (volatile uint32_t *)((uintptr_t)data + c * STRIDE);
    uint32_t t, k;
    if (c == 0)
        barrier_setup(8);
    pccr0_start();
    barrier();
    t = pccr0();
    for (k = 0; k < 32; k++)
        __asm__ volatile(".rept 16\nlw t0, 0(%0)\n.endr" ::"r"(p) : "t0");
    cycles[c] = pccr0() - t;
    barrier();
    if (c == 0) {
        for (k = 0; k < 8; k++)
            report("cycles", cycles[k]);
        finish(0);
    }
    for (;;)
        barrier();
}
