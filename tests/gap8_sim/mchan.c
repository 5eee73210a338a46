/* mchan v6 from core 0: a 1-D copy L2 -> L1, a 2-D one (32 lines of 40 bytes at an L2 stride of
 * 160, packed in L1), a 1-D copy L1 -> L2, each timed with the timer from the first command
 * word to the status bit clearing, and the data checked. */
#include "harness.h"

#define MCHAN 0x10204400u
static uint8_t l1[4096] __attribute__((section(".l1"), aligned(8)));
static uint8_t l2[8192] __attribute__((aligned(8)));

static uint32_t copy(uint32_t ext2loc, void *loc, void *ext, uint32_t size, uint32_t lines,
                     uint32_t len, uint32_t stride)
{
    const uint32_t counter = REG32(MCHAN), t = timer();
    const uint32_t two_d = lines > 1;
    REG32(MCHAN) = size | ext2loc << 16 | 1u << 17 | two_d << 18;
    REG32(MCHAN) = (uint32_t)(uintptr_t)loc;
    REG32(MCHAN) = (uint32_t)(uintptr_t)ext;
    if (two_d)
        REG32(MCHAN) = stride << 16 | len;
    while (REG32(MCHAN + 4) & (1u << counter)) {
    }
    REG32(MCHAN + 4) = 1u << counter;
    return timer() - t;
}

void nfc_bare_core_main(void)
{
    uint32_t k, bad = 0;
    if (core_id() != 0)
        for (;;)
            __asm__ volatile("wfi");
    REG32(TIMER_CFG) = 1;
    for (k = 0; k < sizeof l2; k++)
        l2[k] = (uint8_t)(k * 7 + 3);
    report("in_1024", copy(1, l1, l2, 1024, 1, 1024, 1024));
    for (k = 0; k < 1024; k++)
        bad += l1[k] != l2[k];
    report("in_1024_bad", bad);
    report("in_2d", copy(1, l1, l2, 32 * 40, 32, 40, 160));
    bad = 0;
    for (k = 0; k < 32 * 40; k++)
        bad += l1[k] != l2[(k / 40) * 160 + k % 40];
    report("in_2d_bad", bad);
    for (k = 0; k < 4096; k++)
        l1[k] = (uint8_t)(k ^ 0x5A);
    report("out_4096", copy(0, l1, l2 + 4096, 4096, 1, 4096, 4096));
    bad = 0;
    for (k = 0; k < 4096; k++)
        bad += l2[4096 + k] != (uint8_t)(k ^ 0x5A);
    report("out_4096_bad", bad);
    finish(0);
}
