/* The micro-DMA's HyperBus channel from the fabric controller, as the GVSoC measurement
 * (../shared/measurements/gap8-hyperram-2026-12-25/) programmed it: contiguous writes and reads,
 * a 2-D read as one transfer per line polled line by line, and two reads queued back to back,
 * each timed with the FC's PCCR0 from the external-address write to the poll seeing the end,
 * and the data checked. The cluster cores sleep. */
#include "harness.h"

#define CLOCK_GATE 0x1A102780u
#define HYPER 0x1A102180u
#define RX HYPER
#define TX (HYPER + 0x10u)
#define EXT_ADDR (HYPER + 0x20u)

static uint8_t src[8192] __attribute__((aligned(8)));
static uint8_t dst[8192] __attribute__((aligned(8)));

static void start(uint32_t ch, uint32_t ext, const void *l2, uint32_t size)
{
    REG32(EXT_ADDR) = ext;
    REG32(ch) = (uint32_t)(uintptr_t)l2;
    REG32(ch + 4) = size;
    REG32(ch + 8) = 0x14;
}

static void poll(uint32_t ch)
{
    while (REG32(ch + 8) & 0x10u) {
    }
}

static uint32_t copy(uint32_t ch, uint32_t ext, const void *l2, uint32_t size)
{
    const uint32_t t = pccr0();
    start(ch, ext, l2, size);
    poll(ch);
    return pccr0() - t;
}

static uint32_t bad(uint32_t n)
{
    uint32_t k, b = 0;
    for (k = 0; k < n; k++)
        b += dst[k] != src[k];
    return b;
}

void nfc_bare_core_main(void)
{
    for (;;)
        __asm__ volatile("wfi");
}

void nfc_bare_fc_main(void)
{
    uint32_t k, sizes[3] = {64, 1024, 4096}, b = 0, t;
    pccr0_start();
    REG32(CLOCK_GATE) = 1u << 3;
    for (k = 0; k < sizeof src; k++)
        src[k] = (uint8_t)(k * 13 + 5);
    for (k = 0; k < 3; k++) {
        report("write", copy(TX, 0x1000, src, sizes[k]));
        report("read", copy(RX, 0x1000, dst, sizes[k]));
        b += bad(sizes[k]);
    }
    report("contiguous_bad", b);
    /* 32 lines of 40 bytes at an external stride of 160, packed in L2 */
    copy(TX, 0x10000, src, 32 * 160);
    t = pccr0();
    for (k = 0; k < 32; k++) {
        start(RX, 0x10000 + k * 160, dst + k * 40, 40);
        poll(RX);
    }
    report("read_2d", pccr0() - t);
    b = 0;
    for (k = 0; k < 32 * 40; k++)
        b += dst[k] != src[(k / 40) * 160 + k % 40];
    report("read_2d_bad", b);
    /* two 1 KiB reads queued at once, from the same external address */
    t = pccr0();
    start(RX, 0x1000, dst, 1024);
    start(RX, 0x1000, dst + 1024, 1024);
    poll(RX);
    report("queued_2", pccr0() - t);
    finish(0);
}
