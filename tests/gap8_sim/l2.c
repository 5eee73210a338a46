/* A cluster core's L2 loads: 16 independent loads on core 0 alone, then on all 8 cores at
 * once, PCCR0 per core (as measured: 9 cycles a load alone, 11.3 on 8 cores). */
#include "harness.h"

static volatile uint32_t in_l2[64];
static volatile uint32_t cycles[2][8];

__attribute__((noinline)) static uint32_t loads(void)
{
    uint32_t t = pccr0();
    __asm__ volatile(".rept 16\nlw t0, 0(%0)\n.endr" ::"r"(in_l2) : "t0");
    return pccr0() - t;
}

void nfc_bare_core_main(void)
{
    const uint32_t c = core_id();
    uint32_t k;
    if (c == 0)
        barrier_setup(8);
    pccr0_start();
    barrier();
    if (c == 0) {
        loads();
        cycles[0][0] = loads();
    }
    barrier();
    loads();
    barrier();
    cycles[1][c] = loads();
    barrier();
    if (c == 0) {
        report("alone", cycles[0][0]);
        for (k = 0; k < 8; k++)
            report("eight", cycles[1][k]);
        finish(0);
    }
    for (;;)
        barrier();
}
