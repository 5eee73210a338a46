/* GAP8 bare-metal backend: the generated network on the GAP8 cluster without the GAP SDK, for a
 * cycle-level simulator of the cluster (make gap8-bare, Debian's riscv64-unknown-elf-gcc and
 * picolibc, the GAP8 instructions as `.insn` encodings: runtime/nfc_kernels.h).
 *
 * Memory map (GreenWaves' gap_sdk archi headers: chips/gap/memory_map.h, properties.h,
 * eu/eu_v3.h, dma/mchan_v6.h):
 *   L1 TCDM at 0x10000000 (64 KB): the plan's L1, then the 8 cores' stacks (gap8_bare.ld)
 *   L2 at 0x1C000000 (512 KB): code, data, the plan's L2
 *   from 0x1C080000: the weight image as the ELF carries it, at L2 addresses past the chip's
 *     512 KB that only the simulator has (on a chip the image is in HyperFlash: make gap8)
 *   HyperRAM (8 MiB, reached through the micro-DMA only): the plan's L3 from address 0x100, then
 *     the weight image, copied there at construct as make gap8's board application does
 *   micro-DMA 0x1A102000 (udma_v2.h, udma/hyper/udma_hyper_v1.h): clock gate at +0x780, the
 *     hyper peripheral at +0x180 (RX +0x00, TX +0x10: L2 address, size, config; the one
 *     external-address register at +0x20; memory configurations from +0x28)
 *   cluster control 0x10200000: fetch enable at +0x08, boot address of core c at +0x40 + 4c
 *   event unit 0x10204000: core event mask (OR) at +0x08, hardware barrier 0 at +0x200
 *   mchan (cluster DMA) 0x10204400: command queue at +0x0, status at +0x4
 *   stdout of core c of cluster k at 0x1A110000 + (k << 7) + (c << 3); exit code (0x80000000 |
 *     code) to the APB SoC control's core status register at 0x1A1040A0
 *
 * crt0 (gap8_bare_crt0.S) starts every cluster core in nfc_bare_core_main and then runs the
 * fabric controller in nfc_bare_fc_main, the micro-DMA's server: as PMSIS has the FC program
 * the HyperBus transfers a cluster asks for, core 0 queues each L3 transfer in a ring in L2
 * and goes on; the FC runs them one line at a time (hyper v1 has no 2-D mode) and counts them
 * done, and core 0 waits on that count where the schedule's wait tokens say. Core 0 runs the
 * application (nfc_bare_main, the generated gap8_bare_main.c) and the schedule; the other 7 wait
 * at the hardware barrier for work: a fork is a barrier that releases them, the function on all
 * 8 cores (the executor's walk of one layer, NFC_TEAM, with nfc_barrier between its kernels), and
 * a barrier that ends it. */
#include "../nfc_runtime.h"

#include <stdio.h>
#include <string.h>

#ifndef NFC_TEAM
#error "the GAP8 cluster's cores run at once: build with -DNFC_TEAM (make gap8-bare does)"
#endif

#if !defined(NFC_BARE_L1_BYTES) || !defined(NFC_BARE_L2_BYTES) || !defined(NFC_BARE_L3_BYTES)
#error "build with the generated Makefile (make gap8-bare), which sets NFC_BARE_L1/L2/L3_BYTES"
#endif

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* CSR access: Debian's libraries are built for rv32im(ac) without Zicsr in -march, so the
 * instructions are enabled where they are used */
#define CSR_READ(csr, v)                                                                          \
    __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrr %0, " #csr "\n\t.option pop"   \
                     : "=r"(v))
#define CSR_WRITE(csr, v)                                                                         \
    __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrw " #csr ", %0\n\t.option pop"   \
                     ::"r"(v))

/* event unit (eu_v3): the core's own event mask, and hardware barrier 0 */
#define EU_DEMUX 0x10204000u
#define EU_CORE_MASK_OR (EU_DEMUX + 0x08u)
#define EU_BARRIER0 (EU_DEMUX + 0x200u)
#define EU_HW_BARR_TRIGGER_MASK 0x00u
#define EU_HW_BARR_TARGET_MASK 0x0Cu
#define EU_HW_BARR_TRIGGER_WAIT_CLEAR 0x1Cu
#define EU_EVENT_BARRIER 16u

/* mchan v6: reading the queue allocates a counter; a command is pushed as its words; the status
 * register has one busy bit per counter, and writing 1 << counter frees it */
#define MCHAN 0x10204400u
#define MCHAN_QUEUE (MCHAN + 0x0u)
#define MCHAN_STATUS (MCHAN + 0x4u)
#define MCHAN_EXT2LOC_BIT 16u
#define MCHAN_INC_BIT 17u
#define MCHAN_2D_BIT 18u
#define MCHAN_MAX 0xFFFFu /* size, stride and row length are 16-bit fields */

/* the cluster timer (timer_v2, timer 0): counts cluster cycles and keeps running while cores
 * sleep, unlike PCCR0 */
#define CLUSTER_TIMER_CFG 0x10200400u
#define CLUSTER_TIMER_COUNT 0x10200408u

#define STDOUT_BASE 0x1A110000u
#define EXIT_STATUS 0x1A1040A0u

/* the micro-DMA and its hyper peripheral */
#define UDMA_CLOCK_GATE 0x1A102780u
#define UDMA_CLOCK_GATE_HYPER (1u << 3)
#define HYPER 0x1A102180u
#define HYPER_RX (HYPER + 0x00u) /* HyperRAM or HyperFlash -> L2 */
#define HYPER_TX (HYPER + 0x10u) /* L2 -> HyperRAM */
#define HYPER_SADDR 0x0u
#define HYPER_SIZE 0x4u
#define HYPER_CFG 0x8u
#define HYPER_EXT_ADDR (HYPER + 0x20u)
#define HYPER_MEM_CFG0 (HYPER + 0x28u) /* low byte: the RAM's base >> 24 */
#define HYPER_MEM_CFG4 (HYPER + 0x38u) /* low byte: the flash's base >> 24 */
#define HYPER_CFG_START 0x14u          /* enable, 32-bit words */
#define HYPER_CFG_EN 0x10u
#define HYPER_MAX 0x1FFFCu /* the largest transfer: 128 KiB - 4 */
#define HYPERRAM_BYTES (8u << 20)
/* nfc's data in HyperRAM: the plan's L3 from 0x100 (so no space's base is a null pointer), the
 * weight image after it, 4-aligned */
#define HYPERRAM_L3 0x100u
#define ROUND4(n) (((n) + 3u) & ~3u)
/* the FC's buffer for the bytes a transfer cannot move as words */
#define BOUNCE 128u

/* the memories: L1 and L2 where the chip has them (L3 is in HyperRAM, see above) */
static uint8_t l1_region[NFC_BARE_L1_BYTES] __attribute__((section(".l1"), aligned(8)));
static uint8_t l2_region[NFC_BARE_L2_BYTES] __attribute__((aligned(8)));
/* the weight image, embedded by gap8_bare_image.S */
extern const uint8_t nfc_bare_image[], nfc_bare_image_end[];

/* what the next fork runs; written by core 0 before the barrier that releases the others */
static void (*volatile fork_fn)(void *);
static void *volatile fork_arg;
/* 1 until core 0 has cleared .bss and configured the barrier (in .data, so not cleared) */
static volatile uint32_t booting __attribute__((section(".data"))) = 1;

int nfc_bare_main(const char *image);
void nfc_bare_core_main(void);
void nfc_bare_fc_main(void);
void nfc_bare_print_layer_cycles(void);

int nfc_core_id(void)
{
    uint32_t id;
    CSR_READ(mhartid, id);
    return (int)(id & 0x1Fu);
}

static uint32_t cluster_id(void)
{
    uint32_t id;
    CSR_READ(mhartid, id);
    return (id >> 5) & 0x3Fu;
}

/* The clock the application's figures read: the cluster timer, which counts while core 0 sleeps
 * at a barrier waiting for slower cores (RI5CY's PCCR0 does not, so it misses that time). PCCR0
 * is started too, for a debugger. */
static void cycles_start(void)
{
    CSR_WRITE(0x7A0, 1u);
    CSR_WRITE(0x7A1, 1u);
    REG32(CLUSTER_TIMER_CFG) = 1u;
}

uint32_t nfc_cycles(void) { return REG32(CLUSTER_TIMER_COUNT); }

static void barrier(void) { (void)REG32(EU_BARRIER0 + EU_HW_BARR_TRIGGER_WAIT_CLEAR); }

/* picolibc's stdout: every character to this core's stdout register */
static int bare_putc(char c, FILE *f)
{
    (void)f;
    REG32(STDOUT_BASE + (cluster_id() << 7) + ((uint32_t)nfc_core_id() << 3)) = (uint8_t)c;
    return (unsigned char)c;
}
static FILE bare_stdout = FDEV_SETUP_STREAM(bare_putc, NULL, NULL, _FDEV_SETUP_WRITE);
FILE *const stdout = &bare_stdout;
FILE *const stderr = &bare_stdout;

static void bare_exit(int code)
{
    REG32(EXIT_STATUS) = 0x80000000u | ((uint32_t)code & 0x7FFFFFFFu);
    for (;;)
        __asm__ volatile("wfi");
}

extern uint8_t __bss_start[], __bss_end[];

void nfc_bare_core_main(void)
{
    const int core = nfc_core_id();
    if (core == 0) {
        memset(__bss_start, 0, (size_t)(__bss_end - __bss_start));
        REG32(EU_BARRIER0 + EU_HW_BARR_TRIGGER_MASK) = (1u << NFC_CORES) - 1;
        REG32(EU_BARRIER0 + EU_HW_BARR_TARGET_MASK) = (1u << NFC_CORES) - 1;
        booting = 0;
    } else {
        while (booting != 0) {
        }
    }
    /* every core waits on the barrier's event */
    REG32(EU_CORE_MASK_OR) = 1u << EU_EVENT_BARRIER;
    if (core == 0) {
        int rc;
        cycles_start();
        /* the image is embedded: no file to name */
        rc = nfc_bare_main(NULL);
        fflush(stdout);
        bare_exit(rc);
    }
    for (;;) {
        void (*fn)(void *);
        barrier();
        fn = fork_fn;
        fn(fork_arg);
        barrier();
    }
}

void nfc_barrier(void) { barrier(); }

void nfc_fork(void (*fn)(void *), void *arg)
{
    fork_fn = fn;
    fork_arg = arg;
    barrier();
    fn(arg);
    barrier();
}

static void micro_request(uint32_t l2, uint32_t ext, uint32_t chunks, uint32_t chunk,
                          uint32_t l2_stride, uint32_t ext_stride, uint32_t write, uint32_t token);
static void micro_wait(uint32_t token);

int nfc_memory_init(nfc_memory *mem, const nfc_network *net)
{
    const uint32_t image_at = HYPERRAM_L3 + ROUND4(net->l3_bytes);
    memset(mem, 0, sizeof *mem);
    if (net->l1_bytes > NFC_BARE_L1_BYTES || net->l2_bytes > NFC_BARE_L2_BYTES ||
        net->l3_bytes > NFC_BARE_L3_BYTES ||
        (uint64_t)image_at + ROUND4(net->flash_bytes) + 4u > HYPERRAM_BYTES ||
        net->flash_bytes != (uint32_t)(nfc_bare_image_end - nfc_bare_image)) {
        printf("nfc: %s needs L1 %u, L2 %u, L3 %u bytes and a %u-byte image; this build has %u, "
               "%u, %u and %u\n",
               net->name, (unsigned)net->l1_bytes, (unsigned)net->l2_bytes, (unsigned)net->l3_bytes,
               (unsigned)net->flash_bytes, (unsigned)NFC_BARE_L1_BYTES, (unsigned)NFC_BARE_L2_BYTES,
               (unsigned)NFC_BARE_L3_BYTES, (unsigned)(nfc_bare_image_end - nfc_bare_image));
        return 1;
    }
    /* zeroed, as the host backend's memories are: L3 from the zeroed L2 through the micro-DMA */
    memset(l1_region, 0, sizeof l1_region);
    memset(l2_region, 0, sizeof l2_region);
    {
        const uint32_t piece = sizeof l2_region & ~3u;
        const uint32_t l3 = ROUND4(net->l3_bytes);
        if (l3 / piece > 0)
            micro_request((uint32_t)(uintptr_t)l2_region, HYPERRAM_L3, l3 / piece, piece, 0, piece,
                          1, 0);
        if (l3 % piece > 0)
            micro_request((uint32_t)(uintptr_t)l2_region, HYPERRAM_L3 + l3 - l3 % piece, 1,
                          l3 % piece, 0, 0, 1, 0);
    }
    /* the weight image into HyperRAM, as the board application copies it from flash */
    if (net->flash_bytes > 0)
        micro_request((uint32_t)(uintptr_t)nfc_bare_image, image_at, 1, net->flash_bytes, 0, 0, 1,
                      0);
    micro_wait(UINT32_MAX);
    mem->base[NFC_L1] = l1_region;
    mem->base[NFC_L2] = l2_region;
    mem->base[NFC_L3] = (uint8_t *)(uintptr_t)HYPERRAM_L3;
    mem->base[NFC_FLASH] = (uint8_t *)(uintptr_t)image_at;
    mem->size[NFC_L1] = net->l1_bytes;
    mem->size[NFC_L2] = net->l2_bytes;
    mem->size[NFC_L3] = net->l3_bytes;
    mem->size[NFC_FLASH] = net->flash_bytes;
    return 0;
}

void nfc_memory_free(nfc_memory *mem) { memset(mem, 0, sizeof *mem); }

/* the image is embedded: nothing to read */
int nfc_load_image(nfc_memory *mem, const nfc_network *net, const char *path)
{
    (void)mem;
    (void)net;
    (void)path;
    return 0;
}

void nfc_dump_layer(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    (void)net;
    (void)mem;
    (void)layer;
}

/* cycles core 0 spent queueing micro-DMA transfers and waiting for them so far in the current
 * inference */
static uint32_t l3_copy_cycles;

/* The micro-DMA's ring: core 0 writes a request and then counts it issued; the FC serves them in
 * order and counts them done. Both counts only grow (wrapping at 2^32). */
typedef struct {
    uint32_t l2, ext, chunks, chunk, l2_stride, ext_stride, write;
} micro_transfer;
static volatile micro_transfer micro_ring[NFC_DMA_QUEUE];
static uint32_t micro_tokens[NFC_DMA_QUEUE];
static volatile uint32_t micro_issued, micro_done;

/* Queues a transfer of `chunks` lines of `chunk` bytes between L2 and an external address (core
 * 0); when the ring is full the oldest is waited for first, which is always legal. */
static void micro_request(uint32_t l2, uint32_t ext, uint32_t chunks, uint32_t chunk,
                          uint32_t l2_stride, uint32_t ext_stride, uint32_t write, uint32_t token)
{
    const uint32_t n = micro_issued;
    volatile micro_transfer *r = &micro_ring[n % NFC_DMA_QUEUE];
    while (n - micro_done == NFC_DMA_QUEUE) {
    }
    r->l2 = l2;
    r->ext = ext;
    r->chunks = chunks;
    r->chunk = chunk;
    r->l2_stride = l2_stride;
    r->ext_stride = ext_stride;
    r->write = write;
    micro_tokens[n % NFC_DMA_QUEUE] = token;
    /* the request is whole before the FC sees the count (the core stores in order) */
    micro_issued = n + 1;
}

/* Waits until every queued transfer whose token is at most `token` is done (the FC completes
 * them in order). */
static void micro_wait(uint32_t token)
{
    const uint32_t issued = micro_issued;
    uint32_t i, until = micro_done;
    for (i = until; i != issued; i++)
        if (micro_tokens[i % NFC_DMA_QUEUE] <= token)
            until = i + 1;
    while ((int32_t)(micro_done - until) < 0) {
    }
}

/* The FC's side: one HyperBus transfer at a time, as PMSIS serialises them, since the one
 * external-address register is sampled when a transfer starts, not when it is queued. */
static void hyper_transfer(uint32_t l2, uint32_t ext, uint32_t bytes, uint32_t write)
{
    const uint32_t ch = write ? HYPER_TX : HYPER_RX;
    REG32(HYPER_EXT_ADDR) = ext;
    REG32(ch + HYPER_SADDR) = l2;
    REG32(ch + HYPER_SIZE) = bytes;
    REG32(ch + HYPER_CFG) = HYPER_CFG_START;
    while (REG32(ch + HYPER_CFG) & HYPER_CFG_EN) {
    }
}

static uint32_t bounce[BOUNCE / 4];

/* Moves `n` bytes (at most BOUNCE - 4) that the channel cannot move as words, through the FC's
 * bounce buffer: the even-aligned window of whole words around them is read, and for a write
 * patched and written back (the FC is the only one on the bus, so nothing else lands there
 * meanwhile). */
static void hyper_bytes(uint32_t l2, uint32_t ext, uint32_t n, uint32_t write)
{
    const uint32_t skew = ext & 1u, window = ext - skew, size = ROUND4(skew + n);
    volatile uint8_t *b = (volatile uint8_t *)bounce + skew;
    volatile uint8_t *p = (volatile uint8_t *)(uintptr_t)l2;
    uint32_t j;
    hyper_transfer((uint32_t)(uintptr_t)bounce, window, size, 0);
    if (!write) {
        for (j = 0; j < n; j++)
            p[j] = b[j];
        return;
    }
    for (j = 0; j < n; j++)
        b[j] = p[j];
    hyper_transfer((uint32_t)(uintptr_t)bounce, window, size, 1);
}

/* One line: its body as word transfers where the L2 address is 4-aligned and the external one
 * even, the bytes around it (or a line whose two addresses differ in parity) through the bounce
 * buffer. */
static void hyper_line(uint32_t l2, uint32_t ext, uint32_t n, uint32_t write)
{
    while (n > 0) {
        uint32_t len;
        if ((l2 & 3u) == 0 && (ext & 1u) == 0 && n >= 4) {
            len = n & ~3u;
            if (len > HYPER_MAX)
                len = HYPER_MAX;
            hyper_transfer(l2, ext, len, write);
        } else {
            len = (l2 & 3u) ? 4u - (l2 & 3u) : BOUNCE - 4u;
            if (len > n)
                len = n;
            hyper_bytes(l2, ext, len, write);
        }
        l2 += len;
        ext += len;
        n -= len;
    }
}

void nfc_bare_fc_main(void)
{
    uint32_t served = 0;
    while (booting != 0) {
    }
    REG32(UDMA_CLOCK_GATE) = REG32(UDMA_CLOCK_GATE) | UDMA_CLOCK_GATE_HYPER;
    /* HyperRAM on chip select 0 from external address 0, HyperFlash from 16 MiB */
    REG32(HYPER_MEM_CFG0) = 0x00u;
    REG32(HYPER_MEM_CFG4) = 0x01u;
    for (;;) {
        const volatile micro_transfer *r = &micro_ring[served % NFC_DMA_QUEUE];
        uint32_t i;
        while (micro_issued == served) {
        }
        if (r->l2_stride == r->chunk && r->ext_stride == r->chunk) {
            /* contiguous on both sides: one line */
            hyper_line(r->l2, r->ext, r->chunks * r->chunk, r->write);
        } else {
            for (i = 0; i < r->chunks; i++)
                hyper_line(r->l2 + i * r->l2_stride, r->ext + i * r->ext_stride, r->chunk,
                           r->write);
        }
        served++;
        micro_done = served;
    }
}

/* The cluster DMA keeps one ring of at most NFC_DMA_QUEUE commands, each on its own mchan
 * counter (freed when waited for); when the ring is full the oldest is waited for first, which is
 * always legal. */
static uint32_t counters[NFC_DMA_QUEUE], tokens[NFC_DMA_QUEUE];
static uint32_t head, tail;

static void wait_oldest(void)
{
    const uint32_t counter = counters[head % NFC_DMA_QUEUE];
    while (REG32(MCHAN_STATUS) & (1u << counter)) {
    }
    REG32(MCHAN_STATUS) = 1u << counter;
    head++;
}

void nfc_dma_wait(uint32_t engine, uint32_t token)
{
    if (engine == NFC_MICRO_DMA) {
        const uint32_t t0 = nfc_cycles();
        micro_wait(token);
        l3_copy_cycles += nfc_cycles() - t0;
        return;
    }
    while (head != tail && tokens[head % NFC_DMA_QUEUE] <= token)
        wait_oldest();
}

void nfc_dma_wait_all(void)
{
    nfc_dma_wait(NFC_CLUSTER_DMA, UINT32_MAX);
    nfc_dma_wait(NFC_MICRO_DMA, UINT32_MAX);
}

/* Pushes one command on the counter allocated last: `rows` rows of `len` bytes, contiguous in L1,
 * `stride` apart on the external side (one row: a 1-D command). */
static void mchan_push(uint32_t ext2loc, uint32_t loc, uint32_t ext, uint32_t rows, uint32_t len,
                       uint32_t stride)
{
    const uint32_t size = rows * len;
    const uint32_t two_d = rows > 1 && stride != len;
    REG32(MCHAN_QUEUE) = size | ext2loc << MCHAN_EXT2LOC_BIT | 1u << MCHAN_INC_BIT |
                         two_d << MCHAN_2D_BIT;
    REG32(MCHAN_QUEUE) = loc;
    REG32(MCHAN_QUEUE) = ext;
    if (two_d)
        REG32(MCHAN_QUEUE) = stride << 16 | len;
}

void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token)
{
    uint32_t row = 0;
    if (d->engine == NFC_MICRO_DMA) {
        /* to the FC's ring; what core 0 spends here is timed apart, with its waits */
        const uint32_t t0 = nfc_cycles();
        const uint32_t write = d->dst_space == NFC_L3;
        const uint32_t l2 = (uint32_t)(uintptr_t)(write ? src : dst);
        const uint32_t ext = (uint32_t)(uintptr_t)(write ? dst : src);
        micro_request(l2, ext, d->chunks, d->chunk, write ? d->src_stride : d->dst_stride,
                      write ? d->dst_stride : d->src_stride, write, token);
        l3_copy_cycles += nfc_cycles() - t0;
        return;
    }
    if (tail - head == NFC_DMA_QUEUE)
        wait_oldest();
    counters[tail % NFC_DMA_QUEUE] = REG32(MCHAN_QUEUE) & 31u;
    tokens[tail % NFC_DMA_QUEUE] = token;
    tail++;
    {
        const uint32_t ext2loc = d->dst_space == NFC_L1;
        const uint32_t loc = (uint32_t)(uintptr_t)(ext2loc ? dst : (uint8_t *)(uintptr_t)src);
        const uint32_t ext = (uint32_t)(uintptr_t)(ext2loc ? (uint8_t *)(uintptr_t)src : dst);
        const uint32_t loc_stride = ext2loc ? d->dst_stride : d->src_stride;
        const uint32_t ext_stride = ext2loc ? d->src_stride : d->dst_stride;
        /* mchan's 2-D mode strides the external side only: rows that are not back to back in L1,
         * and fields past 16 bits, go as several commands on the same counter */
        const int l1_packed = d->chunks <= 1 || loc_stride == d->chunk;
        uint32_t per = 1;
        if (l1_packed && d->chunks > 0 && (uint64_t)d->chunks * d->chunk <= MCHAN_MAX &&
            ext_stride <= MCHAN_MAX) {
            /* the usual transfer: one command, no division */
            mchan_push(ext2loc, loc, ext, d->chunks, d->chunk, ext_stride);
            return;
        }
        if (l1_packed && d->chunk <= MCHAN_MAX && ext_stride <= MCHAN_MAX && d->chunk > 0)
            per = MCHAN_MAX / d->chunk;
        while (row < d->chunks) {
            const uint32_t n = d->chunks - row < per ? d->chunks - row : per;
            if (n == 1 && d->chunk > MCHAN_MAX) {
                /* one long row: in 16-bit pieces */
                uint32_t off;
                for (off = 0; off < d->chunk; off += MCHAN_MAX) {
                    const uint32_t len = d->chunk - off < MCHAN_MAX ? d->chunk - off : MCHAN_MAX;
                    mchan_push(ext2loc, loc + row * loc_stride + off, ext + row * ext_stride + off,
                               1, len, len);
                }
            } else {
                mchan_push(ext2loc, loc + row * loc_stride, ext + row * ext_stride, n, d->chunk,
                           ext_stride);
            }
            row += n;
        }
    }
}

void nfc_fail(const char *what) { printf("nfc runtime: %s\n", what); }

/* The cycle counter at the end of each layer of the last inference, and core 0's cycles on
 * the micro-DMA (queueing and waiting) up to then (global, so a simulator reads them by name: nfc verify --backend gap8) */
#define PROFILED 1024
uint32_t nfc_bare_layer_end[PROFILED], nfc_bare_layer_l3[PROFILED], nfc_bare_run_start;
static const nfc_network *profiled;

int nfc_layer_done(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    (void)mem;
    profiled = net;
    if (layer < PROFILED) {
        nfc_bare_layer_end[layer] = nfc_cycles();
        nfc_bare_layer_l3[layer] = l3_copy_cycles;
    }
    return 0;
}

void nfc_bare_print_layer_cycles(void)
{
    uint32_t l, previous = nfc_bare_run_start, previous_l3 = 0;
    if (profiled == NULL)
        return;
    printf("  layer                                  cycles  of them waiting on L3\n");
    for (l = 0; l < profiled->n_layers && l < PROFILED; l++) {
        printf("  layer %3u %-24s %10u %10u\n", (unsigned)l, profiled->layer_names[l],
               (unsigned)(nfc_bare_layer_end[l] - previous),
               (unsigned)(nfc_bare_layer_l3[l] - previous_l3));
        previous = nfc_bare_layer_end[l];
        previous_l3 = nfc_bare_layer_l3[l];
    }
}

int nfc_run(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    l3_copy_cycles = 0;
    nfc_bare_run_start = nfc_cycles();
    return nfc_exec(net, mem, io);
}

int nfc_profile_write(const nfc_network *net, const char *path)
{
    printf("nfc: the GAP8 bare backend prints cycles, it writes no profile (%s, %s)\n", net->name,
           path);
    return 1;
}
