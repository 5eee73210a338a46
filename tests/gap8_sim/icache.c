/* The shared instruction cache: a 1 KiB straight-line block (256 instructions, 64 lines) run by
 * each of 8 cores at once, cold then warm, timed with PCCR0 per core, and by core 0 alone (as
 * measured: icache 8cores_same_block_cold / _warm, straight_block). */
#include "harness.h"

__attribute__((noinline, aligned(16))) static void block(void)
{
    __asm__ volatile(".option push\n.option norvc\n.rept 256\naddi t0, t0, 1\n.endr\n.option pop" ::: "t0");
}

__attribute__((noinline, aligned(16))) static void other_block(void)
{
    __asm__ volatile(".option push\n.option norvc\n.rept 256\naddi t1, t1, 1\n.endr\n.option pop" ::: "t1");
}

static volatile uint32_t cycles[3][8];

void nfc_bare_core_main(void)
{
    uint32_t c = core_id(), t;
    if (c == 0)
        barrier_setup(8);
    pccr0_start();
    barrier();
    t = pccr0();
    block();
    cycles[0][c] = pccr0() - t;
    barrier();
    t = pccr0();
    block();
    cycles[1][c] = pccr0() - t;
    barrier();
    if (c == 0) {
        t = pccr0();
        other_block();
        cycles[2][0] = pccr0() - t;
        for (c = 0; c < 8; c++) {
            report("cold", cycles[0][c]);
            report("warm", cycles[1][c]);
        }
        report("alone_cold", cycles[2][0]);
        t = pccr0();
        other_block();
        report("alone_warm", pccr0() - t);
        finish(0);
    }
    for (;;)
        barrier();
}
