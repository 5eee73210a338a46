/* The event unit's barrier: 32 barriers back to back on 8 cores in a C loop, timed by core 0
 * with the cluster timer (which runs while it sleeps) and with PCCR0 (which does not); and a
 * barrier that core 0 reaches long before core 7. */
#include "harness.h"

void nfc_bare_core_main(void)
{
    const uint32_t c = core_id();
    uint32_t t, p, k;
    if (c == 0) {
        barrier_setup(8);
        REG32(TIMER_CFG) = 1;
    }
    pccr0_start();
    barrier();
    t = timer();
    p = pccr0();
    for (k = 0; k < 32; k++)
        barrier();
    if (c == 0) {
        const uint32_t dt = timer() - t, dp = pccr0() - p;
        report("timer_x32", dt);
        report("pccr0_x32", dp);
    }
    barrier();
    /* core 7 spins 2000 iterations first; core 0 sleeps meanwhile */
    if (c == 7)
        for (k = 0; k < 2000; k++)
            __asm__ volatile("");
    t = timer();
    p = pccr0();
    barrier();
    if (c == 0) {
        const uint32_t dt = timer() - t, dp = pccr0() - p;
        report("late_timer", dt);
        report("late_pccr0", dp);
        finish(0);
    }
    for (;;)
        barrier();
}
