/* GAP8 bare-metal backend: the generated network on the GAP8 cluster without the GAP SDK, for a
 * cycle-level simulator of the cluster (make gap8-bare, Debian's riscv64-unknown-elf-gcc and
 * picolibc, the GAP8 instructions as `.insn` encodings: runtime/nfc_kernels.h).
 *
 * Memory map (GreenWaves' gap_sdk archi headers: chips/gap/memory_map.h, properties.h,
 * eu/eu_v3.h, dma/mchan_v6.h):
 *   L1 TCDM at 0x10000000 (64 KB): the plan's L1, then the 8 cores' stacks (gap8_bare.ld)
 *   L2 at 0x1C000000 (512 KB): code, data, the plan's L2
 *   from 0x1C080000: the plan's L3 and the weight image, held as L2 addresses beyond the chip's
 *     512 KB, as the simulator holds HyperRAM and flash; the micro-DMA is a copy by core 0. On a
 *     chip they are HyperRAM and HyperFlash: use the PMSIS application (make gap8) there.
 *   cluster control 0x10200000: fetch enable at +0x08, boot address of core c at +0x40 + 4c
 *   event unit 0x10204000: core event mask (OR) at +0x08, hardware barrier 0 at +0x200
 *   mchan (cluster DMA) 0x10204400: command queue at +0x0, status at +0x4
 *   stdout of core c of cluster k at 0x1A110000 + (k << 7) + (c << 3); exit code (0x80000000 |
 *     code) to the APB SoC control's core status register at 0x1A1040A0
 *
 * crt0 (gap8_bare_crt0.S) starts every cluster core in nfc_bare_core_main. Core 0 runs the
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

/* the memories: L1 and L2 where the chip has them, L3 beyond L2 (see above) */
static uint8_t l1_region[NFC_BARE_L1_BYTES] __attribute__((section(".l1"), aligned(8)));
static uint8_t l2_region[NFC_BARE_L2_BYTES] __attribute__((aligned(8)));
static uint8_t l3_region[NFC_BARE_L3_BYTES] __attribute__((section(".ext"), aligned(8)));
/* the weight image, embedded by gap8_bare_image.S */
extern const uint8_t nfc_bare_image[], nfc_bare_image_end[];

/* what the next fork runs; written by core 0 before the barrier that releases the others */
static void (*volatile fork_fn)(void *);
static void *volatile fork_arg;
/* 1 until core 0 has cleared .bss and configured the barrier (in .data, so not cleared) */
static volatile uint32_t booting __attribute__((section(".data"))) = 1;

int nfc_bare_main(const char *image);
void nfc_bare_core_main(void);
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

int nfc_memory_init(nfc_memory *mem, const nfc_network *net)
{
    memset(mem, 0, sizeof *mem);
    if (net->l1_bytes > NFC_BARE_L1_BYTES || net->l2_bytes > NFC_BARE_L2_BYTES ||
        net->l3_bytes > NFC_BARE_L3_BYTES ||
        net->flash_bytes != (uint32_t)(nfc_bare_image_end - nfc_bare_image)) {
        printf("nfc: %s needs L1 %u, L2 %u, L3 %u bytes and a %u-byte image; this build has %u, "
               "%u, %u and %u\n",
               net->name, (unsigned)net->l1_bytes, (unsigned)net->l2_bytes, (unsigned)net->l3_bytes,
               (unsigned)net->flash_bytes, (unsigned)NFC_BARE_L1_BYTES, (unsigned)NFC_BARE_L2_BYTES,
               (unsigned)NFC_BARE_L3_BYTES, (unsigned)(nfc_bare_image_end - nfc_bare_image));
        return 1;
    }
    /* zeroed, as the host backend's memories are */
    memset(l1_region, 0, sizeof l1_region);
    memset(l2_region, 0, sizeof l2_region);
    memset(l3_region, 0, sizeof l3_region);
    mem->base[NFC_L1] = l1_region;
    mem->base[NFC_L2] = l2_region;
    mem->base[NFC_L3] = l3_region;
    /* the schedule only reads the weight image */
    mem->base[NFC_FLASH] = (uint8_t *)(uintptr_t)nfc_bare_image;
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

/* cycles core 0 spent on micro-DMA copies so far in the current inference */
static uint32_t l3_copy_cycles;

/* The cluster DMA keeps one ring of at most NFC_DMA_QUEUE commands, each on its own mchan
 * counter (freed when waited for); when the ring is full the oldest is waited for first, which is
 * always legal. Micro-DMA transfers are copies by core 0, complete when started. */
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
    if (engine != NFC_CLUSTER_DMA)
        return;
    while (head != tail && tokens[head % NFC_DMA_QUEUE] <= token)
        wait_oldest();
}

void nfc_dma_wait_all(void) { nfc_dma_wait(NFC_CLUSTER_DMA, UINT32_MAX); }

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
        /* timed apart: a copy by core 0 is not what the micro-DMA costs on a chip */
        const uint32_t t0 = nfc_cycles();
        uint32_t i;
        for (i = 0; i < d->chunks; i++)
            memcpy(dst + i * d->dst_stride, src + i * d->src_stride, d->chunk);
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

/* The cycle counter at the end of each layer of the last inference, and the micro-DMA copy
 * cycles up to then (global, so a simulator reads them by name: nfc verify --backend gap8) */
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
    printf("  layer                                  cycles  of them L3 copies\n");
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
