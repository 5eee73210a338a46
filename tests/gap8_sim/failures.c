/* What stops a run: MODE 1 a load outside every memory (core 3), 2 an unknown instruction
 * (core 0), 3 a hang (core 7 spins while the others wait at a barrier), 4 a deadlock (every core
 * waits at a barrier that needs a ninth). */
#include "harness.h"

void nfc_bare_core_main(void)
{
    const uint32_t c = core_id();
    if (c == 0)
        barrier_setup(MODE == 4 ? 9 : 8);
    if (MODE == 1 && c == 3)
        (void)REG32(0x30000000u);
    if (MODE == 2 && c == 0)
        __asm__ volatile(".word 0xffffffff");
    if (MODE == 3 && c == 7)
        for (;;)
            __asm__ volatile("");
    barrier();
    barrier();
    finish(0);
}
